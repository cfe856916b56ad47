//! A test's own ROS 2 node on loopback DDS (the "probe"): it publishes camera frames and
//! flow to `perception_node` and records what comes back (odometry, segmentation stamps,
//! diagnostics), with arrival times, so the fault and load tests can tell what the node
//! did. Run it only inside [`crate::in_private_netns`].
//!
//! Also the pieces the node's own end-to-end tests build their DDS side from: the frames
//! they send ([`stamp`], [`camera`], [`flow`]), a node of theirs ([`spin_node`]),
//! publishers and subscribers by topic name ([`publisher`], [`subscribe`], [`record`]) and
//! a collector of every output of the node ([`Outputs`]).

use std::collections::{BTreeMap, HashMap};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant};

use futures::StreamExt;
use ros2_client::{Name, Node, NodeName, NodeOptions, Publisher, QosProfile};
use scenefilter_msgs::builtin_interfaces::Time;
use scenefilter_msgs::diagnostic_msgs::DiagnosticArray;
use scenefilter_msgs::geometry_msgs::PoseStamped;
use scenefilter_msgs::image::{self, FlowImage, RgbImage};
use scenefilter_msgs::nav_msgs::Odometry;
use scenefilter_msgs::sensor_msgs::Image;
use scenefilter_msgs::std_msgs::Header;
use scenefilter_msgs::tf2_msgs::TFMessage;
use scenefilter_msgs::RosMessage;

/// Stamps of the tests' frames: this many seconds since the epoch plus the frame's ms.
pub const BASE_SEC: i64 = 1_700_000_000;

pub fn stamp(ms: i64) -> Time {
    Time::from_nanos(BASE_SEC * 1_000_000_000 + ms * 1_000_000).unwrap()
}

/// The frame's ms (inverse of [`stamp`]).
pub fn ms_of(t: &Time) -> i64 {
    (t.to_nanos() - BASE_SEC * 1_000_000_000) / 1_000_000
}

/// An rgb8 camera frame that moves a little with `ms`.
pub fn camera(ms: i64, w: u32, h: u32) -> Image {
    let shift = (ms / 100) as u32;
    let rgb = RgbImage::from_fn(w, h, |x, y| {
        image::Rgb([
            ((x + 2 * shift) * 4) as u8,
            (y * 8) as u8,
            ((x ^ y) * 5) as u8,
        ])
    });
    image::from_rgb8(Header::new(stamp(ms), "camera_optical_frame"), &rgb).unwrap()
}

/// A uniform 32FC2 flow of (2, 0) pixels.
pub fn flow(ms: i64, w: u32, h: u32) -> Image {
    let f = FlowImage::from_fn(w, h, |_, _| image::LumaA([2.0, 0.0]));
    image::from_flow(Header::new(stamp(ms), "camera_optical_frame"), &f).unwrap()
}

pub use scenefilter_node::ros_context::type_name;

/// Reliable, keep last `depth`.
pub fn reliable(depth: usize) -> QosProfile {
    scenefilter_node::qos::reliable(depth)
}

/// The default subscription QoS (best effort), keep last `depth`: what the node's image
/// outputs offer.
pub fn keep_last(depth: usize) -> QosProfile {
    scenefilter_node::qos::sensor_data(depth)
}

/// `/ns/base` as a ROS name (`/diagnostics` is `diagnostics` in `/`).
pub fn topic_name(topic: &str) -> Name {
    let (ns, base) = topic
        .rsplit_once('/')
        .unwrap_or_else(|| panic!("{topic}: not an absolute topic name"));
    Name::new(if ns.is_empty() { "/" } else { ns }, base)
        .unwrap_or_else(|e| panic!("{topic}: {e:?}"))
}

/// A node `ns`/`name` in `context` (no rosout) whose spinner runs on the current tokio
/// runtime (call it inside one).
pub fn spin_node(context: &ros2_client::Context, ns: &str, name: &str) -> Node {
    let mut node = context
        .new_node(
            NodeName::new(ns, name).unwrap(),
            NodeOptions::new().enable_rosout(false),
        )
        .unwrap();
    tokio::spawn(node.spinner().unwrap().spin());
    node
}

/// A publisher of `T` on `topic` (e.g. `/camera/image_raw`).
pub fn publisher<T: RosMessage>(node: &mut Node, topic: &str, qos: &QosProfile) -> Publisher<T> {
    let t = node
        .create_topic(&topic_name(topic), type_name::<T>(), qos)
        .unwrap();
    node.create_publisher::<T>(&t, None).unwrap()
}

/// Subscribes to `topic` and calls `on_msg` with every message, in arrival order, from a
/// task on the current tokio runtime (call it inside one). Samples that cannot be read
/// are skipped.
pub fn subscribe<T: RosMessage + Send + Sync + 'static>(
    node: &mut Node,
    topic: &str,
    qos: &QosProfile,
    mut on_msg: impl FnMut(T) + Send + 'static,
) {
    let t = node
        .create_topic(&topic_name(topic), type_name::<T>(), qos)
        .unwrap();
    let sub = node.create_subscription::<T>(&t, None).unwrap();
    tokio::spawn(async move {
        let mut s = std::pin::pin!(sub.async_stream());
        while let Some(item) = s.next().await {
            if let Ok((m, _)) = item {
                on_msg(m);
            }
        }
    });
}

/// [`subscribe`], pushing every message onto the `Vec` of `*rx` that `field` picks.
pub fn record<R: Send + 'static, T: RosMessage + Send + Sync + 'static>(
    node: &mut Node,
    topic: &str,
    qos: &QosProfile,
    rx: &Arc<Mutex<R>>,
    field: fn(&mut R) -> &mut Vec<T>,
) {
    let rx = rx.clone();
    subscribe(node, topic, qos, move |m| {
        field(&mut rx.lock().unwrap_or_else(PoisonError::into_inner)).push(m)
    });
}

/// The node's image outputs.
pub const IMAGE_TOPICS: [&str; 3] = [
    "/scenefilter/segmentation",
    "/scenefilter/segmentation/color",
    "/scenefilter/depth",
];

/// The flow the network ran with (32FC2 at the model's size): an image output, apart from
/// [`IMAGE_TOPICS`] because its size is not the outputs'.
pub const FLOW_USED_TOPIC: &str = "/scenefilter/optical_flow";

/// Every message of the node's outputs that a test received, per topic in arrival order.
#[derive(Default)]
pub struct Outputs {
    /// By topic, for the image topics subscribed to.
    pub images: BTreeMap<&'static str, Vec<Image>>,
    pub poses: Vec<PoseStamped>,
    pub odoms: Vec<Odometry>,
    pub tfs: Vec<TFMessage>,
    pub diagnostics: Vec<DiagnosticArray>,
}

impl Outputs {
    /// Subscribes to image output `topic`, the default subscription QoS with keep last
    /// `depth` ([`keep_last`]), into `rx.images[topic]`.
    pub fn subscribe_image(
        node: &mut Node,
        rx: &Arc<Mutex<Outputs>>,
        topic: &'static str,
        depth: usize,
    ) {
        let rx = rx.clone();
        subscribe(node, topic, &keep_last(depth), move |img: Image| {
            rx.lock()
                .unwrap_or_else(PoisonError::into_inner)
                .images
                .entry(topic)
                .or_default()
                .push(img)
        });
    }

    /// Subscribes to every output: the images ([`Outputs::subscribe_image`]), and pose,
    /// odometry, tf and diagnostics reliable with keep last `depth`.
    pub fn subscribe_all(node: &mut Node, rx: &Arc<Mutex<Outputs>>, depth: usize) {
        for topic in IMAGE_TOPICS {
            Outputs::subscribe_image(node, rx, topic, depth);
        }
        let q = reliable(depth);
        record(node, "/scenefilter/pose", &q, rx, |r: &mut Outputs| {
            &mut r.poses
        });
        record(node, "/scenefilter/odom", &q, rx, |r: &mut Outputs| {
            &mut r.odoms
        });
        record(node, "/tf", &q, rx, |r: &mut Outputs| &mut r.tfs);
        record(node, "/diagnostics", &q, rx, |r: &mut Outputs| {
            &mut r.diagnostics
        });
    }
}

/// The position of an odometry message.
pub fn position(o: &Odometry) -> nalgebra::Vector3<f64> {
    let p = &o.pose.pose.position;
    nalgebra::Vector3::new(p.x, p.y, p.z)
}

/// The linear speed of an odometry message's twist.
pub fn speed(o: &Odometry) -> f64 {
    let l = &o.twist.twist.linear;
    (l.x * l.x + l.y * l.y + l.z * l.z).sqrt()
}

/// Everything the probe received, with arrival times.
#[derive(Default)]
pub struct Received {
    pub odoms: Vec<(Instant, Odometry)>,
    pub segmentation: Vec<(Instant, Time)>,
    pub diagnostics: Vec<(Instant, DiagnosticArray)>,
    /// When each camera stamp (ns) was published, for latency.
    pub sent_at: HashMap<i64, Instant>,
    /// Camera publish to odometry arrival, seconds, in arrival order.
    pub latencies_s: Vec<f64>,
}

impl Received {
    /// Odometry stamps (ms) in arrival order.
    pub fn odom_ms(&self) -> Vec<i64> {
        self.odoms
            .iter()
            .map(|(_, o)| ms_of(&o.header.stamp))
            .collect()
    }

    /// The newest diagnostics value of `key`, as a number.
    pub fn diag_u64(&self, key: &str) -> Option<u64> {
        self.diagnostics
            .iter()
            .rev()
            .find_map(|(_, d)| scenefilter_node::diagnostics::value(d, key))
            .and_then(|v| v.parse().ok())
    }
}

/// The probe node: camera and flow publishers, subscriptions to the node's outputs.
pub struct Probe {
    pub rt: tokio::runtime::Runtime,
    pub node: Node,
    pub camera: Publisher<Image>,
    pub flow: Publisher<Image>,
    pub rx: Arc<Mutex<Received>>,
    /// Keeps the DDS participant alive as long as the probe.
    _context: ros2_client::Context,
}

impl Probe {
    /// Starts the probe in `domain` (`name` is its node name). Camera and flow go out
    /// reliable when `reliable_inputs` (nothing lost on loopback), else best effort (a
    /// sensor's QoS, for floods).
    pub fn start(domain: u16, name: &str, reliable_inputs: bool) -> Probe {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .enable_all()
            .worker_threads(2)
            .build()
            .unwrap();
        let context = crate::loopback_context(domain);
        let _guard = rt.enter();
        let mut node = spin_node(&context, "/probe", name);
        let rx = Arc::new(Mutex::new(Received::default()));

        let input_qos = if reliable_inputs {
            reliable(50)
        } else {
            keep_last(10)
        };
        let camera = publisher::<Image>(&mut node, "/camera/image_raw", &input_qos);
        let flow = publisher::<Image>(&mut node, "/camera/optical_flow", &input_qos);

        let r = rx.clone();
        subscribe(
            &mut node,
            "/scenefilter/odom",
            &reliable(200),
            move |o: Odometry| {
                let now = Instant::now();
                let mut g = r.lock().unwrap_or_else(PoisonError::into_inner);
                if let Some(t) = g.sent_at.remove(&o.header.stamp.to_nanos()) {
                    g.latencies_s.push(now.duration_since(t).as_secs_f64());
                }
                g.odoms.push((now, o));
            },
        );
        let r = rx.clone();
        subscribe(
            &mut node,
            "/diagnostics",
            &reliable(50),
            move |d: DiagnosticArray| {
                r.lock()
                    .unwrap_or_else(PoisonError::into_inner)
                    .diagnostics
                    .push((Instant::now(), d))
            },
        );
        let r = rx.clone();
        subscribe(
            &mut node,
            "/scenefilter/segmentation",
            &keep_last(50),
            move |img: Image| {
                r.lock()
                    .unwrap_or_else(PoisonError::into_inner)
                    .segmentation
                    .push((Instant::now(), img.header.stamp))
            },
        );
        drop(_guard);
        Probe {
            rt,
            node,
            camera,
            flow,
            rx,
            _context: context,
        }
    }

    pub fn rx(&self) -> MutexGuard<'_, Received> {
        self.rx.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Waits until a perception node subscribes to camera and flow.
    pub fn wait_for_node(&self, timeout: Duration) {
        let (cam, flow, node) = (&self.camera, &self.flow, &self.node);
        self.rt
            .block_on(async {
                tokio::time::timeout(timeout, async {
                    cam.wait_for_subscription(node).await;
                    flow.wait_for_subscription(node).await;
                })
                .await
            })
            .expect("perception_node subscribed to camera and flow in time");
    }

    /// Publishes flow, then the camera frame, of stamp `ms`.
    pub fn send(&self, ms: i64, w: u32, h: u32) {
        self.send_images(camera(ms, w, h), flow(ms, w, h));
    }

    pub fn send_images(&self, cam: Image, fl: Image) {
        let ns = cam.header.stamp.to_nanos();
        let _ = self.flow.publish(fl);
        self.rx().sent_at.insert(ns, Instant::now());
        let _ = self.camera.publish(cam);
    }

    /// Odometry messages received so far.
    pub fn odom_count(&self) -> usize {
        self.rx().odoms.len()
    }

    /// Sends frame `ms` every `period` until an odometry message of that stamp or later
    /// arrives (the node may still be discovering us); returns how many tries it took.
    pub fn send_until_output(&self, ms: i64, w: u32, h: u32, timeout: Duration) -> usize {
        let deadline = Instant::now() + timeout;
        let mut tries = 0;
        let mut next = ms;
        loop {
            self.send(next, w, h);
            tries += 1;
            let until = Instant::now() + Duration::from_millis(500);
            while Instant::now() < until {
                if self.rx().odom_ms().iter().any(|&m| m >= ms) {
                    return tries;
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            assert!(
                Instant::now() < deadline,
                "no odometry for stamps >= {ms} ms within {timeout:?}"
            );
            next += 100;
        }
    }

    /// Waits for a diagnostics message that satisfies `cond`, returns it.
    pub fn wait_diag(
        &self,
        timeout: Duration,
        what: &str,
        cond: impl Fn(&DiagnosticArray) -> bool,
    ) -> DiagnosticArray {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some((_, d)) = self.rx().diagnostics.iter().rev().find(|(_, d)| cond(d)) {
                return d.clone();
            }
            assert!(
                Instant::now() < deadline,
                "no diagnostics with {what} within {timeout:?}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// A diagnostics value as a number (absent: 0).
pub fn diag(d: &DiagnosticArray, key: &str) -> u64 {
    scenefilter_node::diagnostics::value(d, key)
        .and_then(|v| v.parse().ok())
        .unwrap_or(0)
}

/// A diagnostics value as a float.
pub fn diag_f64(d: &DiagnosticArray, key: &str) -> Option<f64> {
    scenefilter_node::diagnostics::value(d, key).and_then(|v| v.parse().ok())
}

/// The `p`-th percentile (nearest rank) of `v`.
pub fn percentile(v: &[f64], p: f64) -> f64 {
    scenefilter_node::diagnostics::percentile(v, p).unwrap_or(f64::NAN)
}

/// Sleeps in the calling thread (shorthand).
pub fn sleep_ms(ms: u64) {
    std::thread::sleep(Duration::from_millis(ms));
}
