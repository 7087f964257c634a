//! Every metric of a method over training seeds: the mean over seeds, the per-sample
//! spread (as `humain eval` reports it) and the seed-to-seed spread, which says whether
//! a difference between two rows is a result at all.

use crate::eval::forecast::ForecastSummary;
use crate::eval::metrics::{MeanStd, MetricSummary};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// One metric over seeds. `std` is the per-sample standard deviation (averaged over
/// seeds), `seed_spread` the sample standard deviation over seeds of the per-seed mean:
/// NaN (null in JSON) with one seed, which has no spread to judge by.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SeedStat {
    pub mean: f64,
    pub std: f64,
    pub seed_spread: f64,
}

impl SeedStat {
    /// Over per-seed (mean, std) pairs.
    pub fn of(v: &[MeanStd]) -> SeedStat {
        let n = v.len() as f64;
        let mean = v.iter().map(|m| m.mean).sum::<f64>() / n;
        let std = v.iter().map(|m| m.std).sum::<f64>() / n;
        let seed_spread = if v.len() < 2 {
            f64::NAN
        } else {
            (v.iter().map(|m| (m.mean - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
        };
        SeedStat {
            mean,
            std,
            seed_spread,
        }
    }
}

/// `MetricSummary` over seeds: the same fields, each metric a [`SeedStat`]. The near-miss
/// rate's `std` is that of the per-sample near-miss indicator.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SeedSummary {
    pub seeds: usize,
    pub samples: usize,
    pub ade: SeedStat,
    pub fde: SeedStat,
    pub aoe: SeedStat,
    pub aoe_excluded: usize,
    pub ade_1s: SeedStat,
    pub ade_2s: SeedStat,
    pub ade_3s: SeedStat,
    pub heading_error: SeedStat,
    pub min_human_distance: SeedStat,
    pub near_miss_rate: SeedStat,
}

impl SeedSummary {
    /// Over the per-seed summaries of one method (at least one).
    pub fn of(v: &[&MetricSummary]) -> SeedSummary {
        let stat = |f: &dyn Fn(&MetricSummary) -> MeanStd| {
            SeedStat::of(&v.iter().map(|m| f(m)).collect::<Vec<_>>())
        };
        SeedSummary {
            seeds: v.len(),
            samples: v[0].samples,
            ade: stat(&|m| m.ade),
            fde: stat(&|m| m.fde),
            aoe: stat(&|m| m.aoe),
            aoe_excluded: v.iter().map(|m| m.aoe_excluded).max().unwrap_or(0),
            ade_1s: stat(&|m| m.ade_1s),
            ade_2s: stat(&|m| m.ade_2s),
            ade_3s: stat(&|m| m.ade_3s),
            heading_error: stat(&|m| m.heading_error),
            min_human_distance: stat(&|m| m.min_human_distance),
            near_miss_rate: stat(&|m| MeanStd {
                mean: m.near_miss_rate,
                std: (m.near_miss_rate * (1.0 - m.near_miss_rate)).sqrt(),
            }),
        }
    }
}

/// One split of one world over seeds: the shape of `humain eval --json`, each metric
/// with its seed spread.
#[derive(Clone, Debug, Serialize)]
pub struct SeedReport {
    pub split: String,
    pub samples: usize,
    pub seeds: usize,
    pub methods: BTreeMap<String, SeedSummary>,
    /// The human forecaster's own scores, of the first seed.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub forecasts: BTreeMap<String, ForecastSummary>,
}

/// Whether `a` differs from `b` (lower is better) by more than the seeds' spread: the
/// combined spread of the two means, sqrt(sa^2 + sb^2). None with fewer than two seeds.
pub fn beyond_noise(a: &SeedStat, b: &SeedStat) -> Option<bool> {
    let spread = a.seed_spread.hypot(b.seed_spread);
    spread.is_finite().then(|| (a.mean - b.mean).abs() > spread)
}

/// "a is 0.031 m below b (beyond seed noise of 0.012)" and the like, for the reports.
pub fn compare(a: &SeedStat, b: &SeedStat, unit: &str) -> String {
    let d = b.mean - a.mean;
    let dir = if d >= 0.0 { "below" } else { "above" };
    let spread = a.seed_spread.hypot(b.seed_spread);
    match beyond_noise(a, b) {
        None => format!(
            "{:.3} {unit} {dir} (one seed: no spread to judge by, not a result)",
            d.abs()
        ),
        Some(true) => format!(
            "{:.3} {unit} {dir} (beyond the seed spread of {spread:.3})",
            d.abs()
        ),
        Some(false) => format!(
            "{:.3} {unit} {dir}, within seed noise ({spread:.3})",
            d.abs()
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(mean: f64, std: f64) -> MeanStd {
        MeanStd { mean, std }
    }

    #[test]
    fn the_seed_spread_is_the_sample_std_of_the_means() {
        let s = SeedStat::of(&[ms(1.0, 0.5), ms(2.0, 0.7), ms(3.0, 0.9)]);
        assert_eq!(s.mean, 2.0);
        assert!((s.std - 0.7).abs() < 1e-12);
        assert!((s.seed_spread - 1.0).abs() < 1e-12);
        assert!(SeedStat::of(&[ms(1.0, 0.5)]).seed_spread.is_nan());
    }

    #[test]
    fn a_difference_is_a_result_only_beyond_the_combined_spread() {
        let a = SeedStat {
            mean: 0.30,
            std: 0.1,
            seed_spread: 0.03,
        };
        let b = SeedStat {
            mean: 0.35,
            std: 0.1,
            seed_spread: 0.04,
        };
        // Combined spread 0.05: a difference of exactly 0.05 is not beyond it.
        assert_eq!(beyond_noise(&a, &b), Some(false));
        assert!(compare(&a, &b, "m").contains("within seed noise"));
        let c = SeedStat { mean: 0.36, ..b };
        assert_eq!(beyond_noise(&a, &c), Some(true));
        assert!(compare(&a, &c, "m").starts_with("0.060 m below"));
        let one = SeedStat {
            seed_spread: f64::NAN,
            ..a
        };
        assert_eq!(beyond_noise(&one, &c), None);
        assert!(compare(&one, &c, "m").contains("not a result"));
    }

    #[test]
    fn a_summary_over_seeds_keeps_every_metric() {
        let m = MetricSummary {
            samples: 10,
            ade: ms(0.5, 0.1),
            near_miss_rate: 0.25,
            ..Default::default()
        };
        let n = MetricSummary {
            ade: ms(0.7, 0.3),
            near_miss_rate: 0.75,
            ..m.clone()
        };
        let s = SeedSummary::of(&[&m, &n]);
        assert_eq!((s.seeds, s.samples), (2, 10));
        assert!((s.ade.mean - 0.6).abs() < 1e-12);
        assert!((s.ade.std - 0.2).abs() < 1e-12);
        assert!((s.ade.seed_spread - 0.02f64.sqrt()).abs() < 1e-12);
        assert_eq!(s.near_miss_rate.mean, 0.5);
        let json = serde_json::to_value(&s).unwrap();
        assert!(json["fde"]["seed_spread"].is_number());
        assert!(json["near_miss_rate"]["seed_spread"].is_number());
    }
}
