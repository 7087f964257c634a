//! Matrix products through the kernels' GEMM. Strides go to the GEMM as they are, so a
//! transposed operand costs no copy.
//!
//! a: [..., M, K], b: [..., K, N] -> [..., M, N], batch axes broadcast (NumPy rules).
//! `matmul_bias` adds a bias [N] to every row inside the same GEMM: the output starts as
//! the bias rows and the GEMM accumulates onto it (beta = 1), which costs what the zero
//! fill of a plain product costs and saves the separate broadcast add (a read and a write
//! of the whole output, about 5% of the teacher's train step).

use crate::dtype::Elem;
use crate::layout::{broadcast_shapes, for_each_indices, numel, Layout};
use crate::tensor::check_same_dtype;
use crate::{with_real, Error, Prepared, Result, Tensor};
use humain_kernels::gemm::KeptOperand;
use humain_kernels::par::{collect_filled_pieces, collect_pieces, MIN_PIECE};
use humain_kernels::{MatMut, MatRef};
use std::sync::Arc;

#[allow(clippy::too_many_arguments)]
fn matmul_t<T: Elem>(
    a: &Tensor,
    b: &Tensor,
    batch: &[usize],
    m: usize,
    k: usize,
    n: usize,
    bias: Option<&Tensor>,
    kept: Option<&KeptOperand>,
) -> Result<Tensor> {
    let (ra, rb) = (a.rank(), b.rank());
    // Batch-only layouts (each operand expanded to the common batch shape) give the offset
    // of every matrix; the last two strides are the matrices' own.
    let batch_layout = |t: &Tensor| -> Result<Layout> {
        let r = t.rank();
        Layout::new(
            t.shape()[..r - 2].to_vec(),
            t.layout().strides()[..r - 2].to_vec(),
            t.layout().offset(),
        )
        .expand(batch)
    };
    let (la, lb) = (batch_layout(a)?, batch_layout(b)?);
    let out_batch = Layout::contiguous(batch);
    let (sa, sb) = (
        T::slice(a.storage()).unwrap(),
        T::slice(b.storage()).unwrap(),
    );
    let (a_rs, a_cs) = (a.layout().strides()[ra - 2], a.layout().strides()[ra - 1]);
    let (b_rs, b_cs) = (b.layout().strides()[rb - 2], b.layout().strides()[rb - 1]);
    let rows = numel(batch) * m;
    // C starts as the bias rows (the GEMM adds into it) or zeros, written across the pool:
    // one thread filling a C of many MB cost more than the product on the tiles.
    let (mut out, beta) = match bias {
        Some(bias) => {
            let bv = bias.values::<T>("matmul_bias")?;
            let out = collect_pieces(rows * n, MIN_PIECE, |start, piece| {
                // From column start % n, a row at a time.
                let (mut j, mut rest) = (start.checked_rem(n).unwrap_or(0), piece);
                while !rest.is_empty() {
                    let (head, tail) = rest.split_at_mut((n - j).min(rest.len()));
                    for (e, &b) in head.iter_mut().zip(&bv[j..]) {
                        e.write(b);
                    }
                    (j, rest) = (0, tail);
                }
            });
            (out, T::one())
        }
        None => (
            collect_filled_pieces(rows * n, MIN_PIECE, T::zero(), |_, _| {}),
            T::zero(),
        ),
    };
    // One strided-batched GEMM when each operand's batch axes collapse to a single stride
    // (the usual case: contiguous batches, or a broadcast operand with stride 0). The
    // kernel threads over the batch, which many small matrices (attention) need.
    if let (Some(bsa), Some(bsb)) = (uniform_stride(&la), uniform_stride(&lb)) {
        let nb = numel(batch);
        if nb > 0 && m * n > 0 {
            let am = MatRef::new(&sa[la.offset()..], m, k, a_rs, a_cs);
            let bm = MatRef::new(&sb[lb.offset()..], k, n, b_rs, b_cs);
            let cm = MatMut::row_major(&mut out, m, n);
            // SAFETY: a `kept` was made from this b (`matmul_weights`: the `Prepared` entry
            // holds b's storage, which nothing changes while it is shared).
            unsafe { T::gemm_batched_kept(nb, T::one(), am, bsa, bm, bsb, beta, cm, m * n, kept) }
        }
        let mut shape = batch.to_vec();
        shape.extend_from_slice(&[m, n]);
        return Tensor::from_vec(out, &shape);
    }
    let mut idx = 0usize;
    for_each_indices([&la, &lb, &out_batch], |[oa, ob, _]| {
        let am = MatRef::new(&sa[oa..], m, k, a_rs, a_cs);
        let bm = MatRef::new(&sb[ob..], k, n, b_rs, b_cs);
        let cm = MatMut::row_major(&mut out[idx * m * n..(idx + 1) * m * n], m, n);
        T::gemm(T::one(), am, bm, beta, cm);
        idx += 1;
    });
    let mut shape = batch.to_vec();
    shape.extend_from_slice(&[m, n]);
    Tensor::from_vec(out, &shape)
}

impl Tensor {
    /// Matrix product over the last two axes with broadcast batch axes.
    pub fn matmul(&self, other: &Tensor) -> Result<Tensor> {
        self.matmul_impl(other, None)
    }

    /// `self.matmul(other) + bias` for a bias [N], in one GEMM.
    pub fn matmul_bias(&self, other: &Tensor, bias: &Tensor) -> Result<Tensor> {
        self.check_bias(other, bias)?;
        self.matmul_impl(other, Some(bias))
    }

    /// A bias [N] of the product's dtype.
    fn check_bias(&self, other: &Tensor, bias: &Tensor) -> Result<()> {
        check_same_dtype("matmul_bias", self, bias)?;
        let n = other.shape().last().copied().unwrap_or(0);
        if bias.shape() != [n] {
            return Err(Error::shape(
                "matmul_bias",
                &[self.shape(), other.shape(), bias.shape()],
                format!("the bias must be [N] = [{n}]"),
            ));
        }
        Ok(())
    }

    /// `self.matmul(weights)`, plus `bias` [N] if given, where `weights` [K, N] are a
    /// layer's (a Linear's W^T). With bf16 products on the tiles, their tile packing is
    /// made here, or found in `prepared` (the layer's, kept between inference calls: see
    /// `prepared.rs`). The result equals that of `matmul` / `matmul_bias` bit for bit.
    pub fn matmul_weights(
        &self,
        weights: &Tensor,
        bias: Option<&Tensor>,
        prepared: Option<&Prepared>,
    ) -> Result<Tensor> {
        if let Some(b) = bias {
            self.check_bias(weights, b)?;
        }
        let packs = weights.rank() == 2
            && weights.dtype() == crate::DType::F32
            && humain_kernels::precision::bf16_matmul_active();
        if !packs {
            return self.matmul_impl(weights, bias);
        }
        let make = || {
            // The storage itself, where the product will read B (a view of it, as a
            // transposed weight is): the packing is recognised by that address.
            let values = <f32 as Elem>::slice(weights.storage())?;
            let (l, (k, n)) = (weights.layout(), (weights.shape()[0], weights.shape()[1]));
            let view = MatRef::new(&values[l.offset()..], k, n, l.strides()[0], l.strides()[1]);
            Some(Arc::new(KeptOperand::new(view)?))
        };
        let kept = match prepared {
            Some(p) => p.matmul_packing(weights, make),
            None => make(),
        };
        self.matmul_with(weights, bias, kept.as_deref())
    }

    fn matmul_impl(&self, other: &Tensor, bias: Option<&Tensor>) -> Result<Tensor> {
        self.matmul_with(other, bias, None)
    }

    fn matmul_with(
        &self,
        other: &Tensor,
        bias: Option<&Tensor>,
        kept: Option<&KeptOperand>,
    ) -> Result<Tensor> {
        let dt = check_same_dtype("matmul", self, other)?;
        let (ra, rb) = (self.rank(), other.rank());
        if ra < 2 || rb < 2 {
            return Err(Error::shape(
                "matmul",
                &[self.shape(), other.shape()],
                "both operands need at least 2 axes",
            ));
        }
        let (m, k) = (self.shape()[ra - 2], self.shape()[ra - 1]);
        let (k2, n) = (other.shape()[rb - 2], other.shape()[rb - 1]);
        if k != k2 {
            return Err(Error::shape(
                "matmul",
                &[self.shape(), other.shape()],
                format!("inner sizes {k} and {k2} differ"),
            ));
        }
        let batch = broadcast_shapes("matmul", &self.shape()[..ra - 2], &other.shape()[..rb - 2])?;
        with_real!(dt, "matmul", T => matmul_t::<T>(self, other, &batch, m, k, n, bias, kept))
    }
}

/// The single stride between consecutive matrices when a batch layout's axes collapse
/// (row-major over the non-unit axes, or all broadcast); None otherwise.
fn uniform_stride(l: &Layout) -> Option<usize> {
    let dims: Vec<(usize, usize)> = l
        .shape()
        .iter()
        .zip(l.strides())
        .filter(|(&d, _)| d > 1)
        .map(|(&d, &s)| (d, s))
        .collect();
    let Some(&(_, inner)) = dims.last() else {
        return Some(0);
    };
    let mut expect = inner;
    for &(d, s) in dims.iter().rev() {
        if s != expect {
            return None;
        }
        expect = s * d;
    }
    Some(inner)
}
