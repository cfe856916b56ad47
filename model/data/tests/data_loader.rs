//! The prefetching loader and Corrupted CARLA on a small generated dataset.

use std::path::Path;
use std::sync::Arc;

use scenefilter_data::carla::{self, ClipConfig, ClipDataset};
use scenefilter_data::corrupt::{self, CorruptionConfig};
use scenefilter_data::loader::{self, ClipLoader, LoaderConfig};
use scenefilter_data::synth::{self, SynthConfig};

fn make_dataset(root: &Path) {
    let cfg = SynthConfig {
        width: 64,
        height: 32,
        frames: 6,
        write_flow_valid: false,
        ..SynthConfig::default()
    };
    let dirs = synth::generate_dataset(root, &[1, 2], 2, 5, &cfg, &|| {}).unwrap();
    assert_eq!(dirs.len(), 4);
}

fn clip_config() -> ClipConfig {
    ClipConfig {
        frames: 3,
        stride: 3,
        height: 16,
        width: 32,
        ..ClipConfig::default()
    }
}

#[test]
fn loader_delivers_the_dataset_in_order() {
    let tmp = tempfile::tempdir().unwrap();
    make_dataset(tmp.path());
    let ds = Arc::new(ClipDataset::new(tmp.path(), &[1, 2], clip_config()).unwrap());
    assert_eq!(ds.len(), 8, "4 sequences x 2 clips");
    let direct: Vec<_> = (0..ds.len()).map(|i| ds.get(i).unwrap()).collect();
    assert_eq!(direct[1].start, 3);
    assert_eq!(direct[0].images.len(), 3 * 3 * 16 * 32);
    for workers in [1, 2, 3] {
        let got: Vec<_> = ClipLoader::sequential(
            ds.clone(),
            LoaderConfig {
                workers,
                prefetch: 1,
                transform: None,
            },
        )
        .map(Result::unwrap)
        .collect();
        assert_eq!(got, direct, "{workers} workers");
    }
    let order = loader::shuffled_order(ds.len(), 1, 0);
    let got: Vec<_> = ClipLoader::new(ds.clone(), order.clone(), LoaderConfig::default())
        .map(Result::unwrap)
        .collect();
    for (clip, &i) in got.iter().zip(&order) {
        assert_eq!(clip, &direct[i]);
    }
    // Dropping a loader with clips still in flight stops its workers.
    let mut early = ClipLoader::sequential(ds.clone(), LoaderConfig::default());
    assert!(early.next().unwrap().is_ok());
    drop(early);
    // Splits: town 2 is validation.
    let val = ClipDataset::for_split(tmp.path(), carla::Split::Validation, clip_config()).unwrap();
    assert!(val.sequences.iter().all(|s| s.key.town == 2) && val.len() == 4);
}

#[test]
fn loader_reports_errors_naming_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    make_dataset(tmp.path());
    let ds = Arc::new(ClipDataset::new(tmp.path(), &[1], clip_config()).unwrap());
    std::fs::remove_file(tmp.path().join("Town01/seq_0001/depth_004.png")).unwrap();
    let results: Vec<_> = ClipLoader::sequential(ds, LoaderConfig::default()).collect();
    assert_eq!(results.len(), 4);
    assert!(results[0].is_ok() && results[1].is_ok() && results[2].is_ok());
    let err = results[3].as_ref().unwrap_err().to_string();
    assert!(err.contains("seq_0001/depth_004.png"), "{err}");
}

#[test]
fn corruption_on_the_fly_is_seeded_per_clip() {
    let tmp = tempfile::tempdir().unwrap();
    make_dataset(tmp.path());
    let ds = Arc::new(ClipDataset::new(tmp.path(), &[1, 2], clip_config()).unwrap());
    let cfg = Arc::new(CorruptionConfig::default());
    let run = |seed: u64| -> Vec<_> {
        let cfg = cfg.clone();
        let transform: loader::ClipTransform = Arc::new(move |clip, _| {
            corrupt::corrupt_clip(clip, &cfg, seed);
        });
        ClipLoader::sequential(
            ds.clone(),
            LoaderConfig {
                workers: 2,
                prefetch: 2,
                transform: Some(transform),
            },
        )
        .map(Result::unwrap)
        .collect()
    };
    let (a, b, c) = (run(3), run(3), run(4));
    assert_eq!(a, b, "same seed, same corruption");
    for (i, (ca, cc)) in a.iter().zip(&c).enumerate() {
        let clean = ds.get(i).unwrap();
        assert_ne!(ca.images, clean.images);
        assert_ne!(ca.images, cc.images, "another seed, another corruption");
        assert_eq!(
            (&ca.class_ids, &ca.depth_m, &ca.flows),
            (&clean.class_ids, &clean.depth_m, &clean.flows),
            "labels untouched"
        );
        assert!(ca.images.iter().all(|v| (0.0..=1.0).contains(v)));
    }
}

#[test]
fn corrupted_dataset_on_disk_reads_back() {
    let tmp = tempfile::tempdir().unwrap();
    let (src, dst, dst2) = (
        tmp.path().join("base"),
        tmp.path().join("corrupted"),
        tmp.path().join("again"),
    );
    make_dataset(&src);
    let cfg = CorruptionConfig::default();
    let dirs = corrupt::write_corrupted_dataset(&src, &dst, &[1, 2], &cfg, 9).unwrap();
    assert_eq!(dirs.len(), 4);
    corrupt::write_corrupted_dataset(&src, &dst2, &[1], &cfg, 9).unwrap();
    for s in carla::list_sequences(&src, &[1, 2], &[]).unwrap() {
        let rel = s.dir.strip_prefix(&src).unwrap();
        let clean = carla::read_sequence(&s.dir, None).unwrap();
        let bad = carla::read_sequence(&dst.join(rel), None).unwrap();
        assert_eq!(bad.extrinsics, clean.extrinsics);
        assert_eq!(bad.intrinsics, clean.intrinsics);
        for (f, g) in clean.frames.iter().zip(&bad.frames) {
            assert_eq!(
                (&f.class_ids, &f.depth, &f.flow),
                (&g.class_ids, &g.depth, &g.flow)
            );
            assert_ne!(f.rgb, g.rgb);
        }
        if s.key.town == 1 {
            for t in 0..6 {
                let a = std::fs::read(carla::image_path(&dst.join(rel), t)).unwrap();
                let b = std::fs::read(carla::image_path(&dst2.join(rel), t)).unwrap();
                assert_eq!(a, b, "deterministic on disk");
            }
        }
    }
}
