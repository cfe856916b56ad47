//! Colour helpers of the generator.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// A colour from 8-bit channels.
pub(super) fn rgb(r: u8, g: u8, b: u8) -> [f32; 3] {
    [r as f32 / 255.0, g as f32 / 255.0, b as f32 / 255.0]
}

/// `c` scaled and shifted by random amounts up to `amount`, kept in `[0, 1]`.
pub(super) fn jitter(rng: &mut ChaCha8Rng, c: [f32; 3], amount: f32) -> [f32; 3] {
    let k = 1.0 + rng.random_range(-amount..amount);
    c.map(|v| (v * k + rng.random_range(-amount..amount) * 0.3).clamp(0.0, 1.0))
}

/// A colour from hue (degrees), saturation and value in `[0, 1]`.
pub(super) fn hsv(hue: f32, s: f32, v: f32) -> [f32; 3] {
    let h = hue.rem_euclid(360.0) / 60.0;
    let c = v * s;
    let x = c * (1.0 - (h % 2.0 - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [r + m, g + m, b + m]
}
