//! Joining, selecting and masking. Backward: concat splits the gradient, index_select and
//! gather add it back at their indices, masked_fill and where route it by the condition.

use crate::ops::elementwise::unbroadcast;
use crate::Var;
use humain_tensor::layout::axis;
use humain_tensor::ops::index::backward::{index_add, scatter_add};
use humain_tensor::{Error, Result, Tensor};

impl Var {
    pub fn concat(vs: &[&Var], ax: isize) -> Result<Var> {
        let first = vs
            .first()
            .ok_or_else(|| Error::other("concat", "no inputs"))?;
        let a = axis("concat", ax, first.rank())?;
        let vals: Vec<Tensor> = vs.iter().map(|v| v.value()).collect();
        let refs: Vec<&Tensor> = vals.iter().collect();
        let y = Tensor::concat(&refs, ax)?;
        let sizes: Vec<usize> = vals.iter().map(|t| t.shape()[a]).collect();
        Ok(Var::from_op("concat", y, vs, move |g, needs| {
            let mut start = 0;
            let mut out = Vec::with_capacity(sizes.len());
            for (i, &n) in sizes.iter().enumerate() {
                out.push(if needs[i] {
                    Some(g.narrow(a as isize, start, n)?.contiguous())
                } else {
                    None
                });
                start += n;
            }
            Ok(out)
        }))
    }
    pub fn stack(vs: &[&Var], ax: isize) -> Result<Var> {
        let first = vs
            .first()
            .ok_or_else(|| Error::other("stack", "no inputs"))?;
        let a = axis("stack", ax, first.rank() + 1)? as isize;
        let us: Vec<Var> = vs.iter().map(|v| v.unsqueeze(a)).collect::<Result<_>>()?;
        let refs: Vec<&Var> = us.iter().collect();
        Var::concat(&refs, a)
    }
    pub fn index_select(&self, ax: isize, indices: &[usize]) -> Result<Var> {
        let x = self.value();
        let a = axis("index_select", ax, x.rank())?;
        let y = x.index_select(ax, indices)?;
        let (shape, idx) = (x.shape().to_vec(), indices.to_vec());
        Ok(Var::from_op("index_select", y, &[self], move |g, _| {
            Ok(vec![Some(index_add(&shape, a, &idx, g)?)])
        }))
    }
    /// out = self[.., index, ..] along `ax` (index: a constant tensor of integers).
    pub fn gather(&self, ax: isize, index: &Tensor) -> Result<Var> {
        let x = self.value();
        let a = axis("gather", ax, x.rank())?;
        let y = x.gather(ax, index)?;
        let (shape, idx) = (x.shape().to_vec(), index.clone());
        Ok(Var::from_op("gather", y, &[self], move |g, _| {
            Ok(vec![Some(scatter_add(&shape, a, &idx, g)?)])
        }))
    }
    /// Sets elements where `mask` is nonzero to `value`; they get no gradient.
    pub fn masked_fill(&self, mask: &Tensor, value: f64) -> Result<Var> {
        let y = self.value().masked_fill(mask, value)?;
        let keep = mask
            .to_dtype(self.dtype())
            .unary(humain_tensor::Unary::Step)?
            .neg()?
            .add_scalar(1.0)?;
        Ok(Var::from_op("masked_fill", y, &[self], move |g, _| {
            Ok(vec![Some(g.mul(&keep)?)])
        }))
    }
    /// cond ? a : b, broadcasting all three; cond is a constant (nonzero = true).
    pub fn where_cond(cond: &Tensor, a: &Var, b: &Var) -> Result<Var> {
        let (av, bv) = (a.value(), b.value());
        let y = Tensor::where_cond(cond, &av, &bv)?;
        let c = cond.clone();
        let (sa, sb) = (av.shape().to_vec(), bv.shape().to_vec());
        Ok(Var::from_op("where", y, &[a, b], move |g, needs| {
            let zero = Tensor::scalar(0.0, g.dtype());
            let ga = if needs[0] {
                Some(unbroadcast(&Tensor::where_cond(&c, g, &zero)?, &sa)?)
            } else {
                None
            };
            let gb = if needs[1] {
                Some(unbroadcast(&Tensor::where_cond(&c, &zero, g)?, &sb)?)
            } else {
                None
            };
            Ok(vec![ga, gb])
        }))
    }
}
