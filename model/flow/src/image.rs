//! Grey images (values 0..255 as f32), displacement fields, the image pyramid, gradients
//! and bilinear sampling: the pieces every level of DIS works on.

use rayon::prelude::*;

use crate::field::{Flow, FlowError};

/// A grey image, row-major, values in 0..255.
#[derive(Debug, Clone, PartialEq)]
pub struct Gray {
    pub(crate) width: usize,
    pub(crate) height: usize,
    pub(crate) data: Vec<f32>,
}

impl Gray {
    /// Wraps row-major values, checking their count.
    pub fn new(width: usize, height: usize, data: Vec<f32>) -> Result<Gray, FlowError> {
        if data.len() != width * height {
            return Err(FlowError::DataLength {
                what: "grey image",
                width,
                height,
                expected: width * height,
                found: data.len(),
            });
        }
        Ok(Gray {
            width,
            height,
            data,
        })
    }

    /// Luma (BT.601 weights) of packed 8-bit pixels of `channels` (3 or 4) channels in
    /// R, G, B order (`bgr`: B, G, R), rows `step` bytes apart.
    pub fn from_packed8(
        bytes: &[u8],
        width: usize,
        height: usize,
        step: usize,
        channels: usize,
        bgr: bool,
    ) -> Result<Gray, FlowError> {
        let needed = if height == 0 {
            0
        } else {
            step * (height - 1) + width * channels
        };
        if step < width * channels || bytes.len() < needed {
            return Err(FlowError::DataLength {
                what: "8-bit image",
                width,
                height,
                expected: needed.max(width * channels * height),
                found: bytes.len(),
            });
        }
        let (wr, wb) = if bgr { (0.114, 0.299) } else { (0.299, 0.114) };
        let mut data = vec![0f32; width * height];
        data.par_chunks_mut(width.max(1))
            .enumerate()
            .for_each(|(y, row)| {
                let src = &bytes[y * step..y * step + width * channels];
                for (o, px) in row.iter_mut().zip(src.chunks_exact(channels)) {
                    *o = wr * px[0] as f32 + 0.587 * px[1] as f32 + wb * px[2] as f32;
                }
            });
        Ok(Gray {
            width,
            height,
            data,
        })
    }

    /// Tightly packed RGB8.
    pub fn from_rgb8(rgb: &[u8], width: usize, height: usize) -> Result<Gray, FlowError> {
        Gray::from_packed8(rgb, width, height, width * 3, 3, false)
    }

    /// Luma of planar RGB `[3,H,W]` in 0..1 (the network's input layout), scaled to 0..255.
    pub fn from_planar_rgb01(rgb: &[f32], width: usize, height: usize) -> Result<Gray, FlowError> {
        let n = width * height;
        if rgb.len() != 3 * n {
            return Err(FlowError::DataLength {
                what: "planar RGB image",
                width,
                height,
                expected: 3 * n,
                found: rgb.len(),
            });
        }
        let (r, rest) = rgb.split_at(n);
        let (g, b) = rest.split_at(n);
        let data = (0..n)
            .map(|i| 255.0 * (0.299 * r[i] + 0.587 * g[i] + 0.114 * b[i]))
            .collect();
        Ok(Gray {
            width,
            height,
            data,
        })
    }

    /// An image from a function of the pixel centre's column and row.
    pub fn from_fn(width: usize, height: usize, f: impl Fn(f32, f32) -> f32 + Sync) -> Gray {
        let mut data = vec![0f32; width * height];
        data.par_chunks_mut(width.max(1))
            .enumerate()
            .for_each(|(y, row)| {
                for (x, o) in row.iter_mut().enumerate() {
                    *o = f(x as f32, y as f32);
                }
            });
        Gray {
            width,
            height,
            data,
        }
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    pub fn data(&self) -> &[f32] {
        &self.data
    }

    #[inline]
    pub(crate) fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    /// Bilinear value at (x, y), coordinates clamped to the image.
    #[inline]
    pub(crate) fn sample(&self, x: f32, y: f32) -> f32 {
        sample_plane(&self.data, self.width, self.height, x, y)
    }

    /// Half the size, each pixel the mean of a 2x2 block (the last row or column repeated
    /// when a side is odd): pixel `x` here is centred on `2x + 0.5` there.
    pub(crate) fn half(&self) -> Gray {
        let (w, h) = (self.width.div_ceil(2), self.height.div_ceil(2));
        let mut data = vec![0f32; w * h];
        data.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
            let (y0, y1) = (2 * y, (2 * y + 1).min(self.height - 1));
            for (x, o) in row.iter_mut().enumerate() {
                let (x0, x1) = (2 * x, (2 * x + 1).min(self.width - 1));
                *o = 0.25 * (self.at(x0, y0) + self.at(x1, y0) + self.at(x0, y1) + self.at(x1, y1));
            }
        });
        Gray {
            width: w,
            height: h,
            data,
        }
    }

    /// Sobel gradients divided by 8 (a smoothed central difference per pixel), borders
    /// replicated.
    pub(crate) fn gradients(&self) -> (Vec<f32>, Vec<f32>) {
        gradients(&self.data, self.width, self.height)
    }
}

/// Sobel gradients / 8 of a row-major plane, borders replicated.
pub(crate) fn gradients(p: &[f32], w: usize, h: usize) -> (Vec<f32>, Vec<f32>) {
    let mut gx = vec![0f32; w * h];
    let mut gy = vec![0f32; w * h];
    gx.par_chunks_mut(w)
        .zip(gy.par_chunks_mut(w))
        .enumerate()
        .for_each(|(y, (rx, ry))| {
            let (ya, yb) = (y.saturating_sub(1), (y + 1).min(h - 1));
            let (ra, r, rb) = (
                &p[ya * w..ya * w + w],
                &p[y * w..y * w + w],
                &p[yb * w..yb * w + w],
            );
            for x in 0..w {
                let (xa, xb) = (x.saturating_sub(1), (x + 1).min(w - 1));
                rx[x] = ((ra[xb] - ra[xa]) + 2.0 * (r[xb] - r[xa]) + (rb[xb] - rb[xa])) * 0.125;
                ry[x] = ((rb[xa] - ra[xa]) + 2.0 * (rb[x] - ra[x]) + (rb[xb] - ra[xb])) * 0.125;
            }
        });
    (gx, gy)
}

/// Bilinear sample of a row-major plane, coordinates clamped to it.
#[inline]
pub(crate) fn sample_plane(p: &[f32], w: usize, h: usize, x: f32, y: f32) -> f32 {
    let x = x.clamp(0.0, (w - 1) as f32);
    let y = y.clamp(0.0, (h - 1) as f32);
    let (x0, y0) = (x as usize, y as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let (a, b) = (p[y0 * w + x0], p[y0 * w + x1]);
    let (c, d) = (p[y1 * w + x0], p[y1 * w + x1]);
    let top = a + fx * (b - a);
    let bottom = c + fx * (d - c);
    top + fy * (bottom - top)
}

/// Levels 0 (the image) to `coarsest`, each half the previous.
pub(crate) fn pyramid(img: &Gray, coarsest: usize) -> Vec<Gray> {
    let mut levels = vec![img.clone()];
    for _ in 0..coarsest {
        let next = levels.last().expect("level 0").half();
        levels.push(next);
    }
    levels
}

/// A displacement field in DIS's direction (for pixel p of the current frame, p + d is
/// where it is in the previous one), two row-major planes.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Field {
    pub(crate) width: usize,
    pub(crate) height: usize,
    pub(crate) u: Vec<f32>,
    pub(crate) v: Vec<f32>,
}

impl Field {
    pub(crate) fn zeros(width: usize, height: usize) -> Field {
        Field {
            width,
            height,
            u: vec![0.0; width * height],
            v: vec![0.0; width * height],
        }
    }

    pub(crate) fn from_flow_negated(f: &Flow) -> Field {
        let (u, v) = f.planes();
        Field {
            width: f.width,
            height: f.height,
            u: u.iter().map(|a| -a).collect(),
            v: v.iter().map(|a| -a).collect(),
        }
    }

    pub(crate) fn into_flow_negated(self) -> Flow {
        let mut data = self.u;
        data.extend(self.v);
        for a in &mut data {
            *a = -*a;
        }
        Flow {
            width: self.width,
            height: self.height,
            data,
        }
    }

    #[inline]
    pub(crate) fn sample(&self, x: f32, y: f32) -> (f32, f32) {
        (
            sample_plane(&self.u, self.width, self.height, x, y),
            sample_plane(&self.v, self.width, self.height, x, y),
        )
    }

    /// The field on a `w`x`h` grid covering the same image (bilinear, pixel centres
    /// aligned), its vectors scaled to the new pixel size.
    pub(crate) fn resample_to(&self, w: usize, h: usize) -> Field {
        if (w, h) == (self.width, self.height) {
            return self.clone();
        }
        let (sx, sy) = (self.width as f32 / w as f32, self.height as f32 / h as f32);
        let mut out = Field::zeros(w, h);
        out.u
            .par_chunks_mut(w)
            .zip(out.v.par_chunks_mut(w))
            .enumerate()
            .for_each(|(y, (ru, rv))| {
                let ys = (y as f32 + 0.5) * sy - 0.5;
                for x in 0..w {
                    let (a, b) = self.sample((x as f32 + 0.5) * sx - 0.5, ys);
                    ru[x] = a / sx;
                    rv[x] = b / sy;
                }
            });
        out
    }

    pub(crate) fn upsample_to(&self, w: usize, h: usize) -> Field {
        self.resample_to(w, h)
    }
}
