//! Seeded lattice noise and smooth bands: deterministic across platforms, shared by the
//! textures, the shading, the meshes and the camera effects.

/// A value in [0, 1) hashed from a lattice point and a seed.
pub(super) fn hash3(x: i64, y: i64, z: i64, seed: u32) -> f32 {
    let mut h = (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ (z as u64).wrapping_mul(0x1656_67B1_9E37_79F9)
        ^ seed as u64;
    h ^= h >> 33;
    h = h.wrapping_mul(0xFF51_AFD7_ED55_8CCD);
    h ^= h >> 33;
    (h >> 40) as f32 / (1u64 << 24) as f32
}

pub(super) fn noise2(x: f64, y: f64, seed: u32) -> f32 {
    let (xf, yf) = (x.floor(), y.floor());
    let (xi, yi) = (xf as i64, yf as i64);
    let (fx, fy) = ((x - xf) as f32, (y - yf) as f32);
    let sx = fx * fx * (3.0 - 2.0 * fx);
    let sy = fy * fy * (3.0 - 2.0 * fy);
    let a = hash3(xi, yi, 0, seed);
    let b = hash3(xi + 1, yi, 0, seed);
    let c = hash3(xi, yi + 1, 0, seed);
    let d = hash3(xi + 1, yi + 1, 0, seed);
    let top = a + (b - a) * sx;
    let bottom = c + (d - c) * sx;
    top + (bottom - top) * sy
}

pub(super) fn smooth_band(x: f64, lo: f64, hi: f64, soft: f64) -> f32 {
    let a = ((x - lo) / soft + 0.5).clamp(0.0, 1.0);
    let b = ((hi - x) / soft + 0.5).clamp(0.0, 1.0);
    (a.min(b)) as f32
}
