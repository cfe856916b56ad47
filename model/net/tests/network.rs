//! Whole-network tests of scenefilter-net: streaming step equals the sequence forward,
//! save/load is bit-identical and refuses other configs, every parameter gets a gradient from
//! the total loss, and a tiny model overfits one generated clip.

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::{Distribution, Int};
use scenefilter_net::backend::{
    default_device, int_tensor_from_vec, tensor_from_vec, tensor_to_vec,
};
use scenefilter_net::loss::{LossConfig, Targets};
use scenefilter_net::weights;
use scenefilter_net::{CpuEngine, CpuState, SceneFilter, SceneFilterConfig, State, UpsampleMode};

fn random_clip(b: usize, t: usize, h: usize, w: usize, device: &Device) -> (Tensor<5>, Tensor<5>) {
    let frames = Tensor::random([b, t, 3, h, w], Distribution::Uniform(0.0, 1.0), device);
    let flows = Tensor::random([b, t, 2, h, w], Distribution::Uniform(-3.0, 3.0), device);
    (frames, flows)
}

fn max_abs_diff<const D: usize>(a: Tensor<D>, b: Tensor<D>) -> f32 {
    (a - b).abs().max().into_scalar::<f32>()
}

fn max_abs<const D: usize>(a: Tensor<D>) -> f32 {
    a.abs().max().into_scalar::<f32>()
}

/// Puts the BatchNorm running statistics away from their initial values by one training-mode
/// forward on an autodiff device, then returns the model in inference mode on a plain device.
fn with_trained_statistics(model: SceneFilter, device: &Device) -> SceneFilter {
    let ad = device.clone().autodiff();
    let model = model.to_device(&ad);
    let (frames, flows) = random_clip(1, 2, 32, 64, &ad);
    let _ = model.forward_sequence(frames, flows).unwrap();
    model.valid()
}

#[test]
fn stepping_through_a_clip_equals_forward_sequence() {
    let device = default_device();
    for mode in [UpsampleMode::Bilinear, UpsampleMode::TransposedConv] {
        for pretrain in [false, true] {
            let config = SceneFilterConfig::tiny(5)
                .with_upsample(mode)
                .with_pretrain(pretrain);
            let model = with_trained_statistics(config.init(&device).unwrap(), &device);
            let (b, t) = (2, 4);
            let (frames, flows) = random_clip(b, t, 32, 64, &device);
            let seq = model
                .forward_sequence(frames.clone(), flows.clone())
                .unwrap();
            let mut state = State::new();
            for i in 0..t {
                let frame = frames.clone().slice(s![.., i]).reshape([b, 3, 32, 64]);
                let flow = flows.clone().slice(s![.., i]).reshape([b, 2, 32, 64]);
                let out = model.step(&mut state, frame, flow).unwrap();
                let seg = seq
                    .segmentation
                    .clone()
                    .slice(s![.., i])
                    .reshape([b, 5, 32, 64]);
                let depth = seq.depth.clone().slice(s![.., i]).reshape([b, 1, 32, 64]);
                let pose = seq.pose.clone().slice(s![.., i]).reshape([b, 6]);
                let tol = |x: f32| 1e-4 * x.max(1.0);
                let (ds, dd, dp) = (
                    max_abs_diff(out.segmentation, seg.clone()),
                    max_abs_diff(out.depth, depth.clone()),
                    max_abs_diff(out.pose, pose.clone()),
                );
                assert!(
                    ds <= tol(max_abs(seg)),
                    "{mode:?} pretrain={pretrain} t={i}: seg {ds}"
                );
                assert!(
                    dd <= tol(max_abs(depth)),
                    "{mode:?} pretrain={pretrain} t={i}: depth {dd}"
                );
                assert!(
                    dp <= tol(max_abs(pose)),
                    "{mode:?} pretrain={pretrain} t={i}: pose {dp}"
                );
            }
            assert_eq!(state.frames_seen(), t as u64);
        }
    }
}

#[test]
fn recurrent_state_changes_outputs_and_reset_restores_a_fresh_stream() {
    let device = default_device();
    let model = SceneFilterConfig::tiny(4).init(&device).unwrap();
    let frame = Tensor::random([1, 3, 32, 64], Distribution::Default, &device);
    let flow = Tensor::zeros([1, 2, 32, 64], &device);
    let mut state = State::new();
    let first = model.step(&mut state, frame.clone(), flow.clone()).unwrap();
    let mut cloned = state.clone();
    let second = model.step(&mut state, frame.clone(), flow.clone()).unwrap();
    // The same frame again gives other outputs: the state carries memory. (Logits, since a
    // random network's depth can sit at its clamp everywhere and not move.)
    assert!(max_abs_diff(first.segmentation.clone(), second.segmentation.clone()) > 0.0);
    // A clone of the state continues identically.
    let second_from_clone = model
        .step(&mut cloned, frame.clone(), flow.clone())
        .unwrap();
    assert_eq!(
        max_abs_diff(second.depth.clone(), second_from_clone.depth),
        0.0
    );
    // Saving and loading the state continues identically too.
    let dir = std::env::temp_dir().join(format!("scenefilter-state-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("state.json");
    let mut before = state.clone();
    state.save(&path).unwrap();
    let mut loaded = State::load(&path, &device).unwrap();
    assert_eq!(loaded.frames_seen(), 2);
    let a = model
        .step(&mut before, frame.clone(), flow.clone())
        .unwrap();
    let b = model
        .step(&mut loaded, frame.clone(), flow.clone())
        .unwrap();
    assert_eq!(max_abs_diff(a.segmentation, b.segmentation), 0.0);
    std::fs::remove_dir_all(&dir).ok();
    // After a reset the stream starts over: identity pose, same outputs as the first frame.
    state.reset();
    let again = model.step(&mut state, frame, flow).unwrap();
    assert_eq!(max_abs_diff(first.depth, again.depth), 0.0);
    assert_eq!(max_abs(again.pose), 0.0);
}

#[test]
fn save_load_is_bit_identical_and_another_config_is_refused() {
    let device = default_device();
    let config = SceneFilterConfig::tiny(5);
    let model = with_trained_statistics(config.init(&device).unwrap(), &device);
    let dir = std::env::temp_dir().join(format!("scenefilter-weights-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("tiny.bpk");
    weights::save(&model, &config, &path).unwrap();
    assert!(weights::config_path_for(&path).exists());

    let (loaded, loaded_config) = weights::load(&path, &device).unwrap();
    assert_eq!(loaded_config.to_string(), config.to_string());
    let (frames, flows) = random_clip(1, 3, 32, 64, &device);
    let a = model
        .forward_sequence(frames.clone(), flows.clone())
        .unwrap();
    let b = loaded.forward_sequence(frames, flows).unwrap();
    assert_eq!(
        tensor_to_vec(a.segmentation).0,
        tensor_to_vec(b.segmentation).0
    );
    assert_eq!(tensor_to_vec(a.depth).0, tensor_to_vec(b.depth).0);
    assert_eq!(tensor_to_vec(a.pose).0, tensor_to_vec(b.pose).0);

    // Weights of a 5-class network into a 7-class one: the classifier does not fit.
    let other = SceneFilterConfig::tiny(7);
    let err = weights::load_with_config(&other, &path, &device)
        .unwrap_err()
        .to_string();
    assert!(err.contains("tiny.bpk"), "names the file: {err}");
    assert!(err.contains("classifier"), "names the tensor: {err}");

    let missing = weights::load(dir.join("absent.bpk"), &device).unwrap_err();
    assert!(missing.to_string().contains("absent"), "{missing}");
    std::fs::remove_dir_all(&dir).ok();
}

/// Collects the path of every trainable parameter without a non-zero gradient.
struct GradientCheck<'a> {
    grads: &'a burn::tensor::Gradients,
    path: Vec<String>,
    checked: usize,
    missing: Vec<String>,
}

impl ModuleVisitor for GradientCheck<'_> {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let name = self.path.join(".");
        // BatchNorm running statistics are buffers, not parameters.
        if name.ends_with("running_mean") || name.ends_with("running_var") {
            return;
        }
        self.checked += 1;
        match param.grad(self.grads) {
            Some(g) if g.clone().abs().sum().into_scalar::<f32>() > 0.0 => {}
            _ => self.missing.push(name),
        }
    }
}

/// A tiny synthetic clip: a box moving right over sky (class 0) and road (class 1); the box is
/// class 2. Depth: sky 200 m, road from 50 m (horizon) to 5 m (bottom), box 8 m. The camera moves
/// 0.5 m forward and turns 0.02 rad per frame. Returns frames, flows and targets.
fn synthetic_clip(
    t: usize,
    h: usize,
    w: usize,
    device: &Device,
) -> (Tensor<5>, Tensor<5>, Targets) {
    let mut rgb = vec![0f32; t * 3 * h * w];
    let mut flow = vec![0f32; t * 2 * h * w];
    let mut seg = vec![0i64; t * h * w];
    let mut depth = vec![0f32; t * h * w];
    let mut pose = vec![0f32; t * 6];
    let step = 4usize;
    for f in 0..t {
        let box_x = 8 + f * step;
        for y in 0..h {
            for x in 0..w {
                let in_box =
                    (h / 2 - 4..h / 2 + 6).contains(&y) && (box_x..box_x + 10).contains(&x);
                let (class, d, colour) = if in_box {
                    (2, 8.0, [0.9, 0.1, 0.1])
                } else if y < h / 2 {
                    (0, 200.0, [0.4, 0.6, 0.9])
                } else {
                    let r = (y - h / 2) as f32 / (h / 2) as f32;
                    (1, 50.0 - 45.0 * r, [0.3 + 0.2 * r, 0.3, 0.3])
                };
                let p = y * w + x;
                seg[f * h * w + p] = class;
                depth[f * h * w + p] = d;
                for c in 0..3 {
                    rgb[(f * 3 + c) * h * w + p] = colour[c];
                }
                if f > 0 && in_box {
                    flow[(f * 2) * h * w + p] = step as f32;
                }
            }
        }
        if f > 0 {
            pose[f * 6..f * 6 + 6].copy_from_slice(&[0.0, 0.0, 0.5, 0.0, 0.02, 0.0]);
        }
    }
    let frames = tensor_from_vec("frames", rgb, [1, t, 3, h, w], device).unwrap();
    let flows = tensor_from_vec("flows", flow, [1, t, 2, h, w], device).unwrap();
    let targets = Targets {
        segmentation: int_tensor_from_vec("seg", seg, [1, t, h, w], device).unwrap(),
        depth: tensor_from_vec("depth", depth, [1, t, 1, h, w], device).unwrap(),
        pose: tensor_from_vec("pose", pose, [1, t, 6], device).unwrap(),
    };
    (frames, flows, targets)
}

#[test]
fn every_parameter_receives_a_gradient_from_the_total_loss() {
    let device = default_device().autodiff();
    for mode in [UpsampleMode::Bilinear, UpsampleMode::TransposedConv] {
        let model = SceneFilterConfig::tiny(3)
            .with_upsample(mode)
            .init(&device)
            .unwrap();
        let (frames, _, targets) = synthetic_clip(3, 32, 64, &device);
        // Random flow so that the flow channels of the motion conv see non-zero input.
        let flows = Tensor::random([1, 3, 2, 32, 64], Distribution::Uniform(-2.0, 2.0), &device);
        let out = model.forward_sequence(frames, flows).unwrap();
        let losses = LossConfig::new().compute(&out, &targets).unwrap();
        let grads = losses.total.backward();
        let mut check = GradientCheck {
            grads: &grads,
            path: Vec::new(),
            checked: 0,
            missing: Vec::new(),
        };
        model.visit(&mut check);
        assert!(
            check.checked > 40,
            "visited only {} parameters",
            check.checked
        );
        assert!(
            check.missing.is_empty(),
            "{mode:?}: no gradient for {:?}",
            check.missing
        );
    }
}

#[test]
fn a_tiny_model_overfits_one_clip() {
    let device = default_device().autodiff();
    let mut model = SceneFilterConfig::tiny(3).init(&device).unwrap();
    let (frames, flows, targets) = synthetic_clip(3, 32, 64, &device);
    let loss_config = LossConfig::new();
    let mut optimizer = AdamConfig::new().init();
    let mut first = None;
    let mut last = None;
    for _ in 0..250 {
        let out = model
            .forward_sequence(frames.clone(), flows.clone())
            .unwrap();
        let losses = loss_config.compute(&out, &targets).unwrap();
        let values = losses.values();
        first.get_or_insert(values);
        last = Some(values);
        let grads = GradientsParams::from_grads(losses.total.backward(), &model);
        model = optimizer.step(3e-3, model, grads);
    }
    let (first, last) = (first.unwrap(), last.unwrap());
    eprintln!("first {first:?}\nlast  {last:?}");
    assert!(
        last.segmentation <= 0.5 * first.segmentation,
        "{first:?} -> {last:?}"
    );
    assert!(last.depth <= 0.5 * first.depth, "{first:?} -> {last:?}");
    assert!(last.pose <= 0.5 * first.pose, "{first:?} -> {last:?}");
    assert!(last.total <= 0.5 * first.total, "{first:?} -> {last:?}");
}

#[test]
fn plain_buffers_of_the_wrong_length_are_refused() {
    let device = default_device();
    let err = tensor_from_vec("frame", vec![0.0; 10], [1, 3, 2, 2], &device).unwrap_err();
    assert!(err.to_string().contains("frame"), "{err}");
    let ok = int_tensor_from_vec("ids", vec![1, 2, 3, 4], [1, 2, 2], &device).unwrap();
    let ok: Tensor<3, Int> = ok;
    assert_eq!(ok.dims(), [1, 2, 2]);
}

#[test]
fn the_cpu_engine_gives_the_outputs_of_the_burn_step() {
    let device = default_device();
    let configs = [
        SceneFilterConfig::tiny(5),
        SceneFilterConfig::tiny(5).with_upsample(UpsampleMode::TransposedConv),
        SceneFilterConfig::tiny(5).with_pretrain(true),
        SceneFilterConfig::seed(),
        SceneFilterConfig::seed().with_pretrain(true),
    ];
    for config in configs {
        let model = with_trained_statistics(config.init(&device).unwrap(), &device);
        let fast = CpuEngine::from_model(&model);
        let (h, w) = (32, 64);
        let mut state = State::new();
        let mut fast_state = CpuState::new();
        for t in 0..3 {
            let frame = Tensor::<4>::random([1, 3, h, w], Distribution::Uniform(0.0, 1.0), &device);
            let flow = Tensor::<4>::random([1, 2, h, w], Distribution::Uniform(-3.0, 3.0), &device);
            let reference = model.step(&mut state, frame.clone(), flow.clone()).unwrap();
            let out = fast
                .step(
                    &mut fast_state,
                    &tensor_to_vec(frame).0,
                    &tensor_to_vec(flow).0,
                    h,
                    w,
                )
                .unwrap();
            let compare = |name: &str, a: &[f32], b: Tensor<4>| {
                let (b, _) = tensor_to_vec(b);
                let scale = b.iter().fold(1.0f32, |m, v| m.max(v.abs()));
                let diff = a
                    .iter()
                    .zip(&b)
                    .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
                assert!(
                    diff <= 1e-4 * scale,
                    "{config} t={t} {name}: {diff} (scale {scale})"
                );
            };
            compare("logits", &out.logits, reference.segmentation.clone());
            compare("depth", &out.depth_m, reference.depth.clone());
            let (pose, _) = tensor_to_vec(reference.pose.clone());
            for (a, b) in out.pose.iter().zip(&pose) {
                assert!(
                    (a - b).abs() <= 1e-4 * b.abs().max(1.0),
                    "{config} t={t} pose {a} vs {b}"
                );
            }
            let plain = reference.to_plain();
            let agree = plain
                .class_ids
                .iter()
                .zip(&out.class_ids)
                .filter(|(a, b)| a == b)
                .count();
            assert!(
                agree as f64 >= 0.999 * plain.class_ids.len() as f64,
                "class ids differ"
            );
        }
        assert_eq!(fast_state.frames_seen(), 3);
    }
}
