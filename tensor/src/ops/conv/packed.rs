//! The tile packing of recent convolutions' weights, kept for the next call on the same
//! weight tensor.
//!
//! With bf16 products on the tiles, a convolution packs its weights once per call
//! (`humain_kernels::gemm::ConvGemm`). In training a call holds a batch of images and the
//! packing is a small part of it; in inference a call is one frame (a streamed frame) or a
//! few, the weights never change, and repacking them each frame cost about as much as
//! their products. So calls on few images look their weights up here first.
//!
//! A tensor's storage never changes once made (every op returns new storage), so the
//! storage's address names its contents while the entry keeps a clone of the tensor, which
//! stops the address from being reused. The key adds the view (shape, strides, offset) and
//! the geometry the packing depends on.
//!
//! What that costs: an entry keeps its weights' storage alive (for a model's own weights,
//! memory that is alive anyway), and an optimiser updating those weights finds them shared
//! and copies instead of updating in place. Training batches reach 16 images per call
//! (32 samples of 6 frames in the demo), so they do not come here; a training run on fewer
//! would keep at most `CAPACITY` past versions of its weights.

use super::ConvShape;
use crate::Tensor;
use humain_kernels::gemm::{ConvGemm, PackedConv};
use humain_kernels::{Isa, MatRef};
use std::sync::Mutex;

/// Calls on at least this many images pack afresh and are not kept: the packing is
/// spread over enough images there (a training batch), and new weights every step would
/// only push the inference entries out.
const KEEP_BELOW_IMAGES: usize = 16;

/// Entries kept: a network's convolutions (the base student has 13), with room for two.
const CAPACITY: usize = 32;

#[derive(PartialEq)]
struct Key {
    storage: usize,
    shape: Vec<usize>,
    strides: Vec<usize>,
    offset: usize,
    groups: usize,
    plane: usize,
    taps: Vec<usize>,
}

struct Entry {
    key: Key,
    /// Holds the storage, so its address is not reused while the entry lives.
    _weights: Tensor,
    /// One packing per group.
    packed: Vec<PackedConv>,
}

static KEPT: Mutex<Vec<Entry>> = Mutex::new(Vec::new());

/// The GEMM of each group of a convolution with weights `w` (values `wv`, [O, C/G * T]
/// row-major) over phases of `plane` values read through `taps`.
pub(super) fn group_gemms<'a>(
    isa: Isa,
    w: &Tensor,
    wv: &'a [f32],
    s: &ConvShape,
    plane: usize,
    taps: &[usize],
) -> Vec<ConvGemm<'a>> {
    let (cg, og, kd) = (s.cg(), s.og(), s.kdim());
    let weights = |gi: usize| MatRef::new(&wv[gi * og * kd..(gi + 1) * og * kd], kd, og, 1, kd);
    let fresh = || -> Vec<ConvGemm<'a>> {
        (0..s.g)
            .map(|gi| ConvGemm::new(isa, cg, plane, taps, weights(gi)))
            .collect()
    };
    if s.b >= KEEP_BELOW_IMAGES || !humain_kernels::precision::bf16_matmul_active() {
        return fresh();
    }
    let key = Key {
        storage: w.storage() as *const _ as usize,
        shape: w.shape().to_vec(),
        strides: w.layout().strides().to_vec(),
        offset: w.layout().offset(),
        groups: s.g,
        plane,
        taps: taps.to_vec(),
    };
    let lock = || KEPT.lock().unwrap_or_else(|e| e.into_inner());
    {
        let mut kept = lock();
        if let Some(i) = kept.iter().position(|e| e.key == key) {
            // Most recent last.
            let entry = kept.remove(i);
            let gemms = (0..s.g)
                .map(|gi| {
                    ConvGemm::with_packed(isa, cg, plane, taps, weights(gi), &entry.packed[gi])
                })
                .collect();
            kept.push(entry);
            return gemms;
        }
    }
    // Packed without the lock held, so other threads' convolutions do not wait on it.
    let gemms = fresh();
    let packed: Option<Vec<PackedConv>> = gemms.iter().map(|g| g.packed()).collect();
    if let Some(packed) = packed {
        let mut kept = lock();
        if !kept.iter().any(|e| e.key == key) {
            if kept.len() >= CAPACITY {
                kept.remove(0);
            }
            kept.push(Entry {
                key,
                _weights: w.clone(),
                packed,
            });
        }
    }
    gemms
}
