//! BatchNorm2d over [B, C, H, W], per channel C.
//!
//! Train mode: normalise with the batch's mean and biased variance (over B, H, W), and
//! update running_mean / running_var with momentum m using the *unbiased* variance
//! (n / (n - 1), n = B H W), as PyTorch; num_batches_tracked counts the updates.
//! Eval mode: normalise with the running statistics (an affine map per channel).

use crate::module::{Init, Mode, Module, Visitor};
use humain_autograd::{is_grad_enabled, no_grad, Var};
use humain_tensor::{with_real, Elem, Error, Result, Tensor};

/// Sums f(x) over a row in f64 with eight independent accumulators, so the loop vectorises
/// (one accumulator would chain every add on the previous one).
#[inline(always)]
fn lane_sum<T: Elem>(row: &[T], f: impl Fn(f64) -> f64) -> f64 {
    let mut acc = [0.0f64; 8];
    let mut chunks = row.chunks_exact(8);
    for c in &mut chunks {
        for (a, &v) in acc.iter_mut().zip(c) {
            *a += f(v.to_f64());
        }
    }
    let tail: f64 = chunks.remainder().iter().map(|&v| f(v.to_f64())).sum();
    acc.iter().sum::<f64>() + tail
}

/// Per-channel mean and biased variance of x [B, C, S] (S = H W), two passes.
fn channel_stats<T: Elem>(x: &[T], b: usize, c: usize, s: usize) -> (Vec<f64>, Vec<f64>) {
    let n = (b * s) as f64;
    let (mut mean, mut var) = (vec![0.0; c], vec![0.0; c]);
    for bi in 0..b {
        for (ci, m) in mean.iter_mut().enumerate() {
            *m += lane_sum(&x[(bi * c + ci) * s..(bi * c + ci + 1) * s], |v| v);
        }
    }
    mean.iter_mut().for_each(|m| *m /= n);
    for bi in 0..b {
        for ci in 0..c {
            let mu = mean[ci];
            var[ci] += lane_sum(&x[(bi * c + ci) * s..(bi * c + ci + 1) * s], |v| {
                (v - mu) * (v - mu)
            });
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
    // sum g xhat = rstd * sum g (x - mean): rstd applied once per channel, not per element.
    for bi in 0..b {
        for ci in 0..c {
            let o = (bi * c + ci) * s;
            let (xr, gr, mu) = (&x[o..o + s], &g[o..o + s], mean[ci]);
            let mut acc = [[0.0f64; 2]; 8];
            let (mut xc, mut gc) = (xr.chunks_exact(8), gr.chunks_exact(8));
            for (xs, gs) in (&mut xc).zip(&mut gc) {
                for (a, (&xv, &gv)) in acc.iter_mut().zip(xs.iter().zip(gs)) {
                    let gv = gv.to_f64();
                    a[0] += gv;
                    a[1] += gv * (xv.to_f64() - mu);
                }
            }
            let (mut s0, mut s1) = (0.0, 0.0);
            for (&xv, &gv) in xc.remainder().iter().zip(gc.remainder()) {
                s0 += gv.to_f64();
                s1 += gv.to_f64() * (xv.to_f64() - mu);
            }
            for a in &acc {
                s0 += a[0];
                s1 += a[1];
            }
            sg[ci] += s0;
            sgx[ci] += s1;
        }
    }
    for ci in 0..c {
        sgx[ci] *= rstd[ci];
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
        if !self.mode.is_training() && !is_grad_enabled() {
            // Inference: one pass of y = x * scale + shift per channel, no graph.
            return self.eval_no_grad(x);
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

/// y = x * scale[c] + shift[c] over x [B, C, S].
fn affine_per_channel<T: Elem>(
    x: &[T],
    c: usize,
    s: usize,
    scale: &[f64],
    shift: &[f64],
) -> Vec<T> {
    let mut y = vec![T::zero(); x.len()];
    for (i, (yr, xr)) in y.chunks_mut(s).zip(x.chunks(s)).enumerate() {
        let (k, d) = (T::from_f64(scale[i % c]), T::from_f64(shift[i % c]));
        for (o, &v) in yr.iter_mut().zip(xr) {
            *o = v * k + d;
        }
    }
    y
}

impl BatchNorm2d {
    /// Eval mode without a graph: y = x * scale + shift, scale = w / sqrt(rv + eps),
    /// shift = b - rm * scale, per channel.
    fn eval_no_grad(&self, x: &Var) -> Result<Var> {
        let xv = x.value().contiguous();
        let sh = xv.shape().to_vec();
        let (c, s) = (sh[1], sh[2] * sh[3]);
        let f = |v: &Var| v.value().to_vec_f64();
        let (w, b, rm, rv) = (
            f(&self.weight),
            f(&self.bias),
            f(&self.running_mean),
            f(&self.running_var),
        );
        let scale: Vec<f64> = (0..c).map(|i| w[i] / (rv[i] + self.eps).sqrt()).collect();
        let shift: Vec<f64> = (0..c).map(|i| b[i] - rm[i] * scale[i]).collect();
        let y = with_real!(xv.dtype(), "batch_norm2d", T => {
            let xs = xv.values::<T>("batch_norm2d")?;
            Tensor::from_vec(affine_per_channel(&xs, c, s, &scale, &shift), &sh)
        })?;
        Ok(Var::constant(y))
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
