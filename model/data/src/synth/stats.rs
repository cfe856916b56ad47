//! Motion statistics of generated or recorded sequences: how much the camera turns.

use nalgebra::Isometry3;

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
