//! The Oracle Teacher: plans the next P waypoints from privileged inputs.
//!
//! B batch, T frames, M humans, A = 1 + M agents, N visual tokens, Dv backbone width,
//! D model width, P future steps.
//!
//! 1. tokens: robot MLP(4->D->D) per frame, goal MLP(2->D->D), humans by the body-part
//!    encoder; time and agent-type embeddings on every agent token; visual tokens projected
//!    Dv -> D.
//! 2. social-robot interaction: per layer, temporal self-attention (each agent over its T
//!    frames) then social self-attention (each frame over its A agents), absent humans masked.
//! 3. vision-robot grounding: robot token of frame t cross-attends to frame t's N tokens.
//! 4. goal-robot reasoning: self-attention over the T robot tokens and the goal token.
//! 5. head: flatten (T+1) D -> 512 -> 256 -> D (the latent Z_teacher) -> 2P.

use super::config::{ModelConfig, Variant};
use super::human_encoder::HumanEncoder;
use humain_autograd::Var;
use humain_nn::{Activation, BlockConfig, Init, Linear, Mlp, Module, TransformerBlock, Visitor};
use humain_tensor::{DType, Error, Result, Tensor};

/// One batch of teacher inputs. Absent human slots have `present` = 0.
pub struct TeacherInput {
    /// [B, T, N, Dv] frozen backbone tokens.
    pub vis: Var,
    /// [B, T, 4] (x, y, cos yaw, sin yaw) in the t0 frame.
    pub robot: Var,
    /// [B, 2]
    pub goal: Var,
    /// [B, T, M, J, 3], pelvis-centred.
    pub keypoints: Var,
    /// [B, T, M, 2]
    pub pos: Var,
    /// [B, T, M, 2] (cos, sin)
    pub facing: Var,
    /// [B, T, M], 1 where the human is present.
    pub present: Tensor,
}

pub struct TeacherOutput {
    /// [B, P, 2]
    pub traj: Var,
    /// [B, D]: the head's third-layer activation, what the student is distilled towards.
    pub latent: Var,
    /// [B, M, P, 2] for the `hum` variant: each human's predicted future.
    pub human_future: Option<Var>,
}

/// A robot history [B, T, 4] = (x, y, cos yaw, sin yaw) in model units (see
/// `TeacherConfig::position_unit_m`): x, y divided by `unit` metres, the heading's cos and
/// sin kept. Checks the shape, with B fixed to `batch` when given; `what` names the input
/// in the error. The teacher's robot tokens and the odometry student's read it.
pub(crate) fn robot_history_in_units(
    op: &'static str,
    what: &str,
    history: &Var,
    t: usize,
    batch: Option<usize>,
    unit: f64,
) -> Result<Var> {
    let rs = history.shape();
    if rs.len() != 3 || rs[1] != t || rs[2] != 4 || batch.is_some_and(|b| rs[0] != b) {
        let b = batch.map_or("B".to_string(), |b| b.to_string());
        return Err(Error::shape(
            op,
            &[rs],
            format!("{what} must be [{b}, {t}, 4]"),
        ));
    }
    Var::concat(
        &[
            &history.narrow(2, 0, 2)?.mul_scalar(1.0 / unit)?,
            &history.narrow(2, 2, 2)?,
        ],
        2,
    )
}

/// One social-robot interaction layer.
pub struct SocialLayer {
    pub temporal: TransformerBlock,
    pub social: TransformerBlock,
}

impl Module for SocialLayer {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.child("temporal", &self.temporal);
        v.child("social", &self.social);
    }
}

pub struct Teacher {
    pub config: ModelConfig,
    pub variant: Variant,
    pub vis_proj: Linear,
    pub robot_mlp: Mlp,
    pub goal_mlp: Mlp,
    pub human_encoder: Option<HumanEncoder>,
    /// [T, D]
    pub time_embed: Var,
    /// [2, D]: robot, human.
    pub agent_embed: Var,
    pub social: Vec<SocialLayer>,
    pub grounding: Vec<TransformerBlock>,
    pub goal_blocks: Vec<TransformerBlock>,
    pub head: Mlp,
    /// MLP(D -> D -> 2P) on human tokens (`hum` only).
    pub human_head: Option<Mlp>,
}

impl Teacher {
    pub fn new(config: &ModelConfig, variant: Variant, init: &mut Init) -> Result<Teacher> {
        config
            .validate()
            .map_err(|e| Error::other("teacher", e.to_string()))?;
        let c = &config.teacher;
        let (d, t, p) = (c.dim, config.t_obs, config.t_pred);
        let block = BlockConfig::new(d, c.heads).dropout(c.dropout);
        let tn = |shape: &[usize], init: &mut Init| {
            Var::parameter(init.trunc_normal(shape, 0.0, 0.02, -2.0, 2.0))
        };
        let mut head_dims = vec![(t + 1) * d];
        head_dims.extend_from_slice(&c.head_hidden);
        head_dims.extend_from_slice(&[d, 2 * p]);
        Ok(Teacher {
            config: config.clone(),
            variant,
            vis_proj: Linear::new(config.backbone.width, d, true, init),
            robot_mlp: Mlp::new(&[4, d, d], Activation::Gelu, init),
            goal_mlp: Mlp::new(&[2, d, d], Activation::Gelu, init),
            human_encoder: variant.uses_humans().then(|| HumanEncoder::new(d, init)),
            time_embed: tn(&[t, d], init),
            agent_embed: tn(&[2, d], init),
            social: (0..c.social_layers)
                .map(|_| {
                    Ok(SocialLayer {
                        temporal: TransformerBlock::new(&block, init)?,
                        social: TransformerBlock::new(&block, init)?,
                    })
                })
                .collect::<Result<_>>()?,
            grounding: (0..c.grounding_layers)
                .map(|_| TransformerBlock::new(&block.clone().cross(d), init))
                .collect::<Result<_>>()?,
            goal_blocks: (0..c.goal_layers)
                .map(|_| TransformerBlock::new(&block, init))
                .collect::<Result<_>>()?,
            head: Mlp::new(&head_dims, Activation::Gelu, init),
            human_head: (variant == Variant::Hum)
                .then(|| Mlp::new(&[d, d, 2 * p], Activation::Gelu, init)),
        })
    }

    pub fn dtype(&self) -> DType {
        self.time_embed.dtype()
    }

    /// The agent tokens after the social-robot interaction stage: [B, T, A, D].
    pub fn social_tokens(&self, x: &TeacherInput) -> Result<Var> {
        let (d, t) = (self.config.teacher.dim, self.config.t_obs);
        let unit = self.config.teacher.position_unit_m;
        let robot_in = robot_history_in_units("teacher", "robot history", &x.robot, t, None, unit)?;
        let b = robot_in.shape()[0];
        let inv = 1.0 / unit;
        let time = self.time_embed.reshape(&[t, 1, d])?;
        let robot_type = self.agent_embed.narrow(0, 0, 1)?.reshape(&[d])?;
        // [B, T, D] -> [B, T, 1, D]
        let robot = self
            .robot_mlp
            .forward(&robot_in)?
            .unsqueeze(2)?
            .add(&time)?
            .add(&robot_type)?;
        let (mut agents, mut present) = match &self.human_encoder {
            Some(enc) => {
                let m = x.present.shape().get(2).copied().unwrap_or(0);
                let humans = enc.forward(&x.keypoints, &x.pos.mul_scalar(inv)?, &x.facing)?;
                let human_type = self.agent_embed.narrow(0, 1, 1)?.reshape(&[d])?;
                let humans = humans.add(&time)?.add(&human_type)?;
                let ones = Tensor::ones(&[b, t, 1], x.present.dtype());
                let present = Tensor::concat(&[&ones, &x.present], 2)?;
                debug_assert_eq!(present.shape(), &[b, t, 1 + m]);
                (Var::concat(&[&robot, &humans], 2)?, present)
            }
            None => (robot, Tensor::ones(&[b, t, 1], self.dtype())),
        };
        present = present.to_dtype(self.dtype());
        let a = agents.shape()[2];
        // Key-padding masks (nonzero = ignore): absent agents.
        let absent = present.neg()?.add_scalar(1.0)?; // [B, T, A]
        let temporal_mask = absent.permute(&[0, 2, 1])?.reshape(&[b * a, t])?;
        let social_mask = absent.reshape(&[b * t, a])?;
        for layer in &self.social {
            // Temporal: each agent over its own T frames.
            let seq = agents.permute(&[0, 2, 1, 3])?.reshape(&[b * a, t, d])?;
            let seq = layer.temporal.forward(&seq, Some(&temporal_mask))?;
            agents = seq.reshape(&[b, a, t, d])?.permute(&[0, 2, 1, 3])?;
            // Social: each frame over its A agents, robot and humans both ways.
            let seq = agents.reshape(&[b * t, a, d])?;
            agents = layer
                .social
                .forward(&seq, Some(&social_mask))?
                .reshape(&[b, t, a, d])?;
        }
        Ok(agents)
    }

    pub fn forward(&self, x: &TeacherInput) -> Result<TeacherOutput> {
        let c = &self.config;
        let (d, t, p) = (c.teacher.dim, c.t_obs, c.t_pred);
        let agents = self.social_tokens(x)?;
        let b = agents.shape()[0];
        // Vision-robot grounding, time-aligned: frame t's robot token over frame t's tokens.
        let vs = x.vis.shape().to_vec();
        if vs.len() != 4 || vs[0] != b || vs[1] != t || vs[3] != c.backbone.width {
            return Err(Error::shape(
                "teacher",
                &[&vs],
                format!("visual tokens must be [B, {t}, N, {}]", c.backbone.width),
            ));
        }
        let n = vs[2];
        let vis = self.vis_proj.forward(&x.vis)?.reshape(&[b * t, n, d])?;
        let mut robot = agents.narrow(2, 0, 1)?.reshape(&[b * t, 1, d])?;
        for g in &self.grounding {
            robot = g.forward_cross(&robot, &vis, None)?;
        }
        // Goal-robot reasoning over [robot_1..robot_T, goal].
        let unit = c.teacher.position_unit_m;
        let goal = self
            .goal_mlp
            .forward(&x.goal.mul_scalar(1.0 / unit)?)?
            .reshape(&[b, 1, d])?;
        let mut seq = Var::concat(&[&robot.reshape(&[b, t, d])?, &goal], 1)?;
        for blk in &self.goal_blocks {
            seq = blk.forward(&seq, None)?;
        }
        let (out, hidden) = self.head.forward_hidden(&seq.reshape(&[b, (t + 1) * d])?)?;
        let latent = hidden
            .last()
            .cloned()
            .ok_or_else(|| Error::other("teacher", "the head has no hidden layer"))?;
        let human_future = match &self.human_head {
            Some(h) => {
                let m = agents.shape()[2] - 1;
                let last = agents
                    .narrow(1, t - 1, 1)?
                    .narrow(2, 1, m)?
                    .reshape(&[b, m, d])?;
                Some(h.forward(&last)?.mul_scalar(unit)?.reshape(&[b, m, p, 2])?)
            }
            None => None,
        };
        Ok(TeacherOutput {
            // Back from model units to metres.
            traj: out.mul_scalar(unit)?.reshape(&[b, p, 2])?,
            latent,
            human_future,
        })
    }
}

impl Module for Teacher {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.child("vis_proj", &self.vis_proj);
        v.child("robot_mlp", &self.robot_mlp);
        v.child("goal_mlp", &self.goal_mlp);
        if let Some(h) = &self.human_encoder {
            v.child("human_encoder", h);
        }
        v.param("time_embed", &self.time_embed);
        v.param("agent_embed", &self.agent_embed);
        v.children("social", &self.social);
        v.children("grounding", &self.grounding);
        v.children("goal", &self.goal_blocks);
        v.child("head", &self.head);
        if let Some(h) = &self.human_head {
            v.child("human_head", h);
        }
    }
}
