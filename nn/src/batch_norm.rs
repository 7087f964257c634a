//! BatchNorm2d over [B, C, H, W], per channel C.
//!
//! Train mode: normalise with the batch's mean and biased variance (over B, H, W), and
//! update running_mean / running_var with momentum m using the *unbiased* variance
//! (n / (n - 1), n = B H W), as PyTorch; num_batches_tracked counts the updates.
//! Eval mode: normalise with the running statistics (an affine map per channel).

use crate::module::{Init, Mode, Module, Visitor};
use humain_autograd::{no_grad, Var};
use humain_tensor::{Error, Result, Tensor};

pub struct BatchNorm2d {
    pub weight: Var,
    pub bias: Var,
    pub running_mean: Var,
    pub running_var: Var,
    /// A float here (the engine has no integer dtype); checkpoints store it as I64.
    pub num_batches_tracked: Var,
    pub eps: f64,
    pub momentum: f64,
    pub mode: Mode,
}

impl BatchNorm2d {
    pub fn new(c: usize, init: &Init) -> BatchNorm2d {
        BatchNorm2d {
            weight: Var::parameter(init.ones(&[c])),
            bias: Var::parameter(init.zeros(&[c])),
            running_mean: Var::constant(init.zeros(&[c])),
            running_var: Var::constant(init.ones(&[c])),
            num_batches_tracked: Var::constant(Tensor::zeros(&[], init.dtype)),
            eps: 1e-5,
            momentum: 0.1,
            mode: Mode::default(),
        }
    }
    pub fn channels(&self) -> usize {
        self.weight.shape()[0]
    }
    pub fn forward(&self, x: &Var) -> Result<Var> {
        let c = self.channels();
        if x.rank() != 4 || x.shape()[1] != c {
            return Err(Error::shape(
                "batch_norm2d",
                &[x.shape(), self.weight.shape()],
                "input must be [B, C, H, W] with C channels",
            ));
        }
        let per_ch = [1, c, 1, 1];
        let (w, b) = (self.weight.reshape(&per_ch)?, self.bias.reshape(&per_ch)?);
        if !self.mode.is_training() {
            // scale = w / sqrt(rv + eps), shift = b - rm * scale
            let rstd = self.running_var.value().add_scalar(self.eps)?.powf(-0.5)?;
            let scale = w.mul(&Var::constant(rstd.reshape(&per_ch)?))?;
            let shift =
                b.sub(&scale.mul(&Var::constant(self.running_mean.value().reshape(&per_ch)?))?)?;
            return x.mul(&scale)?.add(&shift);
        }
        let n = x.numel() / c;
        if n < 2 {
            return Err(Error::shape(
                "batch_norm2d",
                &[x.shape()],
                "train mode needs more than one value per channel",
            ));
        }
        let mean = x.mean(&[0, 2, 3], true)?; // [1, C, 1, 1]
        let xc = x.sub(&mean)?;
        let var = xc.square()?.mean(&[0, 2, 3], true)?; // biased
        let rstd = var.add_scalar(self.eps)?.powf(-0.5)?;
        let y = xc.mul(&rstd.mul(&w)?)?.add(&b)?;
        no_grad(|| -> Result<()> {
            let m = self.momentum;
            let bm = mean.value().reshape(&[c])?;
            let bv = var
                .value()
                .reshape(&[c])?
                .mul_scalar(n as f64 / (n - 1) as f64)?;
            let rm = self
                .running_mean
                .value()
                .mul_scalar(1.0 - m)?
                .add(&bm.mul_scalar(m)?)?;
            let rv = self
                .running_var
                .value()
                .mul_scalar(1.0 - m)?
                .add(&bv.mul_scalar(m)?)?;
            self.running_mean.set_value(rm)?;
            self.running_var.set_value(rv)?;
            let t = self.num_batches_tracked.value().add_scalar(1.0)?;
            self.num_batches_tracked.set_value(t)
        })?;
        Ok(y)
    }
}

impl Module for BatchNorm2d {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.param("weight", &self.weight);
        v.param("bias", &self.bias);
        v.buffer("running_mean", &self.running_mean);
        v.buffer("running_var", &self.running_var);
        v.buffer("num_batches_tracked", &self.num_batches_tracked);
        v.mode(&self.mode);
    }
}
