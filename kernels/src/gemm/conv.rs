//! A convolution's GEMM, its weights prepared once for all the images of a call.
//!
//! C[M x N] = alpha A B + beta C with A(i, c * T + t) = a[taps[t] + c * P + i]: C channel
//! planes of P values, read through T taps (the offset-run product of `implicit.rs`, with
//! its offsets in the form a convolution has). In f32 it is exactly
//! [`gemm_f32_koffs`](super::gemm_f32_koffs). With bf16 products allowed on AMX and at
//! least 16 channels it runs on the tiles without packing the image (`amx/conv.rs`), the
//! weights packed once in [`ConvGemm::new`].

use super::{check_view, gemm_f32_koffs, MatMut, MatRef};
use crate::dispatch::Isa;
#[cfg(target_arch = "x86_64")]
use std::sync::Arc;

/// The weights B [C * T, N] of a convolution over `channels` planes of `plane` values read
/// through `taps`, ready for [`ConvGemm::run`] on any number of images.
pub struct ConvGemm<'a> {
    isa: Isa,
    b: MatRef<'a, f32>,
    channels: usize,
    /// The offset of every K index (channel-major), for the f32 path.
    offs: Vec<usize>,
    #[cfg(target_arch = "x86_64")]
    tiles: Option<Arc<super::amx::ConvTiles>>,
}

/// One image's convolution geometry, for [`ConvGemm::run_image`]: input [C, H, W], zero
/// padding and stride, the stride phases' planes [Hq, Wq] (Hq = ceil((H + 2 PH) / SH),
/// Wq likewise), output [N, OH, OW]. The wide output runs over positions oh * Wq + ow.
#[derive(Clone, Copy, Debug)]
pub struct ConvGeometry {
    pub h: usize,
    pub w: usize,
    pub pad: (usize, usize),
    pub stride: (usize, usize),
    pub hq: usize,
    pub wq: usize,
    pub oh: usize,
    pub ow: usize,
}

impl ConvGeometry {
    /// Positions of the wide output up to the last real one: (OH - 1) * Wq + OW.
    pub fn wide_positions(&self) -> usize {
        (self.oh.max(1) - 1) * self.wq + self.ow
    }
}

/// What each output value goes through as it is written, per output channel o:
/// y = v * scale[o] + shift[o], then + residual, then ReLU (each optional): a BatchNorm
/// folded in at inference (the tensor crate's `ConvEpilogue`, one image's part of it).
#[derive(Clone, Copy, Debug)]
pub struct OutputEpilogue<'a> {
    /// [N]
    pub scale: &'a [f32],
    /// [N]
    pub shift: &'a [f32],
    /// [N, OH, OW]
    pub residual: Option<&'a [f32]>,
    pub relu: bool,
}

/// The tile packing of a [`ConvGemm`]'s weights, to reuse for the same weights later
/// ([`ConvGemm::with_packed`]): an inference runs the same weights on every frame.
#[derive(Clone)]
pub struct PackedConv {
    #[cfg(target_arch = "x86_64")]
    tiles: Arc<super::amx::ConvTiles>,
}

impl<'a> ConvGemm<'a> {
    /// Panics if B is not [channels * taps.len(), N] or overruns its slice.
    pub fn new(
        isa: Isa,
        channels: usize,
        plane: usize,
        taps: &[usize],
        b: MatRef<'a, f32>,
    ) -> ConvGemm<'a> {
        // The shape checks first: the packing reads B.
        let gemm = Self::unpacked(isa, channels, plane, taps, b);
        ConvGemm {
            #[cfg(target_arch = "x86_64")]
            tiles: Self::tiles(isa, channels, plane, taps, b).map(Arc::new),
            ..gemm
        }
    }

    /// As [`ConvGemm::new`] with the weights' tile packing from an earlier `ConvGemm` of
    /// the same B, channels, plane and taps (the caller's promise). When the tiles are not
    /// in use now (bf16 switched off since), the packing is ignored.
    ///
    /// Panics on a packing of another shape or for other taps.
    pub fn with_packed(
        isa: Isa,
        channels: usize,
        plane: usize,
        taps: &[usize],
        b: MatRef<'a, f32>,
        packed: &PackedConv,
    ) -> ConvGemm<'a> {
        let gemm = Self::unpacked(isa, channels, plane, taps, b);
        #[cfg(target_arch = "x86_64")]
        {
            let t = &packed.tiles;
            assert!(
                t.matches(b.cols, channels, plane, taps),
                "conv gemm: packed weights of another shape or other taps"
            );
            if Self::tiles_apply(isa, channels, plane, b) {
                return ConvGemm {
                    tiles: Some(Arc::clone(t)),
                    ..gemm
                };
            }
        }
        let _ = packed;
        gemm
    }

    /// The tile packing of the weights, if this product runs on the tiles.
    pub fn packed(&self) -> Option<PackedConv> {
        #[cfg(target_arch = "x86_64")]
        {
            self.tiles.as_ref().map(|t| PackedConv {
                tiles: Arc::clone(t),
            })
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            None
        }
    }

    /// The f32 form alone.
    fn unpacked(
        isa: Isa,
        channels: usize,
        plane: usize,
        taps: &[usize],
        b: MatRef<'a, f32>,
    ) -> ConvGemm<'a> {
        let k = channels * taps.len();
        assert_eq!(
            b.rows,
            k,
            "conv gemm: B has {} rows for {channels} channels x {} taps",
            b.rows,
            taps.len()
        );
        check_view(b.data.len(), b.rows, b.cols, b.rs, b.cs, "B");
        let offs = (0..channels)
            .flat_map(|c| taps.iter().map(move |&t| t + c * plane))
            .collect();
        ConvGemm {
            isa,
            b,
            channels,
            offs,
            #[cfg(target_arch = "x86_64")]
            tiles: None,
        }
    }

    /// Whether this product goes to the tiles: the AVX-512 path with bf16 allowed and AMX
    /// usable, at least 16 channels (fewer would be mostly zero planes) and 16 output
    /// channels.
    #[cfg(target_arch = "x86_64")]
    fn tiles_apply(isa: Isa, channels: usize, plane: usize, b: MatRef<f32>) -> bool {
        isa.capped() == Isa::Avx512
            && channels >= 16
            && plane > 0
            && super::amx_applies(16, b.cols, b.rows)
    }

    /// The tile form of the weights (see [`ConvGemm::tiles_apply`]).
    #[cfg(target_arch = "x86_64")]
    fn tiles(
        isa: Isa,
        channels: usize,
        plane: usize,
        taps: &[usize],
        b: MatRef<f32>,
    ) -> Option<super::amx::ConvTiles> {
        // SAFETY: the caller checked B's shape and view; `tiles_apply` checked the tiles.
        Self::tiles_apply(isa, channels, plane, b).then(|| unsafe {
            let src = super::driver::Src {
                ptr: b.data.as_ptr(),
                rs: b.rs,
                cs: b.cs,
            };
            super::amx::ConvTiles::new(src, b.cols, channels, plane, taps)
        })
    }

    /// Whether [`ConvGemm::run_image`] takes images of this geometry (the tiles are in
    /// use, and the geometry is one they read in place).
    pub fn takes_image(&self, g: &ConvGeometry) -> bool {
        #[cfg(target_arch = "x86_64")]
        if let Some(tiles) = &self.tiles {
            return tiles.takes_image(g);
        }
        let _ = g;
        false
    }

    /// y [N, OH, OW] = the convolution of one image x [C, H, W] (unpadded), through `epi`
    /// if given, every element of y written: on the tiles, with no padded copy of x and no
    /// wide output (the padding and the stride's phases are made while x is paired, the
    /// crop to OW while y is written).
    ///
    /// Panics unless [`ConvGemm::takes_image`] holds and the slices have their sizes.
    pub fn run_image(
        &self,
        x: &[f32],
        g: &ConvGeometry,
        epi: Option<&OutputEpilogue>,
        y: &mut [std::mem::MaybeUninit<f32>],
    ) {
        assert!(
            self.takes_image(g),
            "conv gemm: run_image on a geometry it does not take"
        );
        let n = self.b.cols;
        assert_eq!(x.len(), self.channels * g.h * g.w, "conv gemm: image size");
        assert_eq!(y.len(), n * g.oh * g.ow, "conv gemm: output size");
        if let Some(e) = epi {
            assert!(
                e.scale.len() == n
                    && e.shift.len() == n
                    && e.residual.is_none_or(|r| r.len() == y.len()),
                "conv gemm: epilogue sizes"
            );
        }
        #[cfg(target_arch = "x86_64")]
        if let Some(tiles) = &self.tiles {
            // SAFETY: `takes_image` holds and every slice was checked against its size.
            unsafe { tiles.run_image(x.as_ptr(), g, epi, y.as_mut_ptr() as *mut f32) }
        }
    }

    /// C[m x n] = alpha A B + beta C over the source `a` (blocks of `channels` planes), on
    /// the calling thread. C must have unit stride along M; beta == 0 overwrites C.
    ///
    /// Panics if a run overruns `a` or C is not [m, N].
    pub fn run(&self, alpha: f32, a: &[f32], beta: f32, c: MatMut<f32>) {
        #[cfg(target_arch = "x86_64")]
        if let Some(tiles) = &self.tiles {
            let m = c.rows;
            if alpha != 0.0 && tiles.takes_source(m, a.len()) {
                assert_eq!(
                    c.cols, self.b.cols,
                    "conv gemm: C has {} columns, B {}",
                    c.cols, self.b.cols
                );
                assert!(c.rs == 1, "conv gemm: C needs unit stride along M");
                check_view(c.data.len(), c.rows, c.cols, 1, c.cs, "C");
                let cd = super::driver::Dst {
                    ptr: c.data.as_mut_ptr(),
                    rs: 1,
                    cs: c.cs,
                };
                // SAFETY: the planes of every block read lie in `a`, each run stays in its
                // plane, and C was checked against its (uniquely borrowed) slice.
                return unsafe { tiles.run(m, alpha, a.as_ptr(), beta, cd) };
            }
        }
        gemm_f32_koffs(self.isa, alpha, a, &self.offs, self.b, beta, c)
    }
}
