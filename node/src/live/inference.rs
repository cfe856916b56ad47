//! The two threads behind the slot: the preparing thread takes the newest camera/flow pair,
//! decodes and resizes it for the network ([`prepare`]) and hands it on through a second
//! newest-wins slot; the inference thread runs the [`Pipeline`] on it, publishes what
//! somebody reads and logs the frame to Rerun. So a frame is decoded while the one before
//! it is in the network. Both end when the first slot is closed and drained.

use std::sync::Arc;
use std::time::Duration;

use anyhow::Context as _;
use scenefilter_msgs::sensor_msgs::Image;

use super::shared::{Prepared, Shared};
use crate::ground_truth::LiveTruth;
use crate::lock::lock;
use crate::outputs::{self, Frames, OutputSet, When, OUTPUTS};
use crate::params::NodeParams;
use crate::pipeline::{FrameOutput, Pipeline, WarnLimiter};
use crate::prepare::{prepare, PrepareConfig};
use crate::sync::Paired;
use crate::viz::{FrameLog, Visualizer};

/// Starts the preparing and the inference threads; the handle is the inference thread's,
/// which ends after the preparing thread and closes the Rerun log.
pub(super) fn spawn(
    mut pipeline: Pipeline,
    params: &NodeParams,
    shared: Arc<Shared>,
    truth: Arc<LiveTruth>,
) -> anyhow::Result<std::thread::JoinHandle<()>> {
    let frames = Frames::from_params(params);
    let viz = Visualizer::start(&params.rerun, "scenefilter").context("rerun")?;
    let preparing = {
        let (shared, config) = (shared.clone(), pipeline.prepare_config());
        std::thread::Builder::new()
            .name("prepare".into())
            .spawn(move || prepare_loop(&shared, &config))
            .context("starting the preparing thread")?
    };
    std::thread::Builder::new()
        .name("inference".into())
        .spawn(move || {
            inference_loop(&mut pipeline, &shared, &frames, viz.as_ref(), &truth);
            if preparing.join().is_err() {
                tracing::error!("the preparing thread ended abnormally");
            }
            if let Some(viz) = viz {
                match viz.finish() {
                    Ok(s) => {
                        tracing::info!("rerun: {} frames logged, {} dropped", s.logged, s.dropped)
                    }
                    Err(e) => tracing::warn!("rerun: {e}"),
                }
            }
        })
        .context("starting the inference thread")
}

/// Logs the frame outputs that gained or lost their last reader since `before` (all of
/// them, at the first frame).
fn log_listener_changes(before: Option<OutputSet>, now: OutputSet) {
    for spec in OUTPUTS.iter().filter(|s| s.when != When::Report) {
        let heard = now.contains(spec.output);
        if before.map(|b| b.contains(spec.output)) != Some(heard) {
            if heard {
                tracing::info!("{}: read, publishing", spec.name);
            } else {
                tracing::info!("{}: no reader, not published", spec.name);
            }
        }
    }
}

/// Prepares each pair the slot gives, with the runtime parameters of the moment, until the
/// slot is closed and empty; then closes the slot to the inference thread.
fn prepare_loop(shared: &Shared, config: &PrepareConfig) {
    loop {
        let Some(pair) = shared.slot.take_timeout(Duration::from_millis(100)) else {
            if shared.slot.is_closed() {
                break;
            }
            continue;
        };
        if !shared.sink.is_active() {
            continue; // inactive: nothing is run or sent, the network's state is kept
        }
        let runtime = shared.live.runtime();
        let frame = prepare(config, &runtime, &pair.camera, pair.flow.as_ref());
        shared.prepared.put(Prepared { pair, frame });
    }
    shared.prepared.close();
}

fn inference_loop(
    pipeline: &mut Pipeline,
    shared: &Shared,
    frames: &Frames,
    viz: Option<&Visualizer>,
    truth: &LiveTruth,
) {
    let mut generation = 0;
    let mut logged_frames = 0u64;
    let mut publish_warn = WarnLimiter::new(Duration::from_secs(10));
    let mut heard: Option<OutputSet> = None;
    loop {
        let Some(Prepared { pair, frame }) =
            shared.prepared.take_timeout(Duration::from_millis(100))
        else {
            if shared.prepared.is_closed() {
                break;
            }
            continue;
        };
        if !shared.sink.is_active() {
            continue;
        }
        let g = shared.live.generation();
        if g != generation {
            generation = g;
            pipeline.set_runtime(shared.live.runtime());
        }
        // What to compute: the images somebody reads now.
        let built = shared.audience.read().images();
        let result = pipeline.process_prepared(frame, built.decoders());
        let Ok(out) = result else {
            // Counted and logged by the pipeline; nothing is published for it.
            *lock(&shared.counters) = pipeline.counters().clone();
            continue;
        };
        shared.count_unsubscribed(built.images_left_out());
        let publish_tf = shared.live.runtime().publish_tf;
        // What to publish: what somebody reads after the step (a reader that came
        // during it gets the state outputs of this frame already).
        let read = shared.audience.read();
        log_listener_changes(heard.replace(read), read);
        let mut sink = &shared.sink;
        match outputs::deliver(&mut sink, &out, frames, built, read, publish_tf, 0) {
            Ok(delivery) => {
                shared.count_unread_state(delivery.unread_state);
                let mut d = lock(&shared.diagnostics);
                if delivery.error.is_some() {
                    d.publish_error();
                    publish_warn.warn("publish", &"publishing an output failed");
                }
                d.output(pair.received.elapsed(), out.step_time);
                drop(d);
                let scores = truth.frame(&out, logged_frames);
                if let Some(viz) = viz {
                    log_frame(viz, shared, &out, &pair, logged_frames, scores);
                    logged_frames += 1;
                }
            }
            Err(e) => {
                lock(&shared.diagnostics).publish_error();
                publish_warn.warn("encode", &format_args!("encoding outputs: {e}"));
            }
        }
        *lock(&shared.counters) = pipeline.counters().clone();
    }
}

/// The Rerun log of a published frame and its ground-truth scores.
fn log_frame(
    viz: &Visualizer,
    shared: &Shared,
    out: &FrameOutput,
    pair: &Paired<Image, Image>,
    frame_index: u64,
    scores: Vec<FrameLog>,
) {
    let mut log = crate::viz::frame_log_with_camera(out, frame_index, &pair.camera);
    // The real intrinsics when camera_info came, scaled to the log's images.
    if let (Some(default), Some(info)) = (log.camera, lock(&shared.camera_info).as_ref()) {
        if let Some(p) = crate::viz::pinhole_from_camera_info(info, default.width, default.height) {
            log.camera = Some(p);
        }
    }
    log.scalars.push((
        "latency_ms".into(),
        pair.received.elapsed().as_secs_f64() * 1e3,
    ));
    log.scalars
        .push(("dropped_frames".into(), viz.dropped() as f64));
    viz.log(log);
    scores.into_iter().for_each(|s| {
        viz.log(s);
    });
}
