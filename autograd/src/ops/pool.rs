//! Pooling: max (gradient to the chosen element), average (spread over the window), and
//! global average (a mean, so composed).

use crate::Var;
use humain_tensor::ops::pool::backward as bw;
use humain_tensor::{Pool2d, Result};

impl Var {
    pub fn max_pool2d(&self, p: &Pool2d) -> Result<Var> {
        let x = self.value();
        let (y, arg) = x.max_pool2d(p)?;
        let shape = x.shape().to_vec();
        Ok(Var::from_op("max_pool2d", y, &[self], move |g, _| {
            Ok(vec![Some(bw::max_pool2d(g, &arg, &shape)?)])
        }))
    }
    pub fn avg_pool2d(&self, p: &Pool2d) -> Result<Var> {
        let x = self.value();
        let y = x.avg_pool2d(p)?;
        let (shape, p) = (x.shape().to_vec(), *p);
        Ok(Var::from_op("avg_pool2d", y, &[self], move |g, _| {
            Ok(vec![Some(bw::avg_pool2d(g, &p, &shape)?)])
        }))
    }
    /// [B, C, H, W] -> [B, C].
    pub fn global_avg_pool2d(&self) -> Result<Var> {
        self.value().global_avg_pool2d()?; // shape check with a clear error
        self.mean(&[2, 3], false)
    }
}
