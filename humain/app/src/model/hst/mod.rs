//! The paper's modular baseline, first half: the Human Scene Transformer (Salzmann et al.
//! 2023) forecasting every tracked person's next P positions from the teacher's privileged
//! inputs (positions, facing, 3-D keypoints) and the robot's odometry. The `mpc` module
//! plans around its forecasts; `train::hst` trains it; `eval` scores both halves.
//!
//! - [`config`]: `tiny`, `base`, and the MPC settings kept with it;
//! - [`features`]: the agent-step inputs and the constant-velocity reference;
//! - [`predictor`]: feature attention, alternating temporal / across-agent attention,
//!   the mixture head;
//! - [`mixture`]: the mixture's NLL, and its forecasts as the planner reads them.

pub mod config;
pub mod features;
pub mod forecast;
pub mod mixture;
pub mod predictor;

pub use config::{HstConfig, HstLoss};
pub use features::HstInput;
pub use predictor::{Hst, HstForecast};

#[cfg(test)]
mod tests;
