//! NoMaD (Sridhar et al. 2024, "NoMaD: Goal Masked Diffusion Policies for Navigation and
//! Exploration"): ViNT's encoder whose goal token is masked for half the training samples
//! (so one model both explores and reaches goals), the output tokens averaged (over the
//! unmasked ones) into a context vector, a distance head on it, and a diffusion policy: a
//! 1-D conditional U-Net that denoises the whole sequence of P waypoint steps, trained as
//! DDPM with the squared-cosine schedule and sampled in K = 10 steps.
//!
//! The denoised quantity is the P steps (x, y between consecutive waypoints) divided by
//! `step_unit_m`, so they lie within the [-1, 1] that sampling clips to (a step of 0.5 m at
//! 4 Hz is 2 m/s); the path is their running sum. NoMaD plans positions only, no heading.
//!
//! **How it is scored.** `sample` draws `samples` paths (default 8) per input, each from its
//! own noise (seeded, so evaluation repeats exactly). ADE, FDE and AOE are computed on the
//! mean of the samples' waypoints (`nomad` in the tables), and on the sample closest to the
//! truth by ADE beside it (`nomad (best of 8)`: an oracle choice no deployed robot can make,
//! reported as the multimodal models' papers do).
//!
//! B batch, T frames, P waypoints, D token width, S samples.

use super::config::{BaselineConfig, DiffusionSpec};
use super::diffusion::Ddpm;
use super::unet1d::ConditionalUnet1d;
use super::vint::ContextEncoder;
use super::waypoints::{distance_target, running_sum_matrix};
use crate::model::loss::mse;
use humain_autograd::{no_grad, Var};
use humain_nn::{Activation, Init, Mlp, Module, Visitor};
use humain_tensor::{Error, Result, Rng, Tensor};

pub struct Nomad {
    pub config: BaselineConfig,
    pub context: ContextEncoder,
    /// D -> D / 4 -> 1: frames to the goal / P.
    pub distance: Mlp,
    /// 2 channels (x, y steps) over P positions.
    pub unet: ConditionalUnet1d,
    pub ddpm: Ddpm,
}

impl Nomad {
    pub fn new(c: &BaselineConfig, init: &mut Init) -> Result<Nomad> {
        let s = Self::spec_of(c)?;
        Ok(Nomad {
            config: c.clone(),
            context: ContextEncoder::new(c, init)?,
            distance: Mlp::new(&[c.dim, (c.dim / 4).max(1), 1], Activation::Relu, init),
            unet: ConditionalUnet1d::new(2, c.dim, s, init)?,
            ddpm: Ddpm::squared_cosine(s.steps),
        })
    }

    fn spec_of(c: &BaselineConfig) -> Result<&DiffusionSpec> {
        c.diffusion
            .as_ref()
            .ok_or_else(|| Error::other("nomad", "the configuration has no diffusion settings"))
    }

    pub fn spec(&self) -> &DiffusionSpec {
        self.config.diffusion.as_ref().expect("checked in new")
    }

    /// The context [B, D]: the transformer's tokens averaged over those not masked. With
    /// `goal_masked[i]`, sample i's goal token is hidden from attention and the average.
    pub fn context(&self, images: &Var, goal_image: &Var, goal_masked: &[bool]) -> Result<Var> {
        let b = images.shape()[0];
        let n = self.config.shapes.t_obs + 1;
        let dt = images.dtype();
        let any = goal_masked.iter().any(|&m| m);
        let mut pad = vec![0.0; b * n];
        for (i, &m) in goal_masked.iter().enumerate() {
            pad[i * n + n - 1] = m as u8 as f64;
        }
        let pad = Tensor::from_f64s(&pad, &[b, n], dt)?;
        let tokens = self
            .context
            .forward(images, goal_image, any.then_some(&pad))?;
        let keep = Tensor::full(&[b, n], 1.0, dt).sub(&pad)?;
        let count = keep.sum(&[1], true)?.unsqueeze(-1)?;
        tokens
            .mul_const(&keep.unsqueeze(-1)?)?
            .sum(&[1], false)?
            .div(&Var::constant(count.reshape(&[b, 1])?))
    }

    /// The training losses of a batch: (diffusion, distance). Each sample's goal is masked
    /// with probability `goal_mask_prob`, and gets one random step t and noise, all drawn
    /// from `rng`. The distance loss counts only samples whose goal was seen.
    pub fn losses(
        &self,
        images: &Var,
        goal_image: &Var,
        future: &Tensor,
        goal_steps: &[usize],
        rng: &mut Rng,
    ) -> Result<(Var, Var)> {
        let s = self.spec();
        let (b, p, dt) = (future.shape()[0], future.shape()[1], future.dtype());
        let masked: Vec<bool> = (0..b).map(|_| rng.uniform() < s.goal_mask_prob).collect();
        let ctx = self.context(images, goal_image, &masked)?;
        // Clean steps [B, 2, P] in step units.
        let x0 = path_to_steps(future)?
            .mul_scalar(1.0 / self.config.step_unit_m)?
            .permute(&[0, 2, 1])?
            .contiguous();
        let noise = rng.normal_tensor(&[b, 2, p], 0.0, 1.0, dt);
        let t: Vec<usize> = (0..b)
            .map(|_| (rng.next_u64() % s.steps as u64) as usize)
            .collect();
        let xt = self.ddpm.add_noise(&x0, &noise, &t)?;
        let tf: Vec<f64> = t.iter().map(|&v| v as f64).collect();
        let eps = self.unet.forward(&Var::constant(xt), &tf, &ctx)?;
        let diffusion = mse(&eps, &Var::constant(noise))?;
        // Distance: MSE over the samples that saw their goal (0 if none did).
        let seen: Vec<f64> = masked.iter().map(|&m| (!m) as u8 as f64).collect();
        let n_seen = seen.iter().sum::<f64>();
        let w = Tensor::from_f64s(&seen, &[b, 1], dt)?;
        let d = self.distance.forward(&ctx)?;
        let target = Var::constant(distance_target(goal_steps, p, dt)?);
        let distance = d
            .sub(&target)?
            .square()?
            .mul_const(&w)?
            .sum_all()?
            .mul_scalar(1.0 / n_seen.max(1.0))?;
        Ok((diffusion, distance))
    }

    /// `samples` paths per input, [S, B, P, 2] in metres, from the full K-step reverse
    /// process (no graph). The noise comes from `seed`, so the same call repeats exactly.
    pub fn sample(&self, images: &Var, goal_image: &Var, seed: u64) -> Result<Tensor> {
        no_grad(|| {
            let s = self.spec();
            let (b, p, d) = (
                images.shape()[0],
                self.config.shapes.t_pred,
                self.config.dim,
            );
            let n = s.samples * b;
            let ctx = self.context(images, goal_image, &vec![false; b])?.value();
            // [S, B, D] -> [S B, D]: sample k of input i is row k B + i.
            let ctx = Var::constant(
                ctx.unsqueeze(0)?
                    .expand(&[s.samples, b, d])?
                    .contiguous()
                    .reshape(&[n, d])?,
            );
            let mut rng = Rng::new(seed ^ 0x00D1_FF05);
            let dt = images.dtype();
            let mut x = rng.normal_tensor(&[n, 2, p], 0.0, 1.0, dt);
            for t in (0..s.steps).rev() {
                let eps = self
                    .unet
                    .forward(&Var::constant(x.clone()), &vec![t as f64; n], &ctx)?
                    .value();
                let z = (t > 0).then(|| rng.normal_tensor(&[n, 2, p], 0.0, 1.0, dt));
                x = self.ddpm.step(&x, &eps, t, z.as_ref())?;
            }
            // [S B, 2, P] -> steps [S B, P, 2] in metres -> the path.
            let steps = x
                .permute(&[0, 2, 1])?
                .contiguous()
                .mul_scalar(self.config.step_unit_m)?;
            running_sum_matrix(p, dt)?
                .matmul(&steps)?
                .reshape(&[s.samples, b, p, 2])
        })
    }
}

/// Positions [B, P, 2] -> the steps between consecutive ones (the first from the origin).
pub fn path_to_steps(path: &Tensor) -> Result<Tensor> {
    let (b, p) = (path.shape()[0], path.shape()[1]);
    let prev = Tensor::concat(
        &[
            &Tensor::zeros(&[b, 1, 2], path.dtype()),
            &path.narrow(1, 0, p - 1)?,
        ],
        1,
    )?;
    path.sub(&prev)
}

impl Module for Nomad {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.child("context", &self.context);
        v.child("distance", &self.distance);
        v.child("unet", &self.unet);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_and_paths_are_inverse() {
        let path = Tensor::from_vec(vec![0.3f64, 0.0, 0.7, 0.1, 1.0, 0.3], &[1, 3, 2]).unwrap();
        let steps = path_to_steps(&path).unwrap();
        let back = running_sum_matrix(3, humain_tensor::DType::F64)
            .unwrap()
            .matmul(&steps)
            .unwrap();
        for (a, b) in back.to_vec_f64().iter().zip(path.to_vec_f64()) {
            assert!((a - b).abs() < 1e-12);
        }
    }
}
