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

#[cfg(test)]
mod tests;
