//! Evaluation: metrics and training-free baselines.

pub mod baselines;
pub mod by_speed;
pub mod metrics;
pub mod run;
