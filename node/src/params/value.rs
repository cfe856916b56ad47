//! Parameter values as ROS 2 types them, the declared parameters with their defaults, and
//! the set of current values.

use std::collections::BTreeMap;
use std::path::PathBuf;

use super::qos_names::{parse_name, Policy};

/// A parameter value, typed as ROS 2 types them.
#[derive(Debug, Clone, PartialEq)]
pub enum ParamValue {
    Bool(bool),
    Int(i64),
    Double(f64),
    Str(String),
}

impl ParamValue {
    pub(super) fn type_name(&self) -> &'static str {
        match self {
            ParamValue::Bool(_) => "bool",
            ParamValue::Int(_) => "integer",
            ParamValue::Double(_) => "double",
            ParamValue::Str(_) => "string",
        }
    }

    /// Parses a command-line value as ROS does: as a YAML scalar.
    pub fn parse_yaml_scalar(text: &str) -> ParamValue {
        match serde_yaml::from_str::<serde_yaml::Value>(text) {
            Ok(v) => Self::from_yaml(&v).unwrap_or_else(|| ParamValue::Str(text.to_owned())),
            Err(_) => ParamValue::Str(text.to_owned()),
        }
    }

    pub(super) fn from_yaml(v: &serde_yaml::Value) -> Option<ParamValue> {
        use serde_yaml::Value;
        match v {
            Value::Bool(b) => Some(ParamValue::Bool(*b)),
            Value::Number(n) => n
                .as_i64()
                .map(ParamValue::Int)
                .or_else(|| n.as_f64().map(ParamValue::Double)),
            Value::String(s) => Some(ParamValue::Str(s.clone())),
            _ => None,
        }
    }

    /// `self` converted to the declared type of `like`, as far as ROS would accept it
    /// (an integer where a double is declared; any scalar where a string is).
    pub(super) fn coerce_to(self, like: &ParamValue) -> Option<ParamValue> {
        match (like, self) {
            (ParamValue::Bool(_), v @ ParamValue::Bool(_)) => Some(v),
            (ParamValue::Int(_), v @ ParamValue::Int(_)) => Some(v),
            (ParamValue::Double(_), v @ ParamValue::Double(_)) => Some(v),
            (ParamValue::Double(_), ParamValue::Int(i)) => Some(ParamValue::Double(i as f64)),
            (ParamValue::Str(_), v @ ParamValue::Str(_)) => Some(v),
            (ParamValue::Str(_), ParamValue::Int(i)) => Some(ParamValue::Str(i.to_string())),
            (ParamValue::Str(_), ParamValue::Double(d)) => Some(ParamValue::Str(d.to_string())),
            (ParamValue::Str(_), ParamValue::Bool(b)) => Some(ParamValue::Str(b.to_string())),
            _ => None,
        }
    }
}

impl std::fmt::Display for ParamValue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ParamValue::Bool(b) => write!(f, "{b}"),
            ParamValue::Int(i) => write!(f, "{i}"),
            ParamValue::Double(d) => write!(f, "{d}"),
            ParamValue::Str(s) => write!(f, "{s}"),
        }
    }
}

/// One declared parameter.
#[derive(Debug, Clone)]
pub struct ParamSpec {
    pub name: &'static str,
    pub default: ParamValue,
    pub doc: &'static str,
    /// Can be changed while running (ROS parameter services).
    pub runtime: bool,
}

fn spec(name: &'static str, default: ParamValue, runtime: bool, doc: &'static str) -> ParamSpec {
    ParamSpec {
        name,
        default,
        doc,
        runtime,
    }
}

/// Every parameter of the node with its default.
pub fn specs() -> Vec<ParamSpec> {
    use ParamValue::{Bool, Double, Int, Str};
    let s = |v: &str| Str(v.to_owned());
    vec![
        spec("weights", Str(String::new()), false, "weights file (.bpk, config beside it); empty: $SCENEFILTER_WEIGHTS, else the shipped model/weights/scenefilter_default.bpk"),
        spec("random_weights", Bool(false), false, "run a freshly initialised network instead of loading weights (tests, benchmarks)"),
        spec("random_config", s("tiny"), false, "network for random_weights: tiny | seed"),
        spec("backend", s("default"), false, "compute backend: default (= cpu) | cpu | wgpu | cuda (GPU backends need a build with that cargo feature, see --help, and imply inference:=burn)"),
        spec("inference", s("fast"), false, "network step: fast (plain-Rust CPU kernels, BatchNorm folded; skips the decoders nobody subscribes to) | burn (burn's SceneFilter::step on the backend; what a GPU backend runs)"),
        spec("threads", Int(0), false, "compute threads for the CPU backend (0: all cores)"),
        spec("input_width", Int(0), false, "model input width (frames are resized to it); 0: the width the weights were trained at (WEIGHTS.train.json beside them), else 512"),
        spec("input_height", Int(0), false, "model input height; 0: the height the weights were trained at, else 256"),
        spec("camera_topic", s("/camera/image_raw"), false, "sensor_msgs/Image input: rgb8, bgr8, rgba8, bgra8"),
        spec("image_transport", s("raw"), false, "camera transport, as image_transport names them: raw (sensor_msgs/Image on camera_topic) | compressed (sensor_msgs/CompressedImage, jpeg or png, on camera_topic/compressed)"),
        spec("flow_topic", s("/camera/optical_flow"), false, "sensor_msgs/Image 32FC2 flow from the previous frame, pixels"),
        spec("flow_source", s("auto"), false, "where a frame's optical flow comes from: topic (flow_topic only) | internal (computed from the previous camera frame, flow_topic not subscribed) | auto (flow_topic while flow arrives, else internal)"),
        spec("flow_preset", s("fast"), true, "internal flow's DIS preset: ultrafast | fast | medium (see model/flow/README.md)"),
        spec("camera_info_topic", s("/camera/camera_info"), false, "sensor_msgs/CameraInfo (optional)"),
        spec("reset_topic", s("~/reset"), false, "any message here resets the model state (std_msgs/Empty)"),
        spec("segmentation_topic", s("~/segmentation"), false, "mono8 class ids"),
        spec("segmentation_color_topic", s("~/segmentation/color"), false, "rgb8, CARLA palette"),
        spec("depth_topic", s("~/depth"), false, "depth image, in depth_encoding"),
        spec("flow_used_topic", s("~/optical_flow"), false, "32FC2 flow the network ran with (flow_topic's or internal), pixels of the model's input grid; built only while read"),
        spec("depth_encoding", s("32FC1"), false, "depth as REP-118 has it: 32FC1 (metres) | 16UC1 (millimetres, 0 = no reading; half the bytes)"),
        spec("pose_topic", s("~/pose"), false, "geometry_msgs/PoseStamped in odom_frame"),
        spec("odom_topic", s("~/odom"), false, "nav_msgs/Odometry odom_frame -> camera_frame"),
        spec("tf_topic", s("/tf"), false, "tf2_msgs/TFMessage"),
        spec("diagnostics_topic", s("/diagnostics"), false, "diagnostic_msgs/DiagnosticArray"),
        spec("odom_frame", s("odom"), false, "frame of the trajectory (REP-105)"),
        spec("camera_frame", s("camera_link"), false, "child frame of odometry and tf"),
        spec("image_frame", s(""), false, "frame_id of output images; empty: the input image's"),
        spec("image_qos", s("sensor_data"), false, "QoS of image outputs: sensor_data (best effort) | reliable"),
        spec("image_qos_depth", Int(5), false, "keep-last depth of image outputs"),
        spec("image_spacing", Double(0.01), false, "seconds at least between two image outputs leaving the node (a frame's images back to back overflow a same-host reader's 212 KB socket buffer)"),
        spec("state_qos_depth", Int(10), false, "keep-last depth of pose, odom, tf (reliable)"),
        spec("input_qos", s("sensor_data"), false, "QoS of the subscriptions: sensor_data (best effort, matches any publisher) | reliable"),
        spec("input_qos_depth", Int(10), false, "keep-last depth of the subscriptions"),
        spec("sync_slop", Double(0.005), true, "camera and flow stamps closer than this (s) are a pair"),
        spec("flow_timeout", Double(0.1), true, "wait at most this long (s) for a frame's flow"),
        spec("missing_flow", s("zero"), true, "a frame without flow: zero (run with zero flow) | skip"),
        spec("reset_gap", Double(1.0), true, "reset the state when stamps jump forward by more (s)"),
        spec("reorder_window", Double(0.25), true, "a stamp this much (s) or less before the last one is rejected as out of order; further back resets (a looping bag)"),
        spec("output_size", s("model"), false, "resolution of image outputs: model | input"),
        spec("publish_tf", Bool(true), true, "publish odom_frame -> camera_frame on tf_topic"),
        spec("use_sim_time", Bool(false), false, "stamp diagnostics with /clock time"),
        spec("managed", Bool(false), false, "a managed (lifecycle) node: starts unconfigured; ~/change_state configures (loads the weights, subscribes, creates the publishers), activates (publishes), deactivates, cleans up, shuts down"),
        spec("max_input_pixels", Int(16_777_216), false, "larger frames are rejected"),
        spec("max_nonfinite_flow", Double(0.25), true, "flow with a larger fraction of NaN/inf is rejected; less is repaired (set to zero)"),
        spec("diagnostics_period", Double(1.0), false, "seconds between /diagnostics messages"),
        spec("warn_interval", Double(10.0), false, "seconds between repeated warnings of one cause"),
        spec("rerun", s("off"), false, "Rerun logging: off | save:PATH.rrd | connect[:URL] (built with the rerun feature)"),
        spec("ground_truth_segmentation_topic", s(""), false, "optional mono8 ground-truth class ids, paired by stamp: per-frame mIoU in the Rerun log; empty: off"),
        spec("ground_truth_depth_topic", s(""), false, "optional 32FC1 ground-truth depth (m): per-frame AbsRel; empty: off"),
        spec("ground_truth_odom_topic", s(""), false, "optional nav_msgs/Odometry ground-truth camera pose: per-frame position error; empty: off"),
    ]
}

/// A command line or parameter file that cannot be applied.
#[derive(Debug, thiserror::Error)]
pub enum ParamError {
    #[error("parameter `{0}` is not a parameter of this node (see --help)")]
    Unknown(String),
    #[error("parameter `{name}`: expected {expected}, got `{value}`")]
    Type {
        name: String,
        expected: &'static str,
        value: String,
    },
    #[error("parameter `{name}`: {reason}")]
    Invalid { name: String, reason: String },
    #[error("command line: {0}")]
    Syntax(String),
    #[error("parameter file {path}: {reason}")]
    File { path: PathBuf, reason: String },
}

/// Current values of all declared parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamSet {
    values: BTreeMap<String, ParamValue>,
}

impl Default for ParamSet {
    fn default() -> Self {
        ParamSet {
            values: specs()
                .into_iter()
                .map(|s| (s.name.to_owned(), s.default))
                .collect(),
        }
    }
}

impl ParamSet {
    /// Sets `name` to `value` converted to its declared type.
    /// A `qos_overrides.` name is declared at its first setting (its topics are the
    /// user's).
    pub fn set(&mut self, name: &str, value: ParamValue) -> Result<(), ParamError> {
        let declared = parse_name(name).map(|(_, _, policy)| match policy {
            Policy::Depth => ParamValue::Int(0),
            _ => ParamValue::Str(String::new()),
        });
        let current = self
            .values
            .get(name)
            .or(declared.as_ref())
            .ok_or_else(|| ParamError::Unknown(name.to_owned()))?;
        let expected = current.type_name();
        let shown = value.to_string();
        let value = value.coerce_to(current).ok_or(ParamError::Type {
            name: name.to_owned(),
            expected,
            value: shown,
        })?;
        self.values.insert(name.to_owned(), value);
        Ok(())
    }

    pub fn get(&self, name: &str) -> Option<&ParamValue> {
        self.values.get(name)
    }

    pub fn iter(&self) -> impl Iterator<Item = (&String, &ParamValue)> {
        self.values.iter()
    }

    pub(super) fn str(&self, name: &str) -> String {
        match self.values.get(name) {
            Some(ParamValue::Str(s)) => s.clone(),
            other => unreachable_type(name, other),
        }
    }
    pub(super) fn f64(&self, name: &str) -> f64 {
        match self.values.get(name) {
            Some(ParamValue::Double(d)) => *d,
            other => unreachable_type(name, other),
        }
    }
    pub(super) fn i64(&self, name: &str) -> i64 {
        match self.values.get(name) {
            Some(ParamValue::Int(i)) => *i,
            other => unreachable_type(name, other),
        }
    }
    pub(super) fn bool(&self, name: &str) -> bool {
        match self.values.get(name) {
            Some(ParamValue::Bool(b)) => *b,
            other => unreachable_type(name, other),
        }
    }
}

/// The declared type always matches (every setter coerces), so a mismatch is a bug here.
fn unreachable_type(name: &str, value: Option<&ParamValue>) -> ! {
    panic!("parameter `{name}` has no value of its declared type: {value:?}")
}
