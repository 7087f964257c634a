//! The Sensorimotor Student: plans from images and the goal alone (or, not in the paper,
//! from the robot's odometry too: `StudentConfig::odometry`).
//!
//! B batch, T frames, D_s width, D teacher width, P future steps.
//! 1. a ResNet turns each frame into one token [B, T, D_s];
//! 2. tokens [CLS, frame_1..frame_T, goal] + learned positions, two pre-LN blocks
//!    (with `StudentConfig::odometry`, not in the paper: T more tokens after the goal, one
//!    per observed robot pose, MLP(4 -> D_s -> D_s) as the teacher's robot tokens);
//! 3. phi(CLS) = Linear(D_s -> D): the projected CLS, distilled towards the teacher latent;
//! 4. head MLP(D -> 128 -> 2P) on phi(CLS).
//!
//! The per-frame CNN is separate from the rest, so a deployed planner can keep a ring
//! buffer of frame tokens and pay one CNN pass per new frame.

use super::config::ModelConfig;
use super::teacher::robot_history_in_units;
use humain_autograd::Var;
use humain_nn::{
    Activation, BlockConfig, Init, Linear, Mlp, Module, ResNet, ResNetConfig, TransformerBlock,
    Visitor,
};
use humain_tensor::{Error, Result};

pub struct StudentOutput {
    /// [B, P, 2]
    pub traj: Var,
    /// [B, D]: phi(z_s), in the teacher's latent space.
    pub projected: Var,
}

pub struct Student {
    pub config: ModelConfig,
    pub cnn: ResNet,
    /// [1, 1, D_s]
    pub cls: Var,
    /// [1, T + 2, D_s], or [1, 2T + 2, D_s] with odometry tokens.
    pub pos_embed: Var,
    pub goal_mlp: Mlp,
    /// Only with `StudentConfig::odometry`.
    pub odometry_mlp: Option<Mlp>,
    pub blocks: Vec<TransformerBlock>,
    pub projector: Linear,
    pub head: Mlp,
}

impl Student {
    /// The per-frame CNN of the spec: a four-stage ResNet (strides 1, 2, 2, 2 after a
    /// stride-2 stem) ending in a Linear to the student's width.
    pub fn cnn_config(config: &ModelConfig) -> ResNetConfig {
        let s = &config.student;
        let w = &s.widths;
        ResNetConfig {
            in_channels: 3,
            stem_channels: s.stem,
            stem_stride: 2,
            stages: vec![(w[0], 1, 1), (w[1], 2, 1), (w[2], 2, 1), (w[3], 2, 1)],
            out_dim: Some(s.dim),
        }
    }

    pub fn new(config: &ModelConfig, init: &mut Init) -> Result<Student> {
        config
            .validate()
            .map_err(|e| Error::other("student", e.to_string()))?;
        let s = &config.student;
        let cnn_cfg = Self::cnn_config(config);
        let tn = |shape: &[usize], init: &mut Init| {
            Var::parameter(init.trunc_normal(shape, 0.0, 0.02, -2.0, 2.0))
        };
        let block = BlockConfig::new(s.dim, s.heads).dropout(s.dropout);
        Ok(Student {
            config: config.clone(),
            cnn: ResNet::new(&cnn_cfg, init)?,
            cls: tn(&[1, 1, s.dim], init),
            pos_embed: tn(&[1, Self::tokens(config), s.dim], init),
            goal_mlp: Mlp::new(&[2, s.dim, s.dim], Activation::Gelu, init),
            odometry_mlp: s
                .odometry
                .then(|| Mlp::new(&[4, s.dim, s.dim], Activation::Gelu, init)),
            blocks: (0..s.blocks)
                .map(|_| TransformerBlock::new(&block, init))
                .collect::<Result<_>>()?,
            projector: Linear::new(s.dim, config.teacher.dim, true, init),
            head: Mlp::new(
                &[config.teacher.dim, s.head_hidden, 2 * config.t_pred],
                Activation::Gelu,
                init,
            ),
        })
    }

    /// The transformer's sequence length: CLS, T frames, the goal (and T poses).
    fn tokens(c: &ModelConfig) -> usize {
        c.t_obs + 2 + if c.student.odometry { c.t_obs } else { 0 }
    }

    /// Whether this student plans from the robot's odometry too (see `forward`).
    pub fn takes_odometry(&self) -> bool {
        self.odometry_mlp.is_some()
    }

    /// One token per frame: [F, 3, H, W] -> [F, D_s].
    pub fn frame_tokens(&self, frames: &Var) -> Result<Var> {
        self.cnn.forward(frames)
    }

    /// From frame tokens [B, T, D_s], the goal [B, 2] and, for a student that takes it,
    /// the odometry [B, T, 4] (the robot history of the dataset; ignored by one that
    /// does not, missing for one that does is an error).
    pub fn plan_from_tokens(
        &self,
        tokens: &Var,
        goal: &Var,
        odometry: Option<&Var>,
    ) -> Result<StudentOutput> {
        let c = &self.config;
        let (t, ds) = (c.t_obs, c.student.dim);
        let s = tokens.shape().to_vec();
        if s.len() != 3 || s[1] != t || s[2] != ds {
            return Err(Error::shape(
                "student",
                &[&s],
                format!("frame tokens must be [B, {t}, {ds}]"),
            ));
        }
        let b = s[0];
        let cls = self.cls.expand(&[b, 1, ds])?;
        // The goal in model units, the plan back in metres (StudentConfig::position_unit_m).
        let unit = c.student.position_unit_m;
        let goal = self
            .goal_mlp
            .forward(&goal.mul_scalar(1.0 / unit)?)?
            .reshape(&[b, 1, ds])?;
        let mut x = match &self.odometry_mlp {
            None => Var::concat(&[&cls, tokens, &goal], 1)?,
            Some(mlp) => {
                let r = odometry.ok_or_else(|| {
                    Error::other(
                        "student",
                        "this student also plans from the robot's odometry (the T observed poses), and none was given",
                    )
                })?;
                let r = robot_history_in_units("student", "odometry", r, t, Some(b), unit)?;
                let robot = mlp.forward(&r)?;
                Var::concat(&[&cls, tokens, &goal, &robot], 1)?
            }
        };
        x = x.add(&self.pos_embed)?;
        for blk in &self.blocks {
            x = blk.forward(&x, None)?;
        }
        let z = x.narrow(1, 0, 1)?.reshape(&[b, ds])?;
        let projected = self.projector.forward(&z)?;
        let traj = self
            .head
            .forward(&projected)?
            .mul_scalar(unit)?
            .reshape(&[b, c.t_pred, 2])?;
        Ok(StudentOutput { traj, projected })
    }

    /// images [B, T, 3, H, W], goal [B, 2], odometry [B, T, 4] (see `plan_from_tokens`).
    pub fn forward(
        &self,
        images: &Var,
        goal: &Var,
        odometry: Option<&Var>,
    ) -> Result<StudentOutput> {
        let s = images.shape().to_vec();
        let (t, hw) = (self.config.t_obs, self.config.image_size);
        if s.len() != 5 || s[1] != t || s[2] != 3 || s[3] != hw || s[4] != hw {
            return Err(Error::shape(
                "student",
                &[&s],
                format!("images must be [B, {t}, 3, {hw}, {hw}]"),
            ));
        }
        let b = s[0];
        let tokens = self.frame_tokens(&images.reshape(&[b * t, 3, hw, hw])?)?;
        self.plan_from_tokens(
            &tokens.reshape(&[b, t, self.config.student.dim])?,
            goal,
            odometry,
        )
    }
}

impl Module for Student {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.child("cnn", &self.cnn);
        v.param("cls_token", &self.cls);
        v.param("pos_embed", &self.pos_embed);
        v.child("goal_mlp", &self.goal_mlp);
        v.optional(
            "odometry_mlp",
            self.odometry_mlp.as_ref().map(|m| m as &dyn Module),
        );
        v.children("blocks", &self.blocks);
        v.child("projector", &self.projector);
        v.child("head", &self.head);
    }
}
