//! The cross-entropy method over control sequences: draw `population` sequences (speed
//! and turn rate per step) from a Gaussian around the current mean, project them onto the
//! robot's limits, roll them out and cost them, refit the Gaussian's spread to the
//! `elites` best and recentre it on the best sequence so far, for `iterations` rounds. The
//! mean is always one of the draws, so the returned cost never rises from round to round. Deterministic
//! for a seed; a previous plan, shifted by one step (`shift_warm_start`), can seed the mean.

use super::config::MpcConfig;
use super::cost::{cost, Problem};
use super::unicycle::{project, rollout};
use humain_tensor::Rng;

/// The chosen plan.
#[derive(Clone, Debug)]
pub struct MpcPlan {
    /// P projected controls (speed m/s, turn rate rad/s).
    pub controls: Vec<[f64; 2]>,
    /// P poses (x, y, yaw) in the t0 frame.
    pub path: Vec<[f64; 3]>,
    pub cost: f64,
    /// The cost of the starting mean, then the best cost after each round (non-increasing).
    pub best_cost_per_iteration: Vec<f64>,
}

/// A previous plan's controls, one step on: drop the first, repeat the last.
pub fn shift_warm_start(controls: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut v: Vec<[f64; 2]> = controls.iter().skip(1).copied().collect();
    if let Some(&last) = controls.last() {
        v.push(last);
    }
    v
}

/// A drawn sequence: its cost, its projected controls, its path.
type Candidate = (f64, Vec<[f64; 2]>, Vec<[f64; 3]>);

/// The smallest spread the sampling Gaussian keeps, so it never collapses to a point
/// before the last round.
const MIN_STD: [f64; 2] = [0.02, 0.02];

pub fn plan(pr: &Problem, c: &MpcConfig, warm: Option<&[[f64; 2]]>, seed: u64) -> MpcPlan {
    let p = pr.steps;
    let mut mean: Vec<[f64; 2]> = match warm {
        Some(w) if w.len() == p => w.to_vec(),
        // Keep going as now, without turning.
        _ => vec![[pr.start.speed, 0.0]; p],
    };
    let mut std = vec![[c.init_std_speed, c.init_std_turn]; p];
    let mut rng = Rng::new(seed ^ 0x3C0F_FEE5);
    let evaluate = |mut u: Vec<[f64; 2]>| {
        project(&pr.start, &mut u, c, pr.dt);
        let path = rollout(&pr.start, &u, pr.dt);
        let j = cost(pr, c, &u, &path);
        (if j.is_finite() { j } else { f64::INFINITY }, u, path)
    };
    let mut best = evaluate(mean.clone());
    let mut history = Vec::with_capacity(c.iterations + 1);
    history.push(best.0);
    for _ in 0..c.iterations {
        let mut drawn: Vec<Candidate> = Vec::with_capacity(c.population);
        drawn.push(evaluate(mean.clone()));
        while drawn.len() < c.population {
            let u = mean
                .iter()
                .zip(&std)
                .map(|(m, s)| [m[0] + s[0] * rng.normal(), m[1] + s[1] * rng.normal()])
                .collect();
            drawn.push(evaluate(u));
        }
        drawn.sort_by(|a, b| a.0.total_cmp(&b.0));
        let elites = &drawn[..c.elites.min(drawn.len())];
        let n = elites.len() as f64;
        for (k, spread) in std.iter_mut().enumerate() {
            for (d, s) in spread.iter_mut().enumerate() {
                let m = elites.iter().map(|e| e.1[k][d]).sum::<f64>() / n;
                let var = elites.iter().map(|e| (e.1[k][d] - m).powi(2)).sum::<f64>() / n;
                *s = var.sqrt().max(MIN_STD[d]);
            }
        }
        if drawn[0].0 < best.0 {
            best = drawn.swap_remove(0);
        }
        // Recentred on the best sequence so far, not on the elites' mean: elites that pass
        // a person on either side average to a path through them.
        mean.clone_from(&best.1);
        history.push(best.0);
    }
    MpcPlan {
        controls: best.1,
        path: best.2,
        cost: best.0,
        best_cost_per_iteration: history,
    }
}
