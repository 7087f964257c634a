//! The robot as a unicycle: a pose (x, y, yaw) driven by a speed and a turn rate per step.
//! A control sequence is first projected onto what the robot can do (speed and turn rate
//! within their limits, their changes within the acceleration limits), so every plan the
//! optimiser proposes, and so every plan it returns, is feasible.

use super::config::MpcConfig;

/// The robot at the start of a plan: pose in the t0 frame, and the speed (m/s) and turn
/// rate (rad/s) it is moving with.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct State {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
    pub speed: f64,
    pub turn_rate: f64,
}

impl State {
    /// From the odometry: the observed poses (x, y, cos yaw, sin yaw), oldest first, the
    /// last at t0. Speed and turn rate are those of the last observed step (a single pose:
    /// at rest); a step backwards counts as a stop, since the robot drives forwards only.
    pub fn from_history(history: &[[f64; 4]], rate_hz: f64) -> State {
        let Some(&last) = history.last() else {
            return State {
                x: 0.0,
                y: 0.0,
                yaw: 0.0,
                speed: 0.0,
                turn_rate: 0.0,
            };
        };
        let yaw = last[3].atan2(last[2]);
        let (speed, turn_rate) = match history.len() {
            0 | 1 => (0.0, 0.0),
            n => {
                let prev = history[n - 2];
                let (dx, dy) = (last[0] - prev[0], last[1] - prev[1]);
                let forward = dx * yaw.cos() + dy * yaw.sin();
                let dyaw = wrap(yaw - prev[3].atan2(prev[2]));
                (forward.max(0.0) * rate_hz, dyaw * rate_hz)
            }
        };
        State {
            x: last[0],
            y: last[1],
            yaw,
            speed,
            turn_rate,
        }
    }
}

/// An angle in (-pi, pi].
pub fn wrap(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let r = (a + std::f64::consts::PI).rem_euclid(t) - std::f64::consts::PI;
    if r <= -std::f64::consts::PI {
        r + t
    } else {
        r
    }
}

/// Projects controls (speed, turn rate) per step, in place, onto the limits: each step's
/// value is clamped to its range and to within one step's acceleration of the previous
/// one (the first step's of the start state). A start already beyond a limit (noise in the
/// odometry) is first brought inside it.
pub fn project(start: &State, controls: &mut [[f64; 2]], c: &MpcConfig, dt: f64) {
    let (dv, dw) = (c.max_accel * dt, c.max_turn_accel * dt);
    let mut v = start.speed.clamp(0.0, c.max_speed);
    let mut w = start.turn_rate.clamp(-c.max_turn_rate, c.max_turn_rate);
    for u in controls.iter_mut() {
        let nv = if u[0].is_finite() { u[0] } else { v };
        let nw = if u[1].is_finite() { u[1] } else { w };
        v = nv.clamp(v - dv, v + dv).clamp(0.0, c.max_speed);
        w = nw
            .clamp(w - dw, w + dw)
            .clamp(-c.max_turn_rate, c.max_turn_rate);
        *u = [v, w];
    }
}

/// The poses (x, y, yaw) after each step of `controls` from `start`: the heading turns
/// by w dt and the robot moves v dt along the step's mean heading (exact for a constant
/// turn rate to second order).
pub fn rollout(start: &State, controls: &[[f64; 2]], dt: f64) -> Vec<[f64; 3]> {
    let (mut x, mut y, mut yaw) = (start.x, start.y, start.yaw);
    controls
        .iter()
        .map(|&[v, w]| {
            let mid = yaw + 0.5 * w * dt;
            x += v * dt * mid.cos();
            y += v * dt * mid.sin();
            yaw += w * dt;
            [x, y, yaw]
        })
        .collect()
}
