//! HST + MPC as a planner over a batch: HST forecasts every tracked person, the forecasts
//! become keep-out discs, and the MPC plans each sample from its odometry (the last
//! observed pose and velocity) toward its goal. Samples are planned in parallel, each
//! with its own seed (from its dataset index), so a table repeats exactly.

use super::forecast::ForecastScores;
use crate::model::batch::ModelBatch;
use crate::model::hst::Hst;
use crate::mpc::{self, HumanForecast, MpcConfig};
use crate::Result;
use rayon::prelude::*;

use crate::model::hst::forecast::forecast_batch;
use crate::mpc::{mpc_seed, sample_problem};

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
