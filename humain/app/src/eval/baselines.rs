//! Baselines that need no training.

/// Constant velocity: extrapolates the robot's last observed displacement.
/// `history` is T x 4 = (x, y, cos yaw, sin yaw) in the t0 frame (the last row is t0);
/// returns P waypoints at the same rate.
pub fn constant_velocity(history: &[[f64; 4]], p: usize) -> Vec<[f64; 2]> {
    let t = history.len();
    let (vx, vy) = if t >= 2 {
        let (a, b) = (history[t - 2], history[t - 1]);
        (b[0] - a[0], b[1] - a[1])
    } else {
        (0.0, 0.0)
    };
    let origin = history.last().map(|h| [h[0], h[1]]).unwrap_or([0.0, 0.0]);
    (1..=p)
        .map(|k| [origin[0] + vx * k as f64, origin[1] + vy * k as f64])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extrapolates_the_last_step() {
        let h = [
            [-1.0, 0.0, 1.0, 0.0],
            [-0.5, 0.1, 1.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
        ];
        let p = constant_velocity(&h, 3);
        let want = [[0.5, -0.1], [1.0, -0.2], [1.5, -0.3]];
        for (a, b) in p.iter().zip(&want) {
            assert!(
                (a[0] - b[0]).abs() < 1e-12 && (a[1] - b[1]).abs() < 1e-12,
                "{p:?}"
            );
        }
        assert_eq!(constant_velocity(&h[2..], 2), vec![[0.0, 0.0], [0.0, 0.0]]);
    }
}
