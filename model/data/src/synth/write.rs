//! Sequences written in the dataset layout (PNG images, `.npy` flow, a real `meta.pkl`, the
//! flow validity masks); whole datasets generated in parallel.

use std::path::{Path, PathBuf};

use super::config::{SynthConfig, SynthSequence};
use super::generate::generate_sequence;
use crate::carla::{self, encode_depth_rgb};
use crate::npy;
use crate::palette::carla_tag_from_class;
use crate::pickle::{self, NdArray, Value};
use crate::DataError;

pub(super) fn png_error(path: &Path, e: image::ImageError) -> DataError {
    DataError::Image {
        path: path.to_path_buf(),
        source: e,
    }
}

pub(super) fn write_png_rgb(path: &Path, w: u32, h: u32, data: &[u8]) -> Result<(), DataError> {
    let file = std::fs::File::create(path).map_err(|e| DataError::io(path, e))?;
    let enc = image::codecs::png::PngEncoder::new_with_quality(
        std::io::BufWriter::new(file),
        image::codecs::png::CompressionType::Fast,
        image::codecs::png::FilterType::Sub,
    );
    image::ImageEncoder::write_image(enc, data, w, h, image::ExtendedColorType::Rgb8)
        .map_err(|e| png_error(path, e))
}

pub(super) fn write_png_gray(path: &Path, w: u32, h: u32, data: &[u8]) -> Result<(), DataError> {
    let file = std::fs::File::create(path).map_err(|e| DataError::io(path, e))?;
    let enc = image::codecs::png::PngEncoder::new_with_quality(
        std::io::BufWriter::new(file),
        image::codecs::png::CompressionType::Fast,
        image::codecs::png::FilterType::Sub,
    );
    image::ImageEncoder::write_image(enc, data, w, h, image::ExtendedColorType::L8)
        .map_err(|e| png_error(path, e))
}

/// Writes a sequence in the dataset layout under `root`; returns its directory.
pub fn write_sequence(
    seq: &SynthSequence,
    root: &Path,
    cfg: &SynthConfig,
) -> Result<PathBuf, DataError> {
    let dir = root
        .join(carla::town_dir_name(seq.town))
        .join(carla::sequence_dir_name(seq.index));
    std::fs::create_dir_all(&dir).map_err(|e| DataError::io(&dir, e))?;
    let (w, h) = (seq.intrinsics.width as u32, seq.intrinsics.height as u32);
    for (t, f) in seq.frames.iter().enumerate() {
        write_png_rgb(&carla::image_path(&dir, t), w, h, f.rgb.as_raw())?;
        let seg: Vec<u8> = f
            .class_ids
            .iter()
            .flat_map(|&c| [carla_tag_from_class(c), 0, 0])
            .collect();
        write_png_rgb(&carla::segmentation_path(&dir, t), w, h, &seg)?;
        let depth: Vec<u8> = f
            .depth
            .data
            .iter()
            .flat_map(|&d| encode_depth_rgb(d))
            .collect();
        write_png_rgb(&carla::depth_path(&dir, t), w, h, &depth)?;
        npy::write_flow_npy(&carla::flow_npy_path(&dir, t), &f.flow, cfg.flow_dtype)?;
        if cfg.write_flow_valid {
            let mask: Vec<u8> = f.flow_valid.iter().map(|&v| v * 255).collect();
            write_png_gray(&carla::flow_valid_path(&dir, t), w, h, &mask)?;
        }
    }
    let k = seq.intrinsics;
    let meta = Value::Dict(vec![
        (
            Value::Str("extrinsics".into()),
            Value::List(
                seq.extrinsics_carla
                    .iter()
                    .map(|m| {
                        Value::Array(NdArray::f64(
                            vec![4, 4],
                            m.transpose().iter().copied().collect(),
                        ))
                    })
                    .collect(),
            ),
        ),
        (
            Value::Str("intrinsics".into()),
            Value::Array(NdArray::f64(
                vec![3, 3],
                k.matrix().transpose().iter().copied().collect(),
            )),
        ),
        (Value::Str("fov".into()), Value::Float(seq.hfov_deg)),
        (Value::Str("fps".into()), Value::Float(cfg.fps)),
        (
            Value::Str("town".into()),
            Value::Str(seq.style.name.clone()),
        ),
        (
            Value::Str("weather".into()),
            Value::Str(seq.style.weather.into()),
        ),
        (
            Value::Str("generator".into()),
            Value::Str("scenefilter synth".into()),
        ),
    ]);
    let mp = carla::meta_path(&dir);
    std::fs::write(&mp, pickle::to_bytes(&meta)).map_err(|e| DataError::io(&mp, e))?;
    Ok(dir)
}

/// Generates and writes sequences `0..sequences` of each town, in parallel (rayon);
/// `progress` is called after each sequence. Returns the sequence directories.
pub fn generate_dataset(
    root: &Path,
    towns: &[u32],
    sequences: u32,
    seed: u64,
    cfg: &SynthConfig,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<PathBuf>, DataError> {
    use rayon::prelude::*;
    let jobs: Vec<(u32, u32)> = towns
        .iter()
        .flat_map(|&t| (0..sequences).map(move |i| (t, i)))
        .collect();
    jobs.par_iter()
        .map(|&(town, index)| {
            let seq = generate_sequence(town, index, seed, cfg);
            let dir = write_sequence(&seq, root, cfg)?;
            progress();
            Ok(dir)
        })
        .collect()
}
