//! Evaluation: metrics, training-free baselines, running every method over a dataset, and
//! the HST + MPC pipeline with its forecaster's own scores.

#[cfg(feature = "workbench")]
pub mod baselines;
#[cfg(feature = "workbench")]
pub mod by_speed;
#[cfg(feature = "workbench")]
pub mod forecast;
#[cfg(feature = "workbench")]
pub mod hst_mpc;
pub mod metrics;
#[cfg(feature = "workbench")]
pub mod run;
