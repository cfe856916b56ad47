//! Fault tests over loopback DDS (each in its own private network namespace): the camera
//! publisher dies and comes back, the node is SIGKILLed and restarted, bags that loop,
//! have a gap or go back in time, and a raw Cyclone DDS writer sending malformed samples
//! on the node's inputs. `perception_node` runs as a child process on a tiny random
//! network at 64x32; the test's own node (the probe) watches its outputs and diagnostics.

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Duration;

use scenefilter_tests::bags::write_camera_bag;
use scenefilter_tests::graph::{diag, ms_of, sleep_ms, Probe};
use scenefilter_tests::in_private_netns;
use scenefilter_tests::procs::{bin, node_command, wait_until, Proc};

const W: u32 = 64;
const H: u32 = 32;
/// Generous: 2 shared cores, and discovery of a new participant can take seconds.
const LONG: Duration = Duration::from_secs(60);

fn replay(domain: u16, bag: &std::path::Path, extra: &[&str]) -> Proc {
    let mut cmd = Command::new(bin("bag_replay"));
    cmd.arg(bag)
        .args(["--wait-for-subscribers", "60", "--delay", "0.5"])
        .args(extra)
        .env("ROS_DOMAIN_ID", domain.to_string())
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null());
    Proc::spawn("bag_replay", cmd)
}

fn position(o: &scenefilter_msgs::nav_msgs::Odometry) -> f64 {
    let p = &o.pose.pose.position;
    (p.x * p.x + p.y * p.y + p.z * p.z).sqrt()
}

/// Waits until the node's diagnostics have counted every output the probe received and
/// are not older than the last one (so counters and received outputs agree).
fn settled_diagnostics(probe: &Probe) -> scenefilter_msgs::diagnostic_msgs::DiagnosticArray {
    sleep_ms(500);
    let received = probe.odom_count() as u64;
    probe.wait_diag(LONG, "frames_out equal to the outputs received", |d| {
        diag(d, "frames_out") == received
    })
}

#[test]
fn camera_publisher_dies_and_comes_back() {
    if !in_private_netns("camera_publisher_dies_and_comes_back") {
        return;
    }
    const DOMAIN: u16 = 111;
    let tmp = tempfile::tempdir().unwrap();
    let bag = tmp.path().join("camera");
    let stamps: Vec<i64> = (0..40).map(|i| i * 100).collect();
    write_camera_bag(&bag, &stamps, W, H);

    // The node's log, checked at the end: the probe listens to one image output only.
    let log_path = tmp.path().join("node.log");
    let mut cmd = node_command(DOMAIN, &["flow_timeout:=0.3"]);
    cmd.stderr(std::fs::File::create(&log_path).unwrap());
    let mut node = Proc::spawn("perception_node", cmd);
    let probe = Probe::start(DOMAIN, "watcher", true);
    let node_pid = node.pid();

    // The camera runs, then dies (SIGKILL) part-way through the bag.
    let mut first = replay(DOMAIN, &bag, &[]);
    wait_until(LONG, "10 outputs from the first camera", || {
        probe.odom_count() >= 10
    });
    first.signal("KILL");
    first
        .wait_timeout(Duration::from_secs(10))
        .expect("bag_replay gone");
    sleep_ms(1500);
    let before = probe.odom_count();
    let last_before = *probe.rx().odom_ms().last().unwrap();
    assert!(
        last_before < 3900,
        "the camera died before the end of its bag"
    );
    assert!(
        node.is_running(),
        "perception_node survives its camera dying"
    );

    // It comes back (a fresh process, a fresh DDS participant) and starts its bag again:
    // the stamps go back, so the node resets its state and restarts the trajectory.
    let mut second = replay(DOMAIN, &bag, &[]);
    let out = second
        .wait_timeout(Duration::from_secs(120))
        .expect("the second replay finishes");
    assert!(out.success(), "bag_replay: {out}");
    sleep_ms(1000);
    assert!(node.is_running(), "perception_node was never restarted");
    assert_eq!(node.pid(), node_pid);

    let d = settled_diagnostics(&probe);
    let r = probe.rx();
    let after: Vec<_> = r.odoms[before..].iter().map(|(_, o)| o.clone()).collect();
    eprintln!(
        "camera restart: {} outputs before the camera died (last stamp {last_before} ms), {} \
         after it came back; resets {} (stamp_backwards {})",
        before,
        after.len(),
        diag(&d, "resets"),
        diag(&d, "resets.stamp_backwards")
    );
    assert!(
        after.len() >= 30,
        "outputs resume after the camera came back: {} of 40",
        after.len()
    );
    let first_after = &after[0];
    assert!(ms_of(&first_after.header.stamp) < last_before);
    assert_eq!(
        position(first_after),
        0.0,
        "state reset: the trajectory restarts at the origin"
    );
    assert!(position(after.last().unwrap()) > 0.0, "and moves again");
    assert_eq!(
        diag(&d, "resets.stamp_backwards"),
        1,
        "one reset, for the jump back"
    );
    assert_eq!(diag(&d, "resets"), 1);
    drop(r);
    node.signal("TERM");
    let status = node
        .wait_timeout(Duration::from_secs(20))
        .expect("exit on SIGTERM");
    assert!(status.success(), "{status}");
    // Outputs nobody subscribes to (segmentation/color, depth) are not an error: the node
    // logged none (it once logged ros2-client's "not known to node" 5 times a second each).
    let log = std::fs::read_to_string(&log_path).unwrap();
    // (RustDDS's own shutdown errors about multicast in a loopback-only namespace aside.)
    let errors: Vec<&str> = log
        .lines()
        .filter(|l| l.contains("ERROR") && (l.contains("ros2_client") || l.contains("scenefilter")))
        .collect();
    assert!(
        errors.is_empty(),
        "{} ERROR lines in the node's log, e.g. {:?}",
        errors.len(),
        errors.first()
    );
}

#[test]
fn node_killed_mid_stream_and_restarted_rejoins() {
    if !in_private_netns("node_killed_mid_stream_and_restarted_rejoins") {
        return;
    }
    const DOMAIN: u16 = 112;
    let probe = Probe::start(DOMAIN, "watcher", true);
    let mut node = Proc::spawn(
        "perception_node",
        node_command(DOMAIN, &["flow_timeout:=0.3"]),
    );
    probe.wait_for_node(LONG);
    // A 10 Hz stream; the first node outputs frames.
    let mut ms = 0;
    probe.send_until_output(ms, W, H, LONG);
    while probe.odom_count() < 8 {
        ms += 100;
        probe.send(ms, W, H);
        sleep_ms(100);
        assert!(ms < 60_000, "the first node does not keep up");
    }
    let pid = node.pid();
    node.signal("KILL");
    node.wait_timeout(Duration::from_secs(10))
        .expect("SIGKILL ends it");
    let killed_at = ms;
    // The stream goes on while no node runs (a second of frames is lost).
    for _ in 0..10 {
        ms += 100;
        probe.send(ms, W, H);
        sleep_ms(100);
    }
    sleep_ms(500);
    let before = probe.odom_count();
    let mut node = Proc::spawn(
        "perception_node",
        node_command(DOMAIN, &["flow_timeout:=0.3"]),
    );
    assert_ne!(node.pid(), pid);
    // The stream goes on; the new node discovers us and publishes to the same subscriber.
    ms += 100;
    let tries = probe.send_until_output(ms, W, H, Duration::from_secs(90));
    ms += 100 * tries as i64;
    for _ in 0..10 {
        probe.send(ms, W, H);
        ms += 100;
        sleep_ms(100);
    }
    sleep_ms(1000);
    let d = probe.wait_diag(LONG, "diagnostics of the new node", |d| {
        diag(d, "frames_out") > 0 && diag(d, "frames_out") < before as u64
    });
    let r = probe.rx();
    let after: Vec<_> = r.odoms[before..].iter().map(|(_, o)| o.clone()).collect();
    eprintln!(
        "node restart: {before} outputs from the first node (killed after stamp {killed_at} \
         ms), {} from the second (first stamp {} ms, {tries} frames sent before it answered); \
         its diagnostics: frames_out {}",
        after.len(),
        ms_of(&after[0].header.stamp),
        diag(&d, "frames_out")
    );
    assert!(
        after.len() >= 10,
        "the restarted node publishes: {}",
        after.len()
    );
    assert!(ms_of(&after[0].header.stamp) > killed_at + 1000);
    assert_eq!(
        position(&after[0]),
        0.0,
        "a new node starts a new trajectory"
    );
    let stamps: Vec<i64> = after.iter().map(|o| ms_of(&o.header.stamp)).collect();
    assert!(
        stamps.windows(2).all(|w| w[0] < w[1]),
        "in order: {stamps:?}"
    );
    assert_eq!(diag(&d, "resets"), 0, "a fresh node has nothing to reset");
    drop(r);
    node.signal("TERM");
    let status = node
        .wait_timeout(Duration::from_secs(20))
        .expect("exit on SIGTERM");
    assert!(status.success(), "{status}");
}

/// Plays `stamps` through `bag_replay` (with `extra` options) into a fresh node and
/// returns the probe once the replay ended (or, with `--loop`, once `loops` jumps back
/// were output) and the diagnostics have settled.
fn play_into_node(
    domain: u16,
    stamps: &[i64],
    extra: &[&str],
    until_loops: Option<usize>,
) -> (
    Probe,
    scenefilter_msgs::diagnostic_msgs::DiagnosticArray,
    Proc,
) {
    let tmp = tempfile::tempdir().unwrap();
    let bag = tmp.path().join("bag");
    write_camera_bag(&bag, stamps, W, H);
    let node = Proc::spawn(
        "perception_node",
        node_command(
            domain,
            &[
                "flow_timeout:=0.3",
                "reset_gap:=1.0",
                "reorder_window:=0.25",
            ],
        ),
    );
    let probe = Probe::start(domain, "watcher", true);
    let mut player = replay(domain, &bag, extra);
    match until_loops {
        Some(n) => {
            wait_until(Duration::from_secs(120), "the loops", || {
                let ms = probe.rx().odom_ms();
                ms.windows(2).filter(|w| w[1] < w[0]).count() >= n
            });
            player.signal("KILL");
            player.wait_timeout(Duration::from_secs(10));
        }
        None => {
            let s = player
                .wait_timeout(Duration::from_secs(120))
                .expect("bag_replay finishes");
            assert!(s.success(), "bag_replay: {s}");
        }
    }
    let d = settled_diagnostics(&probe);
    (probe, d, node)
}

#[test]
fn a_looping_bag_resets_at_each_pass() {
    if !in_private_netns("a_looping_bag_resets_at_each_pass") {
        return;
    }
    let stamps: Vec<i64> = (0..10).map(|i| i * 100).collect();
    let (probe, d, mut node) = play_into_node(113, &stamps, &["--loop"], Some(2));
    let r = probe.rx();
    let ms = r.odom_ms();
    let jumps: Vec<usize> = (1..ms.len()).filter(|&i| ms[i] < ms[i - 1]).collect();
    eprintln!(
        "loop: {} outputs, {} jumps back; diagnostics resets {} (stamp_backwards {})",
        ms.len(),
        jumps.len(),
        diag(&d, "resets"),
        diag(&d, "resets.stamp_backwards")
    );
    assert!(jumps.len() >= 2);
    assert_eq!(diag(&d, "resets.stamp_backwards"), jumps.len() as u64);
    assert_eq!(diag(&d, "resets"), jumps.len() as u64);
    for &i in &jumps {
        assert_eq!(
            position(&r.odoms[i].1),
            0.0,
            "a new pass starts at the origin"
        );
        assert!(position(&r.odoms[i - 1].1) > 0.0, "the pass before moved");
    }
    assert!(node.is_running());
}

#[test]
fn a_bag_with_a_gap_resets_once_and_goes_on() {
    if !in_private_netns("a_bag_with_a_gap_resets_once_and_goes_on") {
        return;
    }
    // 10 Hz, then 2.5 s of nothing in the stamps (reset_gap 1 s), then 10 Hz again. The
    // log times stay at 10 Hz: the camera's clock jumped, not the recorder's.
    let stamps: Vec<i64> = (0..8)
        .map(|i| i * 100)
        .chain((0..8).map(|i| 3200 + i * 100))
        .collect();
    let (probe, d, mut node) = play_into_node(114, &stamps, &[], None);
    let r = probe.rx();
    let ms = r.odom_ms();
    eprintln!(
        "gap: {} outputs of 16; resets {} (gap {})",
        ms.len(),
        diag(&d, "resets"),
        diag(&d, "resets.gap")
    );
    assert_eq!(diag(&d, "resets.gap"), 1);
    assert_eq!(diag(&d, "resets"), 1);
    let after = ms
        .iter()
        .position(|&m| m >= 3200)
        .expect("outputs after the gap");
    assert!(ms.len() - after >= 6, "outputs go on after the gap: {ms:?}");
    assert!(after > 0);
    let (o_before, o_after) = (&r.odoms[after - 1].1, &r.odoms[after].1);
    // A gap resets the recurrent state, not the trajectory: the pose carries over with no
    // motion composed across the gap, and the twist is zero (no dt).
    let p = |o: &scenefilter_msgs::nav_msgs::Odometry| {
        let q = &o.pose.pose.position;
        [q.x, q.y, q.z]
    };
    assert_eq!(p(o_after), p(o_before), "no motion across the gap");
    let tw = &o_after.twist.twist.linear;
    assert_eq!((tw.x, tw.y, tw.z), (0.0, 0.0, 0.0));
    assert!(node.is_running());
}

#[test]
fn a_bag_whose_stamps_go_backwards_resets_or_rejects() {
    if !in_private_netns("a_bag_whose_stamps_go_backwards_resets_or_rejects") {
        return;
    }
    // 0..900; 800 (0.1 s back, inside reorder_window: rejected as out of order); 1000,
    // 1100; then 500.. (0.6 s back: a reset, the trajectory starts again).
    let stamps: Vec<i64> = (0..10)
        .map(|i| i * 100)
        .chain([800, 1000, 1100])
        .chain((0..6).map(|i| 500 + i * 100))
        .collect();
    let (probe, d, mut node) = play_into_node(115, &stamps, &[], None);
    let r = probe.rx();
    let ms = r.odom_ms();
    eprintln!(
        "backwards: {} outputs of {}; resets {} (stamp_backwards {}), rejected out_of_order {}",
        ms.len(),
        stamps.len(),
        diag(&d, "resets"),
        diag(&d, "resets.stamp_backwards"),
        diag(&d, "rejected.out_of_order")
    );
    assert_eq!(diag(&d, "rejected.out_of_order"), 1);
    assert_eq!(diag(&d, "resets.stamp_backwards"), 1);
    assert_eq!(diag(&d, "resets"), 1);
    let expect: Vec<i64> = stamps
        .iter()
        .enumerate()
        .filter(|&(i, _)| i != 10)
        .map(|(_, &m)| m)
        .collect();
    assert_eq!(ms, expect, "every frame but the out-of-order one is output");
    let jump = 1 + ms.iter().position(|&m| m == 1100).unwrap();
    assert_eq!(ms[jump], 500);
    assert_eq!(
        position(&r.odoms[jump].1),
        0.0,
        "the jump back restarts the trajectory"
    );
    assert!(position(&r.odoms[jump - 1].1) > 0.0);
    assert!(node.is_running());
}

#[test]
fn malformed_samples_from_a_raw_cyclone_writer_are_counted_and_skipped() {
    if !in_private_netns("malformed_samples_from_a_raw_cyclone_writer_are_counted_and_skipped") {
        return;
    }
    const DOMAIN: u16 = 116;
    let manifest = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let config = manifest
        .join("fixtures/dds/cyclone-loopback.xml")
        .canonicalize()
        .expect("tests/fixtures/dds/cyclone-loopback.xml");
    let script = manifest.join("python/malformed_writer.py");
    let import = Command::new("python3")
        .args(["-c", "import cyclonedds"])
        .status()
        .expect("python3");
    assert!(
        import.success(),
        "python3 cannot import cyclonedds: pip install -r tests/requirements.txt"
    );

    let mut node = Proc::spawn(
        "perception_node",
        node_command(DOMAIN, &["flow_timeout:=0.3"]),
    );
    let probe = Probe::start(DOMAIN, "watcher", true);
    probe.wait_for_node(LONG);
    probe.send_until_output(0, W, H, LONG);
    let good_before = probe.odom_count();

    const COUNT: u64 = 5;
    let kinds = ["truncated", "huge_seq", "bad_utf8", "garbage", "lying"];
    for topic in ["rt/camera/image_raw", "rt/camera/optical_flow"] {
        for kind in kinds {
            let out = Command::new("python3")
                .arg(&script)
                .args([topic, kind, &COUNT.to_string()])
                .env("ROS_DOMAIN_ID", DOMAIN.to_string())
                .env("CYCLONEDDS_URI", format!("file://{}", config.display()))
                .output()
                .expect("python3 malformed_writer.py");
            let stdout = String::from_utf8_lossy(&out.stdout);
            assert!(
                out.status.success(),
                "malformed writer {topic} {kind}: {stdout}\n{}",
                String::from_utf8_lossy(&out.stderr)
            );
            assert!(
                node.is_running(),
                "perception_node survives {kind} on {topic}"
            );
            // A good frame in between: the node goes on.
            let ms = 1000 * (probe.odom_count() as i64 + 1);
            probe.send_until_output(ms, W, H, LONG);
        }
    }
    // And a run of good frames after all of it.
    let mut ms = 100_000;
    let n0 = probe.odom_count();
    for _ in 0..10 {
        probe.send(ms, W, H);
        ms += 100;
        sleep_ms(100);
    }
    wait_until(LONG, "outputs for the last 10 good frames", || {
        probe.odom_count() >= n0 + 10
    });
    let d = settled_diagnostics(&probe);
    let undecodable_cam = diag(&d, "rejected.camera_undecodable");
    let undecodable_flow = diag(&d, "rejected.flow_undecodable");
    eprintln!(
        "malformed: {} good outputs before, {} after; rejected: camera_undecodable {}, \
         flow_undecodable {}, camera_too_large {}, flow_too_large {}; flow_unmatched {}",
        good_before,
        probe.odom_count() - good_before,
        undecodable_cam,
        undecodable_flow,
        diag(&d, "rejected.camera_too_large"),
        diag(&d, "rejected.flow_too_large"),
        diag(&d, "flow_unmatched"),
    );
    // Four undecodable kinds of COUNT samples each, on each topic (best effort could lose
    // one on loopback, hence >=; none may slip through decoded).
    assert!(
        (4 * COUNT - 2..=4 * COUNT).contains(&undecodable_cam),
        "camera_undecodable {undecodable_cam}"
    );
    assert!(
        (4 * COUNT - 2..=4 * COUNT).contains(&undecodable_flow),
        "flow_undecodable {undecodable_flow}"
    );
    let too_large = diag(&d, "rejected.camera_too_large");
    assert!(
        (COUNT - 1..=COUNT).contains(&too_large),
        "camera_too_large {too_large}"
    );
    assert!(node.is_running());
    node.signal("TERM");
    let status = node
        .wait_timeout(Duration::from_secs(20))
        .expect("exit on SIGTERM");
    assert!(status.success(), "{status}");
}
