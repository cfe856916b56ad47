//! The network on burn's wgpu backend against the CPU (burn-flex) on the same weights and
//! input: the streaming step (`SceneFilter::step`, two steps so the recurrent state is used)
//! to 1e-3 absolute in pose, depth and logits, and three burn training steps (forward, losses,
//! backward, Adam) to 1e-3 relative in every loss.
//!
//! A separate test target built only with the `wgpu` feature (`required-features` in
//! Cargo.toml): `cargo test -p scenefilter-net --features wgpu --test gpu_agreement`. It
//! needs a wgpu adapter: without a GPU, Mesa's lavapipe (Debian `mesa-vulkan-drivers`) is one
//! on the CPU; `tests/gpu.sh` installs it and runs these. No adapter is a failure, with the
//! error naming what was looked for, unless `SCENEFILTER_GPU_TESTS_OPTIONAL=1` (then each test
//! prints why it skipped).

use burn::prelude::*;
use burn::tensor::Distribution;
use scenefilter_net::agreement::{max_rel_loss_diff, step_agreement, train_losses};
use scenefilter_net::device::BackendKind;
use scenefilter_net::loss::{LossConfig, Targets};
use scenefilter_net::{SceneFilterConfig, UpsampleMode};

const H: usize = 64;
const W: usize = 128;

/// The wgpu device, or `None` (with a message) where none exists and the run allows that.
fn wgpu() -> Option<Device> {
    match BackendKind::Wgpu.device() {
        Ok(device) => {
            if let Some(id) = device.identity() {
                eprintln!("wgpu device: {id:?}");
            }
            Some(device)
        }
        Err(e) if std::env::var("SCENEFILTER_GPU_TESTS_OPTIONAL").as_deref() == Ok("1") => {
            eprintln!("SKIPPED (SCENEFILTER_GPU_TESTS_OPTIONAL=1): {e}");
            None
        }
        Err(e) => panic!("{e}"),
    }
}

#[test]
fn the_streaming_step_on_wgpu_gives_the_cpu_outputs() {
    let Some(gpu) = wgpu() else { return };
    let cpu = BackendKind::Cpu.device().unwrap();
    cpu.seed(17);
    for (name, config) in [
        ("tiny", SceneFilterConfig::tiny(5)),
        (
            "tiny, transposed-conv upsampling",
            SceneFilterConfig::tiny(5).with_upsample(UpsampleMode::TransposedConv),
        ),
        ("small", SceneFilterConfig::small(22)),
    ] {
        let model = config.init(&cpu).unwrap();
        let inputs: Vec<_> = (0..2)
            .map(|_| {
                (
                    Tensor::<4>::random([1, 3, H, W], Distribution::Uniform(0.0, 1.0), &cpu),
                    Tensor::<4>::random([1, 2, H, W], Distribution::Uniform(-3.0, 3.0), &cpu),
                )
            })
            .collect();
        let started = std::time::Instant::now();
        let diffs = step_agreement(&model, &gpu, &inputs).unwrap();
        eprintln!(
            "{name}: {H}x{W}, 2 steps on CPU and wgpu in {:.2} s: {diffs:?}",
            started.elapsed().as_secs_f64()
        );
        for (i, d) in diffs.iter().enumerate() {
            assert!(
                d.pose <= 1e-3,
                "{name}, step {i}: pose differs by {}",
                d.pose
            );
            assert!(
                d.depth <= 1e-3,
                "{name}, step {i}: depth differs by {}",
                d.depth
            );
            assert!(
                d.segmentation <= 1e-3,
                "{name}, step {i}: logits differ by {}",
                d.segmentation
            );
        }
    }
}

#[test]
fn burn_training_steps_on_wgpu_give_the_cpu_losses() {
    let Some(gpu) = wgpu() else { return };
    let cpu = BackendKind::Cpu.device().unwrap();
    cpu.seed(18);
    let classes = 5;
    let (b, t) = (1, 3);
    let model = SceneFilterConfig::tiny(classes).init(&cpu).unwrap();
    let frames = Tensor::<5>::random([b, t, 3, H, W], Distribution::Uniform(0.0, 1.0), &cpu);
    let flows = Tensor::<5>::random([b, t, 2, H, W], Distribution::Uniform(-3.0, 3.0), &cpu);
    let targets = Targets {
        segmentation: Tensor::<4>::random(
            [b, t, H, W],
            Distribution::Uniform(0.0, classes as f64 - 1e-3),
            &cpu,
        )
        .int(),
        depth: Tensor::random([b, t, 1, H, W], Distribution::Uniform(1.0, 80.0), &cpu),
        pose: Tensor::random([b, t, 6], Distribution::Uniform(-0.1, 0.1), &cpu),
    };
    let loss = LossConfig::new();
    let (steps, lr) = (3, 1e-3);
    let started = std::time::Instant::now();
    let on_cpu = train_losses(&model, &cpu, &frames, &flows, &targets, &loss, steps, lr).unwrap();
    let cpu_s = started.elapsed().as_secs_f64();
    let started = std::time::Instant::now();
    let on_gpu = train_losses(&model, &gpu, &frames, &flows, &targets, &loss, steps, lr).unwrap();
    let gpu_s = started.elapsed().as_secs_f64();
    let rel = max_rel_loss_diff(&on_gpu, &on_cpu);
    eprintln!(
        "{steps} training steps, tiny, {t} frames at {H}x{W}: CPU {cpu_s:.2} s, wgpu {gpu_s:.2} s; \
         max relative loss difference {rel:.2e}\n  cpu:  {on_cpu:?}\n  wgpu: {on_gpu:?}"
    );
    assert!(rel <= 1e-3, "losses differ by {rel:.2e} (relative)");
    // The steps trained: the total loss moved (a step that did nothing would agree too).
    assert!(
        (on_gpu[steps - 1].total - on_gpu[0].total).abs() > 1e-4 * on_gpu[0].total.abs(),
        "the loss did not move over {steps} Adam steps: {on_gpu:?}"
    );
}
