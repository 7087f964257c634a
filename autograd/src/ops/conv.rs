//! 2-D convolution (im2col + GEMM in the tensor crate). Backward: dx = col2im(W^T dy),
//! dW = sum_b dy cols^T, dbias = sum of dy over B, OH, OW.

use crate::Var;
use humain_tensor::ops::conv::{conv2d_input_grad, conv2d_weight_grad};
use humain_tensor::{Conv2dParams, Error, Result};

impl Var {
    /// x [B, C, H, W] * w [O, C/G, KH, KW] (+ bias [O]) -> [B, O, OH, OW].
    pub fn conv2d(&self, w: &Var, bias: Option<&Var>, p: &Conv2dParams) -> Result<Var> {
        let (x, wv) = (self.value(), w.value());
        let mut y = x.conv2d(&wv, p)?;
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
