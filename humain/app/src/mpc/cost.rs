//! The MPC's cost of a (projected) control sequence and its path:
//!
//! ```text
//!   w_goal     * mean over steps of |p_k - goal|              progress toward the goal
//! + w_speed    * mean over steps of (v_k - preferred)^2       keep moving
//! + w_smooth   * mean over steps of (dv_k^2 + dw_k^2)         smoothness (from the start)
//! + w_effort   * mean over steps of w_k^2                     control effort (turning)
//! + w_keep_out * sum over steps and discs of weight * max(0, radius - |p_k - centre|)^2
//! [+ HARD_PENALTY * sum over steps and discs of weight * max(0, radius - |p_k - centre|)]
//! ```
//!
//! Steps are P at dt; changes are per step of the rates (m/s, rad/s).

use super::config::MpcConfig;
use super::keep_out::Disc;
use super::unicycle::State;

/// What one plan is asked: where from, where to, what to keep out of, at what step.
#[derive(Clone, Debug)]
pub struct Problem {
    pub start: State,
    /// The goal in the t0 frame (m), usually beyond the horizon: the direction to head in.
    pub goal: [f64; 2],
    /// Per step, the discs to keep out of (`keep_out_discs`); may be empty.
    pub keep_out: Vec<Vec<Disc>>,
    /// Seconds per step (1 / the data rate).
    pub dt: f64,
    /// P steps.
    pub steps: usize,
}

/// The cost per metre of penetration when `hard_keep_out` is on.
pub const HARD_PENALTY: f64 = 1e3;

/// The penetration of a point into the discs of a step: (sum of weight * depth^2, sum of
/// weight * depth).
pub fn penetration(p: [f64; 2], discs: &[Disc]) -> (f64, f64) {
    discs.iter().fold((0.0, 0.0), |(sq, lin), d| {
        let depth = d.radius - (p[0] - d.centre[0]).hypot(p[1] - d.centre[1]);
        if depth > 0.0 {
            (sq + d.weight * depth * depth, lin + d.weight * depth)
        } else {
            (sq, lin)
        }
    })
}

/// The cost of projected `controls` whose rollout is `path` (one pose per step).
pub fn cost(pr: &Problem, c: &MpcConfig, controls: &[[f64; 2]], path: &[[f64; 3]]) -> f64 {
    let n = controls.len().max(1) as f64;
    let (mut goal, mut speed, mut smooth, mut effort) = (0.0, 0.0, 0.0, 0.0);
    let (mut keep_out, mut depth) = (0.0, 0.0);
    let mut prev = [pr.start.speed, pr.start.turn_rate];
    for (k, (u, pose)) in controls.iter().zip(path).enumerate() {
        goal += (pose[0] - pr.goal[0]).hypot(pose[1] - pr.goal[1]);
        speed += (u[0] - c.preferred_speed).powi(2);
        smooth += (u[0] - prev[0]).powi(2) + (u[1] - prev[1]).powi(2);
        effort += u[1] * u[1];
        if let Some(discs) = pr.keep_out.get(k) {
            let (sq, lin) = penetration([pose[0], pose[1]], discs);
            keep_out += sq;
            depth += lin;
        }
        prev = *u;
    }
    c.w_goal * goal / n
        + c.w_speed * speed / n
        + c.w_smooth * smooth / n
        + c.w_effort * effort / n
        + c.w_keep_out * keep_out
        + if c.hard_keep_out {
            HARD_PENALTY * depth
        } else {
            0.0
        }
}
