//! Writers killed part-way (no DDS): `perception_node --bag IN --out OUT` and
//! `carla_to_bag` SIGKILLed mid-write leave a bag that scenefilter's reader reads up to its
//! last complete chunk (the Python `rosbags` 0.11 reader refuses an MCAP file without its
//! footer: "File end magic is invalid"); the trainer SIGKILLed mid-epoch
//! continues with `--resume` with no step lost or repeated, on the same loss curve as an
//! uninterrupted run.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use scenefilter_msgs::bag::{Bag, OnError, ReadOptions};
use scenefilter_msgs::sensor_msgs::Image;
use scenefilter_tests::bags::write_camera_bag;
use scenefilter_tests::graph::ms_of;
use scenefilter_tests::procs::{bin, wait_until, Proc};

fn mcap_bytes(dir: &Path) -> u64 {
    std::fs::read_dir(dir)
        .map(|d| {
            d.flatten()
                .filter(|e| e.path().extension().is_some_and(|x| x == "mcap"))
                .filter_map(|e| e.metadata().ok())
                .map(|m| m.len())
                .sum()
        })
        .unwrap_or(0)
}

/// Reads every message of a (possibly truncated) bag: (messages per topic, problems,
/// the message count metadata.yaml promises).
fn read_back(
    dir: &Path,
) -> (
    BTreeMap<String, Vec<scenefilter_msgs::bag::BagMessage>>,
    Vec<String>,
    u64,
) {
    let bag = Bag::open(dir).unwrap_or_else(|e| panic!("{} does not open: {e}", dir.display()));
    let promised = bag.metadata().map_or(0, |m| m.message_count);
    let mut messages = bag
        .messages(&ReadOptions {
            on_error: OnError::SkipRest,
            ..Default::default()
        })
        .unwrap();
    let mut by_topic: BTreeMap<String, Vec<_>> = BTreeMap::new();
    for m in messages.by_ref() {
        let m = m.expect("SkipRest yields no errors");
        by_topic.entry(m.topic.name.clone()).or_default().push(m);
    }
    let problems = messages.problems().iter().map(|p| p.to_string()).collect();
    (by_topic, problems, promised)
}

/// Starts `cmd`, SIGKILLs it once its bag in `out` holds more than `bytes` of MCAP, and
/// returns the MCAP size at the kill; panics if the writer finished first.
fn kill_mid_write(name: &str, cmd: Command, out: &Path, bytes: u64) -> u64 {
    let mut p = Proc::spawn(name, cmd);
    let deadline = Instant::now() + Duration::from_secs(300);
    loop {
        let size = mcap_bytes(out);
        if size > bytes {
            p.signal("KILL");
            p.wait_timeout(Duration::from_secs(10))
                .expect("SIGKILL ends it");
            return size;
        }
        assert!(
            p.is_running(),
            "{name} finished before it could be killed mid-write"
        );
        assert!(
            Instant::now() < deadline,
            "{name} wrote no {bytes} bytes in 300 s"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn offline_node_killed_mid_write_leaves_a_readable_bag() {
    let tmp = tempfile::tempdir().unwrap();
    let input = tmp.path().join("in");
    // Large frames, outputs at the input's size: chunks (768 KiB) close every few frames.
    let stamps: Vec<i64> = (0..300).map(|i| i * 100).collect();
    write_camera_bag(&input, &stamps, 320, 160);
    let out = tmp.path().join("out");
    let mut cmd = Command::new(bin("perception_node"));
    cmd.arg("--bag")
        .arg(&input)
        .arg("--out")
        .arg(&out)
        .args([
            "--random-weights",
            "--input-width",
            "64",
            "--input-height",
            "32",
            "--output-size",
            "input",
        ])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null());
    let size = kill_mid_write("perception_node --bag", cmd, &out, 3 * 768 * 1024);
    let (topics, problems, promised) = read_back(&out);
    let total: usize = topics.values().map(Vec::len).sum();
    eprintln!(
        "perception_node --bag killed at {size} bytes of MCAP: {total} messages readable \
         (metadata.yaml promised {promised}), problems: {problems:?}; per topic: {:?}",
        topics
            .iter()
            .map(|(k, v)| (k.as_str(), v.len()))
            .collect::<Vec<_>>()
    );
    assert!(
        total as u64 >= promised,
        "everything metadata.yaml counts is readable"
    );
    assert!(promised > 0, "metadata.yaml was written at a closed chunk");
    // Each image output topic holds a run of the input's frames from the first, each one
    // a well-formed image of the input's size.
    for topic in ["/scenefilter/segmentation", "/scenefilter/depth"] {
        let msgs = topics
            .get(topic)
            .unwrap_or_else(|| panic!("{topic} in the bag"));
        assert!(msgs.len() >= 2, "{topic}: {} messages", msgs.len());
        assert!(msgs.len() < stamps.len(), "the kill was mid-write");
        for (i, m) in msgs.iter().enumerate() {
            let img: Image = m.decode().unwrap_or_else(|e| panic!("{topic} #{i}: {e}"));
            assert_eq!(ms_of(&img.header.stamp), stamps[i], "{topic} #{i}");
            assert_eq!((img.width, img.height), (320, 160));
            scenefilter_msgs::image::decode(&img).expect("well-formed");
        }
    }
}

#[test]
fn carla_to_bag_killed_mid_write_leaves_a_readable_bag() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    let status = Command::new(bin("synth"))
        .arg("--out")
        .arg(&data)
        .args([
            "--towns",
            "1",
            "--sequences",
            "1",
            "--frames",
            "80",
            "--width",
            "256",
            "--height",
            "128",
            "--threads",
            "2",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success(), "synth: {status}");
    let out = tmp.path().join("bag");
    let mut cmd = Command::new(bin("carla_to_bag"));
    cmd.arg(&data)
        .arg(&out)
        .args(["--compression", "none"])
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    let size = kill_mid_write("carla_to_bag", cmd, &out, 2 * 768 * 1024);
    let (topics, problems, promised) = read_back(&out);
    let total: usize = topics.values().map(Vec::len).sum();
    eprintln!(
        "carla_to_bag killed at {size} bytes of MCAP: {total} messages readable (metadata.yaml \
         promised {promised}), problems: {problems:?}; per topic: {:?}",
        topics
            .iter()
            .map(|(k, v)| (k.as_str(), v.len()))
            .collect::<Vec<_>>()
    );
    assert!(promised > 0);
    assert!(total as u64 >= promised);
    let cams = &topics["/camera/image_raw"];
    assert!(
        cams.len() >= 2 && cams.len() < 80,
        "{} camera frames",
        cams.len()
    );
    let mut last = None;
    for m in cams {
        let img: Image = m.decode().unwrap();
        assert_eq!(
            (img.width, img.height, img.encoding.as_str()),
            (256, 128, "rgb8")
        );
        let t = img.header.stamp.to_nanos();
        assert!(last.is_none_or(|l| t > l), "frames in order");
        last = Some(t);
    }
}

/// (step, total loss) of a run's steps.csv.
fn steps_of(run: &Path) -> Vec<(u64, f64)> {
    let text = std::fs::read_to_string(run.join("steps.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (s, l) = (col("step"), col("loss_total"));
    lines
        .map(|line| {
            let f: Vec<&str> = line.split(',').collect();
            (f[s].parse().unwrap(), f[l].parse().unwrap())
        })
        .collect()
}

fn train_cmd(args: &[&str]) -> Command {
    let mut cmd = Command::new(bin("train"));
    cmd.args(args)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    cmd
}

#[test]
fn trainer_killed_mid_epoch_resumes_with_no_step_lost_or_repeated() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    let status = Command::new(bin("synth"))
        .arg("--out")
        .arg(&data)
        .args([
            "--towns",
            "1,2",
            "--sequences",
            "2",
            "--frames",
            "8",
            "--width",
            "64",
            "--height",
            "32",
            "--threads",
            "2",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    let d = data.to_str().unwrap();
    let base = |out: &Path| -> Vec<String> {
        [
            "e2e",
            "--data",
            d,
            "--model",
            "tiny",
            "--height",
            "32",
            "--width",
            "64",
            "--clip-frames",
            "3",
            "--clip-stride",
            "2",
            "--epochs",
            "2",
            "--batch-size",
            "1",
            "--checkpoint-every",
            "1",
            "--workers",
            "1",
            "--lr",
            "0.003",
            "--quiet",
            "--out",
        ]
        .iter()
        .map(|s| s.to_string())
        .chain([out.to_string_lossy().to_string()])
        .collect()
    };
    let run = |args: Vec<String>| {
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        let out = Proc::spawn("train", train_cmd(&refs)).output();
        assert!(
            out.status.success(),
            "train {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    };

    let whole = tmp.path().join("whole");
    run(base(&whole));
    let expected = steps_of(&whole);
    let per_epoch = expected.len() / 2;
    assert!(per_epoch >= 4, "{} steps in 2 epochs", expected.len());

    // The same run, SIGKILLed in the middle of its first epoch (after the checkpoint of
    // step 3, during step 4 or 5), then resumed.
    let parts = tmp.path().join("parts");
    let args = base(&parts);
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut p = Proc::spawn("train", train_cmd(&refs));
    let ckpt = parts.join("checkpoints/step_00000003");
    wait_until(Duration::from_secs(300), "checkpoint of step 3", || {
        ckpt.join("state.json").is_file() || !p.is_running()
    });
    p.signal("KILL");
    p.wait_timeout(Duration::from_secs(10))
        .expect("SIGKILL ends it");
    let latest = std::fs::read_to_string(parts.join("checkpoints/latest.json")).unwrap();
    let killed_after: Vec<u64> = steps_of(&parts).iter().map(|s| s.0).collect();
    eprintln!("trainer killed: latest checkpoint {latest}, steps.csv holds {killed_after:?}");
    assert!(
        killed_after.len() < per_epoch,
        "killed mid-epoch: {killed_after:?}"
    );
    run(vec![
        "--resume".into(),
        parts.to_string_lossy().to_string(),
        "--quiet".into(),
    ]);
    let resumed = steps_of(&parts);
    let steps: Vec<u64> = resumed.iter().map(|s| s.0).collect();
    let want: Vec<u64> = (1..=expected.len() as u64).collect();
    assert_eq!(steps, want, "every step exactly once, in order");
    let mut worst = 0f64;
    for ((s, a), (_, b)) in expected.iter().zip(&resumed) {
        let err = (a - b).abs() / a.abs().max(1.0);
        worst = worst.max(err);
        assert!(
            err <= 1e-4,
            "step {s}: loss {a} uninterrupted, {b} killed and resumed"
        );
    }
    eprintln!(
        "trainer: {} steps, killed after checkpoint 3, resumed; worst relative loss \
         difference to the uninterrupted run {worst:.2e}",
        resumed.len()
    );
}
