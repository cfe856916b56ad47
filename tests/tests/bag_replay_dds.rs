//! `bag_replay` over loopback DDS: a bag written here is replayed at `--rate 1` and
//! `--rate 4` to subscribers in this process; every message must arrive, each within
//! TOLERANCE of its recorded offset divided by the rate, and `/clock` must follow the bag.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use futures::StreamExt;
use ros2_client::{MessageTypeName, Name, NodeName, NodeOptions};
use scenefilter_msgs::bag::{Bag, BagWriter, QosProfile, WriterOptions};
use scenefilter_msgs::builtin_interfaces::Time;
use scenefilter_msgs::nav_msgs::Odometry;
use scenefilter_msgs::rosgraph_msgs::Clock;
use scenefilter_msgs::sensor_msgs::Image;
use scenefilter_msgs::std_msgs::Header;
use scenefilter_node::replay::{replay, ReplayControl, ReplayOptions};
use scenefilter_node::ros_context::RosEnv;
use scenefilter_tests::{in_private_netns, loopback_context};

const T0: u64 = 1_700_000_000_000_000_000;
const FRAMES: u64 = 16;
const PERIOD_NS: u64 = 100_000_000; // a 10 Hz camera
/// How far from its due time (relative to the first message) a message may arrive: the
/// machine is 2 shared cores, so this covers scheduling jitter, not DDS latency (~1 ms).
const TOLERANCE: Duration = Duration::from_millis(40);
const CLOCK_HZ: f64 = 50.0;

fn write_bag(dir: &std::path::Path) {
    let mut w = BagWriter::create(dir, WriterOptions::default()).unwrap();
    let img_t = w
        .add_topic_for::<Image>("/camera/image_raw", &[QosProfile::reliable(10)])
        .unwrap();
    let odom_t = w
        .add_topic_for::<Odometry>("/ground_truth/odom", &[QosProfile::reliable(10)])
        .unwrap();
    for i in 0..FRAMES {
        let ns = T0 + i * PERIOD_NS;
        let stamp = Time::from_nanos(ns as i64).unwrap();
        let img = Image {
            header: Header::new(stamp, "camera_optical_frame"),
            height: 64,
            width: 128,
            encoding: "rgb8".into(),
            is_bigendian: 0,
            step: 384,
            data: (0..64 * 384).map(|k| (k as u64 + i) as u8).collect(),
        };
        w.write(img_t, ns, &img).unwrap();
        let mut odom = Odometry {
            header: Header::new(stamp, "odom"),
            child_frame_id: "camera_link".into(),
            ..Default::default()
        };
        odom.pose.pose.position.x = i as f64 * 0.5;
        // Odometry lags the image by 30 ms, so the two topics interleave.
        w.write(odom_t, ns + 30_000_000, &odom).unwrap();
    }
    w.finish().unwrap();
}

type Log<T> = Arc<Mutex<Vec<(Instant, T)>>>;

fn subscribe<M: serde::de::DeserializeOwned + Send + Sync + 'static>(
    node: &mut ros2_client::Node,
    topic: &str,
    pkg: &str,
    ty: &str,
    log: Log<M>,
) {
    let qos = scenefilter_node::qos::reliable(100);
    let topic = node
        .create_topic(
            &Name::parse(topic).unwrap(),
            MessageTypeName::new(pkg, ty),
            &qos,
        )
        .unwrap();
    let sub = node.create_subscription::<M>(&topic, Some(qos)).unwrap();
    tokio::spawn(async move {
        let mut stream = Box::pin(sub.async_stream());
        while let Some(item) = stream.next().await {
            if let Ok((msg, _info)) = item {
                log.lock().unwrap().push((Instant::now(), msg));
            }
        }
    });
}

fn replay_at(rate: f64, bag: &Bag, domain: u16) {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let _guard = runtime.enter();

    let listener_ctx = loopback_context(domain);
    let mut node = listener_ctx
        .new_node(
            NodeName::new("/", &format!("listener_{}", (rate * 10.0) as u32)).unwrap(),
            NodeOptions::new(),
        )
        .unwrap();
    runtime.spawn(node.spinner().unwrap().spin());
    let images: Log<Image> = Default::default();
    let odoms: Log<Odometry> = Default::default();
    let clocks: Log<Clock> = Default::default();
    subscribe(
        &mut node,
        "/camera/image_raw",
        "sensor_msgs",
        "Image",
        images.clone(),
    );
    subscribe(
        &mut node,
        "/replayed/odom",
        "nav_msgs",
        "Odometry",
        odoms.clone(),
    );
    subscribe(
        &mut node,
        "/clock",
        "rosgraph_msgs",
        "Clock",
        clocks.clone(),
    );

    let env = RosEnv {
        domain_id: domain,
        localhost_only: true,
    };
    let context = env.context().unwrap();
    let options = ReplayOptions {
        rate,
        clock_hz: Some(CLOCK_HZ),
        remap: vec![("/ground_truth/odom".into(), "/replayed/odom".into())],
        wait_for_subscribers: Some(Duration::from_secs(15)),
        // Let the subscribers' side of discovery settle too.
        delay: Duration::from_millis(500),
        progress: false,
        ..Default::default()
    };
    let summary = replay(
        bag,
        &context,
        runtime.handle(),
        &options,
        ReplayControl::new(false),
    )
    .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    eprintln!("rate {rate}: {summary}");
    assert_eq!(summary.published, FRAMES * 2, "{summary}");
    assert!(summary.problems.is_empty(), "{:?}", summary.problems);

    let images = images.lock().unwrap().clone();
    let odoms = odoms.lock().unwrap().clone();
    let clocks = clocks.lock().unwrap().clone();
    assert_eq!(
        images.len() as u64,
        FRAMES,
        "every image arrives at rate {rate}"
    );
    assert_eq!(
        odoms.len() as u64,
        FRAMES,
        "every odometry message arrives at rate {rate}"
    );

    // Content: stamps and payloads as recorded, in order.
    for (i, (_, img)) in images.iter().enumerate() {
        assert_eq!(
            img.header.stamp.to_nanos() as u64,
            T0 + i as u64 * PERIOD_NS
        );
        assert_eq!(img.data[0], i as u8);
    }
    for (i, (_, odom)) in odoms.iter().enumerate() {
        assert_eq!(odom.pose.pose.position.x, i as f64 * 0.5);
    }

    // Timing: arrival offsets against recorded offsets / rate, for both topics.
    let t_first = images[0].0;
    let mut worst = Duration::ZERO;
    let arrivals = images
        .iter()
        .map(|(t, m)| (*t, m.header.stamp.to_nanos() as u64))
        .chain(
            odoms
                .iter()
                .map(|(t, m)| (*t, m.header.stamp.to_nanos() as u64 + 30_000_000)),
        );
    for (arrived, log_time) in arrivals {
        let expected = Duration::from_secs_f64((log_time - T0) as f64 / 1e9 / rate);
        let actual = arrived.saturating_duration_since(t_first);
        let error = actual.abs_diff(expected);
        worst = worst.max(error);
    }
    eprintln!(
        "rate {rate}: worst arrival error {:.1} ms (tolerance {:?})",
        worst.as_secs_f64() * 1e3,
        TOLERANCE
    );
    assert!(
        worst <= TOLERANCE,
        "rate {rate}: a message arrived {worst:?} off its recorded timing"
    );

    // /clock follows the bag: monotonic, inside the bag, and at the pace of the messages.
    let played =
        Duration::from_secs_f64(((FRAMES - 1) * PERIOD_NS + 30_000_000) as f64 / 1e9 / rate);
    let expected_ticks = (played.as_secs_f64() * CLOCK_HZ) as usize;
    assert!(
        clocks.len() * 10 >= expected_ticks * 7,
        "{} /clock messages, expected about {expected_ticks}",
        clocks.len()
    );
    let mut last = 0u64;
    for (arrived, clock) in &clocks {
        let t = clock.clock.to_nanos() as u64;
        assert!(t >= last, "/clock went backwards");
        last = t;
        assert!(t >= T0, "/clock before the bag's start");
        if *arrived >= t_first && arrived.duration_since(t_first) <= played {
            let expected = T0 + (arrived.duration_since(t_first).as_secs_f64() * rate * 1e9) as u64;
            let error_ns = t.abs_diff(expected) as f64;
            let allowed = (TOLERANCE.as_secs_f64() + 1.0 / CLOCK_HZ) * rate * 1e9;
            assert!(
                error_ns <= allowed,
                "rate {rate}: /clock {t} is {:.1} ms of bag time off",
                error_ns / 1e6
            );
        }
    }
    drop(node);
}

#[test]
fn replay_over_loopback_keeps_recorded_timing_at_rate_1_and_4() {
    if !in_private_netns("replay_over_loopback_keeps_recorded_timing_at_rate_1_and_4") {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("replay_bag");
    write_bag(&dir);
    let bag = Bag::open(&dir).unwrap();
    replay_at(1.0, &bag, 61);
    replay_at(4.0, &bag, 62);
}
