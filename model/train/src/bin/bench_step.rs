//! Benchmark of the network on the default CPU backend: a streaming step (batch 1, 256x512 by
//! default) or, with `--train`, a training step on a 6-frame clip (forward, losses, backward,
//! Adam). Prints progress lines, then as its last line one JSON object:
//! `{"ms_per_frame":..,"fps":..,"params":..,"peak_rss_mb":..}` (or `"ms_per_train_step"`), plus
//! the backend and sizes.
//!
//! With `--train` the burn autodiff step and the CPU engine's step (`net::cpu::CpuTrainer`)
//! alternate on the same clip (`--burn-only` / `--cpu-only` run one of them); the JSON reports
//! both medians and `ms_per_train_step` is the CPU engine's. Peak RSS covers the whole process:
//! measure one path alone (`--cpu-only`) for its memory.
//!
//! `--backend wgpu|cuda` (a build with that feature) runs burn's path on that device instead
//! (the CPU engine runs on the CPU only): the streaming step from weights made on the CPU, then two
//! steps of the same input on the CPU and the device, whose largest absolute output difference
//! (pose, depth, logits) the JSON reports as `max_abs_diff_vs_cpu`; with `--train`, burn
//! autodiff steps on the device, then the same steps on the CPU (unless `--no-cpu-check`), the
//! largest relative loss difference as `max_rel_loss_diff_vs_cpu`.
//!
//! Run: `cargo run --release -p scenefilter-train --bin bench_step [-- --train]`.

use std::time::Instant;

use anyhow::{ensure, Context, Result};
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::Distribution;
use clap::Parser;
use scenefilter_net::agreement::{max_rel_loss_diff, step_agreement, to_device, train_losses};
use scenefilter_net::backend::{backend_name, default_device};
use scenefilter_net::cpu::{CpuTrainer, TrainClip};
use scenefilter_net::device::BackendKind;
use scenefilter_net::loss::{LossConfig, Targets};
use scenefilter_net::{CpuEngine, CpuState, SceneFilterConfig, State, UpsampleMode};

#[derive(Parser, Debug)]
#[command(about = "Time a streaming step (or a training step) of the scenefilter network")]
struct Args {
    /// Time a training step on a clip instead of a streaming step.
    #[arg(long)]
    train: bool,
    /// Input height.
    #[arg(long, default_value_t = 256)]
    height: usize,
    /// Input width.
    #[arg(long, default_value_t = 512)]
    width: usize,
    /// Frames per clip for --train.
    #[arg(long, default_value_t = 6)]
    clip: usize,
    /// Timed iterations (default: 30 steps, or 5 training steps).
    #[arg(long)]
    iters: Option<usize>,
    /// Untimed warm-up iterations.
    #[arg(long, default_value_t = 3)]
    warmup: usize,
    /// Use transposed-conv upsampling instead of bilinear.
    #[arg(long)]
    transposed: bool,
    /// Pretrain mode (recurrent filters bypassed).
    #[arg(long)]
    pretrain: bool,
    /// Time only the burn step (skip the CPU engine).
    #[arg(long)]
    burn_only: bool,
    /// Time only the CPU engine (skip the burn step, e.g. for profiling); `--fast-only` is its
    /// old name.
    #[arg(long, alias = "fast-only", conflicts_with = "burn_only")]
    cpu_only: bool,
    /// Compute backend: cpu (default), wgpu or cuda (burn's path; built with that feature).
    #[arg(long, default_value = "cpu")]
    backend: BackendKind,
    /// With a GPU backend and --train: skip the CPU run of the same steps (the loss check).
    #[arg(long)]
    no_cpu_check: bool,
}

/// What every JSON last line reports besides its own fields.
struct Common<'a> {
    params: usize,
    backend: &'a str,
    height: usize,
    width: usize,
    iters: usize,
}

impl<'a> Common<'a> {
    fn new(params: usize, backend: &'a str, (height, width): (usize, usize), iters: usize) -> Self {
        Self {
            params,
            backend,
            height,
            width,
            iters,
        }
    }
}

/// Prints `fields` and the [`Common`] ones (and the peak RSS) as the JSON last line.
fn print_json(mut fields: serde_json::Value, common: Common) {
    let line = fields
        .as_object_mut()
        .expect("bench_step prints a JSON object");
    for (key, value) in [
        ("params", serde_json::json!(common.params)),
        ("peak_rss_mb", serde_json::json!(peak_rss_mb())),
        ("backend", serde_json::json!(common.backend)),
        ("height", serde_json::json!(common.height)),
        ("width", serde_json::json!(common.width)),
        ("iters", serde_json::json!(common.iters)),
    ] {
        line.insert(key.into(), value);
    }
    println!("{fields}");
}

fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|kb| kb.parse::<f64>().ok())
        })
        .map(|kb| kb / 1024.0)
        .unwrap_or(f64::NAN)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

fn main() -> Result<()> {
    // Before any other thread allocates: the step reuses its freed buffers (allocator.rs).
    scenefilter_net::allocator::keep_freed_memory();
    let args = Args::parse();
    let (h, w) = (args.height, args.width);
    let mut config = SceneFilterConfig::seed().with_pretrain(args.pretrain);
    if args.transposed {
        config = config.with_upsample(UpsampleMode::TransposedConv);
    }
    let classes = config.num_classes();
    if !args.backend.is_cpu() {
        ensure!(
            !args.cpu_only,
            "--cpu-only runs the CPU engine, which a {} backend does not have (it runs \
             burn's step)",
            args.backend
        );
        let device = args
            .backend
            .device()
            .with_context(|| format!("opening the {} device", args.backend))?;
        return if args.train {
            gpu_train(&args, config, &device)
        } else {
            gpu_step(&args, config, &device)
        };
    }
    let device = default_device();
    let threads = std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "default".into());
    println!(
        "backend {} | {}x{} | {} | rayon threads {threads}",
        backend_name(),
        h,
        w,
        if args.train { "train" } else { "step" }
    );

    if !args.train {
        let model = config.init(&device).context("building the network")?;
        let params = model.num_params();
        let iters = args.iters.unwrap_or(30);
        ensure!(iters >= 1, "--iters must be at least 1");
        let frame = Tensor::<4>::random([1, 3, h, w], Distribution::Uniform(0.0, 1.0), &device);
        let flow = Tensor::<4>::random([1, 2, h, w], Distribution::Uniform(-2.0, 2.0), &device);
        let mut state = State::new();
        let mut times = Vec::with_capacity(iters);
        let burn_iters = if args.cpu_only {
            0
        } else {
            args.warmup + iters
        };
        for i in 0..burn_iters {
            let start = Instant::now();
            let out = model.step(&mut state, frame.clone(), flow.clone())?;
            // Reading the outputs back (class ids, depth, pose) is part of a step.
            let plain = out.to_plain();
            let ms = start.elapsed().as_secs_f64() * 1e3;
            std::hint::black_box(plain);
            if i >= args.warmup {
                times.push(ms);
            }
        }
        let burn = (!times.is_empty()).then(|| {
            let (ms, min) = (
                median(times.clone()),
                times.iter().cloned().fold(f64::INFINITY, f64::min),
            );
            println!(
                "burn step: median {ms:.1} ms, min {min:.1} ms over {iters} (after {} warm-up)",
                args.warmup
            );
            (ms, min)
        });
        // The CPU engine on the same weights and inputs, interleaved warm-up.
        let (ms, min, path, im2col_ms) = if args.burn_only {
            let (ms, min) = burn.expect("the burn step ran");
            (ms, min, "burn", None)
        } else {
            let fast = CpuEngine::from_model(&model);
            let im2col = fast.clone().with_winograd(false);
            let frame_v = scenefilter_net::backend::tensor_to_vec(frame.clone()).0;
            let flow_v = scenefilter_net::backend::tensor_to_vec(flow.clone()).0;
            // Both variants alternate step by step, so machine load hits them alike.
            let (mut fast_state, mut im2col_state) = (CpuState::new(), CpuState::new());
            let (mut fast_times, mut im2col_times) = (Vec::new(), Vec::new());
            for i in 0..args.warmup + iters {
                for (net, state, times) in [
                    (&fast, &mut fast_state, &mut fast_times),
                    (&im2col, &mut im2col_state, &mut im2col_times),
                ] {
                    let start = Instant::now();
                    let out = net.step(state, &frame_v, &flow_v, h, w)?;
                    let ms = start.elapsed().as_secs_f64() * 1e3;
                    std::hint::black_box(out);
                    if i >= args.warmup {
                        times.push(ms);
                    }
                }
            }
            let summary = |times: &[f64]| {
                let min = times.iter().cloned().fold(f64::INFINITY, f64::min);
                (median(times.to_vec()), min)
            };
            let (im2col_ms, im2col_min) = summary(&im2col_times);
            println!("cpu engine step, im2col convs: median {im2col_ms:.1} ms, min {im2col_min:.1} ms over {iters}");
            let (ms, min) = summary(&fast_times);
            println!("cpu engine step: median {ms:.1} ms, min {min:.1} ms over {iters}");
            (ms, min, "fast", Some(im2col_ms))
        };
        print_json(
            serde_json::json!({
            "ms_per_frame": ms,
            "fps": 1000.0 / ms,
            "path": path,
            "burn_ms_per_frame": burn.map(|(ms, _)| ms),
            "im2col_ms_per_frame": im2col_ms,
            "min_ms": min,
            }),
            Common::new(params, backend_name(), (h, w), iters),
        );
    } else {
        let ad = device.autodiff();
        let mut model = config.init(&ad).context("building the network")?;
        let params = model.num_params();
        let iters = args.iters.unwrap_or(5);
        ensure!(iters >= 1, "--iters must be at least 1");
        let t = args.clip;
        let frames = Tensor::<5>::random([1, t, 3, h, w], Distribution::Uniform(0.0, 1.0), &ad);
        let flows = Tensor::<5>::random([1, t, 2, h, w], Distribution::Uniform(-2.0, 2.0), &ad);
        let targets = Targets {
            segmentation: Tensor::<4>::random(
                [1, t, h, w],
                Distribution::Uniform(0.0, classes as f64),
                &ad,
            )
            .int(),
            depth: Tensor::random([1, t, 1, h, w], Distribution::Uniform(1.0, 100.0), &ad),
            pose: Tensor::random([1, t, 6], Distribution::Uniform(-0.1, 0.1), &ad),
        };
        let loss_config = LossConfig::new();
        let mut optimizer = AdamConfig::new().init();
        // The CPU engine's step on the same clip, from the same initial weights.
        let plain = |x: Tensor<5>| scenefilter_net::backend::tensor_to_vec(x).0;
        let (images_v, flows_v) = (plain(frames.clone()), plain(flows.clone()));
        let depth_v = plain(targets.depth.clone());
        let pose_v = scenefilter_net::backend::tensor_to_vec(targets.pose.clone()).0;
        let ids_v: Vec<u8> =
            scenefilter_net::backend::int_tensor_to_vec(targets.segmentation.clone())
                .0
                .into_iter()
                .map(|i| i as u8)
                .collect();
        let clip = TrainClip {
            frames: t,
            height: h,
            width: w,
            images: &images_v,
            flows: &flows_v,
            class_ids: &ids_v,
            depth: &depth_v,
            pose: &pose_v,
        };
        let mut fast = (!args.burn_only)
            .then(|| CpuTrainer::new(&model, loss_config.clone(), 1e-5))
            .transpose()?;
        let warmup = args.warmup.min(1);
        let (mut times, mut fast_times) = (Vec::with_capacity(iters), Vec::new());
        // Alternated step by step, so machine load hits both alike.
        for i in 0..warmup + iters {
            if !args.cpu_only {
                let start = Instant::now();
                let out = model.forward_sequence(frames.clone(), flows.clone())?;
                let losses = loss_config.compute(&out, &targets)?;
                let grads = GradientsParams::from_grads(losses.total.backward(), &model);
                model = optimizer.step(3e-4, model, grads);
                let total = losses.values().total;
                let ms = start.elapsed().as_secs_f64() * 1e3;
                println!("burn train step {i}: {ms:.0} ms (loss {total:.3})");
                if i >= warmup {
                    times.push(ms);
                }
            }
            if let Some(fast) = fast.as_mut() {
                let start = Instant::now();
                let total = fast.step(&clip, 3e-4)?.total;
                let ms = start.elapsed().as_secs_f64() * 1e3;
                println!("cpu engine train step {i}: {ms:.0} ms (loss {total:.3})");
                if i >= warmup {
                    fast_times.push(ms);
                }
            }
        }
        let burn_ms = (!times.is_empty()).then(|| median(times));
        let fast_ms = (!fast_times.is_empty()).then(|| median(fast_times));
        print_json(
            serde_json::json!({
            "ms_per_train_step": fast_ms.or(burn_ms),
            "path": if fast_ms.is_some() { "fast" } else { "burn" },
            "fast_ms_per_train_step": fast_ms,
            "burn_ms_per_train_step": burn_ms,
            "clip_frames": t,
            }),
            Common::new(params, backend_name(), (h, w), iters),
        );
    }
    Ok(())
}

/// A random clip `[1,T,3,H,W]` / `[1,T,2,H,W]` with random targets, on `device`.
fn random_clip(
    t: usize,
    h: usize,
    w: usize,
    classes: usize,
    device: &Device,
) -> (Tensor<5>, Tensor<5>, Targets) {
    let frames = Tensor::<5>::random([1, t, 3, h, w], Distribution::Uniform(0.0, 1.0), device);
    let flows = Tensor::<5>::random([1, t, 2, h, w], Distribution::Uniform(-2.0, 2.0), device);
    let targets = Targets {
        segmentation: Tensor::<4>::random(
            [1, t, h, w],
            Distribution::Uniform(0.0, classes as f64),
            device,
        )
        .int(),
        depth: Tensor::random([1, t, 1, h, w], Distribution::Uniform(1.0, 100.0), device),
        pose: Tensor::random([1, t, 6], Distribution::Uniform(-0.1, 0.1), device),
    };
    (frames, flows, targets)
}

/// burn's streaming step on a GPU `device`, from weights made on the CPU; then two steps of
/// the same input on both, for `max_abs_diff_vs_cpu`.
fn gpu_step(args: &Args, config: SceneFilterConfig, device: &Device) -> Result<()> {
    let (h, w) = (args.height, args.width);
    let backend = args.backend;
    println!("backend {backend} | {h}x{w} | step | device {device:?}");
    let cpu = BackendKind::Cpu.device()?;
    let model = config.init(&cpu).context("building the network")?;
    let params = model.num_params();
    let iters = args.iters.unwrap_or(30);
    ensure!(iters >= 1, "--iters must be at least 1");
    let frame = Tensor::<4>::random([1, 3, h, w], Distribution::Uniform(0.0, 1.0), &cpu);
    let flow = Tensor::<4>::random([1, 2, h, w], Distribution::Uniform(-2.0, 2.0), &cpu);
    let on_device = model.clone().to_device(device);
    let (frame_d, flow_d) = (
        to_device(frame.clone(), device),
        to_device(flow.clone(), device),
    );
    let mut state = State::new();
    let mut times = Vec::with_capacity(iters);
    for i in 0..args.warmup + iters {
        let start = Instant::now();
        let out = on_device.step(&mut state, frame_d.clone(), flow_d.clone())?;
        // Reading the outputs back (class ids, depth, pose) is part of a step, and waits for
        // the device.
        let plain = out.to_plain();
        let ms = start.elapsed().as_secs_f64() * 1e3;
        std::hint::black_box(plain);
        if i == 0 {
            println!("{backend} step 0 (compiles the kernels): {ms:.0} ms");
        }
        if i >= args.warmup {
            times.push(ms);
        }
    }
    let min = times.iter().cloned().fold(f64::INFINITY, f64::min);
    let ms = median(times);
    println!(
        "{backend} burn step: median {ms:.1} ms, min {min:.1} ms over {iters} (after {} warm-up)",
        args.warmup
    );
    let started = Instant::now();
    let input = (frame, flow);
    let diffs = step_agreement(&model, device, &[input.clone(), input])?;
    let max = diffs.iter().map(|d| d.max()).fold(0.0f32, f32::max);
    println!(
        "{backend} vs cpu, same weights and input, 2 steps ({:.1} s): {diffs:?}",
        started.elapsed().as_secs_f64()
    );
    let by_output = |f: fn(&scenefilter_net::agreement::StepDiff) -> f32| {
        diffs.iter().map(f).fold(0.0f32, f32::max)
    };
    print_json(
        serde_json::json!({
        "ms_per_frame": ms,
        "fps": 1000.0 / ms,
        "device": format!("{device:?}"),
        "path": "burn",
        "max_abs_diff_vs_cpu": max,
        "max_abs_diff_vs_cpu_pose": by_output(|d| d.pose),
        "max_abs_diff_vs_cpu_depth": by_output(|d| d.depth),
        "max_abs_diff_vs_cpu_logits": by_output(|d| d.segmentation),
        "min_ms": min,
        }),
        Common::new(params, backend.name(), (h, w), iters),
    );
    Ok(())
}

/// burn autodiff training steps on a GPU `device` (forward, losses, backward, Adam), from
/// weights and a clip made on the CPU; then the same steps on the CPU for the loss check.
fn gpu_train(args: &Args, config: SceneFilterConfig, device: &Device) -> Result<()> {
    let (h, w, t) = (args.height, args.width, args.clip);
    let backend = args.backend;
    println!("backend {backend} | {h}x{w} | train, {t} frames | device {device:?}");
    let cpu = BackendKind::Cpu.device()?;
    let model = config.init(&cpu).context("building the network")?;
    let params = model.num_params();
    let iters = args.iters.unwrap_or(5);
    ensure!(iters >= 1, "--iters must be at least 1");
    let (frames, flows, targets) = random_clip(t, h, w, config.num_classes(), &cpu);
    let loss_config = LossConfig::new();
    let lr = 3e-4;
    let ad = device.clone().autodiff();
    let mut on_device = model.clone().to_device(&ad).train();
    let (frames_d, flows_d) = (
        to_device(frames.clone(), &ad),
        to_device(flows.clone(), &ad),
    );
    let targets_d = Targets {
        segmentation: Tensor::from_data(targets.segmentation.clone().into_data(), &ad),
        depth: to_device(targets.depth.clone(), &ad),
        pose: to_device(targets.pose.clone(), &ad),
    };
    let mut optimizer = AdamConfig::new().init();
    let warmup = args.warmup.min(1);
    let (mut times, mut values) = (Vec::with_capacity(iters), Vec::new());
    for i in 0..warmup + iters {
        let start = Instant::now();
        let out = on_device.forward_sequence(frames_d.clone(), flows_d.clone())?;
        let losses = loss_config.compute(&out, &targets_d)?;
        let grads = GradientsParams::from_grads(losses.total.backward(), &on_device);
        on_device = optimizer.step(lr, on_device, grads);
        // Reading the losses back waits for the device.
        let v = losses.values();
        let ms = start.elapsed().as_secs_f64() * 1e3;
        println!(
            "{backend} burn train step {i}: {ms:.0} ms (loss {:.4})",
            v.total
        );
        values.push(v);
        if i >= warmup {
            times.push(ms);
        }
    }
    let ms = median(times);
    let rel = if args.no_cpu_check {
        None
    } else {
        let started = Instant::now();
        let on_cpu = train_losses(
            &model,
            &cpu,
            &frames,
            &flows,
            &targets,
            &loss_config,
            warmup + iters,
            lr,
        )?;
        let rel = max_rel_loss_diff(&values, &on_cpu);
        println!(
            "the same {} steps on the CPU ({:.1} s): losses {:?}; max relative difference {rel:.2e}",
            on_cpu.len(),
            started.elapsed().as_secs_f64(),
            on_cpu.iter().map(|v| v.total).collect::<Vec<_>>()
        );
        Some(rel)
    };
    print_json(
        serde_json::json!({
        "ms_per_train_step": ms,
        "path": "burn",
        "burn_ms_per_train_step": ms,
        "max_rel_loss_diff_vs_cpu": rel,
        "losses": values.iter().map(|v| v.total).collect::<Vec<_>>(),
        "clip_frames": t,
        "device": format!("{device:?}"),
        }),
        Common::new(params, backend.name(), (h, w), iters),
    );
    Ok(())
}
