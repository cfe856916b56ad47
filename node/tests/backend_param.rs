//! The `backend` parameter: cpu by default with the fast step, a GPU backend runs
//! burn's step (it implies `inference:=burn`), an unknown one is refused naming the parameter,
//! and one this build lacks fails when the network is made, naming the cargo feature.

use scenefilter_net::device::BackendKind;
use scenefilter_node::params::{Backend, CommandLine, Inference};
use scenefilter_node::pipeline::load_model;

fn params(args: &[&str]) -> Result<scenefilter_node::params::NodeParams, String> {
    CommandLine::parse(args)
        .and_then(|cl| cl.node_params())
        .map_err(|e| e.to_string())
}

#[test]
fn the_cpu_and_the_fast_step_are_the_default() {
    let p = params(&[]).unwrap();
    assert_eq!((p.backend, p.inference), (Backend::Cpu, Inference::Fast));
    let p = params(&["--ros-args", "-p", "backend:=cpu", "-p", "inference:=burn"]).unwrap();
    assert_eq!((p.backend, p.inference), (Backend::Cpu, Inference::Burn));
}

#[test]
fn a_gpu_backend_implies_the_burn_step() {
    for (name, kind) in [("wgpu", Backend::Wgpu), ("cuda", Backend::Cuda)] {
        let set = format!("backend:={name}");
        let p = params(&["--ros-args", "-p", &set]).unwrap();
        assert_eq!((p.backend, p.inference), (kind, Inference::Burn), "{name}");
        let p = params(&["--ros-args", "-p", &set, "-p", "inference:=fast"]).unwrap();
        assert_eq!(
            p.inference,
            Inference::Burn,
            "{name}: the fast step is CPU-only"
        );
    }
}

#[test]
fn unknown_or_missing_backends_are_clear_errors() {
    let err = params(&["--ros-args", "-p", "backend:=tpu"]).unwrap_err();
    assert!(err.contains("backend") && err.contains("tpu"), "{err}");
    for kind in [BackendKind::Wgpu, BackendKind::Cuda] {
        if kind.is_built() {
            continue;
        }
        let set = format!("backend:={kind}");
        let p = params(&["--random-weights", "--ros-args", "-p", &set]).unwrap();
        let err = load_model(&p).map(|_| ()).unwrap_err().to_string();
        assert!(
            err.contains("parameter `backend`") && err.contains(&format!("--features {kind}")),
            "{err}"
        );
    }
}
