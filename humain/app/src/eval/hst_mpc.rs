//! HST + MPC as a planner over a batch: HST forecasts every tracked person, the forecasts
//! become keep-out discs, and the MPC plans each sample from its odometry (the last
//! observed pose and velocity) toward its goal. Samples are planned in parallel, each
//! with its own seed (from its dataset index), so a table repeats exactly.

use super::forecast::ForecastScores;
use crate::model::batch::ModelBatch;
use crate::model::hst::mixture::{human_forecasts, known_steps, mixture_nll};
use crate::model::hst::{Hst, HstInput};
use crate::mpc::{self, keep_out_discs, HumanForecast, MpcConfig, Problem, State};
use crate::Result;
use humain_autograd::no_grad;
use rayon::prelude::*;

/// The MPC's seed for a sample (so each sample's plan is the same in every run).
pub fn mpc_seed(sample: usize) -> u64 {
    0x4D50_4300 ^ (sample as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
}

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

/// The MPC's problem for one sample: from the odometry `history` (T x (x, y, cos yaw,
/// sin yaw) in the t0 frame) toward `goal` around the forecast `people`, P `steps` at
/// `rate_hz`.
pub fn sample_problem(
    history: &[[f64; 4]],
    goal: [f64; 2],
    people: &[HumanForecast],
    mpc_config: &MpcConfig,
    rate_hz: f64,
    steps: usize,
) -> Problem {
    Problem {
        start: State::from_history(history, rate_hz),
        goal,
        keep_out: keep_out_discs(people, steps, mpc_config),
        dt: 1.0 / rate_hz,
        steps,
    }
}

/// Forecasts and plans a batch: the [B P 2] plans (metres, t0 frame), and the forecasts
/// scored into `scores`.
pub fn plan_batch(
    hst: &Hst,
    mpc_config: &MpcConfig,
    b: &ModelBatch,
    rate_hz: f64,
    scores: &mut ForecastScores,
) -> Result<Vec<f64>> {
    let c = &hst.config;
    let f = forecast_batch(hst, b)?;
    scores.add(b, &f);
    let (t, p) = (c.shapes.t_obs, c.shapes.t_pred);
    let (robot, goal) = (b.robot.to_vec_f64(), b.goal.to_vec_f64());
    let plans: Vec<Vec<f64>> = (0..b.size)
        .into_par_iter()
        .map(|i| {
            let history: Vec<[f64; 4]> = (0..t)
                .map(|k| {
                    let o = (i * t + k) * 4;
                    [robot[o], robot[o + 1], robot[o + 2], robot[o + 3]]
                })
                .collect();
            let people: Vec<HumanForecast> = f.people[i].iter().flatten().cloned().collect();
            let goal = [goal[2 * i], goal[2 * i + 1]];
            let problem = sample_problem(&history, goal, &people, mpc_config, rate_hz, p);
            let plan = mpc::plan(&problem, mpc_config, None, mpc_seed(b.indices[i]));
            plan.path.iter().flat_map(|q| [q[0], q[1]]).collect()
        })
        .collect();
    Ok(plans.concat())
}
