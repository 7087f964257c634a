//! HST's forecasts of a batch's people, checked finite: what HST + MPC plans around, in
//! evaluation (`eval::hst_mpc`) and on the robot (`hst_mpc_planner`).

use super::mixture::{human_forecasts, known_steps, mixture_nll};
use super::{Hst, HstInput};
use crate::model::batch::ModelBatch;
use crate::mpc::HumanForecast;
use crate::Result;
use humain_autograd::no_grad;

/// HST's forecasts of a batch's people.
pub struct BatchForecast {
    /// Per sample and human; None where never observed.
    pub people: Vec<Vec<Option<HumanForecast>>>,
    /// The mixture NLL per known human step, and that number of steps.
    pub nll: f64,
    pub steps: f64,
    /// [B, M, P, 2]: each human's constant-velocity extrapolation (HST's reference, and
    /// the forecast scores'), metres.
    pub constant_velocity: humain_tensor::Tensor,
}

/// HST's forecasts of a batch's people, or [`crate::Error::NonFinite`] if any is not
/// finite (corrupt weights, or inputs that overflow): the MPC must never plan around a NaN
/// person, which it would not see.
pub fn forecast_batch(hst: &Hst, b: &ModelBatch) -> Result<BatchForecast> {
    let c = &hst.config;
    let x = HstInput::from_batch(b, c.position_unit_m)?;
    no_grad(|| -> Result<_> {
        let f = hst.forward(&x)?;
        let tracked = x.tracked.narrow(1, 1, c.shapes.max_humans)?.contiguous();
        let nll = mixture_nll(&f, &b.human_future, &b.human_future_mask, &tracked)?;
        let people = human_forecasts(&f, &x.tracked);
        for (s, sample) in people.iter().enumerate() {
            for (h, f) in sample.iter().enumerate() {
                let Some(f) = f else { continue };
                let finite = f.probs.iter().all(|v| v.is_finite())
                    && f.means.iter().flatten().flatten().all(|v| v.is_finite())
                    && f.sigmas.iter().flatten().all(|v| v.is_finite());
                if !finite {
                    return Err(crate::Error::NonFinite(format!(
                        "HST forecast a non-finite position for person {h} of sample {s}; its weights may be corrupt, or the inputs too large"
                    )));
                }
            }
        }
        Ok(BatchForecast {
            people,
            nll: nll.value().item()?,
            steps: known_steps(&b.human_future_mask, &tracked)?,
            constant_velocity: x.constant_velocity.clone(),
        })
    })
}
