//! BatchNorm2d over [B, C, H, W], per channel C.
//!
//! Train mode: normalise with the batch's mean and biased variance (over B, H, W), and
//! update running_mean / running_var with momentum m using the *unbiased* variance
//! (n / (n - 1), n = B H W), as PyTorch; num_batches_tracked counts the updates.
//! Eval mode: normalise with the running statistics (an affine map per channel).

use crate::module::{Init, Mode, Module, Visitor};
use humain_autograd::{no_grad, Var};
use humain_tensor::{with_real, Elem, Error, Result, Tensor};

/// Per-channel mean and biased variance of x [B, C, S] (S = H W), two passes.
fn channel_stats<T: Elem>(x: &[T], b: usize, c: usize, s: usize) -> (Vec<f64>, Vec<f64>) {
    let n = (b * s) as f64;
    let (mut mean, mut var) = (vec![0.0; c], vec![0.0; c]);
    for bi in 0..b {
        for (ci, m) in mean.iter_mut().enumerate() {
            let row = &x[(bi * c + ci) * s..(bi * c + ci + 1) * s];
            *m += row.iter().map(|v| v.to_f64()).sum::<f64>();
        }
    }
    mean.iter_mut().for_each(|m| *m /= n);
    for bi in 0..b {
        for ci in 0..c {
            let row = &x[(bi * c + ci) * s..(bi * c + ci + 1) * s];
            var[ci] += row
                .iter()
                .map(|v| (v.to_f64() - mean[ci]).powi(2))
                .sum::<f64>();
        }
    }
    var.iter_mut().for_each(|v| *v /= n);
    (mean, var)
}

/// y = (x - mean) * rstd * w + b per channel (forward).
fn bn_forward<T: Elem>(
    x: &[T],
    dims: [usize; 3],
    mean: &[f64],
    rstd: &[f64],
    w: &[T],
    bias: &[T],
) -> Vec<T> {
    let [b, c, s] = dims;
    let mut y = vec![T::zero(); x.len()];
    for bi in 0..b {
        for ci in 0..c {
            let o = (bi * c + ci) * s;
            let scale = T::from_f64(rstd[ci]) * w[ci];
            let shift = bias[ci] - T::from_f64(mean[ci]) * scale;
            for (yv, &xv) in y[o..o + s].iter_mut().zip(&x[o..o + s]) {
                *yv = xv * scale + shift;
            }
        }
    }
    y
}

/// Backward of the train-mode normalisation, per channel over its n = B S values:
///   dbias = sum g;  dweight = sum g xhat;
///   dx = w rstd / n * (n g - sum g - xhat sum g xhat)
#[allow(clippy::type_complexity)]
fn bn_backward<T: Elem>(
    x: &[T],
    g: &[T],
    dims: [usize; 3],
    mean: &[f64],
    rstd: &[f64],
    w: &[T],
) -> (Vec<T>, Vec<T>, Vec<T>) {
    let [b, c, s] = dims;
    let n = (b * s) as f64;
    let (mut sg, mut sgx) = (vec![0.0; c], vec![0.0; c]);
    for bi in 0..b {
        for ci in 0..c {
            let o = (bi * c + ci) * s;
            for (&xv, &gv) in x[o..o + s].iter().zip(&g[o..o + s]) {
                let (gv, xh) = (gv.to_f64(), (xv.to_f64() - mean[ci]) * rstd[ci]);
                sg[ci] += gv;
                sgx[ci] += gv * xh;
            }
        }
    }
    let mut dx = vec![T::zero(); x.len()];
    for bi in 0..b {
        for ci in 0..c {
            let o = (bi * c + ci) * s;
            let k = w[ci].to_f64() * rstd[ci] / n;
            let (a, m, r) = (
                T::from_f64(k * n),
                T::from_f64(mean[ci]),
                T::from_f64(rstd[ci]),
            );
            let (c0, c1) = (T::from_f64(k * sg[ci]), T::from_f64(k * sgx[ci]));
            for ((d, &xv), &gv) in dx[o..o + s].iter_mut().zip(&x[o..o + s]).zip(&g[o..o + s]) {
                *d = a * gv - c0 - (xv - m) * r * c1;
            }
        }
    }
    let cast = |v: &[f64]| v.iter().map(|&u| T::from_f64(u)).collect::<Vec<T>>();
    (dx, cast(&sgx), cast(&sg))
}

/// Train-mode batch normalisation of x [B, C, H, W] with weight and bias [C], as one op
/// (statistics and normalisation in two passes, backward in two). Returns y, the batch
/// mean [C] and the biased batch variance [C]. Tested against [`batch_norm_train_composed`].
pub fn batch_norm_train(x: &Var, w: &Var, bias: &Var, eps: f64) -> Result<(Var, Tensor, Tensor)> {
    let (xv, wv, bv) = (x.value().contiguous(), w.value(), bias.value());
    let sh = xv.shape().to_vec();
    let dims = [sh[0], sh[1], sh[2] * sh[3]];
    let c = dims[1];
    let dt = xv.dtype();
    let (y, mean, var) = with_real!(dt, "batch_norm2d", T => {
        let xs = xv.values::<T>("batch_norm2d")?;
        let (mean, var) = channel_stats(&xs, dims[0], c, dims[2]);
        let rstd: Vec<f64> = var.iter().map(|v| 1.0 / (v + eps).sqrt()).collect();
        let y = bn_forward(&xs, dims, &mean, &rstd, &wv.values::<T>("batch_norm2d")?, &bv.values::<T>("batch_norm2d")?);
        Ok::<_, Error>((Tensor::from_vec(y, &sh)?, mean, var))
    })?;
    let (mean_t, var_t) = (
        Tensor::from_f64s(&mean, &[c], dt)?,
        Tensor::from_f64s(&var, &[c], dt)?,
    );
    let rstd: Vec<f64> = var.iter().map(|v| 1.0 / (v + eps).sqrt()).collect();
    let out = Var::from_op("batch_norm2d", y, &[x, w, bias], move |g, needs| {
        let g = g.contiguous();
        with_real!(dt, "batch_norm2d backward", T => {
            let (xs, gs, ws) = (xv.values::<T>("bn")?, g.values::<T>("bn")?, wv.values::<T>("bn")?);
            let (dx, dw, db) = bn_backward(&xs, &gs, dims, &mean, &rstd, &ws);
            Ok(vec![
                if needs[0] { Some(Tensor::from_vec(dx, &sh)?) } else { None },
                if needs[1] { Some(Tensor::from_vec(dw, &[c])?) } else { None },
                if needs[2] { Some(Tensor::from_vec(db, &[c])?) } else { None },
            ])
        })
    });
    Ok((out, mean_t, var_t))
}

/// The same normalisation composed from autograd ops: the definition the fused op is
/// tested against.
pub fn batch_norm_train_composed(
    x: &Var,
    w: &Var,
    bias: &Var,
    eps: f64,
) -> Result<(Var, Var, Var)> {
    let per_ch = [1, w.shape()[0], 1, 1];
    let mean = x.mean(&[0, 2, 3], true)?; // [1, C, 1, 1]
    let xc = x.sub(&mean)?;
    let var = xc.square()?.mean(&[0, 2, 3], true)?; // biased
    let rstd = var.add_scalar(eps)?.powf(-0.5)?;
    let y = xc
        .mul(&rstd.mul(&w.reshape(&per_ch)?)?)?
        .add(&bias.reshape(&per_ch)?)?;
    Ok((y, mean, var))
}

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
        if !self.mode.is_training() {
            let per_ch = [1, c, 1, 1];
            let (w, b) = (self.weight.reshape(&per_ch)?, self.bias.reshape(&per_ch)?);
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
        let (y, mean, var) = batch_norm_train(x, &self.weight, &self.bias, self.eps)?;
        no_grad(|| -> Result<()> {
            let m = self.momentum;
            let bm = mean;
            let bv = var.mul_scalar(n as f64 / (n - 1) as f64)?;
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
