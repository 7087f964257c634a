//! Joining and indexing: concat, stack, index_select, gather, and their adjoints
//! (index_add, scatter_add) that autograd uses.

use crate::layout::axis;
use crate::{with_real, Error, Result, Tensor};
use humain_kernels::Real;

/// Reads an index tensor (integral values in any dtype) and checks each is below `bound`.
pub fn read_indices(op: &'static str, idx: &Tensor, bound: usize) -> Result<Vec<usize>> {
    idx.to_vec_f64()
        .into_iter()
        .map(|v| {
            if v < 0.0 || v.fract() != 0.0 || v as usize >= bound {
                Err(Error::index(
                    op,
                    format!("index {v} is not an integer in 0..{bound}"),
                ))
            } else {
                Ok(v as usize)
            }
        })
        .collect()
}

impl Tensor {
    /// Joins tensors along an existing axis; all other axes must agree.
    pub fn concat(ts: &[&Tensor], ax: isize) -> Result<Tensor> {
        let first = ts
            .first()
            .ok_or_else(|| Error::other("concat", "no tensors given"))?;
        let a = axis("concat", ax, first.rank())?;
        for t in ts {
            let ok = t.rank() == first.rank()
                && t.dtype() == first.dtype()
                && (0..t.rank()).all(|i| i == a || t.shape()[i] == first.shape()[i]);
            if !ok {
                return Err(Error::shape(
                    "concat",
                    &[first.shape(), t.shape()],
                    format!("only axis {a} may differ (and dtypes must match)"),
                ));
            }
        }
        let outer: usize = first.shape()[..a].iter().product();
        let inner: usize = first.shape()[a + 1..].iter().product();
        let total: usize = ts.iter().map(|t| t.shape()[a]).sum();
        let mut shape = first.shape().to_vec();
        shape[a] = total;
        with_real!(first.dtype(), "concat", T => {
            let parts: Vec<_> = ts.iter().map(|t| t.values::<T>("concat")).collect::<Result<_>>()?;
            let mut out = Vec::with_capacity(outer * total * inner);
            for o in 0..outer {
                for (t, p) in ts.iter().zip(&parts) {
                    let chunk = t.shape()[a] * inner;
                    out.extend_from_slice(&p[o * chunk..(o + 1) * chunk]);
                }
            }
            Tensor::from_vec(out, &shape)
        })
    }

    /// Joins tensors of one shape along a new axis.
    pub fn stack(ts: &[&Tensor], ax: isize) -> Result<Tensor> {
        let first = ts
            .first()
            .ok_or_else(|| Error::other("stack", "no tensors given"))?;
        let a = axis("stack", ax, first.rank() + 1)? as isize;
        let us: Vec<Tensor> = ts.iter().map(|t| t.unsqueeze(a)).collect::<Result<_>>()?;
        let refs: Vec<&Tensor> = us.iter().collect();
        Tensor::concat(&refs, a)
    }

    /// Picks slices `indices` along an axis (repeats allowed).
    pub fn index_select(&self, ax: isize, indices: &[usize]) -> Result<Tensor> {
        let a = axis("index_select", ax, self.rank())?;
        let d = self.shape()[a];
        if let Some(&bad) = indices.iter().find(|&&i| i >= d) {
            return Err(Error::index(
                "index_select",
                format!("index {bad} out of range for axis {a} of size {d}"),
            ));
        }
        let parts: Vec<Tensor> = indices
            .iter()
            .map(|&i| self.narrow(a as isize, i, 1))
            .collect::<Result<_>>()?;
        if parts.is_empty() {
            let mut shape = self.shape().to_vec();
            shape[a] = 0;
            return Ok(Tensor::zeros(&shape, self.dtype()));
        }
        let refs: Vec<&Tensor> = parts.iter().collect();
        Tensor::concat(&refs, a as isize)
    }

    /// out[.., i, ..] = self[.., index[.., i, ..], ..] along `ax`; `index` has self's rank
    /// and, off the axis, self's sizes.
    pub fn gather(&self, ax: isize, index: &Tensor) -> Result<Tensor> {
        let a = axis("gather", ax, self.rank())?;
        check_gather_shapes("gather", self.shape(), index.shape(), a)?;
        let idx = read_indices("gather", index, self.shape()[a])?;
        let (outer, inner) = split(index.shape(), a);
        let (d_in, d_idx) = (self.shape()[a], index.shape()[a]);
        with_real!(self.dtype(), "gather", T => {
            let x = self.values::<T>("gather")?;
            let mut out = vec![T::zero(); idx.len()];
            for o in 0..outer {
                for i in 0..d_idx {
                    for k in 0..inner {
                        let p = (o * d_idx + i) * inner + k;
                        out[p] = x[(o * d_in + idx[p]) * inner + k];
                    }
                }
            }
            Tensor::from_vec(out, index.shape())
        })
    }
}

fn split(shape: &[usize], a: usize) -> (usize, usize) {
    (shape[..a].iter().product(), shape[a + 1..].iter().product())
}

fn check_gather_shapes(op: &'static str, x: &[usize], idx: &[usize], a: usize) -> Result<()> {
    if x.len() != idx.len() || (0..x.len()).any(|i| i != a && x[i] != idx[i]) {
        return Err(Error::shape(
            op,
            &[x, idx],
            format!("index must match the input off axis {a}"),
        ));
    }
    Ok(())
}

/// Adjoints autograd calls.
pub mod backward {
    use super::*;

    /// The adjoint of index_select: zeros of `shape` with src's slices added at `indices`.
    pub fn index_add(
        shape: &[usize],
        ax: usize,
        indices: &[usize],
        src: &Tensor,
    ) -> Result<Tensor> {
        let (outer, inner) = split(shape, ax);
        let d = shape[ax];
        with_real!(src.dtype(), "index_select backward", T => {
            let s = src.values::<T>("index_select backward")?;
            let mut out = vec![T::zero(); shape.iter().product()];
            let n = indices.len();
            for o in 0..outer {
                for (j, &i) in indices.iter().enumerate() {
                    for k in 0..inner {
                        out[(o * d + i) * inner + k] += s[(o * n + j) * inner + k];
                    }
                }
            }
            Tensor::from_vec(out, shape)
        })
    }

    /// The adjoint of gather: zeros of `shape` with src scattered (added) at `index`.
    pub fn scatter_add(shape: &[usize], ax: usize, index: &Tensor, src: &Tensor) -> Result<Tensor> {
        check_gather_shapes("gather backward", shape, index.shape(), ax)?;
        let idx = read_indices("gather backward", index, shape[ax])?;
        let (outer, inner) = split(index.shape(), ax);
        let (d_out, d_idx) = (shape[ax], index.shape()[ax]);
        with_real!(src.dtype(), "gather backward", T => {
            let s = src.values::<T>("gather backward")?;
            let mut out = vec![T::zero(); shape.iter().product()];
            for o in 0..outer {
                for i in 0..d_idx {
                    for k in 0..inner {
                        let p = (o * d_idx + i) * inner + k;
                        out[(o * d_out + idx[p]) * inner + k] += s[p];
                    }
                }
            }
            Tensor::from_vec(out, shape)
        })
    }
}
