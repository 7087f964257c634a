//! A product's right operand packed once for the tiles and kept for later products by it.
//!
//! C = A B with B [K, N] the same matrix call after call (a Linear's W^T at inference, a
//! batch of one token set after another): with bf16 products on the AMX tiles every call
//! rounds and packs B again, which for a few tokens costs about what their products cost
//! (the teacher at batch 1: 9% of its time in that packing). [`KeptOperand::new`] packs B
//! once; `Real::gemm_batched_kept` reads that packing in place.
//!
//! Which operand the tiles pack as what: `gemm_raw` computes a row-major C as its
//! transpose, C^T [N, M] = B^T A^T, so B^T is the driver's A, whose packing the tile GEMM
//! makes once per call (`amx/mod.rs`, `gemm_seq_a`) and here is made once for all. A
//! product that does not reach the tiles that way (an f32 path, a C that is not
//! row-major, the skinny path of a few tokens) ignores the kept packing and computes as
//! [`gemm_batched_f32`](super::gemm_batched_f32) does: the result is the same bit for bit
//! either way.

use super::{check_view, MatRef};
#[cfg(target_arch = "x86_64")]
use super::{driver::Src, Isa};

/// The tile packing of a B [K, N] (see the module docs), and the view it was made from.
// Without AMX tiles (off x86-64) nothing is kept, and the view is never compared.
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
pub struct KeptOperand {
    #[cfg(target_arch = "x86_64")]
    tiles: super::amx::KeptTiles,
    /// B's first element, its strides and sizes: what a product's B must be for the packing
    /// to stand for it.
    ptr: usize,
    rs: usize,
    cs: usize,
    k: usize,
    n: usize,
}

impl KeptOperand {
    /// Packs B, or None where products would not read the packing: bf16 products not
    /// allowed (`precision.rs`), no AMX, or B under 16 in K or N (the tiles' threshold).
    pub fn new(b: MatRef<'_, f32>) -> Option<KeptOperand> {
        check_view(b.data.len(), b.rows, b.cols, b.rs, b.cs, "B");
        #[cfg(target_arch = "x86_64")]
        {
            let (k, n) = (b.rows, b.cols);
            if crate::dispatch::isa() != Isa::Avx512
                || !super::amx_applies(16, n, k)
                || !super::amx::available()
            {
                return None;
            }
            // B^T [N, K], the driver's A of the transposed product.
            let bt = Src {
                ptr: b.data.as_ptr(),
                rs: b.cs,
                cs: b.rs,
            };
            // SAFETY: the view was checked to lie inside its slice; `available` checked
            // the packer's instructions.
            let tiles = unsafe { super::amx::KeptTiles::pack(bt, n, k) };
            Some(KeptOperand {
                tiles,
                ptr: b.data.as_ptr() as usize,
                rs: b.rs,
                cs: b.cs,
                k,
                n,
            })
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = b;
            None
        }
    }

    /// Bytes of the packing.
    pub fn bytes(&self) -> usize {
        #[cfg(target_arch = "x86_64")]
        {
            self.tiles.data.len() * 2
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            0
        }
    }

    /// The packing as the driver's A, if `a` (m x k after the transposition) is the
    /// transpose of the B it was made from.
    #[cfg(target_arch = "x86_64")]
    pub(super) fn as_driver_a(&self, a: Src, m: usize, k: usize) -> Option<super::amx::AOperand> {
        let same = a.ptr as usize == self.ptr
            && (a.rs, a.cs) == (self.cs, self.rs)
            && (m, k) == (self.n, self.k);
        same.then(|| self.tiles.operand())
    }
}
