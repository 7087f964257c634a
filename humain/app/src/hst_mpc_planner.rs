//! The deployable HST + MPC planner: given the robot's odometry, the people it tracks
//! (each one's position, facing and 3-D keypoints at the observed steps) and a goal, HST
//! forecasts the people and the MPC plans the next P waypoints around them. Called once
//! per data step (4 Hz in our data), it warm-starts each plan from the previous one moved
//! on by a step; `reset` drops that (after a pause or a jump).
//!
//! Frames: people and the goal in the current robot frame (x forward, y left, metres),
//! keypoints pelvis-centred in the same axes (z up), as the dataset stores them; the
//! odometry as poses (x, y, yaw) in one fixed frame, oldest first.

use crate::model::batch::ModelBatch;
use crate::model::bundle::{load_model, LoadedModel};
use crate::model::hst::forecast::forecast_batch;
use crate::model::hst::Hst;
use crate::mpc::{self, cem::shift_warm_start, mpc_seed, sample_problem, HumanForecast};
use crate::{Error, Result};
use humain_data::dataset::robot_history_in_last_frame;
use humain_nn::ModuleExt;
use humain_tensor::{DType, Tensor};
use std::path::Path;

/// Keypoints per person, as the dataset's skeleton.
pub const KEYPOINTS: usize = 30;

/// One person at one observed step.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Observation {
    pub pos: [f32; 2],
    /// (cos, sin) of the direction the person faces.
    pub facing: [f32; 2],
    /// KEYPOINTS x (x, y, z), pelvis-centred.
    pub keypoints: Vec<[f32; 3]>,
}

/// A tracked person: an observation (or none) per observed step, oldest first.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct TrackedPerson {
    pub steps: Vec<Option<Observation>>,
}

/// A plan and the forecasts it was made around.
#[derive(Clone, Debug)]
pub struct HstMpcPlan {
    /// P waypoints in the current robot frame.
    pub waypoints: Vec<[f32; 2]>,
    /// One per person planned around (at most M: the nearest at their last observation).
    pub forecasts: Vec<HumanForecast>,
}

pub struct HstMpcPlanner {
    hst: Hst,
    rate_hz: f64,
    warm: Option<Vec<[f64; 2]>>,
    plans: u64,
}

impl HstMpcPlanner {
    /// `rate_hz`: the rate of the observed steps and of the plan's waypoints (the rate of
    /// the data HST was trained on).
    pub fn new(hst: Hst, rate_hz: f64) -> Result<HstMpcPlanner> {
        use humain_schema::limits::{MAX_STEP_RATE_HZ, MIN_STEP_RATE_HZ};
        if !(rate_hz.is_finite() && (MIN_STEP_RATE_HZ..=MAX_STEP_RATE_HZ).contains(&rate_hz)) {
            return Err(Error::invalid(format!(
                "the rate {rate_hz} Hz is not in [{MIN_STEP_RATE_HZ}, {MAX_STEP_RATE_HZ}]"
            )));
        }
        hst.prepare();
        Ok(HstMpcPlanner {
            hst,
            rate_hz,
            warm: None,
            plans: 0,
        })
    }

    pub fn from_checkpoint(path: &Path, rate_hz: f64) -> Result<HstMpcPlanner> {
        match load_model(path)? {
            LoadedModel::Hst(h) => Self::new(h, rate_hz),
            other => Err(Error::mismatch(format!(
                "{} is a {}, not HST: it plans from camera frames (humain infer --frames)",
                path.display(),
                other.kind()
            ))),
        }
    }

    pub fn steps_needed(&self) -> usize {
        self.hst.config.shapes.t_obs
    }

    /// Forgets the previous plan (the next starts cold).
    pub fn reset(&mut self) {
        self.warm = None;
    }

    fn check(&self, goal: [f32; 2], odometry: &[[f32; 3]], people: &[TrackedPerson]) -> Result<()> {
        let t = self.steps_needed();
        if odometry.len() != t {
            return Err(Error::invalid(format!(
                "the odometry needs the {t} poses of the observed steps, got {}",
                odometry.len()
            )));
        }
        if !odometry
            .iter()
            .flatten()
            .chain(&goal)
            .all(|v| v.is_finite())
        {
            return Err(Error::invalid("the odometry or the goal is not finite"));
        }
        for (i, p) in people.iter().enumerate() {
            if p.steps.len() != t {
                return Err(Error::invalid(format!(
                    "person {i} has {} steps, not the {t} observed",
                    p.steps.len()
                )));
            }
            for o in p.steps.iter().flatten() {
                let finite = o
                    .pos
                    .iter()
                    .chain(&o.facing)
                    .chain(o.keypoints.iter().flatten());
                if o.keypoints.len() != KEYPOINTS || !finite.copied().all(f32::is_finite) {
                    return Err(Error::invalid(format!(
                        "person {i}: an observation needs finite values and {KEYPOINTS} keypoints (got {})",
                        o.keypoints.len()
                    )));
                }
            }
        }
        Ok(())
    }

    /// The batch of one the forecaster reads.
    fn batch(
        &self,
        goal: [f32; 2],
        odometry: &[[f32; 3]],
        people: &[&TrackedPerson],
    ) -> Result<ModelBatch> {
        let c = &self.hst.config.shapes;
        let (t, m, p) = (c.t_obs, c.max_humans, c.t_pred);
        let mut pos = vec![0.0f32; t * m * 2];
        let mut facing = vec![0.0f32; t * m * 2];
        let mut kp = vec![0.0f32; t * m * KEYPOINTS * 3];
        let mut present = vec![0.0f32; t * m];
        for (h, person) in people.iter().enumerate() {
            for (k, o) in person.steps.iter().enumerate() {
                let Some(o) = o else { continue };
                let s = k * m + h;
                pos[2 * s..2 * s + 2].copy_from_slice(&o.pos);
                facing[2 * s..2 * s + 2].copy_from_slice(&o.facing);
                for (j, q) in o.keypoints.iter().enumerate() {
                    kp[(s * KEYPOINTS + j) * 3..(s * KEYPOINTS + j) * 3 + 3].copy_from_slice(q);
                }
                present[s] = 1.0;
            }
        }
        let f = |v: Vec<f32>, s: &[usize]| Tensor::from_vec(v, s).map_err(Error::from);
        Ok(ModelBatch {
            size: 1,
            indices: vec![0],
            images: Tensor::zeros(&[1, t, 3, 0, 0], DType::F32),
            robot: f(robot_history_in_last_frame(odometry), &[1, t, 4])?,
            goal: f(goal.to_vec(), &[1, 2])?,
            keypoints: f(kp, &[1, t, m, KEYPOINTS, 3])?,
            pos: f(pos, &[1, t, m, 2])?,
            facing: f(facing, &[1, t, m, 2])?,
            present: f(present, &[1, t, m])?,
            future: Tensor::zeros(&[1, p, 2], DType::F32),
            human_future: Tensor::zeros(&[1, m, p, 2], DType::F32),
            human_future_mask: Tensor::zeros(&[1, m, p], DType::F32),
            future_heading: Tensor::zeros(&[1, p, 2], DType::F32),
            goal_image: Tensor::zeros(&[1, 3, 0, 0], DType::F32),
            goal_steps: vec![0],
        })
    }

    /// The next P waypoints toward `goal` around the forecast `people`, from `odometry`
    /// (the T observed poses). Beyond M people, the M nearest at their last observation.
    pub fn plan(
        &mut self,
        goal: [f32; 2],
        odometry: &[[f32; 3]],
        people: &[TrackedPerson],
    ) -> Result<HstMpcPlan> {
        self.check(goal, odometry, people)?;
        let c = &self.hst.config;
        let last_seen = |p: &TrackedPerson| {
            p.steps
                .iter()
                .rev()
                .flatten()
                .next()
                .map(|o| o.pos[0].hypot(o.pos[1]))
        };
        let mut seen: Vec<(&TrackedPerson, f32)> = people
            .iter()
            .filter_map(|p| last_seen(p).map(|d| (p, d)))
            .collect();
        seen.sort_by(|a, b| a.1.total_cmp(&b.1));
        seen.truncate(c.shapes.max_humans);
        let chosen: Vec<&TrackedPerson> = seen.iter().map(|s| s.0).collect();
        let b = self.batch(goal, odometry, &chosen)?;
        let forecasts: Vec<HumanForecast> = forecast_batch(&self.hst, &b)?.people[0]
            .iter()
            .flatten()
            .cloned()
            .collect();
        let history: Vec<[f64; 4]> = b
            .robot
            .to_vec_f64()
            .chunks(4)
            .map(|r| [r[0], r[1], r[2], r[3]])
            .collect();
        let problem = sample_problem(
            &history,
            [goal[0] as f64, goal[1] as f64],
            &forecasts,
            &c.mpc,
            self.rate_hz,
            c.shapes.t_pred,
        );
        let seed = mpc_seed(self.plans as usize);
        let plan = mpc::plan(&problem, &c.mpc, self.warm.as_deref(), seed);
        self.plans += 1;
        self.warm = Some(shift_warm_start(&plan.controls));
        Ok(HstMpcPlan {
            waypoints: plan
                .path
                .iter()
                .map(|q| [q[0] as f32, q[1] as f32])
                .collect(),
            forecasts,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::hst::HstConfig;
    use humain_nn::Init;

    fn person(at: [f32; 2], t: usize) -> TrackedPerson {
        TrackedPerson {
            steps: (0..t)
                .map(|k| {
                    Some(Observation {
                        pos: [at[0] - 0.3 * (t - 1 - k) as f32, at[1]],
                        facing: [1.0, 0.0],
                        keypoints: vec![[0.0, 0.0, 0.5]; KEYPOINTS],
                    })
                })
                .collect(),
        }
    }

    #[test]
    fn plans_around_tracked_people_and_refuses_bad_input() {
        let hst = Hst::new(&HstConfig::tiny(), &mut Init::f32(2)).unwrap();
        let mut planner = HstMpcPlanner::new(hst, 4.0).unwrap();
        let t = planner.steps_needed();
        let odometry: Vec<[f32; 3]> = (0..t).map(|k| [0.3 * k as f32, 0.0, 0.0]).collect();
        // Twelve people, more than the ten slots: the ten nearest are forecast.
        let people: Vec<TrackedPerson> =
            (0..12).map(|i| person([2.0 + i as f32, 1.0], t)).collect();
        let plan = planner.plan([10.0, 0.0], &odometry, &people).unwrap();
        assert_eq!(plan.waypoints.len(), 12);
        assert_eq!(plan.forecasts.len(), 10);
        assert!(plan.waypoints.iter().flatten().all(|v| v.is_finite()));
        // A second call warm-starts and still plans; nobody at all plans too.
        assert_eq!(
            planner
                .plan([10.0, 0.0], &odometry, &[])
                .unwrap()
                .forecasts
                .len(),
            0
        );
        let mut bad = people[0].clone();
        bad.steps[1].as_mut().unwrap().keypoints.pop();
        let e = planner
            .plan([10.0, 0.0], &odometry, &[bad])
            .unwrap_err()
            .to_string();
        assert!(e.contains("30 keypoints"), "{e}");
        let e = planner
            .plan([f32::NAN, 0.0], &odometry, &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("not finite"), "{e}");
        let e = planner
            .plan([1.0, 0.0], &odometry[1..], &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("poses"), "{e}");
    }

    /// An HST whose weights are NaN forecasts NaN people: an error of kind NonFinite, never
    /// a plan made around people the MPC cannot see.
    #[test]
    fn nan_forecasts_are_an_error_not_a_plan() {
        use humain_nn::ModuleExt;
        let hst = Hst::new(&HstConfig::tiny(), &mut Init::f32(2)).unwrap();
        for (_, v) in hst.named_parameters() {
            let nan = v.value().mul_scalar(f64::NAN).unwrap();
            v.set_value(nan).unwrap();
        }
        let mut planner = HstMpcPlanner::new(hst, 4.0).unwrap();
        let t = planner.steps_needed();
        let odometry: Vec<[f32; 3]> = (0..t).map(|k| [0.3 * k as f32, 0.0, 0.0]).collect();
        // Nobody to forecast: a plan.
        assert!(planner.plan([10.0, 0.0], &odometry, &[]).is_ok());
        let e = planner
            .plan([10.0, 0.0], &odometry, &[person([3.0, 1.0], t)])
            .unwrap_err();
        assert!(matches!(e, crate::Error::NonFinite(_)), "{e}");
        assert!(e.to_string().contains("HST forecast a non-finite"), "{e}");
    }
}
