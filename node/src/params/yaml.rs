//! ROS 2 YAML parameter files: `node: {ros__parameters: ..}` blocks, nested names, and the
//! node keys with their wildcards `/**` and `*`.

use std::path::Path;

use super::value::{ParamError, ParamSet, ParamValue};

impl ParamSet {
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
