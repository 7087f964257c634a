//! Initialisers matching PyTorch's defaults, drawn from the seeded generator in [`Init`].
//!
//! - Linear and Conv2d weights: `kaiming_uniform_(w, a = sqrt(5))`. With gain
//!   sqrt(2 / (1 + a^2)) = sqrt(1/3) the bound gain * sqrt(3 / fan_in) is 1 / sqrt(fan_in).
//! - Their biases: uniform(-1 / sqrt(fan_in), 1 / sqrt(fan_in)).
//! - Embedding: normal(0, 1). Norm layers: weight ones, bias zeros.
//! - ViT tokens (class, register, position): `trunc_normal_(std = 0.02)`, which in PyTorch
//!   truncates at the absolute bounds [-2, 2] (so, at std 0.02, practically never).

use crate::module::Init;
use humain_tensor::Tensor;

/// fan_in of a weight in PyTorch layout: shape[1] * prod(shape[2..]) ([out, in, kh, kw]).
pub fn fan_in(shape: &[usize]) -> usize {
    match shape.len() {
        0 => 1,
        1 => shape[0],
        _ => shape[1] * shape[2..].iter().product::<usize>(),
    }
}

impl Init {
    pub fn uniform(&mut self, shape: &[usize], lo: f64, hi: f64) -> Tensor {
        self.rng.uniform_tensor(shape, lo, hi, self.dtype)
    }
    pub fn normal(&mut self, shape: &[usize], mean: f64, std: f64) -> Tensor {
        self.rng.normal_tensor(shape, mean, std, self.dtype)
    }
    /// PyTorch's `kaiming_uniform_(w, a)` with the leaky-ReLU gain, fan_in mode.
    pub fn kaiming_uniform(&mut self, shape: &[usize], a: f64) -> Tensor {
        let gain = (2.0 / (1.0 + a * a)).sqrt();
        let bound = gain * (3.0 / fan_in(shape).max(1) as f64).sqrt();
        self.uniform(shape, -bound, bound)
    }
    /// The default Linear / Conv weight init (a = sqrt(5): uniform +-1/sqrt(fan_in)).
    pub fn default_weight(&mut self, shape: &[usize]) -> Tensor {
        self.kaiming_uniform(shape, 5f64.sqrt())
    }
    /// The default Linear / Conv bias init, given the weight's fan_in.
    pub fn default_bias(&mut self, n: usize, fan_in: usize) -> Tensor {
        let b = 1.0 / (fan_in.max(1) as f64).sqrt();
        self.uniform(&[n], -b, b)
    }
    /// normal(mean, std) restricted to [lo, hi] by rejection (PyTorch's `trunc_normal_`
    /// takes absolute bounds, default [-2, 2]).
    pub fn trunc_normal(
        &mut self,
        shape: &[usize],
        mean: f64,
        std: f64,
        lo: f64,
        hi: f64,
    ) -> Tensor {
        let n: usize = shape.iter().product();
        let mut v = Vec::with_capacity(n);
        for _ in 0..n {
            // A bound that excludes (almost) everything still terminates: clamp after 64 tries.
            let mut x = mean + std * self.rng.normal();
            let mut tries = 1;
            while !(lo..=hi).contains(&x) && tries < 64 {
                x = mean + std * self.rng.normal();
                tries += 1;
            }
            v.push(x.clamp(lo, hi));
        }
        Tensor::from_f64s(&v, shape, self.dtype).expect("sizes agree")
    }
}
