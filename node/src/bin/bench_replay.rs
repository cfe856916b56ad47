//! `bench_replay`: replay throughput for 512x1024 rgb8 frames (1.5 MB each), in messages/s
//! and MB/s: reading the bag alone, and replaying it as fast as possible over loopback DDS
//! to a subscriber in this process (the number to hold against a 10 Hz camera's 10 msg/s,
//! 15.7 MB/s).
//!
//! DDS stays inside a private network namespace: run as root and the binary re-runs itself
//! under `unshare -n` with only `lo` up (or set SCENEFILTER_PRIVATE_NETNS=1 inside one).
//!
//! ```text
//! cargo run --release -p scenefilter-node --bin bench_replay -- [--frames 200] [--compression none]
//! ```

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context as _};
use clap::Parser;
use futures::StreamExt;
use ros2_client::{Name, NodeName, NodeOptions};
use scenefilter_msgs::bag::{Bag, BagWriter, Compression, QosProfile, ReadOptions, WriterOptions};
use scenefilter_msgs::builtin_interfaces::Time;
use scenefilter_msgs::sensor_msgs::Image;
use scenefilter_msgs::std_msgs::Header;
use scenefilter_node::netns;
use scenefilter_node::replay::{replay, ReplayControl, ReplayOptions};
use scenefilter_node::ros_context::{type_name, RosEnv};

#[derive(Parser, Debug)]
#[command(about = "Replay throughput of 512x1024 rgb8 frames")]
struct Args {
    /// Frames in the benchmark bag.
    #[arg(long, default_value_t = 200)]
    frames: u64,
    /// Chunk compression of the bag: none, zstd or lz4.
    #[arg(long, default_value = "none")]
    compression: String,
    /// DDS domain.
    #[arg(long, default_value_t = 77)]
    domain: u16,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let rerun = netns::rerun_inside().context("`unshare -n` (needs root and util-linux)")?;
    if let Some(status) = rerun {
        std::process::exit(status.code().unwrap_or(1));
    }
    let compression = match args.compression.as_str() {
        "none" => Compression::None,
        "zstd" => Compression::Zstd,
        "lz4" => Compression::Lz4,
        other => bail!("--compression {other}: none, zstd or lz4"),
    };

    let tmp = std::env::temp_dir().join(format!("bench_replay_{}", std::process::id()));
    let dir = tmp.join("bag");
    let mut w = BagWriter::create(
        &dir,
        WriterOptions {
            compression,
            ..Default::default()
        },
    )?;
    let topic = w.add_topic_for::<Image>("/camera/image_raw", &[QosProfile::reliable(10)])?;
    let t0 = 1_700_000_000_000_000_000u64;
    let mut data = vec![0u8; 512 * 1024 * 3];
    for i in 0..args.frames {
        let ns = t0 + i * 100_000_000;
        // Textured, changing content, so compression has real work.
        for (k, b) in data.iter_mut().enumerate() {
            *b = ((k as u64 * 31 + i * 7) % 251) as u8;
        }
        let img = Image {
            header: Header::new(Time::from_nanos(ns as i64)?, "camera_optical_frame"),
            height: 512,
            width: 1024,
            encoding: "rgb8".into(),
            is_bigendian: 0,
            step: 1024 * 3,
            data: data.clone(),
        };
        w.write(topic, ns, &img)?;
    }
    w.finish()?;
    let bag = Bag::open(&dir)?;
    let size: u64 = bag
        .files()
        .iter()
        .map(|f| std::fs::metadata(f).map(|m| m.len()).unwrap_or(0))
        .sum();

    // 1. Reading alone.
    let start = Instant::now();
    let mut bytes = 0u64;
    let mut count = 0u64;
    for m in bag.messages(&ReadOptions::default())? {
        let m = m?;
        bytes += m.data.len() as u64;
        count += 1;
    }
    let read_s = start.elapsed().as_secs_f64();
    println!(
        "read:   {count} msgs, {:.1} MB in {read_s:.3} s: {:.0} msgs/s, {:.0} MB/s (bag {:.1} MB on disk, {})",
        bytes as f64 / 1e6,
        count as f64 / read_s,
        bytes as f64 / 1e6 / read_s,
        size as f64 / 1e6,
        args.compression
    );

    // 2. Replay as fast as possible to a subscriber here.
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let _guard = runtime.enter();
    let env = RosEnv {
        domain_id: args.domain,
        localhost_only: true,
    };
    let sub_ctx = env.context()?;
    let mut node = sub_ctx
        .new_node(
            NodeName::new("/", "bench_listener")?,
            NodeOptions::new().enable_rosout(false),
        )
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    runtime.spawn(node.spinner().map_err(|e| anyhow::anyhow!("{e:?}"))?.spin());
    let qos = scenefilter_node::qos::reliable(10);
    let t = node
        .create_topic(
            &Name::parse("/camera/image_raw")?,
            type_name::<Image>(),
            &qos,
        )
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let sub = node
        .create_subscription::<Image>(&t, Some(qos))
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let received = Arc::new(AtomicU64::new(0));
    let last_rx = Arc::new(std::sync::Mutex::new(Instant::now()));
    {
        let (received, last_rx) = (received.clone(), last_rx.clone());
        runtime.spawn(async move {
            let mut stream = Box::pin(sub.async_stream());
            while let Some(item) = stream.next().await {
                if item.is_ok() {
                    received.fetch_add(1, Ordering::Relaxed);
                    *last_rx.lock().unwrap() = Instant::now();
                }
            }
        });
    }
    let ctx = env.context()?;
    let options = ReplayOptions {
        rate: 1e6,
        wait_for_subscribers: Some(Duration::from_secs(20)),
        delay: Duration::from_millis(500),
        progress: false,
        ..Default::default()
    };
    let start = Instant::now() + options.delay;
    let summary = replay(
        &bag,
        &ctx,
        runtime.handle(),
        &options,
        ReplayControl::new(false),
    )?;
    std::thread::sleep(Duration::from_millis(500));
    let got = received.load(Ordering::Relaxed);
    let rx_s = last_rx
        .lock()
        .unwrap()
        .saturating_duration_since(start)
        .as_secs_f64();
    println!(
        "replay: published {} msgs in {:.3} s: {:.0} msgs/s, {:.0} MB/s",
        summary.published,
        summary.wall.as_secs_f64(),
        summary.messages_per_sec(),
        summary.megabytes_per_sec()
    );
    println!(
        "        received {got} of {} in {rx_s:.3} s: {:.0} msgs/s, {:.0} MB/s (a 10 Hz camera needs 10 msgs/s, {:.1} MB/s)",
        summary.published,
        got as f64 / rx_s.max(1e-9),
        got as f64 * 512.0 * 1024.0 * 3.0 / 1e6 / rx_s.max(1e-9),
        10.0 * 512.0 * 1024.0 * 3.0 / 1e6
    );
    drop(node);
    let _ = std::fs::remove_dir_all(&tmp);
    Ok(())
}
