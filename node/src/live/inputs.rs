//! The node's inputs: the camera (raw or compressed), the flow, camera_info and the reset
//! topic, each received on tokio, deserialised, paired by stamp and handed to the
//! [`LatestSlot`](crate::slot::LatestSlot); the receive side never waits on inference.

use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use futures::StreamExt;
use ros2_client::{MessageTypeName, Node, Subscription};
use scenefilter_msgs::sensor_msgs::{CameraInfo, CompressedImage, Image};
use serde::{Deserialize, Serialize};

use super::shared::Shared;
use super::topics::topic;
use crate::lock::lock;
use crate::params::qos_overrides::Role;
use crate::params::{CommandLine, ImageTransport, NodeParams};
use crate::pipeline::WarnLimiter;
use crate::qos::Qos;
use crate::ros_context::type_name;

/// `std_msgs/msg/Empty` as DDS carries it (one placeholder byte).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Empty {
    pub structure_needs_at_least_one_member: u8,
}

/// The resolved topics of the camera (on its transport's topic), flow, camera_info and
/// reset inputs, with their QoS (`input_qos`, reset reliable; `qos_overrides.` applied).
pub(super) fn input_topics(cl: &CommandLine, p: &NodeParams) -> [(String, Qos); 4] {
    let input = Qos::new(p.input_reliable, p.input_qos_depth);
    let camera = p.image_transport.topic(&cl.resolve_topic(&p.camera_topic));
    [
        (camera, input),
        (cl.resolve_topic(&p.flow_topic), input),
        (cl.resolve_topic(&p.camera_info_topic), input),
        (cl.resolve_topic(&p.reset_topic), Qos::new(true, 10)),
    ]
    .map(|(topic, q)| {
        let q = q.with(p.qos_overrides.get(&topic, Role::Subscription));
        (topic, q)
    })
}

/// Subscribes to the resolved topic `name` with QoS `q`; returns the subscription and
/// the name.
fn subscribe<M: 'static>(
    node: &mut Node,
    cl: &CommandLine,
    (name, q): (String, Qos),
    type_name: MessageTypeName,
) -> anyhow::Result<(Subscription<M>, String)> {
    let (t, resolved) = topic(node, cl, &name, type_name, &q.profile())?;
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
pub(super) struct Inputs {
    camera: (CameraSubscription, String),
    /// `None` with flow_source internal.
    flow: Option<(Subscription<Image>, String)>,
    info: (Subscription<CameraInfo>, String),
    reset: (Subscription<Empty>, String),
}

impl Inputs {
    pub(super) fn subscribe(
        node: &mut Node,
        cl: &CommandLine,
        p: &NodeParams,
    ) -> anyhow::Result<Self> {
        let [camera, flow, info, reset] = input_topics(cl, p);
        let camera = match p.image_transport {
            ImageTransport::Raw => {
                let (s, n) = subscribe(node, cl, camera, type_name::<Image>())?;
                (CameraSubscription::Raw(s), n)
            }
            ImageTransport::Compressed => {
                let (s, n) = subscribe(node, cl, camera, type_name::<CompressedImage>())?;
                (CameraSubscription::Compressed(s), n)
            }
        };
        Ok(Inputs {
            camera,
            flow: match p.runtime.flow_source.uses_topic() {
                true => Some(subscribe(node, cl, flow, type_name::<Image>())?),
                false => None,
            },
            info: subscribe(node, cl, info, type_name::<CameraInfo>())?,
            reset: subscribe(node, cl, reset, MessageTypeName::new("std_msgs", "Empty"))?,
        })
    }

    /// The resolved camera and flow topics (`internal flow` without a flow subscription).
    pub(super) fn names(&self) -> (&str, &str) {
        let flow = self.flow.as_ref().map_or("internal flow", |f| f.1.as_str());
        (&self.camera.1, flow)
    }

    /// The receive side, until an input stream ends: each loop only deserialises, pairs
    /// and hands over.
    pub(super) async fn receive(&self, shared: &Shared) {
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
            *lock(&shared.receive_rejects).entry(cause).or_insert(0) += 1;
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
