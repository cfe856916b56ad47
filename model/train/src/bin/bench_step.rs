//! Benchmark of the network on the default CPU backend: a streaming step (batch 1, 256x512 by
//! default) or, with `--train`, a training step on a 6-frame clip (forward, losses, backward,
//! Adam). Prints progress lines, then as its last line one JSON object:
//! `{"ms_per_frame":..,"fps":..,"params":..,"peak_rss_mb":..}` (or `"ms_per_train_step"`), plus
//! the backend and sizes.
//!
//! With `--train` the burn autodiff step and the fast step (`net::fast_train`) alternate on the
//! same clip (`--burn-only` / `--fast-only` run one of them); the JSON reports both medians and
//! `ms_per_train_step` is the fast one. Peak RSS covers the whole process: measure one path
//! alone (`--fast-only`) for its memory.
//!
//! Run: `cargo run --release -p scenefilter-train --bin bench_step [-- --train]`.

use std::time::Instant;

use anyhow::{ensure, Context, Result};
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::Distribution;
use clap::Parser;
use scenefilter_net::backend::{backend_name, default_device};
use scenefilter_net::fast_train::{FastTrainer, TrainClip};
use scenefilter_net::loss::{LossConfig, Targets};
use scenefilter_net::{FastSceneFilter, FastState, SceneFilterConfig, State, UpsampleMode};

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
    /// Time only the burn step (skip the fast CPU path).
    #[arg(long)]
    burn_only: bool,
    /// Time only the fast CPU path (skip the burn step, e.g. for profiling).
    #[arg(long, conflicts_with = "burn_only")]
    fast_only: bool,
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
    let args = Args::parse();
    let (h, w) = (args.height, args.width);
    let mut config = SceneFilterConfig::seed().with_pretrain(args.pretrain);
    if args.transposed {
        config = config.with_upsample(UpsampleMode::TransposedConv);
    }
    let classes = config.num_classes();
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
        let burn_iters = if args.fast_only {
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
        // The fast CPU path (net::fast) on the same weights and inputs, interleaved warm-up.
        let (ms, min, path, im2col_ms) = if args.burn_only {
            let (ms, min) = burn.expect("the burn step ran");
            (ms, min, "burn", None)
        } else {
            let fast = FastSceneFilter::from_model(&model);
            let im2col = fast.clone().with_winograd(false);
            let frame_v = scenefilter_net::backend::tensor_to_vec(frame.clone()).0;
            let flow_v = scenefilter_net::backend::tensor_to_vec(flow.clone()).0;
            // Both variants alternate step by step, so machine load hits them alike.
            let (mut fast_state, mut im2col_state) = (FastState::new(), FastState::new());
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
            println!("fast step, im2col convs: median {im2col_ms:.1} ms, min {im2col_min:.1} ms over {iters}");
            let (ms, min) = summary(&fast_times);
            println!("fast step: median {ms:.1} ms, min {min:.1} ms over {iters}");
            (ms, min, "fast", Some(im2col_ms))
        };
        println!(
            "{}",
            serde_json::json!({
                "ms_per_frame": ms,
                "fps": 1000.0 / ms,
                "params": params,
                "peak_rss_mb": peak_rss_mb(),
                "backend": backend_name(),
                "path": path,
                "burn_ms_per_frame": burn.map(|(ms, _)| ms),
                "im2col_ms_per_frame": im2col_ms,
                "height": h,
                "width": w,
                "iters": iters,
                "min_ms": min,
            })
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
        // The fast step (net::fast_train) on the same clip, from the same initial weights.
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
            .then(|| FastTrainer::new(&model, loss_config.clone(), 1e-5))
            .transpose()?;
        let warmup = args.warmup.min(1);
        let (mut times, mut fast_times) = (Vec::with_capacity(iters), Vec::new());
        // Alternated step by step, so machine load hits both alike.
        for i in 0..warmup + iters {
            if !args.fast_only {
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
                println!("fast train step {i}: {ms:.0} ms (loss {total:.3})");
                if i >= warmup {
                    fast_times.push(ms);
                }
            }
        }
        let burn_ms = (!times.is_empty()).then(|| median(times));
        let fast_ms = (!fast_times.is_empty()).then(|| median(fast_times));
        println!(
            "{}",
            serde_json::json!({
                "ms_per_train_step": fast_ms.or(burn_ms),
                "path": if fast_ms.is_some() { "fast" } else { "burn" },
                "fast_ms_per_train_step": fast_ms,
                "burn_ms_per_train_step": burn_ms,
                "clip_frames": t,
                "params": params,
                "peak_rss_mb": peak_rss_mb(),
                "backend": backend_name(),
                "height": h,
                "width": w,
                "iters": iters,
            })
        );
    }
    Ok(())
}
