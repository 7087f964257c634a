//! 2-D convolution (im2col + GEMM in the tensor crate). Backward: dx = col2im(W^T dy),
//! dW = sum_b dy cols^T, dbias = sum of dy over B, OH, OW.

use crate::Var;
use humain_tensor::ops::conv::{conv2d_input_grad, conv2d_weight_grad};
use humain_tensor::{Conv2dParams, Error, Result};

impl Var {
    /// x [B, C, H, W] * w [O, C/G, KH, KW] (+ bias [O]) -> [B, O, OH, OW].
    pub fn conv2d(&self, w: &Var, bias: Option<&Var>, p: &Conv2dParams) -> Result<Var> {
        self.conv2d_prepared(w, bias, p, None)
    }

    /// `conv2d` by a layer's weights, whose tile packing is found in or kept in the
    /// layer's `prepared` (`humain_tensor::prepared`). The same values and gradients.
    pub fn conv2d_prepared(
        &self,
        w: &Var,
        bias: Option<&Var>,
        p: &Conv2dParams,
        prepared: Option<&humain_tensor::Prepared>,
    ) -> Result<Var> {
        let (x, wv) = (self.value(), w.value());
        // Only a call that records no graph (inference, a frozen teacher) may find or keep
        // a packing, as in `matmul_weights`.
        let records = crate::graph::is_grad_enabled()
            && (self.requires_grad()
                || w.requires_grad()
                || bias.is_some_and(|b| b.requires_grad()));
        let prepared = prepared.filter(|_| !records);
        let mut y = x.conv2d_prepared(&wv, p, prepared)?;
        if let Some(b) = bias {
            if b.shape() != [wv.shape()[0]] {
                return Err(Error::shape(
                    "conv2d",
                    &[wv.shape(), b.shape()],
                    "bias must be [O]",
                ));
            }
            y = y.add(&b.value().reshape(&[1, wv.shape()[0], 1, 1])?)?;
        }
        let p = *p;
        let mut parents = vec![self, w];
        parents.extend(bias);
        Ok(Var::from_op("conv2d", y, &parents, move |g, needs| {
            let g = g.contiguous();
            let dx = if needs[0] {
                Some(conv2d_input_grad(&g, &wv, x.shape(), &p)?)
            } else {
                None
            };
            let dw = if needs[1] {
                Some(conv2d_weight_grad(&g, &x, wv.shape(), &p)?)
            } else {
                None
            };
            let mut out = vec![dx, dw];
            if needs.len() > 2 {
                out.push(if needs[2] {
                    Some(g.sum(&[0, 2, 3], false)?)
                } else {
                    None
                });
            }
            Ok(out)
        }))
    }
}
