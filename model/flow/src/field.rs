//! A dense flow field and the errors of the flow's inputs.

/// What is wrong with the inputs of `DisFlow::compute`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FlowError {
    #[error("{what}: {found} values for a {width}x{height} image, expected {expected}")]
    DataLength {
        what: &'static str,
        width: usize,
        height: usize,
        expected: usize,
        found: usize,
    },
    #[error("{what}: empty image ({width}x{height})")]
    Empty {
        what: &'static str,
        width: usize,
        height: usize,
    },
    #[error(
        "frames of different size: previous {prev_width}x{prev_height}, current \
         {cur_width}x{cur_height}"
    )]
    SizeMismatch {
        prev_width: usize,
        prev_height: usize,
        cur_width: usize,
        cur_height: usize,
    },
    #[error("initial flow is {found_width}x{found_height}, the frames are {width}x{height}")]
    InitSize {
        width: usize,
        height: usize,
        found_width: usize,
        found_height: usize,
    },
}

/// A dense flow field, planar `[2,H,W]`: all u (rightward) then all v (downward), in
/// pixels, on the current frame's grid, `p - (where p was in the previous frame)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Flow {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

impl Flow {
    pub fn zeros(width: usize, height: usize) -> Flow {
        Flow {
            width,
            height,
            data: vec![0.0; 2 * width * height],
        }
    }

    /// Wraps planar `[2,H,W]` values, checking their count.
    pub fn from_planar(width: usize, height: usize, data: Vec<f32>) -> Result<Flow, FlowError> {
        if data.len() != 2 * width * height {
            return Err(FlowError::DataLength {
                what: "flow",
                width,
                height,
                expected: 2 * width * height,
                found: data.len(),
            });
        }
        Ok(Flow {
            width,
            height,
            data,
        })
    }

    /// (u, v) at column `x`, row `y`.
    pub fn at(&self, x: usize, y: usize) -> (f32, f32) {
        let i = y * self.width + x;
        (self.data[i], self.data[self.width * self.height + i])
    }

    /// The u plane and the v plane.
    pub fn planes(&self) -> (&[f32], &[f32]) {
        self.data.split_at(self.width * self.height)
    }

    /// Interleaved (u, v) pairs, as a 32FC2 image stores them.
    pub fn interleaved(&self) -> Vec<f32> {
        let (u, v) = self.planes();
        u.iter().zip(v).flat_map(|(&a, &b)| [a, b]).collect()
    }
}
