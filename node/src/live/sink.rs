//! The outputs on DDS: one publisher per row of [`OUTPUTS`] ([`DdsSink`]) and who reads
//! them now ([`Audience`]).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

use ros2_client::{MessageTypeName, Node, Publisher};
use scenefilter_msgs::diagnostic_msgs::DiagnosticArray;
use scenefilter_msgs::geometry_msgs::PoseStamped;
use scenefilter_msgs::nav_msgs::Odometry;
use scenefilter_msgs::sensor_msgs::Image;
use scenefilter_msgs::tf2_msgs::TFMessage;

use super::topics::topic;
use crate::outputs::{Kind, Output, OutputMessage, OutputSet, Sink, OUTPUTS};
use crate::params::qos_overrides::Role;
use crate::params::{CommandLine, NodeParams};
use crate::pipeline::WarnLimiter;
use crate::qos::Qos;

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
pub(super) struct Audience {
    participant: rustdds::DomainParticipant,
    /// DDS topic name (`rt/...`) and offered QoS of each row of [`OUTPUTS`].
    outputs: Vec<(String, rustdds::QosPolicies)>,
}

impl Audience {
    pub(super) fn new(
        participant: rustdds::DomainParticipant,
        cl: &CommandLine,
        p: &NodeParams,
    ) -> Self {
        let outputs = output_topics(cl, p)
            .into_iter()
            .map(|(topic, q)| {
                (
                    format!("rt{topic}"),
                    rustdds::QosPolicies::from(&q.profile()),
                )
            })
            .collect();
        Audience {
            participant,
            outputs,
        }
    }

    /// The outputs somebody reads now.
    pub(super) fn read(&self) -> OutputSet {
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

/// Each output's resolved topic and QoS (its class's, with its `qos_overrides.`), in the
/// order of [`OUTPUTS`].
pub(super) fn output_topics(cl: &CommandLine, p: &NodeParams) -> Vec<(String, Qos)> {
    OUTPUTS
        .iter()
        .map(|spec| {
            let topic = cl.resolve_topic((spec.topic)(p));
            let (reliable, depth) = spec.qos.of(p);
            let q = Qos::new(reliable, depth).with(p.qos_overrides.get(&topic, Role::Publisher));
            (topic, q)
        })
        .collect()
}

/// A publisher of one output, of its row's type.
enum AnyPublisher {
    Image(Publisher<Image>),
    PoseStamped(Publisher<PoseStamped>),
    Odometry(Publisher<Odometry>),
    TFMessage(Publisher<TFMessage>),
    DiagnosticArray(Publisher<DiagnosticArray>),
}

/// The DDS side of the outputs: one publisher per row of [`OUTPUTS`], open only while
/// active (a managed node's inactive state sends nothing, as rclcpp's lifecycle publishers
/// do). Image outputs leave from a thread of their own, at least `image_spacing` apart, so
/// that the spacing never holds up the inference thread.
pub(super) struct DdsSink {
    publishers: Arc<Vec<AnyPublisher>>,
    active: Arc<AtomicBool>,
    images: Option<mpsc::Sender<(usize, Image)>>,
    image_thread: Option<std::thread::JoinHandle<()>>,
}

impl DdsSink {
    pub(super) fn advertise(
        node: &mut Node,
        cl: &CommandLine,
        p: &NodeParams,
    ) -> anyhow::Result<Self> {
        let mut publishers = Vec::with_capacity(OUTPUTS.len());
        for (spec, (resolved, q)) in OUTPUTS.iter().zip(output_topics(cl, p)) {
            let (package, name) = spec.kind.ros_name();
            let type_name = MessageTypeName::new(package, name);
            let (t, _) = topic(node, cl, &resolved, type_name, &q.profile())?;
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
        let publishers = Arc::new(publishers);
        let active = Arc::new(AtomicBool::new(false));
        let (tx, rx) = mpsc::channel();
        let spacing = Duration::from_secs_f64(p.image_spacing);
        let image_thread = {
            let (publishers, active) = (publishers.clone(), active.clone());
            std::thread::Builder::new()
                .name("image-outputs".into())
                .spawn(move || send_images(&rx, &publishers, &active, spacing))?
        };
        Ok(DdsSink {
            publishers,
            active,
            images: Some(tx),
            image_thread: Some(image_thread),
        })
    }

    /// Opens (activate) or closes (deactivate) the sink.
    pub(super) fn set_active(&self, active: bool) {
        self.active.store(active, Ordering::Release);
    }

    pub(super) fn is_active(&self) -> bool {
        self.active.load(Ordering::Acquire)
    }
}

impl Drop for DdsSink {
    /// The images still queued leave before the publishers go.
    fn drop(&mut self) {
        self.images.take();
        if let Some(t) = self.image_thread.take() {
            let _ = t.join();
        }
    }
}

/// The image thread: each image `spacing` after the previous one. Same-host readers on
/// Fast DDS (and any reader on UDP) take a frame's images from one socket buffer, 212 KB
/// by Linux's default: the images of a frame sent back to back overflow it, and the reader
/// loses the last ones (README-perception_node.md, Delivery).
fn send_images(
    rx: &mpsc::Receiver<(usize, Image)>,
    publishers: &[AnyPublisher],
    active: &AtomicBool,
    spacing: Duration,
) {
    let mut last: Option<Instant> = None;
    let mut warn = WarnLimiter::new(Duration::from_secs(10));
    while let Ok((index, image)) = rx.recv() {
        if let Some(at) = last {
            let due = at + spacing;
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
        }
        last = Some(Instant::now());
        if !active.load(Ordering::Acquire) {
            continue;
        }
        if let AnyPublisher::Image(p) = &publishers[index] {
            if let Err(e) = p.publish(image) {
                warn.warn("publish", &format_args!("{}: {e:?}", OUTPUTS[index].name));
            }
        }
    }
}

impl Sink for &DdsSink {
    type Error = String;
    fn send(&mut self, output: Output, msg: OutputMessage, _log_ns: u64) -> Result<(), String> {
        fn e(e: impl std::fmt::Debug) -> String {
            format!("{e:?}")
        }
        if !self.is_active() {
            return Ok(());
        }
        match (&self.publishers[output as usize], msg) {
            (AnyPublisher::Image(_), OutputMessage::Image(m)) => match &self.images {
                Some(tx) => tx
                    .send((output as usize, m))
                    .map_err(|_| "the image thread has ended".to_string()),
                None => Err("the image thread has ended".into()),
            },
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
