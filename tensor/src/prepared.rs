//! Prepared weights: work derived from one weight tensor (its bf16 tile packing) that
//! inference reuses on every call, held by the layer that owns the weights.
//!
//! Inference multiplies by the same weights on every frame, and with bf16 products on the
//! tiles (`humain_kernels::precision`) repacking them on each call cost about what their
//! products cost (9% of the base teacher's batch-1 forward). So a layer (nn's `Linear`,
//! `Conv2d`) keeps a [`Prepared`] beside its weights and hands it to the product
//! (`Tensor::matmul_weights`, `Tensor::conv2d_prepared`).
//!
//! A `Prepared` is off until its owner is prepared for inference (nn's
//! `ModuleExt::prepare`, which the planner and the evaluation call). Training never turns
//! it on, so it never holds weights an optimiser is updating (the optimiser would then find
//! them shared and copy them instead of updating in place). Switched on, the first call
//! that can use a packing makes it and keeps it; later calls find it. Where nothing can
//! use one (f32 products, or no AMX) it stays empty: the cost is one atomic load a call.
//!
//! An entry holds a clone of the weights it was made from: storage never changes while it
//! is shared, so the entry stays true for as long as it lives. A call with other weights
//! (a load or an update replaced them, or another view) does not match, and its packing
//! replaces the entry. A convolution's packing also depends on the input's geometry, so
//! it keeps one entry for each of its last few input sizes.

use crate::Tensor;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

/// Input geometries a convolution keeps a packing for (a planner sees one; an
/// evaluation a second for its last, smaller batch).
const CONV_ENTRIES: usize = 4;

/// The packings of one layer's weight tensor, off until [`Prepared::set_on`].
#[derive(Default)]
pub struct Prepared {
    on: AtomicBool,
    matmul: Slot<std::sync::Arc<humain_kernels::gemm::KeptOperand>>,
    conv: Slot<Vec<humain_kernels::gemm::PackedConv>>,
}

impl std::fmt::Debug for Prepared {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Prepared")
            .field("on", &self.is_on())
            .field("entries", &self.len())
            .finish()
    }
}

impl Prepared {
    pub fn new() -> Prepared {
        Prepared::default()
    }
    pub fn is_on(&self) -> bool {
        self.on.load(Ordering::Relaxed)
    }
    /// On: later inference calls keep their packings here. Off: they pack afresh, and what
    /// was kept is dropped (with the weights it held).
    pub fn set_on(&self, on: bool) {
        self.on.store(on, Ordering::Relaxed);
        if !on {
            self.matmul.clear();
            self.conv.clear();
        }
    }
    /// Packings kept now.
    pub fn len(&self) -> usize {
        self.matmul.len() + self.conv.len()
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The product's packing of `w`: the kept one, else `make`'s (kept if on).
    pub(crate) fn matmul_packing(
        &self,
        w: &Tensor,
        make: impl FnOnce() -> Option<std::sync::Arc<humain_kernels::gemm::KeptOperand>>,
    ) -> Option<std::sync::Arc<humain_kernels::gemm::KeptOperand>> {
        self.find_or_make(&self.matmul, 1, w, &[], make)
    }
    /// A convolution's per-group packings of `w` for `geometry`, as [`Self::matmul_packing`].
    pub(crate) fn conv_packing(
        &self,
        w: &Tensor,
        geometry: &[usize],
        make: impl FnOnce() -> Option<Vec<humain_kernels::gemm::PackedConv>>,
    ) -> Option<Vec<humain_kernels::gemm::PackedConv>> {
        self.find_or_make(&self.conv, CONV_ENTRIES, w, geometry, make)
    }

    fn find_or_make<P: Clone>(
        &self,
        slot: &Slot<P>,
        capacity: usize,
        w: &Tensor,
        extra: &[usize],
        make: impl FnOnce() -> Option<P>,
    ) -> Option<P> {
        if !self.is_on() {
            return make();
        }
        if let Some(kept) = slot.get(w, extra) {
            return Some(kept);
        }
        // Made without the lock held: another thread's look-up does not wait on the work.
        let made = make()?;
        slot.insert(w, extra, made.clone(), capacity);
        Some(made)
    }
}

struct Entry<P> {
    /// The weights the payload was made from. Holding them keeps their storage as it is.
    weights: Tensor,
    /// What else the payload depends on (a convolution's geometry).
    extra: Vec<usize>,
    payload: P,
}

/// Entries, the most recently used last.
struct Slot<P>(Mutex<Vec<Entry<P>>>);

impl<P> Default for Slot<P> {
    fn default() -> Self {
        Slot(Mutex::new(Vec::new()))
    }
}

impl<P: Clone> Slot<P> {
    fn lock(&self) -> std::sync::MutexGuard<'_, Vec<Entry<P>>> {
        // A panic elsewhere while the lock was held leaves the list whole: use it.
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }
    fn len(&self) -> usize {
        self.lock().len()
    }
    fn clear(&self) {
        self.lock().clear();
    }
    fn get(&self, w: &Tensor, extra: &[usize]) -> Option<P> {
        let mut entries = self.lock();
        let i = entries.iter().position(|e| {
            e.weights.shares_storage(w) && e.weights.layout() == w.layout() && e.extra == extra
        })?;
        let entry = entries.remove(i);
        let payload = entry.payload.clone();
        entries.push(entry);
        Some(payload)
    }
    /// Keeps `payload` for `w` and `extra`. Entries for other weights are dropped: a layer
    /// has one weight tensor, so they belong to weights it no longer has. Past `capacity`
    /// the least recently used goes.
    fn insert(&self, w: &Tensor, extra: &[usize], payload: P, capacity: usize) {
        let mut entries = self.lock();
        entries.retain(|e| e.weights.shares_storage(w) && e.weights.layout() == w.layout());
        if entries.iter().any(|e| e.extra == extra) {
            // Another thread kept one meanwhile.
            return;
        }
        if entries.len() >= capacity {
            entries.remove(0);
        }
        entries.push(Entry {
            weights: w.clone(),
            extra: extra.to_vec(),
            payload,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::Slot;
    use crate::Tensor;

    fn weights(seed: f32) -> Tensor {
        Tensor::from_vec(vec![seed; 6], &[2, 3]).unwrap()
    }

    #[test]
    fn entries_follow_their_tensor_view_and_geometry() {
        let slot = Slot::<u32>::default();
        let (a, b) = (weights(1.0), weights(2.0));
        slot.insert(&a, &[1], 10, 2);
        assert_eq!(slot.get(&a, &[1]), Some(10));
        // Another tensor, another view of the same one, another geometry: not found.
        assert_eq!(slot.get(&b, &[1]), None);
        assert_eq!(slot.get(&a.transpose(0, 1).unwrap(), &[1]), None);
        assert_eq!(slot.get(&a, &[2]), None);
        // A clone is the same storage and view.
        assert_eq!(slot.get(&a.clone(), &[1]), Some(10));
        // A second insert for the same key keeps the first.
        slot.insert(&a, &[1], 11, 2);
        assert_eq!(slot.get(&a, &[1]), Some(10));
        // At capacity the least recently used geometry goes: [1] was used last.
        slot.insert(&a, &[2], 20, 2);
        assert_eq!(slot.get(&a, &[1]), Some(10));
        slot.insert(&a, &[3], 30, 2);
        assert_eq!(slot.get(&a, &[2]), None);
        assert_eq!(
            (slot.get(&a, &[1]), slot.get(&a, &[3])),
            (Some(10), Some(30))
        );
        // New weights (a load, an update) drop every entry of the old ones, and with them
        // the old weights' storage.
        slot.insert(&b, &[1], 40, 2);
        assert_eq!(slot.len(), 1);
        assert_eq!((slot.get(&a, &[1]), slot.get(&b, &[1])), (None, Some(40)));
        drop(b);
        slot.clear();
        assert_eq!(slot.len(), 0);
    }

    #[test]
    fn off_it_keeps_nothing_and_on_it_keeps_what_it_made() {
        let p = super::Prepared::new();
        let w = weights(1.0);
        let mut made = 0;
        // Three calls, counting how many made a packing.
        let mut three_calls = |p: &super::Prepared| {
            for _ in 0..3 {
                let packing = p.conv_packing(&w, &[1], || {
                    made += 1;
                    Some(Vec::new())
                });
                assert!(packing.is_some());
            }
            made
        };
        // Off (a model in training): every call makes its own, nothing is held.
        let made = three_calls(&p);
        assert_eq!((made, p.len()), (3, 0));
        assert!(
            !w.storage_held_elsewhere(),
            "an off Prepared held the weights"
        );
        // On: made once, then found.
        p.set_on(true);
        let made = three_calls(&p);
        assert_eq!((made, p.len()), (4, 1));
        assert!(w.storage_held_elsewhere());
        // Nothing to make (f32 products): nothing kept.
        let v = weights(2.0);
        assert!(p.conv_packing(&v, &[1], || None).is_none());
        assert_eq!(p.len(), 1);
        // Off again: the entry and its hold on the weights go.
        p.set_on(false);
        assert_eq!(p.len(), 0);
        assert!(!w.storage_held_elsewhere());
    }
}
