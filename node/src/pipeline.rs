//! The per-stream perception pipeline, shared by the live node and offline mode: takes a
//! camera frame and its flow checked, decoded and resized to the model's input by
//! [`prepare`](crate::prepare) (bilinear RGB; bilinear flow with u, v scaled to the new
//! size), decides whether the recurrent state must reset, runs the network's streaming
//! step (the fast CPU path, `FastSceneFilter`, by default; burn's `SceneFilter::step` with
//! `inference: burn`), composes the trajectory and returns the outputs at the model's or
//! the input's resolution. The fast path runs the segmentation and depth decoders only when their
//! outputs are wanted; the pose, and so the recurrent state, is computed for every frame.
//!
//! The flow comes from the flow topic or is computed here from the previous camera frame
//! at the model's input size (`flow_source`; DIS from scenefilter-flow, the previous flow
//! as its initial guess); the first frame after a reset has no previous frame and runs with
//! zero flow. Which source each frame used is counted (`flow_source.*` in diagnostics).
//!
//! Nothing here panics on input: a bad camera frame is a typed [`Reject`]; a bad flow
//! image is repaired (non-finite values set to zero, another resolution of the same
//! aspect resized) or treated as missing (wrong encoding, other aspect, too many
//! non-finite values), and every case is counted by cause in [`PipelineCounters`].

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use nalgebra::Isometry3;
use scenefilter_data::pose::isometry_from_motion;
use scenefilter_data::{resize, DepthMap, FlowField};
use scenefilter_flow::{DisConfig, DisFlow, Flow, Gray};
use scenefilter_msgs::image::{Float1Image, GrayImage};
use scenefilter_msgs::sensor_msgs::Image;
use scenefilter_msgs::std_msgs::Header;
use scenefilter_net::backend::{int_tensor_to_vec, tensor_from_vec, tensor_to_vec};
use scenefilter_net::device::BackendKind;
use scenefilter_net::error::ModelError;
use scenefilter_net::{FastSceneFilter, FastState, SceneFilter, SceneFilterConfig, State};

use crate::params::{
    Backend, FlowPreset, FlowSource, Inference, MissingFlow, NodeParams, OutputSize, RuntimeParams,
    WeightsSource,
};
use crate::prepare::{prepare, PrepareConfig, PreparedFlow, PreparedFrame};
pub use crate::reject::Reject;

/// Why the recurrent state was reset before a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ResetCause {
    /// The stamp went back further than `reorder_window` (a looping bag).
    StampBackwards,
    /// More than `reset_gap` since the previous frame.
    Gap,
    /// The camera resolution changed.
    SizeChange,
    /// Asked for on the reset topic.
    Requested,
}

impl ResetCause {
    pub fn as_str(self) -> &'static str {
        match self {
            ResetCause::StampBackwards => "stamp_backwards",
            ResetCause::Gap => "gap",
            ResetCause::SizeChange => "size_change",
            ResetCause::Requested => "requested",
        }
    }
}

/// What a frame's flow was in the end.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FlowUse {
    /// The flow message, as received or repaired.
    Given,
    /// Computed from the previous camera frame.
    Internal,
    /// Zero flow: none paired, or it was unusable (the cause is counted), or no previous
    /// frame to compute it from (a stream's first frame).
    Zero,
}

impl FlowUse {
    /// The diagnostics name: `topic`, `internal` or `zero`.
    pub fn as_str(self) -> &'static str {
        match self {
            FlowUse::Given => "topic",
            FlowUse::Internal => "internal",
            FlowUse::Zero => "zero",
        }
    }
}

/// The DIS settings of a preset.
pub fn dis_config(preset: FlowPreset) -> DisConfig {
    match preset {
        FlowPreset::Ultrafast => DisConfig::ultrafast(),
        FlowPreset::Fast => DisConfig::fast(),
        FlowPreset::Medium => DisConfig::medium(),
    }
}

/// Which image outputs to build (nobody listening: skip the work).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wants {
    pub class_ids: bool,
    pub depth: bool,
}

impl Wants {
    pub const ALL: Wants = Wants {
        class_ids: true,
        depth: true,
    };
}

/// Everything a processed frame yields.
#[derive(Debug, Clone)]
pub struct FrameOutput {
    /// The input's stamp; frame id `image_frame` or the input's.
    pub header: Header,
    pub stamp_ns: i64,
    /// Camera resolution (width, height).
    pub input_size: (u32, u32),
    /// Set on the first frame after a reset.
    pub reset: Option<ResetCause>,
    pub flow: FlowUse,
    /// The flow the network ran with, planar `[2,H,W]` at the model's input size.
    pub flow_used: Option<FlowField>,
    pub class_ids: Option<GrayImage>,
    pub depth: Option<Float1Image>,
    /// Camera pose in the odom frame.
    pub pose: Isometry3<f64>,
    /// Motion since the previous frame (identity on a stream's first frame).
    pub relative: Isometry3<f64>,
    /// Seconds since the previous frame (0 on a stream's first frame).
    pub dt: f64,
    /// Frames since the last reset, this one included.
    pub frame_in_stream: u64,
    /// Time in the network's step (with the read-back of its outputs).
    pub step_time: Duration,
    /// Decode, resize and output building.
    pub other_time: Duration,
}

/// Counts by cause.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PipelineCounters {
    pub processed: u64,
    pub rejected: BTreeMap<&'static str, u64>,
    pub repaired: BTreeMap<&'static str, u64>,
    pub resets: BTreeMap<&'static str, u64>,
    /// Frames by the flow they ran with (`topic`, `internal`, `zero`).
    pub flow_sources: BTreeMap<&'static str, u64>,
    /// The flow source of the last frame processed.
    pub last_flow_source: Option<&'static str>,
}

impl PipelineCounters {
    fn bump(map: &mut BTreeMap<&'static str, u64>, key: &'static str) {
        *map.entry(key).or_insert(0) += 1;
    }
    pub fn rejected_total(&self) -> u64 {
        self.rejected.values().sum()
    }
    pub fn resets_total(&self) -> u64 {
        self.resets.values().sum()
    }
}

/// Settings of the pipeline.
#[derive(Debug, Clone, PartialEq)]
pub struct PipelineConfig {
    pub input_width: usize,
    pub input_height: usize,
    pub output_size: OutputSize,
    pub max_input_pixels: u64,
    /// Output image frame id; empty: the input's.
    pub image_frame: String,
    pub runtime: RuntimeParams,
    /// Which implementation runs the step.
    pub inference: Inference,
}

impl PipelineConfig {
    pub fn from_params(p: &NodeParams) -> Self {
        PipelineConfig {
            input_width: p.input_width,
            input_height: p.input_height,
            output_size: p.output_size,
            max_input_pixels: p.max_input_pixels,
            image_frame: p.image_frame.clone(),
            runtime: p.runtime.clone(),
            inference: p.inference,
        }
    }
}

/// Why the network could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ModelSetupError {
    #[error(
        "weights file {0} not found: pass `--weights FILE` (or -p weights:=FILE, or set \
         SCENEFILTER_WEIGHTS), or `--random-weights` to run an untrained network"
    )]
    WeightsMissing(std::path::PathBuf),
    #[error("weights {path}: {source}")]
    Load {
        path: std::path::PathBuf,
        source: ModelError,
    },
    #[error("random network: {0}")]
    Init(ModelError),
    #[error("parameter `backend`: {0}")]
    Backend(scenefilter_net::device::BackendError),
    #[error(
        "parameters `input_width`/`input_height`: {width}x{height} must be multiples of the \
         network's downsampling {factor}"
    )]
    InputSize {
        width: usize,
        height: usize,
        factor: usize,
    },
}

/// The network crate's name for the `backend` parameter.
pub fn backend_kind(backend: Backend) -> BackendKind {
    match backend {
        Backend::Cpu => BackendKind::Cpu,
        Backend::Wgpu => BackendKind::Wgpu,
        Backend::Cuda => BackendKind::Cuda,
    }
}

/// Builds the network the parameters name, on the device of `backend` (the CPU by default).
pub fn load_model(p: &NodeParams) -> Result<(SceneFilter, SceneFilterConfig), ModelSetupError> {
    let device = backend_kind(p.backend)
        .device()
        .map_err(ModelSetupError::Backend)?;
    let (model, config) = match &p.weights {
        WeightsSource::Random(which) => {
            let config = if which == "seed" {
                SceneFilterConfig::seed()
            } else {
                SceneFilterConfig::tiny(scenefilter_data::palette::NUM_CLASSES)
            };
            let model = config.init(&device).map_err(ModelSetupError::Init)?;
            (model, config)
        }
        WeightsSource::File(path) => {
            if !path.exists() {
                return Err(ModelSetupError::WeightsMissing(path.clone()));
            }
            scenefilter_net::weights::load(path, &device).map_err(|source| {
                ModelSetupError::Load {
                    path: path.clone(),
                    source,
                }
            })?
        }
    };
    let factor = config.downsampling();
    if !p.input_width.is_multiple_of(factor) || !p.input_height.is_multiple_of(factor) {
        return Err(ModelSetupError::InputSize {
            width: p.input_width,
            height: p.input_height,
            factor,
        });
    }
    Ok((model, config))
}

/// Warnings once per cause, then at most once per interval with the count in between.
#[derive(Debug)]
pub struct WarnLimiter {
    interval: Duration,
    last: BTreeMap<&'static str, (Instant, u64)>,
}

impl WarnLimiter {
    pub fn new(interval: Duration) -> Self {
        WarnLimiter {
            interval,
            last: BTreeMap::new(),
        }
    }

    /// Logs `message` for `cause` unless one was logged within the interval.
    /// Returns whether it logged.
    pub fn warn(&mut self, cause: &'static str, message: &dyn std::fmt::Display) -> bool {
        let now = Instant::now();
        match self.last.get_mut(cause) {
            Some((at, suppressed)) if now.duration_since(*at) < self.interval => {
                *suppressed += 1;
                false
            }
            Some((at, suppressed)) => {
                tracing::warn!("{message} ({suppressed} more of `{cause}` since the last warning)");
                *at = now;
                *suppressed = 0;
                true
            }
            None => {
                tracing::warn!("{message}");
                self.last.insert(cause, (now, 0));
                true
            }
        }
    }
}

/// The network and its recurrent state, on one of the two implementations.
enum Engine {
    Fast {
        net: Box<FastSceneFilter>,
        state: FastState,
    },
    Burn {
        model: Box<SceneFilter>,
        device: burn::prelude::Device,
        state: Box<State>,
    },
}

/// What one step gives back: the relative motion and the decoders' outputs when asked for.
struct StepResult {
    pose: Vec<f32>,
    class_ids: Option<Vec<u8>>,
    depth: Option<Vec<f32>>,
}

impl Engine {
    fn new(model: SceneFilter, inference: Inference) -> Engine {
        match inference {
            Inference::Fast => Engine::Fast {
                net: Box::new(FastSceneFilter::from_model(&model)),
                state: FastState::new(),
            },
            Inference::Burn => Engine::Burn {
                // The device the model was loaded on (`backend`).
                device: burn::module::Module::devices(&model)
                    .into_iter()
                    .next()
                    .unwrap_or_else(scenefilter_net::backend::default_device),
                model: Box::new(model),
                state: Box::new(State::new()),
            },
        }
    }

    fn reset(&mut self) {
        match self {
            Engine::Fast { state, .. } => state.reset(),
            Engine::Burn { state, .. } => state.reset(),
        }
    }

    /// One step on planar `frame` `[3,H,W]` and `flow` `[2,H,W]`; on error the state is
    /// left as it was.
    fn step(
        &mut self,
        frame: Vec<f32>,
        flow: Vec<f32>,
        (mh, mw): (usize, usize),
        wants: Wants,
    ) -> Result<StepResult, ModelError> {
        match self {
            Engine::Fast { net, state } => {
                let out =
                    net.step_decoding(state, &frame, &flow, mh, mw, wants.class_ids, wants.depth)?;
                Ok(StepResult {
                    pose: out.pose.to_vec(),
                    class_ids: wants.class_ids.then_some(out.class_ids),
                    depth: wants.depth.then_some(out.depth_m),
                })
            }
            Engine::Burn {
                model,
                device,
                state,
            } => {
                let frame = tensor_from_vec("frame", frame, [1, 3, mh, mw], device)?;
                let flow = tensor_from_vec("flow", flow, [1, 2, mh, mw], device)?;
                let out = model.step(state, frame, flow)?;
                let (pose, _) = tensor_to_vec(out.pose.clone());
                Ok(StepResult {
                    pose,
                    class_ids: wants.class_ids.then(|| {
                        int_tensor_to_vec(out.class_ids())
                            .0
                            .into_iter()
                            .map(|i| i.clamp(0, 255) as u8)
                            .collect()
                    }),
                    depth: wants.depth.then(|| tensor_to_vec(out.depth.clone()).0),
                })
            }
        }
    }
}

/// The model state and everything carried from frame to frame of one camera stream.
pub struct Pipeline {
    engine: Engine,
    config: PipelineConfig,
    last_stamp_ns: Option<i64>,
    last_size: Option<(u32, u32)>,
    pose: Isometry3<f64>,
    frames_in_stream: u64,
    reset_requested: Arc<AtomicBool>,
    counters: PipelineCounters,
    warnings: WarnLimiter,
    /// Grey previous frame at the model's size, for the internal flow.
    prev_gray: Option<Gray>,
    /// The previous frame's flow (the internal flow's initial guess).
    prev_flow: Option<Flow>,
    /// The last source other than zero (a switch is logged).
    flow_mode: Option<FlowUse>,
}

impl Pipeline {
    pub fn new(model: SceneFilter, config: PipelineConfig) -> Self {
        let warn_interval = Duration::from_secs(10);
        Pipeline {
            engine: Engine::new(model, config.inference),
            config,
            last_stamp_ns: None,
            last_size: None,
            pose: Isometry3::identity(),
            frames_in_stream: 0,
            reset_requested: Arc::new(AtomicBool::new(false)),
            counters: PipelineCounters::default(),
            warnings: WarnLimiter::new(warn_interval),
            prev_gray: None,
            prev_flow: None,
            flow_mode: None,
        }
    }

    pub fn with_warn_interval(mut self, interval: Duration) -> Self {
        self.warnings = WarnLimiter::new(interval);
        self
    }

    /// A flag that, once set, resets the state before the next frame.
    pub fn reset_handle(&self) -> Arc<AtomicBool> {
        self.reset_requested.clone()
    }

    pub fn set_runtime(&mut self, runtime: RuntimeParams) {
        self.config.runtime = runtime;
    }

    pub fn config(&self) -> &PipelineConfig {
        &self.config
    }

    /// The implementation running the step.
    pub fn inference(&self) -> Inference {
        match self.engine {
            Engine::Fast { .. } => Inference::Fast,
            Engine::Burn { .. } => Inference::Burn,
        }
    }

    pub fn counters(&self) -> &PipelineCounters {
        &self.counters
    }

    /// Counts a frame dropped before it reached the pipeline (e.g. by the synchroniser).
    pub fn count_reject(&mut self, cause: &'static str) {
        PipelineCounters::bump(&mut self.counters.rejected, cause);
    }

    /// What [`prepare`] needs of the settings.
    pub fn prepare_config(&self) -> PrepareConfig {
        PrepareConfig {
            input_width: self.config.input_width,
            input_height: self.config.input_height,
            max_input_pixels: self.config.max_input_pixels,
        }
    }

    /// Processes one frame; a rejected frame leaves the state as it was.
    pub fn process(
        &mut self,
        camera: &Image,
        flow: Option<&Image>,
        wants: Wants,
    ) -> Result<FrameOutput, Reject> {
        let prepared = prepare(&self.prepare_config(), &self.config.runtime, camera, flow);
        self.process_prepared(prepared, wants)
    }

    /// Processes a frame [`prepare`] made (on this thread or another); the same as
    /// [`Pipeline::process`] of the frame's images, rejections and repairs counted alike.
    pub fn process_prepared(
        &mut self,
        prepared: Result<PreparedFrame, Reject>,
        wants: Wants,
    ) -> Result<FrameOutput, Reject> {
        let result = prepared.and_then(|frame| self.step_frame(frame, wants));
        match &result {
            Ok(_) => self.counters.processed += 1,
            Err(reject) => {
                let cause = reject.cause();
                PipelineCounters::bump(&mut self.counters.rejected, cause);
                self.warnings.warn(cause, reject);
            }
        }
        result
    }

    /// Whether the state carries over to a frame at `stamp_ns` of camera size `size`: the
    /// reset it needs, if any, and the seconds since the previous frame (0 on a reset).
    fn continuity(
        &self,
        stamp_ns: i64,
        size: (u32, u32),
    ) -> Result<(Option<ResetCause>, f64), Reject> {
        let rt = &self.config.runtime;
        let Some(last) = self.last_stamp_ns else {
            let requested = self.reset_requested.load(Ordering::Acquire);
            return Ok((requested.then_some(ResetCause::Requested), 0.0));
        };
        let delta_s = (stamp_ns as i128 - last as i128) as f64 * 1e-9;
        if delta_s == 0.0 {
            return Err(Reject::DuplicateStamp { stamp_ns });
        }
        let reset = if delta_s < 0.0 {
            if -delta_s <= rt.reorder_window {
                return Err(Reject::OutOfOrder {
                    stamp_ns,
                    behind_s: -delta_s,
                });
            }
            Some(ResetCause::StampBackwards)
        } else if delta_s > rt.reset_gap {
            Some(ResetCause::Gap)
        } else if self.last_size.is_some_and(|s| s != size) {
            Some(ResetCause::SizeChange)
        } else if self.reset_requested.load(Ordering::Acquire) {
            Some(ResetCause::Requested)
        } else {
            None
        };
        Ok((reset, if reset.is_some() { 0.0 } else { delta_s }))
    }

    /// The network's step on a prepared frame, then the pose and the images at the
    /// output size.
    fn step_frame(&mut self, frame: PreparedFrame, wants: Wants) -> Result<FrameOutput, Reject> {
        let started = Instant::now();
        let stamp_ns = frame.stamp.to_nanos();
        let size = frame.input_size;
        let (reset, dt) = self.continuity(stamp_ns, size)?;
        let (mw, mh) = (self.config.input_width, self.config.input_height);
        let (flow_use, flow_field) =
            self.choose_flow(frame.flow, stamp_ns, frame.gray.as_ref(), reset.is_some())?;
        let flow_used = flow_field.clone();
        if let Some(cause) = reset {
            self.engine.reset();
            self.frames_in_stream = 0;
            if cause == ResetCause::StampBackwards {
                // A looping bag replays the same world: start the trajectory afresh.
                self.pose = Isometry3::identity();
            }
        }

        let pre_time = frame.time + started.elapsed();
        let step_started = Instant::now();
        // On error the step leaves the state as it was.
        let StepResult {
            pose: pose_values,
            class_ids: class_values,
            depth: depth_values,
        } = self
            .engine
            .step(frame.values, flow_field.data, (mh, mw), wants)
            .map_err(Reject::Model)?;
        self.remember_flow(frame.gray, &flow_used, flow_use, stamp_ns);
        let step_time = step_started.elapsed();
        // Counted once the step is done: a frame whose step fails leaves the stamp where
        // it was, so the next frame makes the same reset, and it is counted there.
        if let Some(cause) = reset {
            self.reset_requested.store(false, Ordering::Release);
            PipelineCounters::bump(&mut self.counters.resets, cause.as_str());
            tracing::info!("state reset before stamp {stamp_ns} ns: {}", cause.as_str());
        }

        let post_started = Instant::now();
        let relative = self.advance_pose(&pose_values);
        self.last_stamp_ns = Some(stamp_ns);
        self.last_size = Some(size);
        let (class_ids, depth) = self.images_at_output_size(size, class_values, depth_values);
        let frame_id = if self.config.image_frame.is_empty() {
            frame.frame_id
        } else {
            self.config.image_frame.clone()
        };
        Ok(FrameOutput {
            header: Header::new(frame.stamp, frame_id),
            stamp_ns,
            input_size: size,
            reset,
            flow: flow_use,
            flow_used: Some(flow_used),
            class_ids,
            depth,
            pose: self.pose,
            relative,
            dt,
            frame_in_stream: self.frames_in_stream,
            step_time,
            other_time: pre_time + post_started.elapsed(),
        })
    }

    /// Composes the step's motion into the trajectory (a non-finite motion counted and
    /// taken as none; a stream's first frame does not move); returns the motion.
    fn advance_pose(&mut self, pose_values: &[f32]) -> Isometry3<f64> {
        let motion: [f32; 6] = match pose_values.get(..6) {
            Some(m) if m.iter().all(|v| v.is_finite()) => [m[0], m[1], m[2], m[3], m[4], m[5]],
            _ => {
                PipelineCounters::bump(&mut self.counters.repaired, "pose_nonfinite");
                [0.0; 6]
            }
        };
        let relative = if self.frames_in_stream == 0 {
            Isometry3::identity()
        } else {
            isometry_from_motion(motion)
        };
        self.pose *= relative;
        self.frames_in_stream += 1;
        relative
    }

    /// The class ids and depth at the output size (`output_size`), from the network's.
    fn images_at_output_size(
        &self,
        input_size: (u32, u32),
        class_values: Option<Vec<u8>>,
        depth_values: Option<Vec<f32>>,
    ) -> (Option<GrayImage>, Option<Float1Image>) {
        let (mw, mh) = (self.config.input_width, self.config.input_height);
        let (ow, oh) = match self.config.output_size {
            OutputSize::Model => (mw, mh),
            OutputSize::Input => (input_size.0 as usize, input_size.1 as usize),
        };
        let class_ids = class_values.and_then(|ids| {
            let ids = resize::nearest(&ids, mw, mh, ow, oh);
            GrayImage::from_raw(ow as u32, oh as u32, ids)
        });
        let depth = depth_values.and_then(|d| {
            let d = if (ow, oh) == (mw, mh) {
                d
            } else {
                let map = DepthMap {
                    width: mw,
                    height: mh,
                    data: d,
                };
                resize::depth_aware(&map, ow, oh)
            };
            Float1Image::from_raw(ow as u32, oh as u32, d)
        });
        (class_ids, depth)
    }

    /// The frame's flow at the model's size: the topic's when it is used and usable, else
    /// computed from the previous frame (`flow_source` internal or auto), else zero.
    fn choose_flow(
        &mut self,
        given: Option<Result<PreparedFlow, &'static str>>,
        stamp_ns: i64,
        gray: Option<&Gray>,
        reset: bool,
    ) -> Result<(FlowUse, FlowField), Reject> {
        let (mw, mh) = (self.config.input_width, self.config.input_height);
        let source = self.config.runtime.flow_source;
        // flow_source may have become internal since the frame was prepared.
        let given = given.filter(|_| source != FlowSource::Internal);
        match given {
            Some(Ok(flow)) => {
                for cause in flow.repaired {
                    PipelineCounters::bump(&mut self.counters.repaired, cause);
                }
                return Ok((FlowUse::Given, flow.field));
            }
            Some(Err(cause)) => {
                PipelineCounters::bump(&mut self.counters.rejected, cause);
                self.warnings.warn(
                    cause,
                    &format_args!("flow image at stamp {stamp_ns} ns unusable: {cause}"),
                );
                if source == FlowSource::Topic
                    && self.config.runtime.missing_flow == MissingFlow::Skip
                {
                    return Err(Reject::FlowSkipped(cause));
                }
            }
            None => {}
        }
        let zero = || (FlowUse::Zero, FlowField::zeros(mh, mw));
        // The first frame after a reset has no previous frame.
        let (Some(cur), Some(prev), false) = (gray, self.prev_gray.as_ref(), reset) else {
            return Ok(zero());
        };
        let dis = DisFlow::new(dis_config(self.config.runtime.flow_preset));
        match dis.compute(prev, cur, self.prev_flow.as_ref()) {
            Ok(f) => Ok((
                FlowUse::Internal,
                FlowField {
                    width: f.width,
                    height: f.height,
                    data: f.data,
                },
            )),
            Err(e) => {
                // Both frames are at the model's size, so this names a bug, not bad input.
                PipelineCounters::bump(&mut self.counters.rejected, "flow_internal");
                self.warnings
                    .warn("flow_internal", &format_args!("internal flow: {e}"));
                Ok(zero())
            }
        }
    }

    /// After a frame's step: keeps its grey image and flow for the next frame's internal
    /// flow, counts the source, and logs when auto switches between topic and internal.
    fn remember_flow(
        &mut self,
        gray: Option<Gray>,
        used: &FlowField,
        flow_use: FlowUse,
        stamp_ns: i64,
    ) {
        let name = flow_use.as_str();
        PipelineCounters::bump(&mut self.counters.flow_sources, name);
        self.counters.last_flow_source = Some(name);
        if flow_use != FlowUse::Zero {
            let last = self.flow_mode.replace(flow_use);
            if let Some(last) = last.filter(|&l| l != flow_use) {
                tracing::info!(
                    "flow source: {} -> {name} at stamp {stamp_ns} ns",
                    last.as_str()
                );
            }
        }
        if gray.is_some() {
            self.prev_flow = (flow_use != FlowUse::Zero).then(|| Flow {
                width: used.width,
                height: used.height,
                data: used.data.clone(),
            });
            self.prev_gray = gray;
        }
    }
}
