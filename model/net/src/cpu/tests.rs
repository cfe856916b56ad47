//! The CPU engine's training step against burn autodiff on the same clip: losses, the gradient of
//! every parameter (relative 1e-3), the BatchNorm running statistics and the Adam update.

use std::collections::HashMap;

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;

use super::{CpuTrainer, TrainClip};
use crate::backend::{default_device, int_tensor_from_vec, tensor_from_vec, tensor_to_vec};
use crate::loss::{LossConfig, LossValues, Targets};
use crate::scene_filter::{SceneFilter, SceneFilterConfig};
use crate::upsample::UpsampleMode;

/// A clip of random values from a fixed seed.
struct OwnedClip {
    t: usize,
    h: usize,
    w: usize,
    images: Vec<f32>,
    flows: Vec<f32>,
    ids: Vec<u8>,
    depth: Vec<f32>,
    pose: Vec<f32>,
}

impl OwnedClip {
    fn random(t: usize, h: usize, w: usize, classes: usize, seed: u64) -> Self {
        let mut state = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let mut next = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 40) as f32) / (1u64 << 24) as f32
        };
        let hw = h * w;
        Self {
            t,
            h,
            w,
            images: (0..t * 3 * hw).map(|_| next()).collect(),
            flows: (0..t * 2 * hw).map(|_| 4.0 * next() - 2.0).collect(),
            ids: (0..t * hw)
                .map(|_| ((next() * classes as f32) as usize).min(classes - 1) as u8)
                .collect(),
            depth: (0..t * hw).map(|_| 1.0 + 99.0 * next()).collect(),
            pose: (0..t * 6)
                .map(|i| if i < 6 { 0.0 } else { 0.2 * next() - 0.1 })
                .collect(),
        }
    }

    fn view(&self) -> TrainClip<'_> {
        TrainClip {
            frames: self.t,
            height: self.h,
            width: self.w,
            images: &self.images,
            flows: &self.flows,
            class_ids: &self.ids,
            depth: &self.depth,
            pose: &self.pose,
        }
    }

    fn tensors(&self, device: &Device) -> (Tensor<5>, Tensor<5>, Targets) {
        let (t, h, w) = (self.t, self.h, self.w);
        let frames = tensor_from_vec("f", self.images.clone(), [1, t, 3, h, w], device).unwrap();
        let flows = tensor_from_vec("fl", self.flows.clone(), [1, t, 2, h, w], device).unwrap();
        let ids = self.ids.iter().map(|&i| i as i64).collect();
        let targets = Targets {
            segmentation: int_tensor_from_vec("s", ids, [1, t, h, w], device).unwrap(),
            depth: tensor_from_vec("d", self.depth.clone(), [1, t, 1, h, w], device).unwrap(),
            pose: tensor_from_vec("p", self.pose.clone(), [1, t, 6], device).unwrap(),
        };
        (frames, flows, targets)
    }
}

/// `config`'s network with weights drawn from a fixed seed (uniform in +-1/sqrt(fan in), as
/// burn's init, biases in +-0.1; BatchNorm as initialised), so a test does not depend on the
/// global RNG the other tests share: max pooling makes a gradient jump where two window values
/// are within rounding of each other, and a fixed draw keeps such near-ties out of the test.
fn seeded_model(config: &SceneFilterConfig, device: &Device, seed: u64) -> SceneFilter {
    let model = config.init(device).unwrap();
    let mut store = super::ParamStore::from_model(&model);
    let mut state = seed
        .wrapping_mul(2862933555777941757)
        .wrapping_add(3037000493);
    let mut next = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 40) as f32) / (1u64 << 24) as f32 * 2.0 - 1.0
    };
    for i in 0..store.names.len() {
        let name = store.names[i].clone();
        if store.is_buffer(i) || name.ends_with("gamma") || name.ends_with("beta") {
            continue;
        }
        let shape = &store.shapes[i];
        let bound = if name.ends_with("bias") {
            0.1
        } else if name.starts_with("ego_motion") || name.starts_with("camera_decoder") {
            1.0 / (shape[0] as f32).sqrt()
        } else {
            1.0 / ((store.values[i].len() / shape[0]) as f32).sqrt()
        };
        store.values[i].iter_mut().for_each(|v| *v = bound * next());
    }
    store.write_into(model)
}

/// Every float tensor's gradient (if any) and value by module path.
struct Collect<'a> {
    grads: Option<&'a burn::tensor::Gradients>,
    path: Vec<String>,
    out: HashMap<String, Option<Vec<f32>>>,
}

impl ModuleVisitor for Collect<'_> {
    fn enter_module(&mut self, name: &str, _: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _: &str, _: &str) {
        self.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let v = match self.grads {
            Some(g) => param.grad(g).map(|t| tensor_to_vec(t).0),
            None => Some(tensor_to_vec(param.val()).0),
        };
        self.out.insert(self.path.join("."), v);
    }
}

fn burn_losses_and_grads(
    model: &SceneFilter,
    clip: &OwnedClip,
    loss: &LossConfig,
    device: &Device,
) -> (LossValues, HashMap<String, Option<Vec<f32>>>) {
    let (frames, flows, targets) = clip.tensors(device);
    let out = model.forward_sequence(frames, flows).unwrap();
    let losses = loss.compute(&out, &targets).unwrap();
    let values = losses.values();
    let grads = losses.total.backward();
    let mut c = Collect {
        grads: Some(&grads),
        path: Vec::new(),
        out: HashMap::new(),
    };
    model.visit(&mut c);
    (values, c.out)
}

/// Every tensor's value by module path, the running statistics synced.
fn values_of(model: &SceneFilter) -> HashMap<String, Option<Vec<f32>>> {
    let store = super::ParamStore::from_model(model);
    store
        .names
        .into_iter()
        .zip(store.values)
        .map(|(n, v)| (n, Some(v)))
        .collect()
}

fn norm(v: &[f32]) -> f64 {
    v.iter().map(|&x| (x as f64).powi(2)).sum::<f64>().sqrt()
}

fn rel_err(a: &[f32], b: &[f32]) -> f64 {
    let diff: Vec<f32> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    norm(&diff) / norm(b).max(1e-30)
}

fn close(a: f32, b: f32, tol: f32, what: &str) {
    assert!(
        (a - b).abs() <= tol * b.abs().max(1e-6),
        "{what}: fast {a} vs burn {b}"
    );
}

fn assert_losses_equal(fast: &LossValues, burn: &LossValues) {
    close(fast.total, burn.total, 1e-4, "total loss");
    close(
        fast.segmentation,
        burn.segmentation,
        1e-4,
        "segmentation loss",
    );
    close(fast.depth, burn.depth, 1e-4, "depth loss");
    close(fast.pose, burn.pose, 1e-4, "pose loss");
}

/// The bias of a conv that a training-mode BatchNorm follows: its true gradient is zero.
fn before_batch_norm(name: &str) -> bool {
    name.starts_with("seg_decoder.stages.") && name.ends_with(".conv.bias")
}

/// Compares every gradient; returns how many tensors were compared.
fn assert_grads_equal(
    trainer: &CpuTrainer,
    fast: &[Vec<f32>],
    burn: &HashMap<String, Option<Vec<f32>>>,
) -> usize {
    let store = trainer.params();
    let mut compared = 0;
    let mut report = Vec::new();
    for (i, name) in store.names.iter().enumerate() {
        if store.is_buffer(i) {
            continue;
        }
        let b = burn
            .get(name)
            .unwrap_or_else(|| panic!("burn has no tensor {name}"));
        match b {
            None => {
                assert!(!trainer.is_trained(i), "burn has no gradient for {name}");
                assert!(fast[i].iter().all(|&v| v == 0.0), "{name}");
            }
            Some(b) => {
                assert!(trainer.is_trained(i), "{name} has a burn gradient");
                // The bias of a conv followed by training-mode BatchNorm has a zero gradient
                // (the mean is subtracted): both sides are float noise, compared absolutely.
                let err = rel_err(&fast[i], b);
                let noise = before_batch_norm(name) && norm(b) < 1e-5 && norm(&fast[i]) < 1e-5;
                if !(err <= 1e-3 || noise) {
                    report.push(format!(
                        "{name}: relative error {err:.2e} (|burn| {:.3e})",
                        norm(b)
                    ));
                }
                compared += 1;
            }
        }
    }
    assert!(
        report.is_empty(),
        "gradients differ:\n{}",
        report.join("\n")
    );
    compared
}

fn check_against_burn(config: SceneFilterConfig, loss: LossConfig, h: usize, w: usize, t: usize) {
    let clip = OwnedClip::random(t, h, w, config.num_classes(), 7);
    check_clip_against_burn(config, loss, clip);
}

fn check_clip_against_burn(config: SceneFilterConfig, loss: LossConfig, clip: OwnedClip) {
    let device = default_device().autodiff();
    let model = seeded_model(&config, &device, 5);
    let mut trainer = CpuTrainer::new(&model, loss.clone(), 1e-5).unwrap();
    let (burn_values, burn_grads) = burn_losses_and_grads(&model, &clip, &loss, &device);
    let (values, grads) = trainer.forward_backward(&clip.view()).unwrap();
    assert_losses_equal(&values, &burn_values);
    let compared = assert_grads_equal(&trainer, &grads, &burn_grads);
    assert!(compared > 40, "compared only {compared} gradients");
    // Both forwards updated the BatchNorm running statistics alike.
    let burn_values = values_of(&model);
    let store = trainer.params();
    for (i, name) in store.names.iter().enumerate() {
        if store.is_buffer(i) {
            let b = burn_values[name].as_ref().unwrap();
            let err = rel_err(&store.values[i], b);
            assert!(err < 1e-5, "{name}: relative error {err:.2e}");
        }
    }
}

#[test]
fn cpu_train_gradients_equal_burn_autodiff() {
    check_against_burn(SceneFilterConfig::tiny(5), LossConfig::new(), 32, 64, 3);
}

#[test]
fn cpu_train_gradients_equal_burn_for_the_seed_config_with_and_without_pretrain() {
    // The PyTorch original's structure at full width (Winograd in every conv but the RGB one),
    // small input, over 3 frames so both recurrences carry gradients two steps back.
    for pretrain in [false, true] {
        let config = SceneFilterConfig::seed().with_pretrain(pretrain);
        check_against_burn(config, LossConfig::new(), 32, 64, 3);
    }
}

#[test]
fn cpu_train_gradients_equal_burn_in_pretrain_mode_with_all_loss_options() {
    let loss = LossConfig::new()
        .with_segmentation_weight(0.7)
        .with_depth_weight(1.3)
        .with_pose_weight(2.0)
        .with_rotation_weight(10.0)
        .with_class_weights(Some(vec![1.0, 2.0, 0.5, 3.0, 1.5]))
        .with_ignore_index(Some(4));
    check_against_burn(
        SceneFilterConfig::tiny(5).with_pretrain(true),
        loss.clone(),
        32,
        64,
        3,
    );
    check_against_burn(SceneFilterConfig::tiny(5), loss, 32, 64, 2);
}

#[test]
fn cpu_train_gradients_equal_burn_with_an_ignore_index_beyond_the_classes() {
    // The usual void label, 255: no class and no class weight of its own.
    let mut clip = OwnedClip::random(2, 32, 64, 5, 7);
    clip.ids.iter_mut().step_by(7).for_each(|id| *id = 255);
    let loss = LossConfig::new()
        .with_class_weights(Some(vec![1.0, 2.0, 0.5, 3.0, 1.5]))
        .with_ignore_index(Some(255));
    check_clip_against_burn(SceneFilterConfig::tiny(5), loss, clip);
}

#[test]
fn cpu_train_adam_steps_equal_burn_and_write_back_into_the_module() {
    let device = default_device().autodiff();
    let config = SceneFilterConfig::tiny(4);
    let mut model = seeded_model(&config, &device, 9);
    let loss = LossConfig::new();
    let clip = OwnedClip::random(3, 32, 64, 4, 11);
    let mut trainer = CpuTrainer::new(&model, loss.clone(), 1e-5).unwrap();
    let mut optimizer = AdamConfig::new().init();
    let lr = 1e-3;
    let before = values_of(&model);
    for _ in 0..3 {
        let (frames, flows, targets) = clip.tensors(&device);
        let out = model.forward_sequence(frames, flows).unwrap();
        let losses = loss.compute(&out, &targets).unwrap();
        let burn_values = losses.values();
        let grads = GradientsParams::from_grads(losses.total.backward(), &model);
        model = optimizer.step(lr, model, grads);
        let values = trainer.step(&clip.view(), lr).unwrap();
        assert_losses_equal(&values, &burn_values);
    }
    // The weights moved alike in three steps, and the BatchNorm running statistics agree.
    let burn_values = values_of(&model);
    let store = trainer.params();
    for (i, name) in store.names.iter().enumerate() {
        let b = burn_values[name].as_ref().unwrap();
        let start = before[name].as_ref().unwrap();
        let max_diff = store.values[i]
            .iter()
            .zip(b)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        // Where the true gradient is zero (the conv bias before a BatchNorm), Adam turns float
        // noise into steps of ~lr either way: those biases, and the running means that see
        // them, may part by up to 2 lr per step.
        let noise = before_batch_norm(name)
            || (name.starts_with("seg_decoder.stages.") && name.ends_with("running_mean"));
        if noise {
            assert!(max_diff < 10.0 * lr as f32, "{name}: max diff {max_diff}");
        } else if store.is_buffer(i) {
            let err = rel_err(&store.values[i], b);
            assert!(err < 1e-3, "{name}: relative error {err:.2e}");
        } else {
            // Adam's step is ~lr * sign(g) for each weight, so a weight whose gradient is float
            // noise may step either way: compare the change of each tensor in norm.
            let delta =
                |v: &[f32]| -> Vec<f32> { v.iter().zip(start).map(|(a, s)| a - s).collect() };
            let err = rel_err(&delta(&store.values[i]), &delta(b));
            assert!(err < 0.1, "{name}: the steps differ by {err:.3} (relative)");
            assert!(max_diff <= 6.0 * lr as f32, "{name}: max diff {max_diff}");
        }
    }
    // Written back into a module, the weights are the trainer's.
    let fresh = trainer.write_into(config.init(&device).unwrap());
    let written = values_of(&fresh);
    for (i, name) in store.names.iter().enumerate() {
        assert_eq!(written[name].as_ref().unwrap(), &store.values[i], "{name}");
    }
}

#[test]
fn cpu_train_refuses_transposed_upsampling_and_bad_clips() {
    let device = default_device();
    let model = SceneFilterConfig::tiny(3)
        .with_upsample(UpsampleMode::TransposedConv)
        .init(&device)
        .unwrap();
    let err = CpuTrainer::new(&model, LossConfig::new(), 1e-5).unwrap_err();
    assert!(err.to_string().contains("bilinear"), "{err}");

    let model = SceneFilterConfig::tiny(3).init(&device).unwrap();
    let mut trainer = CpuTrainer::new(&model, LossConfig::new(), 1e-5).unwrap();
    let mut clip = OwnedClip::random(2, 32, 64, 3, 1);
    clip.ids[5] = 3;
    let err = trainer.forward_backward(&clip.view()).unwrap_err();
    assert!(err.to_string().contains("targets.segmentation"), "{err}");
    let clip = OwnedClip::random(2, 30, 64, 3, 1);
    assert!(trainer.forward_backward(&clip.view()).is_err());
}
