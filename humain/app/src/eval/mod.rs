//! Evaluation: metrics, training-free baselines, running every method over a dataset, and
//! the HST + MPC pipeline with its forecaster's own scores.

pub mod baselines;
pub mod by_speed;
pub mod forecast;
pub mod hst_mpc;
pub mod metrics;
pub mod run;
