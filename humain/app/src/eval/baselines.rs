//! Baselines that need no training: constant velocity (reads the odometry) and straight
//! ahead (reads nothing: the sanity floor every learned planner must beat).

use humain_data::Dataset;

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

/// Straight ahead along the current heading (x forward in the t0 frame) at `speed_mps`:
/// P waypoints at `rate_hz`.
pub fn straight_ahead(speed_mps: f64, rate_hz: f64, p: usize) -> Vec<[f64; 2]> {
    (1..=p)
        .map(|k| [speed_mps * k as f64 / rate_hz, 0.0])
        .collect()
}

/// The mean speed (m/s) of the robot over the future paths of a dataset's samples: the
/// mean length of a future step times the data rate.
pub fn mean_future_speed(ds: &Dataset) -> crate::Result<f64> {
    let (mut sum, mut n) = (0.0f64, 0usize);
    for i in 0..ds.len() {
        let s = ds.sample_labels(i)?;
        let mut prev = [0.0f32, 0.0];
        for w in s.future.chunks_exact(2) {
            sum += ((w[0] - prev[0]) as f64).hypot((w[1] - prev[1]) as f64);
            prev = [w[0], w[1]];
            n += 1;
        }
    }
    if n == 0 {
        return Err(crate::Error::invalid(format!(
            "{} has no samples to take a mean speed from",
            ds.dir().display()
        )));
    }
    Ok(sum / n as f64 * ds.manifest().rate_hz as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_ahead_walks_the_x_axis() {
        assert_eq!(
            straight_ahead(1.2, 4.0, 3),
            vec![[0.3, 0.0], [0.6, 0.0], [0.8999999999999999, 0.0]]
        );
    }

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
