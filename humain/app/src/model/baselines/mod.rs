//! The paper's vision-only baselines, re-implemented on our engine: GNM, ViNT and NoMaD
//! (the visualnav-transformer family). Like the student they see only camera frames, but
//! they are told where to go by a goal image (the frame at the sample's goal) instead of
//! goal coordinates. Each is trained on exactly our data (`train::baseline`) and scaled
//! to our 96 px frames (`config`).
//!
//! - [`gnm`]: frames and goal stacked along channels, one MobileNetV2;
//! - [`vint`]: an EfficientNet token per frame, a goal token, a transformer;
//! - [`nomad`]: ViNT's encoder with goal masking and a diffusion policy ([`unet1d`],
//!   [`diffusion`]).
//!
//! B batch, T frames, P waypoints, S samples, H x W image.

pub mod config;
pub mod diffusion;
pub mod gnm;
pub mod nomad;
pub mod unet1d;
pub mod vint;
pub mod waypoints;

pub use config::{BaselineConfig, BaselineKind};

use crate::model::loss::mse;
use crate::model::loss::LossParts;
use gnm::Gnm;
use humain_autograd::Var;
use humain_nn::{Init, Module, Visitor};
use humain_tensor::{Error, Result, Rng, Tensor};
use nomad::Nomad;
use vint::Vint;
use waypoints::{distance_target, WaypointOutput};

/// One trained baseline. (One value per loaded model: NoMaD's size is no reason to box.)
#[allow(clippy::large_enum_variant)]
pub enum Baseline {
    Gnm(Gnm),
    Vint(Vint),
    Nomad(Nomad),
}

/// A baseline's plan for a batch.
pub struct BaselinePlan {
    /// [B, P, 2]: the plan that is scored (NoMaD: the mean of its samples).
    pub traj: Tensor,
    /// NoMaD only: [S, B, P, 2], every sample.
    pub samples: Option<Tensor>,
}

/// The inputs a baseline trains on, as constants.
pub struct BaselineTargets<'a> {
    /// [B, P, 2] metres.
    pub future: &'a Tensor,
    /// [B, P, 2] (cos, sin).
    pub heading: &'a Tensor,
    /// B frames from t0 to the goal frame.
    pub goal_steps: &'a [usize],
}

impl Baseline {
    pub fn new(c: &BaselineConfig, init: &mut Init) -> Result<Baseline> {
        c.validate()
            .map_err(|e| Error::other("baseline", e.to_string()))?;
        Ok(match c.kind {
            BaselineKind::Gnm => Baseline::Gnm(Gnm::new(c, init)?),
            BaselineKind::Vint => Baseline::Vint(Vint::new(c, init)?),
            BaselineKind::Nomad => Baseline::Nomad(Nomad::new(c, init)?),
        })
    }

    pub fn config(&self) -> &BaselineConfig {
        match self {
            Baseline::Gnm(m) => &m.config,
            Baseline::Vint(m) => &m.config,
            Baseline::Nomad(m) => &m.config,
        }
    }

    fn check(&self, images: &Var, goal_image: &Var) -> Result<()> {
        let c = &self.config().shapes;
        let (s, g) = (images.shape(), goal_image.shape());
        let hw = c.image_size;
        if s.len() != 5 || s[1..] != [c.t_obs, 3, hw, hw] || g != [s[0], 3, hw, hw] {
            return Err(Error::shape(
                self.config().kind.name(),
                &[s, g],
                format!(
                    "images must be [B, {}, 3, {hw}, {hw}] and the goal image [B, 3, {hw}, {hw}]",
                    c.t_obs
                ),
            ));
        }
        Ok(())
    }

    /// The training loss: alpha * distance + (1 - alpha) * the plan's loss, where the plan's
    /// loss is GNM's and ViNT's waypoint MSE (positions in metres plus headings) or NoMaD's
    /// noise MSE. NoMaD's random draws (goal masks, steps, noise) come from `rng`.
    pub fn loss(
        &self,
        images: &Var,
        goal_image: &Var,
        y: &BaselineTargets<'_>,
        rng: &mut Rng,
    ) -> Result<(Var, LossParts)> {
        self.check(images, goal_image)?;
        let alpha = self.config().distance_weight;
        let (plan, distance, name) = match self {
            Baseline::Gnm(_) | Baseline::Vint(_) => {
                let o = self.waypoints(images, goal_image)?;
                let p = y.future.shape()[1];
                let dt = y.future.dtype();
                let plan = mse(&o.traj, &Var::constant(y.future.clone()))?
                    .add(&mse(&o.heading, &Var::constant(y.heading.clone()))?)?;
                let target = Var::constant(distance_target(y.goal_steps, p, dt)?);
                (plan, mse(&o.distance, &target)?, "waypoints")
            }
            Baseline::Nomad(m) => {
                let (d, dist) = m.losses(images, goal_image, y.future, y.goal_steps, rng)?;
                (d, dist, "noise")
            }
        };
        let total = plan
            .mul_scalar(1.0 - alpha)?
            .add(&distance.mul_scalar(alpha)?)?;
        let parts = vec![
            (name, plan.value().item().unwrap_or(f64::NAN)),
            ("distance", distance.value().item().unwrap_or(f64::NAN)),
        ];
        Ok((total, parts))
    }

    fn waypoints(&self, images: &Var, goal_image: &Var) -> Result<WaypointOutput> {
        match self {
            Baseline::Gnm(m) => m.forward(images, goal_image),
            Baseline::Vint(m) => m.forward(images, goal_image),
            Baseline::Nomad(_) => Err(Error::other("nomad", "NoMaD samples its plans: use plan")),
        }
    }

    /// The plan for images [B, T, 3, H, W] towards goal images [B, 3, H, W] (no graph;
    /// the model should be in eval mode). NoMaD's samples are seeded by `seed`.
    pub fn plan(&self, images: &Var, goal_image: &Var, seed: u64) -> Result<BaselinePlan> {
        self.check(images, goal_image)?;
        humain_autograd::no_grad(|| match self {
            Baseline::Nomad(m) => {
                let samples = m.sample(images, goal_image, seed)?;
                Ok(BaselinePlan {
                    traj: samples.mean(&[0], false)?,
                    samples: Some(samples),
                })
            }
            _ => Ok(BaselinePlan {
                traj: self.waypoints(images, goal_image)?.traj.value(),
                samples: None,
            }),
        })
    }
}

impl Module for Baseline {
    fn visit(&self, v: &mut Visitor<'_>) {
        match self {
            Baseline::Gnm(m) => m.visit(v),
            Baseline::Vint(m) => m.visit(v),
            Baseline::Nomad(m) => m.visit(v),
        }
    }
}

/// The seed of NoMaD's sampling noise in evaluation (each batch's is this and its first
/// sample's index) and on the robot, so a table repeats exactly.
pub const SAMPLING_SEED: u64 = 0x5A4D_9137;

#[cfg(test)]
mod tests;
