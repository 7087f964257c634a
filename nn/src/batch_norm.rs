//! BatchNorm2d over [B, C, H, W], per channel C.
//!
//! Train mode: normalise with the batch's mean and biased variance (over B, H, W), and
//! update running_mean / running_var with momentum m using the *unbiased* variance
//! (n / (n - 1), n = B H W), as PyTorch; num_batches_tracked counts the updates.
//! Eval mode: normalise with the running statistics (an affine map per channel).

use crate::module::{Init, Mode, Module, Visitor};
use humain_autograd::{is_grad_enabled, no_grad, Var};
use humain_kernels::gemm::available_threads;
use humain_kernels::par::{collect_block_ranges, for_each_piece};
use humain_tensor::{with_real, Elem, Error, Result, Tensor};

/// Sums f(x) over a row with sixteen independent accumulators in the row's dtype (a
/// register of f32 lanes; one accumulator would chain every add on the previous one),
/// returned in f64. A row is one image's channel plane (at most a few thousand values: a
/// few hundred adds per lane), and the rows of a channel are summed in f64, so f32 keeps
/// about 1e-6 relative error; f64 lanes, as before, halved the vector width and cost a
/// conversion per element.
#[inline(always)]
fn lane_sum<T: Elem>(row: &[T], f: impl Fn(T) -> T) -> f64 {
    let mut acc = [T::zero(); 16];
    let mut chunks = row.chunks_exact(16);
    for c in &mut chunks {
        for (a, &v) in acc.iter_mut().zip(c) {
            *a += f(v);
        }
    }
    let tail: f64 = chunks.remainder().iter().map(|&v| f(v).to_f64()).sum();
    acc.iter().map(|a| a.to_f64()).sum::<f64>() + tail
}

// Threads: the statistics and gradient sums are split by channel (each channel's sums run
// in one fixed order on one thread), the elementwise passes by image; so every result is
// independent of the split.

/// Channel ci's B rows of S values in x [B, C, S].
fn channel_rows<T>(x: &[T], c: usize, s: usize, ci: usize) -> impl Iterator<Item = &[T]> {
    x.chunks_exact(c * s)
        .map(move |img| &img[ci * s..(ci + 1) * s])
}

/// f(ci) for every channel, split across the pool.
fn per_channel<R: Copy + Send + Default>(c: usize, f: impl Fn(usize) -> R + Sync) -> Vec<R> {
    let mut out = vec![R::default(); c];
    for_each_piece(&mut out, 1, |start, piece| {
        for (i, o) in piece.iter_mut().enumerate() {
            *o = f(start + i);
        }
    });
    out
}

/// Per-channel mean and biased variance of x [B, C, S] (S = H W), two passes per channel
/// (the second while the channel is still in cache).
fn channel_stats<T: Elem>(x: &[T], b: usize, c: usize, s: usize) -> (Vec<f64>, Vec<f64>) {
    let n = (b * s) as f64;
    let stats = per_channel(c, |ci| {
        let mean = channel_rows(x, c, s, ci)
            .map(|r| lane_sum(r, |v| v))
            .sum::<f64>()
            / n;
        let m = T::from_f64(mean);
        let var = channel_rows(x, c, s, ci)
            .map(|r| lane_sum(r, |v| (v - m) * (v - m)))
            .sum::<f64>()
            / n;
        (mean, var)
    });
    stats.into_iter().unzip()
}

/// out[b, c, :] = f(c, x[b, c, :], g[b, c, :], out) for every image and channel, split by
/// image across the pool, into a fresh Vec.
fn per_row<T: Elem>(
    x: &[T],
    g: &[T],
    c: usize,
    s: usize,
    f: impl Fn(usize, &[T], &[T], &mut [std::mem::MaybeUninit<T>]) + Sync,
) -> Vec<T> {
    let b = x.len() / (c * s).max(1);
    if c * s == 0 {
        return Vec::new();
    }
    collect_block_ranges(b, c * s, 4 * available_threads(), |first, run| {
        for (i, img) in run.chunks_exact_mut(c * s).enumerate() {
            let o = (first + i) * c * s;
            for (ci, out) in img.chunks_exact_mut(s.max(1)).enumerate().take(c) {
                let r = o + ci * s..o + (ci + 1) * s;
                f(ci, &x[r.clone()], &g[r], out);
            }
        }
    })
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
    let [_, c, s] = dims;
    per_row(x, x, c, s, |ci, xr, _, out| {
        let scale = T::from_f64(rstd[ci]) * w[ci];
        let shift = bias[ci] - T::from_f64(mean[ci]) * scale;
        for (yv, &xv) in out.iter_mut().zip(xr) {
            yv.write(xv * scale + shift);
        }
    })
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
    // sum g xhat = rstd * sum g (x - mean): rstd applied once per channel, not per element.
    // Per row in the dtype's lanes, rows summed in f64, as in `lane_sum`.
    let sums = per_channel(c, |ci| {
        let mu = T::from_f64(mean[ci]);
        let (mut sg, mut sgx) = (0.0, 0.0);
        for (xr, gr) in channel_rows(x, c, s, ci).zip(channel_rows(g, c, s, ci)) {
            let (mut a0, mut a1) = ([T::zero(); 16], [T::zero(); 16]);
            let (mut xc, mut gc) = (xr.chunks_exact(16), gr.chunks_exact(16));
            for (xs, gs) in (&mut xc).zip(&mut gc) {
                for i in 0..16 {
                    a0[i] += gs[i];
                    a1[i] += gs[i] * (xs[i] - mu);
                }
            }
            for (&xv, &gv) in xc.remainder().iter().zip(gc.remainder()) {
                sg += gv.to_f64();
                sgx += (gv * (xv - mu)).to_f64();
            }
            sg += a0.iter().map(|a| a.to_f64()).sum::<f64>();
            sgx += a1.iter().map(|a| a.to_f64()).sum::<f64>();
        }
        (sg, sgx * rstd[ci])
    });
    let (sg, sgx): (Vec<f64>, Vec<f64>) = sums.into_iter().unzip();
    let dx = per_row(x, g, c, s, |ci, xr, gr, out| {
        let k = w[ci].to_f64() * rstd[ci] / n;
        let (a, m, r) = (
            T::from_f64(k * n),
            T::from_f64(mean[ci]),
            T::from_f64(rstd[ci]),
        );
        let (c0, c1) = (T::from_f64(k * sg[ci]), T::from_f64(k * sgx[ci]));
        for ((d, &xv), &gv) in out.iter_mut().zip(xr).zip(gr) {
            d.write(a * gv - c0 - (xv - m) * r * c1);
        }
    });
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

/// y = x * scale + shift per channel of [B, C, S] values, then `+ residual` (same shape)
/// and `max(0, .)` when asked: BatchNorm's eval affine with what follows it in a ResNet
/// block, in one pass. The roundings are those of the separate ops (product, sum, sum).
fn affine_per_channel<T: Elem>(
    x: &[T],
    c: usize,
    s: usize,
    scale: &[f64],
    shift: &[f64],
    residual: Option<&[T]>,
    relu: bool,
) -> Vec<T> {
    let mut y = vec![T::zero(); x.len()];
    for (i, (yr, xr)) in y.chunks_mut(s).zip(x.chunks(s)).enumerate() {
        let (k, d) = (T::from_f64(scale[i % c]), T::from_f64(shift[i % c]));
        match residual {
            Some(r) => {
                for ((o, &v), &r) in yr.iter_mut().zip(xr).zip(&r[i * s..(i + 1) * s]) {
                    *o = (v * k + d) + r;
                }
            }
            None => {
                for (o, &v) in yr.iter_mut().zip(xr) {
                    *o = v * k + d;
                }
            }
        }
        if relu {
            for o in yr.iter_mut() {
                // As `relu` does it (NaN and -0 become 0).
                *o = if *o > T::zero() { *o } else { T::zero() };
            }
        }
    }
    y
}

impl BatchNorm2d {
    /// Eval mode without a graph: y = x * scale + shift, scale = w / sqrt(rv + eps),
    /// shift = b - rm * scale, per channel.
    fn eval_no_grad(&self, x: &Var) -> Result<Var> {
        self.eval_no_grad_then(x, None, false)
    }

    /// `relu(bn(x) + residual)`, the residual and the ReLU each optional: what closes a
    /// ResNet block. In eval mode without a graph it is one pass over x (inference of the
    /// student CNN: three passes and two allocations fewer per block); otherwise the ops
    /// composed, so training and gradients are those of `forward`, `add` and `relu`.
    pub fn forward_then(&self, x: &Var, residual: Option<&Var>, relu: bool) -> Result<Var> {
        // One pass when the residual lines up with x element for element; a broadcast
        // residual, another dtype or a wrong shape go through the ops (and their errors).
        let aligned = residual.is_none_or(|r| r.shape() == x.shape() && r.dtype() == x.dtype());
        let shaped = x.rank() == 4 && x.shape()[1] == self.channels();
        if !self.mode.is_training() && !is_grad_enabled() && aligned && shaped {
            return self.eval_no_grad_then(x, residual, relu);
        }
        let mut y = self.forward(x)?;
        if let Some(r) = residual {
            y = y.add(r)?;
        }
        if relu {
            y = y.relu()?;
        }
        Ok(y)
    }

    /// `relu(bn(conv(x)) + residual)` (residual and ReLU optional): in eval mode without a
    /// graph, for an f32 convolution without bias, the BatchNorm is applied as the
    /// convolution writes its output (`Tensor::conv2d_then`), bit for bit what
    /// [`forward_then`](Self::forward_then) gives on the convolution's output; otherwise
    /// exactly that composition.
    pub fn conv_then(
        &self,
        conv: &crate::conv::Conv2d,
        x: &Var,
        residual: Option<&Var>,
        relu: bool,
    ) -> Result<Var> {
        let f32s = x.dtype() == humain_tensor::DType::F32
            && conv.weight.dtype() == humain_tensor::DType::F32
            && residual.is_none_or(|r| r.dtype() == humain_tensor::DType::F32);
        let plain = conv.bias.is_none() && conv.weight.shape()[0] == self.channels();
        if self.mode.is_training() || is_grad_enabled() || !f32s || !plain {
            return self.forward_then(&conv.forward(x)?, residual, relu);
        }
        let (scale, shift) = self.eval_affine();
        let (scale, shift): (Vec<f32>, Vec<f32>) = (
            scale.iter().map(|&v| v as f32).collect(),
            shift.iter().map(|&v| v as f32).collect(),
        );
        let xv = x.value();
        let res = residual.map(|r| r.value());
        // A residual of another shape than the output goes through the ops (broadcast or
        // the ops' own error), as do sizes that do not make a convolution.
        let y =
            humain_tensor::ops::conv::ConvShape::new(xv.shape(), conv.weight.shape(), &conv.params);
        let fits = |r: &Tensor| {
            y.as_ref()
                .is_ok_and(|y| r.shape() == [y.b, y.o, y.oh, y.ow])
        };
        if y.is_err() || res.as_ref().is_some_and(|r| !fits(r)) {
            return self.forward_then(&conv.forward(x)?, residual, relu);
        }
        let res_vals = res
            .as_ref()
            .map(|r| r.values::<f32>("batch_norm2d"))
            .transpose()?;
        let epi = humain_tensor::ConvEpilogue {
            scale: &scale,
            shift: &shift,
            residual: res_vals.as_deref(),
            relu,
        };
        Ok(Var::constant(xv.conv2d_then(
            &conv.weight.value(),
            &conv.params,
            &epi,
            Some(&conv.prepared),
        )?))
    }

    /// The eval-mode map y = x * scale + shift per channel: scale = w / sqrt(rv + eps),
    /// shift = b - rm * scale.
    fn eval_affine(&self) -> (Vec<f64>, Vec<f64>) {
        let c = self.channels();
        let f = |v: &Var| v.value().to_vec_f64();
        let (w, b, rm, rv) = (
            f(&self.weight),
            f(&self.bias),
            f(&self.running_mean),
            f(&self.running_var),
        );
        let scale: Vec<f64> = (0..c).map(|i| w[i] / (rv[i] + self.eps).sqrt()).collect();
        let shift: Vec<f64> = (0..c).map(|i| b[i] - rm[i] * scale[i]).collect();
        (scale, shift)
    }

    fn eval_no_grad_then(&self, x: &Var, residual: Option<&Var>, relu: bool) -> Result<Var> {
        let xv = x.value().contiguous();
        let sh = xv.shape().to_vec();
        let (c, s) = (sh[1], sh[2] * sh[3]);
        let (scale, shift) = self.eval_affine();
        let y = with_real!(xv.dtype(), "batch_norm2d", T => {
            let xs = xv.values::<T>("batch_norm2d")?;
            let res = residual.map(|r| r.value());
            let rs = res.as_ref().map(|r| r.values::<T>("batch_norm2d")).transpose()?;
            let y = affine_per_channel(&xs, c, s, &scale, &shift, rs.as_deref(), relu);
            Tensor::from_vec(y, &sh)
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
