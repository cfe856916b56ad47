//! The command line: `--ros-args -p name:=value -r from:=to --params-file F` as rclcpp
//! reads it, plus plain `--name value` flags and the offline mode's `--bag`/`--out`.

use std::path::PathBuf;

use super::names::{fully_qualified, normalise_namespace, resolve_name};
use super::typed::NodeParams;
use super::value::{specs, ParamError, ParamSet, ParamValue};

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
