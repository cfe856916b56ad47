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
