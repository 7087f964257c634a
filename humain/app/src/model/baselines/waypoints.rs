//! The output of GNM and ViNT: one vector per sample of P waypoint steps (x, y, in
//! `step_unit_m`), P headings (cos, sin) and the temporal distance to the goal, as the
//! published models predict them. Steps are summed into the path (a cumulative sum, as the
//! published models do with their normalised deltas) and headings normalised to unit
//! vectors.
//!
//! B batch, P waypoints.

use humain_autograd::Var;
use humain_tensor::{DType, Result, Tensor};

/// The temporal distance is predicted in plan horizons: frames to the goal / P, so that a
/// goal 50 frames ahead at P = 12 is about 4 (the published models use raw frame counts of
/// at most 20, near the same range).
pub fn distance_target(goal_steps: &[usize], p: usize, dtype: DType) -> Result<Tensor> {
    let v: Vec<f64> = goal_steps.iter().map(|&s| s as f64 / p as f64).collect();
    Tensor::from_f64s(&v, &[goal_steps.len(), 1], dtype)
}

/// What GNM and ViNT predict.
pub struct WaypointOutput {
    /// [B, P, 2] positions in the t0 robot frame, metres.
    pub traj: Var,
    /// [B, P, 2] unit (cos, sin) headings.
    pub heading: Var,
    /// [B, 1] frames to the goal / P.
    pub distance: Var,
}

/// The width of the raw prediction for P waypoints: 2P steps, 2P headings, 1 distance.
pub fn raw_width(p: usize) -> usize {
    4 * p + 1
}

/// The lower-triangular ones [P, P]: L x is the running sum of x along its P axis.
pub fn running_sum_matrix(p: usize, dtype: DType) -> Result<Tensor> {
    let v: Vec<f64> = (0..p * p)
        .map(|k| if k % p <= k / p { 1.0 } else { 0.0 })
        .collect();
    Tensor::from_f64s(&v, &[p, p], dtype)
}

/// Steps [B, P, 2] in `step_unit_m` -> positions [B, P, 2] in metres.
pub fn steps_to_path(steps: &Var, step_unit_m: f64) -> Result<Var> {
    let p = steps.shape()[1];
    let l = Var::constant(running_sum_matrix(p, steps.dtype())?);
    l.matmul(steps)?.mul_scalar(step_unit_m)
}

/// raw [B, 4P + 1] -> the waypoints, headings and distance.
pub fn split_raw(raw: &Var, p: usize, step_unit_m: f64) -> Result<WaypointOutput> {
    let b = raw.shape()[0];
    let steps = raw.narrow(1, 0, 2 * p)?.reshape(&[b, p, 2])?;
    let h = raw.narrow(1, 2 * p, 2 * p)?.reshape(&[b, p, 2])?;
    // h / |h|, with a floor so a zero vector has a gradient and no NaN.
    let norm = h.square()?.sum(&[-1], true)?.add_scalar(1e-8)?.sqrt()?;
    Ok(WaypointOutput {
        traj: steps_to_path(&steps, step_unit_m)?,
        heading: h.div(&norm)?,
        distance: raw.narrow(1, 4 * p, 1)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_sum_into_the_path() {
        let steps = Tensor::from_vec(vec![1.0f64, 0.0, 1.0, 2.0, 0.5, -1.0], &[1, 3, 2]).unwrap();
        let path = steps_to_path(&Var::constant(steps), 2.0).unwrap().value();
        assert_eq!(path.to_vec_f64(), vec![2.0, 0.0, 4.0, 4.0, 5.0, 2.0]);
    }

    #[test]
    fn raw_outputs_split_into_unit_headings_and_a_distance() {
        let p = 2;
        let raw: Vec<f64> = vec![1.0, 0.0, 1.0, 0.0, 3.0, 4.0, 0.0, -2.0, 7.0];
        let raw = Var::constant(Tensor::from_vec(raw, &[1, raw_width(p)]).unwrap());
        let o = split_raw(&raw, p, 0.5).unwrap();
        assert_eq!(o.traj.value().to_vec_f64(), vec![0.5, 0.0, 1.0, 0.0]);
        let h = o.heading.value().to_vec_f64();
        for (a, b) in h.iter().zip([0.6, 0.8, 0.0, -1.0]) {
            assert!((a - b).abs() < 1e-6, "{h:?}");
        }
        assert_eq!(o.distance.value().to_vec_f64(), vec![7.0]);
        let d = distance_target(&[24, 6], 12, DType::F64).unwrap();
        assert_eq!(d.to_vec_f64(), vec![2.0, 0.5]);
    }
}
