//! The outputs on DDS: one publisher per row of [`OUTPUTS`] ([`DdsSink`]) and who reads
//! them now ([`Audience`]).

use ros2_client::{MessageTypeName, Node, Publisher, QosProfile};
use scenefilter_msgs::diagnostic_msgs::DiagnosticArray;
use scenefilter_msgs::geometry_msgs::PoseStamped;
use scenefilter_msgs::nav_msgs::Odometry;
use scenefilter_msgs::sensor_msgs::Image;
use scenefilter_msgs::tf2_msgs::TFMessage;

use super::inputs::topic;
use crate::outputs::{Kind, Output, OutputMessage, OutputSet, OutputSpec, Sink, OUTPUTS};
use crate::params::{CommandLine, NodeParams};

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

fn output_qos(spec: &OutputSpec, p: &NodeParams) -> QosProfile {
    let (reliable, depth) = spec.qos.of(p);
    crate::qos::profile(reliable, depth)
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
pub(super) struct DdsSink {
    publishers: Vec<AnyPublisher>,
}

impl DdsSink {
    pub(super) fn advertise(
        node: &mut Node,
        cl: &CommandLine,
        p: &NodeParams,
    ) -> anyhow::Result<Self> {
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
