//! Matrix product with broadcast batch axes. For C = A B: dA = dC B^T, dB = A^T dC, each
//! summed back over broadcast batch axes. Transposes are stride swaps, not copies.

use crate::ops::elementwise::unbroadcast;
use crate::Var;
use humain_tensor::Result;

impl Var {
    /// [..., M, K] x [..., K, N] -> [..., M, N].
    pub fn matmul(&self, other: &Var) -> Result<Var> {
        let (a, b) = (self.value(), other.value());
        let y = a.matmul(&b)?;
        Ok(Var::from_op(
            "matmul",
            y,
            &[self, other],
            move |g, needs| {
                let ga = if needs[0] {
                    Some(unbroadcast(&g.matmul(&b.transpose(-1, -2)?)?, a.shape())?)
                } else {
                    None
                };
                let gb = if needs[1] {
                    Some(unbroadcast(&a.transpose(-1, -2)?.matmul(g)?, b.shape())?)
                } else {
                    None
                };
                Ok(vec![ga, gb])
            },
        ))
    }
}
