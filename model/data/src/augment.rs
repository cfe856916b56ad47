//! Photometric augmentation at training time: colour jitter (brightness, contrast, gamma,
//! a colour cast, saturation and hue), blur (Gaussian or motion), sensor noise and JPEG
//! compression, drawn per clip and per epoch, so each pass over the data sees each clip in
//! another look. Milder and more frequent than Corrupted CARLA ([`crate::corrupt`], whose
//! image operations it reuses for everything but saturation, hue and JPEG); it is meant to
//! be applied besides it. Only RGB changes; labels, depth, flow and poses stay exact.

use std::io::Cursor;
use std::sync::Arc;

use image::{ImageFormat, RgbImage};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::carla::Clip;
use crate::corrupt::{apply_frames, CorruptionConfig, CorruptionParams};
use crate::loader::ClipTransform;

/// Strength ranges and probabilities of the augmentation.
#[derive(Debug, Clone, PartialEq)]
pub struct AugmentConfig {
    /// Brightness, contrast, gamma, colour cast, blur and noise, drawn as Corrupted CARLA
    /// draws them.
    pub base: CorruptionConfig,
    /// Saturation factor range (1 keeps it).
    pub saturation: (f32, f32),
    /// Largest hue rotation, degrees.
    pub hue_deg: f32,
    /// Probability that a clip gets the saturation and hue jitter.
    pub p_color: f64,
    /// JPEG quality range and the probability that a clip is compressed.
    pub jpeg_quality: (u8, u8),
    pub p_jpeg: f64,
}

impl Default for AugmentConfig {
    fn default() -> Self {
        AugmentConfig {
            base: CorruptionConfig {
                noise_sigma: (0.003, 0.03),
                brightness: (-0.12, 0.12),
                contrast: (0.75, 1.3),
                gamma: (0.8, 1.25),
                color_cast: 0.08,
                gaussian_blur_sigma: (0.3, 1.3),
                motion_blur_length: (2.0, 6.0),
                p_noise: 0.35,
                p_illumination: 0.8,
                p_blur: 0.25,
                p_motion_blur: 0.3,
            },
            saturation: (0.5, 1.5),
            hue_deg: 25.0,
            p_color: 0.6,
            jpeg_quality: (30, 90),
            p_jpeg: 0.3,
        }
    }
}

/// The augmentation drawn for one clip in one epoch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AugmentParams {
    pub base: CorruptionParams,
    pub saturation: f32,
    pub hue_deg: f32,
    pub jpeg_quality: Option<u8>,
}

fn epoch_seed(seed: u64, epoch: u64) -> u64 {
    (seed ^ 0xA065_0000_0000_0000).wrapping_add(epoch.wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

impl AugmentConfig {
    /// The parameters of `clip` in `epoch` (the same for the same seed, epoch and clip).
    pub fn sample(&self, seed: u64, epoch: u64, clip: &Clip) -> AugmentParams {
        let s = epoch_seed(seed, epoch);
        let base = self.base.sample(s, clip.key, clip.start);
        let mut rng = ChaCha8Rng::seed_from_u64(base.noise_seed ^ 0x5a7u64);
        let sat = rng.random_range(self.saturation.0..=self.saturation.1);
        let hue = rng.random_range(-self.hue_deg..=self.hue_deg);
        let q = rng.random_range(self.jpeg_quality.0..=self.jpeg_quality.1);
        let (color, jpeg) = (rng.random_bool(self.p_color), rng.random_bool(self.p_jpeg));
        AugmentParams {
            base,
            saturation: if color { sat } else { 1.0 },
            hue_deg: if color { hue } else { 0.0 },
            jpeg_quality: jpeg.then_some(q),
        }
    }
}

/// Augments a clip's images in place; returns what was drawn.
pub fn augment_clip(clip: &mut Clip, cfg: &AugmentConfig, seed: u64, epoch: u64) -> AugmentParams {
    let p = cfg.sample(seed, epoch, clip);
    let (w, h) = (clip.width, clip.height);
    apply_frames(&p.base, &mut clip.images, clip.frames, w, h);
    let per = 3 * w * h;
    for t in 0..clip.frames {
        let frame = &mut clip.images[t * per..(t + 1) * per];
        if p.saturation != 1.0 || p.hue_deg != 0.0 {
            saturation_hue(frame, w * h, p.saturation, p.hue_deg);
        }
        if let Some(q) = p.jpeg_quality {
            jpeg_round_trip(frame, w, h, q);
        }
    }
    p
}

/// Scales the chroma of planar `[3, n]` RGB by `saturation` and turns it by `hue_deg`
/// (in YIQ, where luma stays put).
fn saturation_hue(frame: &mut [f32], n: usize, saturation: f32, hue_deg: f32) {
    let (s, c) = hue_deg.to_radians().sin_cos();
    for i in 0..n {
        let (r, g, b) = (frame[i], frame[n + i], frame[2 * n + i]);
        let y = 0.299 * r + 0.587 * g + 0.114 * b;
        let ci = 0.596 * r - 0.274 * g - 0.322 * b;
        let cq = 0.211 * r - 0.523 * g + 0.312 * b;
        let (i2, q2) = (
            saturation * (c * ci - s * cq),
            saturation * (s * ci + c * cq),
        );
        frame[i] = (y + 0.956 * i2 + 0.621 * q2).clamp(0.0, 1.0);
        frame[n + i] = (y - 0.272 * i2 - 0.647 * q2).clamp(0.0, 1.0);
        frame[2 * n + i] = (y - 1.106 * i2 + 1.703 * q2).clamp(0.0, 1.0);
    }
}

/// Encodes planar `[3, h, w]` RGB as JPEG at `quality` and decodes it back in place.
fn jpeg_round_trip(frame: &mut [f32], w: usize, h: usize, quality: u8) {
    let n = w * h;
    let img = RgbImage::from_fn(w as u32, h as u32, |x, y| {
        let i = y as usize * w + x as usize;
        image::Rgb([0, 1, 2].map(|c| (frame[c * n + i].clamp(0.0, 1.0) * 255.0).round() as u8))
    });
    let mut bytes = Vec::new();
    // Encoding an RGB buffer into memory and decoding what the same encoder wrote cannot
    // fail on valid sizes; a failure would be a bug in the image crate.
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality)
        .encode_image(&img)
        .expect("JPEG encoding into memory");
    let back = image::load(Cursor::new(bytes), ImageFormat::Jpeg)
        .expect("decoding the JPEG just written")
        .into_rgb8();
    for (i, px) in back.pixels().enumerate() {
        for c in 0..3 {
            frame[c * n + i] = px[c] as f32 / 255.0;
        }
    }
}

/// The loader transform of one training epoch: `base` (e.g. the corruption) first, then
/// the augmentation drawn for `(seed, epoch)`.
pub fn augment_transform(
    base: Option<ClipTransform>,
    cfg: AugmentConfig,
    seed: u64,
    epoch: u64,
) -> ClipTransform {
    Arc::new(move |clip: &mut Clip, index: usize| {
        if let Some(b) = &base {
            b(clip, index);
        }
        augment_clip(clip, &cfg, seed, epoch);
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::carla::{Intrinsics, SequenceKey};

    fn clip(w: usize, h: usize) -> Clip {
        let n = w * h;
        let mut images = vec![0f32; 2 * 3 * n];
        for (i, v) in images.iter_mut().enumerate() {
            *v = 0.2 + 0.6 * (((i % w) / 3 + (i / w) / 3) % 2) as f32 + 0.05 * ((i / n) % 3) as f32;
        }
        Clip {
            key: SequenceKey { town: 1, index: 2 },
            start: 0,
            frames: 2,
            height: h,
            width: w,
            images,
            flows: vec![0.5; 2 * 2 * n],
            class_ids: vec![6; 2 * n],
            depth_m: vec![10.0; 2 * n],
            extrinsics: vec![nalgebra::Matrix4::identity(); 2],
            poses: vec![nalgebra::Isometry3::identity(); 2],
            relative_motion: vec![nalgebra::Isometry3::identity(); 2],
            intrinsics: Intrinsics::from_hfov(w, h, 90.0),
        }
    }

    #[test]
    fn epochs_differ_and_repeat() {
        let cfg = AugmentConfig::default();
        let c = clip(32, 16);
        let draws: Vec<_> = (0..6).map(|e| cfg.sample(3, e, &c)).collect();
        assert_eq!(draws[0], cfg.sample(3, 0, &c));
        assert!(draws.windows(2).all(|p| p[0] != p[1]), "{draws:?}");
        // Over many epochs every kind of augmentation comes up.
        let many: Vec<_> = (0..200).map(|e| cfg.sample(3, e, &c)).collect();
        assert!(many.iter().any(|p| p.jpeg_quality.is_some()));
        assert!(many.iter().any(|p| p.saturation != 1.0));
        assert!(many.iter().any(|p| p.base.noise_sigma > 0.0));
    }

    #[test]
    fn only_images_change_and_stay_in_range() {
        let cfg = AugmentConfig {
            p_color: 1.0,
            p_jpeg: 1.0,
            ..AugmentConfig::default()
        };
        let mut c = clip(64, 32);
        let before = c.clone();
        augment_clip(&mut c, &cfg, 1, 0);
        assert_ne!(c.images, before.images);
        assert!(c.images.iter().all(|v| (0.0..=1.0).contains(v)));
        assert_eq!(c.flows, before.flows);
        assert_eq!(c.class_ids, before.class_ids);
        assert_eq!(c.depth_m, before.depth_m);
        // Colour jitter and JPEG change a look, not the picture: still close to the input.
        let mean_diff: f32 = c
            .images
            .iter()
            .zip(&before.images)
            .map(|(a, b)| (a - b).abs())
            .sum::<f32>()
            / c.images.len() as f32;
        assert!(mean_diff < 0.25, "{mean_diff}");
    }

    #[test]
    fn saturation_zero_is_grey_and_hue_keeps_luma() {
        let mut f = vec![0.8, 0.2, 0.3, 0.1, 0.6, 0.4];
        saturation_hue(&mut f, 2, 0.0, 0.0);
        assert!(
            (f[0] - f[2]).abs() < 1e-3 && (f[0] - f[4]).abs() < 1e-3,
            "{f:?}"
        );
        let mut g = vec![0.5, 0.4, 0.3];
        let y0 = 0.299 * g[0] + 0.587 * g[1] + 0.114 * g[2];
        saturation_hue(&mut g, 1, 1.0, 10.0);
        let y1 = 0.299 * g[0] + 0.587 * g[1] + 0.114 * g[2];
        assert!((y0 - y1).abs() < 2e-3, "{y0} {y1}");
        assert_ne!(g, vec![0.5, 0.4, 0.3]);
    }
}
