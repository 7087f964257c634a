//! The deployable planner: a trained student (or an image-goal baseline) that plans from a
//! stream of camera frames.
//!
//! Frames arrive one at a time. For a student each new frame costs one CNN pass: its frame
//! token goes into a ring buffer of the last T tokens, and `plan(goal)` runs only the small
//! transformer and head over the buffer (`plan_with_odometry(goal, poses)` for a student
//! trained with the robot's odometry too). A baseline (GNM, ViNT, NoMaD) keeps the last T
//! frames themselves (GNM stacks them with the goal image, ViNT's goal token reads the
//! current frame with it), and `plan_to_image(goal_image)` runs the whole model.
//! D_s token width, T frames, P waypoints.

use crate::model::baselines::Baseline;
use crate::model::bundle::{load_model, LoadedModel};
use crate::model::Student;
use crate::{Error, Result};
use humain_autograd::{no_grad, Var};
use humain_data::dataset::{normalise_into, robot_history_in_last_frame};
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
    normalise_into(rgb, &mut out);
    Tensor::from_vec(out, &[3, h, w]).map_err(Error::from)
}

/// What plans: a student, or a baseline with the seed of its sampling (NoMaD). (One per
/// planner: the student's size is no reason to box it.)
#[allow(clippy::large_enum_variant)]
enum Model {
    Student(Student),
    Baseline(Baseline, u64),
}

pub struct Planner {
    model: Model,
    /// The last T entries, oldest first: frame tokens [D_s] for a student, normalised
    /// frames [3, H, W] for a baseline.
    ring: VecDeque<Tensor>,
}

impl Planner {
    pub fn new(student: Student) -> Planner {
        student_prepare(&student);
        Planner {
            model: Model::Student(student),
            ring: VecDeque::new(),
        }
    }
    /// A planner on a baseline; NoMaD's samples are drawn from `seed`, the same plan for
    /// the same frames.
    pub fn with_baseline(baseline: Baseline, seed: u64) -> Planner {
        use humain_nn::ModuleExt;
        baseline.prepare();
        Planner {
            model: Model::Baseline(baseline, seed),
            ring: VecDeque::new(),
        }
    }
    /// Loads a student or baseline checkpoint (a teacher needs privileged inputs and
    /// cannot deploy).
    pub fn from_checkpoint(path: &Path) -> Result<Planner> {
        Self::from_model(load_model(path)?, path)
    }
    /// [`Planner::from_checkpoint`] for a model already read from `path`.
    pub fn from_model(model: LoadedModel, path: &Path) -> Result<Planner> {
        match model {
            LoadedModel::Student(s) => Ok(Planner::new(s)),
            LoadedModel::Baseline(b) => Ok(Planner::with_baseline(
                b,
                crate::model::baselines::SAMPLING_SEED,
            )),
            LoadedModel::Teacher(_) => Err(Error::mismatch(format!(
                "{} is a teacher: deploy a student (the teacher needs skeletons)",
                path.display()
            ))),
            LoadedModel::Hst(_) => Err(Error::mismatch(format!(
                "{} is HST, which plans from tracked people and odometry, not frames: \
                 use HstMpcPlanner",
                path.display()
            ))),
        }
    }
    fn shapes(&self) -> &crate::model::ModelConfig {
        match &self.model {
            Model::Student(s) => &s.config,
            Model::Baseline(b, _) => &b.config().shapes,
        }
    }
    pub fn image_size(&self) -> usize {
        self.shapes().image_size
    }
    pub fn frames_needed(&self) -> usize {
        self.shapes().t_obs
    }
    /// Whether this planner is told its goal by an image (`plan_to_image`: GNM, ViNT,
    /// NoMaD) rather than coordinates (`plan`: the student).
    pub fn takes_goal_image(&self) -> bool {
        matches!(self.model, Model::Baseline(..))
    }
    /// True once T frames have been pushed.
    pub fn ready(&self) -> bool {
        self.ring.len() == self.frames_needed()
    }
    /// Forgets every pushed frame (a new run, or a camera that stalled): the planner is
    /// as loaded, and needs T frames again.
    pub fn reset(&mut self) {
        self.ring.clear();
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
        let entry = match &self.model {
            Model::Student(student) => {
                let x = frame.reshape(&[1, 3, s, s])?;
                // On a pool of several threads, its ops without a wake-up each
                // (`humain_nn::WorkScope`).
                let _scope = humain_nn::WorkScope::begin();
                let tok = no_grad(|| student.frame_tokens(&Var::constant(x)))?.value();
                tok.reshape(&[student.config.student.dim])?
            }
            Model::Baseline(..) => frame.contiguous(),
        };
        self.ring.push_back(entry);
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
        match &self.model {
            Model::Student(s) => s.takes_odometry(),
            Model::Baseline(..) => false,
        }
    }
    /// For a baseline: the P waypoints towards the place seen in `goal_image` (a
    /// normalised frame [3, H, W] of the same camera, taken at the goal).
    pub fn plan_to_image(&self, goal_image: &Tensor) -> Result<Vec<[f32; 2]>> {
        let Model::Baseline(b, seed) = &self.model else {
            return Err(Error::mismatch(
                "this student is told its goal by coordinates: use plan (humain infer --goal X,Y)",
            ));
        };
        self.check_ready()?;
        let s = self.image_size();
        if goal_image.shape() != [3, s, s] {
            return Err(Error::mismatch(format!(
                "the goal image must be [3, {s}, {s}], got {:?}",
                goal_image.shape()
            )));
        }
        let frames: Vec<&Tensor> = self.ring.iter().collect();
        let images = Tensor::stack(&frames, 0).and_then(|t| t.unsqueeze(0))?;
        let goal = goal_image.unsqueeze(0)?;
        let _scope = humain_nn::WorkScope::begin();
        let plan = b.plan(&Var::constant(images), &Var::constant(goal), *seed)?;
        finite_waypoints(plan.traj.to_vec_f32(), b.config().kind.name())
    }
    /// `plan_to_image` from RGB bytes of the configured size.
    pub fn plan_to_image_rgb(&self, rgb: &[u8], w: usize, h: usize) -> Result<Vec<[f32; 2]>> {
        let s = self.image_size();
        if (w, h) != (s, s) {
            return Err(Error::mismatch(format!(
                "this planner takes {s}x{s} goal images, got {w}x{h}"
            )));
        }
        self.plan_to_image(&normalise_rgb(rgb, w, h)?)
    }
    fn check_ready(&self) -> Result<()> {
        if !self.ready() {
            return Err(Error::invalid(format!(
                "the planner has {} of the {} frames it needs",
                self.ring.len(),
                self.frames_needed()
            )));
        }
        Ok(())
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
        let Model::Student(student) = &self.model else {
            return Err(Error::mismatch(
                "this baseline is told its goal by an image: use plan_to_image (humain infer --goal-image FILE)",
            ));
        };
        self.check_ready()?;
        if !goal.iter().all(|v| v.is_finite()) {
            return Err(Error::invalid(format!("the goal {goal:?} is not finite")));
        }
        let toks: Vec<&Tensor> = self.ring.iter().collect();
        let tokens = Tensor::stack(&toks, 0).and_then(|t| t.unsqueeze(0))?;
        let g = Tensor::from_vec(goal.to_vec(), &[1, 2])?;
        let _scope = humain_nn::WorkScope::begin();
        let out = no_grad(|| {
            let odometry = odometry.map(Var::constant);
            student.plan_from_tokens(&Var::constant(tokens), &Var::constant(g), odometry.as_ref())
        })?;
        finite_waypoints(out.traj.value().to_vec_f32(), "student")
    }
}

/// [x0, y0, x1, ...] as waypoints, or an error if any is not finite.
fn finite_waypoints(v: Vec<f32>, who: &str) -> Result<Vec<[f32; 2]>> {
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(Error::NonFinite(format!(
            "the {who} planned a non-finite waypoint (step {}: {}); its weights may be corrupt",
            i / 2,
            v[i]
        )));
    }
    Ok(v.chunks(2).map(|c| [c[0], c[1]]).collect())
}

/// Eval mode, and the layers keep their weights' packings (`ModuleExt::prepare`).
fn student_prepare(s: &Student) {
    use humain_nn::ModuleExt;
    s.prepare();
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
        let Model::Student(student) = &p.model else {
            unreachable!()
        };
        let batch = no_grad(|| student.forward(&Var::constant(images), &Var::constant(goal), None))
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
        let Model::Student(student) = &p.model else {
            unreachable!()
        };
        let batch = no_grad(|| {
            student.forward(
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

    #[test]
    fn a_baseline_plans_to_a_goal_image_as_its_batch_plan_does() {
        use crate::model::baselines::{BaselineConfig, BaselineKind};
        for kind in BaselineKind::ALL {
            let c = BaselineConfig::tiny(kind);
            let b = Baseline::new(&c, &mut humain_nn::Init::f32(2)).unwrap();
            let mut p = Planner::with_baseline(b, 11);
            assert!(p.takes_goal_image() && !p.takes_odometry());
            let s = c.shapes.image_size;
            let mut rng = Rng::new(5);
            let frames: Vec<Tensor> = (0..c.shapes.t_obs + 2)
                .map(|_| rng.uniform_tensor(&[3, s, s], -2.0, 2.0, DType::F32))
                .collect();
            let goal = rng.uniform_tensor(&[3, s, s], -2.0, 2.0, DType::F32);
            assert!(p.plan_to_image(&goal).is_err(), "not ready before T frames");
            for f in &frames {
                p.push_frame(f).unwrap();
            }
            let streamed = p.plan_to_image(&goal).unwrap();
            assert!(p
                .plan([1.0, 0.0])
                .unwrap_err()
                .to_string()
                .contains("plan_to_image"));
            let last: Vec<&Tensor> = frames[2..].iter().collect();
            let images = Tensor::stack(&last, 0).unwrap().unsqueeze(0).unwrap();
            let Model::Baseline(b, seed) = &p.model else {
                unreachable!()
            };
            let batch = b
                .plan(
                    &Var::constant(images),
                    &Var::constant(goal.unsqueeze(0).unwrap()),
                    *seed,
                )
                .unwrap()
                .traj
                .to_vec_f32();
            assert_eq!(streamed.len(), c.shapes.t_pred);
            for (x, y) in streamed.iter().flatten().zip(&batch) {
                assert!((x - y).abs() < 1e-5, "{kind:?}: streamed {x} vs batch {y}");
            }
            assert!(p.plan_to_image_rgb(&[0u8; 12], 2, 2).is_err());
        }
        // A student refuses a goal image.
        let student = Student::new(&ModelConfig::tiny(), &mut humain_nn::Init::f32(1)).unwrap();
        let p = Planner::new(student);
        assert!(p
            .plan_to_image(&Tensor::zeros(&[3, 64, 64], DType::F32))
            .is_err());
    }
}
