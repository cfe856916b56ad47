//! The CARLA dataset files (scenefilter-data): the pickle VM behind `meta.pkl`, `meta.pkl`
//! interpretation, `.npy` and `.flo` optical flow, PNG-encoded depth and segmentation.
//!
//! Byte 0 modulo 6: 0 any pickle (`pickle::from_bytes`, then the writer and reader again
//! on what it decoded), 1 `meta.pkl` (`carla::parse_meta` for a 1024x512 frame), 2 `.npy`
//! (`npy::parse_npy`, then as flow), 3 `.flo`, 4 a depth PNG (`carla::read_depth`),
//! 5 a segmentation PNG (`carla::read_class_ids`, `carla::read_rgb`).
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use scenefilter_data::{carla, flo, npy, pickle};
use scenefilter_fuzz::scratch_file;

fn pickle_any(bytes: &[u8]) {
    let Ok(value) = pickle::from_bytes(bytes) else {
        return;
    };
    let _ = (value.kind(), value.to_dense(), value.get("extrinsics"));
    // What the writer makes of a decoded value must be readable again.
    let again = pickle::from_bytes(&pickle::to_bytes(&value));
    assert!(again.is_ok(), "to_bytes output does not decode: {again:?}");
}

fuzz_target!(|data: &[u8]| {
    let Some((&sel, rest)) = data.split_first() else {
        return;
    };
    let path = Path::new("fuzz");
    match sel % 6 {
        0 => pickle_any(rest),
        1 => {
            if let Ok(meta) = carla::parse_meta(rest, path, 1024, 512) {
                let _ =
                    carla::odom_poses(&meta.extrinsics, carla::ExtrinsicsConvention::CameraToWorld);
            }
        }
        2 => {
            if let Ok(arr) = npy::parse_npy(rest, path) {
                let count: usize = arr.shape.iter().product();
                assert_eq!(count, arr.data.len(), "npy: shape and data disagree");
                let hw = (arr.shape.len() == 3).then(|| (arr.shape[1], arr.shape[2]));
                let _ = npy::flow_from_array(arr.clone(), path, hw);
                let _ = npy::flow_from_array(arr, path, None);
            }
        }
        3 => {
            if let Ok(f) = flo::parse_flo(rest, path) {
                assert_eq!(f.data.len(), 2 * f.width * f.height);
            }
        }
        4 => {
            let p = scratch_file("depth.png", rest);
            if let Ok(d) = carla::read_depth(&p, None) {
                assert_eq!(d.data.len(), d.width * d.height);
            }
        }
        _ => {
            let p = scratch_file("segmentation.png", rest);
            let _ = carla::read_class_ids(&p, Some((3, 4)));
            let _ = carla::read_class_ids(&p, None);
        }
    }
});
