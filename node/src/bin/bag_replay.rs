//! `bag_replay`: plays a rosbag2 bag (MCAP or sqlite3) over ROS 2 with its recorded
//! timing, like `ros2 bag play`; `--info` and `--echo TOPIC` read a bag without DDS.
//!
//! ```text
//! bag_replay BAG [--rate 2] [--loop] [--clock [HZ]] [--topics /a /b] [--remap /a:=/b] ...
//! bag_replay --info BAG
//! bag_replay --echo /ground_truth/odom BAG [--json] [--full]
//! bag_replay BAG --rerun save:bag.rrd [--no-publish]    # look at it in Rerun
//! ```
//!
//! `--rerun` logs the camera image, the ground-truth segmentation, depth and trajectory and
//! the camera pose (scenefilter_node::bag_view) alongside the replay, never slowing it (a
//! bounded queue; skipped messages are counted); with `--no-publish` it reads the bag into
//! Rerun as fast as it can and starts no DDS at all.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Context as _};
use clap::Parser;
use scenefilter_msgs::bag::{Bag, OnError};
use scenefilter_node::bag_tools;
use scenefilter_node::bag_view::{view_bag, ReplayTap};
use scenefilter_node::replay::{parse_qos_overrides, replay, ReplayControl, ReplayOptions, Tap};
use scenefilter_node::ros_context::RosEnv;
use scenefilter_node::viz::RerunSink;

#[derive(Parser, Debug)]
#[command(
    version,
    about = "Replay a rosbag2 bag (MCAP or sqlite3) over ROS 2, or inspect it"
)]
struct Args {
    /// Bag directory (with metadata.yaml) or a single .mcap / .db3 file.
    bag: PathBuf,
    /// Print what `ros2 bag info` prints and exit (no DDS).
    #[arg(long)]
    info: bool,
    /// Print this topic's messages decoded and exit (no DDS).
    #[arg(long, value_name = "TOPIC")]
    echo: Option<String>,
    /// With --echo: one JSON object per line instead of YAML.
    #[arg(long, requires = "echo")]
    json: bool,
    /// With --echo: print arrays whole instead of their first 16 elements.
    #[arg(long, requires = "echo")]
    full: bool,
    /// Playback speed relative to the recording.
    #[arg(short, long, default_value_t = 1.0)]
    rate: f64,
    /// Play the bag again and again (bag time jumps back at each pass).
    #[arg(short, long = "loop")]
    loop_playback: bool,
    /// Start this many seconds into the bag.
    #[arg(long, default_value_t = 0.0, value_name = "SECONDS")]
    start_offset: f64,
    /// Wait this many seconds after creating the publishers before playing.
    #[arg(short, long, default_value_t = 0.0, value_name = "SECONDS")]
    delay: f64,
    /// Only these topics.
    #[arg(long, num_args = 1.., value_name = "TOPIC")]
    topics: Option<Vec<String>>,
    /// Leave out these topics.
    #[arg(long, num_args = 1.., value_name = "TOPIC")]
    exclude: Vec<String>,
    /// Publish a topic under another name: `--remap /from:=/to` (repeatable).
    #[arg(long, num_args = 1.., value_name = "FROM:=TO")]
    remap: Vec<String>,
    /// Publish /clock (rosgraph_msgs/Clock) following the bag, at HZ (default 40).
    #[arg(long, num_args = 0..=1, default_missing_value = "40", value_name = "HZ")]
    clock: Option<f64>,
    /// Start paused; Enter toggles pause.
    #[arg(long)]
    start_paused: bool,
    /// Messages read ahead of playback.
    #[arg(long, default_value_t = 1000, value_name = "N")]
    read_ahead: usize,
    /// YAML map of topic -> {history, depth, reliability, durability} overriding the
    /// recorded QoS.
    #[arg(long, value_name = "FILE")]
    qos_profile_overrides_path: Option<PathBuf>,
    /// Stop at a truncated or corrupt file instead of replaying what is readable.
    #[arg(long)]
    stop_on_error: bool,
    /// Before playing, wait up to SECONDS for every publisher to have a subscriber.
    #[arg(long, value_name = "SECONDS")]
    wait_for_subscribers: Option<f64>,
    /// DDS domain (default: ROS_DOMAIN_ID, else 0).
    #[arg(long)]
    domain_id: Option<u16>,
    /// Let DDS use every network interface (default: 127.0.0.1 only unless
    /// ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET or ROS_LOCALHOST_ONLY=0).
    #[arg(long)]
    allow_network: bool,
    /// Node name.
    #[arg(long, default_value = "bag_replay")]
    node_name: String,
    /// No progress lines.
    #[arg(short, long)]
    quiet: bool,
    /// Log the bag to Rerun: `save:PATH.rrd`, `connect[:URL]` (a running viewer) or `off`:
    /// the camera image, ground-truth segmentation, depth and trajectory, the camera pose.
    /// Needs a build with `--features scenefilter-node/rerun`.
    #[arg(long, default_value = "off", value_name = "SINK")]
    rerun: RerunSink,
    /// With --rerun: only log, publish nothing (no DDS), as fast as the bag reads.
    #[arg(long, requires = "rerun")]
    no_publish: bool,
}

fn main() -> anyhow::Result<()> {
    scenefilter_node::logging::init("warn");
    let args = Args::parse();
    let bag = Bag::open(&args.bag)?;

    if args.info {
        print!("{}", bag_tools::info_text(&bag));
        return Ok(());
    }
    if let Some(topic) = &args.echo {
        let stdout = std::io::stdout();
        let mut lock = stdout.lock();
        bag_tools::echo(&bag, topic, args.json, args.full, &mut lock)?;
        return Ok(());
    }

    let seconds = |v: f64, flag: &str| -> anyhow::Result<Duration> {
        if !(v.is_finite() && v >= 0.0) {
            bail!("{flag} must be a non-negative number of seconds, not {v}");
        }
        Ok(Duration::from_secs_f64(v))
    };
    if args.no_publish {
        if args.rerun == RerunSink::Off {
            bail!("--no-publish needs --rerun save:PATH.rrd or connect[:URL]");
        }
        let offset = seconds(args.start_offset, "--start-offset")?;
        let start = bag.start_ns().saturating_add(offset.as_nanos() as u64);
        let stats = view_bag(&bag, &args.rerun, Some(start))?;
        eprintln!("[bag_replay] {stats}");
        return Ok(());
    }
    let tap = match args.rerun {
        RerunSink::Off => None,
        ref sink => Some(Arc::new(ReplayTap::start(&bag, sink)?)),
    };
    let mut remap = Vec::new();
    for r in &args.remap {
        let Some((from, to)) = r.split_once(":=") else {
            bail!("--remap `{r}`: expected FROM:=TO");
        };
        remap.push((from.to_owned(), to.to_owned()));
    }
    let qos_overrides = match &args.qos_profile_overrides_path {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("{}", p.display()))?;
            parse_qos_overrides(&text, &p.display().to_string())?
        }
        None => Default::default(),
    };
    let options = ReplayOptions {
        rate: args.rate,
        loop_playback: args.loop_playback,
        start_offset: seconds(args.start_offset, "--start-offset")?,
        delay: seconds(args.delay, "--delay")?,
        topics: args.topics.clone(),
        exclude: args.exclude.clone(),
        remap,
        clock_hz: args.clock,
        start_paused: args.start_paused,
        read_ahead: args.read_ahead,
        qos_overrides,
        on_error: if args.stop_on_error {
            OnError::Stop
        } else {
            OnError::SkipRest
        },
        wait_for_subscribers: args
            .wait_for_subscribers
            .map(|s| seconds(s, "--wait-for-subscribers"))
            .transpose()?,
        node_namespace: "/".into(),
        node_name: args.node_name.clone(),
        progress: !args.quiet,
        tap: tap.clone().map(|t| {
            Tap(Arc::new(move |m: &scenefilter_msgs::bag::BagMessage| {
                t.offer(m);
            }))
        }),
        ..Default::default()
    };

    let mut env = RosEnv::from_env()?;
    if let Some(d) = args.domain_id {
        env = env.with_domain(d);
    }
    if args.allow_network {
        env = env.allow_network();
    }
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("tokio runtime")?;
    let context = env.context()?;
    let control = ReplayControl::new(args.start_paused);
    {
        let control = control.clone();
        runtime.spawn(async move {
            if tokio::signal::ctrl_c().await.is_ok() {
                control.stop();
            }
        });
    }
    if args.start_paused || std::io::stdin().is_terminal() {
        let control = control.clone();
        std::thread::spawn(move || {
            let mut line = String::new();
            while std::io::stdin().read_line(&mut line).is_ok_and(|n| n > 0) {
                control.toggle_pause();
                line.clear();
            }
        });
    }
    eprintln!(
        "[bag_replay] {} ({}, {} messages, {:.3} s) at x{} on domain {}{}",
        args.bag.display(),
        bag.storage().identifier(),
        bag.message_count(),
        bag.duration_ns() as f64 / 1e9,
        args.rate,
        env.domain_id,
        if env.localhost_only {
            ", localhost only"
        } else {
            ""
        }
    );
    let summary = replay(&bag, &context, runtime.handle(), &options, control);
    drop(options); // the replay's handle on the tap
    if let Some(tap) = tap {
        match Arc::try_unwrap(tap) {
            Ok(tap) => eprintln!("[bag_replay] {}", tap.finish()?),
            Err(_) => eprintln!("[bag_replay] rerun: the log was not flushed"),
        }
    }
    eprint!("[bag_replay] {}", summary?);
    Ok(())
}
