//! The perception node's parameters: their names, defaults and types; the command line
//! (`--ros-args -p name:=value -r from:=to --params-file F` as rclcpp reads them, plus
//! plain `--name value` flags), ROS 2 YAML parameter files (`node: {ros__parameters: ..}`,
//! wildcards `/**` and `*`), topic name resolution (`~/x`, relative, absolute, remaps), and
//! the typed [`NodeParams`] the rest of the node reads.
//!
//! Sources apply in command-line order over the defaults, as rclcpp applies them, so a
//! later `-p` overrides an earlier `--params-file` and vice versa.
//!
//! This file uses only serde_yaml, serde_json and `crate::viz::RerunSink` (model/src/viz.rs),
//! so that the `params` fuzz target (fuzz/src/lib.rs) compiles it without burn or DDS.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Environment variable naming the weights file (overrides the shipped default).
pub const WEIGHTS_ENV: &str = "SCENEFILTER_WEIGHTS";

/// The shipped weights, relative to this crate: `model/weights/scenefilter_default.bpk`.
pub fn shipped_weights() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../model/weights/scenefilter_default.bpk")
}

/// A parameter value, typed as ROS 2 types them.
#[derive(Debug, Clone, PartialEq)]
pub enum ParamValue {
    Bool(bool),
    Int(i64),
    Double(f64),
    Str(String),
}

impl ParamValue {
    fn type_name(&self) -> &'static str {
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

    fn from_yaml(v: &serde_yaml::Value) -> Option<ParamValue> {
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
    fn coerce_to(self, like: &ParamValue) -> Option<ParamValue> {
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
        spec("backend", s("default"), false, "compute backend: default (= cpu) | cpu | wgpu | cuda (GPU backends need a build with that feature of scenefilter-model, see --help, and imply inference:=burn)"),
        spec("inference", s("fast"), false, "network step: fast (plain-Rust CPU kernels, BatchNorm folded; skips the decoders nobody subscribes to) | burn (burn's SceneFilter::step on the backend; what a GPU backend runs)"),
        spec("threads", Int(0), false, "compute threads for the CPU backend (0: all cores)"),
        spec("input_width", Int(0), false, "model input width (frames are resized to it); 0: the width the weights were trained at (WEIGHTS.train.json beside them), else 512"),
        spec("input_height", Int(0), false, "model input height; 0: the height the weights were trained at, else 256"),
        spec("camera_topic", s("/camera/image_raw"), false, "sensor_msgs/Image input: rgb8, bgr8, rgba8, bgra8"),
        spec("image_transport", s("raw"), false, "camera transport, as image_transport names them: raw (sensor_msgs/Image on camera_topic) | compressed (sensor_msgs/CompressedImage, jpeg or png, on camera_topic/compressed)"),
        spec("flow_topic", s("/camera/optical_flow"), false, "sensor_msgs/Image 32FC2 flow from the previous frame, pixels"),
        spec("camera_info_topic", s("/camera/camera_info"), false, "sensor_msgs/CameraInfo (optional)"),
        spec("reset_topic", s("~/reset"), false, "any message here resets the model state (std_msgs/Empty)"),
        spec("segmentation_topic", s("~/segmentation"), false, "mono8 class ids"),
        spec("segmentation_color_topic", s("~/segmentation/color"), false, "rgb8, CARLA palette"),
        spec("depth_topic", s("~/depth"), false, "32FC1 depth in metres"),
        spec("pose_topic", s("~/pose"), false, "geometry_msgs/PoseStamped in odom_frame"),
        spec("odom_topic", s("~/odom"), false, "nav_msgs/Odometry odom_frame -> camera_frame"),
        spec("tf_topic", s("/tf"), false, "tf2_msgs/TFMessage"),
        spec("diagnostics_topic", s("/diagnostics"), false, "diagnostic_msgs/DiagnosticArray"),
        spec("odom_frame", s("odom"), false, "frame of the trajectory (REP-105)"),
        spec("camera_frame", s("camera_link"), false, "child frame of odometry and tf"),
        spec("image_frame", s(""), false, "frame_id of output images; empty: the input image's"),
        spec("image_qos", s("sensor_data"), false, "QoS of image outputs: sensor_data (best effort) | reliable"),
        spec("image_qos_depth", Int(5), false, "keep-last depth of image outputs"),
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
    pub fn set(&mut self, name: &str, value: ParamValue) -> Result<(), ParamError> {
        let current = self
            .values
            .get(name)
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

    fn str(&self, name: &str) -> String {
        match self.values.get(name) {
            Some(ParamValue::Str(s)) => s.clone(),
            other => unreachable_type(name, other),
        }
    }
    fn f64(&self, name: &str) -> f64 {
        match self.values.get(name) {
            Some(ParamValue::Double(d)) => *d,
            other => unreachable_type(name, other),
        }
    }
    fn i64(&self, name: &str) -> i64 {
        match self.values.get(name) {
            Some(ParamValue::Int(i)) => *i,
            other => unreachable_type(name, other),
        }
    }
    fn bool(&self, name: &str) -> bool {
        match self.values.get(name) {
            Some(ParamValue::Bool(b)) => *b,
            other => unreachable_type(name, other),
        }
    }

    /// Applies a ROS 2 YAML parameter file's entries for node `/namespace/name`.
    pub fn apply_yaml(&mut self, text: &str, path: &Path, fqn: &str) -> Result<(), ParamError> {
        let file_err = |reason: String| ParamError::File {
            path: path.to_owned(),
            reason,
        };
        let doc: serde_yaml::Value =
            serde_yaml::from_str(text).map_err(|e| file_err(e.to_string()))?;
        let mut blocks = Vec::new();
        collect_parameter_blocks(&doc, String::new(), &mut blocks).map_err(file_err)?;
        if blocks.is_empty() {
            return Err(file_err(
                "no `ros__parameters` block (expected `node_name: {ros__parameters: {..}}`)".into(),
            ));
        }
        for (key, params) in blocks {
            if !node_key_matches(&key, fqn) {
                continue;
            }
            let mut flat = Vec::new();
            flatten_params(params, String::new(), &mut flat).map_err(file_err)?;
            for (name, value) in flat {
                self.set(&name, value)
                    .map_err(|e| file_err(e.to_string()))?;
            }
        }
        Ok(())
    }
}

/// The declared type always matches (every setter coerces), so a mismatch is a bug here.
fn unreachable_type(name: &str, value: Option<&ParamValue>) -> ! {
    panic!("parameter `{name}` has no value of its declared type: {value:?}")
}

/// Finds every `ros__parameters` mapping and the node key path leading to it
/// (`ns: {node: {ros__parameters: ..}}` gives `ns/node`).
fn collect_parameter_blocks<'a>(
    value: &'a serde_yaml::Value,
    prefix: String,
    out: &mut Vec<(String, &'a serde_yaml::Mapping)>,
) -> Result<(), String> {
    let Some(map) = value.as_mapping() else {
        return Ok(());
    };
    for (k, v) in map {
        let key = k
            .as_str()
            .ok_or_else(|| format!("key {k:?} under `{prefix}` is not a string"))?;
        if key == "ros__parameters" {
            let block = v
                .as_mapping()
                .ok_or_else(|| format!("`{prefix}/ros__parameters` is not a mapping"))?;
            out.push((prefix.clone(), block));
        } else {
            let path = if prefix.is_empty() {
                key.to_owned()
            } else {
                format!(
                    "{}/{}",
                    prefix.trim_end_matches('/'),
                    key.trim_start_matches('/')
                )
            };
            collect_parameter_blocks(v, path, out)?;
        }
    }
    Ok(())
}

/// Nested parameter mappings become dotted names (`a: {b: 1}` is `a.b`).
fn flatten_params(
    map: &serde_yaml::Mapping,
    prefix: String,
    out: &mut Vec<(String, ParamValue)>,
) -> Result<(), String> {
    for (k, v) in map {
        let key = k
            .as_str()
            .ok_or_else(|| format!("parameter name {k:?} is not a string"))?;
        let name = if prefix.is_empty() {
            key.to_owned()
        } else {
            format!("{prefix}.{key}")
        };
        if let Some(inner) = v.as_mapping() {
            flatten_params(inner, name, out)?;
        } else {
            let value = ParamValue::from_yaml(v).ok_or_else(|| {
                format!("parameter `{name}`: {v:?} is not a bool, number or string")
            })?;
            out.push((name, value));
        }
    }
    Ok(())
}

/// Whether a parameter file's node key (`/**`, `scenefilter`, `/ns/scenefilter`,
/// `/**/scenefilter`, `/ns/*`) names node `fqn` (`/ns/name`). As in rclcpp, a key without
/// a namespace names the node in the root namespace; `*` is one name, `**` any number.
pub fn node_key_matches(key: &str, fqn: &str) -> bool {
    let key_parts: Vec<&str> = key.split('/').filter(|s| !s.is_empty()).collect();
    let name_parts: Vec<&str> = fqn.split('/').filter(|s| !s.is_empty()).collect();
    glob_match(&key_parts, &name_parts)
}

fn glob_match(pattern: &[&str], name: &[&str]) -> bool {
    match pattern.split_first() {
        None => name.is_empty(),
        Some((&"**", rest)) => (0..=name.len()).any(|skip| glob_match(rest, &name[skip..])),
        Some((p, rest)) => match name.split_first() {
            Some((n, name_rest)) => (*p == "*" || p == n) && glob_match(rest, name_rest),
            None => false,
        },
    }
}

/// What the command line asks for, besides parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct CommandLine {
    pub params: ParamSet,
    /// `-r from:=to` topic remaps, in order.
    pub remaps: Vec<(String, String)>,
    pub node_name: String,
    pub namespace: String,
    /// Offline mode: input bag.
    pub bag: Option<PathBuf>,
    /// Offline mode: output bag directory.
    pub out: Option<PathBuf>,
    /// Offline mode: where to write the metrics JSON (default `OUT/metrics.json`).
    pub metrics: Option<PathBuf>,
    pub help: bool,
}

/// The default node name, so `~/depth` is `/scenefilter/depth`.
pub const DEFAULT_NODE_NAME: &str = "scenefilter";

enum Source {
    Param(String, String),
    File(PathBuf),
    Flag(String, Option<String>),
}

impl CommandLine {
    /// Parses the arguments after the program name.
    pub fn parse<I, S>(args: I) -> Result<CommandLine, ParamError>
    where
        I: IntoIterator<Item = S>,
        S: AsRef<str>,
    {
        let args: Vec<String> = args.into_iter().map(|a| a.as_ref().to_owned()).collect();
        let mut sources = Vec::new();
        let mut remaps = Vec::new();
        let mut node_name = DEFAULT_NODE_NAME.to_owned();
        let mut namespace = "/".to_owned();
        let mut bag = None;
        let mut out = None;
        let mut metrics = None;
        let mut help = false;
        let mut i = 0;
        let mut in_ros_args = false;
        let next = |i: &mut usize, flag: &str| -> Result<String, ParamError> {
            *i += 1;
            args.get(*i)
                .cloned()
                .ok_or_else(|| ParamError::Syntax(format!("{flag} needs a value")))
        };
        while i < args.len() {
            let arg = args[i].as_str();
            if in_ros_args {
                match arg {
                    "--" => in_ros_args = false,
                    "--ros-args" => {}
                    "-p" | "--param" => {
                        let kv = next(&mut i, arg)?;
                        let (k, v) = split_assign(&kv, arg)?;
                        sources.push(Source::Param(k, v));
                    }
                    "-r" | "--remap" => {
                        let kv = next(&mut i, arg)?;
                        let (from, to) = split_assign(&kv, arg)?;
                        // `node:from:=to` applies to one node only.
                        let from = match from.split_once(':') {
                            Some((target, rest)) if !from.starts_with('/') => {
                                if target != node_name {
                                    i += 1;
                                    continue;
                                }
                                rest.to_owned()
                            }
                            _ => from,
                        };
                        match from.as_str() {
                            "__node" | "__name" => node_name = to,
                            "__ns" => namespace = to,
                            _ => remaps.push((from, to)),
                        }
                    }
                    "--params-file" => sources.push(Source::File(next(&mut i, arg)?.into())),
                    "--log-level" => {
                        next(&mut i, arg)?;
                    }
                    "--enable-rosout-logs" | "--disable-rosout-logs" | "--enable-stdout-logs"
                    | "--disable-stdout-logs" | "--enable-external-lib-logs"
                    | "--disable-external-lib-logs" => {}
                    other => {
                        return Err(ParamError::Syntax(format!(
                            "unknown ROS argument `{other}` (supported: -p, -r, --params-file, --log-level)"
                        )))
                    }
                }
            } else {
                match arg {
                    "--ros-args" => in_ros_args = true,
                    "-h" | "--help" => help = true,
                    "--bag" => bag = Some(PathBuf::from(next(&mut i, arg)?)),
                    "--out" => out = Some(PathBuf::from(next(&mut i, arg)?)),
                    "--metrics" => metrics = Some(PathBuf::from(next(&mut i, arg)?)),
                    "--params-file" => sources.push(Source::File(next(&mut i, arg)?.into())),
                    _ if arg.starts_with("--") => {
                        let body = &arg[2..];
                        let (name, inline) = match body.split_once('=') {
                            Some((n, v)) => (n.replace('-', "_"), Some(v.to_owned())),
                            None => (body.replace('-', "_"), None),
                        };
                        let value = match inline {
                            Some(v) => Some(v),
                            None => {
                                let is_bool = matches!(
                                    ParamSet::default().get(&name),
                                    Some(ParamValue::Bool(_))
                                );
                                let following = args.get(i + 1).map(String::as_str);
                                if is_bool {
                                    match following {
                                        Some("true") | Some("false") => {
                                            i += 1;
                                            following.map(str::to_owned)
                                        }
                                        _ => None,
                                    }
                                } else {
                                    Some(next(&mut i, arg)?)
                                }
                            }
                        };
                        sources.push(Source::Flag(name, value));
                    }
                    other => {
                        return Err(ParamError::Syntax(format!(
                            "unexpected argument `{other}` (flags are `--name value`; ROS arguments follow --ros-args)"
                        )))
                    }
                }
            }
            i += 1;
        }
        let namespace = normalise_namespace(&namespace);
        let fqn = fully_qualified(&namespace, &node_name);
        let mut params = ParamSet::default();
        for source in sources {
            match source {
                Source::Param(k, v) => params.set(&k, ParamValue::parse_yaml_scalar(&v))?,
                Source::Flag(k, v) => {
                    let value = match v {
                        Some(v) => ParamValue::parse_yaml_scalar(&v),
                        None => ParamValue::Bool(true),
                    };
                    params.set(&k, value)?
                }
                Source::File(path) => {
                    let text = std::fs::read_to_string(&path).map_err(|e| ParamError::File {
                        path: path.clone(),
                        reason: e.to_string(),
                    })?;
                    params.apply_yaml(&text, &path, &fqn)?
                }
            }
        }
        Ok(CommandLine {
            params,
            remaps,
            node_name,
            namespace,
            bag,
            out,
            metrics,
            help,
        })
    }

    /// `/namespace/name`.
    pub fn fully_qualified_name(&self) -> String {
        fully_qualified(&self.namespace, &self.node_name)
    }

    /// Resolves a topic name as rclcpp does (`~/x` under the node, relative under the
    /// namespace), then applies the first remap whose `from` matches the name as given or
    /// as resolved.
    pub fn resolve_topic(&self, name: &str) -> String {
        let resolved = resolve_name(name, &self.namespace, &self.node_name);
        for (from, to) in &self.remaps {
            if from == name || resolve_name(from, &self.namespace, &self.node_name) == resolved {
                return resolve_name(to, &self.namespace, &self.node_name);
            }
        }
        resolved
    }

    /// The typed parameters.
    pub fn node_params(&self) -> Result<NodeParams, ParamError> {
        NodeParams::from_set(&self.params)
    }

    /// The `--help` text: usage, the parameter table and `compiled_backend` (the compute
    /// backends this binary was built with).
    pub fn help_text(compiled_backend: &str) -> String {
        let mut s = String::from(
            "perception_node: streaming segmentation, depth and odometry for ROS 2\n\n\
             usage: perception_node [--name value ...] [--params-file F] [--random-weights]\n\
             \x20      [--ros-args -p name:=value -r from:=to --params-file F]\n\
             \x20      perception_node --bag IN --out OUT [--metrics FILE] [params]\n\n\
             parameters (default):\n",
        );
        for p in specs() {
            let shown = match &p.default {
                ParamValue::Str(v) if v.is_empty() => "\"\"".to_owned(),
                v => v.to_string(),
            };
            s.push_str(&format!(
                "  {:<26} {:<22} {}{}\n",
                p.name,
                shown,
                p.doc,
                if p.runtime { " [runtime]" } else { "" }
            ));
        }
        s.push_str(&format!(
            "\ncompiled backends: {compiled_backend} (default: cpu)\n"
        ));
        s
    }
}

fn split_assign(kv: &str, flag: &str) -> Result<(String, String), ParamError> {
    kv.split_once(":=")
        .map(|(a, b)| (a.to_owned(), b.to_owned()))
        .filter(|(a, _)| !a.is_empty())
        .ok_or_else(|| ParamError::Syntax(format!("{flag} `{kv}`: expected name:=value")))
}

fn normalise_namespace(ns: &str) -> String {
    let trimmed = ns.trim_matches('/');
    if trimmed.is_empty() {
        "/".to_owned()
    } else {
        format!("/{trimmed}")
    }
}

fn fully_qualified(namespace: &str, name: &str) -> String {
    if namespace == "/" {
        format!("/{name}")
    } else {
        format!("{namespace}/{name}")
    }
}

/// `~/x` -> `/ns/node/x`, `x` -> `/ns/x`, `/x` -> `/x`.
pub fn resolve_name(name: &str, namespace: &str, node: &str) -> String {
    let ns = normalise_namespace(namespace);
    let join = |base: &str, rest: &str| {
        let rest = rest.trim_start_matches('/');
        if base == "/" {
            format!("/{rest}")
        } else {
            format!("{base}/{rest}")
        }
    };
    if name == "~" {
        fully_qualified(&ns, node)
    } else if let Some(rest) = name.strip_prefix("~/") {
        join(&fully_qualified(&ns, node), rest)
    } else if name.starts_with('/') {
        name.to_owned()
    } else {
        join(&ns, name)
    }
}

/// What to do with a frame whose flow does not arrive in time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MissingFlow {
    /// Run the frame with zero flow.
    Zero,
    /// Drop the frame.
    Skip,
}

/// Resolution of the image outputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputSize {
    Model,
    Input,
}

/// Which implementation runs the network's streaming step (`inference` parameter).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Inference {
    /// `scenefilter_model::net::FastSceneFilter`: plain-Rust CPU kernels.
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
    /// The compute backend (`backend`); a GPU one makes `inference` burn.
    pub backend: scenefilter_model::device::BackendKind,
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
    pub pose_topic: String,
    pub odom_topic: String,
    pub tf_topic: String,
    pub diagnostics_topic: String,
    pub odom_frame: String,
    pub camera_frame: String,
    pub image_frame: String,
    pub image_reliable: bool,
    pub image_qos_depth: usize,
    pub state_qos_depth: usize,
    pub input_reliable: bool,
    pub input_qos_depth: usize,
    pub runtime: RuntimeParams,
    pub output_size: OutputSize,
    pub use_sim_time: bool,
    pub max_input_pixels: u64,
    pub diagnostics_period: f64,
    pub warn_interval: f64,
    /// Where the Rerun log goes (`rerun` parameter).
    pub rerun: crate::viz::RerunSink,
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
        let backend: scenefilter_model::device::BackendKind =
            p.str("backend")
                .parse()
                .map_err(|e: scenefilter_model::device::BackendError| {
                    invalid("backend", e.to_string())
                })?;
        Ok(NodeParams {
            weights,
            backend,
            inference: match p.str("inference").as_str() {
                // The fast path is CPU-only: a GPU backend runs burn's step.
                _ if !backend.is_cpu() => Inference::Burn,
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
            pose_topic: p.str("pose_topic"),
            odom_topic: p.str("odom_topic"),
            tf_topic: p.str("tf_topic"),
            diagnostics_topic: p.str("diagnostics_topic"),
            odom_frame: p.str("odom_frame"),
            camera_frame: p.str("camera_frame"),
            image_frame: p.str("image_frame"),
            image_reliable: qos_reliable(p, "image_qos")?,
            image_qos_depth: positive_int(p, "image_qos_depth", 1000)?,
            state_qos_depth: positive_int(p, "state_qos_depth", 1000)?,
            input_reliable: qos_reliable(p, "input_qos")?,
            input_qos_depth: positive_int(p, "input_qos_depth", 1000)?,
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
            max_input_pixels: max_pixels as u64,
            diagnostics_period: period,
            warn_interval: non_negative(p, "warn_interval")?,
            rerun: p
                .str("rerun")
                .parse()
                .map_err(|e: crate::viz::VizError| invalid("rerun", e.to_string()))?,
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
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_documented() {
        let cl = CommandLine::parse(Vec::<String>::new()).unwrap();
        let p = cl.node_params().unwrap();
        assert_eq!(cl.fully_qualified_name(), "/scenefilter");
        assert_eq!(cl.resolve_topic(&p.depth_topic), "/scenefilter/depth");
        assert_eq!(p.runtime.missing_flow, MissingFlow::Zero);
        assert!(!p.image_reliable);
        assert!(CommandLine::help_text("ndarray").contains("sync_slop"));
        assert_eq!(p.image_transport, ImageTransport::Raw);
    }

    #[test]
    fn image_transport_names_the_camera_topic() {
        let cl = CommandLine::parse(["--image-transport", "compressed"].map(String::from)).unwrap();
        let p = cl.node_params().unwrap();
        assert_eq!(p.image_transport, ImageTransport::Compressed);
        assert_eq!(
            p.image_transport.topic(&cl.resolve_topic(&p.camera_topic)),
            "/camera/image_raw/compressed"
        );
        let bad = CommandLine::parse(["--image-transport", "theora"].map(String::from)).unwrap();
        assert!(bad.node_params().is_err());
    }

    #[test]
    fn glob_keys() {
        assert!(node_key_matches("/**", "/a/b/scenefilter"));
        assert!(node_key_matches("scenefilter", "/scenefilter"));
        assert!(!node_key_matches("scenefilter", "/ns/scenefilter"));
        assert!(node_key_matches("/ns/*", "/ns/scenefilter"));
        assert!(node_key_matches("/**/scenefilter", "/x/y/scenefilter"));
        assert!(!node_key_matches("/**/other", "/x/y/scenefilter"));
    }
}
