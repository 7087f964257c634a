//! The sinusoidal embedding of a diffusion timestep (Vaswani et al. 2017's positions, as
//! DDPM and NoMaD embed the denoising step): for t and width D (even), with half = D / 2
//! and f_i = exp(-ln(10000) i / (half - 1)), [sin(t f_0..), cos(t f_0..)].

use humain_tensor::{DType, Error, Result, Tensor};

/// t: one timestep per sample -> [B, dim].
pub fn sinusoidal_embedding(t: &[f64], dim: usize, dtype: DType) -> Result<Tensor> {
    if dim < 4 || !dim.is_multiple_of(2) {
        return Err(Error::other(
            "sinusoidal_embedding",
            format!("the width must be even and at least 4, got {dim}"),
        ));
    }
    let half = dim / 2;
    let scale = (10_000f64).ln() / (half - 1) as f64;
    let mut v = Vec::with_capacity(t.len() * dim);
    for &ti in t {
        let freqs = (0..half).map(|i| ti * (-scale * i as f64).exp());
        let angles: Vec<f64> = freqs.collect();
        v.extend(angles.iter().map(|a| a.sin()));
        v.extend(angles.iter().map(|a| a.cos()));
    }
    Tensor::from_f64s(&v, &[t.len(), dim], dtype)
}
