//! The reader against `tests/fixtures/carla/` (written by Python's pickle, numpy and
//! Pillow): every value of its expected.json; and the errors for broken sequences.

use std::path::{Path, PathBuf};

use nalgebra::{Quaternion, UnitQuaternion};
use scenefilter_data::carla::{self, ClipConfig, ClipDataset, ExtrinsicsConvention, SequenceKey};
use scenefilter_data::{npy, DataError};

fn fixture_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/carla")
}

fn probe(key: &str) -> (usize, usize) {
    let (r, c) = key.split_once(',').unwrap();
    (r.parse().unwrap(), c.parse().unwrap())
}

#[test]
fn fixture_sequence_matches_expected_json() {
    let root = fixture_root();
    let expected: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("expected.json")).unwrap())
            .unwrap();
    let seqs = carla::list_sequences(&root, &carla::all_towns(), &[]).unwrap();
    assert_eq!(seqs.len(), 1);
    assert_eq!(
        seqs[0].key,
        SequenceKey {
            town: expected["town"].as_u64().unwrap() as u32,
            index: expected["seq"].as_u64().unwrap() as u32
        }
    );
    let seq = carla::read_sequence(&seqs[0].dir, None).unwrap();
    assert_eq!(seq.size(), (512, 1024));
    assert!(
        !seq.intrinsics_from_meta,
        "the fixture has no intrinsics: 90 degree default"
    );
    assert!((seq.intrinsics.hfov_deg() - 90.0).abs() < 1e-9);
    let poses = carla::odom_poses(&seq.extrinsics, ExtrinsicsConvention::CameraToWorld);
    let frames = expected["frames"].as_array().unwrap();
    assert_eq!(frames.len(), seq.frames.len());
    let mut checked = 0;
    for (t, (want, got)) in frames.iter().zip(&seq.frames).enumerate() {
        assert!(got.flow_from_file);
        for (k, v) in want["rgb"].as_object().unwrap() {
            let (r, c) = probe(k);
            let px = got.rgb.get_pixel(c as u32, r as u32).0;
            let want: Vec<u8> = v
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_u64().unwrap() as u8)
                .collect();
            assert_eq!(px.to_vec(), want, "frame {t} rgb at {k}");
            checked += 1;
        }
        for (k, v) in want["class_id"].as_object().unwrap() {
            let (r, c) = probe(k);
            assert_eq!(
                got.class_ids.get_pixel(c as u32, r as u32).0[0] as u64,
                v.as_u64().unwrap(),
                "frame {t} class at {k}"
            );
            checked += 1;
        }
        for (k, v) in want["depth_m"].as_object().unwrap() {
            let (r, c) = probe(k);
            let d = got.depth.at(r, c) as f64;
            let w = v.as_f64().unwrap();
            assert!(
                (d - w).abs() <= 1e-6 * w.max(1.0),
                "frame {t} depth at {k}: {d} vs {w}"
            );
            checked += 1;
        }
        for (k, v) in want["flow_uv"].as_object().unwrap() {
            let (r, c) = probe(k);
            let uv = v.as_array().unwrap();
            assert_eq!(
                got.flow.u(r, c) as f64,
                uv[0].as_f64().unwrap(),
                "frame {t} u at {k}"
            );
            assert_eq!(
                got.flow.v(r, c) as f64,
                uv[1].as_f64().unwrap(),
                "frame {t} v at {k}"
            );
            checked += 1;
        }
        let p = &poses[t];
        let pos: Vec<f64> = want["odom_position"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let tr = p.translation.vector;
        for i in 0..3 {
            assert!(
                (tr[i] - pos[i]).abs() < 1e-9,
                "frame {t} position {tr:?} vs {pos:?}"
            );
        }
        let q: Vec<f64> = want["odom_orientation_xyzw"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let want_q = UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2]));
        assert!(
            p.rotation.angle_to(&want_q) < 1e-9,
            "frame {t} orientation {:?} vs {q:?}",
            p.rotation
        );
        checked += 2;
    }
    assert_eq!(checked, 3 * (4 * 5 + 2));
}

#[test]
fn fixture_as_a_resized_clip() {
    let config = ClipConfig {
        frames: 3,
        height: 256,
        width: 512,
        ..ClipConfig::default()
    };
    let ds = ClipDataset::new(&fixture_root(), &[3], config).unwrap();
    assert_eq!(ds.len(), 1);
    let clip = ds.get(0).unwrap();
    let (h, w) = (256, 512);
    assert_eq!(clip.images.len(), 3 * 3 * h * w);
    assert_eq!(clip.flows.len(), 3 * 2 * h * w);
    assert_eq!(clip.class_ids.len(), 3 * h * w);
    assert!(clip.images.iter().all(|v| (0.0..=1.0).contains(v)));
    // The fixture's flow is u = 1.5 + ..., v = 0 at frame 0: halved with the image.
    let full = carla::read_sequence(&ds.sequences[0].dir, None).unwrap();
    let u_full = full.frames[1].flow.u(0, 0);
    let u_clip = clip.flows[2 * h * w];
    assert!(
        (u_clip - u_full / 2.0).abs() < 0.3,
        "{u_clip} vs {u_full}/2"
    );
    assert_eq!(clip.relative_motion.len(), 3);
    assert!(clip.relative_motion[0].translation.vector.norm() == 0.0);
    assert!((clip.intrinsics.fx - 256.0).abs() < 1e-9);
    assert_eq!(
        ClipDataset::for_split(
            &fixture_root(),
            carla::Split::Validation,
            ClipConfig::default()
        )
        .unwrap()
        .len(),
        0
    );
    let excl = ClipConfig {
        frames: 3,
        excluded: vec!["Town03/seq_0042".parse().unwrap()],
        ..ClipConfig::default()
    };
    assert_eq!(
        ClipDataset::new(&fixture_root(), &[3], excl).unwrap().len(),
        0
    );
}

/// A writable copy of the fixture sequence.
fn copy_fixture() -> (tempfile::TempDir, PathBuf) {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("Town03/seq_0042");
    std::fs::create_dir_all(&dir).unwrap();
    for e in std::fs::read_dir(fixture_root().join("Town03/seq_0042")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), dir.join(e.file_name())).unwrap();
    }
    (tmp, dir)
}

fn read_err(dir: &Path) -> DataError {
    carla::read_sequence(dir, None).expect_err("broken sequence must not read")
}

#[test]
fn missing_file_is_named() {
    let (_tmp, dir) = copy_fixture();
    std::fs::remove_file(dir.join("depth_001.png")).unwrap();
    let err = read_err(&dir);
    assert!(matches!(err, DataError::Missing { .. }), "{err:?}");
    assert!(
        err.to_string().contains("depth_001.png") && err.to_string().contains("missing"),
        "{err}"
    );
    std::fs::remove_file(dir.join("flow_002.npy")).unwrap();
    std::fs::copy(
        fixture_root().join("Town03/seq_0042/depth_001.png"),
        dir.join("depth_001.png"),
    )
    .unwrap();
    let err = read_err(&dir);
    assert!(err.to_string().contains("flow_002"), "{err}");
    // Frame 0 may lack flow: it is zero.
    std::fs::remove_file(dir.join("flow_000.npy")).unwrap();
    let seq = carla::read_sequence(&dir, Some(0..2)).unwrap();
    assert!(!seq.frames[0].flow_from_file && seq.frames[0].flow.data.iter().all(|v| *v == 0.0));
}

#[test]
fn truncated_png_is_named() {
    let (_tmp, dir) = copy_fixture();
    let p = dir.join("img_001.png");
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    let err = read_err(&dir);
    assert!(matches!(err, DataError::Image { .. }), "{err:?}");
    assert!(err.to_string().contains("img_001.png"), "{err}");
}

#[test]
fn wrong_size_is_named() {
    let (_tmp, dir) = copy_fixture();
    image::RgbImage::new(100, 50)
        .save(dir.join("segmentation_002.png"))
        .unwrap();
    let err = read_err(&dir);
    assert!(matches!(err, DataError::Size { .. }), "{err:?}");
    let s = err.to_string();
    assert!(
        s.contains("segmentation_002.png") && s.contains("100x50") && s.contains("1024x512"),
        "{s}"
    );
}

#[test]
fn unreadable_pickle_is_named() {
    let (_tmp, dir) = copy_fixture();
    std::fs::write(dir.join("meta.pkl"), b"\x80\x04\x95garbage").unwrap();
    let err = read_err(&dir);
    assert!(matches!(err, DataError::Pickle { .. }), "{err:?}");
    assert!(err.to_string().contains("meta.pkl"), "{err}");
}

#[test]
fn bad_flow_shape_is_named() {
    let (_tmp, dir) = copy_fixture();
    let bytes = npy::encode_npy(
        &[3, 512, 1024],
        &vec![0.0; 3 * 512 * 1024],
        npy::NpyDtype::F16,
    );
    std::fs::write(dir.join("flow_001.npy"), bytes).unwrap();
    let err = read_err(&dir);
    assert!(matches!(err, DataError::Shape { .. }), "{err:?}");
    assert!(
        err.to_string().contains("flow_001.npy") && err.to_string().contains("[3, 512, 1024]"),
        "{err}"
    );
}

#[test]
fn too_few_extrinsics_is_named() {
    let (_tmp, dir) = copy_fixture();
    // Copy img/seg/depth/flow 002 as frame 003: meta.pkl only has 3 matrices.
    for stem in ["img", "segmentation", "depth"] {
        std::fs::copy(
            dir.join(format!("{stem}_002.png")),
            dir.join(format!("{stem}_003.png")),
        )
        .unwrap();
    }
    std::fs::copy(dir.join("flow_002.npy"), dir.join("flow_003.npy")).unwrap();
    let err = read_err(&dir);
    assert!(
        err.to_string().contains("meta.pkl") && err.to_string().contains("3 matrices"),
        "{err}"
    );
}
