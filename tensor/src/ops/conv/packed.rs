//! The tile packing of a convolution's weights: made per call, or kept in the layer's
//! [`Prepared`] between inference calls.
//!
//! With bf16 products on the tiles, a convolution packs its weights once per call
//! (`humain_kernels::gemm::ConvGemm`). In training a call holds a batch of images and the
//! packing is a small part of it; in inference a call is one frame (a streamed frame) or a
//! few, the weights never change, and repacking them each frame cost about as much as
//! their products. So a prepared layer's calls look their packing up first.

use super::ConvShape;
use crate::{Prepared, Tensor};
use humain_kernels::gemm::ConvGemm;
use humain_kernels::{Isa, MatRef};

/// The GEMM of each group of a convolution with weights `w` (values `wv`, [O, C/G * T]
/// row-major) over phases of `plane` values read through `taps`.
pub(super) fn group_gemms<'a>(
    isa: Isa,
    w: &Tensor,
    wv: &'a [f32],
    s: &ConvShape,
    plane: usize,
    taps: &[usize],
    prepared: Option<&Prepared>,
) -> Vec<ConvGemm<'a>> {
    let (cg, og, kd) = (s.cg(), s.og(), s.kdim());
    let weights = |gi: usize| MatRef::new(&wv[gi * og * kd..(gi + 1) * og * kd], kd, og, 1, kd);
    let fresh = || -> Vec<ConvGemm<'a>> {
        (0..s.g)
            .map(|gi| ConvGemm::new(isa, cg, plane, taps, weights(gi)))
            .collect()
    };
    let prepared = match prepared {
        Some(p) if p.is_on() && humain_kernels::precision::bf16_matmul_active() => p,
        _ => return fresh(),
    };
    // The geometry the packing depends on, beside the weights' view.
    let geometry: Vec<usize> = [s.g, plane].iter().chain(taps).copied().collect();
    let mut made = None;
    let packed = prepared.conv_packing(w, &geometry, || {
        let gemms = fresh();
        let packed = gemms.iter().map(|g| g.packed()).collect::<Option<Vec<_>>>();
        made = Some(gemms);
        packed
    });
    match (made, packed) {
        // Made on this call: its GEMMs already hold the packing.
        (Some(gemms), _) => gemms,
        (None, Some(packed)) => (0..s.g)
            .map(|gi| ConvGemm::with_packed(isa, cg, plane, taps, weights(gi), &packed[gi]))
            .collect(),
        (None, None) => fresh(),
    }
}
