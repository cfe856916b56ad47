//! What the training tests share: a tiny generated dataset and the tiny run config.

use std::path::Path;

use scenefilter_data::palette::NUM_CLASSES;
use scenefilter_data::synth::{generate_dataset, SynthConfig};
use scenefilter_train::config::{ModelPreset, Regime, TrainConfig};
use scenefilter_train::log::StepRow;

/// Writes towns 1 (train), 2 (validation) and 10 (test), two 8-frame sequences each.
pub fn dataset(root: &Path, towns: &[u32]) {
    let cfg = SynthConfig {
        width: 64,
        height: 32,
        frames: 8,
        ..SynthConfig::default()
    };
    generate_dataset(root, towns, 2, 7, &cfg, &|| {}).unwrap();
}

pub fn tiny_config(regime: Regime, data: &Path) -> TrainConfig {
    let mut c = TrainConfig::new(regime, data);
    c.model = ModelPreset::Tiny.config(NUM_CLASSES);
    c.height = 32;
    c.width = 64;
    c.clip_frames = 3;
    c.clip_stride = 2; // 3 clips per 8-frame sequence: 6 training clips
    c.epochs = 3;
    c.lr = 3e-3;
    c.workers = 1;
    c.loss.rotation_weight = 10.0;
    c
}

/// Asserts that two runs' step losses agree, step by step, to `rel` times the larger of the
/// loss and 1: an interrupted and resumed run against the uninterrupted one.
pub fn assert_same_losses(uninterrupted: &[StepRow], resumed: &[StepRow], rel: f32) {
    assert_eq!(uninterrupted.len(), resumed.len());
    for (x, y) in uninterrupted.iter().zip(resumed) {
        assert_eq!(x.step, y.step);
        let tol = rel * x.losses.total.abs().max(1.0);
        assert!(
            (x.losses.total - y.losses.total).abs() <= tol,
            "step {}: {} uninterrupted vs {} resumed",
            x.step,
            x.losses.total,
            y.losses.total
        );
    }
}
