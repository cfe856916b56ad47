//! bench_flow: the end-point error and time per frame of this crate's DIS against the
//! generator's exact flow, side by side with OpenCV's DIS on the same frames.
//!
//! Generated sequences of a test town (scenefilter-data's `synth`) at each size give frame
//! pairs with exact flow and a validity mask (points visible in both frames). Each pair's
//! flow is computed with this crate's presets, and with `--opencv PYTHON` the frames are
//! written as PNG and `bench/opencv_dis.py` runs OpenCV's presets on them (`-dis.calc(cur,
//! prev)`, the dataset's convention), writing `.flo` files read back here. EPE is averaged
//! over valid pixels and over all pixels; time is the median per frame.
//!
//! `cargo run --release -p scenefilter-flow --example bench_flow -- --opencv PYTHON`

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use clap::Parser;
use scenefilter_data::synth::{generate_sequence, SynthConfig};
use scenefilter_data::{flo, FlowField};
use scenefilter_flow::{DisConfig, DisFlow, Flow, Gray};

#[derive(Parser, Debug)]
#[command(
    about = "EPE and ms per frame of scenefilter-flow's DIS (and OpenCV's) on generated frames"
)]
struct Args {
    /// Sizes as WIDTHxHEIGHT.
    #[arg(long, value_delimiter = ',', default_value = "256x128,512x256")]
    sizes: Vec<String>,
    /// The town generated (10: the test split).
    #[arg(long, default_value_t = 10)]
    town: u32,
    #[arg(long, default_value_t = 3)]
    sequences: u32,
    /// Frames per sequence (pairs: one fewer).
    #[arg(long, default_value_t = 8)]
    frames: usize,
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Worker threads (rayon here, cv2.setNumThreads there).
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Timed repetitions of each pair (the median is reported).
    #[arg(long, default_value_t = 3)]
    reps: usize,
    /// Python with opencv-python-headless: also run OpenCV's DIS presets.
    #[arg(long)]
    opencv: Option<PathBuf>,
    /// Where the frames and OpenCV's flows go (default: a folder under the temp dir).
    #[arg(long)]
    work_dir: Option<PathBuf>,
    /// Also print one JSON line per row.
    #[arg(long)]
    json: bool,
    /// Also a row "ours custom": the medium preset with these settings changed
    /// (`patch=12,stride=6,gd=16,prop=2,finest=0,fp=5,sor=5,alpha=20,gamma=10,delta=5`).
    #[arg(long)]
    custom: Option<String>,
    /// Only the custom row of ours (tuning).
    #[arg(long)]
    only_custom: bool,
}

/// The medium preset with `key=value,...` changes.
fn custom_config(spec: &str) -> DisConfig {
    let mut c = DisConfig::medium();
    for kv in spec.split(',').filter(|s| !s.is_empty()) {
        let (k, v) = kv
            .split_once('=')
            .unwrap_or_else(|| panic!("--custom: `{kv}` is not key=value"));
        let n = || {
            v.parse::<usize>()
                .unwrap_or_else(|_| panic!("--custom {k}: `{v}`"))
        };
        let f = || {
            v.parse::<f32>()
                .unwrap_or_else(|_| panic!("--custom {k}: `{v}`"))
        };
        match k {
            "patch" => c.patch_size = n(),
            "stride" => c.patch_stride = n(),
            "gd" => c.gd_iterations = n(),
            "prop" => c.propagation_passes = n(),
            "finest" => c.finest_scale = n(),
            "fp" => c.refine.fixed_point_iterations = n(),
            "sor" => c.refine.sor_iterations = n(),
            "alpha" => c.refine.alpha = f(),
            "gamma" => c.refine.gamma = f(),
            "delta" => c.refine.delta = f(),
            other => panic!("--custom: unknown key `{other}`"),
        }
    }
    c
}

/// One frame pair with its exact flow.
struct Pair {
    prev: Gray,
    cur: Gray,
    exact: FlowField,
    valid: Vec<u8>,
    /// Where `cur` was written for OpenCV, and the pair's index there.
    dir: PathBuf,
    t: usize,
    /// The pair before it in the same sequence (for the previous-flow guess).
    follows: bool,
}

#[derive(Default)]
struct Row {
    epe_valid: Vec<f64>,
    epe_all: Vec<f64>,
    ms: Vec<f64>,
}

fn gray_of(rgb: &image::RgbImage) -> Gray {
    Gray::from_rgb8(rgb.as_raw(), rgb.width() as usize, rgb.height() as usize).expect("rgb8")
}

fn make_pairs(args: &Args, w: usize, h: usize, root: &Path) -> Vec<Pair> {
    let cfg = SynthConfig {
        width: w,
        height: h,
        frames: args.frames,
        ..SynthConfig::default()
    };
    let mut pairs = Vec::new();
    for s in 0..args.sequences {
        let seq = generate_sequence(args.town, s, args.seed, &cfg);
        let dir = root.join(format!("{w}x{h}")).join(format!("seq_{s:04}"));
        std::fs::create_dir_all(&dir).expect("work dir");
        for (t, f) in seq.frames.iter().enumerate() {
            f.rgb
                .save(dir.join(format!("img_{t:03}.png")))
                .expect("png");
            if t == 0 {
                continue;
            }
            pairs.push(Pair {
                prev: gray_of(&seq.frames[t - 1].rgb),
                cur: gray_of(&f.rgb),
                exact: f.flow.clone(),
                valid: f.flow_valid.clone(),
                dir: dir.clone(),
                t,
                follows: t > 1,
            });
        }
    }
    pairs
}

/// Mean EPE over valid pixels and over all pixels.
fn epe(data: &[f32], p: &Pair) -> (f64, f64) {
    let n = p.exact.width * p.exact.height;
    let (mut sv, mut nv, mut sa) = (0f64, 0usize, 0f64);
    for i in 0..n {
        let e = ((data[i] - p.exact.data[i]).hypot(data[n + i] - p.exact.data[n + i])) as f64;
        sa += e;
        if p.valid[i] != 0 {
            sv += e;
            nv += 1;
        }
    }
    (sv / nv.max(1) as f64, sa / n as f64)
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    if s.is_empty() {
        f64::NAN
    } else {
        s[s.len() / 2]
    }
}

fn run_ours(pairs: &[Pair], cfg: DisConfig, guided: bool, reps: usize) -> Row {
    let dis = DisFlow::new(cfg);
    let mut row = Row::default();
    let mut last: Option<Flow> = None;
    for p in pairs {
        let init = if guided && p.follows {
            last.as_ref()
        } else {
            None
        };
        let mut times = Vec::new();
        let mut flow = None;
        for _ in 0..reps.max(1) {
            let t0 = Instant::now();
            flow = Some(
                dis.compute(&p.prev, &p.cur, init)
                    .expect("same-size frames"),
            );
            times.push(t0.elapsed().as_secs_f64() * 1e3);
        }
        let flow = flow.expect("one rep");
        let (v, a) = epe(&flow.data, p);
        row.epe_valid.push(v);
        row.epe_all.push(a);
        row.ms.push(median(&times));
        last = Some(flow);
    }
    row
}

/// Runs OpenCV's presets on the written frames; their rows by preset.
fn run_opencv(python: &Path, root: &Path, pairs: &[Pair], args: &Args) -> BTreeMap<String, Row> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("bench/opencv_dis.py");
    let out = Command::new(python)
        .arg(&script)
        .arg("--root")
        .arg(root)
        .args([
            "--threads",
            &args.threads.to_string(),
            "--reps",
            &args.reps.to_string(),
        ])
        .output()
        .expect("running the OpenCV script");
    assert!(
        out.status.success(),
        "{} failed: {}",
        script.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    // One JSON line per flow: {"dir", "t", "preset", "ms"}.
    let mut ms: BTreeMap<(String, PathBuf, usize), f64> = BTreeMap::new();
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        let v: serde_json::Value = serde_json::from_str(line).expect("a JSON line from the script");
        ms.insert(
            (
                v["preset"].as_str().unwrap_or("?").to_owned(),
                PathBuf::from(v["dir"].as_str().unwrap_or("")),
                v["t"].as_u64().unwrap_or(0) as usize,
            ),
            v["ms"].as_f64().unwrap_or(f64::NAN),
        );
    }
    let mut rows = BTreeMap::new();
    for preset in ["ultrafast", "fast", "medium"] {
        let mut row = Row::default();
        for p in pairs {
            let path = p.dir.join(format!("dis_{preset}_{:03}.flo", p.t));
            let f = flo::read_flo(&path).expect("OpenCV's flow file");
            let (v, a) = epe(&f.data, p);
            row.epe_valid.push(v);
            row.epe_all.push(a);
            row.ms.push(
                *ms.get(&(preset.to_owned(), p.dir.clone(), p.t))
                    .unwrap_or(&f64::NAN),
            );
        }
        rows.insert(format!("opencv {preset}"), row);
    }
    rows
}

fn main() {
    let args = Args::parse();
    rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads)
        .build_global()
        .expect("rayon pool");
    let root = args
        .work_dir
        .clone()
        .unwrap_or_else(|| std::env::temp_dir().join(format!("bench_flow_{}", std::process::id())));
    println!("| size | method | EPE valid px | EPE all px | ms/frame (median) |");
    println!("| --- | --- | --- | --- | --- |");
    for size in &args.sizes {
        let (w, h) = size
            .split_once('x')
            .and_then(|(a, b)| Some((a.parse().ok()?, b.parse().ok()?)))
            .unwrap_or_else(|| panic!("--sizes: `{size}` is not WIDTHxHEIGHT"));
        let size_root = root.join(size);
        let pairs = make_pairs(&args, w, h, &size_root);
        let mut rows: Vec<(String, Row)> = Vec::new();
        let zero = vec![0f32; 2 * w * h];
        let mut zrow = Row::default();
        for p in &pairs {
            let (v, a) = epe(&zero, p);
            zrow.epe_valid.push(v);
            zrow.epe_all.push(a);
            zrow.ms.push(0.0);
        }
        rows.push(("zero flow".into(), zrow));
        let mut ours = vec![
            ("ours ultrafast", DisConfig::ultrafast(), false),
            ("ours fast", DisConfig::fast(), false),
            ("ours medium", DisConfig::medium(), false),
            ("ours medium + previous flow", DisConfig::medium(), true),
        ];
        if args.only_custom {
            ours.clear();
        }
        if let Some(spec) = &args.custom {
            ours.push(("ours custom", custom_config(spec), false));
            ours.push(("ours custom + previous flow", custom_config(spec), true));
        }
        for (name, cfg, guided) in ours {
            rows.push((name.into(), run_ours(&pairs, cfg, guided, args.reps)));
        }
        if let Some(py) = &args.opencv {
            rows.extend(run_opencv(py, &size_root, &pairs, &args));
        }
        for (name, r) in &rows {
            let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
            let (ev, ea, ms) = (mean(&r.epe_valid), mean(&r.epe_all), median(&r.ms));
            println!("| {w}x{h} | {name} | {ev:.3} | {ea:.3} | {ms:.2} |");
            if args.json {
                println!(
                    "{}",
                    serde_json::json!({"size": size, "method": name, "epe_valid": ev,
                        "epe_all": ea, "ms_median": ms, "pairs": pairs.len(),
                        "threads": args.threads})
                );
            }
        }
    }
    if args.work_dir.is_none() {
        let _ = std::fs::remove_dir_all(&root);
    }
}
