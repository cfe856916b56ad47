//! The live ROS 2 node: subscriptions, synchroniser, latest-frame slot, the inference
//! thread, publications, `/diagnostics`, run-time parameters and clean shutdown.
//!
//! Threads: the DDS receive loops run on tokio and only deserialise, pair by stamp and
//! put into the [`LatestSlot`]; they never wait on inference. A std thread takes the
//! newest pair and decodes and resizes it for the network; a second takes the newest
//! frame so prepared, runs the [`Pipeline`] and publishes (see [`inference`]).
//! SIGINT/SIGTERM close the slot; both threads finish the frames in flight, the inference
//! thread publishes them and exits, then the last diagnostics go out.
//!
//! A managed node (`managed`) starts unconfigured and is driven by the lifecycle
//! services: configure makes the pipeline, subscriptions and publishers ([`Configured`]),
//! activate and deactivate open and close the sink, cleanup and shutdown drop it all.
//!
//! The files, by role: [`inputs`] (subscriptions and the receive side), [`sink`] (the
//! publishers and who reads them), [`param_services`] (the parameter services),
//! [`inference`] (the inference thread), [`lifecycle`] and [`managed`] (the managed
//! node's state machine and services); this file starts them and runs the housekeeping.

mod inference;
mod inputs;
mod lifecycle;
mod managed;
mod param_services;
mod shared;
mod sink;
mod topics;

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use ros2_client::{Node, ParameterValue};
use scenefilter_msgs::builtin_interfaces::Time;

use crate::diagnostics::{Diagnostics, Sources};
use crate::ground_truth::LiveTruth;
use crate::outputs::{Output, OutputMessage, Sink};
use crate::params::qos_overrides::{self, Role};
use crate::params::{CommandLine, NodeParams, ParamSet, RuntimeParams};
use crate::pipeline::{load_model, Pipeline, PipelineConfig, PipelineCounters};
use crate::qos::Qos;
use crate::ros_context::{start_node, RosEnv};
use crate::slot::LatestSlot;
use crate::sync::{SyncConfig, Synchronizer};

use crate::lock::lock;
pub use inputs::Empty;
use inputs::Inputs;
use lifecycle::Work;
use managed::LifecycleServices;
use param_services::LiveParams;
use shared::Shared;
use sink::{Audience, DdsSink};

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

/// Runs the node on a tokio runtime of its own (2 workers) until SIGINT or SIGTERM. The
/// DDS participant outlives the runtime: the tasks holding readers and writers end before
/// it does, so RustDDS still has its event loop to unregister them with at exit.
pub fn run_blocking(cl: CommandLine, params: NodeParams) -> anyhow::Result<()> {
    let context = RosEnv::from_env()?.context()?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| anyhow::anyhow!("starting the tokio runtime: {e}"))?;
    let result = runtime.block_on(run(cl, params, &context));
    drop(runtime);
    drop(context);
    result
}

/// Runs the node until SIGINT or SIGTERM: configured and active from the start, or, when
/// `managed`, unconfigured until `~/change_state` says otherwise.
pub async fn run(
    cl: CommandLine,
    params: NodeParams,
    context: &ros2_client::Context,
) -> anyhow::Result<()> {
    let declared = with_qos_parameters(&cl, &params)?;
    let live = LiveParams::new(&declared, &params.runtime);
    let options = param_services::node_options(&declared, live.clone());
    let mut node = start_node(context, &cl.namespace, &cl.node_name, options)?;
    if params.use_sim_time {
        node.set_parameter("use_sim_time", ParameterValue::Boolean(true))
            .map_err(|e| anyhow::anyhow!("use_sim_time: {e}"))?;
    }
    let mut services = None;
    let mut configured = None;
    if params.managed {
        services = Some(LifecycleServices::create(&mut node, &cl)?);
        tracing::info!("{}: managed, unconfigured", cl.fully_qualified_name());
    } else {
        let c = Configured::start(context, &mut node, &cl, &params, &live)?;
        c.shared.sink.set_active(true);
        configured = Some(c);
    }
    let mut signal = std::pin::pin!(shutdown_signal());
    loop {
        let event = {
            let work = async {
                match &configured {
                    Some(c) => c.serve(&node, &live, params.diagnostics_period).await,
                    None => std::future::pending().await,
                }
            };
            let request = async {
                match &services {
                    Some(s) => s.next().await,
                    None => std::future::pending().await,
                }
            };
            tokio::select! {
                r = request => Event::Request(r),
                _ = work => Event::InputEnded,
                s = &mut signal => Event::Signal(s),
            }
        };
        match event {
            Event::Request(r) => {
                let Some(s) = services.as_mut() else { continue };
                let Some((id, transition)) = s.answer(r).await else {
                    continue;
                };
                s.change_state(id, &transition, |work| {
                    let step = Transitions {
                        context,
                        node: &mut node,
                        cl: &cl,
                        params: &params,
                        live: &live,
                    };
                    step.run(work, &mut configured)
                })
                .await;
            }
            Event::InputEnded => break,
            Event::Signal(signal) => {
                tracing::info!("{signal}: finishing the frame in flight");
                break;
            }
        }
    }
    if let Some(c) = configured {
        c.stop(&node)?;
    }
    Ok(())
}

/// The parameters with, as rclcpp declares them, every `qos_overrides.` parameter of
/// every output (publisher) and input (subscription) at the value in force. An override
/// of a topic the node neither publishes nor subscribes to is an error naming it.
fn with_qos_parameters(cl: &CommandLine, p: &NodeParams) -> anyhow::Result<ParamSet> {
    let ends: Vec<(String, Role, Qos)> = sink::output_topics(cl, p)
        .into_iter()
        .map(|(t, q)| (t, Role::Publisher, q))
        .chain(
            inputs::input_topics(cl, p)
                .into_iter()
                .map(|(t, q)| (t, Role::Subscription, q)),
        )
        .collect();
    for (topic, role) in p.qos_overrides.keys() {
        if !ends.iter().any(|(t, r, _)| t == topic && *r == role) {
            let ours: Vec<&str> = ends
                .iter()
                .filter(|(_, r, _)| *r == role)
                .map(|(t, _, _)| t.as_str())
                .collect();
            anyhow::bail!(
                "qos_overrides.{topic}.{}.*: the node has no {} on {topic} (it has {})",
                role.as_str(),
                role.as_str(),
                ours.join(", ")
            );
        }
    }
    let mut set = cl.params.clone();
    for (topic, role, q) in ends {
        for (policy, value) in q.values() {
            set.set(&qos_overrides::name(&topic, role, policy), value)?;
        }
    }
    Ok(set)
}

/// What the main loop waits for.
enum Event {
    Request(managed::Request),
    InputEnded,
    Signal(&'static str),
}

/// What the work of a lifecycle transition needs.
struct Transitions<'a> {
    context: &'a ros2_client::Context,
    node: &'a mut Node,
    cl: &'a CommandLine,
    params: &'a NodeParams,
    live: &'a Arc<LiveParams>,
}

impl Transitions<'_> {
    /// Does `work`; false when it failed (logged).
    fn run(self, work: Work, configured: &mut Option<Configured>) -> bool {
        match work {
            Work::Configure => {
                match Configured::start(self.context, self.node, self.cl, self.params, self.live) {
                    Ok(c) => {
                        *configured = Some(c);
                        true
                    }
                    Err(e) => {
                        tracing::error!("configure: {e:#}");
                        false
                    }
                }
            }
            Work::Activate | Work::Deactivate => {
                if let Some(c) = configured {
                    c.shared.sink.set_active(work == Work::Activate);
                }
                true
            }
            Work::Cleanup | Work::Shutdown => match configured.take() {
                Some(c) => c
                    .stop(self.node)
                    .map_err(|e| tracing::error!("{e:#}"))
                    .is_ok(),
                None => true,
            },
        }
    }
}

/// What configure makes: the pipeline on its thread, the subscriptions and publishers.
struct Configured {
    shared: Arc<Shared>,
    inputs: Inputs,
    truth: Arc<LiveTruth>,
    inference: std::thread::JoinHandle<()>,
    fqn: String,
}

impl Configured {
    /// Loads the network, subscribes, advertises and starts the inference thread
    /// (publishing only once the sink is active).
    fn start(
        context: &ros2_client::Context,
        node: &mut Node,
        cl: &CommandLine,
        params: &NodeParams,
        live: &Arc<LiveParams>,
    ) -> anyhow::Result<Self> {
        let pipeline = load_pipeline(params)?;
        let inputs = Inputs::subscribe(node, cl, params)?;
        // Optional ground truth (ground_truth_*_topic): per-frame scores in the Rerun log.
        let truth = Arc::new(LiveTruth::subscribe(node, cl, params)?);
        let sink = DdsSink::advertise(node, cl, params)?;
        let audience = Audience::new(context.domain_participant(), cl, params);
        let shared = Arc::new(Shared::new(cl, params, audience, sink, &pipeline, live));
        let inference = inference::spawn(pipeline, params, shared.clone(), truth.clone())?;
        let fqn = cl.fully_qualified_name();
        let (camera, flow) = inputs.names();
        let segmentation = cl.resolve_topic(&params.segmentation_topic);
        tracing::info!("{fqn} up: {camera} + {flow} -> {segmentation}");
        Ok(Configured {
            shared,
            inputs,
            truth,
            inference,
            fqn,
        })
    }

    /// The receive side and the housekeeping, until an input stream ends.
    async fn serve(&self, node: &Node, live: &LiveParams, diagnostics_period: f64) {
        tokio::select! {
            _ = self.inputs.receive(&self.shared) => {},
            _ = self.truth.receive() => {},
            _ = housekeeping(&self.shared, node, live, diagnostics_period) => {},
        }
    }

    /// Closes the slot, lets the threads behind it finish the frames in flight, sends the
    /// last diagnostics; the subscriptions and publishers go with `self`.
    fn stop(self, node: &Node) -> anyhow::Result<()> {
        self.shared.slot.close();
        if self.inference.join().is_err() {
            tracing::error!("the inference thread ended abnormally");
        }
        publish_diagnostics(&self.shared, node);
        let outputs = lock(&self.shared.diagnostics).outputs_total();
        tracing::info!("{} stopped after {outputs} frames", self.fqn);
        if let Some(m) = self.truth.metrics() {
            tracing::info!("against ground truth: {}", serde_json::to_string(&m)?);
        }
        Ok(())
    }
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
            prepared: LatestSlot::new(),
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

    /// Image outputs not built for want of a reader.
    fn count_unsubscribed(&self, n: u64) {
        self.unsubscribed_skips.fetch_add(n, Ordering::Relaxed);
    }

    /// State outputs built but not sent for want of a reader.
    fn count_unread_state(&self, n: u64) {
        self.unread_state_skips.fetch_add(n, Ordering::Relaxed);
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
        let generation = live.generation();
        if generation != last_generation {
            last_generation = generation;
            lock(&shared.sync).set_config(sync_config(&live.runtime()));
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

fn publish_diagnostics(shared: &Shared, node: &Node) {
    let sources = Sources {
        sync: lock(&shared.sync).counters(),
        slot: shared.slot.counters().then(shared.prepared.counters()),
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
