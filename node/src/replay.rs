//! Replaying a rosbag2 bag over ROS 2 with its recorded timing, as `ros2 bag play` does:
//! rate, loop, start offset, delay, topic selection, remapping, `/clock`, pause, a bounded
//! read-ahead queue, and QoS from the recorded profiles.
//!
//! Messages go out as the recorded bytes ([`RawCdrBody`]), so every CDR type replays,
//! including types scenefilter does not define. A reader thread fills a queue of
//! `read_ahead` messages; the calling thread sleeps until each message's due time
//! (`start + (log_time - first) / rate`) and publishes it; a third thread publishes
//! `/clock` at its own rate from the same playback clock, so nodes with `use_sim_time`
//! follow the bag (and see time jump back when it loops).

use std::collections::{HashMap, HashSet};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{bail, Context as _};
use ros2_client::{Context, MessageTypeName, Name, NodeOptions, Publisher};
use scenefilter_msgs::bag::qos::{Durability, History, Reliability};
use scenefilter_msgs::bag::{Bag, BagMessage, OnError, QosProfile, ReadOptions, TopicInfo};
use scenefilter_msgs::builtin_interfaces::Time;
use scenefilter_msgs::rosgraph_msgs::Clock;
use serde::Deserialize;

use crate::raw_cdr::RawCdrBody;
use crate::ros_context::start_node;

/// A partial QoS profile for one topic (`--qos-profile-overrides-path`, as `ros2 bag play`
/// reads it: `/topic: {reliability: best_effort, depth: 5}`).
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QosOverride {
    pub history: Option<History>,
    pub depth: Option<u32>,
    pub reliability: Option<Reliability>,
    pub durability: Option<Durability>,
}

/// Parses an overrides file: a map from topic name to [`QosOverride`].
pub fn parse_qos_overrides(text: &str, path: &str) -> anyhow::Result<HashMap<String, QosOverride>> {
    serde_yaml::from_str(text)
        .with_context(|| format!("{path}: not a map of topic names to QoS overrides"))
}

/// How to replay.
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    /// Playback speed: 2.0 plays twice as fast as recorded.
    pub rate: f64,
    pub loop_playback: bool,
    /// Skip this much of the bag's start.
    pub start_offset: Duration,
    /// Wait this long after creating the publishers before playing.
    pub delay: Duration,
    /// Only these topics (all when `None`).
    pub topics: Option<Vec<String>>,
    pub exclude: Vec<String>,
    /// `from -> to` topic renames.
    pub remap: Vec<(String, String)>,
    /// Publish `/clock` at this rate (Hz).
    pub clock_hz: Option<f64>,
    pub start_paused: bool,
    /// Messages read ahead of playback.
    pub read_ahead: usize,
    pub qos_overrides: HashMap<String, QosOverride>,
    pub on_error: OnError,
    /// Before playing, wait up to this long until every publisher has a subscriber.
    pub wait_for_subscribers: Option<Duration>,
    pub node_namespace: String,
    pub node_name: String,
    /// Print a progress line to stderr every second.
    pub progress: bool,
    /// A message published later than this after its due time counts as late.
    pub late_threshold: Duration,
    /// Sees every message just before it is published (`bag_replay --rerun`); it must
    /// not block.
    pub tap: Option<Tap>,
}

/// A look at each replayed message, on the replay thread.
#[derive(Clone)]
pub struct Tap(pub Arc<dyn Fn(&BagMessage) + Send + Sync>);

impl std::fmt::Debug for Tap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Tap")
    }
}

impl Default for ReplayOptions {
    fn default() -> Self {
        ReplayOptions {
            rate: 1.0,
            loop_playback: false,
            start_offset: Duration::ZERO,
            delay: Duration::ZERO,
            topics: None,
            exclude: Vec::new(),
            remap: Vec::new(),
            clock_hz: None,
            start_paused: false,
            read_ahead: 1000,
            qos_overrides: HashMap::new(),
            on_error: OnError::SkipRest,
            wait_for_subscribers: None,
            node_namespace: "/".into(),
            node_name: "bag_replay".into(),
            progress: true,
            late_threshold: Duration::from_millis(10),
            tap: None,
        }
    }
}

/// Shared switches: pause/resume and stop, flipped from other threads (stdin, Ctrl-C).
#[derive(Debug, Default)]
pub struct ReplayControl {
    paused: AtomicBool,
    stop: AtomicBool,
    toggled: AtomicU64,
}

impl ReplayControl {
    pub fn new(paused: bool) -> Arc<Self> {
        let c = ReplayControl::default();
        c.paused.store(paused, Ordering::SeqCst);
        Arc::new(c)
    }
    pub fn toggle_pause(&self) {
        self.paused.fetch_xor(true, Ordering::SeqCst);
        self.toggled.fetch_add(1, Ordering::SeqCst);
    }
    pub fn is_paused(&self) -> bool {
        self.paused.load(Ordering::SeqCst)
    }
    pub fn stop(&self) {
        self.stop.store(true, Ordering::SeqCst);
    }
    pub fn is_stopped(&self) -> bool {
        self.stop.load(Ordering::SeqCst)
    }
}

/// What a replay did.
#[derive(Debug, Clone, Default)]
pub struct ReplaySummary {
    pub published: u64,
    pub bytes: u64,
    /// Messages not published (unknown serialisation, big-endian CDR, publish errors).
    pub skipped: u64,
    pub late: u64,
    pub max_lateness: Duration,
    pub total_lateness: Duration,
    /// Wall time from the first message's due time to the last publish.
    pub wall: Duration,
    /// Bag time covered (per pass, times passes).
    pub bag_span: Duration,
    pub passes: u32,
    pub clock_messages: u64,
    pub per_topic: HashMap<String, u64>,
    /// Truncated or corrupt files stepped over, and other warnings.
    pub problems: Vec<String>,
}

impl ReplaySummary {
    pub fn messages_per_sec(&self) -> f64 {
        self.published as f64 / self.wall.as_secs_f64().max(1e-9)
    }
    pub fn megabytes_per_sec(&self) -> f64 {
        self.bytes as f64 / 1e6 / self.wall.as_secs_f64().max(1e-9)
    }
    /// How fast the replay ran relative to the bag (1.0 = the requested rate was held).
    pub fn achieved_rate(&self) -> f64 {
        self.bag_span.as_secs_f64() / self.wall.as_secs_f64().max(1e-9)
    }
}

impl std::fmt::Display for ReplaySummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "published {} messages ({:.1} MB) in {:.3} s over {} pass(es): {:.1} msg/s, {:.1} MB/s, \
             achieved rate x{:.3}",
            self.published,
            self.bytes as f64 / 1e6,
            self.wall.as_secs_f64(),
            self.passes,
            self.messages_per_sec(),
            self.megabytes_per_sec(),
            self.achieved_rate()
        )?;
        let mean = if self.published > 0 {
            self.total_lateness.as_secs_f64() * 1e3 / self.published as f64
        } else {
            0.0
        };
        writeln!(
            f,
            "late: {} (max {:.1} ms, mean {:.2} ms); skipped: {}; /clock messages: {}",
            self.late,
            self.max_lateness.as_secs_f64() * 1e3,
            mean,
            self.skipped,
            self.clock_messages
        )?;
        let mut topics: Vec<_> = self.per_topic.iter().collect();
        topics.sort();
        for (topic, n) in topics {
            writeln!(f, "  {topic}: {n}")?;
        }
        for p in &self.problems {
            writeln!(f, "problem: {p}")?;
        }
        Ok(())
    }
}

/// The QoS a replayed topic is offered with: the recorded profiles (reliable only if
/// every recorded publisher was, transient local likewise, the largest depth), then any
/// override. A topic recorded without profiles gets rclcpp's default (reliable,
/// volatile, keep last 10).
pub fn playback_qos(recorded: &[QosProfile], over: Option<&QosOverride>) -> QosProfile {
    let mut qos = QosProfile::reliable(10);
    if !recorded.is_empty() {
        let all_reliable = recorded
            .iter()
            .all(|p| p.reliability == Reliability::Reliable);
        let all_latched = recorded
            .iter()
            .all(|p| p.durability == Durability::TransientLocal);
        qos.reliability = if all_reliable {
            Reliability::Reliable
        } else {
            Reliability::BestEffort
        };
        qos.durability = if all_latched {
            Durability::TransientLocal
        } else {
            Durability::Volatile
        };
        if recorded.iter().any(|p| p.history == History::KeepAll) {
            qos.history = History::KeepAll;
        }
        qos.depth = recorded.iter().map(|p| p.depth).max().unwrap_or(10).max(1);
    }
    if let Some(o) = over {
        if let Some(h) = o.history {
            qos.history = h;
        }
        if let Some(d) = o.depth {
            qos.depth = d.max(1);
        }
        if let Some(r) = o.reliability {
            qos.reliability = r;
        }
        if let Some(d) = o.durability {
            qos.durability = d;
        }
    }
    qos
}

/// The ros2-client form of a bag QoS profile.
pub fn to_ros2_qos(p: &QosProfile) -> ros2_client::QosProfile {
    let qos = crate::qos::Qos {
        reliable: p.reliability != Reliability::BestEffort,
        depth: p.depth.max(1) as usize,
        keep_all: p.history == History::KeepAll,
        transient_local: p.durability == Durability::TransientLocal,
    };
    qos.profile()
        .deadline(p.deadline.as_std())
        .lifespan(p.lifespan.as_std())
}

/// Playback time: maps bag time to wall time at `rate`, holding still while paused.
struct PlaybackClock {
    state: Mutex<ClockState>,
}

#[derive(Clone, Copy)]
struct ClockState {
    wall_anchor: Instant,
    bag_anchor: u64,
    rate: f64,
    paused_at: Option<Instant>,
    started: bool,
}

impl PlaybackClock {
    fn lock(&self) -> std::sync::MutexGuard<'_, ClockState> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn anchor(&self, bag_time: u64) {
        let mut s = self.lock();
        let now = Instant::now();
        s.wall_anchor = now;
        s.bag_anchor = bag_time;
        if s.paused_at.is_some() {
            s.paused_at = Some(now);
        }
        s.started = true;
    }

    fn set_paused(&self, paused: bool) {
        let mut s = self.lock();
        let now = Instant::now();
        match (paused, s.paused_at) {
            (true, None) => s.paused_at = Some(now),
            (false, Some(at)) => {
                s.wall_anchor += now - at;
                s.paused_at = None;
            }
            _ => {}
        }
    }

    /// Bag time now, `None` before playback started.
    fn bag_now(&self) -> Option<u64> {
        let s = *self.lock();
        if !s.started {
            return None;
        }
        let at = s.paused_at.unwrap_or_else(Instant::now);
        let elapsed = at.saturating_duration_since(s.wall_anchor).as_secs_f64();
        Some(s.bag_anchor + (elapsed * s.rate * 1e9) as u64)
    }

    /// When a message of bag time `t` is due (`None` while paused).
    fn due(&self, t: u64) -> Option<Instant> {
        let s = *self.lock();
        if s.paused_at.is_some() {
            return None;
        }
        let offset = t.saturating_sub(s.bag_anchor) as f64 / 1e9 / s.rate;
        Some(s.wall_anchor + Duration::from_secs_f64(offset))
    }
}

enum Feed {
    Message(BagMessage),
    Problem(String),
    EndOfPass,
    Failed(String),
}

struct TopicOut {
    publisher: Publisher<RawCdrBody>,
    name: String,
    warned: bool,
}

/// Replays `bag` on `context` until it ends (or, looping, until `control` stops it).
/// Needs a tokio runtime (`handle`) for the node's spinner.
pub fn replay(
    bag: &Bag,
    context: &Context,
    handle: &tokio::runtime::Handle,
    options: &ReplayOptions,
    control: Arc<ReplayControl>,
) -> anyhow::Result<ReplaySummary> {
    if !(options.rate.is_finite() && options.rate > 0.0) {
        bail!("--rate must be a positive number, not {}", options.rate);
    }
    let mut summary = ReplaySummary::default();
    summary.problems.extend(bag.warnings().iter().cloned());

    // Which topics, and where they go.
    let exclude: HashSet<&str> = options.exclude.iter().map(String::as_str).collect();
    let mut chosen: Vec<&Arc<TopicInfo>> = Vec::new();
    if let Some(list) = &options.topics {
        for name in list {
            if bag.topic(name).is_none() {
                summary
                    .problems
                    .push(format!("topic {name} is not in the bag"));
            }
        }
    }
    for t in bag.topics() {
        let included = options
            .topics
            .as_ref()
            .is_none_or(|l| l.iter().any(|n| *n == t.name));
        if included && !exclude.contains(t.name.as_str()) {
            chosen.push(t);
        }
    }
    let remap: HashMap<String, String> = options
        .remap
        .iter()
        .map(|(a, b)| (absolute(a), absolute(b)))
        .collect();

    let _enter = handle.enter();
    let mut node = start_node(
        context,
        &options.node_namespace,
        &options.node_name,
        NodeOptions::new().enable_rosout(false),
    )?;
    let mut outs: HashMap<String, TopicOut> = HashMap::new();
    for t in &chosen {
        if t.serialization_format != "cdr" {
            let msg = format!(
                "{}: serialization format `{}` is not cdr; skipped",
                t.name, t.serialization_format
            );
            tracing::warn!("{msg}");
            summary.problems.push(msg);
            continue;
        }
        let Some(type_name) = message_type_name(&t.type_name) else {
            let msg = format!(
                "{}: type `{}` is not pkg/msg/Type; skipped",
                t.name, t.type_name
            );
            tracing::warn!("{msg}");
            summary.problems.push(msg);
            continue;
        };
        let out_name = remap
            .get(&t.name)
            .cloned()
            .unwrap_or_else(|| t.name.clone());
        let name = Name::parse(&out_name)
            .map_err(|e| anyhow::anyhow!("topic name `{out_name}`: {e:?}"))?;
        let qos = playback_qos(&t.offered_qos_profiles, options.qos_overrides.get(&t.name));
        let topic = node
            .create_topic(&name, type_name, &to_ros2_qos(&qos))
            .map_err(|e| anyhow::anyhow!("topic {out_name}: {e:?}"))?;
        let publisher = node
            .create_publisher::<RawCdrBody>(&topic, None)
            .map_err(|e| anyhow::anyhow!("publisher for {out_name}: {e:?}"))?;
        outs.insert(
            t.name.clone(),
            TopicOut {
                publisher,
                name: out_name,
                warned: false,
            },
        );
    }
    if outs.is_empty() {
        bail!("{}: no topic to replay", bag.path().display());
    }

    let clock = Arc::new(PlaybackClock {
        state: Mutex::new(ClockState {
            wall_anchor: Instant::now(),
            bag_anchor: 0,
            rate: options.rate,
            paused_at: options.start_paused.then(Instant::now),
            started: false,
        }),
    });
    let clock_count = Arc::new(AtomicU64::new(0));
    let finished = Arc::new(AtomicBool::new(false));
    let clock_thread = match options.clock_hz {
        Some(hz) if hz > 0.0 && hz.is_finite() => {
            let topic = node
                .create_topic(
                    &Name::parse("/clock").map_err(|e| anyhow::anyhow!("/clock: {e:?}"))?,
                    MessageTypeName::new("rosgraph_msgs", "Clock"),
                    &to_ros2_qos(&QosProfile::reliable(1)),
                )
                .map_err(|e| anyhow::anyhow!("/clock topic: {e:?}"))?;
            let publisher = node
                .create_publisher::<Clock>(&topic, None)
                .map_err(|e| anyhow::anyhow!("/clock publisher: {e:?}"))?;
            let (clock, count, finished, control) = (
                clock.clone(),
                clock_count.clone(),
                finished.clone(),
                control.clone(),
            );
            Some(std::thread::spawn(move || {
                let period = Duration::from_secs_f64(1.0 / hz);
                let mut next = Instant::now();
                while !finished.load(Ordering::SeqCst) && !control.is_stopped() {
                    if let Some(t) = clock.bag_now() {
                        if let Ok(time) = Time::from_nanos(t as i64) {
                            if publisher.publish(Clock { clock: time }).is_ok() {
                                count.fetch_add(1, Ordering::Relaxed);
                            }
                        }
                    }
                    next += period;
                    let now = Instant::now();
                    if next > now {
                        std::thread::sleep(next - now);
                    } else {
                        next = now;
                    }
                }
            }))
        }
        Some(hz) => bail!("--clock rate must be positive, not {hz}"),
        None => None,
    };

    if let Some(limit) = options.wait_for_subscribers {
        // ros2-client's own wait for each writer's first matched reader, polled. Asking a
        // writer's matched count (`get_subscription_count`) instead logs an ERROR at every
        // ask before the first match, which filled the demo's log. ros2-client drops graph
        // events when a waiter's channel (8 events) is full, so a wait that may have missed
        // its match is replaced by a fresh one, which is ready at once when the writer has
        // matched, twice a second.
        use futures::FutureExt as _;
        let deadline = Instant::now() + limit;
        let mut waits: Vec<_> = outs.values().map(|o| (o, first_reader(o, &node))).collect();
        let mut renewed = Instant::now();
        loop {
            if renewed.elapsed() >= Duration::from_millis(500) {
                renewed = Instant::now();
                for (o, wait) in waits.iter_mut() {
                    *wait = first_reader(o, &node);
                }
            }
            waits.retain_mut(|(_, wait)| wait.as_mut().now_or_never().is_none());
            if waits.is_empty() {
                break;
            }
            if Instant::now() >= deadline || control.is_stopped() {
                let mut waiting: Vec<&str> = waits.iter().map(|(o, _)| o.name.as_str()).collect();
                waiting.sort_unstable();
                summary.problems.push(format!(
                    "no subscriber after {:.1} s on: {}",
                    limit.as_secs_f64(),
                    waiting.join(", ")
                ));
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    sleep_unless_stopped(options.delay, &control);

    // The reader thread: a bounded queue of `read_ahead` messages.
    let first = bag
        .start_ns()
        .saturating_add(options.start_offset.as_nanos() as u64);
    let read = ReadOptions {
        topics: Some(outs.keys().cloned().collect()),
        start_ns: Some(first),
        end_ns: None,
        on_error: options.on_error,
    };
    let (tx, rx) = sync_channel::<Feed>(options.read_ahead.max(1));
    let reader_bag = bag.clone();
    let (reader_control, looping) = (control.clone(), options.loop_playback);
    let reader = std::thread::spawn(move || loop {
        let mut stream = match reader_bag.messages(&read) {
            Ok(s) => s,
            Err(e) => {
                let _ = tx.send(Feed::Failed(e.to_string()));
                return;
            }
        };
        for item in stream.by_ref() {
            if reader_control.is_stopped() {
                return;
            }
            let feed = match item {
                Ok(m) => Feed::Message(m),
                Err(e) => Feed::Failed(e.to_string()),
            };
            let failed = matches!(feed, Feed::Failed(_));
            if tx.send(feed).is_err() || failed {
                return;
            }
        }
        for p in stream.problems() {
            if tx.send(Feed::Problem(p.to_string())).is_err() {
                return;
            }
        }
        if tx.send(Feed::EndOfPass).is_err() || !looping {
            return;
        }
    });

    let result = play(
        &rx,
        &mut outs,
        &clock,
        &control,
        options,
        first,
        &mut summary,
    );
    finished.store(true, Ordering::SeqCst);
    drop(rx);
    let _ = reader.join();
    if let Some(t) = clock_thread {
        let _ = t.join();
    }
    summary.clock_messages = clock_count.load(Ordering::Relaxed);
    result?;
    Ok(summary)
}

fn play(
    rx: &Receiver<Feed>,
    outs: &mut HashMap<String, TopicOut>,
    clock: &PlaybackClock,
    control: &ReplayControl,
    options: &ReplayOptions,
    first: u64,
    summary: &mut ReplaySummary,
) -> anyhow::Result<()> {
    clock.anchor(first);
    let started = Instant::now();
    let mut pass_last = first;
    let mut last_progress = Instant::now();
    let mut last_publish = started;
    let mut was_paused = options.start_paused;
    if was_paused {
        eprintln!("[bag_replay] paused: press Enter to resume (and again to pause)");
    }
    loop {
        if control.is_stopped() {
            break;
        }
        let feed = match rx.recv_timeout(Duration::from_millis(200)) {
            Ok(f) => f,
            Err(RecvTimeoutError::Timeout) => continue,
            Err(RecvTimeoutError::Disconnected) => break,
        };
        let message = match feed {
            Feed::Message(m) => m,
            Feed::Problem(p) => {
                tracing::warn!("{p}");
                summary.problems.push(p);
                continue;
            }
            Feed::Failed(e) => bail!("{e}"),
            Feed::EndOfPass => {
                summary.passes += 1;
                summary.bag_span += Duration::from_nanos(pass_last.saturating_sub(first));
                if !options.loop_playback {
                    break;
                }
                // Looping: bag time jumps back to the start.
                clock.anchor(first);
                pass_last = first;
                continue;
            }
        };
        // Wait until it is due, staying responsive to pause and stop.
        let due = loop {
            let paused = control.is_paused();
            if paused != was_paused {
                clock.set_paused(paused);
                eprintln!("[bag_replay] {}", if paused { "paused" } else { "resumed" });
                was_paused = paused;
            }
            if control.is_stopped() {
                return Ok(());
            }
            match clock.due(message.log_time_ns) {
                None => std::thread::sleep(Duration::from_millis(20)),
                Some(due) => {
                    let now = Instant::now();
                    if due <= now {
                        break due;
                    }
                    std::thread::sleep((due - now).min(Duration::from_millis(50)));
                }
            }
        };
        let Some(out) = outs.get_mut(&message.topic.name) else {
            continue;
        };
        if let Some(tap) = &options.tap {
            (tap.0)(&message);
        }
        let bytes = message.data.len() as u64;
        pass_last = pass_last.max(message.log_time_ns);
        match RawCdrBody::from_sample_vec(message.data) {
            Ok(body) => match out.publisher.publish(body) {
                Ok(()) => {
                    let now = Instant::now();
                    let late = now.saturating_duration_since(due);
                    summary.published += 1;
                    summary.bytes += bytes;
                    summary.total_lateness += late;
                    summary.max_lateness = summary.max_lateness.max(late);
                    if late > options.late_threshold {
                        summary.late += 1;
                    }
                    *summary.per_topic.entry(out.name.clone()).or_default() += 1;
                    last_publish = now;
                }
                Err(e) => {
                    summary.skipped += 1;
                    if !out.warned {
                        out.warned = true;
                        let msg = format!("{}: publish failed: {e:?}", out.name);
                        tracing::warn!("{msg}");
                        summary.problems.push(msg);
                    }
                }
            },
            Err(e) => {
                summary.skipped += 1;
                if !out.warned {
                    out.warned = true;
                    let msg = format!("{}: {e}; its messages are skipped", out.name);
                    tracing::warn!("{msg}");
                    summary.problems.push(msg);
                }
            }
        }
        if options.progress && last_progress.elapsed() >= Duration::from_secs(1) {
            last_progress = Instant::now();
            eprintln!(
                "[bag_replay] bag time +{:.2} s, {} published ({:.1} MB), {} late",
                pass_last.saturating_sub(first) as f64 / 1e9,
                summary.published,
                summary.bytes as f64 / 1e6,
                summary.late
            );
        }
    }
    summary.wall = last_publish.saturating_duration_since(started);
    Ok(())
}

/// Ready once `out`'s writer has matched a reader (ros2-client's own wait).
fn first_reader<'a>(
    out: &'a TopicOut,
    node: &'a ros2_client::Node,
) -> std::pin::Pin<Box<dyn std::future::Future<Output = ()> + Send + 'a>> {
    Box::pin(out.publisher.wait_for_subscription(node))
}

fn sleep_unless_stopped(d: Duration, control: &ReplayControl) {
    let end = Instant::now() + d;
    while !control.is_stopped() {
        let now = Instant::now();
        if now >= end {
            break;
        }
        std::thread::sleep((end - now).min(Duration::from_millis(50)));
    }
}

fn absolute(name: &str) -> String {
    if name.starts_with('/') {
        name.to_owned()
    } else {
        format!("/{name}")
    }
}

/// `pkg/msg/Type` to ros2-client's type name.
fn message_type_name(type_name: &str) -> Option<MessageTypeName> {
    let parts: Vec<&str> = type_name.split('/').collect();
    match parts.as_slice() {
        [pkg, "msg", name] | [pkg, name] if !pkg.is_empty() && !name.is_empty() => {
            Some(MessageTypeName::new(pkg, name))
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn qos_follows_the_recorded_profiles_then_overrides() {
        assert_eq!(playback_qos(&[], None), QosProfile::reliable(10));
        let mixed = [QosProfile::reliable(5), QosProfile::sensor_data(20)];
        let q = playback_qos(&mixed, None);
        assert_eq!((q.reliability, q.depth), (Reliability::BestEffort, 20));
        let latched = playback_qos(&[QosProfile::latched()], None);
        assert_eq!(latched.durability, Durability::TransientLocal);
        let over = parse_qos_overrides(
            "/camera/image_raw: {reliability: reliable, depth: 3}",
            "f.yaml",
        )
        .unwrap();
        let q = playback_qos(&mixed, over.get("/camera/image_raw"));
        assert_eq!((q.reliability, q.depth), (Reliability::Reliable, 3));
        assert!(parse_qos_overrides("/a: {colour: red}", "f.yaml").is_err());
    }

    #[test]
    fn playback_clock_holds_still_while_paused() {
        let clock = PlaybackClock {
            state: Mutex::new(ClockState {
                wall_anchor: Instant::now(),
                bag_anchor: 0,
                rate: 2.0,
                paused_at: None,
                started: false,
            }),
        };
        assert!(clock.bag_now().is_none());
        clock.anchor(1_000_000_000);
        std::thread::sleep(Duration::from_millis(30));
        let t = clock.bag_now().unwrap();
        assert!(t >= 1_060_000_000, "{t}");
        clock.set_paused(true);
        let held = clock.bag_now().unwrap();
        std::thread::sleep(Duration::from_millis(20));
        assert_eq!(clock.bag_now().unwrap(), held);
        assert!(clock.due(held + 1).is_none());
        clock.set_paused(false);
        let due = clock.due(held + 200_000_000).unwrap();
        let wait = due.saturating_duration_since(Instant::now());
        assert!(
            wait > Duration::from_millis(80) && wait <= Duration::from_millis(101),
            "{wait:?}"
        );
    }

    #[test]
    fn type_names_map_to_dds() {
        let t = message_type_name("sensor_msgs/msg/Image").unwrap();
        assert_eq!(t.dds_msg_type(), "sensor_msgs::msg::dds_::Image_");
        assert!(message_type_name("Image").is_none());
    }
}
