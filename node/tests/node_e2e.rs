//! End to end over loopback DDS (in a private network namespace): `perception_node` runs
//! as a child process on a small random network; this test publishes camera frames and
//! flow, including rejected frames and a loop back in time, and checks every output:
//! count, encoding, size, stamps equal to the inputs', frame ids, a moving trajectory,
//! the reset when the stamps loop, nothing for rejected inputs, diagnostics, and a clean
//! exit on SIGTERM.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use scenefilter_msgs::builtin_interfaces::Time;
use scenefilter_msgs::image;
use scenefilter_msgs::sensor_msgs::Image;
use scenefilter_node::diagnostics::value;
use scenefilter_tests::graph::{
    camera, flow, position, publisher, reliable, spin_node, stamp, Outputs,
    FLOW_USED_TOPIC as FLOW_USED, IMAGE_TOPICS,
};
use scenefilter_tests::procs::{node_command, Proc};
use scenefilter_tests::{in_private_netns, loopback_context};

const DOMAIN: u16 = 77;
const W: u32 = 64;
const H: u32 = 32;

#[test]
fn node_end_to_end_over_loopback() {
    if !in_private_netns("node_end_to_end_over_loopback") {
        return;
    }
    let mut child = Proc::spawn(
        "perception_node",
        node_command(DOMAIN, &["flow_timeout:=0.3", "reset_gap:=5.0"]),
    );
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .worker_threads(2)
        .build()
        .unwrap();
    rt.block_on(exchange());
    // SIGTERM: a clean exit.
    let status = child.stop("TERM", Duration::from_secs(15));
    assert!(status.success(), "perception_node exited with {status}");
}

async fn exchange() {
    let ctx = loopback_context(DOMAIN);
    let mut node = spin_node(&ctx, "/e2e", "player");
    let rx = Arc::new(Mutex::new(Outputs::default()));
    Outputs::subscribe_all(&mut node, &rx, 50);
    Outputs::subscribe_image(&mut node, &rx, FLOW_USED, 50);
    let cam_pub = publisher::<Image>(&mut node, "/camera/image_raw", &reliable(50));
    let flow_pub = publisher::<Image>(&mut node, "/camera/optical_flow", &reliable(50));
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
                        if IMAGE_TOPICS.into_iter().map(n).sum::<usize>() >= 3 * times {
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
        (camera(ms, W, H), flow(ms, W, H))
    };
    let mut plan: Vec<(i64, Option<Image>, Option<Image>)> = Vec::new();
    for i in 0..6 {
        let (c, f) = send_good(i * 100);
        plan.push((i * 100, Some(c), Some(f)));
    }
    let mut wrong_encoding = camera(600, W, H);
    wrong_encoding.encoding = "32FC1".into();
    wrong_encoding.step = W * 4;
    wrong_encoding.data = vec![0; (W * H * 4) as usize];
    plan.push((600, Some(wrong_encoding), Some(flow(600, W, H))));
    rejected.push(600);
    let (c, f) = send_good(700);
    plan.push((700, Some(c), Some(f)));
    let mut short = camera(800, W, H);
    short.data.truncate(100);
    plan.push((800, Some(short), Some(flow(800, W, H))));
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
        (FLOW_USED, "32FC2"),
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
    // The flow the network ran with, at the model's 64x32: the topic's (2, 0) px; a stream's
    // first frame (stamp 0, at the start and after the loop) may run with zero flow instead.
    // (Its count, stamps, encoding, size and frame id are checked with the images above.)
    for img in &r.images[FLOW_USED] {
        let f = image::to_flow(img).expect("a well-formed 32FC2 image");
        let first = img.header.stamp == stamp(0) && f.pixels().all(|p| p.0 == [0.0, 0.0]);
        let want = if first { [0.0, 0.0] } else { [2.0, 0.0] };
        let odd: BTreeSet<String> = f
            .pixels()
            .filter(|p| p.0 != want)
            .map(|p| format!("{:?}", p.0))
            .collect();
        assert!(
            odd.is_empty(),
            "{FLOW_USED} at {:?}: not {want:?} but {odd:?}",
            img.header.stamp
        );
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
    let pos = position;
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
