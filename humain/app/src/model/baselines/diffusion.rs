//! DDPM (Ho et al. 2020) with the squared-cosine noise schedule (Nichol & Dhariwal 2021,
//! diffusers' `squaredcos_cap_v2`), as NoMaD trains and samples: K steps, the network
//! predicts the noise, the clean sample's estimate is clipped to [-1, 1].
//!
//! Forward process: x_t = sqrt(abar_t) x_0 + sqrt(1 - abar_t) eps, t in 0..K.
//! One reverse step: x0_hat = clip((x_t - sqrt(1 - abar_t) eps_hat) / sqrt(abar_t)), then
//! x_{t-1} = c0 x0_hat + c1 x_t + sigma_t z, with the posterior's
//! c0 = sqrt(abar_{t-1}) beta_t / (1 - abar_t), c1 = sqrt(alpha_t) (1 - abar_{t-1}) / (1 - abar_t),
//! sigma_t^2 = beta_t (1 - abar_{t-1}) / (1 - abar_t), and no noise at t = 0.

use humain_tensor::{Result, Tensor, Unary};

pub struct Ddpm {
    pub betas: Vec<f64>,
    /// abar_t = prod_{s <= t} (1 - beta_s).
    pub alpha_bar: Vec<f64>,
}

impl Ddpm {
    /// beta_t = min(1 - abar(t + 1) / abar(t), 0.999) for abar(s) = cos^2((s / K + 0.008)
    /// / 1.008 * pi / 2).
    pub fn squared_cosine(k: usize) -> Ddpm {
        let abar = |s: f64| {
            ((s / k as f64 + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2)
                .cos()
                .powi(2)
        };
        let betas: Vec<f64> = (0..k)
            .map(|t| (1.0 - abar(t as f64 + 1.0) / abar(t as f64)).min(0.999))
            .collect();
        let mut alpha_bar = Vec::with_capacity(k);
        let mut acc = 1.0;
        for b in &betas {
            acc *= 1.0 - b;
            alpha_bar.push(acc);
        }
        Ddpm { betas, alpha_bar }
    }

    pub fn steps(&self) -> usize {
        self.betas.len()
    }

    /// x_t for clean samples x0 [N, ...], noise like it and one step t per sample.
    pub fn add_noise(&self, x0: &Tensor, noise: &Tensor, t: &[usize]) -> Result<Tensor> {
        let per = |f: &dyn Fn(f64) -> f64| -> Result<Tensor> {
            let mut shape = vec![1; x0.rank()];
            shape[0] = t.len();
            let v: Vec<f64> = t.iter().map(|&s| f(self.alpha_bar[s])).collect();
            Tensor::from_f64s(&v, &shape, x0.dtype())
        };
        x0.mul(&per(&|a| a.sqrt())?)?
            .add(&noise.mul(&per(&|a| (1.0 - a).sqrt())?)?)
    }

    /// x_{t-1} from x_t [N, ...], the predicted noise and, for t > 0, fresh noise z.
    pub fn step(
        &self,
        x_t: &Tensor,
        eps_hat: &Tensor,
        t: usize,
        z: Option<&Tensor>,
    ) -> Result<Tensor> {
        let ab = self.alpha_bar[t];
        let ab_prev = if t == 0 { 1.0 } else { self.alpha_bar[t - 1] };
        let beta = self.betas[t];
        let x0 = x_t
            .sub(&eps_hat.mul_scalar((1.0 - ab).sqrt())?)?
            .mul_scalar(1.0 / ab.sqrt())?
            .unary(Unary::Clamp(-1.0, 1.0))?;
        let c0 = ab_prev.sqrt() * beta / (1.0 - ab);
        let c1 = (1.0 - beta).sqrt() * (1.0 - ab_prev) / (1.0 - ab);
        let mean = x0.mul_scalar(c0)?.add(&x_t.mul_scalar(c1)?)?;
        match (t, z) {
            (0, _) | (_, None) => Ok(mean),
            (_, Some(z)) => {
                let var = beta * (1.0 - ab_prev) / (1.0 - ab);
                mean.add(&z.mul_scalar(var.sqrt())?)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use humain_tensor::DType;

    #[test]
    fn the_schedule_decays_to_almost_pure_noise() {
        let d = Ddpm::squared_cosine(10);
        assert_eq!(d.steps(), 10);
        assert!(d.alpha_bar.windows(2).all(|w| w[1] < w[0]));
        assert!(d.alpha_bar[0] > 0.9, "{:?}", d.alpha_bar);
        assert!(d.alpha_bar[9] < 1e-3, "{:?}", d.alpha_bar);
        assert!(d.betas.iter().all(|&b| b > 0.0 && b <= 0.999));
    }

    #[test]
    fn a_step_with_the_true_noise_recovers_the_posterior_mean_of_x0() {
        // With eps_hat the noise that made x_t, x0_hat is x0 exactly; at t = 0 the step
        // returns it (c0 = 1, c1 = 0 there).
        let d = Ddpm::squared_cosine(10);
        let x0 = Tensor::from_vec(vec![0.5f64, -0.25, 0.9, 0.0], &[2, 2]).unwrap();
        let noise = Tensor::from_vec(vec![1.0f64, -1.0, 0.3, 2.0], &[2, 2]).unwrap();
        let xt = d.add_noise(&x0, &noise, &[0, 0]).unwrap();
        let back = d.step(&xt, &noise, 0, None).unwrap().to_vec_f64();
        for (a, b) in back.iter().zip(x0.to_vec_f64()) {
            assert!((a - b).abs() < 1e-12, "{back:?}");
        }
        // At a later step the mean lies between x0 and x_t.
        let xt = d.add_noise(&x0, &noise, &[5, 5]).unwrap();
        let prev = d.step(&xt, &noise, 5, None).unwrap().to_vec_f64();
        for ((p, a), b) in prev.iter().zip(x0.to_vec_f64()).zip(xt.to_vec_f64()) {
            assert!(
                *p >= a.min(b) - 1e-12 && *p <= a.max(b) + 1e-12,
                "{p} not in [{a}, {b}]"
            );
        }
        let z = Tensor::full(&[2, 2], 1.0, DType::F64);
        assert_ne!(d.step(&xt, &noise, 5, Some(&z)).unwrap().to_vec_f64(), prev);
    }
}
