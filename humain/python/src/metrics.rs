//! `humain.metrics`: ADE, FDE and AOE of `shared/spec/metrics.md`, computed by the Rust
//! evaluation's own functions (`humain::eval::metrics`), so Python scores a plan exactly
//! as `humain eval` does. Trajectories are P x 2 waypoints in the t0 robot frame, metres.

use crate::error::refusal;
use humain::eval::metrics;
use pyo3::prelude::*;

/// Both trajectories hold the same P >= 1 finite waypoints, or a one-line refusal.
fn check(pred: &[[f64; 2]], truth: &[[f64; 2]]) -> PyResult<()> {
    if pred.is_empty() || pred.len() != truth.len() {
        return Err(refusal(format!(
            "pred and truth must both be P x 2 with P >= 1, got {} and {} waypoints",
            pred.len(),
            truth.len()
        )));
    }
    for (name, w) in [("pred", pred), ("truth", truth)] {
        if let Some(k) = w.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(refusal(format!(
                "{name} waypoint {k} {:?} is not finite",
                w[k]
            )));
        }
    }
    Ok(())
}

/// Average displacement error (m): the mean over the P steps of the distance.
#[pyfunction]
pub fn ade(pred: Vec<[f64; 2]>, truth: Vec<[f64; 2]>) -> PyResult<f64> {
    check(&pred, &truth)?;
    Ok(metrics::ade(&pred, &truth))
}

/// Final displacement error (m): the distance at the last step.
#[pyfunction]
pub fn fde(pred: Vec<[f64; 2]>, truth: Vec<[f64; 2]>) -> PyResult<f64> {
    check(&pred, &truth)?;
    Ok(metrics::fde(&pred, &truth))
}

/// Average orientation error (rad); None when every step has a waypoint within 5 cm of
/// the origin (no direction), as such a sample is left out of the evaluation's AOE.
#[pyfunction]
pub fn aoe(pred: Vec<[f64; 2]>, truth: Vec<[f64; 2]>) -> PyResult<Option<f64>> {
    check(&pred, &truth)?;
    Ok(metrics::aoe(&pred, &truth))
}
