//! `bench_node`: end-to-end latency of `perception_node` over loopback DDS against the
//! network's own step time, and the input rate it sustains without dropping.
//!
//! It first times the bare network step in this process (same config and resolution),
//! then starts `perception_node` (the binary beside this one) as a child, publishes
//! camera + flow frames, and times each from publish to the last of segmentation, depth
//! and odometry received. Phase 1 sends a frame only after the previous one's outputs
//! came back (pure latency); phase 2 sends at fixed rates and counts what comes out.
//! Re-runs itself in a private network namespace (`unshare -n`) when not in one.
//!
//! Usage: bench_node [--width 512] [--height 256] [--frames 20] [--config seed|tiny]
//!                   [--weights FILE] [--rates 0.5,0.9,1.2 (multiples of 1/step)]

use std::collections::HashMap;
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{bail, Context as _};
use futures::StreamExt;
use ros2_client::qos::{History, WhenFull};
use ros2_client::{MessageTypeName, Name, NodeName, NodeOptions, QosProfile};
use scenefilter_model::backend::{default_device, tensor_from_vec};
use scenefilter_model::net::State;
use scenefilter_msgs::builtin_interfaces::Time;
use scenefilter_msgs::image::{self, FlowImage, RgbImage};
use scenefilter_msgs::nav_msgs::Odometry;
use scenefilter_msgs::sensor_msgs::Image;
use scenefilter_msgs::std_msgs::Header;
use scenefilter_msgs::RosMessage;
use scenefilter_node::diagnostics::percentile;
use scenefilter_node::params::CommandLine;
use scenefilter_node::pipeline::load_model;

const DOMAIN: u16 = 91;
const MARKER: &str = "SCENEFILTER_PRIVATE_NETNS";

struct Args {
    width: u32,
    height: u32,
    frames: usize,
    config: String,
    weights: Option<String>,
    rates: Vec<f64>,
}

fn parse_args() -> anyhow::Result<Args> {
    let mut a = Args {
        width: 512,
        height: 256,
        frames: 20,
        config: "seed".into(),
        weights: None,
        rates: vec![0.5, 0.9, 1.5],
    };
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut i = 0;
    while i < args.len() {
        let v = args.get(i + 1).cloned().unwrap_or_default();
        match args[i].as_str() {
            "--width" => a.width = v.parse()?,
            "--height" => a.height = v.parse()?,
            "--frames" => a.frames = v.parse()?,
            "--config" => a.config = v,
            "--weights" => a.weights = Some(v),
            "--rates" => {
                a.rates = v.split(',').map(str::parse).collect::<Result<_, _>>()?;
            }
            other => bail!("unknown argument {other}"),
        }
        i += 2;
    }
    Ok(a)
}

fn type_name<T: RosMessage>() -> MessageTypeName {
    MessageTypeName::new(T::PACKAGE, T::NAME)
}

fn node_args(a: &Args) -> Vec<String> {
    let mut v: Vec<String> = vec![
        "--input-width".into(),
        a.width.to_string(),
        "--input-height".into(),
        a.height.to_string(),
        "--flow-timeout".into(),
        "0.5".into(),
        "--reset-gap".into(),
        "1000".into(),
    ];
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

fn main() -> anyhow::Result<()> {
    if std::env::var_os(MARKER).is_none() {
        let exe = std::env::current_exe()?;
        let status = Command::new("unshare")
            .args(["-n", "sh", "-c", "ip link set lo up && exec \"$0\" \"$@\""])
            .arg(&exe)
            .args(std::env::args().skip(1))
            .env(MARKER, "1")
            .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
            .status()
            .context("unshare -n (needs root)")?;
        std::process::exit(status.code().unwrap_or(1));
    }
    let a = parse_args()?;
    let (w, h) = (a.width, a.height);

    // 1. The bare network step, here, with the same config.
    let cl = CommandLine::parse(node_args(&a))?;
    let params = cl.node_params()?;
    let (model, _) = load_model(&params)?;
    let device = default_device();
    let mut state = State::new();
    let mut step_ms = Vec::new();
    for i in 0..6.min(a.frames).max(3) {
        let frame = tensor_from_vec(
            "frame",
            vec![0.5; 3 * (w * h) as usize],
            [1, 3, h as usize, w as usize],
            &device,
        )?;
        let flow = tensor_from_vec(
            "flow",
            vec![0.1; 2 * (w * h) as usize],
            [1, 2, h as usize, w as usize],
            &device,
        )?;
        let t = Instant::now();
        let out = model.step(&mut state, frame, flow)?;
        let _ = out.to_plain();
        if i > 0 {
            step_ms.push(t.elapsed().as_secs_f64() * 1e3);
        }
    }
    drop(model);
    let step_p50 = percentile(&step_ms, 50.0).unwrap_or(0.0);
    println!(
        "backend {}, {}x{} input, config {}: bare step p50 {:.1} ms (n={})",
        scenefilter_model::backend::backend_name(),
        w,
        h,
        a.weights.as_deref().unwrap_or(&a.config),
        step_p50,
        step_ms.len()
    );

    // 2. The node as a child process.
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
    let result = rt.block_on(drive(&a, step_p50));
    let _ = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status();
    let _ = child.wait();
    result
}

/// Per stamp: when sent, and when each output arrived.
#[derive(Default)]
struct Timing {
    sent: HashMap<i64, Instant>,
    got: HashMap<i64, [Option<Instant>; 3]>,
}

async fn drive(a: &Args, step_p50: f64) -> anyhow::Result<()> {
    let (w, h) = (a.width, a.height);
    let ctx = scenefilter_tests_free_context(DOMAIN)?;
    let mut node = ctx
        .new_node(
            NodeName::new("/bench", "driver").unwrap(),
            NodeOptions::new().enable_rosout(false),
        )
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    tokio::spawn(node.spinner().map_err(|e| anyhow::anyhow!("{e:?}"))?.spin());
    let timing = Arc::new(Mutex::new(Timing::default()));
    let sensor = QosProfile::subscription_default().history(History::KeepLast { depth: 20 });
    let reliable = QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .history(History::KeepLast { depth: 20 });
    for (idx, (ns, name)) in [("/scenefilter", "segmentation"), ("/scenefilter", "depth")]
        .into_iter()
        .enumerate()
    {
        let t = node
            .create_topic(&Name::new(ns, name).unwrap(), type_name::<Image>(), &sensor)
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        let sub = node
            .create_subscription::<Image>(&t, None)
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        let timing = timing.clone();
        tokio::spawn(async move {
            let mut s = std::pin::pin!(sub.async_stream());
            while let Some(Ok((m, _))) = s.next().await {
                let now = Instant::now();
                timing
                    .lock()
                    .unwrap()
                    .got
                    .entry(m.header.stamp.to_nanos())
                    .or_default()[idx] = Some(now);
            }
        });
    }
    {
        let t = node
            .create_topic(
                &Name::new("/scenefilter", "odom").unwrap(),
                type_name::<Odometry>(),
                &reliable,
            )
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        let sub = node
            .create_subscription::<Odometry>(&t, None)
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        let timing = timing.clone();
        tokio::spawn(async move {
            let mut s = std::pin::pin!(sub.async_stream());
            while let Some(Ok((m, _))) = s.next().await {
                let now = Instant::now();
                timing
                    .lock()
                    .unwrap()
                    .got
                    .entry(m.header.stamp.to_nanos())
                    .or_default()[2] = Some(now);
            }
        });
    }
    let pub_qos = reliable.clone();
    let cam_t = node
        .create_topic(
            &Name::new("/camera", "image_raw").unwrap(),
            type_name::<Image>(),
            &pub_qos,
        )
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let flow_t = node
        .create_topic(
            &Name::new("/camera", "optical_flow").unwrap(),
            type_name::<Image>(),
            &pub_qos,
        )
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let cam_pub = node
        .create_publisher::<Image>(&cam_t, None)
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let flow_pub = node
        .create_publisher::<Image>(&flow_t, None)
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    tokio::time::timeout(Duration::from_secs(120), async {
        cam_pub.wait_for_subscription(&node).await;
        flow_pub.wait_for_subscription(&node).await;
    })
    .await
    .context("perception_node did not subscribe within 120 s")?;
    tokio::time::sleep(Duration::from_secs(2)).await;

    let rgb = RgbImage::from_fn(w, h, |x, y| {
        image::Rgb([(x % 256) as u8, (y % 256) as u8, ((x + y) % 256) as u8])
    });
    let flow = FlowImage::from_fn(w, h, |_, _| image::LumaA([1.0, 0.5]));
    let mut next_ms: i64 = 0;
    let make = |ms: i64| {
        let stamp = Time::from_nanos(1_700_000_000_000_000_000 + ms * 1_000_000).unwrap();
        let hdr = Header::new(stamp, "camera_optical_frame");
        (
            image::from_rgb8(hdr.clone(), &rgb).unwrap(),
            image::from_flow(hdr, &flow).unwrap(),
            stamp.to_nanos(),
        )
    };
    let complete = |timing: &Timing, key: i64| {
        timing
            .got
            .get(&key)
            .is_some_and(|g| g.iter().all(Option::is_some))
    };

    // Phase 1: one frame at a time.
    let mut latencies = Vec::new();
    for i in 0..a.frames {
        next_ms += 100;
        let (cam, fl, key) = make(next_ms);
        flow_pub
            .async_publish(fl)
            .await
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        let sent = Instant::now();
        timing.lock().unwrap().sent.insert(key, sent);
        cam_pub
            .async_publish(cam)
            .await
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            if complete(&timing.lock().unwrap(), key) {
                break;
            }
            if Instant::now() > deadline {
                bail!("frame {i}: outputs did not all arrive within 60 s");
            }
            tokio::time::sleep(Duration::from_micros(500)).await;
        }
        let last = {
            let t = timing.lock().unwrap();
            t.got[&key].iter().flatten().max().copied().unwrap()
        };
        if i > 0 {
            latencies.push(last.duration_since(sent).as_secs_f64() * 1e3);
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let p = |q| percentile(&latencies, q).unwrap_or(f64::NAN);
    println!(
        "end-to-end latency (camera published -> segmentation, depth, odom received), n={}: p50 {:.1} ms, p90 {:.1} ms, p99 {:.1} ms",
        latencies.len(),
        p(50.0),
        p(90.0),
        p(99.0)
    );
    println!(
        "overhead over the bare step: {:.1} ms ({:.1} %)",
        p(50.0) - step_p50,
        (p(50.0) / step_p50 - 1.0) * 100.0
    );

    // Phase 2: fixed input rates.
    for &mult in &a.rates {
        let rate_hz = mult * 1000.0 / p(50.0);
        let period = Duration::from_secs_f64(1.0 / rate_hz);
        let n = a.frames.max(10);
        let mut keys = Vec::new();
        let start = Instant::now();
        for k in 0..n {
            next_ms += 100;
            let (cam, fl, key) = make(next_ms);
            let due = start + period * k as u32;
            tokio::time::sleep_until(due.into()).await;
            flow_pub
                .async_publish(fl)
                .await
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
            cam_pub
                .async_publish(cam)
                .await
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
            keys.push(key);
        }
        tokio::time::sleep(Duration::from_secs_f64(3.0 * p(50.0) / 1000.0 + 1.0)).await;
        let t = timing.lock().unwrap();
        let out = keys.iter().filter(|k| complete(&t, **k)).count();
        println!(
            "input at {:.2} Hz ({:.2} x 1/latency): {} of {} frames output, {} dropped",
            rate_hz,
            mult,
            out,
            n,
            n - out
        );
    }
    Ok(())
}

/// A loopback-only context (this binary is already inside its own network namespace).
fn scenefilter_tests_free_context(domain: u16) -> anyhow::Result<ros2_client::Context> {
    let dp = rustdds::DomainParticipantBuilder::new(domain)
        .with_only_networks([std::net::Ipv4Addr::LOCALHOST])
        .build()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    ros2_client::Context::from_domain_participant(dp).map_err(|e| anyhow::anyhow!("{e:?}"))
}
