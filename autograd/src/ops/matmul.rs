//! Matrix product with broadcast batch axes. For C = A B: dA = dC B^T, dB = A^T dC, each
//! summed back over broadcast batch axes. Transposes are stride swaps, not copies.
//! C = A B + bias (bias [N] on every row): the same, and dbias = dC summed over its rows.

use crate::ops::elementwise::unbroadcast;
use crate::Var;
use humain_tensor::{Result, Tensor};

impl Var {
    /// [..., M, K] x [..., K, N] -> [..., M, N].
    pub fn matmul(&self, other: &Var) -> Result<Var> {
        let (a, b) = (self.value(), other.value());
        let y = a.matmul(&b)?;
        Ok(Var::from_op(
            "matmul",
            y,
            &[self, other],
            move |g, needs| matmul_backward(&a, &b, g, needs),
        ))
    }

    /// `self.matmul(other) + bias` for a bias [N], the bias added inside the GEMM (see
    /// `Tensor::matmul_bias`): a Linear layer in one op.
    pub fn matmul_bias(&self, other: &Var, bias: &Var) -> Result<Var> {
        let (a, b, c) = (self.value(), other.value(), bias.value());
        let y = a.matmul_bias(&b, &c)?;
        let bias_shape = c.shape().to_vec();
        Ok(Var::from_op(
            "matmul_bias",
            y,
            &[self, other, bias],
            move |g, needs| {
                let mut grads = matmul_backward(&a, &b, g, &needs[..2])?;
                grads.push(if needs[2] {
                    Some(unbroadcast(g, &bias_shape)?)
                } else {
                    None
                });
                Ok(grads)
            },
        ))
    }

    /// `self.matmul(weights)` (+ `bias`) for a layer's weights [K, N] (a Linear's W^T).
    /// While a graph is recorded it is exactly `matmul` / `matmul_bias`; without one (no
    /// grad, as at inference) it goes to `Tensor::matmul_weights`, which finds or keeps
    /// the weights' tile packing in the layer's `prepared`. The values are the same
    /// either way.
    pub fn matmul_weights(
        &self,
        weights: &Var,
        bias: Option<&Var>,
        prepared: Option<&humain_tensor::Prepared>,
    ) -> Result<Var> {
        let records = crate::graph::is_grad_enabled()
            && (self.requires_grad()
                || weights.requires_grad()
                || bias.is_some_and(|b| b.requires_grad()));
        match bias {
            _ if !records => {
                let b = bias.map(|b| b.value());
                let y = self
                    .value()
                    .matmul_weights(&weights.value(), b.as_ref(), prepared)?;
                Ok(Var::constant(y))
            }
            Some(b) => self.matmul_bias(weights, b),
            None => self.matmul(weights),
        }
    }
}

/// dA = dC B^T and dB = A^T dC for C = A B, each where `needs` asks for it.
fn matmul_backward(
    a: &Tensor,
    b: &Tensor,
    g: &Tensor,
    needs: &[bool],
) -> Result<Vec<Option<Tensor>>> {
    let ga = if needs[0] {
        Some(unbroadcast(&g.matmul(&b.transpose(-1, -2)?)?, a.shape())?)
    } else {
        None
    };
    let gb = if needs[1] && a.rank() == 2 && b.rank() == 2 && b.transpose(0, 1)?.is_contiguous() {
        // B is a transposed matrix (a Linear's W^T): dB = (dC^T A)^T, the same products
        // laid out as B is, so that W's gradient arrives contiguous (the optimiser and any
        // accumulation then read it in order instead of gathering a transpose).
        Some(g.transpose(0, 1)?.matmul(a)?.transpose(0, 1)?)
    } else if needs[1] {
        Some(unbroadcast(&a.transpose(-1, -2)?.matmul(g)?, b.shape())?)
    } else {
        None
    };
    Ok(vec![ga, gb])
}
