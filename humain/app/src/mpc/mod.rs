//! Model predictive control, the planning half of the modular baseline (HST + MPC): a
//! unicycle robot plans its next P steps toward the goal around time-varying keep-out
//! discs (the forecast humans), by the cross-entropy method over control sequences.
//!
//! - [`config`]: the robot's limits, the cost weights and the optimiser's sizes, in one
//!   documented place (and in the HST checkpoint, so an evaluation repeats);
//! - [`unicycle`]: the dynamics, and the projection that makes every plan respect limits;
//! - [`keep_out`]: human forecasts (mixtures over future positions) to discs;
//! - [`cost`]: goal progress, speed, smoothness, effort and the keep-out hinge;
//! - [`cem`]: the optimiser, deterministic for a seed and warm-startable.
//!
//! Frame: the t0 robot frame (x forward, y left, metres); P steps at the data rate.

pub mod cem;
pub mod config;
pub mod cost;
pub mod keep_out;
pub mod unicycle;

pub use cem::{plan, MpcPlan};
pub use config::MpcConfig;
pub use cost::Problem;
pub use keep_out::{keep_out_discs, Disc, HumanForecast};
pub use unicycle::State;

/// The MPC's seed for a sample (so each sample's plan is the same in every run).
pub fn mpc_seed(sample: usize) -> u64 {
    0x4D50_4300 ^ (sample as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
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

#[cfg(test)]
mod tests;
