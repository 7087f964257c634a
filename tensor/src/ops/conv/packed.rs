//! The tile packing of recent convolutions' weights, kept for the next call on the same
//! weight tensor.
//!
//! With bf16 products on the tiles, a convolution packs its weights once per call
//! (`humain_kernels::gemm::ConvGemm`). In training a call holds a batch of images and the
//! packing is a small part of it; in inference a call is one frame (a streamed frame) or a
//! few, the weights never change, and repacking them each frame cost about as much as
//! their products. So calls on few images look their weights up here first.
//!
//! The entries live in a [`KeptFor`] (`ops/kept.rs`: keyed by the weight tensor's storage,
//! which an entry holds). Training batches reach 16 images per call (32 samples of 6
//! frames in the demo), so they do not come here; a training run on fewer would keep at
//! most `CAPACITY` past versions of its weights.

use super::ConvShape;
use crate::ops::kept::KeptFor;
use crate::Tensor;
use humain_kernels::gemm::{ConvGemm, PackedConv};
use humain_kernels::{Isa, MatRef};

/// Calls on at least this many images pack afresh and are not kept: the packing is
/// spread over enough images there (a training batch), and new weights every step would
/// only push the inference entries out.
const KEEP_BELOW_IMAGES: usize = 16;

/// Entries kept: a network's convolutions (the base student has 13), with room for two.
const CAPACITY: usize = 32;

/// One packing per group.
static KEPT: KeptFor<Vec<PackedConv>> = KeptFor::new(CAPACITY);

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
    // The geometry the packing depends on, beside the weights' view.
    let extra: Vec<usize> = [s.g, plane].iter().chain(taps).copied().collect();
    if let Some(packed) = KEPT.get(w, &extra) {
        return (0..s.g)
            .map(|gi| ConvGemm::with_packed(isa, cg, plane, taps, weights(gi), &packed[gi]))
            .collect();
    }
    let gemms = fresh();
    if let Some(packed) = gemms.iter().map(|g| g.packed()).collect::<Option<Vec<_>>>() {
        KEPT.insert(w, &extra, packed);
    }
    gemms
}
