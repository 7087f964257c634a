//! Trajectory metrics of `shared/spec/metrics.md`: ADE, FDE, AOE, and the secondary
//! measures (per-horizon ADE, segment heading error, social distances).
//!
//! Every trajectory is P x 2 waypoints in the t0 robot frame, metres; P = T_pred.

/// A waypoint closer than this to the origin has no direction (AOE skips it).
pub const MIN_DIRECTION_NORM: f64 = 0.05;
/// A predicted path closer than this to a human counts as a near miss.
pub const NEAR_MISS_M: f64 = 0.5;

pub type Waypoints = [[f64; 2]];

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

fn norm(a: [f64; 2]) -> f64 {
    (a[0] * a[0] + a[1] * a[1]).sqrt()
}

/// The angle between two vectors, in [0, pi]; None if either is shorter than `min_norm`.
fn angle_between(a: [f64; 2], b: [f64; 2], min_norm: f64) -> Option<f64> {
    let (na, nb) = (norm(a), norm(b));
    if na < min_norm || nb < min_norm {
        return None;
    }
    let c = ((a[0] * b[0] + a[1] * b[1]) / (na * nb)).clamp(-1.0, 1.0);
    Some(c.acos())
}

/// Average displacement error over the first `steps` waypoints.
pub fn ade_at(pred: &Waypoints, truth: &Waypoints, steps: usize) -> f64 {
    let n = steps.min(pred.len()).min(truth.len());
    if n == 0 {
        return 0.0;
    }
    (0..n).map(|k| dist(pred[k], truth[k])).sum::<f64>() / n as f64
}

/// Average displacement error: mean over all P steps of the Euclidean distance.
pub fn ade(pred: &Waypoints, truth: &Waypoints) -> f64 {
    ade_at(pred, truth, pred.len())
}

/// Final displacement error: the distance at the last step.
pub fn fde(pred: &Waypoints, truth: &Waypoints) -> f64 {
    match (pred.last(), truth.last()) {
        (Some(&p), Some(&t)) => dist(p, t),
        _ => 0.0,
    }
}

/// Average orientation error (radians): mean over steps of the angle between the predicted
/// and true waypoint vectors seen from the origin. Steps where either waypoint is within
/// 5 cm of the origin have no direction and are skipped; None if no step is left.
pub fn aoe(pred: &Waypoints, truth: &Waypoints) -> Option<f64> {
    let angles: Vec<f64> = pred
        .iter()
        .zip(truth)
        .filter_map(|(&p, &t)| angle_between(p, t, MIN_DIRECTION_NORM))
        .collect();
    if angles.is_empty() {
        None
    } else {
        Some(angles.iter().sum::<f64>() / angles.len() as f64)
    }
}

/// Mean angle between consecutive predicted and true segments (the origin starts both
/// paths). Segments shorter than 5 cm are skipped; None if none is left.
pub fn segment_heading_error(pred: &Waypoints, truth: &Waypoints) -> Option<f64> {
    let seg = |w: &Waypoints, k: usize| {
        let prev = if k == 0 { [0.0, 0.0] } else { w[k - 1] };
        [w[k][0] - prev[0], w[k][1] - prev[1]]
    };
    let n = pred.len().min(truth.len());
    let angles: Vec<f64> = (0..n)
        .filter_map(|k| angle_between(seg(pred, k), seg(truth, k), MIN_DIRECTION_NORM))
        .collect();
    if angles.is_empty() {
        None
    } else {
        Some(angles.iter().sum::<f64>() / angles.len() as f64)
    }
}

/// The closest the predicted path comes to any human at the same future step.
/// `humans[h][k]` is human h's true position at step k, None where unknown/absent.
pub fn min_distance_to_humans(pred: &Waypoints, humans: &[Vec<Option<[f64; 2]>>]) -> Option<f64> {
    let mut best: Option<f64> = None;
    for h in humans {
        for (k, p) in h.iter().enumerate().take(pred.len()) {
            if let Some(p) = p {
                let d = dist(pred[k], *p);
                best = Some(best.map_or(d, |b: f64| b.min(d)));
            }
        }
    }
    best
}

/// Mean and standard deviation (population) of a set of values.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MeanStd {
    pub mean: f64,
    pub std: f64,
}

impl MeanStd {
    pub fn of(v: &[f64]) -> MeanStd {
        if v.is_empty() {
            return MeanStd {
                mean: f64::NAN,
                std: f64::NAN,
            };
        }
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64;
        MeanStd {
            mean,
            std: var.sqrt(),
        }
    }
}

/// One sample to score: prediction, truth, and the humans' true futures (may be empty).
pub struct Scored<'a> {
    pub pred: &'a Waypoints,
    pub truth: &'a Waypoints,
    pub humans: &'a [Vec<Option<[f64; 2]>>],
}

/// Every metric over a set of samples.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MetricSummary {
    pub samples: usize,
    pub ade: MeanStd,
    pub fde: MeanStd,
    pub aoe: MeanStd,
    /// Samples left out of AOE because no step had a direction.
    pub aoe_excluded: usize,
    /// ADE over the first 1 s, 2 s and 3 s of waypoints.
    pub ade_1s: MeanStd,
    pub ade_2s: MeanStd,
    pub ade_3s: MeanStd,
    pub heading_error: MeanStd,
    /// Minimum distance from the predicted path to any human (samples with humans).
    pub min_human_distance: MeanStd,
    /// Share of samples with humans whose predicted path comes within 0.5 m of one.
    pub near_miss_rate: f64,
}

/// Scores a set of samples; `rate_hz` converts the horizons in seconds to steps.
pub fn summarise(samples: &[Scored], rate_hz: f64) -> MetricSummary {
    let steps = |s: f64| (s * rate_hz).round() as usize;
    let col =
        |f: &dyn Fn(&Scored) -> Option<f64>| -> Vec<f64> { samples.iter().filter_map(f).collect() };
    let aoes = col(&|s| aoe(s.pred, s.truth));
    let mins = col(&|s| min_distance_to_humans(s.pred, s.humans));
    MetricSummary {
        samples: samples.len(),
        ade: MeanStd::of(&col(&|s| Some(ade(s.pred, s.truth)))),
        fde: MeanStd::of(&col(&|s| Some(fde(s.pred, s.truth)))),
        aoe: MeanStd::of(&aoes),
        aoe_excluded: samples.len() - aoes.len(),
        ade_1s: MeanStd::of(&col(&|s| Some(ade_at(s.pred, s.truth, steps(1.0))))),
        ade_2s: MeanStd::of(&col(&|s| Some(ade_at(s.pred, s.truth, steps(2.0))))),
        ade_3s: MeanStd::of(&col(&|s| Some(ade_at(s.pred, s.truth, steps(3.0))))),
        heading_error: MeanStd::of(&col(&|s| segment_heading_error(s.pred, s.truth))),
        near_miss_rate: if mins.is_empty() {
            0.0
        } else {
            mins.iter().filter(|&&d| d < NEAR_MISS_M).count() as f64 / mins.len() as f64
        },
        min_human_distance: MeanStd::of(&mins),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};

    #[test]
    fn ade_fde_by_hand() {
        // Errors 1, 0, 3 at the three steps.
        let truth = [[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]];
        let pred = [[1.0, 1.0], [2.0, 0.0], [3.0, 3.0]];
        assert!((ade(&pred, &truth) - 4.0 / 3.0).abs() < 1e-12);
        assert!((fde(&pred, &truth) - 3.0).abs() < 1e-12);
        assert!((ade_at(&pred, &truth, 2) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn aoe_by_hand_and_the_5cm_rule() {
        let truth = [[1.0, 0.0], [0.0, 0.01], [2.0, 0.0]];
        // 45 degrees, skipped (truth within 5 cm), 90 degrees
        let pred = [[1.0, 1.0], [5.0, 5.0], [0.0, 3.0]];
        assert!((aoe(&pred, &truth).unwrap() - (FRAC_PI_4 + FRAC_PI_2) / 2.0).abs() < 1e-12);
        // No valid step at all.
        assert_eq!(aoe(&[[0.0, 0.0]], &[[1.0, 0.0]]), None);
        // Opposite directions: pi.
        assert!((aoe(&[[-1.0, 0.0]], &[[1.0, 0.0]]).unwrap() - std::f64::consts::PI).abs() < 1e-12);
    }

    #[test]
    fn heading_error_of_segments() {
        // True path goes straight; predicted turns 90 degrees at the second segment.
        let truth = [[1.0, 0.0], [2.0, 0.0]];
        let pred = [[1.0, 0.0], [1.0, 1.0]];
        assert!((segment_heading_error(&pred, &truth).unwrap() - FRAC_PI_4).abs() < 1e-12);
    }

    #[test]
    fn social_distances() {
        let pred = [[1.0, 0.0], [2.0, 0.0]];
        let humans = vec![
            vec![Some([1.0, 3.0]), Some([2.0, 0.3])],
            vec![None, Some([9.0, 9.0])],
        ];
        assert!((min_distance_to_humans(&pred, &humans).unwrap() - 0.3).abs() < 1e-12);
        assert_eq!(min_distance_to_humans(&pred, &[]), None);
        let s = summarise(
            &[Scored {
                pred: &pred,
                truth: &pred,
                humans: &humans,
            }],
            4.0,
        );
        assert_eq!(s.near_miss_rate, 1.0);
        assert_eq!(s.ade.mean, 0.0);
    }

    #[test]
    fn mean_std_population() {
        let m = MeanStd::of(&[1.0, 3.0]);
        assert_eq!((m.mean, m.std), (2.0, 1.0));
        let s = summarise(
            &[
                Scored {
                    pred: &[[0.0, 0.0]],
                    truth: &[[1.0, 0.0]],
                    humans: &[],
                },
                Scored {
                    pred: &[[1.0, 0.0]],
                    truth: &[[1.0, 0.0]],
                    humans: &[],
                },
            ],
            4.0,
        );
        assert_eq!(s.aoe_excluded, 1);
        assert_eq!((s.ade.mean, s.ade.std), (0.5, 0.5));
    }
}
