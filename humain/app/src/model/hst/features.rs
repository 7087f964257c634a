//! HST's inputs, assembled on the host from a batch: every agent (the robot first, then the
//! M human slots) at every observed step, with its motion, facing and pose features and
//! whether it is there; and each human's constant-velocity extrapolation, which the
//! forecast's means are offsets from (and the reference the forecast is scored against).
//!
//! B batch, T observed steps, M humans, A = 1 + M agents, J = 30 keypoints, P future steps.

use crate::model::batch::ModelBatch;
use humain_tensor::{Result, Tensor};

/// Keypoint features per agent-step: J x 3.
pub const POSE_FEATURES: usize = 30 * 3;

/// One batch of HST inputs (model units where they are positions).
pub struct HstInput {
    /// [B, T, A, 4]: position and the displacement since the previous step (zero at the
    /// first step or after an absence), divided by the position unit.
    pub motion: Tensor,
    /// [B, T, A, 2]: facing (cos, sin); the robot's heading.
    pub facing: Tensor,
    /// [B, T, A, J 3]: pelvis-centred keypoints in metres (zeros for the robot).
    pub pose: Tensor,
    /// [B, T, A]: 1 where the agent is observed (the robot always).
    pub present: Tensor,
    /// [B, A]: 1 where the agent is observed at any step.
    pub tracked: Tensor,
    /// [B, M, P, 2]: each human's constant-velocity extrapolation, metres.
    pub constant_velocity: Tensor,
}

/// A human's constant-velocity future from its observed positions (T, with presence): the
/// last observed position moved on by the last observed step per step (at rest when the
/// step before it was not observed). None for a human never observed.
pub fn constant_velocity(pos: &[[f64; 2]], present: &[bool], p: usize) -> Option<Vec<[f64; 2]>> {
    let t = pos.len();
    let last = (0..t).rev().find(|&k| present[k])?;
    let v = if last > 0 && present[last - 1] {
        [
            pos[last][0] - pos[last - 1][0],
            pos[last][1] - pos[last - 1][1],
        ]
    } else {
        [0.0, 0.0]
    };
    Some(
        (1..=p)
            .map(|k| {
                let steps = (k + t - 1 - last) as f64;
                [pos[last][0] + v[0] * steps, pos[last][1] + v[1] * steps]
            })
            .collect(),
    )
}

/// A human's observed positions and whether it was observed, T each.
pub type Track = (Vec<[f64; 2]>, Vec<bool>);

/// Per sample and human: the human's track.
pub fn human_tracks(b: &ModelBatch) -> Vec<Vec<Track>> {
    let (t, m) = (b.pos.shape()[1], b.pos.shape()[2]);
    let (pos, present) = (b.pos.to_vec_f64(), b.present.to_vec_f64());
    (0..b.size)
        .map(|i| {
            (0..m)
                .map(|h| {
                    let at = |k: usize| (i * t + k) * m + h;
                    (
                        (0..t)
                            .map(|k| [pos[2 * at(k)], pos[2 * at(k) + 1]])
                            .collect(),
                        (0..t).map(|k| present[at(k)] != 0.0).collect(),
                    )
                })
                .collect()
        })
        .collect()
}

impl HstInput {
    pub fn from_batch(b: &ModelBatch, unit: f64) -> Result<HstInput> {
        let (n, t, m) = (b.size, b.pos.shape()[1], b.pos.shape()[2]);
        let p = b.future.shape()[1];
        let a = 1 + m;
        let inv = 1.0 / unit;
        let (robot, facing_h, kp) = (
            b.robot.to_vec_f64(),
            b.facing.to_vec_f64(),
            b.keypoints.to_vec_f64(),
        );
        let tracks = human_tracks(b);
        let mut motion = vec![0.0f64; n * t * a * 4];
        let mut facing = vec![0.0f64; n * t * a * 2];
        let mut pose = vec![0.0f64; n * t * a * POSE_FEATURES];
        let mut present = vec![0.0f64; n * t * a];
        let mut tracked = vec![0.0f64; n * a];
        let mut cv = vec![0.0f64; n * m * p * 2];
        for i in 0..n {
            tracked[i * a] = 1.0;
            for k in 0..t {
                let slot = (i * t + k) * a;
                // The robot: its odometry in the t0 frame.
                let r = &robot[(i * t + k) * 4..(i * t + k + 1) * 4];
                let prev = (k > 0).then(|| &robot[(i * t + k - 1) * 4..(i * t + k) * 4]);
                let d = prev.map_or([0.0, 0.0], |q| [r[0] - q[0], r[1] - q[1]]);
                motion[slot * 4..slot * 4 + 4]
                    .copy_from_slice(&[r[0], r[1], d[0], d[1]].map(|x| x * inv));
                facing[slot * 2..slot * 2 + 2].copy_from_slice(&r[2..4]);
                present[slot] = 1.0;
                for (h, (pos, here)) in tracks[i].iter().enumerate() {
                    if !here[k] {
                        continue;
                    }
                    let s = slot + 1 + h;
                    let d = if k > 0 && here[k - 1] {
                        [pos[k][0] - pos[k - 1][0], pos[k][1] - pos[k - 1][1]]
                    } else {
                        [0.0, 0.0]
                    };
                    motion[s * 4..s * 4 + 4]
                        .copy_from_slice(&[pos[k][0], pos[k][1], d[0], d[1]].map(|x| x * inv));
                    let src = ((i * t + k) * m + h) * 2;
                    facing[s * 2..s * 2 + 2].copy_from_slice(&facing_h[src..src + 2]);
                    let src = ((i * t + k) * m + h) * POSE_FEATURES;
                    pose[s * POSE_FEATURES..(s + 1) * POSE_FEATURES]
                        .copy_from_slice(&kp[src..src + POSE_FEATURES]);
                    present[s] = 1.0;
                    tracked[i * a + 1 + h] = 1.0;
                }
            }
            for (h, (pos, here)) in tracks[i].iter().enumerate() {
                if let Some(f) = constant_velocity(pos, here, p) {
                    let o = (i * m + h) * p * 2;
                    for (j, q) in f.iter().enumerate() {
                        cv[o + 2 * j] = q[0];
                        cv[o + 2 * j + 1] = q[1];
                    }
                }
            }
        }
        let dt = b.pos.dtype();
        let f = |v: Vec<f64>, shape: &[usize]| Tensor::from_f64s(&v, shape, dt);
        Ok(HstInput {
            motion: f(motion, &[n, t, a, 4])?,
            facing: f(facing, &[n, t, a, 2])?,
            pose: f(pose, &[n, t, a, POSE_FEATURES])?,
            present: f(present, &[n, t, a])?,
            tracked: f(tracked, &[n, a])?,
            constant_velocity: f(cv, &[n, m, p, 2])?,
        })
    }
}
