//! Views and shape changes. Each backward is the inverse view (or, for expand and narrow,
//! its adjoint: a sum, and a zero-padded placement).

use crate::ops::elementwise::unbroadcast;
use crate::Var;
use humain_tensor::layout::axis;
use humain_tensor::{Result, Tensor};

impl Var {
    pub fn reshape(&self, shape: &[usize]) -> Result<Var> {
        let x = self.value();
        let from = x.shape().to_vec();
        Ok(Var::from_op(
            "reshape",
            x.reshape(shape)?,
            &[self],
            move |g, _| Ok(vec![Some(g.reshape(&from)?)]),
        ))
    }
    pub fn permute(&self, perm: &[usize]) -> Result<Var> {
        let y = self.value().permute(perm)?;
        let mut inv = vec![0; perm.len()];
        for (i, &p) in perm.iter().enumerate() {
            inv[p] = i;
        }
        Ok(Var::from_op("permute", y, &[self], move |g, _| {
            Ok(vec![Some(g.permute(&inv)?)])
        }))
    }
    pub fn transpose(&self, a: isize, b: isize) -> Result<Var> {
        let y = self.value().transpose(a, b)?;
        Ok(Var::from_op("transpose", y, &[self], move |g, _| {
            Ok(vec![Some(g.transpose(a, b)?)])
        }))
    }
    /// Elements start..start+len along an axis; backward places the gradient in zeros.
    pub fn narrow(&self, ax: isize, start: usize, len: usize) -> Result<Var> {
        let x = self.value();
        let a = axis("narrow", ax, x.rank())?;
        let shape = x.shape().to_vec();
        Ok(Var::from_op(
            "narrow",
            x.narrow(ax, start, len)?,
            &[self],
            move |g, _| {
                let mut parts = Vec::new();
                let mut before = shape.clone();
                before[a] = start;
                let mut after = shape.clone();
                after[a] = shape[a] - start - len;
                let (zb, za) = (
                    Tensor::zeros(&before, g.dtype()),
                    Tensor::zeros(&after, g.dtype()),
                );
                if start > 0 {
                    parts.push(&zb);
                }
                parts.push(g);
                if after[a] > 0 {
                    parts.push(&za);
                }
                Ok(vec![Some(Tensor::concat(&parts, a as isize)?)])
            },
        ))
    }
    /// Broadcast view to `shape`; backward sums over the repeated axes.
    pub fn expand(&self, shape: &[usize]) -> Result<Var> {
        let x = self.value();
        let from = x.shape().to_vec();
        Ok(Var::from_op(
            "expand",
            x.expand(shape)?,
            &[self],
            move |g, _| Ok(vec![Some(unbroadcast(g, &from)?)]),
        ))
    }
    pub fn unsqueeze(&self, ax: isize) -> Result<Var> {
        let shape = self.value().unsqueeze(ax)?.shape().to_vec();
        self.reshape(&shape)
    }
    pub fn squeeze(&self, ax: isize) -> Result<Var> {
        let shape = self.value().squeeze(ax)?.shape().to_vec();
        self.reshape(&shape)
    }
    pub fn flatten(&self, start: isize, end: isize) -> Result<Var> {
        let shape = self.value().flatten(start, end)?.shape().to_vec();
        self.reshape(&shape)
    }
    /// A contiguous copy (the gradient passes through unchanged).
    pub fn contiguous(&self) -> Result<Var> {
        let y = self.value().contiguous();
        Ok(Var::from_op("contiguous", y, &[self], move |g, _| {
            Ok(vec![Some(g.clone())])
        }))
    }
}
