//! The deployable planner: a trained student that plans from a stream of camera frames.
//!
//! Frames arrive one at a time. Each new frame costs one CNN pass: its frame token goes
//! into a ring buffer of the last T tokens, and `plan(goal)` runs only the small
//! transformer and head over the buffer. D_s token width, T frames, P waypoints.

use crate::data::dataset::{IMAGENET_MEAN, IMAGENET_STD};
use crate::model::bundle::{load_model, LoadedModel};
use crate::model::Student;
use humain_autograd::{no_grad, Var};
use humain_tensor::Tensor;
use std::collections::VecDeque;
use std::path::Path;

/// RGB bytes (H x W x 3, row-major) -> [3, H, W] floats, ImageNet-normalised, as the
/// dataset loader does.
pub fn normalise_rgb(rgb: &[u8], w: usize, h: usize) -> Result<Tensor, String> {
    if rgb.len() != w * h * 3 {
        return Err(format!(
            "an RGB frame of {w}x{h} needs {} bytes, got {}",
            w * h * 3,
            rgb.len()
        ));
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
    Tensor::from_vec(out, &[3, h, w]).map_err(|e| e.to_string())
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
    pub fn from_checkpoint(path: &Path) -> Result<Planner, String> {
        match load_model(path)? {
            LoadedModel::Student(s) => Ok(Planner::new(s)),
            LoadedModel::Teacher(_) => Err(format!(
                "{} is a teacher: deploy a student (the teacher needs skeletons)",
                path.display()
            )),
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
    pub fn push_frame(&mut self, frame: &Tensor) -> Result<(), String> {
        let s = self.image_size();
        if frame.shape() != [3, s, s] {
            return Err(format!(
                "a frame must be [3, {s}, {s}], got {:?}",
                frame.shape()
            ));
        }
        let x = frame.reshape(&[1, 3, s, s]).map_err(|e| e.to_string())?;
        // On a pool of several threads, its ops without a wake-up each (`awake.rs`).
        let _awake = humain_kernels::awake::keep_awake();
        let tok = no_grad(|| self.student.frame_tokens(&Var::constant(x)))
            .map_err(|e| e.to_string())?
            .value();
        let d = self.student.config.student.dim;
        self.ring
            .push_back(tok.reshape(&[d]).map_err(|e| e.to_string())?);
        while self.ring.len() > self.frames_needed() {
            self.ring.pop_front();
        }
        Ok(())
    }
    /// Adds a frame as RGB bytes of the configured size.
    pub fn push_rgb(&mut self, rgb: &[u8], w: usize, h: usize) -> Result<(), String> {
        let s = self.image_size();
        if (w, h) != (s, s) {
            return Err(format!("this planner takes {s}x{s} frames, got {w}x{h}"));
        }
        self.push_frame(&normalise_rgb(rgb, w, h)?)
    }
    /// The P waypoints (x forward, y left, metres, in the current robot frame) towards
    /// `goal` (same frame).
    pub fn plan(&self, goal: [f32; 2]) -> Result<Vec<[f32; 2]>, String> {
        if !self.ready() {
            return Err(format!(
                "the planner has {} of the {} frames it needs",
                self.ring.len(),
                self.frames_needed()
            ));
        }
        if !goal.iter().all(|v| v.is_finite()) {
            return Err(format!("the goal {goal:?} is not finite"));
        }
        let toks: Vec<&Tensor> = self.ring.iter().collect();
        let tokens = Tensor::stack(&toks, 0)
            .and_then(|t| t.unsqueeze(0))
            .map_err(|e| e.to_string())?;
        let g = Tensor::from_vec(goal.to_vec(), &[1, 2]).map_err(|e| e.to_string())?;
        let _awake = humain_kernels::awake::keep_awake();
        let out = no_grad(|| {
            self.student
                .plan_from_tokens(&Var::constant(tokens), &Var::constant(g))
        })
        .map_err(|e| e.to_string())?;
        let v = out.traj.value().to_vec_f32();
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
                .forward(&Var::constant(images), &Var::constant(goal))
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
}
