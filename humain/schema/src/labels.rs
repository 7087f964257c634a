//! The labelling rules of the dataset contract, shared by the generator and the importers:
//! where a window's goal is, whether its path reaches it, and how much it turns (the
//! paper's sample filter). Poses are (x, y, yaw) per frame, metres and radians.

use crate::geom::wrap;

/// Largest heading change over frames [a, b] relative to frame a (radians).
pub fn heading_change(robot: &[[f32; 3]], a: usize, b: usize) -> f32 {
    (a..=b)
        .map(|f| wrap(robot[f][2] - robot[a][2]).abs())
        .fold(0.0, f32::max)
}

/// The frame at which the robot has travelled `dist` metres along its path after t0 (the
/// last frame if it never does).
pub fn goal_frame(robot: &[[f32; 3]], t0: usize, dist: f32) -> usize {
    let mut acc = 0.0;
    for f in t0 + 1..robot.len() {
        acc += ((robot[f][0] - robot[f - 1][0]).powi(2) + (robot[f][1] - robot[f - 1][1]).powi(2))
            .sqrt();
        if acc >= dist {
            return f;
        }
    }
    robot.len() - 1
}

/// Whether the path from t0 to frame g is at least `dist` long.
pub fn reaches(robot: &[[f32; 3]], t0: usize, g: usize, dist: f32) -> bool {
    let len: f32 = (t0 + 1..=g)
        .map(|f| {
            ((robot[f][0] - robot[f - 1][0]).powi(2) + (robot[f][1] - robot[f - 1][1]).powi(2))
                .sqrt()
        })
        .sum();
    len >= dist
}
