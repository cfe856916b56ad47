//! The streamed sequence of an evaluation logged to Rerun (`evaluate --rerun`): input,
//! predictions, ground truth, the camera and per-frame metrics.

use std::path::PathBuf;

use super::accumulator::frame_metrics;
use crate::batch::ClipPrediction;
use crate::error::{Result, TrainError};
use scenefilter_data::carla::Clip;

/// Frames of the streamed sequence a second apart on `ros_time` at this rate (the dataset
/// has no clock; CARLA records at 10 Hz).
const LOG_FPS: f64 = 10.0;

/// Logs a streamed clip to Rerun (nothing for [`scenefilter_viz::RerunSink::Off`]).
pub fn log_sequence(
    sink: &scenefilter_viz::RerunSink,
    clip: &Clip,
    pred: &ClipPrediction,
    estimated: &[nalgebra::Isometry3<f64>],
) -> Result<()> {
    use scenefilter_viz::{FrameLog, Pinhole, Plane, Visualizer};
    let viz_err = |e: scenefilter_viz::VizError| TrainError::Plot {
        path: PathBuf::from("--rerun"),
        reason: e.to_string(),
    };
    let Some(viz) = Visualizer::start(sink, "scenefilter_evaluate").map_err(viz_err)? else {
        return Ok(());
    };
    let (h, w) = (clip.height, clip.width);
    let n = h * w;
    let plane = |data| Plane {
        width: w as u32,
        height: h as u32,
        data,
    };
    let k = &clip.intrinsics;
    let camera = Pinhole {
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
        width: k.width as u32,
        height: k.height as u32,
    }
    .scaled_to(w as u32, h as u32);
    for (f, pose) in estimated.iter().enumerate().take(clip.frames) {
        let px = f * n..(f + 1) * n;
        let rgb: Vec<u8> = (0..n)
            .flat_map(|i| {
                (0..3).map(move |c| {
                    (clip.images[f * 3 * n + c * n + i].clamp(0.0, 1.0) * 255.0).round() as u8
                })
            })
            .collect();
        let metrics = frame_metrics(
            &clip.class_ids[px.clone()],
            &pred.class_ids[px.clone()],
            &clip.depth_m[px.clone()],
            &pred.depth_m[px.clone()],
            &clip.poses[f],
            pose,
        );
        viz.log_waiting(FrameLog {
            frame_index: f as u64,
            stamp_ns: (f as f64 / LOG_FPS * 1e9) as i64,
            rgb: Some(plane(rgb)),
            segmentation: Some(plane(pred.class_ids[px.clone()].to_vec())),
            depth_m: Some(Plane {
                width: w as u32,
                height: h as u32,
                data: pred.depth_m[px.clone()].to_vec(),
            }),
            flow_rgb: {
                let (u, v) = clip.flows[2 * f * n..2 * (f + 1) * n].split_at(n);
                Some(plane(scenefilter_data::synth::flow_rgb(u, v)))
            },
            ground_truth_segmentation: Some(plane(clip.class_ids[px.clone()].to_vec())),
            ground_truth_depth_m: Some(Plane {
                width: w as u32,
                height: h as u32,
                data: clip.depth_m[px].to_vec(),
            }),
            camera: Some(camera),
            pose: Some(*pose),
            ground_truth_pose: Some(clip.poses[f]),
            scalars: metrics
                .iter()
                .filter_map(|(k, v)| v.map(|v| (k.to_string(), v)))
                .collect(),
        });
    }
    let stats = viz.finish().map_err(viz_err)?;
    tracing::info!("rerun: {} frames of {} logged", stats.logged, clip.key);
    Ok(())
}
