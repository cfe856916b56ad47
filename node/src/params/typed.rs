//! The typed, checked parameters the rest of the node reads.

use std::path::{Path, PathBuf};

use scenefilter_viz::{RerunSink, VizError};

use super::value::{ParamError, ParamSet};

/// Environment variable naming the weights file (overrides the shipped default).
pub const WEIGHTS_ENV: &str = "SCENEFILTER_WEIGHTS";

/// The shipped weights, relative to this crate: `model/weights/scenefilter_default.bpk`.
pub fn shipped_weights() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../model/weights/scenefilter_default.bpk")
}

/// What to do with a frame whose flow does not arrive in time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MissingFlow {
    /// Run the frame with zero flow.
    Zero,
    /// Drop the frame.
    Skip,
}

/// Where a frame's optical flow comes from (`flow_source` parameter).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FlowSource {
    /// The flow topic only (frames without flow: `missing_flow`).
    Topic,
    /// Computed from the previous camera frame; the flow topic is not subscribed.
    Internal,
    /// The flow topic while flow arrives, else computed.
    Auto,
}

impl FlowSource {
    pub fn as_str(self) -> &'static str {
        match self {
            FlowSource::Topic => "topic",
            FlowSource::Internal => "internal",
            FlowSource::Auto => "auto",
        }
    }

    /// Whether the flow topic is subscribed.
    pub fn uses_topic(self) -> bool {
        self != FlowSource::Internal
    }
}

/// The DIS preset of the internal flow (`flow_preset` parameter).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FlowPreset {
    Ultrafast,
    Fast,
    Medium,
}

/// Resolution of the image outputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputSize {
    Model,
    Input,
}

/// Where the network runs (`backend` parameter). The names are those of
/// `scenefilter_net::device::BackendKind`, which the pipeline opens; the parameters stay free
/// of burn so that the `params` fuzz target can compile this folder alone.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    /// burn-flex and the fast CPU path (`default`, `cpu`, `flex`).
    Cpu,
    /// burn's wgpu backend (Vulkan, Metal, DX12; lavapipe on a CPU).
    Wgpu,
    /// burn's CUDA backend.
    Cuda,
}

impl Backend {
    fn parse(name: &str) -> Option<Backend> {
        match name.trim().to_ascii_lowercase().as_str() {
            "default" | "cpu" | "flex" => Some(Backend::Cpu),
            "wgpu" => Some(Backend::Wgpu),
            "cuda" => Some(Backend::Cuda),
            _ => None,
        }
    }

    /// The name `scenefilter_net::device::BackendKind` parses.
    pub fn name(self) -> &'static str {
        match self {
            Backend::Cpu => "cpu",
            Backend::Wgpu => "wgpu",
            Backend::Cuda => "cuda",
        }
    }
}

/// Which implementation runs the network's streaming step (`inference` parameter).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Inference {
    /// `scenefilter_net::FastSceneFilter`: plain-Rust CPU kernels.
    Fast,
    /// burn's `SceneFilter::step` on the chosen backend.
    Burn,
}

impl Inference {
    pub fn as_str(self) -> &'static str {
        match self {
            Inference::Fast => "fast",
            Inference::Burn => "burn",
        }
    }
}

/// The depth output's encoding (`depth_encoding`), as REP-118 names them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DepthEncoding {
    /// `32FC1`, metres.
    Metres32F,
    /// `16UC1`, millimetres; 0 where there is no reading.
    Millimetres16U,
}

impl DepthEncoding {
    fn parse(name: &str) -> Option<DepthEncoding> {
        match name {
            "32FC1" => Some(DepthEncoding::Metres32F),
            "16UC1" => Some(DepthEncoding::Millimetres16U),
            _ => None,
        }
    }
}

/// How the camera images come: image_transport's `raw` or `compressed` transport.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageTransport {
    /// sensor_msgs/Image on `camera_topic`.
    Raw,
    /// sensor_msgs/CompressedImage (JPEG or PNG) on `camera_topic` + `/compressed`.
    Compressed,
}

impl ImageTransport {
    /// The topic the camera comes on, given the resolved `camera_topic`.
    pub fn topic(self, camera_topic: &str) -> String {
        match self {
            ImageTransport::Raw => camera_topic.to_owned(),
            ImageTransport::Compressed => {
                format!("{}/compressed", camera_topic.trim_end_matches('/'))
            }
        }
    }
}

/// Where the network comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum WeightsSource {
    File(PathBuf),
    /// A freshly initialised network: `tiny` or `seed`.
    Random(String),
}

/// The typed, checked parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeParams {
    pub weights: WeightsSource,
    /// The compute backend; a GPU one makes `inference` burn (the fast path is CPU-only).
    pub backend: Backend,
    pub inference: Inference,
    pub threads: usize,
    pub input_width: usize,
    pub input_height: usize,
    pub camera_topic: String,
    /// How the camera comes (`image_transport`).
    pub image_transport: ImageTransport,
    pub flow_topic: String,
    pub camera_info_topic: String,
    pub reset_topic: String,
    pub segmentation_topic: String,
    pub segmentation_color_topic: String,
    pub depth_topic: String,
    /// The flow the network ran with (`flow_used_topic`).
    pub flow_used_topic: String,
    pub depth_encoding: DepthEncoding,
    pub pose_topic: String,
    pub odom_topic: String,
    pub tf_topic: String,
    pub diagnostics_topic: String,
    pub odom_frame: String,
    pub camera_frame: String,
    pub image_frame: String,
    pub image_reliable: bool,
    pub image_qos_depth: usize,
    /// Seconds at least between two image outputs (`image_spacing`).
    pub image_spacing: f64,
    pub state_qos_depth: usize,
    pub input_reliable: bool,
    pub input_qos_depth: usize,
    /// `qos_overrides./TOPIC.publisher|subscription.POLICY`, by resolved topic.
    pub qos_overrides: super::qos_overrides::QosOverrides,
    pub runtime: RuntimeParams,
    pub output_size: OutputSize,
    pub use_sim_time: bool,
    /// A lifecycle node (`managed`): starts unconfigured.
    pub managed: bool,
    pub max_input_pixels: u64,
    pub diagnostics_period: f64,
    pub warn_interval: f64,
    /// Where the Rerun log goes (`rerun` parameter).
    pub rerun: RerunSink,
    /// Optional ground-truth topics (empty: not subscribed), see `crate::ground_truth`.
    pub ground_truth_segmentation_topic: String,
    pub ground_truth_depth_topic: String,
    pub ground_truth_odom_topic: String,
}

/// The parameters that may change while the node runs.
#[derive(Debug, Clone, PartialEq)]
pub struct RuntimeParams {
    pub sync_slop: f64,
    pub flow_timeout: f64,
    pub missing_flow: MissingFlow,
    pub reset_gap: f64,
    pub reorder_window: f64,
    pub publish_tf: bool,
    pub max_nonfinite_flow: f64,
    /// Where flow comes from; fixed at start (it decides the subscriptions).
    pub flow_source: FlowSource,
    /// The internal flow's preset (may change at run time).
    pub flow_preset: FlowPreset,
}

impl Default for RuntimeParams {
    fn default() -> Self {
        NodeParams::from_set(&ParamSet::default())
            .expect("the defaults are valid")
            .runtime
    }
}

fn invalid(name: &str, reason: impl Into<String>) -> ParamError {
    ParamError::Invalid {
        name: name.to_owned(),
        reason: reason.into(),
    }
}

fn non_negative(p: &ParamSet, name: &str) -> Result<f64, ParamError> {
    let v = p.f64(name);
    if v.is_finite() && v >= 0.0 {
        Ok(v)
    } else {
        Err(invalid(name, format!("{v} is not a finite number >= 0")))
    }
}

/// The (width, height) the weights at `weights` were trained at, from the training config
/// `train` saves beside them (`NAME.train.json`: `width`, `height`), if there is one.
pub fn trained_input_size(weights: &std::path::Path) -> Option<(usize, usize)> {
    let text = std::fs::read_to_string(weights.with_extension("train.json")).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    let side = |k: &str| {
        v.get(k)?
            .as_u64()
            .filter(|n| (1..=8192).contains(n))
            .map(|n| n as usize)
    };
    Some((side("width")?, side("height")?))
}

/// An input side: the parameter when set, else what the weights were trained at, else
/// `fallback`.
fn input_side(
    p: &ParamSet,
    name: &str,
    trained: Option<usize>,
    fallback: usize,
) -> Result<usize, ParamError> {
    if p.i64(name) == 0 {
        return Ok(trained.unwrap_or(fallback));
    }
    positive_int(p, name, 8192)
}

fn positive_int(p: &ParamSet, name: &str, max: i64) -> Result<usize, ParamError> {
    let v = p.i64(name);
    if (1..=max).contains(&v) {
        Ok(v as usize)
    } else {
        Err(invalid(name, format!("{v} is not in 1..={max}")))
    }
}

fn qos_reliable(p: &ParamSet, name: &str) -> Result<bool, ParamError> {
    match p.str(name).as_str() {
        "sensor_data" | "best_effort" => Ok(false),
        "reliable" => Ok(true),
        other => Err(invalid(
            name,
            format!("`{other}` is not sensor_data, best_effort or reliable"),
        )),
    }
}

impl NodeParams {
    pub fn from_set(p: &ParamSet) -> Result<NodeParams, ParamError> {
        let weights = if p.bool("random_weights") {
            let cfg = p.str("random_config");
            if cfg != "tiny" && cfg != "seed" {
                return Err(invalid(
                    "random_config",
                    format!("`{cfg}` is not tiny or seed"),
                ));
            }
            WeightsSource::Random(cfg)
        } else {
            let given = p.str("weights");
            WeightsSource::File(if !given.is_empty() {
                PathBuf::from(given)
            } else if let Some(env) = std::env::var_os(WEIGHTS_ENV).filter(|v| !v.is_empty()) {
                PathBuf::from(env)
            } else {
                shipped_weights()
            })
        };
        let trained = match &weights {
            WeightsSource::File(path) => trained_input_size(path),
            WeightsSource::Random(_) => None,
        };
        let runtime = RuntimeParams::from_set(p)?;
        let threads = p.i64("threads");
        if !(0..=1024).contains(&threads) {
            return Err(invalid("threads", format!("{threads} is not in 0..=1024")));
        }
        let period = p.f64("diagnostics_period");
        if !(period.is_finite() && period > 0.0) {
            return Err(invalid(
                "diagnostics_period",
                format!("{period} is not > 0"),
            ));
        }
        let max_pixels = p.i64("max_input_pixels");
        if max_pixels < 1 {
            return Err(invalid(
                "max_input_pixels",
                format!("{max_pixels} is not >= 1"),
            ));
        }
        let backend = Backend::parse(&p.str("backend")).ok_or_else(|| {
            invalid(
                "backend",
                format!("`{}` is not default, cpu, wgpu or cuda", p.str("backend")),
            )
        })?;
        Ok(NodeParams {
            weights,
            backend,
            inference: match p.str("inference").as_str() {
                _ if backend != Backend::Cpu => Inference::Burn,
                "fast" => Inference::Fast,
                "burn" => Inference::Burn,
                other => {
                    return Err(invalid(
                        "inference",
                        format!("`{other}` is not fast or burn"),
                    ))
                }
            },
            threads: threads as usize,
            input_width: input_side(p, "input_width", trained.map(|t| t.0), 512)?,
            input_height: input_side(p, "input_height", trained.map(|t| t.1), 256)?,
            camera_topic: p.str("camera_topic"),
            image_transport: match p.str("image_transport").as_str() {
                "raw" => ImageTransport::Raw,
                "compressed" => ImageTransport::Compressed,
                other => {
                    return Err(invalid(
                        "image_transport",
                        format!("`{other}` is not raw or compressed"),
                    ))
                }
            },
            flow_topic: p.str("flow_topic"),
            camera_info_topic: p.str("camera_info_topic"),
            reset_topic: p.str("reset_topic"),
            segmentation_topic: p.str("segmentation_topic"),
            segmentation_color_topic: p.str("segmentation_color_topic"),
            depth_topic: p.str("depth_topic"),
            flow_used_topic: p.str("flow_used_topic"),
            depth_encoding: DepthEncoding::parse(&p.str("depth_encoding")).ok_or_else(|| {
                invalid(
                    "depth_encoding",
                    format!("`{}` is not 32FC1 or 16UC1", p.str("depth_encoding")),
                )
            })?,
            pose_topic: p.str("pose_topic"),
            odom_topic: p.str("odom_topic"),
            tf_topic: p.str("tf_topic"),
            diagnostics_topic: p.str("diagnostics_topic"),
            odom_frame: p.str("odom_frame"),
            camera_frame: p.str("camera_frame"),
            image_frame: p.str("image_frame"),
            image_reliable: qos_reliable(p, "image_qos")?,
            image_qos_depth: positive_int(p, "image_qos_depth", 1000)?,
            image_spacing: non_negative(p, "image_spacing")?,
            state_qos_depth: positive_int(p, "state_qos_depth", 1000)?,
            input_reliable: qos_reliable(p, "input_qos")?,
            input_qos_depth: positive_int(p, "input_qos_depth", 1000)?,
            qos_overrides: super::qos_overrides::QosOverrides::from_set(p)?,
            runtime,
            output_size: match p.str("output_size").as_str() {
                "model" => OutputSize::Model,
                "input" => OutputSize::Input,
                other => {
                    return Err(invalid(
                        "output_size",
                        format!("`{other}` is not model or input"),
                    ))
                }
            },
            use_sim_time: p.bool("use_sim_time"),
            managed: p.bool("managed"),
            max_input_pixels: max_pixels as u64,
            diagnostics_period: period,
            warn_interval: non_negative(p, "warn_interval")?,
            rerun: p
                .str("rerun")
                .parse()
                .map_err(|e: VizError| invalid("rerun", e.to_string()))?,
            ground_truth_segmentation_topic: p.str("ground_truth_segmentation_topic"),
            ground_truth_depth_topic: p.str("ground_truth_depth_topic"),
            ground_truth_odom_topic: p.str("ground_truth_odom_topic"),
        })
    }
}

impl RuntimeParams {
    pub fn from_set(p: &ParamSet) -> Result<RuntimeParams, ParamError> {
        let fraction = non_negative(p, "max_nonfinite_flow")?;
        if fraction > 1.0 {
            return Err(invalid(
                "max_nonfinite_flow",
                format!("{fraction} is above 1"),
            ));
        }
        Ok(RuntimeParams {
            sync_slop: non_negative(p, "sync_slop")?,
            flow_timeout: non_negative(p, "flow_timeout")?,
            missing_flow: match p.str("missing_flow").as_str() {
                "zero" => MissingFlow::Zero,
                "skip" => MissingFlow::Skip,
                other => {
                    return Err(invalid(
                        "missing_flow",
                        format!("`{other}` is not zero or skip"),
                    ))
                }
            },
            reset_gap: non_negative(p, "reset_gap")?,
            reorder_window: non_negative(p, "reorder_window")?,
            publish_tf: p.bool("publish_tf"),
            max_nonfinite_flow: fraction,
            flow_source: match p.str("flow_source").as_str() {
                "topic" => FlowSource::Topic,
                "internal" => FlowSource::Internal,
                "auto" => FlowSource::Auto,
                other => {
                    return Err(invalid(
                        "flow_source",
                        format!("`{other}` is not topic, internal or auto"),
                    ))
                }
            },
            flow_preset: match p.str("flow_preset").as_str() {
                "ultrafast" => FlowPreset::Ultrafast,
                "fast" => FlowPreset::Fast,
                "medium" => FlowPreset::Medium,
                other => {
                    return Err(invalid(
                        "flow_preset",
                        format!("`{other}` is not ultrafast, fast or medium"),
                    ))
                }
            },
        })
    }
}
