//! End to end through `bag_replay` on the shipped weights, over loopback DDS in a private
//! network namespace: the test writes a short CARLA-like bag (the `synth` generator's test
//! town at 256x128, camera, flow and camera_info, with a few bad frames in it), starts
//! `perception_node` with no weights argument (the shipped `scenefilter_default`),
//! replays the bag into it with `bag_replay --loop`, stops the replay after the second
//! pass, and checks every output against what the replayer actually sent (the test taps
//! `/camera/image_raw` too): one output per good frame and per topic, in order, with the
//! input's stamp, encoding, size and frame ids; nothing for the rejected frames; a
//! trajectory that moves and restarts at the origin when the bag loops (the second pass
//! reproduces the first); the diagnostics counters; a clean exit on SIGTERM.
//!
//! The node's inputs are made reliable (`input_qos:=reliable`, and the bag offers
//! reliable), so the exact counts cannot be spoiled by a lost best-effort fragment; the
//! image outputs keep their default best-effort QoS.

use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use scenefilter_data::synth::{generate_sequence, SynthConfig};
use scenefilter_msgs::bag::{BagWriter, QosProfile as BagQos, WriterOptions};
use scenefilter_msgs::builtin_interfaces::Time;
use scenefilter_msgs::image::{self, FlowImage, LumaA};
use scenefilter_msgs::sensor_msgs::{CameraInfo, Image};
use scenefilter_msgs::std_msgs::Header;
use scenefilter_node::diagnostics::value;
use scenefilter_tests::graph::{
    ms_of, position as pos, reliable, speed, spin_node, stamp, subscribe, Outputs, FLOW_USED_TOPIC,
};
use scenefilter_tests::procs::Proc;
use scenefilter_tests::{in_private_netns, loopback_context};

const DOMAIN: u16 = 79;
/// Bag frames (good ones), 10 Hz.
const FRAMES: usize = 8;
const BAG_W: usize = 256;
const BAG_H: usize = 128;
/// The shipped weights' input (their .train.json), the default output size.
fn out_size() -> (u32, u32) {
    let (w, h) =
        scenefilter_node::params::trained_input_size(&scenefilter_node::params::shipped_weights())
            .expect("the shipped weights' .train.json");
    (w as u32, h as u32)
}
const FRAME_ID: &str = "camera_optical_frame";
/// Keep last this many of every topic the test subscribes to.
const DEPTH: usize = 100;

/// What the bag holds, by camera stamp.
struct Plan {
    /// Stamps (ms) of good frames, in bag order.
    good: Vec<i64>,
    /// Stamp of the wrong-encoding camera frame and of the short one.
    wrong_encoding: i64,
    short_data: i64,
    /// A good camera frame whose flow has a wrong encoding (runs with zero flow).
    bad_flow: i64,
    /// Ground-truth camera travel over the sequence, metres.
    gt_travel: f64,
}

fn write_bag(dir: &Path) -> Plan {
    let cfg = SynthConfig {
        width: BAG_W,
        height: BAG_H,
        frames: FRAMES,
        fps: 10.0,
        ..SynthConfig::default()
    };
    let seq = generate_sequence(10, 0, 7, &cfg);
    let k = seq.intrinsics;
    let mut w = BagWriter::create(dir, WriterOptions::default()).unwrap();
    let qos = [BagQos::reliable(10)];
    let cam_t = w.add_topic_for::<Image>("/camera/image_raw", &qos).unwrap();
    let flow_t = w
        .add_topic_for::<Image>("/camera/optical_flow", &qos)
        .unwrap();
    let info_t = w
        .add_topic_for::<CameraInfo>("/camera/camera_info", &qos)
        .unwrap();
    let mut plan = Plan {
        good: Vec::new(),
        wrong_encoding: 350,
        short_data: 450,
        bad_flow: 500,
        gt_travel: (seq.frames[FRAMES - 1].camera_to_world.translation.vector
            - seq.frames[0].camera_to_world.translation.vector)
            .norm(),
    };
    let flow_msg = |ms: i64, f: &scenefilter_data::FlowField| {
        let n = f.width * f.height;
        let buf = FlowImage::from_fn(f.width as u32, f.height as u32, |x, y| {
            let i = y as usize * f.width + x as usize;
            LumaA([f.data[i], f.data[n + i]])
        });
        image::from_flow(Header::new(stamp(ms), FRAME_ID), &buf).unwrap()
    };
    let log = |ms: i64, before_us: i64| (stamp(ms).to_nanos() - before_us * 1000) as u64;
    let write_frame = |w: &mut BagWriter, ms: i64, cam: Image, flow: Image| {
        let info = CameraInfo::pinhole(
            Header::new(stamp(ms), FRAME_ID),
            BAG_W as u32,
            BAG_H as u32,
            k.fx,
            k.fy,
            k.cx,
            k.cy,
        );
        // Flow and camera_info just ahead of the camera frame, as a camera driver sends them.
        w.write(flow_t, log(ms, 2000), &flow).unwrap();
        w.write(info_t, log(ms, 1000), &info).unwrap();
        w.write(cam_t, log(ms, 0), &cam).unwrap();
    };
    for (i, f) in seq.frames.iter().enumerate() {
        let ms = i as i64 * 100;
        let cam = image::from_rgb8(Header::new(stamp(ms), FRAME_ID), &f.rgb).unwrap();
        let mut flow = flow_msg(ms, &f.flow);
        if ms == plan.bad_flow {
            flow.encoding = "32FC1".into();
            flow.width *= 2;
            flow.step = flow.width * 4;
        }
        write_frame(&mut w, ms, cam.clone(), flow.clone());
        plan.good.push(ms);
        // Bad camera frames between good ones (each with a well-formed flow).
        if ms == 300 {
            let ms = plan.wrong_encoding;
            let mut bad = cam.clone();
            bad.header.stamp = stamp(ms);
            bad.encoding = "32FC1".into();
            bad.step = bad.width * 4;
            bad.data = vec![0; (bad.step * bad.height) as usize];
            let mut fl = flow.clone();
            fl.header.stamp = stamp(ms);
            write_frame(&mut w, ms, bad, fl);
        }
        if ms == 400 {
            let ms = plan.short_data;
            let mut bad = cam.clone();
            bad.header.stamp = stamp(ms);
            bad.data.truncate(1000);
            let mut fl = flow.clone();
            fl.header.stamp = stamp(ms);
            write_frame(&mut w, ms, bad, fl);
        }
    }
    w.finish().unwrap();
    plan
}

#[test]
fn bag_replay_into_the_node_on_the_shipped_weights() {
    if !in_private_netns("bag_replay_into_the_node_on_the_shipped_weights") {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let bag = tmp.path().join("town10_seq0");
    let plan = write_bag(&bag);

    let mut node = Command::new(env!("CARGO_BIN_EXE_perception_node"));
    node.args([
        "--ros-args",
        "-p",
        "input_qos:=reliable",
        "-p",
        "flow_timeout:=0.5",
        // The bad and missing flows are counted as the topic's: no internal flow (auto
        // would not wait for the flow of a frame after a pause of over a second).
        "-p",
        "flow_source:=topic",
        "-p",
        "diagnostics_period:=0.5",
    ])
    .env("ROS_DOMAIN_ID", DOMAIN.to_string())
    .env_remove("SCENEFILTER_WEIGHTS")
    .env("RUST_LOG", "info,rustdds=warn")
    .stdout(Stdio::null());
    let mut node = Proc::spawn("perception_node", node);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .worker_threads(2)
        .build()
        .unwrap();
    let rx = Arc::new(Mutex::new(Outputs::default()));
    // The tap: the camera frames bag_replay published (reliable, as the node's input),
    // in arrival order.
    let sent: Arc<Mutex<Vec<Time>>> = Arc::default();
    rt.block_on(async {
        let ctx = loopback_context(DOMAIN);
        let mut dds = spin_node(&ctx, "/e2e", "bag_checker");
        Outputs::subscribe_all(&mut dds, &rx, DEPTH);
        // Every image output read: none is skipped for want of a reader.
        Outputs::subscribe_image(&mut dds, &rx, FLOW_USED_TOPIC, DEPTH);
        let tap = sent.clone();
        subscribe(
            &mut dds,
            "/camera/image_raw",
            &reliable(DEPTH),
            move |img: Image| tap.lock().unwrap().push(img.header.stamp),
        );
        // The node is up and its reliable outputs reach us once a diagnostics report came.
        let deadline = Instant::now() + Duration::from_secs(90);
        while rx.lock().unwrap().diagnostics.is_empty() {
            assert!(
                Instant::now() < deadline,
                "no /diagnostics from the node within 90 s"
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        tokio::time::sleep(Duration::from_millis(1500)).await;

        let mut replay = Command::new(env!("CARGO_BIN_EXE_bag_replay"));
        replay
            .arg(&bag)
            .args([
                "--loop",
                "--rate",
                "0.35",
                "--wait-for-subscribers",
                "60",
                "--quiet",
            ])
            .env("ROS_DOMAIN_ID", DOMAIN.to_string())
            .stdout(Stdio::null());
        let mut replay = Proc::spawn("bag_replay", replay);
        // Until the second pass is through: two full passes of odometry.
        let deadline = Instant::now() + Duration::from_secs(90);
        loop {
            let passes = split_passes(&rx.lock().unwrap().odoms, |o| o.header.stamp);
            let sent_passes = split_passes(&sent.lock().unwrap(), |s| *s);
            // The second pass is through: all its outputs came, or the replayer began a
            // third (then check() accounts for every frame).
            if sent_passes.len() >= 3 || (passes.len() == 2 && passes[1].len() == plan.good.len()) {
                break;
            }
            assert!(
                Instant::now() < deadline,
                "two passes of odometry did not come within 90 s (got {:?} per pass; \
                 the replayer sent {:?} camera frames per pass)",
                passes.iter().map(Vec::len).collect::<Vec<_>>(),
                sent_passes.iter().map(Vec::len).collect::<Vec<_>>()
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        let status = replay.stop("INT", Duration::from_secs(15));
        assert!(
            status.success(),
            "bag_replay exited with an error on SIGINT"
        );
        // Let what is in flight land: the node's report has seen every frame we tapped,
        // and nothing new came for a while.
        let deadline = Instant::now() + Duration::from_secs(30);
        let mut last = (0, Instant::now());
        loop {
            {
                let r = rx.lock().unwrap();
                let n = r.odoms.len() + r.images.values().map(Vec::len).sum::<usize>();
                if n != last.0 {
                    last = (n, Instant::now());
                }
                let frames_in = r
                    .diagnostics
                    .last()
                    .and_then(|d| value(d, "frames_in"))
                    .and_then(|v| v.parse::<usize>().ok());
                if frames_in == Some(sent.lock().unwrap().len())
                    && last.1.elapsed() > Duration::from_secs(2)
                {
                    break;
                }
            }
            assert!(
                Instant::now() < deadline,
                "outputs did not settle within 30 s"
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    });
    let status = node.stop("TERM", Duration::from_secs(20));
    assert!(
        status.success(),
        "perception_node did not exit cleanly on SIGTERM"
    );
    drop(rt);
    check(&rx.lock().unwrap(), &sent.lock().unwrap(), &plan);
}

/// Splits a sequence into passes of the bag: a new pass starts where the stamp goes back.
fn split_passes<T: Clone>(items: &[T], stamp: impl Fn(&T) -> Time) -> Vec<Vec<T>> {
    let mut passes: Vec<Vec<T>> = Vec::new();
    let mut last: Option<i64> = None;
    for item in items {
        let s = stamp(item).to_nanos();
        if last.is_none_or(|l| s < l) {
            passes.push(Vec::new());
        }
        passes.last_mut().unwrap().push(item.clone());
        last = Some(s);
    }
    passes
}

/// `r`: what the node output; `sent`: the stamps of the camera frames the replayer sent.
fn check(r: &Outputs, sent: &[Time], plan: &Plan) {
    // What the replayer sent: passes of the whole bag (the last one may be cut short).
    let sent_passes = split_passes(sent, |s| *s);
    assert!(
        sent_passes.len() >= 2,
        "the bag looped: {} passes sent",
        sent_passes.len()
    );
    let bag_order: Vec<i64> = {
        let mut v = plan.good.clone();
        v.extend([plan.wrong_encoding, plan.short_data]);
        v.sort();
        v
    };
    for (i, pass) in sent_passes.iter().enumerate() {
        let stamps: Vec<i64> = pass.iter().map(ms_of).collect();
        assert_eq!(
            stamps,
            bag_order[..stamps.len()],
            "pass {i} sent the bag's camera frames in order"
        );
    }
    let sent_bad = |ms: i64| sent.iter().filter(|s| ms_of(s) == ms).count() as u64;
    // Every good camera frame sent, in the order sent.
    let expect: Vec<Time> = sent
        .iter()
        .filter(|s| ![plan.wrong_encoding, plan.short_data].contains(&ms_of(s)))
        .copied()
        .collect();
    let good_sent = expect.len();

    // Diagnostics: the report that had seen every frame.
    let diag = r
        .diagnostics
        .iter()
        .rev()
        .find(|d| value(d, "frames_in") == Some(&sent.len().to_string()))
        .expect("a report that saw every frame");
    let get = |k: &str| value(diag, k).map(str::to_owned);
    let num = |k: &str| -> usize { get(k).map_or(0, |v| v.parse().unwrap()) };
    // On a loaded machine the node may fall behind and drop frames (newest wins): every
    // frame sent is then output, rejected or counted as dropped, and outputs keep order.
    let dropped = num("dropped.newest_wins");
    let expect = if dropped == 0 {
        expect
    } else {
        eprintln!("note: the node dropped {dropped} frames (newest wins) under load");
        let got: Vec<Time> = r.odoms.iter().map(|o| o.header.stamp).collect();
        let mut it = expect.iter();
        assert!(
            got.iter().all(|g| it.any(|e| e == g)),
            "outputs are a subsequence of the good frames sent"
        );
        got
    };
    assert_eq!(diag.status[0].hardware_id, "/scenefilter");
    assert_eq!(num("frames_processed"), expect.len());
    assert_eq!(num("frames_out"), expect.len());
    let (bad_encoding, bad_length) = (
        num("rejected.camera_encoding"),
        num("rejected.camera_data_length"),
    );
    assert_eq!(
        expect.len() + bad_encoding + bad_length + dropped,
        sent.len(),
        "every frame sent is output, rejected or dropped"
    );
    if dropped == 0 {
        assert_eq!(expect.len(), good_sent);
        assert_eq!(bad_encoding as u64, sent_bad(plan.wrong_encoding));
        assert_eq!(bad_length as u64, sent_bad(plan.short_data));
        assert_eq!(
            num("rejected.flow_encoding") as u64,
            sent_bad(plan.bad_flow),
            "the bad flow is counted (its frame ran on zero flow)"
        );
    } else {
        // A dropped frame may be a bad one: each count is what was sent, less at most
        // the frames dropped.
        let within = |counted: usize, sent: u64| {
            counted as u64 <= sent && counted as u64 + dropped as u64 >= sent
        };
        assert!(within(bad_encoding, sent_bad(plan.wrong_encoding)));
        assert!(within(bad_length, sent_bad(plan.short_data)));
        assert!(within(
            num("rejected.flow_encoding"),
            sent_bad(plan.bad_flow)
        ));
    }
    assert_eq!(num("resets.stamp_backwards"), sent_passes.len() - 1);
    assert_eq!(num("resets"), sent_passes.len() - 1);
    assert_eq!(num("unsubscribed_image_skips"), 0);
    assert!(r
        .diagnostics
        .iter()
        .any(|d| value(d, "latency_p50_ms").is_some()));

    let odom_stamps: Vec<Time> = r.odoms.iter().map(|o| o.header.stamp).collect();
    assert_eq!(
        odom_stamps, expect,
        "one odometry per good frame sent, in order"
    );
    let pose_stamps: Vec<Time> = r.poses.iter().map(|p| p.header.stamp).collect();
    assert_eq!(pose_stamps, expect, "pose stamps");
    let tf_stamps: Vec<Time> = r.tfs.iter().map(|t| t.transforms[0].header.stamp).collect();
    assert_eq!(tf_stamps, expect, "tf stamps");
    for (topic, encoding, bytes_per_pixel) in [
        ("/scenefilter/segmentation", "mono8", 1),
        ("/scenefilter/segmentation/color", "rgb8", 3),
        ("/scenefilter/depth", "32FC1", 4),
    ] {
        let imgs = r.images.get(topic).map(Vec::as_slice).unwrap_or_default();
        let stamps: Vec<Time> = imgs.iter().map(|i| i.header.stamp).collect();
        assert_eq!(
            stamps, expect,
            "{topic}: one image per good frame, in order"
        );
        let (out_w, out_h) = out_size();
        for img in imgs {
            assert_eq!(
                (img.encoding.as_str(), img.width, img.height),
                (encoding, out_w, out_h),
                "{topic}"
            );
            assert_eq!(img.data.len(), (out_w * out_h) as usize * bytes_per_pixel);
            assert_eq!(img.header.frame_id, FRAME_ID, "{topic} frame id");
            image::decode(img).expect("a well-formed image");
        }
    }
    // Depth in metres within the network's range; class ids within the 22 CARLA classes.
    use scenefilter_net::depth_decoder::{MAX_DEPTH_M, MIN_DEPTH_M};
    for img in &r.images["/scenefilter/depth"] {
        let d = image::to_float1(img).unwrap();
        assert!(d
            .as_raw()
            .iter()
            .all(|v| v.is_finite() && *v >= MIN_DEPTH_M * 0.999 && *v <= MAX_DEPTH_M * 1.001));
        let near = d.as_raw().iter().filter(|v| **v < 100.0).count();
        assert!(
            near > d.as_raw().len() / 2,
            "most of a street scene is nearer than 100 m"
        );
    }
    for img in &r.images["/scenefilter/segmentation"] {
        assert!(img.data.iter().all(|&c| c < 22));
    }
    for o in &r.odoms {
        assert_eq!(
            (o.header.frame_id.as_str(), o.child_frame_id.as_str()),
            ("odom", "camera_link")
        );
    }
    assert!(r.poses.iter().all(|p| p.header.frame_id == "odom"));
    assert!(r.tfs.iter().all(|t| t.transforms.len() == 1
        && t.transforms[0].header.frame_id == "odom"
        && t.transforms[0].child_frame_id == "camera_link"));

    // The trajectory: it moves, restarts at the origin when the bag loops, and the second
    // pass (a fresh state on the same frames) reproduces the first.
    let passes = split_passes(&r.odoms, |o| o.header.stamp);
    assert!(passes.len() >= 2);
    let (first, second) = (&passes[0], &passes[1]);
    assert_eq!(pos(&first[0]).norm(), 0.0, "a stream starts at the origin");
    let travel = pos(first.last().unwrap()).norm();
    assert!(
        travel > 0.25 * plan.gt_travel,
        "the predicted trajectory moves: {travel:.3} m (ground truth {:.3} m)",
        plan.gt_travel
    );
    assert!(
        first[1..].iter().all(|o| speed(o) > 0.0),
        "a twist from the motion"
    );
    assert_eq!(
        pos(&second[0]).norm(),
        0.0,
        "the loop resets the trajectory"
    );
    assert_eq!(speed(&second[0]), 0.0, "no twist on a stream's first frame");
    if dropped == 0 {
        assert_eq!(first.len(), plan.good.len());
        assert_eq!(second.len(), plan.good.len());
        for (a, b) in first.iter().zip(second) {
            assert!(
                (pos(a) - pos(b)).norm() < 1e-3,
                "after the reset the same frames give the same trajectory: {} vs {}",
                pos(a),
                pos(b)
            );
        }
    }
}
