//! The live ROS 2 node: subscriptions, synchroniser, latest-frame slot, the inference
//! thread, publications, `/diagnostics`, run-time parameters and clean shutdown.
//!
//! Threads: the DDS receive loops run on tokio and only deserialise, pair by stamp and
//! put into the [`LatestSlot`]; they never wait on inference. One std thread takes the
//! newest pair, runs the [`Pipeline`] and publishes. SIGINT/SIGTERM close the slot; the
//! inference thread finishes the frame in flight, publishes it and exits, then the last
//! diagnostics go out.
//!
//! The files, by role: [`inputs`] (subscriptions and the receive side), [`sink`] (the
//! publishers and who reads them), [`param_services`] (the parameter services),
//! [`inference`] (the inference thread); this file starts them and runs the housekeeping.

mod inference;
mod inputs;
mod param_services;
mod sink;

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use ros2_client::{Node, ParameterValue};
use scenefilter_msgs::builtin_interfaces::Time;
use scenefilter_msgs::sensor_msgs::{CameraInfo, Image};

use crate::diagnostics::{Diagnostics, Sources};
use crate::ground_truth::LiveTruth;
use crate::outputs::{Output, OutputMessage, Sink};
use crate::params::{CommandLine, NodeParams, RuntimeParams};
use crate::pipeline::{load_model, Pipeline, PipelineConfig, PipelineCounters};
use crate::ros_context::{start_node, RosEnv};
use crate::slot::LatestSlot;
use crate::sync::{Paired, SyncConfig, Synchronizer};

pub use inputs::Empty;
use inputs::Inputs;
use param_services::LiveParams;
use sink::{Audience, DdsSink};

/// The sync settings from the runtime parameters.
pub fn sync_config(rt: &RuntimeParams) -> SyncConfig {
    SyncConfig {
        slop: Duration::from_secs_f64(rt.sync_slop),
        timeout: Duration::from_secs_f64(rt.flow_timeout),
        missing_flow: rt.missing_flow,
        reorder_window: Duration::from_secs_f64(rt.reorder_window),
    }
}

/// State shared between the tokio side and the inference thread.
struct Shared {
    slot: LatestSlot<Paired<Image, Image>>,
    sync: Mutex<Synchronizer<Image, Image>>,
    diagnostics: Mutex<Diagnostics>,
    /// The pipeline's counters as of its last frame.
    counters: Mutex<PipelineCounters>,
    /// Messages the receive side could not deserialise, by cause.
    receive_rejects: Mutex<std::collections::BTreeMap<&'static str, u64>>,
    audience: Audience,
    sink: DdsSink,
    unsubscribed_skips: AtomicU64,
    unread_state_skips: AtomicU64,
    live: Arc<LiveParams>,
    reset: Arc<AtomicBool>,
    /// The latest `camera_info`: the intrinsics of the Rerun pinhole.
    camera_info: Mutex<Option<CameraInfo>>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// Runs the node until SIGINT or SIGTERM.
pub async fn run(cl: CommandLine, params: NodeParams) -> anyhow::Result<()> {
    let pipeline = load_pipeline(&params)?;
    let live = LiveParams::new(&cl.params, &params.runtime);

    let context = RosEnv::from_env()?.context()?;
    let options = param_services::node_options(&cl.params, live.clone());
    let mut node = start_node(&context, &cl.namespace, &cl.node_name, options)?;
    if params.use_sim_time {
        node.set_parameter("use_sim_time", ParameterValue::Boolean(true))
            .map_err(|e| anyhow::anyhow!("use_sim_time: {e}"))?;
    }
    let inputs = Inputs::subscribe(&mut node, &cl, &params)?;
    // Optional ground truth (ground_truth_*_topic): per-frame scores in the Rerun log.
    let truth = Arc::new(LiveTruth::subscribe(&mut node, &cl, &params)?);
    let sink = DdsSink::advertise(&mut node, &cl, &params)?;
    let audience = Audience::new(context.domain_participant(), &cl, &params);
    let shared = Arc::new(Shared::new(&cl, &params, audience, sink, &pipeline, &live));

    let inference = inference::spawn(pipeline, &params, shared.clone(), truth.clone())?;
    let fqn = cl.fully_qualified_name();
    let (camera, flow) = inputs.names();
    let segmentation = cl.resolve_topic(&params.segmentation_topic);
    tracing::info!("{fqn} up: {camera} + {flow} -> {segmentation}");
    tokio::select! {
        _ = inputs.receive(&shared) => {},
        _ = truth.receive() => {},
        _ = housekeeping(&shared, &node, &live, params.diagnostics_period) => {},
        signal = shutdown_signal() => tracing::info!("{signal}: finishing the frame in flight"),
    }

    shared.slot.close();
    let joined = tokio::task::spawn_blocking(move || inference.join()).await;
    if !matches!(joined, Ok(Ok(()))) {
        tracing::error!("the inference thread ended abnormally");
    }
    publish_diagnostics(&shared, &node);
    let outputs = lock(&shared.diagnostics).outputs_total();
    tracing::info!("{fqn} stopped after {outputs} frames");
    if let Some(m) = truth.metrics() {
        tracing::info!("against ground truth: {}", serde_json::to_string(&m)?);
    }
    Ok(())
}

/// The network and the pipeline around it.
fn load_pipeline(params: &NodeParams) -> anyhow::Result<Pipeline> {
    let started = Instant::now();
    let (model, model_config) = load_model(params)?;
    tracing::info!(
        "network ready ({} backend, {} classes, input {}x{}) in {:.1} s",
        crate::pipeline::backend_kind(params.backend).describe(),
        model_config.num_classes(),
        params.input_width,
        params.input_height,
        started.elapsed().as_secs_f64()
    );
    let pipeline = Pipeline::new(model, PipelineConfig::from_params(params))
        .with_warn_interval(Duration::from_secs_f64(params.warn_interval));
    tracing::info!("inference: {}", pipeline.inference().as_str());
    Ok(pipeline)
}

impl Shared {
    fn new(
        cl: &CommandLine,
        params: &NodeParams,
        audience: Audience,
        sink: DdsSink,
        pipeline: &Pipeline,
        live: &Arc<LiveParams>,
    ) -> Shared {
        Shared {
            slot: LatestSlot::new(),
            sync: Mutex::new(Synchronizer::new(sync_config(&params.runtime))),
            diagnostics: Mutex::new(Diagnostics::new(
                format!("{}: perception", cl.node_name),
                cl.fully_qualified_name(),
            )),
            counters: Mutex::new(PipelineCounters::default()),
            receive_rejects: Mutex::new(Default::default()),
            audience,
            sink,
            unsubscribed_skips: AtomicU64::new(0),
            unread_state_skips: AtomicU64::new(0),
            live: live.clone(),
            reset: pipeline.reset_handle(),
            camera_info: Mutex::new(None),
        }
    }

    /// Image outputs not built for want of a reader.
    fn count_unsubscribed(&self, n: u64) {
        self.unsubscribed_skips.fetch_add(n, Ordering::Relaxed);
    }

    /// State outputs built but not sent for want of a reader.
    fn count_unread_state(&self, n: u64) {
        self.unread_state_skips.fetch_add(n, Ordering::Relaxed);
    }
}

/// Every 5 ms: applies run-time parameter changes to the synchroniser, times out pairs
/// that wait for a flow, and publishes `/diagnostics` every `period_s`.
async fn housekeeping(shared: &Shared, node: &Node, live: &LiveParams, period_s: f64) {
    let mut tick = tokio::time::interval(Duration::from_millis(5));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut last_generation = 0;
    let mut last_report = Instant::now();
    let period = Duration::from_secs_f64(period_s);
    loop {
        tick.tick().await;
        let generation = live.generation();
        if generation != last_generation {
            last_generation = generation;
            lock(&shared.sync).set_config(sync_config(&live.runtime()));
        }
        let ready = lock(&shared.sync).poll(Instant::now());
        ready.into_iter().for_each(|p| {
            shared.slot.put(p);
        });
        if last_report.elapsed() >= period {
            last_report = Instant::now();
            // The report is made either way: it closes the window its rates cover.
            publish_diagnostics(shared, node);
        }
    }
}

fn publish_diagnostics(shared: &Shared, node: &Node) {
    let sources = Sources {
        sync: lock(&shared.sync).counters(),
        slot: shared.slot.counters(),
        pipeline: {
            let mut c = lock(&shared.counters).clone();
            for (cause, n) in lock(&shared.receive_rejects).iter() {
                c.rejected.insert(cause, *n);
            }
            c
        },
        unsubscribed_skips: shared.unsubscribed_skips.load(Ordering::Relaxed),
        unread_state_skips: shared.unread_state_skips.load(Ordering::Relaxed),
    };
    let stamp = Time::from_nanos(node.time_now().to_nanos()).unwrap_or_default();
    let report = lock(&shared.diagnostics).report(stamp, &sources);
    if !shared.audience.read().contains(Output::Diagnostics) {
        return;
    }
    let msg = OutputMessage::DiagnosticArray(report);
    if let Err(e) = (&shared.sink).send(Output::Diagnostics, msg, 0) {
        tracing::warn!("publishing diagnostics: {e}");
    }
}

async fn shutdown_signal() -> &'static str {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => tokio::select! {
                _ = tokio::signal::ctrl_c() => "SIGINT",
                _ = term.recv() => "SIGTERM",
            },
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
                "SIGINT"
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
        "SIGINT"
    }
}
