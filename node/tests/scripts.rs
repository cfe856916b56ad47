//! The launch-free scripts (`launch-free-scripts/`) run green, print their summary, and
//! leave no process behind, also when interrupted with SIGINT in the middle of a run.
//!
//! Each script runs in a process group of its own; afterwards no process of that group
//! may be left (every child of the script, and their children, inherit the group). The
//! scripts use the binaries this `cargo test` built (`SF_BIN`, `SF_NO_BUILD=1`) and their
//! DDS graphs run inside the test's private network namespace, each test on its own
//! `ROS_DOMAIN_ID`. With `SCENEFILTER_DEMO_LOG=FILE` the short demo's output is also
//! written to FILE (`.ci/run` shows it from there instead of running the demo again).

use std::io::{BufRead, BufReader, Read};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// The DDS graphs and builds of these tests run one at a time (2-core CI machine).
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner())
}

fn scripts() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch-free-scripts")
}

/// Where this test's binaries are (the same profile, features and target directory).
fn bin_dir() -> PathBuf {
    Path::new(env!("CARGO_BIN_EXE_perception_node"))
        .parent()
        .unwrap()
        .to_owned()
}

/// `synth` is scenefilter-train's binary: built by a workspace build, as CI's.
fn synth() -> PathBuf {
    let p = bin_dir().join("synth");
    assert!(
        p.is_file(),
        "{} is not built: run the tests with --workspace (as tests/run.sh does)",
        p.display()
    );
    p
}

fn script(name: &str, domain: u16) -> Command {
    let mut c = Command::new("bash");
    c.arg(scripts().join(name))
        .env("SF_BIN", bin_dir())
        .env("SF_NO_BUILD", "1")
        .env("ROS_DOMAIN_ID", domain.to_string())
        .env("RUST_LOG", "warn,rustdds=off")
        .stdin(Stdio::null())
        .process_group(0);
    c
}

fn rerun_args() -> &'static [&'static str] {
    if cfg!(feature = "rerun") {
        &[]
    } else {
        &["--no-rerun"]
    }
}

/// Processes of process group `pgid`, with their command lines.
fn group_members(pgid: u32) -> Vec<String> {
    let mut out = Vec::new();
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return out;
    };
    for entry in dir.flatten() {
        let name = entry.file_name();
        let Some(pid) = name.to_str().and_then(|n| n.parse::<u32>().ok()) else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            continue;
        };
        // pid (comm) state ppid pgrp ...: comm may hold spaces, so split after the ')'.
        let Some(rest) = stat.rfind(')').map(|i| &stat[i + 1..]) else {
            continue;
        };
        let fields: Vec<&str> = rest.split_whitespace().collect();
        if fields.get(2).and_then(|g| g.parse::<u32>().ok()) == Some(pgid) {
            let cmd = std::fs::read(format!("/proc/{pid}/cmdline"))
                .map(|c| String::from_utf8_lossy(&c).replace('\0', " "))
                .unwrap_or_default();
            out.push(format!("{pid} {cmd}"));
        }
    }
    out
}

/// Asserts that nothing of the script's process group is left (a few seconds' grace for
/// processes that are exiting).
fn assert_no_process_left(pgid: u32, what: &str) {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let left = group_members(pgid);
        if left.is_empty() {
            return;
        }
        if Instant::now() > deadline {
            panic!("{what} left processes behind:\n{}", left.join("\n"));
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// Waits for `child`, killing its group after `limit`.
fn wait_limited(child: &mut Child, limit: Duration, what: &str) -> std::process::ExitStatus {
    let deadline = Instant::now() + limit;
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        if Instant::now() > deadline {
            let _ = Command::new("kill")
                .args(["-KILL", "--", &format!("-{}", child.id())])
                .status();
            panic!("{what} did not finish within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Runs a script to its end; returns its status, stdout and stderr.
fn run_script(mut cmd: Command, limit: Duration, what: &str) -> (bool, String, String) {
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pgid = child.id();
    let mut stdout = child.stdout.take().unwrap();
    let mut stderr = child.stderr.take().unwrap();
    let out = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = stdout.read_to_string(&mut s);
        s
    });
    let err = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = stderr.read_to_string(&mut s);
        s
    });
    let status = wait_limited(&mut child, limit, what);
    assert_no_process_left(pgid, what);
    (status.success(), out.join().unwrap(), err.join().unwrap())
}

#[test]
fn every_script_has_help() {
    let _one = serial();
    for (name, expect) in [
        ("demo.sh", "Usage: launch-free-scripts/demo.sh"),
        (
            "replay_carla.sh",
            "Usage: launch-free-scripts/replay_carla.sh",
        ),
        ("node.sh", "perception_node's own options"),
        ("replay.sh", "bag_replay's own options"),
    ] {
        let (ok, out, err) = run_script(
            {
                let mut c = script(name, 0);
                c.arg("--help");
                c
            },
            Duration::from_secs(60),
            name,
        );
        assert!(ok, "{name} --help failed:\n{out}\n{err}");
        assert!(out.contains(expect), "{name} --help:\n{out}");
    }
    // node.sh and replay.sh pass --help on to the binaries.
    let (_, out, _) = run_script(
        {
            let mut c = script("replay.sh", 0);
            c.arg("--help");
            c
        },
        Duration::from_secs(60),
        "replay.sh",
    );
    assert!(out.contains("--rerun <SINK>"), "{out}");
}

#[test]
fn short_demo_prints_its_summary_and_cleans_up() {
    // Held across the re-run in a namespace too: one DDS graph at a time.
    let _one = serial();
    if !scenefilter_tests::in_private_netns("short_demo_prints_its_summary_and_cleans_up") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("demo");
    let mut cmd = script("demo.sh", 71);
    cmd.arg("--short")
        .arg("--out")
        .arg(&out_dir)
        .args(rerun_args());
    let started = Instant::now();
    let (ok, out, err) = run_script(cmd, Duration::from_secs(300), "demo.sh --short");
    eprintln!(
        "demo.sh --short took {:.1} s",
        started.elapsed().as_secs_f64()
    );
    if let Some(log) = std::env::var_os("SCENEFILTER_DEMO_LOG") {
        std::fs::write(&log, &out).unwrap();
    }
    assert!(ok, "demo.sh --short failed:\n{out}\n{err}");
    // Quiet and plain: no error lines, no colour codes in a log that is no terminal.
    for (name, text) in [("stdout", &out), ("stderr", &err)] {
        assert!(!text.contains("ERROR"), "an ERROR line on {name}:\n{text}");
        assert!(!text.contains('\x1b'), "escape codes on {name}:\n{text}");
    }
    for row in [
        "| frames in | 8 |",
        "| mIoU |",
        "| depth AbsRel |",
        "| ATE (m) |",
    ] {
        assert!(out.contains(row), "no `{row}` in the summary:\n{out}");
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("summary.json")).unwrap())
            .unwrap();
    let scored = summary["scored_frames"].as_u64().unwrap();
    assert!(scored >= 1, "{summary}");
    let miou = summary["miou"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&miou), "{summary}");
    if cfg!(feature = "rerun") {
        // The live node paired the replayed ground truth with its outputs.
        let rrd = out_dir.join("demo.rrd");
        let checker = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/python/check_rrd.py");
        let check = Command::new("python3")
            .arg(checker)
            .arg(&rrd)
            .args(["1", "--ground-truth-scalars"])
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&check.stdout);
        assert!(
            check.status.success(),
            "check_rrd.py {}:\n{text}",
            rrd.display()
        );
    }
}

#[test]
fn replay_carla_runs_on_the_dataset_layout() {
    // Held across the re-run in a namespace too: one DDS graph at a time.
    let _one = serial();
    if !scenefilter_tests::in_private_netns("replay_carla_runs_on_the_dataset_layout") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("dataset");
    // A small dataset in the lab's layout (ROOT/Town10/seq_NNNN/...), as synth writes it.
    let gen = Command::new(synth())
        .arg("--out")
        .arg(&data)
        .args(["--towns", "10", "--sequences", "1", "--frames", "4"])
        .args(["--height", "64", "--width", "128", "--seed", "7"])
        .output()
        .unwrap();
    assert!(
        gen.status.success(),
        "{}",
        String::from_utf8_lossy(&gen.stderr)
    );
    assert!(data.join("Town10").is_dir(), "synth wrote no Town10");
    let out_dir = dir.path().join("run");
    let mut cmd = script("replay_carla.sh", 72);
    cmd.arg(&data)
        .args([
            "--towns",
            "10",
            "--sequences",
            "1",
            "--frames",
            "4",
            "--no-rerun",
        ])
        .arg("--out")
        .arg(&out_dir);
    let (ok, out, err) = run_script(cmd, Duration::from_secs(300), "replay_carla.sh");
    assert!(ok, "replay_carla.sh failed:\n{out}\n{err}");
    assert!(out.contains("| frames in | 4 |"), "{out}");
    assert!(out.contains("| mIoU |"), "{out}");
    assert!(out_dir.join("outputs").is_dir(), "{out}");
}

#[test]
fn sigint_mid_run_stops_every_child() {
    // Held across the re-run in a namespace too: one DDS graph at a time.
    let _one = serial();
    if !scenefilter_tests::in_private_netns("sigint_mid_run_stops_every_child") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let mut cmd = script("demo.sh", 73);
    // Long enough to be interrupted while the node, the recorder and the replay all run.
    cmd.args(["--short", "--frames", "12", "--rate", "0.25", "--no-rerun"])
        .arg("--out")
        .arg(dir.path().join("demo"))
        .stdout(Stdio::piped())
        .stderr(Stdio::null());
    let mut child = cmd.spawn().unwrap();
    let pgid = child.id();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let deadline = Instant::now() + Duration::from_secs(240);
    let mut seen = Vec::new();
    loop {
        match rx.recv_timeout(Duration::from_millis(200)) {
            Ok(line) => {
                let replaying = line.starts_with("== replaying");
                seen.push(line);
                if replaying {
                    break;
                }
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                panic!("demo.sh ended before replaying:\n{}", seen.join("\n"))
            }
        }
        assert!(
            Instant::now() < deadline,
            "demo.sh did not reach the replay:\n{}",
            seen.join("\n")
        );
    }
    // Let the replay get going, then interrupt the script alone (not its group): it must
    // stop its children itself.
    std::thread::sleep(Duration::from_secs(2));
    let running = group_members(pgid);
    for name in ["perception_node", "bag_record", "bag_replay"] {
        assert!(
            running.iter().any(|p| p.contains(name)),
            "{name} not running at the interrupt:\n{}",
            running.join("\n")
        );
    }
    let kill = Command::new("kill")
        .args(["-INT", &pgid.to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let status = wait_limited(&mut child, Duration::from_secs(60), "interrupted demo.sh");
    // On a fast machine the short demo can finish between the check above and the signal
    // (seen once in a clean-clone run); then only the cleanup below is under test.
    if status.success() {
        eprintln!("demo.sh finished before the SIGINT landed; checking cleanup only");
    }
    assert_no_process_left(pgid, "interrupted demo.sh");
}
