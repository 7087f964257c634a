//! From human forecasts to the MPC's keep-out zones: every forecast mode that is likely
//! enough puts, at every future step, a disc of radius r0 + k_sigma * sigma around its
//! predicted position, weighted by the mode's probability, so the cost is the expected
//! penetration over the modes.

use super::config::MpcConfig;

/// One human's forecast: K modes, each a probability and P positions with their spread.
#[derive(Clone, Debug, PartialEq)]
pub struct HumanForecast {
    /// K, summing to 1.
    pub probs: Vec<f64>,
    /// K x P positions in the t0 frame (m).
    pub means: Vec<Vec<[f64; 2]>>,
    /// K x P: the standard deviation of each position (m), one number per position (the
    /// geometric mean of the two axes').
    pub sigmas: Vec<Vec<f64>>,
}

/// A disc the robot should stay out of at one future step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Disc {
    pub centre: [f64; 2],
    pub radius: f64,
    /// The forecast mode's probability.
    pub weight: f64,
}

/// Per future step (P of them), the discs of every human's likely modes.
pub fn keep_out_discs(humans: &[HumanForecast], p: usize, c: &MpcConfig) -> Vec<Vec<Disc>> {
    let mut steps = vec![Vec::new(); p];
    for h in humans {
        for (k, &prob) in h.probs.iter().enumerate() {
            if !(prob >= c.min_mode_prob && prob > 0.0) {
                continue;
            }
            for (j, step) in steps.iter_mut().enumerate() {
                let (Some(&centre), Some(&sigma)) = (
                    h.means.get(k).and_then(|m| m.get(j)),
                    h.sigmas.get(k).and_then(|s| s.get(j)),
                ) else {
                    continue;
                };
                step.push(Disc {
                    centre,
                    radius: c.r0 + c.k_sigma * sigma.max(0.0),
                    weight: prob,
                });
            }
        }
    }
    steps
}
