//! The node's parameters over the ROS parameter services: every parameter declared with
//! its value, and run-time changes of the runtime ones accepted into [`LiveParams`].

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use ros2_client::{NodeOptions, ParameterValue};

use crate::params::{ParamSet, ParamValue, RuntimeParams};

fn to_ros_value(v: &ParamValue) -> ParameterValue {
    match v {
        ParamValue::Bool(b) => ParameterValue::Boolean(*b),
        ParamValue::Int(i) => ParameterValue::Integer(*i),
        ParamValue::Double(d) => ParameterValue::Double(*d),
        ParamValue::Str(s) => ParameterValue::String(s.clone()),
    }
}

fn from_ros_value(v: &ParameterValue) -> Option<ParamValue> {
    match v {
        ParameterValue::Boolean(b) => Some(ParamValue::Bool(*b)),
        ParameterValue::Integer(i) => Some(ParamValue::Int(*i)),
        ParameterValue::Double(d) => Some(ParamValue::Double(*d)),
        ParameterValue::String(s) => Some(ParamValue::Str(s.clone())),
        _ => None,
    }
}

/// Run-time parameter changes: the latest accepted set and a generation number.
pub(super) struct LiveParams {
    set: Mutex<ParamSet>,
    runtime: Mutex<RuntimeParams>,
    generation: AtomicU64,
}

impl LiveParams {
    pub(super) fn new(set: &ParamSet, runtime: &RuntimeParams) -> Arc<Self> {
        Arc::new(LiveParams {
            set: Mutex::new(set.clone()),
            runtime: Mutex::new(runtime.clone()),
            generation: AtomicU64::new(0),
        })
    }

    /// Bumped at each accepted change.
    pub(super) fn generation(&self) -> u64 {
        self.generation.load(Ordering::Acquire)
    }

    /// The runtime parameters as of the last accepted change.
    pub(super) fn runtime(&self) -> RuntimeParams {
        crate::lock::lock(&self.runtime).clone()
    }
}

/// Declares every parameter and accepts run-time changes of the runtime ones.
pub(super) fn node_options(initial: &ParamSet, live: Arc<LiveParams>) -> NodeOptions {
    let runtime_names: Vec<&'static str> = crate::params::specs()
        .into_iter()
        .filter(|s| s.runtime)
        .map(|s| s.name)
        .collect();
    let mut options = NodeOptions::new().enable_rosout(false);
    for (name, value) in initial.iter() {
        if name == "use_sim_time" {
            continue; // ros2-client declares it itself
        }
        options = options.declare_parameter(name, to_ros_value(value));
    }
    options.parameter_set_action(Box::new(move |name: &str, value: &ParameterValue| {
        if name == "use_sim_time" {
            return Ok(());
        }
        let value = from_ros_value(value).ok_or_else(|| format!("`{name}`: unsupported type"))?;
        let mut set = crate::lock::lock(&live.set);
        let mut candidate = set.clone();
        candidate.set(name, value).map_err(|e| e.to_string())?;
        if candidate == *set {
            return Ok(()); // declaration, or no change
        }
        if !runtime_names.contains(&name) {
            return Err(format!(
                "parameter `{name}` is read-only while the node runs"
            ));
        }
        let runtime = RuntimeParams::from_set(&candidate).map_err(|e| e.to_string())?;
        *set = candidate;
        *crate::lock::lock(&live.runtime) = runtime;
        live.generation.fetch_add(1, Ordering::AcqRel);
        tracing::info!("parameter `{name}` changed");
        Ok(())
    }))
}
