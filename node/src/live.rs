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
    MessageTypeName, Name, Node, NodeOptions, ParameterValue, Publisher, QosProfile,
};
use scenefilter_msgs::builtin_interfaces::Time;
use scenefilter_msgs::diagnostic_msgs::DiagnosticArray;
use scenefilter_msgs::geometry_msgs::PoseStamped;
use scenefilter_msgs::nav_msgs::Odometry;
use scenefilter_msgs::sensor_msgs::{CameraInfo, CompressedImage, Image};
use scenefilter_msgs::tf2_msgs::TFMessage;
use scenefilter_msgs::RosMessage;
use serde::{Deserialize, Serialize};

use crate::diagnostics::{Diagnostics, Sources};
use crate::outputs::{self, Frames, ImageWants};
use crate::params::{CommandLine, ImageTransport, NodeParams, ParamSet, ParamValue, RuntimeParams};
use crate::pipeline::{load_model, Pipeline, PipelineConfig, PipelineCounters, Wants, WarnLimiter};
use crate::ros_context::{start_node, RosEnv};
use crate::slot::LatestSlot;
use crate::sync::{Paired, SyncConfig, Synchronizer};

/// `std_msgs/msg/Empty` as DDS carries it (one placeholder byte).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Empty {
    pub structure_needs_at_least_one_member: u8,
}

fn type_name<T: RosMessage>() -> MessageTypeName {
    MessageTypeName::new(T::PACKAGE, T::NAME)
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

/// Which outputs somebody reads. The image decoders nobody reads are not run, and nothing
/// is published on a topic with no reader: a reliable RustDDS 0.15 writer with no matched
/// reader keeps every sample (up to 8192, whatever its KeepLast depth), so an unread `pose`
/// held megabytes at the node's rate, and an unread `/diagnostics` grew for hours.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Listeners {
    segmentation: bool,
    segmentation_color: bool,
    depth: bool,
    pose: bool,
    odom: bool,
    tf: bool,
}

impl Listeners {
    fn named(&self) -> [(&'static str, bool); 6] {
        [
            ("segmentation", self.segmentation),
            ("segmentation_color", self.segmentation_color),
            ("depth", self.depth),
            ("pose", self.pose),
            ("odom", self.odom),
            ("tf", self.tf),
        ]
    }
}

/// The readers of the node's outputs, asked at each frame from the participant's
/// discovered readers (SEDP) whose requested QoS the output's writer offers (RustDDS's own
/// matching rule, `compliance_failure_wrt`): a reliable reader of a best-effort image
/// topic never matches, and publishing to it would fill the writer's history. Asked there
/// rather than polled: a reader is in that set no later than the writer matches it, so an
/// output a reader would have received is never held back. (A writer's own matched count
/// in ros2-client logs an ERROR for each ask before its first match.)
struct Audience {
    participant: rustdds::DomainParticipant,
    /// DDS topic name (`rt/...`) and offered QoS of segmentation, its colour image, depth,
    /// pose, odom and tf.
    outputs: [(String, rustdds::QosPolicies); 6],
    diagnostics: (String, rustdds::QosPolicies),
}

impl Audience {
    fn new(
        participant: rustdds::DomainParticipant,
        cl: &CommandLine,
        p: &NodeParams,
        image_qos: &QosProfile,
        state_qos: &QosProfile,
    ) -> Self {
        let output = |name: &str, qos: &QosProfile| {
            (
                format!("rt{}", cl.resolve_topic(name)),
                rustdds::QosPolicies::from(qos),
            )
        };
        Audience {
            participant,
            outputs: [
                output(&p.segmentation_topic, image_qos),
                output(&p.segmentation_color_topic, image_qos),
                output(&p.depth_topic, image_qos),
                output(&p.pose_topic, state_qos),
                output(&p.odom_topic, state_qos),
                output(&p.tf_topic, state_qos),
            ],
            diagnostics: output(&p.diagnostics_topic, state_qos),
        }
    }

    fn readers(&self) -> Vec<rustdds::discovery::DiscoveredReaderData> {
        self.participant.discovered_readers()
    }

    fn reads(
        readers: &[rustdds::discovery::DiscoveredReaderData],
        (topic, offered): &(String, rustdds::QosPolicies),
    ) -> bool {
        readers.iter().any(|r| {
            let t = &r.subscription_topic_data;
            t.topic_name == *topic && offered.compliance_failure_wrt(&t.qos()).is_none()
        })
    }

    fn listeners(&self) -> Listeners {
        let readers = self.readers();
        let [segmentation, segmentation_color, depth, pose, odom, tf] =
            self.outputs.each_ref().map(|o| Self::reads(&readers, o));
        Listeners {
            segmentation,
            segmentation_color,
            depth,
            pose,
            odom,
            tf,
        }
    }

    fn reads_diagnostics(&self) -> bool {
        Self::reads(&self.readers(), &self.diagnostics)
    }
}

struct Publishers {
    segmentation: Publisher<Image>,
    segmentation_color: Publisher<Image>,
    depth: Publisher<Image>,
    pose: Publisher<PoseStamped>,
    odom: Publisher<Odometry>,
    tf: Publisher<TFMessage>,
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

/// Runs the node until SIGINT or SIGTERM.
pub async fn run(cl: CommandLine, params: NodeParams) -> anyhow::Result<()> {
    let started = Instant::now();
    let (model, model_config) = load_model(&params)?;
    tracing::info!(
        "network ready ({} backend, {} classes, input {}x{}) in {:.1} s",
        params.backend.describe(),
        model_config.num_classes(),
        params.input_width,
        params.input_height,
        started.elapsed().as_secs_f64()
    );
    let live = Arc::new(LiveParams {
        set: Mutex::new(cl.params.clone()),
        runtime: Mutex::new(params.runtime.clone()),
        generation: AtomicU64::new(0),
    });
    let env = RosEnv::from_env()?;
    let context = env.context()?;
    let mut node = start_node(
        &context,
        &cl.namespace,
        &cl.node_name,
        node_options(&cl.params, live.clone()),
    )?;
    if params.use_sim_time {
        node.set_parameter("use_sim_time", ParameterValue::Boolean(true))
            .map_err(|e| anyhow::anyhow!("use_sim_time: {e}"))?;
    }
    let fqn = cl.fully_qualified_name();

    let topic = |node: &mut Node, name: &str, tn: MessageTypeName, q: &QosProfile| {
        let resolved = cl.resolve_topic(name);
        let ros_name = Name::parse(&resolved)
            .map_err(|e| anyhow::anyhow!("topic `{resolved}` (from `{name}`): {e:?}"))?;
        node.create_topic(&ros_name, tn, q)
            .map_err(|e| anyhow::anyhow!("topic `{resolved}`: {e:?}"))
            .map(|t| (t, resolved))
    };
    let input_qos = qos(params.input_reliable, params.input_qos_depth);
    let image_qos = qos(params.image_reliable, params.image_qos_depth);
    let state_qos = qos(true, params.state_qos_depth);

    // The camera: raw, or image_transport's `compressed` on `camera_topic/compressed`.
    let camera_source = params
        .image_transport
        .topic(&cl.resolve_topic(&params.camera_topic));
    let camera_type = match params.image_transport {
        ImageTransport::Raw => type_name::<Image>(),
        ImageTransport::Compressed => type_name::<CompressedImage>(),
    };
    let (camera_topic, camera_name) = topic(&mut node, &camera_source, camera_type, &input_qos)?;
    let (flow_topic, flow_name) = topic(
        &mut node,
        &params.flow_topic,
        type_name::<Image>(),
        &input_qos,
    )?;
    let (info_topic, _) = topic(
        &mut node,
        &params.camera_info_topic,
        type_name::<CameraInfo>(),
        &input_qos,
    )?;
    let (reset_topic, reset_name) = topic(
        &mut node,
        &params.reset_topic,
        MessageTypeName::new("std_msgs", "Empty"),
        &qos(true, 10),
    )?;
    let (camera_sub, compressed_sub) = match params.image_transport {
        ImageTransport::Raw => (
            Some(
                node.create_subscription::<Image>(&camera_topic, None)
                    .map_err(|e| anyhow::anyhow!("subscribe {camera_name}: {e:?}"))?,
            ),
            None,
        ),
        ImageTransport::Compressed => (
            None,
            Some(
                node.create_subscription::<CompressedImage>(&camera_topic, None)
                    .map_err(|e| anyhow::anyhow!("subscribe {camera_name}: {e:?}"))?,
            ),
        ),
    };
    let flow_sub = node
        .create_subscription::<Image>(&flow_topic, None)
        .map_err(|e| anyhow::anyhow!("subscribe {flow_name}: {e:?}"))?;
    let info_sub = node
        .create_subscription::<CameraInfo>(&info_topic, None)
        .map_err(|e| anyhow::anyhow!("subscribe camera_info: {e:?}"))?;
    let reset_sub = node
        .create_subscription::<Empty>(&reset_topic, None)
        .map_err(|e| anyhow::anyhow!("subscribe {reset_name}: {e:?}"))?;
    // Optional ground truth (ground_truth_*_topic): per-frame scores in the Rerun log.
    let truth = Arc::new(crate::ground_truth::LiveTruth::subscribe(
        &mut node, &cl, &params,
    )?);

    let publisher = |node: &mut Node, name: &str, tn: MessageTypeName, q: &QosProfile| {
        let (t, resolved) = topic(node, name, tn, q)?;
        tracing::info!("publishing {resolved}");
        anyhow::Ok(t)
    };
    let seg_t = publisher(
        &mut node,
        &params.segmentation_topic,
        type_name::<Image>(),
        &image_qos,
    )?;
    let color_t = publisher(
        &mut node,
        &params.segmentation_color_topic,
        type_name::<Image>(),
        &image_qos,
    )?;
    let depth_t = publisher(
        &mut node,
        &params.depth_topic,
        type_name::<Image>(),
        &image_qos,
    )?;
    let pose_t = publisher(
        &mut node,
        &params.pose_topic,
        type_name::<PoseStamped>(),
        &state_qos,
    )?;
    let odom_t = publisher(
        &mut node,
        &params.odom_topic,
        type_name::<Odometry>(),
        &state_qos,
    )?;
    let tf_t = publisher(
        &mut node,
        &params.tf_topic,
        type_name::<TFMessage>(),
        &state_qos,
    )?;
    let diag_t = publisher(
        &mut node,
        &params.diagnostics_topic,
        type_name::<DiagnosticArray>(),
        &state_qos,
    )?;
    let create_err = |e| anyhow::anyhow!("create publisher: {e:?}");
    let publishers = Arc::new(Publishers {
        segmentation: node.create_publisher(&seg_t, None).map_err(create_err)?,
        segmentation_color: node.create_publisher(&color_t, None).map_err(create_err)?,
        depth: node.create_publisher(&depth_t, None).map_err(create_err)?,
        pose: node.create_publisher(&pose_t, None).map_err(create_err)?,
        odom: node.create_publisher(&odom_t, None).map_err(create_err)?,
        tf: node.create_publisher(&tf_t, None).map_err(create_err)?,
    });
    let diag_pub: Publisher<DiagnosticArray> =
        node.create_publisher(&diag_t, None).map_err(create_err)?;

    let mut pipeline = Pipeline::new(model, PipelineConfig::from_params(&params))
        .with_warn_interval(Duration::from_secs_f64(params.warn_interval));
    let shared = Arc::new(Shared {
        slot: LatestSlot::new(),
        sync: Mutex::new(Synchronizer::new(sync_config(&params.runtime))),
        diagnostics: Mutex::new(Diagnostics::new(
            format!("{}: perception", cl.node_name),
            fqn.clone(),
        )),
        counters: Mutex::new(PipelineCounters::default()),
        receive_rejects: Mutex::new(Default::default()),
        audience: Audience::new(
            context.domain_participant(),
            &cl,
            &params,
            &image_qos,
            &state_qos,
        ),
        unsubscribed_skips: AtomicU64::new(0),
        unread_state_skips: AtomicU64::new(0),
        live: live.clone(),
        reset: pipeline.reset_handle(),
        camera_info: Mutex::new(None),
    });
    tracing::info!("inference: {}", pipeline.inference().as_str());

    let frames = Frames {
        odom: params.odom_frame.clone(),
        camera: params.camera_frame.clone(),
    };
    let viz = crate::viz::Visualizer::start(&params.rerun, "scenefilter").context("rerun")?;
    let inference = {
        let shared = shared.clone();
        let publishers = publishers.clone();
        let truth = truth.clone();
        std::thread::Builder::new()
            .name("inference".into())
            .spawn(move || {
                inference_loop(
                    &mut pipeline,
                    &shared,
                    &publishers,
                    &frames,
                    viz.as_ref(),
                    &truth,
                );
                if let Some(viz) = viz {
                    match viz.finish() {
                        Ok(s) => tracing::info!(
                            "rerun: {} frames logged, {} dropped",
                            s.logged,
                            s.dropped
                        ),
                        Err(e) => tracing::warn!("rerun: {e}"),
                    }
                }
            })
            .context("starting the inference thread")?
    };
    tracing::info!(
        "{fqn} up: {} + {} -> {}",
        camera_name,
        flow_name,
        cl.resolve_topic(&params.segmentation_topic)
    );

    // The receive side: each loop only deserialises, pairs and hands over.
    let on_camera = |img: Image| {
        lock(&shared.diagnostics).input();
        let stamp = img.header.stamp.to_nanos();
        let ready = lock(&shared.sync).push_camera(stamp, img, Instant::now());
        ready.into_iter().for_each(|p| {
            shared.slot.put(p);
        });
    };
    let camera_loop = async {
        let mut warn = WarnLimiter::new(Duration::from_secs(10));
        if let Some(sub) = &camera_sub {
            let mut stream = std::pin::pin!(sub.async_stream());
            while let Some(item) = stream.next().await {
                match item {
                    Ok((img, _)) => on_camera(img),
                    Err(e) => {
                        count_reject(&shared, "camera_undecodable");
                        warn.warn("camera_undecodable", &format_args!("{camera_name}: {e:?}"));
                    }
                }
            }
        } else if let Some(sub) = &compressed_sub {
            let mut stream = std::pin::pin!(sub.async_stream());
            while let Some(item) = stream.next().await {
                match item {
                    // A bad or truncated file is a counted rejection, as bad CDR is.
                    Ok((msg, _)) => match scenefilter_msgs::compressed::decode(&msg) {
                        Ok(img) => on_camera(img),
                        Err(e) => {
                            count_reject(&shared, "camera_compressed_undecodable");
                            warn.warn(
                                "camera_compressed_undecodable",
                                &format_args!("{camera_name}: {e}"),
                            );
                        }
                    },
                    Err(e) => {
                        count_reject(&shared, "camera_undecodable");
                        warn.warn("camera_undecodable", &format_args!("{camera_name}: {e:?}"));
                    }
                }
            }
        }
    };
    let flow_loop = async {
        let mut stream = std::pin::pin!(flow_sub.async_stream());
        let mut warn = WarnLimiter::new(Duration::from_secs(10));
        while let Some(item) = stream.next().await {
            match item {
                Ok((img, _)) => {
                    let stamp = img.header.stamp.to_nanos();
                    let ready = lock(&shared.sync).push_flow(stamp, img, Instant::now());
                    ready.into_iter().for_each(|p| {
                        shared.slot.put(p);
                    });
                }
                Err(e) => {
                    count_reject(&shared, "flow_undecodable");
                    warn.warn("flow_undecodable", &format_args!("{flow_name}: {e:?}"));
                }
            }
        }
    };
    let info_loop = async {
        let mut stream = std::pin::pin!(info_sub.async_stream());
        while let Some(item) = stream.next().await {
            if let Ok((info, _)) = item {
                tracing::trace!("camera_info {}x{}", info.width, info.height);
                *lock(&shared.camera_info) = Some(info);
            }
        }
    };
    let reset_loop = async {
        let mut stream = std::pin::pin!(reset_sub.async_stream());
        while let Some(item) = stream.next().await {
            if item.is_ok() {
                tracing::info!("reset requested on {reset_name}");
                shared.reset.store(true, Ordering::Release);
            }
        }
    };
    let housekeeping = async {
        let mut tick = tokio::time::interval(Duration::from_millis(5));
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut last_generation = 0;
        let mut last_report = Instant::now();
        let period = Duration::from_secs_f64(params.diagnostics_period);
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
                publish_diagnostics(&shared, &node, &diag_pub);
            }
        }
    };

    tokio::select! {
        _ = camera_loop => tracing::warn!("camera stream ended"),
        _ = flow_loop => tracing::warn!("flow stream ended"),
        _ = info_loop => {},
        _ = reset_loop => {},
        _ = truth.receive() => {},
        _ = housekeeping => {},
        signal = shutdown_signal() => tracing::info!("{signal}: finishing the frame in flight"),
    }
    shared.slot.close();
    let joined = tokio::task::spawn_blocking(move || inference.join()).await;
    if !matches!(joined, Ok(Ok(()))) {
        tracing::error!("the inference thread ended abnormally");
    }
    publish_diagnostics(&shared, &node, &diag_pub);
    let outputs = lock(&shared.diagnostics).outputs_total();
    tracing::info!("{fqn} stopped after {outputs} frames");
    if let Some(m) = truth.metrics() {
        tracing::info!("against ground truth: {}", serde_json::to_string(&m)?);
    }
    Ok(())
}

fn count_reject(shared: &Shared, cause: &'static str) {
    *lock(&shared.receive_rejects).entry(cause).or_insert(0) += 1;
}

fn publish_diagnostics(shared: &Shared, node: &Node, publisher: &Publisher<DiagnosticArray>) {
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
    if !shared.audience.reads_diagnostics() {
        return;
    }
    if let Err(e) = publisher.publish(report) {
        tracing::warn!("publishing diagnostics: {e:?}");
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

/// Logs the outputs that gained or lost their last reader since `before` (all of them, at
/// the first frame).
fn log_listener_changes(before: Option<Listeners>, now: Listeners) {
    for (i, (name, heard)) in now.named().into_iter().enumerate() {
        if before.map(|b| b.named()[i].1) != Some(heard) {
            if heard {
                tracing::info!("{name}: read, publishing");
            } else {
                tracing::info!("{name}: no reader, not published");
            }
        }
    }
}

fn inference_loop(
    pipeline: &mut Pipeline,
    shared: &Shared,
    publishers: &Publishers,
    frames: &Frames,
    viz: Option<&crate::viz::Visualizer>,
    truth: &crate::ground_truth::LiveTruth,
) {
    let mut generation = 0;
    let mut logged_frames = 0u64;
    let mut publish_warn = WarnLimiter::new(Duration::from_secs(10));
    let mut heard: Option<Listeners> = None;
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
        let l = shared.audience.listeners();
        let image_wants = ImageWants {
            segmentation: l.segmentation,
            segmentation_color: l.segmentation_color,
            depth: l.depth,
        };
        let wants = Wants {
            class_ids: image_wants.segmentation || image_wants.segmentation_color,
            depth: image_wants.depth,
        };
        let skipped = [
            image_wants.segmentation,
            image_wants.segmentation_color,
            image_wants.depth,
        ]
        .iter()
        .filter(|w| !**w)
        .count();
        let result = pipeline.process(&pair.camera, pair.flow.as_ref(), wants);
        let out = match result {
            Ok(out) => out,
            Err(_) => {
                // Counted and logged by the pipeline; nothing is published for it.
                *lock(&shared.counters) = pipeline.counters().clone();
                continue;
            }
        };
        shared
            .unsubscribed_skips
            .fetch_add(skipped as u64, Ordering::Relaxed);
        let publish_tf = lock(&shared.live.runtime).publish_tf;
        // What to publish: what somebody reads after the step (a reader that came
        // during it gets the state outputs of this frame already).
        let l = shared.audience.listeners();
        log_listener_changes(heard.replace(l), l);
        match outputs::build(&out, frames, image_wants) {
            Ok(msgs) => {
                let mut failed = false;
                if let Some(m) = msgs.segmentation.filter(|_| l.segmentation) {
                    failed |= publishers.segmentation.publish(m).is_err();
                }
                if let Some(m) = msgs.segmentation_color.filter(|_| l.segmentation_color) {
                    failed |= publishers.segmentation_color.publish(m).is_err();
                }
                if let Some(m) = msgs.depth.filter(|_| l.depth) {
                    failed |= publishers.depth.publish(m).is_err();
                }
                if l.pose {
                    failed |= publishers.pose.publish(msgs.pose).is_err();
                }
                if l.odom {
                    failed |= publishers.odom.publish(msgs.odom).is_err();
                }
                if publish_tf && l.tf {
                    failed |= publishers.tf.publish(msgs.tf).is_err();
                }
                let unread = [!l.pose, !l.odom, publish_tf && !l.tf];
                shared.unread_state_skips.fetch_add(
                    unread.iter().filter(|u| **u).count() as u64,
                    Ordering::Relaxed,
                );
                let mut d = lock(&shared.diagnostics);
                if failed {
                    d.publish_error();
                    publish_warn.warn("publish", &"publishing an output failed");
                }
                d.output(pair.received.elapsed(), out.step_time);
                drop(d);
                let scores = truth.frame(&out, logged_frames);
                if let Some(viz) = viz {
                    let mut log =
                        crate::viz::frame_log_with_camera(&out, logged_frames, &pair.camera);
                    // The real intrinsics when camera_info came, scaled to the log's images.
                    if let (Some(default), Some(info)) =
                        (log.camera, lock(&shared.camera_info).as_ref())
                    {
                        if let Some(p) =
                            outputs::pinhole_from_camera_info(info, default.width, default.height)
                        {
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
