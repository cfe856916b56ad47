//! `bag_record`: records ROS 2 topics into a Jazzy MCAP bag, like `ros2 bag record`, for
//! the message types scenefilter speaks. Each topic is given as `NAME:TYPE` (e.g.
//! `/scenefilter/odom:nav_msgs/msg/Odometry`); it stops on SIGINT/SIGTERM, after
//! `--duration` seconds, or once `--max-messages` have been written, and always leaves a
//! valid bag with its metadata.yaml.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context as _, Result};
use clap::Parser;
use futures::StreamExt;
use ros2_client::{Name, NodeOptions, QosProfile};
use scenefilter_msgs::bag::{BagWriter, QosProfile as BagQos, TopicId, WriterOptions};
use scenefilter_msgs::diagnostic_msgs::DiagnosticArray;
use scenefilter_msgs::geometry_msgs::PoseStamped;
use scenefilter_msgs::nav_msgs::{Odometry, Path};
use scenefilter_msgs::rosgraph_msgs::Clock;
use scenefilter_msgs::sensor_msgs::{CameraInfo, Image};
use scenefilter_msgs::tf2_msgs::TFMessage;
use scenefilter_msgs::RosMessage;
use scenefilter_node::ros_context::{start_node, type_name, RosEnv};
use tokio::sync::{mpsc, Mutex};

#[derive(Parser, Debug)]
#[command(about = "Record ROS 2 topics into an MCAP bag (the types scenefilter speaks)")]
struct Args {
    /// The bag directory to create.
    #[arg(short, long)]
    output: PathBuf,
    /// Topics as NAME:TYPE, e.g. /scenefilter/odom:nav_msgs/msg/Odometry.
    #[arg(required = true)]
    topics: Vec<String>,
    /// Subscribe reliable. The default, best effort, matches every writer (a reliable
    /// reader does not match a best-effort one, such as sensor-data image topics).
    #[arg(long)]
    reliable: bool,
    /// Stop after this many seconds.
    #[arg(long)]
    duration: Option<f64>,
    /// Stop once this many messages have been written, in all.
    #[arg(long)]
    max_messages: Option<u64>,
    /// Print a line when every topic has a publisher matched (for scripts that wait on it).
    #[arg(long)]
    announce_ready: bool,
}

/// One received message, serialised, with its receive time.
struct Received {
    topic: TopicId,
    log_time_ns: u64,
    cdr: Vec<u8>,
}

fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// Subscribes to `name` as `M` and forwards every sample, re-serialised (byte-identical to
/// what was sent: the CDR encoder is the same one RustDDS uses).
fn subscribe<M: RosMessage + Send + Sync + 'static>(
    node: &mut ros2_client::Node,
    name: &str,
    qos: &QosProfile,
    topic: TopicId,
    tx: mpsc::Sender<Received>,
) -> Result<()> {
    let (ns, base) = match name.rsplit_once('/') {
        Some(("", base)) => ("/", base),
        Some((ns, base)) => (ns, base),
        None => ("/", name),
    };
    let ros_name = Name::new(ns, base).map_err(|e| anyhow::anyhow!("topic {name}: {e:?}"))?;
    let t = node
        .create_topic(&ros_name, type_name::<M>(), qos)
        .map_err(|e| anyhow::anyhow!("topic {name}: {e:?}"))?;
    let sub = node
        .create_subscription::<M>(&t, None)
        .map_err(|e| anyhow::anyhow!("topic {name}: {e:?}"))?;
    let name = name.to_owned();
    tokio::spawn(async move {
        let mut stream = Box::pin(sub.async_stream());
        while let Some(item) = stream.next().await {
            match item {
                Ok((msg, _)) => match scenefilter_msgs::to_cdr(&msg) {
                    Ok(cdr) => {
                        if tx
                            .send(Received {
                                topic,
                                log_time_ns: now_ns(),
                                cdr,
                            })
                            .await
                            .is_err()
                        {
                            break;
                        }
                    }
                    Err(e) => tracing::warn!("{name}: {e}"),
                },
                Err(e) => tracing::warn!("{name}: cannot read a sample: {e:?}"),
            }
        }
    });
    Ok(())
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> Result<()> {
    scenefilter_node::logging::init("info");
    let args = Args::parse();

    let qos = scenefilter_node::qos::profile(args.reliable, 10);
    let bag_qos = if !args.reliable {
        BagQos::sensor_data(10)
    } else {
        BagQos::reliable(10)
    };

    let writer = BagWriter::create(&args.output, WriterOptions::default())
        .with_context(|| format!("creating bag {}", args.output.display()))?;
    let writer = Arc::new(Mutex::new(Some(writer)));
    let context = RosEnv::from_env()?.context()?;
    let mut node = start_node(
        &context,
        "/",
        &format!("bag_record_{}", std::process::id()),
        NodeOptions::new(),
    )?;
    let (tx, mut rx) = mpsc::channel::<Received>(256);

    let mut names = Vec::new();
    for spec in &args.topics {
        let Some((name, ty)) = spec.split_once(':') else {
            bail!(
                "topic `{spec}`: expected NAME:TYPE, e.g. /scenefilter/odom:nav_msgs/msg/Odometry"
            );
        };
        let ty = scenefilter_msgs::bag::decode::normalise_type_name(ty);
        let mut guard = writer.lock().await;
        let w = guard.as_mut().expect("writer open while subscribing");
        macro_rules! typed {
            ($($t:ty),*) => {
                match ty.as_str() {
                    $(t if t == <$t>::type_name() => {
                        let id = w.add_topic_for::<$t>(name, std::slice::from_ref(&bag_qos))?;
                        subscribe::<$t>(&mut node, name, &qos, id, tx.clone())?;
                    })*
                    other => bail!("topic {name}: type {other} is not one bag_record knows"),
                }
            };
        }
        typed!(
            Image,
            CameraInfo,
            Odometry,
            PoseStamped,
            Path,
            TFMessage,
            DiagnosticArray,
            Clock
        );
        names.push(name.to_owned());
    }
    drop(tx);

    if args.announce_ready {
        println!("bag_record: subscribed to {}", names.join(", "));
    }
    let deadline = args
        .duration
        .map(|s| Instant::now() + Duration::from_secs_f64(s));
    let mut written = 0u64;
    let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    loop {
        let sleep = async {
            match deadline {
                Some(d) => tokio::time::sleep_until(d.into()).await,
                None => std::future::pending::<()>().await,
            }
        };
        tokio::select! {
            received = rx.recv() => {
                let Some(r) = received else { break };
                let mut guard = writer.lock().await;
                guard.as_mut().expect("writer open while recording").write_raw(r.topic, r.log_time_ns, &r.cdr)?;
                written += 1;
                if args.max_messages.is_some_and(|m| written >= m) { break; }
            }
            _ = tokio::signal::ctrl_c() => break,
            _ = sigterm.recv() => break,
            _ = sleep => break,
        }
    }
    let w = writer.lock().await.take().expect("writer finished once");
    let meta = w.finish()?;
    eprintln!(
        "bag_record: wrote {written} messages to {} ({} topics)",
        args.output.display(),
        meta.topics_with_message_count.len()
    );
    Ok(())
}
