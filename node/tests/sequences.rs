//! A bag of two sequences (`carla_to_bag` over two copies of the CARLA-layout fixture): the
//! node resets at the boundary, and the scorers (`run_summary`, the node's own offline
//! metrics) score each sequence exactly as a run over that sequence alone scores it.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

fn fixture_sequence() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/carla/Town03/seq_0042")
}

fn ok(cmd: &mut Command, what: &str) -> String {
    let out = cmd.output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{what}:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

/// Converts the sequences `range` of `root` to a bag, runs the node offline over it on the
/// shipped weights, and scores the outputs with `run_summary`: (offline metrics.json, the
/// summary's JSON, the summary's table).
fn run(dir: &Path, root: &Path, name: &str, range: &str) -> (Value, Value, String) {
    let bag = dir.join(format!("{name}_in"));
    let out = dir.join(format!("{name}_out"));
    ok(
        Command::new(env!("CARGO_BIN_EXE_carla_to_bag"))
            .arg(root)
            .arg(&bag)
            .args(["--sequences", range]),
        "carla_to_bag",
    );
    ok(
        Command::new(env!("CARGO_BIN_EXE_perception_node"))
            .arg("--bag")
            .arg(&bag)
            .arg("--out")
            .arg(&out),
        "perception_node --bag",
    );
    let offline: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let json = dir.join(format!("{name}_summary.json"));
    let table = ok(
        Command::new(env!("CARGO_BIN_EXE_run_summary"))
            .arg("--truth")
            .arg(&bag)
            .arg("--outputs")
            .arg(&out)
            .arg("--json")
            .arg(&json),
        "run_summary",
    );
    let summary: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    (offline, summary, table)
}

fn close(a: &Value, b: &Value, what: &str) {
    let (a, b) = (a.as_f64(), b.as_f64());
    let (Some(x), Some(y)) = (a, b) else {
        panic!("{what}: {a:?} vs {b:?}");
    };
    assert!(
        (x - y).abs() <= 1e-6 * y.abs().max(1.0),
        "{what}: {x} vs {y}"
    );
}

#[test]
fn each_sequence_of_a_two_sequence_bag_scores_as_it_does_alone() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("carla");
    std::fs::create_dir_all(root.join("Town03")).unwrap();
    for seq in ["seq_0042", "seq_0043"] {
        std::os::unix::fs::symlink(fixture_sequence(), root.join("Town03").join(seq)).unwrap();
    }
    let (both_offline, both, table) = run(dir.path(), &root, "both", "42-43");
    let (_, first, _) = run(dir.path(), &root, "first", "42");
    let (_, second, _) = run(dir.path(), &root, "second", "43");

    // The node reset its state before the second sequence.
    assert_eq!(both_offline["resets"]["gap"], 1, "{both_offline}");
    let sequences = both["sequences"].as_array().unwrap();
    assert_eq!(sequences.len(), 2, "{both}");
    for (i, alone) in [&first, &second].into_iter().enumerate() {
        let alone_seq = &alone["sequences"].as_array().unwrap()[0];
        assert_eq!(alone["sequences"].as_array().unwrap().len(), 1, "{alone}");
        assert_eq!(sequences[i]["frames"], alone_seq["frames"]);
        for key in ["ate_m", "depth_rmse_m", "depth_abs_rel", "miou"] {
            close(
                &sequences[i][key],
                &alone_seq[key],
                &format!("sequence {} {key}", i + 1),
            );
            // The node's own offline scoring splits the same way and agrees.
            close(
                &both_offline["metrics"]["sequences"][i][key],
                &alone_seq[key],
                &format!("offline metrics, sequence {} {key}", i + 1),
            );
        }
        // A sequence alone scores as the whole run over it.
        close(&alone["ate_m"], &alone_seq["ate_m"], "ATE alone");
        close(
            &alone["depth_rmse_m"],
            &alone_seq["depth_rmse_m"],
            "RMSE alone",
        );
    }
    // The overall ATE is the RMS over both sequences' poses (each of 3 frames).
    let rms = |a: f64, b: f64| ((a * a + b * b) / 2.0).sqrt();
    let expect = rms(
        first["ate_m"].as_f64().unwrap(),
        second["ate_m"].as_f64().unwrap(),
    );
    close(&both["ate_m"], &Value::from(expect), "overall ATE");
    // The table says so, with the depth range it counted.
    assert!(table.contains("| sequence | first stamp (s) |"), "{table}");
    assert!(
        table.contains("| depth range (truth) | 0.1-100 m |"),
        "{table}"
    );
    assert!(table.contains("| sequences | 2 |"), "{table}");
}
