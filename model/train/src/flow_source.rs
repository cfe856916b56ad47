//! `--flow-source`: the network sees the dataset's optical flow, or flow estimated from the
//! clip's own frames by scenefilter-flow's DIS (the preset and convention of the node's
//! `flow_source:=internal`), so that weights trained on part of the clips with estimated
//! flow work with either source, and evaluation can measure what the node gets on a
//! camera-only graph. As in the node, a clip's first frame has no previous frame and gets
//! zero flow; each later frame's estimate starts from the previous frame's.

use std::sync::Arc;

use scenefilter_data::carla::Clip;
use scenefilter_data::loader::ClipTransform;
use scenefilter_flow::{DisConfig, DisFlow, Flow, Gray};
use serde::{Deserialize, Serialize};

/// Which flow the network is given.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum FlowSource {
    /// The dataset's flow files.
    #[default]
    Dataset,
    /// Estimated from the clip's frames (DIS, the node's default preset).
    Internal,
}

/// Replaces `clip.flows` with flow estimated from `clip.images`.
pub fn estimate_clip_flow(clip: &mut Clip) {
    let (h, w) = (clip.height, clip.width);
    let n = h * w;
    let dis = DisFlow::new(DisConfig::default());
    let grays: Vec<Gray> = clip
        .images
        .chunks_exact(3 * n)
        .map(|rgb| Gray::from_planar_rgb01(rgb, w, h).expect("a [3,H,W] frame of the clip"))
        .collect();
    clip.flows[..2 * n].fill(0.0);
    let mut prev: Option<Flow> = None;
    for t in 1..grays.len() {
        let f = dis
            .compute(&grays[t - 1], &grays[t], prev.as_ref())
            .expect("the frames of a clip share one size");
        clip.flows[t * 2 * n..(t + 1) * 2 * n].copy_from_slice(&f.data);
        prev = Some(f);
    }
}

/// Whether the clip starting at `start` of sequence (town, index) is one of the `fraction`
/// given estimated flow: a hash of the clip and `seed`, the same in every epoch.
pub fn chosen(clip: &Clip, seed: u64, fraction: f64) -> bool {
    if fraction >= 1.0 {
        return true;
    }
    let mut h = seed ^ 0xF10E_0000_0000_0002;
    for v in [
        clip.key.town as u64,
        clip.key.index as u64,
        clip.start as u64,
    ] {
        h = (h ^ v).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        h ^= h >> 31;
    }
    ((h >> 11) as f64 / (1u64 << 53) as f64) < fraction
}

/// `transform` (corruptions, if any), then estimated flow for a `fraction` of the clips.
pub fn with_estimated_flow(
    transform: Option<ClipTransform>,
    fraction: f64,
    seed: u64,
) -> Option<ClipTransform> {
    if fraction <= 0.0 {
        return transform;
    }
    Some(Arc::new(move |clip: &mut Clip, index: usize| {
        if let Some(t) = &transform {
            t(clip, index);
        }
        if chosen(clip, seed, fraction) {
            estimate_clip_flow(clip);
        }
    }) as ClipTransform)
}

#[cfg(test)]
mod tests {
    use super::*;
    use scenefilter_data::carla::{read_sequence, SequenceKey};
    use scenefilter_data::synth::{generate_sequence, write_sequence, SynthConfig};

    fn clip() -> Clip {
        let dir = tempfile::tempdir().unwrap();
        let cfg = SynthConfig {
            width: 256,
            height: 128,
            frames: 3,
            ..SynthConfig::default()
        };
        let seq = generate_sequence(10, 0, 3, &cfg);
        let path = write_sequence(&seq, dir.path(), &cfg).unwrap();
        let s = read_sequence(&path, None).unwrap();
        Clip::from_sequence(
            &s,
            SequenceKey { town: 10, index: 0 },
            128,
            256,
            scenefilter_data::carla::ExtrinsicsConvention::CameraToWorld,
        )
    }

    #[test]
    fn estimated_flow_is_close_to_the_dataset_flow_and_zero_on_the_first_frame() {
        let mut c = clip();
        let n = c.height * c.width;
        let dataset = c.flows.clone();
        estimate_clip_flow(&mut c);
        assert!(c.flows[..2 * n].iter().all(|&v| v == 0.0));
        let epe = |a: &[f32], b: &[f32]| {
            (0..n)
                .map(|i| (a[i] - b[i]).hypot(a[n + i] - b[n + i]))
                .sum::<f32>()
                / n as f32
        };
        for t in 1..c.frames {
            let r = t * 2 * n..(t + 1) * 2 * n;
            let (est, zero) = (
                epe(&c.flows[r.clone()], &dataset[r.clone()]),
                epe(&vec![0.0; 2 * n], &dataset[r]),
            );
            assert!(
                est < 0.8 * zero,
                "frame {t}: EPE {est} px vs zero flow's {zero}"
            );
        }
    }

    #[test]
    fn the_fraction_picks_about_that_share_of_clips() {
        let mut c = clip();
        let picked = (0..400)
            .filter(|&s| {
                c.start = s;
                chosen(&c, 5, 0.3)
            })
            .count();
        assert!((90..=150).contains(&picked), "{picked} of 400");
        assert!(chosen(&c, 5, 1.0));
        assert!(with_estimated_flow(None, 0.0, 5).is_none());
    }
}
