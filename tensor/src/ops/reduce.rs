//! Reductions over axes: sum, mean, max, min, argmax, logsumexp; and `sum_to`, the
//! reduction that undoes a broadcast (every binary op's backward uses it).
//!
//! The reduced axes are moved to the end and made contiguous, so every reduction is a
//! row-wise kernel over R rows of length L.

use crate::dtype::Elem;
use crate::layout::{axis, numel};
use crate::{with_real, Error, Result, Tensor};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Sum,
    Max,
    Min,
    ArgMax,
    LogSumExp,
}

/// Moves `axes` to the back and returns (rows view [R, L] contiguous, kept shape with 1s,
/// kept shape without them).
fn to_rows(
    op: &'static str,
    t: &Tensor,
    axes: &[isize],
) -> Result<(Tensor, Vec<usize>, Vec<usize>)> {
    let r = t.rank();
    let mut red = vec![false; r];
    for &a in axes {
        let a = axis(op, a, r)?;
        if red[a] {
            return Err(Error::index(op, format!("axis {a} given twice")));
        }
        red[a] = true;
    }
    let kept: Vec<usize> = (0..r).filter(|&i| !red[i]).collect();
    let gone: Vec<usize> = (0..r).filter(|&i| red[i]).collect();
    let perm: Vec<usize> = kept.iter().chain(&gone).copied().collect();
    let rows: usize = kept.iter().map(|&i| t.shape()[i]).product();
    let len: usize = gone.iter().map(|&i| t.shape()[i]).product();
    let v = t.permute(&perm)?.contiguous().reshape(&[rows, len])?;
    let keep_dims: Vec<usize> = (0..r)
        .map(|i| if red[i] { 1 } else { t.shape()[i] })
        .collect();
    let squeezed: Vec<usize> = kept.iter().map(|&i| t.shape()[i]).collect();
    Ok((v, keep_dims, squeezed))
}

fn reduce_rows<T: Elem>(kind: Kind, x: &[T], rows: usize, len: usize) -> Vec<T> {
    (0..rows)
        .map(|r| {
            let row = &x[r * len..(r + 1) * len];
            match kind {
                Kind::Sum => T::sum(row),
                Kind::Max => T::max_of(row),
                Kind::Min => row.iter().fold(T::from_f64(f64::INFINITY), |m, &v| {
                    if v.is_nan() || v < m {
                        v
                    } else {
                        m
                    }
                }),
                Kind::ArgMax => {
                    let mut best = 0;
                    for (i, &v) in row.iter().enumerate() {
                        if v > row[best] || (v.is_nan() && !row[best].is_nan()) {
                            best = i;
                        }
                    }
                    T::from_usize(best)
                }
                Kind::LogSumExp => {
                    let m = T::max_of(row);
                    if !m.is_finite() {
                        return m;
                    }
                    let s = row.iter().fold(T::zero(), |s, &v| s + (v - m).exp());
                    m + s.ln()
                }
            }
        })
        .collect()
}

/// out[j] = sum over r of x[r, j] for x [R, D] row-major, rows added in order.
fn sum_leading_rows<T: Elem>(x: &[T], d: usize) -> Vec<T> {
    let mut out = vec![T::zero(); d];
    if d > 0 {
        for row in x.chunks_exact(d) {
            for (o, &v) in out.iter_mut().zip(row) {
                *o += v;
            }
        }
    }
    out
}

fn reduce(
    op: &'static str,
    kind: Kind,
    t: &Tensor,
    axes: &[isize],
    keepdim: bool,
) -> Result<Tensor> {
    let leading = axes.len() < t.rank()
        && (0..axes.len()).all(|i| axes.iter().any(|&a| axis(op, a, t.rank()).ok() == Some(i)));
    if kind == Kind::Sum && leading && t.is_contiguous() {
        let k = axes.len();
        let mut shape = t.shape().to_vec();
        if keepdim {
            shape[..k].iter_mut().for_each(|d| *d = 1);
        } else {
            shape.drain(..k);
        }
        // Summing leading axes of a contiguous tensor (LayerNorm's gamma/beta gradient,
        // [N, D] -> [D]): add whole rows into one instead of gathering the transpose
        // [D, N] element by element for row-wise sums.
        return with_real!(t.dtype(), op, T => {
            let x = t.contiguous_slice::<T>().expect("contiguous");
            Tensor::from_vec(sum_leading_rows(x, numel(&shape)), &shape)
        });
    }
    let (v, keep, squeezed) = to_rows(op, t, axes)?;
    let (rows, len) = (v.shape()[0], v.shape()[1]);
    if len == 0 && kind != Kind::Sum {
        return Err(Error::shape(
            op,
            &[t.shape()],
            "cannot reduce an empty axis",
        ));
    }
    let out_shape = if keepdim { keep } else { squeezed };
    with_real!(t.dtype(), op, T => {
        let x = v.contiguous_slice::<T>().expect("made contiguous");
        Tensor::from_vec(reduce_rows(kind, x, rows, len), &out_shape)
    })
}

impl Tensor {
    /// Sum over `axes` (all axes if empty is not what you want: use `sum_all`).
    pub fn sum(&self, axes: &[isize], keepdim: bool) -> Result<Tensor> {
        reduce("sum", Kind::Sum, self, axes, keepdim)
    }
    pub fn sum_all(&self) -> Result<Tensor> {
        let axes: Vec<isize> = (0..self.rank() as isize).collect();
        self.sum(&axes, false)
    }
    pub fn mean(&self, axes: &[isize], keepdim: bool) -> Result<Tensor> {
        let s = self.sum(axes, keepdim)?;
        let n = (self.numel() / s.numel().max(1)).max(1);
        s.mul_scalar(1.0 / n as f64)
    }
    pub fn mean_all(&self) -> Result<Tensor> {
        self.sum_all()?.mul_scalar(1.0 / self.numel().max(1) as f64)
    }
    pub fn max(&self, ax: isize, keepdim: bool) -> Result<Tensor> {
        reduce("max", Kind::Max, self, &[ax], keepdim)
    }
    pub fn min(&self, ax: isize, keepdim: bool) -> Result<Tensor> {
        reduce("min", Kind::Min, self, &[ax], keepdim)
    }
    /// Index of the largest element along `ax` (the first on ties), as values of self's dtype.
    pub fn argmax(&self, ax: isize, keepdim: bool) -> Result<Tensor> {
        reduce("argmax", Kind::ArgMax, self, &[ax], keepdim)
    }
    /// log(sum(exp(x))) along `ax`, stable for large inputs.
    pub fn logsumexp(&self, ax: isize, keepdim: bool) -> Result<Tensor> {
        reduce("logsumexp", Kind::LogSumExp, self, &[ax], keepdim)
    }

    /// Sums a broadcast result back to `shape`: the adjoint of `expand(shape -> self.shape())`.
    pub fn sum_to(&self, shape: &[usize]) -> Result<Tensor> {
        if self.shape() == shape {
            return Ok(self.clone());
        }
        let r = self.rank();
        if shape.len() > r {
            return Err(Error::shape(
                "sum_to",
                &[self.shape(), shape],
                "target has more axes",
            ));
        }
        let lead = r - shape.len();
        let mut axes = Vec::new();
        for i in 0..r {
            let target = if i < lead { 1 } else { shape[i - lead] };
            if target == 1 && (self.shape()[i] != 1 || i < lead) {
                axes.push(i as isize);
            } else if target != self.shape()[i] {
                return Err(Error::shape(
                    "sum_to",
                    &[self.shape(), shape],
                    format!("dim {i}"),
                ));
            }
        }
        let leading = axes.iter().enumerate().all(|(i, &a)| a == i as isize);
        let s = if axes.is_empty() {
            self.clone()
        } else if leading && self.is_contiguous() {
            // A bias's gradient ([N, D] -> [D]): sum whole rows into one, rather than
            // gathering the transpose for row-wise sums.
            with_real!(self.dtype(), "sum_to", T => {
                let x = self.contiguous_slice::<T>().expect("contiguous");
                Tensor::from_vec(sum_leading_rows(x, numel(shape)), shape)
            })?
        } else {
            self.sum(&axes, true)?
        };
        debug_assert_eq!(numel(s.shape()), numel(shape));
        s.reshape(shape)
    }
}
