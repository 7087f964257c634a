//! Reductions: sum, mean, max, min, logsumexp. Backward spreads the output gradient back
//! over the reduced axes (max: onto the first maximum only).

use crate::Var;
use humain_tensor::layout::axis;
use humain_tensor::ops::index::backward::scatter_add;
use humain_tensor::{Result, Tensor};

/// The output gradient with the reduced axes restored as size 1, broadcast to `shape`.
fn spread(g: &Tensor, shape: &[usize], axes: &[usize]) -> Result<Tensor> {
    let keep: Vec<usize> = (0..shape.len())
        .map(|i| if axes.contains(&i) { 1 } else { shape[i] })
        .collect();
    g.reshape(&keep)?.expand(shape)
}

fn resolve(op: &'static str, axes: &[isize], rank: usize) -> Result<Vec<usize>> {
    axes.iter().map(|&a| axis(op, a, rank)).collect()
}

impl Var {
    pub fn sum(&self, axes: &[isize], keepdim: bool) -> Result<Var> {
        let x = self.value();
        let ax = resolve("sum", axes, x.rank())?;
        let shape = x.shape().to_vec();
        Ok(Var::from_op(
            "sum",
            x.sum(axes, keepdim)?,
            &[self],
            move |g, _| Ok(vec![Some(spread(g, &shape, &ax)?)]),
        ))
    }
    pub fn sum_all(&self) -> Result<Var> {
        let axes: Vec<isize> = (0..self.rank() as isize).collect();
        self.sum(&axes, false)
    }
    pub fn mean(&self, axes: &[isize], keepdim: bool) -> Result<Var> {
        let ax = resolve("mean", axes, self.rank())?;
        let n: usize = ax.iter().map(|&a| self.shape()[a]).product();
        self.sum(axes, keepdim)?.mul_scalar(1.0 / n.max(1) as f64)
    }
    pub fn mean_all(&self) -> Result<Var> {
        self.sum_all()?.mul_scalar(1.0 / self.numel().max(1) as f64)
    }
    /// Max along one axis; the gradient goes to the first maximal element.
    pub fn max(&self, ax: isize, keepdim: bool) -> Result<Var> {
        let x = self.value();
        let a = axis("max", ax, x.rank())?;
        let arg = x.argmax(ax, true)?;
        let shape = x.shape().to_vec();
        Ok(Var::from_op(
            "max",
            x.max(ax, keepdim)?,
            &[self],
            move |g, _| {
                let mut keep = shape.clone();
                keep[a] = 1;
                Ok(vec![Some(scatter_add(
                    &shape,
                    a,
                    &arg,
                    &g.reshape(&keep)?,
                )?)])
            },
        ))
    }
    pub fn min(&self, ax: isize, keepdim: bool) -> Result<Var> {
        self.neg()?.max(ax, keepdim)?.neg()
    }
    /// Index of the maximum: not differentiable, so it refuses inputs that need a gradient.
    pub fn argmax(&self, ax: isize, keepdim: bool) -> Result<Tensor> {
        Var::refuse_grad("argmax", &[self])?;
        self.value().argmax(ax, keepdim)
    }
    /// log sum exp along `ax`; backward is g * softmax(x).
    pub fn logsumexp(&self, ax: isize, keepdim: bool) -> Result<Var> {
        let x = self.value();
        let a = axis("logsumexp", ax, x.rank())?;
        let y_keep = x.logsumexp(ax, true)?;
        let y = if keepdim {
            y_keep.clone()
        } else {
            y_keep.squeeze(a as isize)?
        };
        let shape = x.shape().to_vec();
        Ok(Var::from_op("logsumexp", y, &[self], move |g, _| {
            let p = x.sub(&y_keep)?.exp()?;
            Ok(vec![Some(spread(g, &shape, &[a])?.mul(&p)?)])
        }))
    }
}
