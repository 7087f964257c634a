//! The Human Scene Transformer: every agent's past fused into tokens, attention over time
//! and across agents, and a Gaussian mixture over each human's future.
//!
//! B batch, T observed steps, P future steps, S = T + P, M humans, A = 1 + M agents,
//! D width, K modes, F = 3 feature tokens.
//!
//! 1. Feature attention (HST's): per agent and observed step, the motion (position and
//!    step), the facing and the keypoints are each embedded into a token of width D (plus
//!    a learned feature-type embedding); one learned query cross-attends over the F tokens
//!    and becomes the agent-step's token. The robot has no keypoints: its pose token is
//!    masked.
//! 2. Future steps are one learned "to be predicted" token (HST's masked queries); every
//!    token gets the step's time embedding and the agent-type embedding (robot, human).
//! 3. Per layer, HST's alternating attention: temporal self-attention (each agent over its
//!    S steps, unobserved past steps masked) then across-agent self-attention (each step
//!    over its A agents; absent agents masked, and at future steps the never-observed).
//!    Alternating costs A S^2 + S A^2 per scene instead of (A S)^2 for full joint
//!    attention, and the temporal blocks carry each agent's identity to its future tokens.
//! 4. Head, per human: from each future token, K means (offsets, in position units, from
//!    the constant-velocity extrapolation) and K log standard deviations per axis; from the
//!    mean of the human's future tokens, K mode logits. Modes are per agent, not shared by
//!    the scene as in HST's joint mode: our people move independently of one another far
//!    more than HST's driving scenes do, and the planner wants each person's own modes.

use super::config::HstConfig;
use super::features::{HstInput, POSE_FEATURES};
use humain_autograd::Var;
use humain_nn::{
    Activation, BlockConfig, Init, LayerNorm, Linear, Mlp, Module, MultiHeadAttention,
    TransformerBlock, Visitor,
};
use humain_tensor::{Error, Result, Tensor};

/// The bounds of a forecast's log standard deviation (metres): 2 cm to 20 m.
pub const LOG_SIGMA_RANGE: (f64, f64) = (-3.912, 2.996);

/// The step head's initial weights, relative to the default initialisation.
const STEP_HEAD_INIT_SCALE: f64 = 0.01;

/// One batch's forecasts.
pub struct HstForecast {
    /// [B, M, K]: log mode probabilities.
    pub log_probs: Var,
    /// [B, M, K, P, 2]: positions in the t0 frame, metres.
    pub mean: Var,
    /// [B, M, K, P, 2]: log standard deviations, metres.
    pub log_sigma: Var,
}

/// One alternating layer.
pub struct HstLayer {
    pub temporal: TransformerBlock,
    pub across: TransformerBlock,
}

impl Module for HstLayer {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.child("temporal", &self.temporal);
        v.child("across", &self.across);
    }
}

pub struct Hst {
    pub config: HstConfig,
    pub motion_embed: Linear,
    pub facing_embed: Linear,
    pub pose_embed: Mlp,
    /// [F, D]
    pub feature_type: Var,
    /// [1, 1, D]
    pub feature_query: Var,
    pub feature_attention: MultiHeadAttention,
    pub feature_norm: LayerNorm,
    /// [D]
    pub future_token: Var,
    /// [S, D]
    pub time_embed: Var,
    /// [2, D]: robot, human.
    pub agent_embed: Var,
    pub layers: Vec<HstLayer>,
    pub out_norm: LayerNorm,
    /// D -> K 4: (mean x, mean y, log sigma x, log sigma y) per mode.
    pub step_head: Linear,
    /// D -> K
    pub mode_head: Linear,
}

impl Hst {
    pub fn new(config: &HstConfig, init: &mut Init) -> Result<Hst> {
        config
            .validate()
            .map_err(|e| Error::other("hst", e.to_string()))?;
        let (d, k) = (config.dim, config.modes);
        let s = config.shapes.t_obs + config.shapes.t_pred;
        let tn = |shape: &[usize], init: &mut Init| {
            Var::parameter(init.trunc_normal(shape, 0.0, 0.02, -2.0, 2.0))
        };
        let block = BlockConfig::new(d, config.heads).dropout(config.dropout);
        // The step head starts near zero, so an untrained forecast is constant velocity
        // with a wide spread, and training starts from that reference instead of from
        // random offsets of a metre (small, not zero: upstream layers get gradients).
        let step_head = Linear::new(d, 4 * k, true, init);
        step_head
            .weight
            .set_value(step_head.weight.value().mul_scalar(STEP_HEAD_INIT_SCALE)?)?;
        if let Some(bias) = &step_head.bias {
            bias.set_value(bias.value().mul_scalar(0.0)?)?;
        }
        Ok(Hst {
            config: config.clone(),
            motion_embed: Linear::new(4, d, true, init),
            facing_embed: Linear::new(2, d, true, init),
            pose_embed: Mlp::new(&[POSE_FEATURES, d, d], Activation::Gelu, init),
            feature_type: tn(&[3, d], init),
            feature_query: tn(&[1, 1, d], init),
            feature_attention: MultiHeadAttention::new(d, d, config.heads, init)?,
            feature_norm: LayerNorm::new(d, 1e-5, init),
            future_token: tn(&[d], init),
            time_embed: tn(&[s, d], init),
            agent_embed: tn(&[2, d], init),
            layers: (0..config.layers)
                .map(|_| {
                    Ok(HstLayer {
                        temporal: TransformerBlock::new(&block, init)?,
                        across: TransformerBlock::new(&block, init)?,
                    })
                })
                .collect::<Result<_>>()?,
            out_norm: LayerNorm::new(d, 1e-5, init),
            step_head,
            mode_head: Linear::new(d, k, true, init),
        })
    }

    fn check(&self, x: &HstInput) -> Result<()> {
        let c = &self.config.shapes;
        let (t, m, p) = (c.t_obs, c.max_humans, c.t_pred);
        let s = x.motion.shape();
        let n = s.first().copied().unwrap_or(0);
        let ok = s == [n, t, 1 + m, 4]
            && x.facing.shape() == [n, t, 1 + m, 2]
            && x.pose.shape() == [n, t, 1 + m, POSE_FEATURES]
            && x.present.shape() == [n, t, 1 + m]
            && x.tracked.shape() == [n, 1 + m]
            && x.constant_velocity.shape() == [n, m, p, 2];
        if !ok {
            return Err(Error::shape(
                "hst",
                &[s, x.constant_velocity.shape()],
                format!("inputs must be for T = {t} steps, M = {m} humans and P = {p} (HstInput::from_batch)"),
            ));
        }
        Ok(())
    }

    pub fn forward(&self, x: &HstInput) -> Result<HstForecast> {
        self.check(x)?;
        let c = &self.config;
        let (d, k) = (c.dim, c.modes);
        let (t, p, m) = (c.shapes.t_obs, c.shapes.t_pred, c.shapes.max_humans);
        let (a, s) = (1 + m, t + p);
        let n = x.motion.shape()[0];
        let rows = n * t * a;
        let dt = self.feature_type.dtype();

        // 1. Feature attention: [B T A, F, D] -> [B T A, D].
        let typed = |v: Var, i: usize| -> Result<Var> {
            v.reshape(&[rows, 1, d])?
                .add(&self.feature_type.narrow(0, i, 1)?.reshape(&[1, 1, d])?)
        };
        let motion = typed(
            self.motion_embed
                .forward(&Var::constant(x.motion.clone()))?,
            0,
        )?;
        let facing = typed(
            self.facing_embed
                .forward(&Var::constant(x.facing.clone()))?,
            1,
        )?;
        let pose = typed(self.pose_embed.forward(&Var::constant(x.pose.clone()))?, 2)?;
        let features = Var::concat(&[&motion, &facing, &pose], 1)?;
        // The robot's pose token is padding (nonzero = ignore).
        let mut feature_mask = vec![0.0f64; rows * 3];
        for r in (0..rows).step_by(a) {
            feature_mask[r * 3 + 2] = 1.0;
        }
        let feature_mask = Tensor::from_f64s(&feature_mask, &[rows, 3], dt)?;
        let query = self.feature_query.expand(&[rows, 1, d])?;
        let fused = self
            .feature_attention
            .forward(&query, Some(&features), Some(&feature_mask))?;
        let fused = self.feature_norm.forward(&fused)?.reshape(&[n, t, a, d])?;

        // 2. The token grid [B, A, S, D].
        let past = fused.permute(&[0, 2, 1, 3])?;
        let future = self
            .future_token
            .reshape(&[1, 1, 1, d])?
            .expand(&[n, a, p, d])?;
        let agent_type = Var::concat(
            &[
                &self.agent_embed.narrow(0, 0, 1)?,
                &self.agent_embed.narrow(0, 1, 1)?.expand(&[m, d])?,
            ],
            0,
        )?
        .reshape(&[1, a, 1, d])?;
        let mut x_tok = Var::concat(&[&past, &future], 2)?
            .add(&self.time_embed.reshape(&[1, 1, s, d])?)?
            .add(&agent_type)?;

        // Key-padding masks (nonzero = ignore).
        let present = x.present.to_vec_f64(); // [B, T, A]
        let tracked = x.tracked.to_vec_f64(); // [B, A]
        let mut temporal = vec![0.0f64; n * a * s];
        let mut across = vec![0.0f64; n * s * a];
        for i in 0..n {
            for j in 0..a {
                for st in 0..s {
                    let absent = if st < t {
                        present[(i * t + st) * a + j] == 0.0
                    } else {
                        tracked[i * a + j] == 0.0
                    };
                    if absent {
                        if st < t {
                            temporal[(i * a + j) * s + st] = 1.0;
                        }
                        across[(i * s + st) * a + j] = 1.0;
                    }
                }
            }
        }
        let temporal = Tensor::from_f64s(&temporal, &[n * a, s], dt)?;
        let across = Tensor::from_f64s(&across, &[n * s, a], dt)?;

        // 3. Alternating attention.
        for layer in &self.layers {
            let seq = layer
                .temporal
                .forward(&x_tok.reshape(&[n * a, s, d])?, Some(&temporal))?;
            let seq = seq.reshape(&[n, a, s, d])?.permute(&[0, 2, 1, 3])?;
            let seq = layer
                .across
                .forward(&seq.contiguous()?.reshape(&[n * s, a, d])?, Some(&across))?;
            x_tok = seq.reshape(&[n, s, a, d])?.permute(&[0, 2, 1, 3])?;
        }

        // 4. The humans' future tokens [B, M, P, D] -> the mixture.
        let humans = self
            .out_norm
            .forward(&x_tok.narrow(1, 1, m)?.narrow(2, t, p)?)?;
        let out = self
            .step_head
            .forward(&humans)?
            .reshape(&[n, m, p, k, 4])?
            .permute(&[0, 1, 3, 2, 4])?; // [B, M, K, P, 4]
        let unit = c.position_unit_m;
        let cv = Var::constant(x.constant_velocity.reshape(&[n, m, 1, p, 2])?);
        let mean = out.narrow(4, 0, 2)?.mul_scalar(unit)?.add(&cv)?;
        let log_sigma = out
            .narrow(4, 2, 2)?
            .add_scalar(unit.ln())?
            .clamp(LOG_SIGMA_RANGE.0, LOG_SIGMA_RANGE.1)?;
        let log_probs = self
            .mode_head
            .forward(&humans.mean(&[2], false)?)?
            .log_softmax(-1)?;
        Ok(HstForecast {
            log_probs,
            mean,
            log_sigma,
        })
    }
}

impl Module for Hst {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.child("motion_embed", &self.motion_embed);
        v.child("facing_embed", &self.facing_embed);
        v.child("pose_embed", &self.pose_embed);
        v.param("feature_type", &self.feature_type);
        v.param("feature_query", &self.feature_query);
        v.child("feature_attention", &self.feature_attention);
        v.child("feature_norm", &self.feature_norm);
        v.param("future_token", &self.future_token);
        v.param("time_embed", &self.time_embed);
        v.param("agent_embed", &self.agent_embed);
        v.children("layers", &self.layers);
        v.child("out_norm", &self.out_norm);
        v.child("step_head", &self.step_head);
        v.child("mode_head", &self.mode_head);
    }
}
