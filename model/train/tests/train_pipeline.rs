//! Training and evaluation end to end on a tiny generated dataset (32x64, 8-frame sequences,
//! the tiny network): pretrain then finetune, e2e on Corrupted CARLA with an interruption
//! and `--resume` (the same loss curve as an uninterrupted run), evaluate's report and
//! pictures, and bad input (missing dataset, empty split, corrupt checkpoint, weights of
//! another config, a run directory already in use) refused without losing what was written.

use std::path::{Path, PathBuf};

use scenefilter_data::carla::Split;
use scenefilter_data::palette::NUM_CLASSES;
use scenefilter_train::config::{ModelPreset, Regime, TrainConfig};
use scenefilter_train::eval::{evaluate, EvalOptions};
use scenefilter_train::log::{
    append_metrics, read_metrics, read_steps, EVALUATIONS_FILE, SPLIT_TRAIN, SPLIT_VALIDATION,
};
use scenefilter_train::trainer::{self, ResumeOptions, RunControl, RunOutcome};
use scenefilter_train::TrainError;

mod common;
use common::{assert_same_losses, dataset, tiny_config};

fn quiet() -> RunControl {
    RunControl::default()
}

fn files_of(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((p.clone(), std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn pretrain_then_finetune_then_evaluate() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    dataset(&data, &[1, 2, 10]);

    let pre = tmp.path().join("pre");
    let mut config = tiny_config(Regime::Pretrain, &data);
    config.epochs = 4;
    let outcome = trainer::start(&pre, config, &quiet()).unwrap();
    assert_eq!(outcome, RunOutcome::Finished { steps: 24 });
    for f in [
        "config.json",
        "metrics.csv",
        "steps.csv",
        "weights/last.bpk",
        "weights/last.config.json",
        "weights/last.train.json",
        "weights/best.bpk",
        "checkpoints/latest.json",
        "checkpoints/epoch_0004/model.bpk",
        "checkpoints/epoch_0004/optimizer.bpk",
        "checkpoints/epoch_0004/state.json",
        "plots/loss_total.png",
        "plots/loss_segmentation.png",
        "plots/loss_depth.png",
        "plots/loss_pose.png",
        "plots/macc_miou.png",
    ] {
        assert!(pre.join(f).is_file(), "{f} missing");
    }
    let rows = read_metrics(&pre.join("metrics.csv")).unwrap();
    assert_eq!(rows.len(), 8, "one row per epoch and split");
    let train: Vec<_> = rows.iter().filter(|r| r.split == SPLIT_TRAIN).collect();
    let val: Vec<_> = rows
        .iter()
        .filter(|r| r.split == SPLIT_VALIDATION)
        .collect();
    for column in ["loss_total", "loss_segmentation", "loss_depth"] {
        let first = train[0].value(column).unwrap();
        let last = train[3].value(column).unwrap();
        assert!(last < first, "train {column}: {first} -> {last}");
    }
    let (v0, v3) = (
        val[0].value("loss_total").unwrap(),
        val[3].value("loss_total").unwrap(),
    );
    assert!(v3 < v0, "validation loss {v0} -> {v3}");
    for column in ["macc", "miou", "depth_abs_rel", "ate_m", "rpe_trans_m"] {
        assert!(val[3].value(column).is_some(), "{column} not measured");
    }

    // Finetune from the pretrain weights, with the filters.
    let fine = tmp.path().join("fine");
    let mut config = tiny_config(Regime::Finetune, &data);
    config.epochs = 1;
    config.init_from = Some(pre.join("weights/last.bpk"));
    trainer::start(&fine, config, &quiet()).unwrap();
    let fine_rows = read_metrics(&fine.join("metrics.csv")).unwrap();
    // Starting from the pretrained weights, the first finetune epoch is already below the
    // first pretrain epoch.
    assert!(
        fine_rows[0].value("loss_total").unwrap() < train[0].value("loss_total").unwrap(),
        "finetune did not start from the pretrained weights"
    );
    let saved = TrainConfig::load(&fine.join("config.json")).unwrap();
    assert_eq!(saved.regime, Regime::Finetune);
    assert!(!saved.model_config().pretrain);

    // Evaluate on the test town.
    let out = tmp.path().join("eval");
    let options = EvalOptions::new(&data, Split::Test, fine.join("weights/last.bpk"), &out);
    let report = evaluate(&options, |_, _| {}).unwrap();
    assert_eq!(report.height, 32, "resolution taken from the training run");
    assert_eq!(report.model.clips, 6);
    for f in [
        "report.json",
        "per_class_iou.md",
        "grid.png",
        "trajectory.png",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    for key in [
        "macc",
        "miou",
        "pixel_acc",
        "depth_abs_rel",
        "depth_rmse",
        "delta1",
        "ate_m",
        "rpe_trans_m",
        "rpe_rot_deg",
        "temporal_consistency",
    ] {
        assert!(json[key].is_number(), "{key}: {}", json[key]);
        for baseline in ["majority_class", "mean_depth", "zero_motion"] {
            assert!(
                json["baselines"][baseline].get(key).is_some(),
                "baselines.{baseline}.{key} missing"
            );
        }
    }
    assert!(json["baselines"]["majority_class"]["miou"].is_number());
    assert!(json["baselines"]["mean_depth"]["depth_rmse"].is_number());
    assert!(json["baselines"]["zero_motion"]["ate_m"].is_number());
    assert_eq!(json["per_class"].as_array().unwrap().len(), NUM_CLASSES);
    let grid = image::open(out.join("grid.png")).unwrap();
    assert_eq!(
        (grid.width(), grid.height()),
        (5 * 64 + 4 * 2, 3 * 32 + 2 * 2)
    );
}

#[test]
fn an_interrupted_corrupted_e2e_run_resumes_exactly() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    dataset(&data, &[1, 2]);
    // Both runs start from the same weights, so only the resume can make them differ.
    let init = tmp.path().join("init.bpk");
    let device = scenefilter_net::backend::default_device();
    let mut config = tiny_config(Regime::E2e, &data);
    config.corrupted = true;
    config.epochs = 2;
    config.checkpoint_every = 2;
    let model = config.model_config().init(&device).unwrap();
    scenefilter_net::weights::save(&model, &config.model_config(), &init).unwrap();
    config.init_from = Some(init);

    let whole = tmp.path().join("whole");
    trainer::start(&whole, config.clone(), &quiet()).unwrap();

    let parts = tmp.path().join("parts");
    let control = RunControl {
        stop_after_steps: Some(4),
        ..RunControl::default()
    };
    let outcome = trainer::start(&parts, config.clone(), &control).unwrap();
    let RunOutcome::Stopped { checkpoint, steps } = outcome else {
        panic!("expected a stop, got {outcome:?}");
    };
    assert_eq!(steps, 4);
    assert!(checkpoint.ends_with("step_00000004"), "{checkpoint:?}");
    assert!(checkpoint.join("optimizer.bpk").is_file());
    assert!(
        parts.join("checkpoints/step_00000002").is_dir(),
        "every-N-steps checkpoint"
    );
    // A session's time budget, spent at once: one step, then a checkpoint. The data set
    // moved meanwhile (a run carried to another machine), and the resume is told where.
    let moved = tmp.path().join("data_moved");
    std::fs::rename(&data, &moved).unwrap();
    let control = RunControl {
        stop_after: Some(std::time::Duration::ZERO),
        ..RunControl::default()
    };
    let options = ResumeOptions {
        data: Some(moved.clone()),
        ..ResumeOptions::default()
    };
    let outcome = trainer::resume(&parts, &options, &control).unwrap();
    assert!(
        matches!(outcome, RunOutcome::Stopped { steps: 5, .. }),
        "{outcome:?}"
    );
    let saved = TrainConfig::load(&parts.join("config.json")).unwrap();
    assert_eq!(
        saved.data, moved,
        "the new data root is the run's from now on"
    );
    // Ctrl-C path: the stop flag set before the next step.
    let control = RunControl::default();
    control
        .stop
        .store(true, std::sync::atomic::Ordering::SeqCst);
    let outcome = trainer::resume(&parts, &ResumeOptions::default(), &control).unwrap();
    assert!(
        matches!(outcome, RunOutcome::Stopped { steps: 6, .. }),
        "{outcome:?}"
    );
    let outcome = trainer::resume(&parts, &ResumeOptions::default(), &quiet()).unwrap();
    assert_eq!(outcome, RunOutcome::Finished { steps: 12 });

    let a = read_steps(&whole.join("steps.csv")).unwrap();
    let b = read_steps(&parts.join("steps.csv")).unwrap();
    assert_eq!(a.len(), 12);
    assert_eq!(b.len(), 12);
    assert_same_losses(&a, &b, 1e-4);
    let ma = read_metrics(&whole.join("metrics.csv")).unwrap();
    let mb = read_metrics(&parts.join("metrics.csv")).unwrap();
    assert_eq!(ma.len(), mb.len());
    for (x, y) in ma.iter().zip(&mb) {
        for (va, vb) in x.values.iter().zip(&y.values) {
            match (va, vb) {
                (Some(p), Some(q)) => {
                    assert!((p - q).abs() <= 1e-3 * p.abs().max(1.0), "{x:?} vs {y:?}")
                }
                (None, None) => {}
                _ => panic!("{x:?} vs {y:?}"),
            }
        }
    }
    // Losses fall on corrupted data too.
    let first: f32 = a[..3].iter().map(|r| r.losses.total).sum();
    let last: f32 = a[9..].iter().map(|r| r.losses.total).sum();
    assert!(last < first, "{first} -> {last}");

    // The figures are drawn again from the tables alone; an evaluation row adds its own.
    std::fs::remove_dir_all(parts.join("plots")).unwrap();
    let names = |files: Vec<PathBuf>| -> Vec<String> {
        files
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect()
    };
    let drawn = names(trainer::redraw_plots(&parts).unwrap());
    assert!(drawn.contains(&"loss_total.png".to_string()), "{drawn:?}");
    assert!(
        drawn.contains(&"training_steps.png".to_string()),
        "{drawn:?}"
    );
    assert!(!drawn.contains(&"evaluations.png".to_string()), "{drawn:?}");
    let mut row = mb[mb.len() - 1].clone();
    row.split = "test_in_style".into();
    append_metrics(&parts.join(EVALUATIONS_FILE), row.clone()).unwrap();
    append_metrics(&parts.join(EVALUATIONS_FILE), row).unwrap();
    assert_eq!(
        read_metrics(&parts.join(EVALUATIONS_FILE)).unwrap().len(),
        2
    );
    let drawn = names(trainer::redraw_plots(&parts).unwrap());
    assert!(drawn.contains(&"evaluations.png".to_string()), "{drawn:?}");
    let err = trainer::redraw_plots(&tmp.path().join("no_run")).unwrap_err();
    assert!(err.to_string().contains("no_run"), "{err}");
}

#[test]
fn bad_input_is_a_clear_error_and_loses_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    // Missing dataset.
    let missing = tmp.path().join("no_such_dataset");
    let run = tmp.path().join("run_missing");
    let err = trainer::start(&run, tiny_config(Regime::E2e, &missing), &quiet()).unwrap_err();
    assert!(matches!(err, TrainError::Data(_)), "{err}");
    assert!(err.to_string().contains("no_such_dataset"), "{err}");
    assert!(!run.exists(), "nothing written for a run that cannot start");

    // Empty split: training towns but no validation town.
    let data = tmp.path().join("data");
    dataset(&data, &[1]);
    let err = trainer::start(&run, tiny_config(Regime::E2e, &data), &quiet()).unwrap_err();
    assert!(matches!(err, TrainError::EmptySplit { .. }), "{err}");
    assert!(err.to_string().contains("validation"), "{err}");
    let err = evaluate(
        &EvalOptions::new(
            &data,
            Split::Test,
            tmp.path().join("w.bpk"),
            tmp.path().join("e"),
        ),
        |_, _| {},
    )
    .unwrap_err();
    assert!(err.to_string().contains("w.bpk"), "missing weights: {err}");

    // A run to damage.
    dataset(&data, &[2]);
    let mut config = tiny_config(Regime::E2e, &data);
    config.epochs = 1;
    config.max_train_clips = Some(2);
    config.max_val_clips = Some(1);
    trainer::start(&run, config.clone(), &quiet()).unwrap();
    let before = files_of(&run);

    // Starting again into the same directory is refused.
    let err = trainer::start(&run, config.clone(), &quiet()).unwrap_err();
    assert!(matches!(err, TrainError::RunExists { .. }), "{err}");

    // Weights of another config: refused naming a tensor, for training and for evaluation.
    let mut other = config.clone();
    other.model = ModelPreset::Small.config(NUM_CLASSES);
    other.init_from = Some(run.join("weights/last.bpk"));
    let err = trainer::start(&tmp.path().join("run_other"), other.clone(), &quiet()).unwrap_err();
    assert!(matches!(err, TrainError::Model(_)), "{err}");
    assert!(!tmp.path().join("run_other").exists());
    let other_config = tmp.path().join("small.config.json");
    std::fs::write(
        &other_config,
        serde_json::to_string_pretty(&other.model).unwrap(),
    )
    .unwrap();
    let mut options = EvalOptions::new(
        &data,
        Split::Validation,
        run.join("weights/last.bpk"),
        tmp.path().join("e"),
    );
    options.model_config = Some(other_config);
    let err = evaluate(&options, |_, _| {}).unwrap_err();
    assert!(err.to_string().contains("do not fit"), "{err}");

    // A corrupt checkpoint: resume refuses it and the run is untouched.
    let latest = scenefilter_train::checkpoint::latest(&run).unwrap();
    let model_file = latest.join("model.bpk");
    let bytes = std::fs::read(&model_file).unwrap();
    std::fs::write(&model_file, &bytes[..bytes.len() / 3]).unwrap();
    let damaged = files_of(&run);
    let two_epochs = ResumeOptions {
        epochs: Some(2),
        ..Default::default()
    };
    let err = trainer::resume(&run, &two_epochs, &quiet()).unwrap_err();
    assert!(err.to_string().contains("model.bpk"), "{err}");
    assert_eq!(files_of(&run), damaged, "a failed resume wrote nothing");
    std::fs::write(latest.join("optimizer.bpk"), b"not burnpack").unwrap();
    std::fs::write(&model_file, &bytes).unwrap();
    let err = trainer::resume(&run, &two_epochs, &quiet()).unwrap_err();
    assert!(err.to_string().contains("optimizer.bpk"), "{err}");
    // Everything but the damaged checkpoint file is as it was.
    let after = files_of(&run);
    assert_eq!(after.len(), before.len());
}
