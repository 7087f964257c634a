//! Evaluation: metrics and training-free baselines.

pub mod baselines;
pub mod metrics;
pub mod run;
