//! Running the network over a dataset's clips: the Corrupted CARLA transform, the flow
//! validity masks of generated sequences and the batched inference loop that fills a
//! [`MetricsAccumulator`].

use std::sync::Arc;

use burn::prelude::*;

use super::accumulator::MetricsAccumulator;
use crate::batch::{make_batch, predictions};
use crate::error::Result;
use scenefilter_data::carla::read_flow_valid;
use scenefilter_data::carla::{Clip, ClipDataset};
use scenefilter_data::corrupt::{corrupt_clip, CorruptionConfig};
use scenefilter_data::loader::{ClipLoader, ClipTransform, LoaderConfig};
use scenefilter_data::resize;
use scenefilter_net::loss::LossConfig;
use scenefilter_net::SceneFilter;

/// The loader transform of Corrupted CARLA (`None` for Base CARLA).
pub fn corruption_transform(corrupted: bool, seed: u64) -> Option<ClipTransform> {
    corrupted.then(|| {
        let cfg = CorruptionConfig::default();
        Arc::new(move |clip: &mut Clip, _index: usize| {
            corrupt_clip(clip, &cfg, seed);
        }) as ClipTransform
    })
}

/// The flow validity masks of a clip's frames at the clip's size, where the dataset has them
/// (generated sequences do; the real dataset does not).
pub fn flow_valid_masks(dataset: &ClipDataset, index: usize) -> Result<Option<Vec<Vec<bool>>>> {
    let Some(r) = dataset.clips.get(index) else {
        return Ok(None);
    };
    let dir = &dataset.sequences[r.sequence].dir;
    let (h, w) = (dataset.config.height, dataset.config.width);
    let mut masks = Vec::with_capacity(dataset.config.frames);
    for f in r.start..r.start + dataset.config.frames {
        let Some(img) = read_flow_valid(dir, f)? else {
            return Ok(None);
        };
        let (sw, sh) = (img.width() as usize, img.height() as usize);
        let small = resize::nearest(img.as_raw(), sw, sh, w, h);
        masks.push(small.into_iter().map(|v| v > 0).collect());
    }
    Ok(Some(masks))
}

/// Runs `model` (inference mode) over the clips `order` of `dataset` in batches, adding
/// losses and metrics to an accumulator; `on_batch` sees the clips done so far.
#[allow(clippy::too_many_arguments)]
pub fn run_model(
    model: &SceneFilter,
    dataset: Arc<ClipDataset>,
    order: Vec<usize>,
    loss: &LossConfig,
    transform: Option<ClipTransform>,
    batch_size: usize,
    workers: usize,
    with_valid_masks: bool,
    device: &Device,
    mut on_batch: impl FnMut(usize),
) -> Result<MetricsAccumulator> {
    let mut acc = MetricsAccumulator::new();
    let indices = order.clone();
    let loader = ClipLoader::new(
        dataset.clone(),
        order,
        LoaderConfig {
            workers,
            prefetch: 2,
            transform,
        },
    );
    let mut pending: Vec<(usize, Clip)> = Vec::with_capacity(batch_size);
    let mut done = 0;
    let mut positions = indices.into_iter();
    let flush = |pending: &mut Vec<(usize, Clip)>, acc: &mut MetricsAccumulator| -> Result<()> {
        if pending.is_empty() {
            return Ok(());
        }
        let clips: Vec<Clip> = pending.iter().map(|(_, c)| c.clone()).collect();
        let batch = make_batch(&clips, device)?;
        let out = model.forward_sequence(batch.frames, batch.flows)?;
        let losses = loss.compute(&out, &batch.targets)?.values();
        acc.add_losses(losses, clips.len());
        for ((index, clip), pred) in pending.iter().zip(predictions(&out)) {
            let valid = if with_valid_masks {
                flow_valid_masks(&dataset, *index)?
            } else {
                None
            };
            acc.add_clip(clip, &pred, valid.as_deref());
        }
        pending.clear();
        Ok(())
    };
    for item in loader {
        let clip = item?;
        let index = positions.next().unwrap_or(0);
        pending.push((index, clip));
        if pending.len() == batch_size {
            done += pending.len();
            flush(&mut pending, &mut acc)?;
            on_batch(done);
        }
    }
    done += pending.len();
    flush(&mut pending, &mut acc)?;
    on_batch(done);
    Ok(acc)
}
