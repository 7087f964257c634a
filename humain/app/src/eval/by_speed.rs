//! ADE broken down by how fast the robot was moving at t0: where a method's error comes
//! from. Constant velocity reads the current speed from the odometry; a vision-only
//! student has to see it in the frames, so the bins with the robot standing or slowing
//! down are where the two part ways.

use super::metrics::ade;
use super::run::Predictions;
use crate::{Error, Result};
use serde::Serialize;
use std::collections::BTreeMap;

/// The speed bins of the demo's report (m/s): standing or creeping, slowed, cruising.
pub const SPEED_EDGES: [f64; 2] = [0.3, 0.9];

/// The samples whose speed at t0 falls in [lo, hi), and each method's mean ADE on them.
#[derive(Serialize, Debug, Clone, PartialEq)]
pub struct SpeedBin {
    pub lo: f64,
    /// `f64::INFINITY` for the last bin (serialised as null).
    pub hi: f64,
    pub samples: usize,
    pub ade: BTreeMap<String, f64>,
}

impl SpeedBin {
    /// "0.3-0.9 m/s", "< 0.3 m/s", ">= 0.9 m/s".
    pub fn label(&self) -> String {
        if self.lo <= 0.0 {
            format!("< {} m/s", self.hi)
        } else if self.hi.is_infinite() {
            format!(">= {} m/s", self.lo)
        } else {
            format!("{}-{} m/s", self.lo, self.hi)
        }
    }
}

/// Speed at t0 of every sample: the length of the last observed step times the data rate,
/// read from the constant-velocity predictions (whose first waypoint is exactly that step).
pub fn speeds_at_t0(constant_velocity: &Predictions, rate_hz: f64) -> Vec<f64> {
    constant_velocity
        .pred
        .iter()
        .map(|p| p.first().map_or(0.0, |w| w[0].hypot(w[1]) * rate_hz))
        .collect()
}

/// Mean ADE per method in the speed bins cut at `edges` (ascending; the first bin starts
/// at 0, the last is open). Every method must have scored the same samples. Empty bins
/// are kept (with no ADE), so two splits give the same rows.
pub fn ade_by_speed(
    methods: &BTreeMap<String, Predictions>,
    speeds: &[f64],
    edges: &[f64],
) -> Result<Vec<SpeedBin>> {
    for (name, p) in methods {
        if p.pred.len() != speeds.len() {
            return Err(Error::invalid(format!(
                "ADE by speed: {name} has {} samples, the speeds {}",
                p.pred.len(),
                speeds.len()
            )));
        }
    }
    let mut bounds = vec![0.0];
    bounds.extend_from_slice(edges);
    bounds.push(f64::INFINITY);
    Ok(bounds
        .windows(2)
        .map(|w| {
            let (lo, hi) = (w[0], w[1]);
            let inside: Vec<usize> = (0..speeds.len())
                .filter(|&i| speeds[i] >= lo && speeds[i] < hi)
                .collect();
            let ade = if inside.is_empty() {
                BTreeMap::new()
            } else {
                methods
                    .iter()
                    .map(|(name, p)| {
                        let sum: f64 = inside.iter().map(|&i| ade(&p.pred[i], &p.truth[i])).sum();
                        (name.clone(), sum / inside.len() as f64)
                    })
                    .collect()
            };
            SpeedBin {
                lo,
                hi,
                samples: inside.len(),
                ade,
            }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn preds(pred: Vec<Vec<[f64; 2]>>, truth: Vec<Vec<[f64; 2]>>) -> Predictions {
        let n = pred.len();
        Predictions {
            pred,
            truth,
            humans: vec![vec![]; n],
        }
    }

    #[test]
    fn samples_fall_in_their_bins_and_each_bin_averages_its_own() {
        // Three samples at 0, 0.5 and 1.2 m/s (one step of 0, 0.125 and 0.3 m at 4 Hz).
        let truth = vec![
            vec![[0.0, 0.0], [0.0, 0.0]],
            vec![[0.125, 0.0], [0.25, 0.0]],
            vec![[0.3, 0.0], [0.6, 0.0]],
        ];
        let cv = preds(truth.clone(), truth.clone());
        let speeds = speeds_at_t0(&cv, 4.0);
        assert!((speeds[0] - 0.0).abs() < 1e-12);
        assert!((speeds[1] - 0.5).abs() < 1e-12);
        assert!((speeds[2] - 1.2).abs() < 1e-12);
        // A model off by 1 m on sample 0, by 2 m on sample 1, exact on sample 2.
        let off = |t: &Vec<[f64; 2]>, d: f64| t.iter().map(|w| [w[0], w[1] + d]).collect();
        let model = preds(
            vec![off(&truth[0], 1.0), off(&truth[1], 2.0), truth[2].clone()],
            truth.clone(),
        );
        let mut m = BTreeMap::new();
        m.insert("constant-velocity".to_string(), cv);
        m.insert("model".to_string(), model);
        let bins = ade_by_speed(&m, &speeds, &SPEED_EDGES).unwrap();
        assert_eq!(bins.len(), 3);
        assert_eq!(
            bins.iter().map(|b| b.samples).collect::<Vec<_>>(),
            vec![1, 1, 1]
        );
        assert!((bins[0].ade["model"] - 1.0).abs() < 1e-12);
        assert!((bins[1].ade["model"] - 2.0).abs() < 1e-12);
        assert!(bins[2].ade["model"].abs() < 1e-12);
        assert!(bins
            .iter()
            .all(|b| b.ade["constant-velocity"].abs() < 1e-12));
        assert_eq!(bins[0].label(), "< 0.3 m/s");
        assert_eq!(bins[1].label(), "0.3-0.9 m/s");
        assert_eq!(bins[2].label(), ">= 0.9 m/s");
        // Empty bins stay, without ADE; a method with other samples is an error.
        let one = ade_by_speed(&m, &speeds, &[5.0, 6.0]).unwrap();
        assert_eq!(one[1].samples, 0);
        assert!(one[1].ade.is_empty());
        assert!(ade_by_speed(&m, &speeds[..2], &SPEED_EDGES)
            .unwrap_err()
            .to_string()
            .contains("3 samples"));
    }
}
