//! End to end over loopback DDS (in a private network namespace): `perception_node` runs
//! as a child process on a small random network; this test publishes camera frames and
//! flow, including rejected frames and a loop back in time, and checks every output:
//! count, encoding, size, stamps equal to the inputs', frame ids, a moving trajectory,
//! the reset when the stamps loop, nothing for rejected inputs, diagnostics, and a clean
//! exit on SIGTERM.

use std::collections::{BTreeMap, BTreeSet};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use futures::StreamExt;
use ros2_client::qos::{History, WhenFull};
use ros2_client::{MessageTypeName, Name, Node, NodeName, NodeOptions, QosProfile};
use scenefilter_msgs::builtin_interfaces::Time;
use scenefilter_msgs::diagnostic_msgs::DiagnosticArray;
use scenefilter_msgs::geometry_msgs::PoseStamped;
use scenefilter_msgs::image::{self, FlowImage, RgbImage};
use scenefilter_msgs::nav_msgs::Odometry;
use scenefilter_msgs::sensor_msgs::Image;
use scenefilter_msgs::std_msgs::Header;
use scenefilter_msgs::tf2_msgs::TFMessage;
use scenefilter_msgs::RosMessage;
use scenefilter_node::diagnostics::value;
use scenefilter_tests::{in_private_netns, loopback_context};

const DOMAIN: u16 = 77;
const W: u32 = 64;
const H: u32 = 32;
const BASE_SEC: i32 = 1_700_000_000;

fn type_name<T: RosMessage>() -> MessageTypeName {
    MessageTypeName::new(T::PACKAGE, T::NAME)
}

fn stamp(ms: i64) -> Time {
    Time::from_nanos(BASE_SEC as i64 * 1_000_000_000 + ms * 1_000_000).unwrap()
}

fn camera(ms: i64) -> Image {
    let shift = (ms / 100) as u32;
    let rgb = RgbImage::from_fn(W, H, |x, y| {
        image::Rgb([
            ((x + 2 * shift) * 4) as u8,
            (y * 8) as u8,
            ((x ^ y) * 5) as u8,
        ])
    });
    image::from_rgb8(Header::new(stamp(ms), "camera_optical_frame"), &rgb).unwrap()
}

fn flow(ms: i64) -> Image {
    let f = FlowImage::from_fn(W, H, |_, _| image::LumaA([2.0, 0.0]));
    image::from_flow(Header::new(stamp(ms), "camera_optical_frame"), &f).unwrap()
}

/// Kills the node if the test fails half-way.
struct NodeProcess(Option<Child>);
impl Drop for NodeProcess {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Every message received per topic, in arrival order.
#[derive(Default)]
struct Received {
    images: BTreeMap<&'static str, Vec<Image>>,
    poses: Vec<PoseStamped>,
    odoms: Vec<Odometry>,
    tfs: Vec<TFMessage>,
    diagnostics: Vec<DiagnosticArray>,
}

fn spawn_images(node: &mut Node, topic: &'static str, rx: Arc<Mutex<Received>>) {
    let (ns, base) = topic.rsplit_once('/').unwrap();
    let q = QosProfile::subscription_default().history(History::KeepLast { depth: 50 });
    let t = node
        .create_topic(&Name::new(ns, base).unwrap(), type_name::<Image>(), &q)
        .unwrap();
    let sub = node.create_subscription::<Image>(&t, None).unwrap();
    tokio::spawn(async move {
        let mut s = std::pin::pin!(sub.async_stream());
        while let Some(Ok((img, _))) = s.next().await {
            rx.lock()
                .unwrap()
                .images
                .entry(topic)
                .or_default()
                .push(img);
        }
    });
}

fn reliable() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .history(History::KeepLast { depth: 50 })
}

#[test]
fn node_end_to_end_over_loopback() {
    if !in_private_netns("node_end_to_end_over_loopback") {
        return;
    }
    let child = Command::new(env!("CARGO_BIN_EXE_perception_node"))
        .args([
            "--random-weights",
            "--input-width",
            "64",
            "--input-height",
            "32",
            "--ros-args",
            "-p",
            "flow_timeout:=0.3",
            "-p",
            "diagnostics_period:=0.5",
            "-p",
            "reset_gap:=5.0",
        ])
        .env("ROS_DOMAIN_ID", DOMAIN.to_string())
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .spawn()
        .expect("start perception_node");
    let mut child = NodeProcess(Some(child));
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .worker_threads(2)
        .build()
        .unwrap();
    rt.block_on(exchange());
    // SIGTERM: a clean exit.
    let pid = child.0.as_ref().unwrap().id();
    let status = Command::new("kill")
        .args(["-TERM", &pid.to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let started = Instant::now();
    loop {
        if let Some(status) = child.0.as_mut().unwrap().try_wait().unwrap() {
            assert!(status.success(), "perception_node exited with {status}");
            child.0 = None;
            break;
        }
        assert!(
            started.elapsed() < Duration::from_secs(15),
            "no exit within 15 s of SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

async fn exchange() {
    let ctx = loopback_context(DOMAIN);
    let mut node = ctx
        .new_node(
            NodeName::new("/e2e", "player").unwrap(),
            NodeOptions::new().enable_rosout(false),
        )
        .unwrap();
    tokio::spawn(node.spinner().unwrap().spin());
    let rx = Arc::new(Mutex::new(Received::default()));
    for topic in [
        "/scenefilter/segmentation",
        "/scenefilter/segmentation/color",
        "/scenefilter/depth",
    ] {
        spawn_images(&mut node, topic, rx.clone());
    }
    macro_rules! state_sub {
        ($ns:expr, $name:expr, $ty:ty, $field:ident) => {{
            let t = node
                .create_topic(
                    &Name::new($ns, $name).unwrap(),
                    type_name::<$ty>(),
                    &reliable(),
                )
                .unwrap();
            let sub = node.create_subscription::<$ty>(&t, None).unwrap();
            let rx = rx.clone();
            tokio::spawn(async move {
                let mut s = std::pin::pin!(sub.async_stream());
                while let Some(Ok((m, _))) = s.next().await {
                    rx.lock().unwrap().$field.push(m);
                }
            });
        }};
    }
    state_sub!("/scenefilter", "pose", PoseStamped, poses);
    state_sub!("/scenefilter", "odom", Odometry, odoms);
    state_sub!("/", "tf", TFMessage, tfs);
    state_sub!("/", "diagnostics", DiagnosticArray, diagnostics);

    let cam_t = node
        .create_topic(
            &Name::new("/camera", "image_raw").unwrap(),
            type_name::<Image>(),
            &reliable(),
        )
        .unwrap();
    let flow_t = node
        .create_topic(
            &Name::new("/camera", "optical_flow").unwrap(),
            type_name::<Image>(),
            &reliable(),
        )
        .unwrap();
    let cam_pub = node.create_publisher::<Image>(&cam_t, None).unwrap();
    let flow_pub = node.create_publisher::<Image>(&flow_t, None).unwrap();
    tokio::time::timeout(Duration::from_secs(60), async {
        cam_pub.wait_for_subscription(&node).await;
        flow_pub.wait_for_subscription(&node).await;
    })
    .await
    .expect("perception_node subscribed within 60 s");
    // Let the node's publishers match ours too.
    tokio::time::sleep(Duration::from_millis(1500)).await;

    // Waits for the `times`-th output of stamp `ms` (stamps repeat when the stream loops).
    let wait_for_odom = |ms: i64, times: usize| {
        let rx = rx.clone();
        async move {
            let deadline = Instant::now() + Duration::from_secs(20);
            loop {
                {
                    let r = rx.lock().unwrap();
                    if r.odoms
                        .iter()
                        .filter(|o| o.header.stamp == stamp(ms))
                        .count()
                        >= times
                    {
                        let n = |t: &str| {
                            r.images.get(t).map_or(0, |v| {
                                v.iter().filter(|i| i.header.stamp == stamp(ms)).count()
                            })
                        };
                        if n("/scenefilter/segmentation")
                            + n("/scenefilter/segmentation/color")
                            + n("/scenefilter/depth")
                            >= 3 * times
                        {
                            return;
                        }
                    }
                }
                assert!(
                    Instant::now() < deadline,
                    "no outputs for stamp {ms} ms within 20 s"
                );
                tokio::time::sleep(Duration::from_millis(10)).await;
            }
        }
    };

    // The plan: (stamp ms, kind). Good frames go with flow; bad ones are rejected.
    let mut good = Vec::new();
    let mut rejected = Vec::new();
    let mut send_good = |ms: i64| {
        good.push(ms);
        (camera(ms), flow(ms))
    };
    let mut plan: Vec<(i64, Option<Image>, Option<Image>)> = Vec::new();
    for i in 0..6 {
        let (c, f) = send_good(i * 100);
        plan.push((i * 100, Some(c), Some(f)));
    }
    let mut wrong_encoding = camera(600);
    wrong_encoding.encoding = "32FC1".into();
    wrong_encoding.step = W * 4;
    wrong_encoding.data = vec![0; (W * H * 4) as usize];
    plan.push((600, Some(wrong_encoding), Some(flow(600))));
    rejected.push(600);
    let (c, f) = send_good(700);
    plan.push((700, Some(c), Some(f)));
    let mut short = camera(800);
    short.data.truncate(100);
    plan.push((800, Some(short), Some(flow(800))));
    rejected.push(800);
    let (c, f) = send_good(900);
    plan.push((900, Some(c), Some(f)));
    // The bag loops: stamps start again.
    for i in 0..3 {
        let (c, f) = send_good(i * 100);
        plan.push((i * 100, Some(c), Some(f)));
    }

    let mut sent_times: BTreeMap<i64, usize> = BTreeMap::new();
    for (ms, cam, fl) in plan {
        if let Some(f) = fl {
            flow_pub.async_publish(f).await.unwrap();
        }
        cam_pub.async_publish(cam.unwrap()).await.unwrap();
        if !rejected.contains(&ms) {
            let times = sent_times.entry(ms).or_insert(0);
            *times += 1;
            wait_for_odom(ms, *times).await;
        } else {
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    }
    // Wait for a diagnostics report that has seen everything.
    let deadline = Instant::now() + Duration::from_secs(10);
    let diag = loop {
        let found = rx
            .lock()
            .unwrap()
            .diagnostics
            .iter()
            .rev()
            .find(|d| value(d, "resets.stamp_backwards") == Some("1"))
            .cloned();
        if let Some(d) = found {
            break d;
        }
        assert!(
            Instant::now() < deadline,
            "no diagnostics with the reset within 10 s"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    tokio::time::sleep(Duration::from_millis(300)).await;

    let r = rx.lock().unwrap();
    assert_eq!(value(&diag, "rejected.camera_encoding"), Some("1"));
    assert_eq!(value(&diag, "rejected.camera_data_length"), Some("1"));
    assert_eq!(value(&diag, "resets"), Some("1"));
    assert!(
        value(&diag, "latency_p50_ms").is_some()
            || r.diagnostics
                .iter()
                .any(|d| value(d, "latency_p50_ms").is_some())
    );
    assert_eq!(diag.status[0].hardware_id, "/scenefilter");

    // Counts and stamps: exactly the good frames, in order, nothing for rejected ones.
    let expect: Vec<Time> = good.iter().map(|&ms| stamp(ms)).collect();
    let odom_stamps: Vec<Time> = r.odoms.iter().map(|o| o.header.stamp).collect();
    assert_eq!(odom_stamps, expect);
    let pose_stamps: Vec<Time> = r.poses.iter().map(|p| p.header.stamp).collect();
    assert_eq!(pose_stamps, expect);
    let tf_stamps: Vec<Time> = r.tfs.iter().map(|t| t.transforms[0].header.stamp).collect();
    assert_eq!(tf_stamps, expect);
    for (topic, enc) in [
        ("/scenefilter/segmentation", "mono8"),
        ("/scenefilter/segmentation/color", "rgb8"),
        ("/scenefilter/depth", "32FC1"),
    ] {
        let imgs = &r.images[topic];
        let stamps: BTreeSet<(i32, u32)> = imgs
            .iter()
            .map(|i| (i.header.stamp.sec, i.header.stamp.nanosec))
            .collect();
        let want: BTreeSet<(i32, u32)> = expect.iter().map(|t| (t.sec, t.nanosec)).collect();
        assert_eq!(stamps, want, "{topic} stamps");
        for img in imgs {
            assert_eq!(
                (img.encoding.as_str(), img.width, img.height),
                (enc, W, H),
                "{topic}"
            );
            assert_eq!(img.header.frame_id, "camera_optical_frame");
            image::decode(img).expect("a well-formed image");
        }
    }
    for o in &r.odoms {
        assert_eq!(
            (o.header.frame_id.as_str(), o.child_frame_id.as_str()),
            ("odom", "camera_link")
        );
    }
    assert!(r.poses.iter().all(|p| p.header.frame_id == "odom"));
    assert!(r
        .tfs
        .iter()
        .all(|t| t.transforms[0].header.frame_id == "odom"
            && t.transforms[0].child_frame_id == "camera_link"));
    // The trajectory moves, and restarts at the origin when the stamps loop.
    let pos = |o: &Odometry| {
        nalgebra::Vector3::new(
            o.pose.pose.position.x,
            o.pose.pose.position.y,
            o.pose.pose.position.z,
        )
    };
    assert_eq!(pos(&r.odoms[0]).norm(), 0.0);
    assert!(
        (pos(&r.odoms[7]) - pos(&r.odoms[0])).norm() > 0.0,
        "trajectory moves"
    );
    assert!(
        r.odoms[3].twist.twist.linear.x != 0.0
            || r.odoms[3].twist.twist.linear.y != 0.0
            || r.odoms[3].twist.twist.linear.z != 0.0
    );
    let after_loop = &r.odoms[8];
    assert_eq!(after_loop.header.stamp, stamp(0));
    assert_eq!(
        pos(after_loop).norm(),
        0.0,
        "reset on the loop restarts the trajectory"
    );
    assert!(pos(&r.odoms[10]).norm() > 0.0);
}
