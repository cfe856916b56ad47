//! `bench_node`: end-to-end latency of `perception_node` over loopback DDS against the
//! network's own step time, measured interleaved in one run, and the input rate the node
//! sustains without dropping.
//!
//! It starts `perception_node` (the binary beside this one) as a child on the same network
//! and input size, and builds the same network here. Phase 1 alternates: one bare step of
//! the network in this process (the node's `inference` path, same input size, all
//! decoders), then one camera + flow frame to the node, timed from publishing the camera
//! frame to the last of segmentation, depth and odometry received; so both see the same
//! machine load. With `--camera WxH` the camera (and flow) frames are of that size and
//! the node resizes them to its input, as beside a native-resolution camera; with
//! `--flow-source internal` no flow is sent and the node computes it. Phase 2 sends at fixed rates (multiples of 1 / the end-to-end p50) and
//! counts the frames that come out. Re-runs itself in a private network namespace
//! (`unshare -n`) when not in one.
//!
//! Usage: `bench_node --help`.

use std::collections::HashMap;
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{bail, Context as _};
use clap::Parser;
use futures::StreamExt;
use ros2_client::{Name, Node, NodeName, NodeOptions, Publisher, QosProfile};
use scenefilter_msgs::builtin_interfaces::Time;
use scenefilter_msgs::diagnostic_msgs::DiagnosticArray;
use scenefilter_msgs::image::{self, FlowImage, RgbImage};
use scenefilter_msgs::nav_msgs::Odometry;
use scenefilter_msgs::sensor_msgs::Image;
use scenefilter_msgs::std_msgs::Header;
use scenefilter_msgs::RosMessage;
use scenefilter_net::backend::{default_device, tensor_from_vec};
use scenefilter_net::{FastSceneFilter, FastState, SceneFilter, State};
use scenefilter_node::diagnostics::{percentile, value};
use scenefilter_node::netns;
use scenefilter_node::params::{CommandLine, Inference};
use scenefilter_node::pipeline::load_model;
use scenefilter_node::ros_context::type_name;
use serde::de::DeserializeOwned;

const DOMAIN: u16 = 91;
/// Outputs timed per frame: segmentation, depth, odometry.
const OUTPUTS: usize = 3;

#[derive(Parser, Debug)]
#[command(
    about = "perception_node's end-to-end latency over loopback DDS against the bare step",
    after_help = "SCENEFILTER_MALLOC=default keeps glibc's malloc defaults in both processes."
)]
struct Args {
    /// Input width.
    #[arg(long, default_value_t = 512)]
    width: u32,
    /// Input height.
    #[arg(long, default_value_t = 256)]
    height: u32,
    /// The camera's size as WIDTHxHEIGHT (default: the input size); the node resizes.
    #[arg(long, value_parser = parse_size)]
    camera: Option<(u32, u32)>,
    /// topic: the bench sends flow beside each camera frame; internal: camera only, the
    /// node computes the flow.
    #[arg(long, default_value = "topic")]
    flow_source: String,
    /// Frames of phase 1 (at least 2).
    #[arg(long, default_value_t = 20)]
    frames: usize,
    /// Random network of this configuration (without --weights): seed or tiny.
    #[arg(long, default_value = "seed")]
    config: String,
    /// Weights file instead of a random network.
    #[arg(long)]
    weights: Option<String>,
    /// fast or burn.
    #[arg(long, default_value = "fast")]
    inference: String,
    /// Phase 2 rates, multiples of 1 / the end-to-end p50.
    #[arg(long, value_delimiter = ',', default_values_t = [0.7, 0.85, 0.95, 1.05])]
    rates: Vec<f64>,
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once('x')
        .ok_or_else(|| format!("`{s}`: expected WIDTHxHEIGHT"))?;
    let n = |v: &str| v.parse::<u32>().map_err(|e| format!("`{s}`: {e}"));
    Ok((n(w)?, n(h)?))
}

fn dds<T>(r: Result<T, impl std::fmt::Debug>) -> anyhow::Result<T> {
    r.map_err(|e| anyhow::anyhow!("{e:?}"))
}

fn node_args(a: &Args) -> Vec<String> {
    let mut v: Vec<String> = [
        "--input-width",
        &a.width.to_string(),
        "--input-height",
        &a.height.to_string(),
        "--inference",
        &a.inference,
        "--flow-timeout",
        "0.5",
        "--reset-gap",
        "1000",
        "--diagnostics-period",
        "1.0",
        "--flow-source",
        &a.flow_source,
    ]
    .map(str::to_owned)
    .to_vec();
    match &a.weights {
        Some(w) => v.extend(["--weights".into(), w.clone()]),
        None => v.extend([
            "--random-weights".into(),
            "--random-config".into(),
            a.config.clone(),
        ]),
    }
    v
}

/// The network's bare streaming step, as the node runs it (all decoders).
enum Bare {
    Fast(Box<FastSceneFilter>, FastState),
    Burn(Box<SceneFilter>, Box<State>),
}

impl Bare {
    fn step(&mut self, frame: &[f32], flow: &[f32], h: usize, w: usize) -> anyhow::Result<()> {
        match self {
            Bare::Fast(net, state) => {
                net.step(state, frame, flow, h, w)?;
            }
            Bare::Burn(model, state) => {
                let device = default_device();
                let f = tensor_from_vec("frame", frame.to_vec(), [1, 3, h, w], &device)?;
                let fl = tensor_from_vec("flow", flow.to_vec(), [1, 2, h, w], &device)?;
                let out = model.step(state, f, fl)?;
                let _ = out.to_plain();
            }
        }
        Ok(())
    }
}

fn main() -> anyhow::Result<()> {
    // As perception_node does, so that the bare step is timed under the same allocator.
    scenefilter_net::allocator::keep_freed_memory();
    let a = Args::parse();
    if a.frames < 2 {
        bail!("--frames must be at least 2");
    }
    if let Some(status) = netns::rerun_inside().context("unshare -n (needs root)")? {
        std::process::exit(status.code().unwrap_or(1));
    }
    let cl = CommandLine::parse(node_args(&a))?;
    let params = cl.node_params()?;
    let (model, _) = load_model(&params)?;
    let bare = match params.inference {
        Inference::Fast => Bare::Fast(
            Box::new(FastSceneFilter::from_model(&model)),
            FastState::new(),
        ),
        Inference::Burn => Bare::Burn(Box::new(model), Box::new(State::new())),
    };
    if !matches!(a.flow_source.as_str(), "topic" | "internal") {
        bail!(
            "--flow-source: `{}`: expected topic or internal",
            a.flow_source
        );
    }
    let (cw, ch) = a.camera.unwrap_or((a.width, a.height));
    println!(
        "bench_node: {cw}x{ch} camera, flow {}, {}x{} input, network {}, inference {}, backend {}, {} rayon threads",
        a.flow_source,
        a.width,
        a.height,
        a.weights.as_deref().unwrap_or(&a.config),
        a.inference,
        scenefilter_net::backend::backend_name(),
        rayon::current_num_threads()
    );

    let node_bin = std::env::current_exe()?.with_file_name("perception_node");
    let mut child = Command::new(&node_bin)
        .args(node_args(&a))
        .env("ROS_DOMAIN_ID", DOMAIN.to_string())
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .spawn()
        .with_context(|| format!("starting {}", node_bin.display()))?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .worker_threads(2)
        .build()?;
    // The participant outlives the runtime: the tasks holding readers and writers end
    // before it does, so RustDDS has its event loop to unregister them with.
    let ctx = {
        let dp = dds(rustdds::DomainParticipantBuilder::new(DOMAIN)
            .with_only_networks([std::net::Ipv4Addr::LOCALHOST])
            .build())?;
        dds(ros2_client::Context::from_domain_participant(dp))?
    };
    let result = rt.block_on(drive(&a, &ctx, bare));
    drop(rt);
    drop(ctx);
    let _ = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status();
    let _ = child.wait();
    result
}

/// Per stamp: when each output arrived; and the node's latest diagnostics.
#[derive(Default)]
struct Timing {
    got: HashMap<i64, [Option<Instant>; OUTPUTS]>,
    diagnostics: Vec<DiagnosticArray>,
}

impl Timing {
    /// When the last of a frame's outputs arrived, once all did.
    fn complete(&self, key: i64) -> Option<Instant> {
        let got = self.got.get(&key)?;
        got.iter()
            .copied()
            .collect::<Option<Vec<_>>>()?
            .into_iter()
            .max()
    }
}

/// Records the arrival time of output `idx` for each message's stamp.
fn time_output<T>(
    node: &mut Node,
    (ns, name): (&str, &str),
    qos: &QosProfile,
    idx: usize,
    timing: &Arc<Mutex<Timing>>,
    stamp_of: fn(&T) -> i64,
) -> anyhow::Result<()>
where
    T: RosMessage + DeserializeOwned + Send + Sync + 'static,
{
    let t = dds(node.create_topic(&Name::new(ns, name).unwrap(), type_name::<T>(), qos))?;
    let sub = dds(node.create_subscription::<T>(&t, None))?;
    let timing = timing.clone();
    tokio::spawn(async move {
        let mut s = std::pin::pin!(sub.async_stream());
        while let Some(Ok((m, _))) = s.next().await {
            let now = Instant::now();
            timing.lock().unwrap().got.entry(stamp_of(&m)).or_default()[idx] = Some(now);
        }
    });
    Ok(())
}

/// The frames the bench sends (one content, a new stamp each).
struct Source {
    camera: Publisher<Image>,
    /// None: camera only.
    flow: Option<Publisher<Image>>,
    rgb: RgbImage,
    flow_img: FlowImage,
    next_ms: i64,
}

impl Source {
    /// Publishes flow then camera for the next stamp; returns the stamp key and when the
    /// camera frame went out.
    async fn send(&mut self) -> anyhow::Result<(i64, Instant)> {
        self.next_ms += 100;
        let stamp = Time::from_nanos(1_700_000_000_000_000_000 + self.next_ms * 1_000_000)?;
        let hdr = Header::new(stamp, "camera_optical_frame");
        let cam = image::from_rgb8(hdr.clone(), &self.rgb)?;
        if let Some(flow) = &self.flow {
            dds(flow
                .async_publish(image::from_flow(hdr, &self.flow_img)?)
                .await)?;
        }
        let sent = Instant::now();
        dds(self.camera.async_publish(cam).await)?;
        Ok((stamp.to_nanos(), sent))
    }
}

async fn drive(a: &Args, ctx: &ros2_client::Context, mut bare: Bare) -> anyhow::Result<()> {
    let (w, h) = a.camera.unwrap_or((a.width, a.height));
    let mut node = dds(ctx.new_node(
        NodeName::new("/bench", "driver").unwrap(),
        NodeOptions::new().enable_rosout(false),
    ))?;
    tokio::spawn(dds(node.spinner())?.spin());
    let timing = Arc::new(Mutex::new(Timing::default()));
    let sensor = scenefilter_node::qos::sensor_data(20);
    let reliable = scenefilter_node::qos::reliable(20);
    let image_stamp: fn(&Image) -> i64 = |m| m.header.stamp.to_nanos();
    time_output(
        &mut node,
        ("/scenefilter", "segmentation"),
        &sensor,
        0,
        &timing,
        image_stamp,
    )?;
    time_output(
        &mut node,
        ("/scenefilter", "depth"),
        &sensor,
        1,
        &timing,
        image_stamp,
    )?;
    time_output::<Odometry>(
        &mut node,
        ("/scenefilter", "odom"),
        &reliable,
        2,
        &timing,
        |m| m.header.stamp.to_nanos(),
    )?;
    {
        let t = dds(node.create_topic(
            &Name::new("/", "diagnostics").unwrap(),
            type_name::<DiagnosticArray>(),
            &reliable,
        ))?;
        let sub = dds(node.create_subscription::<DiagnosticArray>(&t, None))?;
        let timing = timing.clone();
        tokio::spawn(async move {
            let mut s = std::pin::pin!(sub.async_stream());
            while let Some(Ok((m, _))) = s.next().await {
                timing.lock().unwrap().diagnostics.push(m);
            }
        });
    }
    let mut publisher = |ns: &str, name: &str| -> anyhow::Result<Publisher<Image>> {
        let t = dds(node.create_topic(
            &Name::new(ns, name).unwrap(),
            type_name::<Image>(),
            &reliable,
        ))?;
        dds(node.create_publisher::<Image>(&t, None))
    };
    let mut src = Source {
        camera: publisher("/camera", "image_raw")?,
        flow: match a.flow_source.as_str() {
            "topic" => Some(publisher("/camera", "optical_flow")?),
            _ => None,
        },
        rgb: RgbImage::from_fn(w, h, |x, y| {
            image::Rgb([(x % 256) as u8, (y % 256) as u8, ((x + y) % 256) as u8])
        }),
        flow_img: FlowImage::from_fn(w, h, |_, _| image::LumaA([1.0, 0.5])),
        next_ms: 0,
    };
    tokio::time::timeout(Duration::from_secs(120), async {
        src.camera.wait_for_subscription(&node).await;
        if let Some(flow) = &src.flow {
            flow.wait_for_subscription(&node).await;
        }
    })
    .await
    .context("perception_node did not subscribe within 120 s")?;
    tokio::time::sleep(Duration::from_secs(2)).await;

    // Phase 1, interleaved: a bare step here, then a frame through the node.
    let (hu, wu) = (a.height as usize, a.width as usize);
    let frame = vec![0.5f32; 3 * hu * wu];
    let flow = vec![0.1f32; 2 * hu * wu];
    let mut step_ms = Vec::new();
    let mut latencies = Vec::new();
    for i in 0..=a.frames {
        let t = Instant::now();
        bare.step(&frame, &flow, hu, wu)?;
        let bare_ms = t.elapsed().as_secs_f64() * 1e3;
        tokio::time::sleep(Duration::from_millis(20)).await;
        let (key, sent) = src.send().await?;
        let deadline = Instant::now() + Duration::from_secs(60);
        let last = loop {
            if let Some(t) = timing.lock().unwrap().complete(key) {
                break t;
            }
            if Instant::now() > deadline {
                bail!("frame {i}: outputs did not all arrive within 60 s");
            }
            tokio::time::sleep(Duration::from_micros(500)).await;
        };
        if i > 0 {
            // The first of each is a warm-up.
            step_ms.push(bare_ms);
            latencies.push(last.duration_since(sent).as_secs_f64() * 1e3);
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let q = |v: &[f64], p: f64| percentile(v, p).unwrap_or(f64::NAN);
    let (s50, e50) = (q(&step_ms, 50.0), q(&latencies, 50.0));
    println!(
        "bare step ({} path, in this process), n={}: p50 {:.1} ms, p90 {:.1} ms",
        a.inference,
        step_ms.len(),
        s50,
        q(&step_ms, 90.0)
    );
    println!(
        "end-to-end (camera published -> segmentation, depth, odom received), n={}: p50 {:.1} ms, p90 {:.1} ms, p99 {:.1} ms",
        latencies.len(),
        e50,
        q(&latencies, 90.0),
        q(&latencies, 99.0)
    );
    println!(
        "overhead over the bare step (p50, interleaved): {:.1} ms ({:.1} %)",
        e50 - s50,
        (e50 / s50 - 1.0) * 100.0
    );
    tokio::time::sleep(Duration::from_millis(1200)).await;
    if let Some(d) = timing
        .lock()
        .unwrap()
        .diagnostics
        .iter()
        .rev()
        .find(|d| value(d, "step_time_p50_ms").is_some())
    {
        println!(
            "the node's own diagnostics (last window): step_time p50 {} ms, latency (received -> published) p50 {} ms",
            value(d, "step_time_p50_ms").unwrap_or("?"),
            value(d, "latency_p50_ms").unwrap_or("?")
        );
    }

    // Phase 2: fixed input rates.
    let mut sustained = None;
    for &mult in &a.rates {
        let rate_hz = mult * 1000.0 / e50;
        let period = Duration::from_secs_f64(1.0 / rate_hz);
        let n = a.frames.max(10);
        let mut keys = Vec::new();
        let start = tokio::time::Instant::now();
        for k in 0..n {
            tokio::time::sleep_until(start + period * k as u32).await;
            keys.push(src.send().await?.0);
        }
        tokio::time::sleep(Duration::from_secs_f64(3.0 * e50 / 1000.0 + 1.0)).await;
        let t = timing.lock().unwrap();
        let out = keys.iter().filter(|k| t.complete(**k).is_some()).count();
        println!(
            "input at {:.2} Hz ({:.2} x 1/latency): {} of {} frames output, {} dropped",
            rate_hz,
            mult,
            out,
            n,
            n - out
        );
        if out == n {
            sustained = Some(sustained.map_or(rate_hz, |s: f64| s.max(rate_hz)));
        }
    }
    match sustained {
        Some(r) => {
            println!("sustained without drops: {r:.2} Hz (highest rate tried with none dropped)")
        }
        None => println!("sustained without drops: none of the rates tried"),
    }
    Ok(())
}
