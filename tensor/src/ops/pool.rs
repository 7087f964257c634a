//! 2-D pooling over [B, C, H, W]: max (with the argmax positions its backward needs),
//! average (padding counted, as PyTorch's default), and global average.

use crate::{with_real, Error, Result, Tensor};
use humain_kernels::Real;

/// Window size, stride and zero padding, each (h, w).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Pool2d {
    pub kernel: (usize, usize),
    pub stride: (usize, usize),
    pub padding: (usize, usize),
}

impl Pool2d {
    pub fn new(k: usize, stride: usize, padding: usize) -> Self {
        Pool2d {
            kernel: (k, k),
            stride: (stride, stride),
            padding: (padding, padding),
        }
    }
    fn out_hw(&self, op: &'static str, shape: &[usize]) -> Result<(usize, usize)> {
        let bad = |why: &str| Error::shape(op, &[shape], why.to_string());
        if shape.len() != 4 {
            return Err(bad("input must be [B, C, H, W]"));
        }
        let (h, w) = (shape[2] + 2 * self.padding.0, shape[3] + 2 * self.padding.1);
        let (kh, kw) = self.kernel;
        if kh == 0 || kw == 0 || self.stride.0 == 0 || self.stride.1 == 0 {
            return Err(bad("kernel and stride must be positive"));
        }
        if kh > h || kw > w {
            return Err(bad("the window is larger than the padded input"));
        }
        if self.padding.0 * 2 > kh || self.padding.1 * 2 > kw {
            return Err(bad("padding must be at most half the window"));
        }
        Ok(((h - kh) / self.stride.0 + 1, (w - kw) / self.stride.1 + 1))
    }
}

/// Calls f(out_index, window positions (flat input indices)) for every output element.
fn windows(
    p: &Pool2d,
    shape: &[usize],
    oh: usize,
    ow: usize,
    mut f: impl FnMut(usize, &[usize], usize),
) {
    let (bc, h, w) = (shape[0] * shape[1], shape[2], shape[3]);
    let mut pos = Vec::with_capacity(p.kernel.0 * p.kernel.1);
    for plane in 0..bc {
        for i in 0..oh {
            for j in 0..ow {
                pos.clear();
                for ki in 0..p.kernel.0 {
                    let y = (i * p.stride.0 + ki) as isize - p.padding.0 as isize;
                    for kj in 0..p.kernel.1 {
                        let x = (j * p.stride.1 + kj) as isize - p.padding.1 as isize;
                        if y >= 0 && x >= 0 && (y as usize) < h && (x as usize) < w {
                            pos.push((plane * h + y as usize) * w + x as usize);
                        }
                    }
                }
                f((plane * oh + i) * ow + j, &pos, p.kernel.0 * p.kernel.1);
            }
        }
    }
}

impl Tensor {
    /// Max pooling; also returns, per output, the flat input index of the chosen maximum.
    pub fn max_pool2d(&self, p: &Pool2d) -> Result<(Tensor, Vec<usize>)> {
        let (oh, ow) = p.out_hw("max_pool2d", self.shape())?;
        let shape = [self.shape()[0], self.shape()[1], oh, ow];
        with_real!(self.dtype(), "max_pool2d", T => {
            let x = self.values::<T>("max_pool2d")?;
            let n = shape.iter().product();
            let (mut y, mut arg) = (vec![T::zero(); n], vec![0usize; n]);
            windows(p, self.shape(), oh, ow, |o, pos, _| {
                let mut best = pos[0];
                for &q in pos {
                    if x[q] > x[best] || (x[q].is_nan() && !x[best].is_nan()) {
                        best = q;
                    }
                }
                y[o] = x[best];
                arg[o] = best;
            });
            Ok((Tensor::from_vec(y, &shape)?, arg))
        })
    }

    /// Average pooling; padded positions count in the divisor (PyTorch's default).
    pub fn avg_pool2d(&self, p: &Pool2d) -> Result<Tensor> {
        let (oh, ow) = p.out_hw("avg_pool2d", self.shape())?;
        let shape = [self.shape()[0], self.shape()[1], oh, ow];
        with_real!(self.dtype(), "avg_pool2d", T => {
            let x = self.values::<T>("avg_pool2d")?;
            let mut y = vec![T::zero(); shape.iter().product()];
            windows(p, self.shape(), oh, ow, |o, pos, area| {
                let s = pos.iter().fold(T::zero(), |s, &q| s + x[q]);
                y[o] = s / T::from_usize(area);
            });
            Tensor::from_vec(y, &shape)
        })
    }

    /// Mean over H and W: [B, C, H, W] -> [B, C].
    pub fn global_avg_pool2d(&self) -> Result<Tensor> {
        if self.rank() != 4 {
            return Err(Error::shape(
                "global_avg_pool2d",
                &[self.shape()],
                "input must be [B, C, H, W]",
            ));
        }
        self.mean(&[2, 3], false)
    }
}

/// Backward kernels autograd calls.
pub mod backward {
    use super::*;

    /// dx[arg[o]] += dy[o].
    pub fn max_pool2d(dy: &Tensor, arg: &[usize], x_shape: &[usize]) -> Result<Tensor> {
        with_real!(dy.dtype(), "max_pool2d backward", T => {
            let g = dy.values::<T>("max_pool2d backward")?;
            let mut dx = vec![T::zero(); x_shape.iter().product()];
            for (o, &q) in arg.iter().enumerate() {
                dx[q] += g[o];
            }
            Tensor::from_vec(dx, x_shape)
        })
    }

    /// Each input in a window receives dy / area.
    pub fn avg_pool2d(dy: &Tensor, p: &Pool2d, x_shape: &[usize]) -> Result<Tensor> {
        let (oh, ow) = p.out_hw("avg_pool2d backward", x_shape)?;
        with_real!(dy.dtype(), "avg_pool2d backward", T => {
            let g = dy.values::<T>("avg_pool2d backward")?;
            let mut dx = vec![T::zero(); x_shape.iter().product()];
            windows(p, x_shape, oh, ow, |o, pos, area| {
                let share = g[o] / T::from_usize(area);
                for &q in pos {
                    dx[q] += share;
                }
            });
            Tensor::from_vec(dx, x_shape)
        })
    }
}
