//! GNM (Shah et al. 2022, "GNM: A General Navigation Model to Drive Any Robot"): the T
//! observed frames and the goal image stacked along channels, one MobileNetV2 encoder, an
//! MLP to the P waypoints (x, y, cos yaw, sin yaw) and the temporal distance to the goal.
//!
//! The published model has two MobileNetV2s (the context frames; the context with the goal)
//! whose features are concatenated; the single stacked encoder keeps GNM's idea (the
//! goal compared with the observation at the pixel level, early fusion) at half the cost.
//!
//! B batch, T frames, P waypoints, D width, H x W image.

use super::config::BaselineConfig;
use super::waypoints::{raw_width, split_raw, WaypointOutput};
use humain_autograd::Var;
use humain_nn::{Activation, Init, Mlp, MobileNet, Module, Visitor};
use humain_tensor::Result;

pub struct Gnm {
    pub config: BaselineConfig,
    /// 3 (T + 1) channels in, D out.
    pub encoder: MobileNet,
    /// D -> hidden -> 4P + 1.
    pub head: Mlp,
}

impl Gnm {
    pub fn new(c: &BaselineConfig, init: &mut Init) -> Result<Gnm> {
        let t = c.shapes.t_obs;
        let mut dims = vec![c.dim];
        dims.extend(&c.head_hidden);
        dims.push(raw_width(c.shapes.t_pred));
        Ok(Gnm {
            config: c.clone(),
            encoder: MobileNet::new(&c.encoder.mobile_net(3 * (t + 1), c.dim, false), init)?,
            head: Mlp::new(&dims, Activation::Relu, init),
        })
    }

    /// images [B, T, 3, H, W], goal_image [B, 3, H, W].
    pub fn forward(&self, images: &Var, goal_image: &Var) -> Result<WaypointOutput> {
        let s = images.shape().to_vec();
        let stacked = Var::concat(
            &[&images.reshape(&[s[0], s[1] * 3, s[3], s[4]])?, goal_image],
            1,
        )?;
        let raw = self.head.forward(&self.encoder.forward(&stacked)?)?;
        split_raw(&raw, self.config.shapes.t_pred, self.config.step_unit_m)
    }
}

impl Module for Gnm {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.child("encoder", &self.encoder);
        v.child("head", &self.head);
    }
}
