//! The human forecaster's own scores (HST's half of HST + MPC), against constant velocity
//! for the same people: for every human the model forecasts (observed at least once) with
//! a known future, the ADE and FDE of the most likely mode, the minADE and minFDE over the
//! modes, and the mixture's NLL. FDE is at the human's last known future step. Means are
//! over humans; the NLL is per known human step (nats, positions in metres).

use crate::model::batch::ModelBatch;
use crate::model::hst::forecast::BatchForecast;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct ForecastSummary {
    pub humans: usize,
    pub ade: f64,
    pub fde: f64,
    pub min_ade: f64,
    pub min_fde: f64,
    pub nll: f64,
    pub constant_velocity_ade: f64,
    pub constant_velocity_fde: f64,
}

impl ForecastSummary {
    /// The tables' columns after the people count, and their values in that order.
    pub const COLUMNS: [&'static str; 7] =
        ["ADE", "FDE", "minADE", "minFDE", "NLL", "CV ADE", "CV FDE"];
    pub fn values(&self) -> [f64; 7] {
        [
            self.ade,
            self.fde,
            self.min_ade,
            self.min_fde,
            self.nll,
            self.constant_velocity_ade,
            self.constant_velocity_fde,
        ]
    }
}

/// Running sums over the humans scored so far.
#[derive(Default)]
pub struct ForecastScores {
    sums: [f64; 6],
    humans: usize,
    nll_sum: f64,
    nll_steps: f64,
}

/// (ADE, FDE) of a path against the known steps of the truth.
fn errors(path: &[[f64; 2]], truth: &[Option<[f64; 2]>]) -> (f64, f64) {
    let d: Vec<f64> = path
        .iter()
        .zip(truth)
        .filter_map(|(p, t)| t.map(|t| (p[0] - t[0]).hypot(p[1] - t[1])))
        .collect();
    (
        d.iter().sum::<f64>() / d.len().max(1) as f64,
        d.last().copied().unwrap_or(0.0),
    )
}

impl ForecastScores {
    /// Scores one batch's forecasts (per sample and human) and its NLL.
    pub fn add(&mut self, b: &ModelBatch, f: &BatchForecast) {
        let (forecasts, nll, steps) = (&f.people, f.nll, f.steps);
        let (m, p) = (b.human_future.shape()[1], b.human_future.shape()[2]);
        let (hf, hm) = (
            b.human_future.to_vec_f64(),
            b.human_future_mask.to_vec_f64(),
        );
        let cv_all = f.constant_velocity.to_vec_f64();
        for (i, humans) in forecasts.iter().enumerate() {
            for (h, f) in humans.iter().enumerate() {
                let Some(f) = f else { continue };
                let truth: Vec<Option<[f64; 2]>> = (0..p)
                    .map(|j| {
                        let o = (i * m + h) * p + j;
                        (hm[o] != 0.0).then(|| [hf[2 * o], hf[2 * o + 1]])
                    })
                    .collect();
                if truth.iter().all(Option::is_none) {
                    continue;
                }
                let best = (0..f.probs.len())
                    .max_by(|&a, &c| f.probs[a].total_cmp(&f.probs[c]))
                    .unwrap_or(0);
                let (ade, fde) = errors(&f.means[best], &truth);
                let per_mode: Vec<(f64, f64)> = f.means.iter().map(|m| errors(m, &truth)).collect();
                let min_ade = per_mode.iter().map(|e| e.0).fold(f64::INFINITY, f64::min);
                let min_fde = per_mode.iter().map(|e| e.1).fold(f64::INFINITY, f64::min);
                let o = (i * m + h) * p * 2;
                let cv: Vec<[f64; 2]> = cv_all[o..o + 2 * p]
                    .chunks(2)
                    .map(|q| [q[0], q[1]])
                    .collect();
                let (cv_ade, cv_fde) = errors(&cv, &truth);
                for (s, v) in self
                    .sums
                    .iter_mut()
                    .zip([ade, fde, min_ade, min_fde, cv_ade, cv_fde])
                {
                    *s += v;
                }
                self.humans += 1;
            }
        }
        if nll.is_finite() && steps > 0.0 {
            self.nll_sum += nll * steps;
            self.nll_steps += steps;
        }
    }

    pub fn summary(&self) -> ForecastSummary {
        let n = self.humans.max(1) as f64;
        let s = self.sums.map(|v| v / n);
        ForecastSummary {
            humans: self.humans,
            ade: s[0],
            fde: s[1],
            min_ade: s[2],
            min_fde: s[3],
            nll: self.nll_sum / self.nll_steps.max(1.0),
            constant_velocity_ade: s[4],
            constant_velocity_fde: s[5],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_skip_unknown_steps_and_fde_is_the_last_known() {
        let path = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]];
        let truth = [Some([0.0, 1.0]), Some([1.0, 3.0]), None];
        assert_eq!(errors(&path, &truth), (2.0, 3.0));
    }
}
