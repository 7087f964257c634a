//! Work derived from a weight tensor (its bf16 tile packing), kept for the next call on the
//! same tensor: inference multiplies by the same weights on every frame, and repacking
//! them each call cost about what their products cost.
//!
//! A tensor's storage never changes once made (every op returns new storage), so the
//! storage's address names its contents while an entry keeps a clone of the tensor, which
//! stops the address from being reused. An entry is found by that storage, the view
//! (shape, strides, offset) and whatever else the kept work depends on (`extra`: a
//! convolution's geometry).
//!
//! What that costs: an entry keeps its weights' storage alive (for a model's own weights,
//! memory that is alive anyway), and an optimiser updating those weights finds them shared
//! and copies instead of updating in place. So only calls that look like inference come
//! here (see the callers: `conv/packed.rs`, `matmul.rs`), at most `capacity` entries are
//! kept, the least recently used dropped first, and an entry whose weights only it still
//! holds (replaced by an optimiser's copy, or of a dropped model) goes at the next insert.

use crate::Tensor;
use std::sync::Mutex;

struct Entry<P> {
    /// The weights the payload is for. Holding them holds their storage, so its address is
    /// not reused while the entry lives: the storage and the view name the contents.
    weights: Tensor,
    /// What else the payload depends on.
    extra: Vec<usize>,
    kept: P,
}

impl<P> Entry<P> {
    fn is_for(&self, w: &Tensor, extra: &[usize]) -> bool {
        self.weights.shares_storage(w) && self.weights.layout() == w.layout() && self.extra == extra
    }
}

/// Up to `capacity` payloads P, each for one weight tensor (and `extra`).
pub(crate) struct KeptFor<P> {
    entries: Mutex<Vec<Entry<P>>>,
    capacity: usize,
}

impl<P: Clone> KeptFor<P> {
    pub(crate) const fn new(capacity: usize) -> KeptFor<P> {
        KeptFor {
            entries: Mutex::new(Vec::new()),
            capacity,
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Vec<Entry<P>>> {
        // A panic elsewhere while holding the lock leaves the list whole: use it.
        self.entries.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// What was kept for `w` (and `extra`), if anything; it becomes the most recent.
    pub(crate) fn get(&self, w: &Tensor, extra: &[usize]) -> Option<P> {
        let mut entries = self.lock();
        let i = entries.iter().position(|e| e.is_for(w, extra))?;
        // Most recent last.
        let entry = entries.remove(i);
        let kept = entry.kept.clone();
        entries.push(entry);
        Some(kept)
    }

    /// Keeps `kept` for `w` (and `extra`), unless another thread kept one meanwhile. Make
    /// it without the lock held, so other threads' lookups do not wait on the work.
    pub(crate) fn insert(&self, w: &Tensor, extra: &[usize], kept: P) {
        let mut entries = self.lock();
        if entries.iter().any(|e| e.is_for(w, extra)) {
            return;
        }
        // Entries whose weights no one else holds any more (a model dropped, or a weight
        // an optimiser replaced with an updated copy) can never be looked up again.
        entries.retain(|e| e.weights.storage_held_elsewhere());
        if entries.len() >= self.capacity {
            entries.remove(0);
        }
        entries.push(Entry {
            weights: w.clone(),
            extra: extra.to_vec(),
            kept,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::KeptFor;
    use crate::Tensor;

    fn weights(seed: f32) -> Tensor {
        Tensor::from_vec(vec![seed; 6], &[2, 3]).unwrap()
    }

    #[test]
    fn entries_follow_their_tensors_views_and_holders() {
        let kept = KeptFor::<u32>::new(2);
        let (a, b) = (weights(1.0), weights(2.0));
        kept.insert(&a, &[], 10);
        assert_eq!(kept.get(&a, &[]), Some(10));
        // Another tensor, another view of the same one, other extra: not found.
        assert_eq!(kept.get(&b, &[]), None);
        assert_eq!(kept.get(&a.transpose(0, 1).unwrap(), &[]), None);
        assert_eq!(kept.get(&a, &[1]), None);
        // A clone is the same storage and view.
        assert_eq!(kept.get(&a.clone(), &[]), Some(10));
        // A second insert for the same key keeps the first.
        kept.insert(&a, &[], 11);
        assert_eq!(kept.get(&a, &[]), Some(10));
        // At capacity the least recently used goes: a was used last, so b goes for c.
        kept.insert(&b, &[], 20);
        assert_eq!(kept.get(&a, &[]), Some(10));
        let c = weights(3.0);
        kept.insert(&c, &[], 30);
        assert_eq!(kept.get(&b, &[]), None);
        assert_eq!((kept.get(&a, &[]), kept.get(&c, &[])), (Some(10), Some(30)));
        // Dropped weights, held by their entry alone, go at the next insert, before the
        // least recently used (c, after this look-up of a).
        assert_eq!(kept.get(&a, &[]), Some(10));
        drop(a);
        let d = weights(4.0);
        kept.insert(&d, &[], 40);
        assert_eq!(kept.entries.lock().unwrap().len(), 2);
        assert_eq!((kept.get(&c, &[]), kept.get(&d, &[])), (Some(30), Some(40)));
    }
}
