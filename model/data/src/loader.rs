//! Clips decoded ahead of the consumer: worker threads read and resize clips (and apply an
//! optional transform, e.g. the corruption) into bounded channels, so the trainer never
//! waits on PNG decoding while the workers keep up, and memory stays bounded at
//! `workers * prefetch` clips in flight.
//!
//! Worker `w` handles positions `w, w + W, w + 2W, ...` of the order and the consumer reads
//! the workers round-robin, so clips arrive exactly in the requested order.

use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Arc;
use std::thread::JoinHandle;

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::carla::{Clip, ClipDataset};
use crate::DataError;

/// Something applied to each clip on the worker thread after decoding; gets the clip and
/// its index in the dataset.
pub type ClipTransform = Arc<dyn Fn(&mut Clip, usize) + Send + Sync>;

/// Loader settings.
#[derive(Clone)]
pub struct LoaderConfig {
    /// Decoding threads.
    pub workers: usize,
    /// Clips each worker may hold ready.
    pub prefetch: usize,
    pub transform: Option<ClipTransform>,
}

impl Default for LoaderConfig {
    fn default() -> Self {
        LoaderConfig {
            workers: 2,
            prefetch: 2,
            transform: None,
        }
    }
}

impl std::fmt::Debug for LoaderConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LoaderConfig")
            .field("workers", &self.workers)
            .field("prefetch", &self.prefetch)
            .field("transform", &self.transform.is_some())
            .finish()
    }
}

/// An iterator over clips of a dataset in a given order, decoded on worker threads.
pub struct ClipLoader {
    receivers: Vec<Receiver<Result<Clip, DataError>>>,
    workers: Vec<JoinHandle<()>>,
    position: usize,
    len: usize,
}

impl ClipLoader {
    /// Starts the workers on `order` (indices into `dataset`).
    pub fn new(dataset: Arc<ClipDataset>, order: Vec<usize>, config: LoaderConfig) -> Self {
        let n_workers = config.workers.max(1).min(order.len().max(1));
        let order = Arc::new(order);
        let mut receivers = Vec::with_capacity(n_workers);
        let mut workers = Vec::with_capacity(n_workers);
        for w in 0..n_workers {
            let (tx, rx) = sync_channel(config.prefetch.max(1));
            let (dataset, order, transform) =
                (dataset.clone(), order.clone(), config.transform.clone());
            let handle = std::thread::Builder::new()
                .name(format!("clip-loader-{w}"))
                .spawn(move || {
                    for &index in order.iter().skip(w).step_by(n_workers) {
                        let mut item = dataset.get(index);
                        if let (Ok(clip), Some(t)) = (&mut item, &transform) {
                            t(clip, index);
                        }
                        if tx.send(item).is_err() {
                            return; // the consumer went away
                        }
                    }
                })
                .expect("spawning a loader thread");
            receivers.push(rx);
            workers.push(handle);
        }
        ClipLoader {
            receivers,
            workers,
            position: 0,
            len: order.len(),
        }
    }

    /// All clips of the dataset in order.
    pub fn sequential(dataset: Arc<ClipDataset>, config: LoaderConfig) -> Self {
        let order = (0..dataset.len()).collect();
        Self::new(dataset, order, config)
    }
}

impl Iterator for ClipLoader {
    type Item = Result<Clip, DataError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.position >= self.len {
            return None;
        }
        let rx = &self.receivers[self.position % self.receivers.len()];
        self.position += 1;
        // A worker that died (a panic in a transform) ends the stream.
        rx.recv().ok()
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let left = self.len - self.position;
        (0, Some(left))
    }
}

impl Drop for ClipLoader {
    fn drop(&mut self) {
        // Closing the channels makes every worker's next send fail, so it stops.
        self.receivers.clear();
        for h in self.workers.drain(..) {
            let _ = h.join();
        }
    }
}

/// A permutation of `0..n` for an epoch, the same for the same (seed, epoch).
pub fn shuffled_order(n: usize, seed: u64, epoch: u64) -> Vec<usize> {
    let mut order: Vec<usize> = (0..n).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ epoch.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    order.shuffle(&mut rng);
    order
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shuffles_are_permutations_and_repeatable() {
        let a = shuffled_order(100, 3, 0);
        let mut s = a.clone();
        s.sort();
        assert_eq!(s, (0..100).collect::<Vec<_>>());
        assert_eq!(a, shuffled_order(100, 3, 0));
        assert_ne!(a, shuffled_order(100, 3, 1));
    }
}
