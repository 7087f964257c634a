//! Fused row-wise ops with their own backward kernels: softmax and layer-norm (with its
//! affine part). Log-softmax is composed (x - logsumexp x), so it needs no kernel of its own.

use crate::Var;
use humain_tensor::layout::axis;
use humain_tensor::ops::rowwise::backward as bw;
use humain_tensor::{Error, Result};

impl Var {
    /// Softmax along `ax`; a slice that is all -inf (fully masked) gives zeros, with zero
    /// gradient.
    pub fn softmax(&self, ax: isize) -> Result<Var> {
        let x = self.value();
        let a = axis("softmax", ax, x.rank())? as isize;
        let y = x.softmax(a)?;
        let y_saved = y.clone();
        let last = x.rank() as isize - 1;
        Ok(Var::from_op("softmax", y, &[self], move |g, _| {
            if a == last {
                return Ok(vec![Some(bw::softmax_last(&y_saved, g)?)]);
            }
            let (yt, gt) = (y_saved.transpose(a, last)?, g.transpose(a, last)?);
            Ok(vec![Some(bw::softmax_last(&yt, &gt)?.transpose(a, last)?)])
        }))
    }
    pub fn log_softmax(&self, ax: isize) -> Result<Var> {
        self.sub(&self.logsumexp(ax, true)?)
    }

    /// Layer-norm over the last axis: (x - mean) / sqrt(var + eps) * gamma + beta, with
    /// gamma and beta of shape [C] (either may be absent).
    pub fn layer_norm(&self, gamma: Option<&Var>, beta: Option<&Var>, eps: f64) -> Result<Var> {
        let x = self.value();
        let c = *x
            .shape()
            .last()
            .ok_or_else(|| Error::shape("layer_norm", &[x.shape()], "needs at least one axis"))?;
        for p in gamma.iter().chain(beta.iter()) {
            if p.shape() != [c] {
                return Err(Error::shape(
                    "layer_norm",
                    &[x.shape(), p.shape()],
                    "gamma and beta must be [C]",
                ));
            }
        }
        let (xhat, mean, rstd) = x.layer_norm_rows(eps)?;
        let gv = gamma.map(|g| g.value());
        let y = match (&gv, beta) {
            (None, None) => xhat.clone(),
            (g, b) => xhat.affine_rows(g.as_ref(), b.map(|b| b.value()).as_ref())?,
        };
        let mut parents = vec![self];
        parents.extend(gamma);
        parents.extend(beta);
        let (has_g, has_b) = (gamma.is_some(), beta.is_some());
        Ok(Var::from_op("layer_norm", y, &parents, move |g, needs| {
            let rows = xhat.numel() / c.max(1);
            let g2 = g.reshape(&[rows, c])?;
            let mut out = Vec::new();
            // dxhat = g * gamma; dx from the normalisation's backward kernel.
            let dxhat = match &gv {
                Some(gv) => g.mul(gv)?,
                None => g.clone(),
            };
            out.push(if needs[0] {
                Some(bw::layer_norm_rows(&x, &mean, &rstd, &dxhat)?)
            } else {
                None
            });
            let mut k = 1;
            if has_g {
                // dgamma = sum over rows of g * xhat
                out.push(if needs[k] {
                    Some(g2.sum_rows_of_product(&xhat.reshape(&[rows, c])?)?)
                } else {
                    None
                });
                k += 1;
            }
            if has_b {
                out.push(if needs[k] {
                    Some(g2.sum(&[0], false)?)
                } else {
                    None
                });
            }
            Ok(out)
        }))
    }
}
