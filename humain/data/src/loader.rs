//! Batches for training: a seeded shuffle, and a background thread that reads and decodes
//! each batch's samples (in parallel on rayon with the `threads` feature) while the training thread works on the previous
//! one. A `Batch` is plain buffers with documented shapes; conversion to tensors is the
//! model's business.
//!
//! Shape letters: B batch, T observed frames, P future steps, M humans, J keypoints,
//! H x W image size.

use crate::dataset::{DataError, Dataset, Sample};
use humain_schema::rng::Rng;
use std::sync::mpsc;

/// A batch of samples, each field the samples' fields stacked along a leading B axis.
#[derive(Clone, Debug, PartialEq)]
pub struct Batch {
    pub size: usize,
    /// B: sample index in the dataset.
    pub indices: Vec<usize>,
    /// B x T x 3 x H x W, ImageNet-normalised.
    pub images: Vec<f32>,
    /// B x T x 4
    pub robot_history: Vec<f32>,
    /// B x T x M x J x 3
    pub human_keypoints: Vec<f32>,
    /// B x T x M x 2
    pub human_pos: Vec<f32>,
    /// B x T x M x 2
    pub human_facing: Vec<f32>,
    /// B x T x M
    pub human_mask: Vec<u8>,
    /// B x T x M
    pub human_visible: Vec<u8>,
    /// B x M
    pub track_ids: Vec<i32>,
    /// B x M x P x 2 and B x M x P
    pub human_future: Vec<f32>,
    pub human_future_mask: Vec<u8>,
    /// B x 2
    pub goal: Vec<f32>,
    /// B: episode frame at which the robot reaches the goal.
    pub goal_frame: Vec<usize>,
    /// B x P x 2
    pub future: Vec<f32>,
    /// B x P x 2: (cos, sin) of the robot's future headings.
    pub future_heading: Vec<f32>,
    /// B x 3 x H x W: the frame at each sample's goal (the image-goal baselines' goal).
    pub goal_images: Vec<f32>,
    /// B: the last observed episode frame (`goal_frame - t0` is the temporal distance).
    pub t0: Vec<usize>,
}

impl Batch {
    pub fn stack(samples: &[Sample]) -> Batch {
        fn cat<T: Copy>(samples: &[Sample], f: impl Fn(&Sample) -> &[T]) -> Vec<T> {
            let mut out = Vec::with_capacity(samples.iter().map(|s| f(s).len()).sum());
            for s in samples {
                out.extend_from_slice(f(s));
            }
            out
        }
        Batch {
            size: samples.len(),
            indices: samples.iter().map(|s| s.index).collect(),
            images: cat(samples, |s| &s.images),
            robot_history: cat(samples, |s| &s.robot_history),
            human_keypoints: cat(samples, |s| &s.human_keypoints),
            human_pos: cat(samples, |s| &s.human_pos),
            human_facing: cat(samples, |s| &s.human_facing),
            human_mask: cat(samples, |s| &s.human_mask),
            human_visible: cat(samples, |s| &s.human_visible),
            track_ids: cat(samples, |s| &s.track_ids),
            human_future: cat(samples, |s| &s.human_future),
            human_future_mask: cat(samples, |s| &s.human_future_mask),
            goal: cat(samples, |s| &s.goal),
            goal_frame: samples.iter().map(|s| s.goal_frame).collect(),
            future: cat(samples, |s| &s.future),
            future_heading: cat(samples, |s| &s.future_heading),
            goal_images: cat(samples, |s| &s.goal_image),
            t0: samples.iter().map(|s| s.t0).collect(),
        }
    }
}

/// The order of one epoch: 0..n, shuffled by `seed` if given (Fisher-Yates, our own RNG so
/// the order is the same on every platform).
pub fn epoch_order(n: usize, seed: Option<u64>) -> Vec<usize> {
    let mut order: Vec<usize> = (0..n).collect();
    if let Some(s) = seed {
        Rng::new(s).shuffle(&mut order);
    }
    order
}

/// An iterator over the batches of one epoch, produced ahead by a background thread.
pub struct Batches {
    rx: mpsc::Receiver<Result<Batch, DataError>>,
    remaining: usize,
}

impl Iterator for Batches {
    type Item = Result<Batch, DataError>;
    fn next(&mut self) -> Option<Self::Item> {
        if self.remaining == 0 {
            return None;
        }
        self.remaining -= 1;
        match self.rx.recv() {
            Ok(b) => {
                if b.is_err() {
                    self.remaining = 0;
                }
                Some(b)
            }
            Err(_) => None,
        }
    }
    fn size_hint(&self) -> (usize, Option<usize>) {
        (self.remaining, Some(self.remaining))
    }
}

impl Dataset {
    /// The batches of one epoch (the last may be smaller), shuffled by `shuffle_seed` if
    /// given; `prefetch` batches are decoded ahead of the consumer.
    pub fn batches(&self, batch_size: usize, shuffle_seed: Option<u64>) -> Batches {
        self.batches_with_prefetch(batch_size, shuffle_seed, 2)
    }

    pub fn batches_with_prefetch(
        &self,
        batch_size: usize,
        shuffle_seed: Option<u64>,
        prefetch: usize,
    ) -> Batches {
        self.batches_in_order(epoch_order(self.len(), shuffle_seed), batch_size, prefetch)
    }

    /// The batches of the samples `order`, in that order (a subset, e.g. a validation
    /// split, or a shuffled subset for an epoch).
    pub fn batches_in_order(
        &self,
        order: Vec<usize>,
        batch_size: usize,
        prefetch: usize,
    ) -> Batches {
        self.batches_decoding(order, batch_size, prefetch, true)
    }

    /// [`Dataset::batches_in_order`] without decoding any image (`images` and
    /// `goal_images` empty): for models that read only the labels (the human forecaster).
    pub fn label_batches_in_order(
        &self,
        order: Vec<usize>,
        batch_size: usize,
        prefetch: usize,
    ) -> Batches {
        self.batches_decoding(order, batch_size, prefetch, false)
    }

    fn batches_decoding(
        &self,
        order: Vec<usize>,
        batch_size: usize,
        prefetch: usize,
        images: bool,
    ) -> Batches {
        let batch_size = batch_size.max(1);
        let n_batches = order.len().div_ceil(batch_size);
        let (tx, rx) = mpsc::sync_channel(prefetch.max(1));
        let ds = self.clone();
        std::thread::spawn(move || {
            for chunk in order.chunks(batch_size) {
                let samples: Result<Vec<Sample>, DataError> = crate::try_map(chunk, |&i| {
                    if images {
                        ds.sample(i)
                    } else {
                        ds.sample_labels(i)
                    }
                });
                let failed = samples.is_err();
                // A closed receiver (the consumer stopped early) ends the thread.
                if tx.send(samples.map(|s| Batch::stack(&s))).is_err() || failed {
                    return;
                }
            }
        });
        Batches {
            rx,
            remaining: n_batches,
        }
    }
}
