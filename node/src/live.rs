//! The live ROS 2 node: subscriptions, synchroniser, latest-frame slot, the inference
//! thread, publications, `/diagnostics`, run-time parameters and clean shutdown.
//!
//! Threads: the DDS receive loops run on tokio and only deserialise, pair by stamp and
//! put into the [`LatestSlot`]; they never wait on inference. One std thread takes the
//! newest pair, runs the [`Pipeline`] and publishes. SIGINT/SIGTERM close the slot; the
//! inference thread finishes the frame in flight, publishes it and exits, then the last
//! diagnostics go out.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use futures::StreamExt;
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{
    MessageTypeName, Name, Node, NodeOptions, ParameterValue, Publisher, QosProfile, Subscription,
};
use scenefilter_msgs::builtin_interfaces::Time;
use scenefilter_msgs::diagnostic_msgs::DiagnosticArray;
use scenefilter_msgs::geometry_msgs::PoseStamped;
use scenefilter_msgs::nav_msgs::Odometry;
use scenefilter_msgs::sensor_msgs::{CameraInfo, CompressedImage, Image};
use scenefilter_msgs::tf2_msgs::TFMessage;
use serde::{Deserialize, Serialize};

use crate::diagnostics::{Diagnostics, Sources};
use crate::ground_truth::LiveTruth;
use crate::outputs::{
    self, Frames, Kind, Output, OutputMessage, OutputSet, OutputSpec, Sink, When, OUTPUTS,
};
use crate::params::{CommandLine, ImageTransport, NodeParams, ParamSet, ParamValue, RuntimeParams};
use crate::pipeline::{
    load_model, FrameOutput, Pipeline, PipelineConfig, PipelineCounters, WarnLimiter,
};
use crate::ros_context::{start_node, type_name, RosEnv};
use crate::slot::LatestSlot;
use crate::sync::{Paired, SyncConfig, Synchronizer};
use crate::viz::{FrameLog, Visualizer};

/// `std_msgs/msg/Empty` as DDS carries it (one placeholder byte).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Empty {
    pub structure_needs_at_least_one_member: u8,
}

fn qos(reliable: bool, depth: usize) -> QosProfile {
    let base = QosProfile::publisher_default()
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth });
    if reliable {
        base.reliability_reliable(WhenFull::DEFAULT)
    } else {
        base.reliability_best_effort()
    }
}

/// The sync settings from the runtime parameters.
pub fn sync_config(rt: &RuntimeParams) -> SyncConfig {
    SyncConfig {
        slop: Duration::from_secs_f64(rt.sync_slop),
        timeout: Duration::from_secs_f64(rt.flow_timeout),
        missing_flow: rt.missing_flow,
        reorder_window: Duration::from_secs_f64(rt.reorder_window),
        flow_source: rt.flow_source,
    }
}

fn to_ros_value(v: &ParamValue) -> ParameterValue {
    match v {
        ParamValue::Bool(b) => ParameterValue::Boolean(*b),
        ParamValue::Int(i) => ParameterValue::Integer(*i),
        ParamValue::Double(d) => ParameterValue::Double(*d),
        ParamValue::Str(s) => ParameterValue::String(s.clone()),
    }
}

fn from_ros_value(v: &ParameterValue) -> Option<ParamValue> {
    match v {
        ParameterValue::Boolean(b) => Some(ParamValue::Bool(*b)),
        ParameterValue::Integer(i) => Some(ParamValue::Int(*i)),
        ParameterValue::Double(d) => Some(ParamValue::Double(*d)),
        ParameterValue::String(s) => Some(ParamValue::Str(s.clone())),
        _ => None,
    }
}

/// Run-time parameter changes: the latest accepted set and a generation number.
struct LiveParams {
    set: Mutex<ParamSet>,
    runtime: Mutex<RuntimeParams>,
    generation: AtomicU64,
}

/// Declares every parameter and accepts run-time changes of the runtime ones.
fn node_options(initial: &ParamSet, live: Arc<LiveParams>) -> NodeOptions {
    let runtime_names: Vec<&'static str> = crate::params::specs()
        .into_iter()
        .filter(|s| s.runtime)
        .map(|s| s.name)
        .collect();
    let mut options = NodeOptions::new().enable_rosout(false);
    for (name, value) in initial.iter() {
        if name == "use_sim_time" {
            continue; // ros2-client declares it itself
        }
        options = options.declare_parameter(name, to_ros_value(value));
    }
    options.parameter_set_action(Box::new(move |name: &str, value: &ParameterValue| {
        if name == "use_sim_time" {
            return Ok(());
        }
        let value = from_ros_value(value).ok_or_else(|| format!("`{name}`: unsupported type"))?;
        let mut set = live.set.lock().unwrap_or_else(|p| p.into_inner());
        let mut candidate = set.clone();
        candidate.set(name, value).map_err(|e| e.to_string())?;
        if candidate == *set {
            return Ok(()); // declaration, or no change
        }
        if !runtime_names.contains(&name) {
            return Err(format!(
                "parameter `{name}` is read-only while the node runs"
            ));
        }
        let runtime = RuntimeParams::from_set(&candidate).map_err(|e| e.to_string())?;
        *set = candidate;
        *live.runtime.lock().unwrap_or_else(|p| p.into_inner()) = runtime;
        live.generation.fetch_add(1, Ordering::AcqRel);
        tracing::info!("parameter `{name}` changed");
        Ok(())
    }))
}

/// The readers of the node's outputs, asked at each frame from the participant's
/// discovered readers (SEDP) whose requested QoS the output's writer offers (RustDDS's own
/// matching rule, `compliance_failure_wrt`): a reliable reader of a best-effort image
/// topic never matches, and publishing to it would fill the writer's history. Asked there
/// rather than polled: a reader is in that set no later than the writer matches it, so an
/// output a reader would have received is never held back. (A writer's own matched count
/// in ros2-client logs an ERROR for each ask before its first match.)
///
/// Nothing is published on a topic with no reader: a reliable RustDDS 0.15 writer with no
/// matched reader keeps every sample (up to 8192, whatever its KeepLast depth), so an
/// unread `pose` would hold megabytes at the node's rate, and an unread `/diagnostics` grow
/// for hours. The image decoders nobody reads are not run.
struct Audience {
    participant: rustdds::DomainParticipant,
    /// DDS topic name (`rt/...`) and offered QoS of each row of [`OUTPUTS`].
    outputs: Vec<(String, rustdds::QosPolicies)>,
}

impl Audience {
    fn new(participant: rustdds::DomainParticipant, cl: &CommandLine, p: &NodeParams) -> Self {
        let outputs = OUTPUTS
            .iter()
            .map(|spec| {
                let topic = format!("rt{}", cl.resolve_topic((spec.topic)(p)));
                (topic, rustdds::QosPolicies::from(&output_qos(spec, p)))
            })
            .collect();
        Audience {
            participant,
            outputs,
        }
    }

    /// The outputs somebody reads now.
    fn read(&self) -> OutputSet {
        let readers = self.participant.discovered_readers();
        OUTPUTS
            .iter()
            .zip(&self.outputs)
            .filter(|(_, (topic, offered))| {
                readers.iter().any(|r| {
                    let t = &r.subscription_topic_data;
                    t.topic_name == *topic && offered.compliance_failure_wrt(&t.qos()).is_none()
                })
            })
            .map(|(spec, _)| spec.output)
            .collect()
    }
}

fn output_qos(spec: &OutputSpec, p: &NodeParams) -> QosProfile {
    let (reliable, depth) = spec.qos.of(p);
    qos(reliable, depth)
}

/// A publisher of one output, of its row's type.
enum AnyPublisher {
    Image(Publisher<Image>),
    PoseStamped(Publisher<PoseStamped>),
    Odometry(Publisher<Odometry>),
    TFMessage(Publisher<TFMessage>),
    DiagnosticArray(Publisher<DiagnosticArray>),
}

/// The DDS side of the outputs: one publisher per row of [`OUTPUTS`].
struct DdsSink {
    publishers: Vec<AnyPublisher>,
}

impl DdsSink {
    fn advertise(node: &mut Node, cl: &CommandLine, p: &NodeParams) -> anyhow::Result<Self> {
        let mut publishers = Vec::with_capacity(OUTPUTS.len());
        for spec in &OUTPUTS {
            let (package, name) = spec.kind.ros_name();
            let type_name = MessageTypeName::new(package, name);
            let (t, resolved) = topic(node, cl, (spec.topic)(p), type_name, &output_qos(spec, p))?;
            tracing::info!("publishing {resolved}");
            let e = |e| anyhow::anyhow!("create publisher: {e:?}");
            publishers.push(match spec.kind {
                Kind::Image => AnyPublisher::Image(node.create_publisher(&t, None).map_err(e)?),
                Kind::PoseStamped => {
                    AnyPublisher::PoseStamped(node.create_publisher(&t, None).map_err(e)?)
                }
                Kind::Odometry => {
                    AnyPublisher::Odometry(node.create_publisher(&t, None).map_err(e)?)
                }
                Kind::TFMessage => {
                    AnyPublisher::TFMessage(node.create_publisher(&t, None).map_err(e)?)
                }
                Kind::DiagnosticArray => {
                    AnyPublisher::DiagnosticArray(node.create_publisher(&t, None).map_err(e)?)
                }
            });
        }
        Ok(DdsSink { publishers })
    }
}

impl Sink for &DdsSink {
    type Error = String;
    fn send(&mut self, output: Output, msg: OutputMessage, _log_ns: u64) -> Result<(), String> {
        fn e(e: impl std::fmt::Debug) -> String {
            format!("{e:?}")
        }
        match (&self.publishers[output as usize], msg) {
            (AnyPublisher::Image(p), OutputMessage::Image(m)) => p.publish(m).map_err(e),
            (AnyPublisher::PoseStamped(p), OutputMessage::PoseStamped(m)) => {
                p.publish(m).map_err(e)
            }
            (AnyPublisher::Odometry(p), OutputMessage::Odometry(m)) => p.publish(m).map_err(e),
            (AnyPublisher::TFMessage(p), OutputMessage::TFMessage(m)) => p.publish(m).map_err(e),
            (AnyPublisher::DiagnosticArray(p), OutputMessage::DiagnosticArray(m)) => {
                p.publish(m).map_err(e)
            }
            _ => Err(format!("{}: a message of another type", output.spec().name)),
        }
    }
}

/// State shared between the tokio side and the inference thread.
struct Shared {
    slot: LatestSlot<Paired<Image, Image>>,
    sync: Mutex<Synchronizer<Image, Image>>,
    diagnostics: Mutex<Diagnostics>,
    /// The pipeline's counters as of its last frame.
    counters: Mutex<PipelineCounters>,
    /// Messages the receive side could not deserialise, by cause.
    receive_rejects: Mutex<std::collections::BTreeMap<&'static str, u64>>,
    audience: Audience,
    sink: DdsSink,
    unsubscribed_skips: AtomicU64,
    unread_state_skips: AtomicU64,
    live: Arc<LiveParams>,
    reset: Arc<AtomicBool>,
    /// The latest `camera_info`: the intrinsics of the Rerun pinhole.
    camera_info: Mutex<Option<CameraInfo>>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// Creates topic `name` (resolved and remapped as the command line says).
fn topic(
    node: &mut Node,
    cl: &CommandLine,
    name: &str,
    type_name: MessageTypeName,
    q: &QosProfile,
) -> anyhow::Result<(rustdds::Topic, String)> {
    let resolved = cl.resolve_topic(name);
    let ros_name = Name::parse(&resolved)
        .map_err(|e| anyhow::anyhow!("topic `{resolved}` (from `{name}`): {e:?}"))?;
    let t = node
        .create_topic(&ros_name, type_name, q)
        .map_err(|e| anyhow::anyhow!("topic `{resolved}`: {e:?}"))?;
    Ok((t, resolved))
}

/// Subscribes to topic `name`; returns the subscription and the resolved name.
fn subscribe<M: 'static>(
    node: &mut Node,
    cl: &CommandLine,
    name: &str,
    type_name: MessageTypeName,
    q: &QosProfile,
) -> anyhow::Result<(Subscription<M>, String)> {
    let (t, resolved) = topic(node, cl, name, type_name, q)?;
    let sub = node
        .create_subscription::<M>(&t, None)
        .map_err(|e| anyhow::anyhow!("subscribe {resolved}: {e:?}"))?;
    Ok((sub, resolved))
}

/// The camera: raw, or image_transport's `compressed` on `camera_topic/compressed`.
enum CameraSubscription {
    Raw(Subscription<Image>),
    Compressed(Subscription<CompressedImage>),
}

/// The node's inputs, with their resolved names.
struct Inputs {
    camera: (CameraSubscription, String),
    /// `None` with flow_source internal.
    flow: Option<(Subscription<Image>, String)>,
    info: (Subscription<CameraInfo>, String),
    reset: (Subscription<Empty>, String),
}

impl Inputs {
    fn subscribe(node: &mut Node, cl: &CommandLine, p: &NodeParams) -> anyhow::Result<Self> {
        let input_qos = qos(p.input_reliable, p.input_qos_depth);
        let camera = p.image_transport.topic(&cl.resolve_topic(&p.camera_topic));
        let camera = match p.image_transport {
            ImageTransport::Raw => {
                let (s, n) = subscribe(node, cl, &camera, type_name::<Image>(), &input_qos)?;
                (CameraSubscription::Raw(s), n)
            }
            ImageTransport::Compressed => {
                let tn = type_name::<CompressedImage>();
                let (s, n) = subscribe(node, cl, &camera, tn, &input_qos)?;
                (CameraSubscription::Compressed(s), n)
            }
        };
        Ok(Inputs {
            camera,
            flow: match p.runtime.flow_source.uses_topic() {
                true => Some(subscribe(
                    node,
                    cl,
                    &p.flow_topic,
                    type_name::<Image>(),
                    &input_qos,
                )?),
                false => None,
            },
            info: subscribe(
                node,
                cl,
                &p.camera_info_topic,
                type_name::<CameraInfo>(),
                &input_qos,
            )?,
            reset: subscribe(
                node,
                cl,
                &p.reset_topic,
                MessageTypeName::new("std_msgs", "Empty"),
                &qos(true, 10),
            )?,
        })
    }
}

/// A refused input message: the cause it is counted under, and why.
type Refusal = (&'static str, String);

/// Runs `handle` on each message of `sub`. A message that does not deserialise (counted
/// under `undecodable` when given, else ignored) or that `handle` refuses is a counted
/// rejection with a rate-limited warning naming `topic`.
async fn receive<M: 'static + serde::de::DeserializeOwned>(
    shared: &Shared,
    (sub, topic): (&Subscription<M>, &str),
    undecodable: Option<&'static str>,
    mut handle: impl FnMut(M) -> Result<(), Refusal>,
) {
    let mut warn = WarnLimiter::new(Duration::from_secs(10));
    let mut stream = std::pin::pin!(sub.async_stream());
    while let Some(item) = stream.next().await {
        let refused = match item {
            Ok((msg, _)) => handle(msg).err(),
            Err(e) => undecodable.map(|cause| (cause, format!("{e:?}"))),
        };
        if let Some((cause, why)) = refused {
            count_reject(shared, cause);
            warn.warn(cause, &format_args!("{topic}: {why}"));
        }
    }
}

/// The camera stream into the synchroniser.
async fn receive_camera(shared: &Shared, (sub, topic): &(CameraSubscription, String)) {
    let on_camera = |img: Image| {
        lock(&shared.diagnostics).input();
        let stamp = img.header.stamp.to_nanos();
        let ready = lock(&shared.sync).push_camera(stamp, img, Instant::now());
        ready.into_iter().for_each(|p| {
            shared.slot.put(p);
        });
    };
    let undecodable = Some("camera_undecodable");
    match sub {
        CameraSubscription::Raw(sub) => {
            receive(shared, (sub, topic), undecodable, |img| {
                on_camera(img);
                Ok(())
            })
            .await
        }
        // A bad or truncated file is a counted rejection, as bad CDR is.
        CameraSubscription::Compressed(sub) => {
            receive(shared, (sub, topic), undecodable, |msg| {
                let img = scenefilter_msgs::compressed::decode(&msg)
                    .map_err(|e| ("camera_compressed_undecodable", e.to_string()))?;
                on_camera(img);
                Ok(())
            })
            .await
        }
    }
}

/// Runs the node until SIGINT or SIGTERM.
pub async fn run(cl: CommandLine, params: NodeParams) -> anyhow::Result<()> {
    let pipeline = load_pipeline(&params)?;
    let live = Arc::new(LiveParams {
        set: Mutex::new(cl.params.clone()),
        runtime: Mutex::new(params.runtime.clone()),
        generation: AtomicU64::new(0),
    });

    let context = RosEnv::from_env()?.context()?;
    let options = node_options(&cl.params, live.clone());
    let mut node = start_node(&context, &cl.namespace, &cl.node_name, options)?;
    if params.use_sim_time {
        node.set_parameter("use_sim_time", ParameterValue::Boolean(true))
            .map_err(|e| anyhow::anyhow!("use_sim_time: {e}"))?;
    }
    let inputs = Inputs::subscribe(&mut node, &cl, &params)?;
    // Optional ground truth (ground_truth_*_topic): per-frame scores in the Rerun log.
    let truth = Arc::new(LiveTruth::subscribe(&mut node, &cl, &params)?);
    let sink = DdsSink::advertise(&mut node, &cl, &params)?;
    let audience = Audience::new(context.domain_participant(), &cl, &params);
    let shared = Arc::new(Shared::new(&cl, &params, audience, sink, &pipeline, &live));

    let inference = spawn_inference(pipeline, &params, shared.clone(), truth.clone())?;
    let fqn = cl.fully_qualified_name();
    tracing::info!(
        "{fqn} up: {} + {} -> {}",
        inputs.camera.1,
        inputs
            .flow
            .as_ref()
            .map_or("internal flow", |f| f.1.as_str()),
        cl.resolve_topic(&params.segmentation_topic)
    );
    tokio::select! {
        _ = inputs.receive(&shared) => {},
        _ = truth.receive() => {},
        _ = housekeeping(&shared, &node, &live, params.diagnostics_period) => {},
        signal = shutdown_signal() => tracing::info!("{signal}: finishing the frame in flight"),
    }

    shared.slot.close();
    let joined = tokio::task::spawn_blocking(move || inference.join()).await;
    if !matches!(joined, Ok(Ok(()))) {
        tracing::error!("the inference thread ended abnormally");
    }
    publish_diagnostics(&shared, &node);
    let outputs = lock(&shared.diagnostics).outputs_total();
    tracing::info!("{fqn} stopped after {outputs} frames");
    if let Some(m) = truth.metrics() {
        tracing::info!("against ground truth: {}", serde_json::to_string(&m)?);
    }
    Ok(())
}

/// The network and the pipeline around it.
fn load_pipeline(params: &NodeParams) -> anyhow::Result<Pipeline> {
    let started = Instant::now();
    let (model, model_config) = load_model(params)?;
    tracing::info!(
        "network ready ({} backend, {} classes, input {}x{}) in {:.1} s",
        crate::pipeline::backend_kind(params.backend).describe(),
        model_config.num_classes(),
        params.input_width,
        params.input_height,
        started.elapsed().as_secs_f64()
    );
    let pipeline = Pipeline::new(model, PipelineConfig::from_params(params))
        .with_warn_interval(Duration::from_secs_f64(params.warn_interval));
    tracing::info!("inference: {}", pipeline.inference().as_str());
    Ok(pipeline)
}

impl Shared {
    fn new(
        cl: &CommandLine,
        params: &NodeParams,
        audience: Audience,
        sink: DdsSink,
        pipeline: &Pipeline,
        live: &Arc<LiveParams>,
    ) -> Shared {
        Shared {
            slot: LatestSlot::new(),
            sync: Mutex::new(Synchronizer::new(sync_config(&params.runtime))),
            diagnostics: Mutex::new(Diagnostics::new(
                format!("{}: perception", cl.node_name),
                cl.fully_qualified_name(),
            )),
            counters: Mutex::new(PipelineCounters::default()),
            receive_rejects: Mutex::new(Default::default()),
            audience,
            sink,
            unsubscribed_skips: AtomicU64::new(0),
            unread_state_skips: AtomicU64::new(0),
            live: live.clone(),
            reset: pipeline.reset_handle(),
            camera_info: Mutex::new(None),
        }
    }
}

/// The inference thread: runs the pipeline on the newest pair and publishes, until the
/// slot is closed; then closes the Rerun log.
fn spawn_inference(
    mut pipeline: Pipeline,
    params: &NodeParams,
    shared: Arc<Shared>,
    truth: Arc<LiveTruth>,
) -> anyhow::Result<std::thread::JoinHandle<()>> {
    let frames = Frames {
        odom: params.odom_frame.clone(),
        camera: params.camera_frame.clone(),
    };
    let viz = Visualizer::start(&params.rerun, "scenefilter").context("rerun")?;
    std::thread::Builder::new()
        .name("inference".into())
        .spawn(move || {
            inference_loop(&mut pipeline, &shared, &frames, viz.as_ref(), &truth);
            if let Some(viz) = viz {
                match viz.finish() {
                    Ok(s) => {
                        tracing::info!("rerun: {} frames logged, {} dropped", s.logged, s.dropped)
                    }
                    Err(e) => tracing::warn!("rerun: {e}"),
                }
            }
        })
        .context("starting the inference thread")
}

impl Inputs {
    /// The receive side, until an input stream ends: each loop only deserialises, pairs
    /// and hands over.
    async fn receive(&self, shared: &Shared) {
        let flow = async {
            let Some((sub, name)) = &self.flow else {
                return std::future::pending().await;
            };
            receive(shared, (sub, name), Some("flow_undecodable"), |img| {
                let stamp = img.header.stamp.to_nanos();
                let ready = lock(&shared.sync).push_flow(stamp, img, Instant::now());
                ready.into_iter().for_each(|p| {
                    shared.slot.put(p);
                });
                Ok(())
            })
            .await
        };
        let info = receive(shared, (&self.info.0, &self.info.1), None, |info| {
            tracing::trace!("camera_info {}x{}", info.width, info.height);
            *lock(&shared.camera_info) = Some(info);
            Ok(())
        });
        let reset = receive(shared, (&self.reset.0, &self.reset.1), None, |_| {
            tracing::info!("reset requested on {}", self.reset.1);
            shared.reset.store(true, Ordering::Release);
            Ok(())
        });
        tokio::select! {
            _ = receive_camera(shared, &self.camera) => tracing::warn!("camera stream ended"),
            _ = flow => tracing::warn!("flow stream ended"),
            _ = info => {},
            _ = reset => {},
        }
    }
}

/// Every 5 ms: applies run-time parameter changes to the synchroniser, times out pairs
/// that wait for a flow, and publishes `/diagnostics` every `period_s`.
async fn housekeeping(shared: &Shared, node: &Node, live: &LiveParams, period_s: f64) {
    let mut tick = tokio::time::interval(Duration::from_millis(5));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut last_generation = 0;
    let mut last_report = Instant::now();
    let period = Duration::from_secs_f64(period_s);
    loop {
        tick.tick().await;
        let generation = live.generation.load(Ordering::Acquire);
        if generation != last_generation {
            last_generation = generation;
            let rt = lock(&live.runtime).clone();
            lock(&shared.sync).set_config(sync_config(&rt));
        }
        let ready = lock(&shared.sync).poll(Instant::now());
        ready.into_iter().for_each(|p| {
            shared.slot.put(p);
        });
        if last_report.elapsed() >= period {
            last_report = Instant::now();
            // The report is made either way: it closes the window its rates cover.
            publish_diagnostics(shared, node);
        }
    }
}

fn count_reject(shared: &Shared, cause: &'static str) {
    *lock(&shared.receive_rejects).entry(cause).or_insert(0) += 1;
}

fn publish_diagnostics(shared: &Shared, node: &Node) {
    let sources = Sources {
        sync: lock(&shared.sync).counters(),
        slot: shared.slot.counters(),
        pipeline: {
            let mut c = lock(&shared.counters).clone();
            for (cause, n) in lock(&shared.receive_rejects).iter() {
                c.rejected.insert(cause, *n);
            }
            c
        },
        unsubscribed_skips: shared.unsubscribed_skips.load(Ordering::Relaxed),
        unread_state_skips: shared.unread_state_skips.load(Ordering::Relaxed),
    };
    let stamp = Time::from_nanos(node.time_now().to_nanos()).unwrap_or_default();
    let report = lock(&shared.diagnostics).report(stamp, &sources);
    if !shared.audience.read().contains(Output::Diagnostics) {
        return;
    }
    let msg = OutputMessage::DiagnosticArray(report);
    if let Err(e) = (&shared.sink).send(Output::Diagnostics, msg, 0) {
        tracing::warn!("publishing diagnostics: {e}");
    }
}

async fn shutdown_signal() -> &'static str {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => tokio::select! {
                _ = tokio::signal::ctrl_c() => "SIGINT",
                _ = term.recv() => "SIGTERM",
            },
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
                "SIGINT"
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
        "SIGINT"
    }
}

/// Logs the frame outputs that gained or lost their last reader since `before` (all of
/// them, at the first frame).
fn log_listener_changes(before: Option<OutputSet>, now: OutputSet) {
    for spec in OUTPUTS.iter().filter(|s| s.when != When::Report) {
        let heard = now.contains(spec.output);
        if before.map(|b| b.contains(spec.output)) != Some(heard) {
            if heard {
                tracing::info!("{}: read, publishing", spec.name);
            } else {
                tracing::info!("{}: no reader, not published", spec.name);
            }
        }
    }
}

fn inference_loop(
    pipeline: &mut Pipeline,
    shared: &Shared,
    frames: &Frames,
    viz: Option<&Visualizer>,
    truth: &LiveTruth,
) {
    let mut generation = 0;
    let mut logged_frames = 0u64;
    let mut publish_warn = WarnLimiter::new(Duration::from_secs(10));
    let mut heard: Option<OutputSet> = None;
    loop {
        let Some(pair) = shared.slot.take_timeout(Duration::from_millis(100)) else {
            if shared.slot.is_closed() {
                break;
            }
            continue;
        };
        let g = shared.live.generation.load(Ordering::Acquire);
        if g != generation {
            generation = g;
            pipeline.set_runtime(lock(&shared.live.runtime).clone());
        }
        // What to compute: the images somebody reads now.
        let built = shared.audience.read().images();
        let result = pipeline.process(&pair.camera, pair.flow.as_ref(), built.decoders());
        let Ok(out) = result else {
            // Counted and logged by the pipeline; nothing is published for it.
            *lock(&shared.counters) = pipeline.counters().clone();
            continue;
        };
        shared
            .unsubscribed_skips
            .fetch_add(built.images_left_out(), Ordering::Relaxed);
        let publish_tf = lock(&shared.live.runtime).publish_tf;
        // What to publish: what somebody reads after the step (a reader that came
        // during it gets the state outputs of this frame already).
        let read = shared.audience.read();
        log_listener_changes(heard.replace(read), read);
        let mut sink = &shared.sink;
        match outputs::deliver(&mut sink, &out, frames, built, read, publish_tf, 0) {
            Ok(delivery) => {
                shared
                    .unread_state_skips
                    .fetch_add(delivery.unread_state, Ordering::Relaxed);
                let mut d = lock(&shared.diagnostics);
                if delivery.error.is_some() {
                    d.publish_error();
                    publish_warn.warn("publish", &"publishing an output failed");
                }
                d.output(pair.received.elapsed(), out.step_time);
                drop(d);
                let scores = truth.frame(&out, logged_frames);
                if let Some(viz) = viz {
                    log_frame(viz, shared, &out, &pair, logged_frames, scores);
                    logged_frames += 1;
                }
            }
            Err(e) => {
                lock(&shared.diagnostics).publish_error();
                publish_warn.warn("encode", &format_args!("encoding outputs: {e}"));
            }
        }
        *lock(&shared.counters) = pipeline.counters().clone();
    }
}

/// The Rerun log of a published frame and its ground-truth scores.
fn log_frame(
    viz: &Visualizer,
    shared: &Shared,
    out: &FrameOutput,
    pair: &Paired<Image, Image>,
    frame_index: u64,
    scores: Vec<FrameLog>,
) {
    let mut log = crate::viz::frame_log_with_camera(out, frame_index, &pair.camera);
    // The real intrinsics when camera_info came, scaled to the log's images.
    if let (Some(default), Some(info)) = (log.camera, lock(&shared.camera_info).as_ref()) {
        if let Some(p) = crate::viz::pinhole_from_camera_info(info, default.width, default.height) {
            log.camera = Some(p);
        }
    }
    log.scalars.push((
        "latency_ms".into(),
        pair.received.elapsed().as_secs_f64() * 1e3,
    ));
    log.scalars
        .push(("dropped_frames".into(), viz.dropped() as f64));
    viz.log(log);
    scores.into_iter().for_each(|s| {
        viz.log(s);
    });
}
