//! ViNT (Shah et al. 2023, "ViNT: A Foundation Model for Visual Navigation"): an
//! EfficientNet encoder turns each observed frame into one token; a second one, on the
//! current frame and the goal image stacked (6 channels), gives the goal token; a
//! transformer runs over [frame tokens, goal token] with learned positions; an MLP on the
//! flattened output predicts the P waypoints (x, y, cos yaw, sin yaw) and the temporal
//! distance. NoMaD reuses the encoder (`ContextEncoder`) with its goal masked at will.
//!
//! B batch, T frames, P waypoints, D token width, H x W image.

use super::config::BaselineConfig;
use super::waypoints::{raw_width, split_raw, WaypointOutput};
use humain_autograd::Var;
use humain_nn::{Activation, BlockConfig, Init, Mlp, MobileNet, Module, TransformerBlock, Visitor};
use humain_tensor::{Error, Result, Tensor};

/// The observation and goal encoders and the transformer over their tokens.
pub struct ContextEncoder {
    /// 3 channels in, D out, once per frame.
    pub obs: MobileNet,
    /// 6 channels (current frame, goal image) in, D out.
    pub goal: MobileNet,
    /// [1, T + 1, D]
    pub pos_embed: Var,
    pub blocks: Vec<TransformerBlock>,
    pub t_obs: usize,
    pub dim: usize,
}

impl ContextEncoder {
    pub fn new(c: &BaselineConfig, init: &mut Init) -> Result<ContextEncoder> {
        let (t, d) = (c.shapes.t_obs, c.dim);
        let block = BlockConfig::new(d, c.heads).dropout(c.dropout);
        Ok(ContextEncoder {
            obs: MobileNet::new(&c.encoder.mobile_net(3, d, true), init)?,
            goal: MobileNet::new(&c.encoder.mobile_net(6, d, true), init)?,
            pos_embed: Var::parameter(init.trunc_normal(&[1, t + 1, d], 0.0, 0.02, -2.0, 2.0)),
            blocks: (0..c.layers)
                .map(|_| TransformerBlock::new(&block, init))
                .collect::<Result<_>>()?,
            t_obs: t,
            dim: d,
        })
    }

    /// images [B, T, 3, H, W], goal_image [B, 3, H, W] -> tokens [B, T + 1, D], the goal's
    /// last. `goal_masked` [B, T + 1] (nonzero = ignore that token, the attention's key
    /// padding) hides the goal token of some samples from every other token (NoMaD).
    pub fn forward(
        &self,
        images: &Var,
        goal_image: &Var,
        goal_masked: Option<&Tensor>,
    ) -> Result<Var> {
        let s = images.shape().to_vec();
        let g = goal_image.shape().to_vec();
        if s.len() != 5 || s[1] != self.t_obs || s[2] != 3 || g != [s[0], 3, s[3], s[4]] {
            return Err(Error::shape(
                "vint",
                &[&s, &g],
                format!(
                    "images must be [B, {}, 3, H, W] and the goal image [B, 3, H, W]",
                    self.t_obs
                ),
            ));
        }
        let (b, t, d) = (s[0], s[1], self.dim);
        let frames = images.reshape(&[b * t, 3, s[3], s[4]])?;
        let obs = self.obs.forward(&frames)?.reshape(&[b, t, d])?;
        let current = images.narrow(1, t - 1, 1)?.reshape(&[b, 3, s[3], s[4]])?;
        let goal = self
            .goal
            .forward(&Var::concat(&[&current, goal_image], 1)?)?
            .reshape(&[b, 1, d])?;
        let mut x = Var::concat(&[&obs, &goal], 1)?.add(&self.pos_embed)?;
        for blk in &self.blocks {
            x = blk.forward(&x, goal_masked)?;
        }
        Ok(x)
    }
}

impl Module for ContextEncoder {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.child("obs_encoder", &self.obs);
        v.child("goal_encoder", &self.goal);
        v.param("pos_embed", &self.pos_embed);
        v.children("blocks", &self.blocks);
    }
}

pub struct Vint {
    pub config: BaselineConfig,
    pub context: ContextEncoder,
    /// (T + 1) D -> hidden -> 4P + 1.
    pub head: Mlp,
}

impl Vint {
    pub fn new(c: &BaselineConfig, init: &mut Init) -> Result<Vint> {
        let mut dims = vec![(c.shapes.t_obs + 1) * c.dim];
        dims.extend(&c.head_hidden);
        dims.push(raw_width(c.shapes.t_pred));
        Ok(Vint {
            config: c.clone(),
            context: ContextEncoder::new(c, init)?,
            head: Mlp::new(&dims, Activation::Relu, init),
        })
    }

    /// images [B, T, 3, H, W], goal_image [B, 3, H, W].
    pub fn forward(&self, images: &Var, goal_image: &Var) -> Result<WaypointOutput> {
        let tokens = self.context.forward(images, goal_image, None)?;
        let s = tokens.shape().to_vec();
        let raw = self.head.forward(&tokens.reshape(&[s[0], s[1] * s[2]])?)?;
        split_raw(&raw, self.config.shapes.t_pred, self.config.step_unit_m)
    }
}

impl Module for Vint {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.child("context", &self.context);
        v.child("head", &self.head);
    }
}
