//! The forecast's Gaussian mixture: its negative log-likelihood (the training loss), and
//! the plain per-human forecasts the planner and the metrics read.
//!
//! A mode is a whole trajectory: mode k's likelihood of a human's future is the product,
//! over the human's known future steps, of axis-aligned Gaussians N(x_t; mu_kt, sigma_kt);
//! the mixture's is sum_k pi_k of that. The loss is minus its log, summed over the humans
//! with a known future and divided by their known steps (nats per human step, positions
//! in metres). Training uses MultiPath's closest-mode loss instead (`closest_mode_loss`).
//!
//! B batch, M humans, K modes, P steps.

use super::predictor::HstForecast;
use crate::mpc::HumanForecast;
use humain_autograd::Var;
use humain_tensor::{Result, Tensor};

const HALF_LN_TAU: f64 = 0.918_938_533_204_672_7; // ln(2 pi) / 2

/// Per human and mode, the log-likelihood of the known future steps [B, M, K]; which
/// humans have any known step (0 / 1) [B, M]; and how many known steps there are.
fn mode_log_likelihoods(
    f: &HstForecast,
    future: &Tensor,
    mask: &Tensor,
    tracked: &Tensor,
) -> Result<(Var, Tensor, Tensor, f64)> {
    let s = future.shape().to_vec();
    let (n, m, p) = (s[0], s[1], s[2]);
    let steps = known_steps(mask, tracked)?;
    let mask = mask.mul(&tracked.reshape(&[n, m, 1])?)?;
    let truth = Var::constant(future.reshape(&[n, m, 1, p, 2])?);
    let z = truth.sub(&f.mean)?.mul(&f.log_sigma.neg()?.exp()?)?;
    // log N per axis: -z^2 / 2 - log sigma - ln(2 pi) / 2.
    let log_n = z
        .square()?
        .mul_scalar(-0.5)?
        .sub(&f.log_sigma)?
        .add_scalar(-HALF_LN_TAU)?;
    let per_mode = log_n
        .mul_const(&mask.reshape(&[n, m, 1, p, 1])?)?
        .sum(&[3, 4], false)?; // [B, M, K]
    let counts = mask.sum(&[2], false)?; // [B, M]
    let known: Vec<f64> = counts
        .to_vec_f64()
        .iter()
        .map(|&c| (c > 0.0) as u8 as f64)
        .collect();
    let known = Tensor::from_f64s(&known, &[n, m], counts.dtype())?;
    Ok((per_mode, known, mask, steps))
}

/// The known future steps of the tracked humans: what `mixture_nll` divides by.
pub fn known_steps(mask: &Tensor, tracked: &Tensor) -> Result<f64> {
    let s = mask.shape();
    mask.mul(&tracked.reshape(&[s[0], s[1], 1])?)?
        .sum_all()?
        .item()
}

/// The mixture NLL of the true futures [B, M, P, 2] where `mask` [B, M, P] is 1. Humans
/// the model cannot forecast (never observed: `tracked` [B, M] is 0) are left out too.
pub fn mixture_nll(
    f: &HstForecast,
    future: &Tensor,
    mask: &Tensor,
    tracked: &Tensor,
) -> Result<Var> {
    let (per_mode, known, _, steps) = mode_log_likelihoods(f, future, mask, tracked)?;
    let per_human = f.log_probs.add(&per_mode)?.logsumexp(2, false)?; // [B, M]
    per_human
        .mul_const(&known)?
        .sum_all()?
        .mul_scalar(-1.0 / steps.max(1.0))
}

/// The training loss, MultiPath's (Chai et al. 2019): per human, the mode whose means are
/// closest to the true future (squared distance over the known steps) is the target of the
/// mode classifier and the only mode fitted: -log pi_k* - log N(future; mode k*), over the
/// known steps as `mixture_nll`. Trained on the mixture NLL alone, the modes spread to
/// cover the futures (minADE 0.47 against constant velocity's 0.72 m on the validation
/// set) while the most likely mode stayed a broad one no better than constant velocity
/// (0.73 m); the hard assignment makes the classifier pick the mode that fits.
pub fn closest_mode_loss(
    f: &HstForecast,
    future: &Tensor,
    mask: &Tensor,
    tracked: &Tensor,
) -> Result<Var> {
    let (per_mode, known, mask, steps) = mode_log_likelihoods(f, future, mask, tracked)?;
    let s = f.mean.shape().to_vec();
    let (n, m, k, p) = (s[0], s[1], s[2], s[3]);
    let (mean, y, mk) = (
        f.mean.value().to_vec_f64(),
        future.to_vec_f64(),
        mask.to_vec_f64(),
    );
    let mut target = vec![0.0f64; n * m * k];
    for i in 0..n * m {
        let dist = |mode: usize| -> f64 {
            (0..p)
                .filter(|&j| mk[i * p + j] != 0.0)
                .map(|j| {
                    let o = ((i * k + mode) * p + j) * 2;
                    (mean[o] - y[(i * p + j) * 2]).powi(2)
                        + (mean[o + 1] - y[(i * p + j) * 2 + 1]).powi(2)
                })
                .sum()
        };
        let best = (0..k)
            .min_by(|&a, &b| dist(a).total_cmp(&dist(b)))
            .unwrap_or(0);
        target[i * k + best] = 1.0;
    }
    let target = Tensor::from_f64s(&target, &[n, m, k], known.dtype())?;
    let chosen = f
        .log_probs
        .add(&per_mode)?
        .mul_const(&target)?
        .sum(&[2], false)?; // [B, M]
    chosen
        .mul_const(&known)?
        .sum_all()?
        .mul_scalar(-1.0 / steps.max(1.0))
}

/// The forecasts of a batch, per sample and human: None for a human never observed.
pub fn human_forecasts(f: &HstForecast, tracked: &Tensor) -> Vec<Vec<Option<HumanForecast>>> {
    let s = f.mean.shape().to_vec();
    let (n, m, k, p) = (s[0], s[1], s[2], s[3]);
    let (lp, mean, ls) = (
        f.log_probs.value().to_vec_f64(),
        f.mean.value().to_vec_f64(),
        f.log_sigma.value().to_vec_f64(),
    );
    let tracked = tracked.to_vec_f64();
    let a = tracked.len() / n.max(1); // 1 + M (robot first) or M
    let offset = a - m;
    (0..n)
        .map(|i| {
            (0..m)
                .map(|h| {
                    if tracked[i * a + offset + h] == 0.0 {
                        return None;
                    }
                    let at = |mode: usize, j: usize| (((i * m + h) * k + mode) * p + j) * 2;
                    Some(HumanForecast {
                        probs: (0..k)
                            .map(|mode| lp[(i * m + h) * k + mode].exp())
                            .collect(),
                        means: (0..k)
                            .map(|mode| {
                                (0..p)
                                    .map(|j| [mean[at(mode, j)], mean[at(mode, j) + 1]])
                                    .collect()
                            })
                            .collect(),
                        sigmas: (0..k)
                            .map(|mode| {
                                (0..p)
                                    .map(|j| (0.5 * (ls[at(mode, j)] + ls[at(mode, j) + 1])).exp())
                                    .collect()
                            })
                            .collect(),
                    })
                })
                .collect()
        })
        .collect()
}
