//! Statistics of generated or recorded sequences: how much the camera turns
//! ([`RotationStats`]) and how the pixels share out among the classes ([`ClassShares`],
//! beside CARLA's shares).

use std::path::Path;

use nalgebra::Isometry3;

use crate::carla;
use crate::palette::{class_name, ids, NUM_CLASSES};
use crate::DataError;

/// How much a set of sequences turns: what a pose network can learn rotation from.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RotationStats {
    pub sequences: usize,
    /// Frame-to-frame steps counted.
    pub steps: usize,
    /// Mean rotation per step, degrees.
    pub mean_deg: f64,
    /// 90th percentile of the rotation per step, degrees.
    pub p90_deg: f64,
    /// Root mean square of the rotation per step, degrees: the rotational RPE of predicting
    /// no motion.
    pub rms_deg: f64,
    /// Share of sequences whose heading turns by more than 10 degrees from first to last frame.
    pub turning_share: f64,
    /// Mean speed, m/s (translation per step times `fps`).
    pub mean_speed: f64,
}

impl RotationStats {
    /// Statistics of camera trajectories (one `Vec` of poses per sequence, frame 0 first).
    pub fn of_trajectories(trajectories: &[Vec<Isometry3<f64>>], fps: f64) -> RotationStats {
        let mut steps = Vec::new();
        let mut metres = 0.0;
        let mut turning = 0;
        for poses in trajectories {
            for w in poses.windows(2) {
                let m = w[0].inverse() * w[1];
                steps.push(m.rotation.angle().to_degrees());
                metres += m.translation.vector.norm();
            }
            if let (Some(a), Some(b)) = (poses.first(), poses.last()) {
                if (a.inverse() * b).rotation.angle().to_degrees() > 10.0 {
                    turning += 1;
                }
            }
        }
        let n = steps.len().max(1) as f64;
        let mut sorted = steps.clone();
        sorted.sort_by(f64::total_cmp);
        RotationStats {
            sequences: trajectories.len(),
            steps: steps.len(),
            mean_deg: steps.iter().sum::<f64>() / n,
            p90_deg: sorted.get(sorted.len() * 9 / 10).copied().unwrap_or(0.0),
            rms_deg: (steps.iter().map(|a| a * a).sum::<f64>() / n).sqrt(),
            turning_share: turning as f64 / trajectories.len().max(1) as f64,
            mean_speed: metres / n * fps,
        }
    }
}

/// Pixel shares of the classes in CARLA frames (the hidden set of issue 22: CARLA's own
/// labels, three versions, at least two towns), by class id; classes not listed are the
/// remainder.
pub const CARLA_SHARES: [(u8, f64); 11] = [
    (ids::BUILDING, 0.31),
    (ids::ROAD, 0.29),
    (ids::VEGETATION, 0.14),
    (ids::SKY, 0.08),
    (ids::SIDEWALK, 0.05),
    (ids::OTHER, 0.03),
    (ids::ROAD_LINE, 0.03),
    (ids::POLE, 0.014),
    (ids::FENCE, 0.01),
    (ids::WALL, 0.01),
    (ids::STATIC, 0.01),
];

/// Pixel counts per class over a set of frames.
#[derive(Debug, Clone, PartialEq)]
pub struct ClassShares {
    pub counts: [u64; NUM_CLASSES],
}

impl Default for ClassShares {
    fn default() -> Self {
        ClassShares {
            counts: [0; NUM_CLASSES],
        }
    }
}

impl ClassShares {
    /// Adds a frame's class ids (ids past the last class are ignored).
    pub fn add(&mut self, class_ids: &[u8]) {
        for &c in class_ids {
            if let Some(n) = self.counts.get_mut(c as usize) {
                *n += 1;
            }
        }
    }

    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }

    /// Share of `class` among all counted pixels (0 when none were counted).
    pub fn share(&self, class: u8) -> f64 {
        self.counts.get(class as usize).copied().unwrap_or(0) as f64 / self.total().max(1) as f64
    }

    /// The shares of the segmentation images of the sequences of `towns` under `root`.
    pub fn of_dataset(root: &Path, towns: &[u32]) -> Result<ClassShares, DataError> {
        let mut shares = ClassShares::default();
        for info in carla::list_sequences(root, towns, &[])? {
            for t in 0..info.num_frames {
                let labels = carla::read_class_ids(&carla::segmentation_path(&info.dir, t), None)?;
                shares.add(labels.as_raw());
            }
        }
        Ok(shares)
    }

    /// A Markdown table: each class's share here and in CARLA frames ([`CARLA_SHARES`]),
    /// the classes CARLA's list names first, then the others present here.
    pub fn table(&self) -> String {
        let mut out = String::from("| class | here | CARLA |\n| --- | --- | --- |\n");
        for (c, carla) in CARLA_SHARES {
            let name = class_name(c).unwrap_or("?");
            out += &format!(
                "| {name} | {:.1} % | {:.1} % |\n",
                100.0 * self.share(c),
                100.0 * carla
            );
        }
        for c in 0..NUM_CLASSES as u8 {
            if CARLA_SHARES.iter().all(|(k, _)| *k != c) && self.counts[c as usize] > 0 {
                let name = class_name(c).unwrap_or("?");
                out += &format!("| {name} | {:.1} % | |\n", 100.0 * self.share(c));
            }
        }
        out
    }
}
