//! Corrupted CARLA: blur (Gaussian or motion), illumination changes (brightness, contrast,
//! gamma, colour cast) and additive Gaussian noise, each drawn from a strength range.
//!
//! The parameters of a clip come from a seed and the clip's identity (town, sequence, first
//! frame), so the same clip always gets the same corruption, on the fly in the trainer
//! ([`corrupt_clip`]) or written to disk as a dataset of its own ([`write_corrupted_dataset`]).
//! One set of parameters covers all frames of a clip (the same camera in the same weather);
//! the noise differs per frame but is seeded too. Only RGB changes; labels, depth, flow and
//! poses stay exact.

use std::path::{Path, PathBuf};

use image::RgbImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::carla::{self, Clip, SequenceKey};
use crate::DataError;

/// Strength ranges of the corruptions. Blur sizes are in pixels at a 512-pixel-wide image
/// and scale with the actual width.
#[derive(Debug, Clone, PartialEq)]
pub struct CorruptionConfig {
    /// Standard deviation of the additive noise, in [0,1] intensity units.
    pub noise_sigma: (f32, f32),
    /// Added to every channel.
    pub brightness: (f32, f32),
    /// Scales the distance from mid-grey.
    pub contrast: (f32, f32),
    /// Exponent applied to intensities.
    pub gamma: (f32, f32),
    /// Largest per-channel gain deviation of the colour cast (gain in 1 +- this).
    pub color_cast: f32,
    /// Sigma of the Gaussian blur.
    pub gaussian_blur_sigma: (f32, f32),
    /// Length of the motion blur streak.
    pub motion_blur_length: (f32, f32),
    /// Probabilities that a clip gets noise, an illumination change, and blur.
    pub p_noise: f64,
    pub p_illumination: f64,
    pub p_blur: f64,
    /// Probability that a blurred clip gets motion blur rather than Gaussian blur.
    pub p_motion_blur: f64,
}

impl Default for CorruptionConfig {
    fn default() -> Self {
        CorruptionConfig {
            noise_sigma: (0.01, 0.08),
            brightness: (-0.2, 0.2),
            contrast: (0.6, 1.4),
            gamma: (0.6, 1.7),
            color_cast: 0.15,
            gaussian_blur_sigma: (0.5, 2.5),
            motion_blur_length: (3.0, 15.0),
            p_noise: 1.0,
            p_illumination: 1.0,
            p_blur: 1.0,
            p_motion_blur: 0.5,
        }
    }
}

/// Blur of one clip.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Blur {
    None,
    /// Sigma in pixels at 512 wide.
    Gaussian {
        sigma: f32,
    },
    /// Streak length in pixels at 512 wide and its direction in radians.
    Motion {
        length: f32,
        angle: f32,
    },
}

/// The corruption drawn for one clip.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CorruptionParams {
    pub noise_sigma: f32,
    pub brightness: f32,
    pub contrast: f32,
    pub gamma: f32,
    pub gain: [f32; 3],
    pub blur: Blur,
    /// Seeds the per-frame noise.
    pub noise_seed: u64,
}

impl CorruptionParams {
    /// No change at all.
    pub fn identity() -> Self {
        CorruptionParams {
            noise_sigma: 0.0,
            brightness: 0.0,
            contrast: 1.0,
            gamma: 1.0,
            gain: [1.0; 3],
            blur: Blur::None,
            noise_seed: 0,
        }
    }
}

fn clip_seed(seed: u64, key: SequenceKey, start: usize) -> u64 {
    let mut h = seed ^ 0xC0AA_0000_0000_0001;
    for v in [key.town as u64, key.index as u64, start as u64] {
        h = (h ^ v).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        h ^= h >> 31;
    }
    h
}

fn range(rng: &mut ChaCha8Rng, r: (f32, f32)) -> f32 {
    if r.1 > r.0 {
        rng.random_range(r.0..r.1)
    } else {
        r.0
    }
}

impl CorruptionConfig {
    /// The parameters of the clip starting at frame `start` of sequence `key`.
    pub fn sample(&self, seed: u64, key: SequenceKey, start: usize) -> CorruptionParams {
        let mut rng = ChaCha8Rng::seed_from_u64(clip_seed(seed, key, start));
        let mut p = CorruptionParams::identity();
        // Draw every value whether used or not, so one switch does not shift the others.
        let noise = range(&mut rng, self.noise_sigma);
        let brightness = range(&mut rng, self.brightness);
        let contrast = range(&mut rng, self.contrast);
        let gamma = range(&mut rng, self.gamma);
        let gain = [0; 3].map(|_| 1.0 + range(&mut rng, (-self.color_cast, self.color_cast)));
        let sigma = range(&mut rng, self.gaussian_blur_sigma);
        let length = range(&mut rng, self.motion_blur_length);
        let angle = rng.random_range(0.0..std::f32::consts::PI);
        let (use_noise, use_light, use_blur, motion) = (
            rng.random_bool(self.p_noise),
            rng.random_bool(self.p_illumination),
            rng.random_bool(self.p_blur),
            rng.random_bool(self.p_motion_blur),
        );
        p.noise_seed = rng.random();
        if use_noise {
            p.noise_sigma = noise;
        }
        if use_light {
            p.brightness = brightness;
            p.contrast = contrast;
            p.gamma = gamma;
            p.gain = gain;
        }
        if use_blur {
            p.blur = if motion {
                Blur::Motion { length, angle }
            } else {
                Blur::Gaussian { sigma }
            };
        }
        p
    }
}

fn gaussian_kernel(sigma: f32) -> Vec<f32> {
    let r = (3.0 * sigma).ceil().max(1.0) as i32;
    let k: Vec<f32> = (-r..=r)
        .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f32 = k.iter().sum();
    k.into_iter().map(|v| v / s).collect()
}

fn blur_gaussian(plane: &mut [f32], w: usize, h: usize, sigma: f32) {
    let k = gaussian_kernel(sigma);
    let r = (k.len() / 2) as i64;
    let mut tmp = vec![0f32; w * h];
    for y in 0..h {
        let row = &plane[y * w..(y + 1) * w];
        for x in 0..w {
            let mut acc = 0.0;
            for (j, kv) in k.iter().enumerate() {
                let xx = (x as i64 + j as i64 - r).clamp(0, w as i64 - 1) as usize;
                acc += kv * row[xx];
            }
            tmp[y * w + x] = acc;
        }
    }
    for y in 0..h {
        for x in 0..w {
            let mut acc = 0.0;
            for (j, kv) in k.iter().enumerate() {
                let yy = (y as i64 + j as i64 - r).clamp(0, h as i64 - 1) as usize;
                acc += kv * tmp[yy * w + x];
            }
            plane[y * w + x] = acc;
        }
    }
}

fn blur_motion(plane: &mut [f32], w: usize, h: usize, length: f32, angle: f32) {
    let taps = length.ceil().max(1.0) as usize + 1;
    let (dx, dy) = (angle.cos(), angle.sin());
    let src = plane.to_vec();
    plane.iter_mut().for_each(|v| *v = 0.0);
    let weight = 1.0 / taps as f32;
    let clamp = |v: i64, n: usize| v.clamp(0, n as i64 - 1) as usize;
    for k in 0..taps {
        // Every pixel of one tap shifts by the same offset: one set of bilinear weights.
        let t = if taps == 1 {
            0.0
        } else {
            k as f32 / (taps - 1) as f32 - 0.5
        };
        let (ox, oy) = (t * length * dx, t * length * dy);
        let (ix, iy) = (ox.floor() as i64, oy.floor() as i64);
        let (fx, fy) = (ox - ix as f32, oy - iy as f32);
        let wts = [
            (1.0 - fx) * (1.0 - fy),
            fx * (1.0 - fy),
            (1.0 - fx) * fy,
            fx * fy,
        ]
        .map(|v| v * weight);
        let cols: Vec<(usize, usize)> = (0..w as i64)
            .map(|x| (clamp(x + ix, w), clamp(x + ix + 1, w)))
            .collect();
        for y in 0..h {
            let r0 = &src[clamp(y as i64 + iy, h) * w..][..w];
            let r1 = &src[clamp(y as i64 + iy + 1, h) * w..][..w];
            let out = &mut plane[y * w..(y + 1) * w];
            for (o, &(x0, x1)) in out.iter_mut().zip(&cols) {
                *o += wts[0] * r0[x0] + wts[1] * r0[x1] + wts[2] * r1[x0] + wts[3] * r1[x1];
            }
        }
    }
}

/// Two independent standard normal samples (Box-Muller; deterministic for the state).
fn normal_pair(rng: &mut ChaCha8Rng) -> (f32, f32) {
    let u1: f32 = rng.random_range(f32::EPSILON..1.0);
    let u2: f32 = rng.random();
    let r = (-2.0 * u1.ln()).sqrt();
    let (s, c) = (std::f32::consts::TAU * u2).sin_cos();
    (r * c, r * s)
}

/// Corrupts one frame in place: planar `[3,H,W]` RGB in [0,1]. `frame` seeds its noise.
pub fn apply_frame(p: &CorruptionParams, rgb: &mut [f32], w: usize, h: usize, frame: usize) {
    let n = w * h;
    debug_assert_eq!(rgb.len(), 3 * n);
    let scale = w as f32 / 512.0;
    for c in 0..3 {
        let plane = &mut rgb[c * n..(c + 1) * n];
        match p.blur {
            Blur::None => {}
            Blur::Gaussian { sigma } => blur_gaussian(plane, w, h, (sigma * scale).max(0.05)),
            Blur::Motion { length, angle } => blur_motion(plane, w, h, length * scale, angle),
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(
        p.noise_seed ^ (frame as u64).wrapping_mul(0x2545_F491_4F6C_DD1D),
    );
    let gamma_is_one = p.gamma == 1.0;
    let mut spare: Option<f32> = None;
    for c in 0..3 {
        for v in &mut rgb[c * n..(c + 1) * n] {
            let mut x =
                (((*v - 0.5) * p.contrast + 0.5 + p.brightness) * p.gain[c]).clamp(0.0, 1.0);
            if !gamma_is_one {
                x = x.powf(p.gamma);
            }
            if p.noise_sigma > 0.0 {
                let z = match spare.take() {
                    Some(z) => z,
                    None => {
                        let (a, b) = normal_pair(&mut rng);
                        spare = Some(b);
                        a
                    }
                };
                x += p.noise_sigma * z;
            }
            *v = x.clamp(0.0, 1.0);
        }
    }
}

/// Corrupts all frames of a `[T,3,H,W]` image array.
pub fn apply_frames(p: &CorruptionParams, images: &mut [f32], frames: usize, w: usize, h: usize) {
    let per = 3 * w * h;
    for t in 0..frames {
        apply_frame(p, &mut images[t * per..(t + 1) * per], w, h, t);
    }
}

/// Corrupts a clip's images in place with the parameters its identity and `seed` give;
/// returns them.
pub fn corrupt_clip(clip: &mut Clip, cfg: &CorruptionConfig, seed: u64) -> CorruptionParams {
    let p = cfg.sample(seed, clip.key, clip.start);
    apply_frames(&p, &mut clip.images, clip.frames, clip.width, clip.height);
    p
}

/// Corrupts an 8-bit RGB image (frame `frame` of its clip).
pub fn corrupt_rgb_image(p: &CorruptionParams, img: &RgbImage, frame: usize) -> RgbImage {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let n = w * h;
    let mut planar = vec![0f32; 3 * n];
    for (i, px) in img.pixels().enumerate() {
        for c in 0..3 {
            planar[c * n + i] = px[c] as f32 / 255.0;
        }
    }
    apply_frame(p, &mut planar, w, h, frame);
    let mut out = RgbImage::new(w as u32, h as u32);
    for (i, px) in out.pixels_mut().enumerate() {
        for c in 0..3 {
            px[c] = (planar[c * n + i] * 255.0).round() as u8;
        }
    }
    out
}

/// Writes a corrupted copy of the sequence `src_dir` (identity `key`) to `dst_dir`: images
/// corrupted with the parameters of the clip starting at frame 0, every other file copied.
pub fn write_corrupted_sequence(
    src_dir: &Path,
    dst_dir: &Path,
    key: SequenceKey,
    cfg: &CorruptionConfig,
    seed: u64,
) -> Result<CorruptionParams, DataError> {
    std::fs::create_dir_all(dst_dir).map_err(|e| DataError::io(dst_dir, e))?;
    let p = cfg.sample(seed, key, 0);
    let frames = carla::count_frames(src_dir);
    for entry in std::fs::read_dir(src_dir).map_err(|e| DataError::io(src_dir, e))? {
        let entry = entry.map_err(|e| DataError::io(src_dir, e))?;
        let name = entry.file_name();
        let is_image = (0..frames)
            .any(|t| carla::image_path(src_dir, t).file_name() == Some(name.as_os_str()));
        if !is_image && entry.path().is_file() {
            let dst = dst_dir.join(&name);
            std::fs::copy(entry.path(), &dst).map_err(|e| DataError::io(&dst, e))?;
        }
    }
    for t in 0..frames {
        let src = carla::image_path(src_dir, t);
        let img = carla::read_rgb(&src, None)?;
        let out = corrupt_rgb_image(&p, &img, t);
        let dst = carla::image_path(dst_dir, t);
        out.save(&dst).map_err(|source| DataError::Image {
            path: dst.clone(),
            source,
        })?;
    }
    Ok(p)
}

/// Writes Corrupted CARLA for `towns` of `src_root` under `dst_root` (same layout).
/// Returns the written sequence directories.
pub fn write_corrupted_dataset(
    src_root: &Path,
    dst_root: &Path,
    towns: &[u32],
    cfg: &CorruptionConfig,
    seed: u64,
) -> Result<Vec<PathBuf>, DataError> {
    use rayon::prelude::*;
    let seqs = carla::list_sequences(src_root, towns, &[])?;
    seqs.par_iter()
        .map(|s| {
            let dst = dst_root
                .join(carla::town_dir_name(s.key.town))
                .join(carla::sequence_dir_name(s.key.index));
            write_corrupted_sequence(&s.dir, &dst, s.key, cfg, seed)?;
            Ok(dst)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn test_image(w: usize, h: usize) -> Vec<f32> {
        // Stripes and a ramp: something blur visibly smooths.
        let n = w * h;
        let mut v = vec![0f32; 3 * n];
        for c in 0..3 {
            for y in 0..h {
                for x in 0..w {
                    v[c * n + y * w + x] =
                        if (x / 4 + y / 4) % 2 == 0 { 0.2 } else { 0.7 } + 0.05 * c as f32;
                }
            }
        }
        v
    }

    fn gradient_energy(v: &[f32], w: usize) -> f32 {
        v.windows(2)
            .enumerate()
            .filter(|(i, _)| (i + 1) % w != 0)
            .map(|(_, p)| (p[1] - p[0]).powi(2))
            .sum()
    }

    const KEY: SequenceKey = SequenceKey { town: 3, index: 42 };

    #[test]
    fn same_clip_same_corruption() {
        let cfg = CorruptionConfig::default();
        assert_eq!(cfg.sample(7, KEY, 0), cfg.sample(7, KEY, 0));
        assert_ne!(cfg.sample(7, KEY, 0), cfg.sample(8, KEY, 0));
        assert_ne!(cfg.sample(7, KEY, 0), cfg.sample(7, KEY, 6));
        let p = cfg.sample(7, KEY, 0);
        let (w, h) = (64, 32);
        let mut a = test_image(w, h);
        let mut b = test_image(w, h);
        apply_frames(&p, &mut a, 1, w, h);
        apply_frames(&p, &mut b, 1, w, h);
        assert!(a == b, "same parameters, same output");
        assert!(a.iter().all(|v| (0.0..=1.0).contains(v)));
        assert!(a != test_image(w, h));
    }

    #[test]
    fn each_corruption_does_what_it_says() {
        let (w, h) = (64, 32);
        let clean = test_image(w, h);
        let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
        let run = |p: CorruptionParams| {
            let mut v = clean.clone();
            apply_frame(&p, &mut v, w, h, 0);
            v
        };
        let id = CorruptionParams::identity();
        let same = run(id)
            .iter()
            .zip(&clean)
            .all(|(a, b)| (a - b).abs() < 1e-6);
        assert!(same, "identity parameters change nothing");
        let brighter = run(CorruptionParams {
            brightness: 0.1,
            ..id
        });
        assert!((mean(&brighter) - mean(&clean) - 0.1).abs() < 1e-3);
        let noisy = run(CorruptionParams {
            noise_sigma: 0.05,
            noise_seed: 1,
            ..id
        });
        let diff: Vec<f32> = noisy.iter().zip(&clean).map(|(a, b)| a - b).collect();
        let sd = (diff.iter().map(|d| d * d).sum::<f32>() / diff.len() as f32).sqrt();
        assert!((sd - 0.05).abs() < 0.005, "noise sd {sd}");
        let low_contrast = run(CorruptionParams {
            contrast: 0.5,
            ..id
        });
        assert!(gradient_energy(&low_contrast, w) < 0.3 * gradient_energy(&clean, w));
        for blur in [
            Blur::Gaussian { sigma: 16.0 },
            Blur::Motion {
                length: 8.0 * 8.0,
                angle: 0.0,
            },
        ] {
            let b = run(CorruptionParams { blur, ..id });
            assert!(
                gradient_energy(&b, w) < 0.5 * gradient_energy(&clean, w),
                "{blur:?}"
            );
            assert!(
                (mean(&b) - mean(&clean)).abs() < 0.02,
                "{blur:?} keeps the mean"
            );
        }
        let darker_mid = run(CorruptionParams { gamma: 2.0, ..id });
        assert!(mean(&darker_mid) < mean(&clean));
        let red = run(CorruptionParams {
            gain: [1.2, 1.0, 1.0],
            ..id
        });
        let n = w * h;
        assert!(mean(&red[..n]) > mean(&clean[..n]) && mean(&red[n..]) == mean(&clean[n..]));
    }
}
