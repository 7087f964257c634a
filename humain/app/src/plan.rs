//! The deployable planner: a trained student that plans from a stream of camera frames.
//!
//! Frames arrive one at a time. Each new frame costs one CNN pass: its frame token goes
//! into a ring buffer of the last T tokens, and `plan(goal)` runs only the small
//! transformer and head over the buffer (`plan_with_odometry(goal, poses)` for a student
//! trained with the robot's odometry too). D_s token width, T frames, P waypoints.

use crate::model::bundle::{load_model, LoadedModel};
use crate::model::Student;
use crate::{Error, Result};
use humain_autograd::{no_grad, Var};
use humain_data::dataset::{robot_history_in_last_frame, IMAGENET_MEAN, IMAGENET_STD};
use humain_tensor::Tensor;
use std::collections::VecDeque;
use std::path::Path;

/// RGB bytes (H x W x 3, row-major) -> [3, H, W] floats, ImageNet-normalised, as the
/// dataset loader does.
pub fn normalise_rgb(rgb: &[u8], w: usize, h: usize) -> Result<Tensor> {
    if rgb.len() != w * h * 3 {
        return Err(Error::invalid(format!(
            "an RGB frame of {w}x{h} needs {} bytes, got {}",
            w * h * 3,
            rgb.len()
        )));
    }
    let mut out = Vec::with_capacity(3 * w * h);
    for ch in 0..3 {
        let (mu, sd) = (IMAGENET_MEAN[ch], IMAGENET_STD[ch]);
        out.extend(
            rgb.iter()
                .skip(ch)
                .step_by(3)
                .map(|&v| (v as f32 / 255.0 - mu) / sd),
        );
    }
    Tensor::from_vec(out, &[3, h, w]).map_err(Error::from)
}

pub struct Planner {
    student: Student,
    /// The last T frame tokens, oldest first, each [D_s].
    ring: VecDeque<Tensor>,
}

impl Planner {
    pub fn new(student: Student) -> Planner {
        student_eval(&student);
        Planner {
            student,
            ring: VecDeque::new(),
        }
    }
    /// Loads a student checkpoint (a teacher needs privileged inputs and cannot deploy).
    pub fn from_checkpoint(path: &Path) -> Result<Planner> {
        match load_model(path)? {
            LoadedModel::Student(s) => Ok(Planner::new(s)),
            LoadedModel::Teacher(_) => Err(Error::mismatch(format!(
                "{} is a teacher: deploy a student (the teacher needs skeletons)",
                path.display()
            ))),
        }
    }
    pub fn image_size(&self) -> usize {
        self.student.config.image_size
    }
    pub fn frames_needed(&self) -> usize {
        self.student.config.t_obs
    }
    /// True once T frames have been pushed.
    pub fn ready(&self) -> bool {
        self.ring.len() == self.frames_needed()
    }
    /// Adds a normalised frame [3, H, W]; the oldest drops out after T.
    pub fn push_frame(&mut self, frame: &Tensor) -> Result<()> {
        let s = self.image_size();
        if frame.shape() != [3, s, s] {
            return Err(Error::mismatch(format!(
                "a frame must be [3, {s}, {s}], got {:?}",
                frame.shape()
            )));
        }
        let x = frame.reshape(&[1, 3, s, s])?;
        // On a pool of several threads, its ops without a wake-up each (`humain_nn::WorkScope`).
        let _scope = humain_nn::WorkScope::begin();
        let tok = no_grad(|| self.student.frame_tokens(&Var::constant(x)))?.value();
        let d = self.student.config.student.dim;
        self.ring.push_back(tok.reshape(&[d])?);
        while self.ring.len() > self.frames_needed() {
            self.ring.pop_front();
        }
        Ok(())
    }
    /// Adds a frame as RGB bytes of the configured size.
    pub fn push_rgb(&mut self, rgb: &[u8], w: usize, h: usize) -> Result<()> {
        let s = self.image_size();
        if (w, h) != (s, s) {
            return Err(Error::mismatch(format!(
                "this planner takes {s}x{s} frames, got {w}x{h}"
            )));
        }
        self.push_frame(&normalise_rgb(rgb, w, h)?)
    }
    /// Whether this planner's student also needs the robot's odometry
    /// (`plan_with_odometry`); the paper's student does not.
    pub fn takes_odometry(&self) -> bool {
        self.student.takes_odometry()
    }
    /// The P waypoints (x forward, y left, metres, in the current robot frame) towards
    /// `goal` (same frame).
    pub fn plan(&self, goal: [f32; 2]) -> Result<Vec<[f32; 2]>> {
        if self.takes_odometry() {
            return Err(Error::mismatch("this student also plans from the robot's odometry: use plan_with_odometry (humain infer --odometry)"));
        }
        self.plan_inner(goal, None)
    }
    /// As `plan`, for a student trained with `StudentConfig::odometry`: `poses` are the
    /// robot's T observed poses (x, y in metres, yaw in radians; at the frames' times,
    /// oldest first) in any fixed frame, such as the odometry's own. They are re-expressed
    /// in the robot frame of the last, as the dataset's robot history is.
    pub fn plan_with_odometry(&self, goal: [f32; 2], poses: &[[f32; 3]]) -> Result<Vec<[f32; 2]>> {
        if !self.takes_odometry() {
            return Err(Error::mismatch(
                "this student plans from frames and the goal alone: use plan",
            ));
        }
        let t = self.frames_needed();
        if poses.len() != t {
            return Err(Error::invalid(format!(
                "the odometry needs the {t} poses of the observed frames, got {}",
                poses.len()
            )));
        }
        if !poses.iter().flatten().all(|v| v.is_finite()) {
            return Err(Error::invalid(format!(
                "the odometry {poses:?} is not finite"
            )));
        }
        let r = Tensor::from_vec(robot_history_in_last_frame(poses), &[1, t, 4])?;
        self.plan_inner(goal, Some(r))
    }
    fn plan_inner(&self, goal: [f32; 2], odometry: Option<Tensor>) -> Result<Vec<[f32; 2]>> {
        if !self.ready() {
            return Err(Error::invalid(format!(
                "the planner has {} of the {} frames it needs",
                self.ring.len(),
                self.frames_needed()
            )));
        }
        if !goal.iter().all(|v| v.is_finite()) {
            return Err(Error::invalid(format!("the goal {goal:?} is not finite")));
        }
        let toks: Vec<&Tensor> = self.ring.iter().collect();
        let tokens = Tensor::stack(&toks, 0).and_then(|t| t.unsqueeze(0))?;
        let g = Tensor::from_vec(goal.to_vec(), &[1, 2])?;
        let _scope = humain_nn::WorkScope::begin();
        let out = no_grad(|| {
            let odometry = odometry.map(Var::constant);
            self.student.plan_from_tokens(
                &Var::constant(tokens),
                &Var::constant(g),
                odometry.as_ref(),
            )
        })?;
        let v = out.traj.value().to_vec_f32();
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            return Err(Error::NonFinite(format!(
                "the student planned a non-finite waypoint (step {}: {}); its weights may be corrupt",
                i / 2,
                v[i]
            )));
        }
        Ok(v.chunks(2).map(|c| [c[0], c[1]]).collect())
    }
}

fn student_eval(s: &Student) {
    use humain_nn::ModuleExt;
    s.eval();
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ModelConfig;
    use humain_tensor::{DType, Rng};

    #[test]
    fn streamed_plans_equal_the_batch_forward() {
        let c = ModelConfig::tiny();
        let student = Student::new(&c, &mut humain_nn::Init::f32(3)).unwrap();
        let mut rng = Rng::new(4);
        let s = c.image_size;
        // Eight frames streamed; the plan uses the last six.
        let frames: Vec<Tensor> = (0..8)
            .map(|_| rng.uniform_tensor(&[3, s, s], -2.0, 2.0, DType::F32))
            .collect();
        let mut p = Planner::new(student);
        assert!(p.plan([1.0, 0.0]).is_err(), "not ready before T frames");
        for f in &frames {
            p.push_frame(f).unwrap();
        }
        let streamed = p.plan([3.0, -1.0]).unwrap();
        let last: Vec<&Tensor> = frames[2..].iter().collect();
        let images = Tensor::stack(&last, 0).unwrap().unsqueeze(0).unwrap();
        let goal = Tensor::from_vec(vec![3.0f32, -1.0], &[1, 2]).unwrap();
        let batch = no_grad(|| {
            p.student
                .forward(&Var::constant(images), &Var::constant(goal), None)
        })
        .unwrap()
        .traj
        .value()
        .to_vec_f32();
        assert_eq!(streamed.len(), c.t_pred);
        for (a, b) in streamed.iter().flat_map(|w| w.iter()).zip(&batch) {
            assert!((a - b).abs() < 1e-4, "streamed {a} vs batch {b}");
        }
        assert!(p.push_rgb(&[0u8; 10], 2, 2).is_err());
        assert!(p.plan([f32::NAN, 0.0]).is_err());
    }

    #[test]
    fn an_odometry_student_plans_from_the_poses_as_its_batch_forward_does() {
        let mut c = ModelConfig::tiny();
        c.student.odometry = true;
        let student = Student::new(&c, &mut humain_nn::Init::f32(6)).unwrap();
        let mut rng = Rng::new(8);
        let s = c.image_size;
        let frames: Vec<Tensor> = (0..c.t_obs)
            .map(|_| rng.uniform_tensor(&[3, s, s], -2.0, 2.0, DType::F32))
            .collect();
        let mut p = Planner::new(student);
        for f in &frames {
            p.push_frame(f).unwrap();
        }
        assert!(p.takes_odometry());
        assert!(p
            .plan([3.0, -1.0])
            .unwrap_err()
            .to_string()
            .contains("odometry"));
        // Driving forward at 1 m/s while turning left a little.
        let poses: Vec<[f32; 3]> = (0..c.t_obs)
            .map(|k| {
                let back = (c.t_obs - 1 - k) as f32;
                [-0.25 * back, 0.02 * back * back, -0.05 * back]
            })
            .collect();
        let streamed = p.plan_with_odometry([3.0, -1.0], &poses).unwrap();
        let r: Vec<f32> = poses
            .iter()
            .flat_map(|&[x, y, yaw]| [x, y, yaw.cos(), yaw.sin()])
            .collect();
        let odometry = Tensor::from_vec(r, &[1, c.t_obs, 4]).unwrap();
        let refs: Vec<&Tensor> = frames.iter().collect();
        let images = Tensor::stack(&refs, 0).unwrap().unsqueeze(0).unwrap();
        let goal = Tensor::from_vec(vec![3.0f32, -1.0], &[1, 2]).unwrap();
        let batch = no_grad(|| {
            p.student.forward(
                &Var::constant(images),
                &Var::constant(goal),
                Some(&Var::constant(odometry)),
            )
        })
        .unwrap()
        .traj
        .value()
        .to_vec_f32();
        for (a, b) in streamed.iter().flat_map(|w| w.iter()).zip(&batch) {
            assert!((a - b).abs() < 1e-4, "streamed {a} vs batch {b}");
        }
        // The same poses in another fixed frame (turned and shifted), the same plan.
        let (turn, shift) = (0.7f32, [3.0f32, -2.0]);
        let moved: Vec<[f32; 3]> = poses
            .iter()
            .map(|&[x, y, yaw]| {
                let (c, s) = (turn.cos(), turn.sin());
                [
                    c * x - s * y + shift[0],
                    s * x + c * y + shift[1],
                    yaw + turn,
                ]
            })
            .collect();
        let again = p.plan_with_odometry([3.0, -1.0], &moved).unwrap();
        for (a, b) in again.iter().flatten().zip(streamed.iter().flatten()) {
            assert!((a - b).abs() < 1e-4, "in another frame {a} vs {b}");
        }
        // Other poses, another plan; a wrong count or a NaN is an error.
        let standing = vec![[0.0f32; 3]; c.t_obs];
        assert_ne!(
            p.plan_with_odometry([3.0, -1.0], &standing).unwrap(),
            streamed
        );
        assert!(p.plan_with_odometry([3.0, -1.0], &poses[1..]).is_err());
        let mut bad = poses.clone();
        bad[0][1] = f32::NAN;
        assert!(p.plan_with_odometry([3.0, -1.0], &bad).is_err());
    }
}
