//! The student (and the odometry student) as ONNX graphs: whole, or split for streaming
//! into the per-frame encoder and the fusion and head, as our `Planner` runs it.
//!
//! B batch (dynamic), T frames, D_s token width, H = W image size, P waypoints.
//! - whole: frames [B, T, 3, H, W], goal [B, 2] (, odometry [B, T, 4]) -> plan [B, P, 2];
//! - encoder: frame [B, 3, H, W] -> token [B, D_s];
//! - fusion: tokens [B, T, D_s], goal [B, 2] (, odometry [B, T, 4]) -> plan [B, P, 2].
//!
//! Frames are normalised RGB (ImageNet mean and std, as `humain_data::dataset` does), the
//! goal and the odometry in metres in the last frame's robot frame (x forward, y left).

use super::graph::Graph;
use super::layers;
use super::proto::{Attr, Dim, BATCH};
use crate::model::Student;
use crate::Result;

pub const FRAMES_DOC: &str = "T camera frames, oldest first, RGB scaled to [0, 1] then normalised with ImageNet's mean (0.485, 0.456, 0.406) and std (0.229, 0.224, 0.225)";
pub const GOAL_DOC: &str = "the goal (x, y) in metres in the robot frame (x forward, y left)";
pub const ODOMETRY_DOC: &str = "the robot's pose at each frame, oldest first: (x, y, cos yaw, sin yaw) in the last frame's robot frame, metres";
pub const PLAN_DOC: &str = "P waypoints (x, y) in metres in the robot frame";

/// The inputs of the fusion and head that are not frames.
struct Conditions {
    goal: String,
    odometry: Option<String>,
}

fn conditions(g: &mut Graph, s: &Student) -> Conditions {
    let t = s.config.t_obs;
    let goal = g.input("goal", &[BATCH, Dim::Fixed(2)], GOAL_DOC);
    let odometry = s.takes_odometry().then(|| {
        g.input(
            "odometry",
            &[BATCH, Dim::Fixed(t), Dim::Fixed(4)],
            ODOMETRY_DOC,
        )
    });
    Conditions { goal, odometry }
}

/// frame(s) [N, 3, H, W] -> tokens [N, D_s].
fn encode(g: &mut Graph, s: &Student, frames: &str) -> String {
    layers::resnet(g, "cnn", &s.cnn, frames)
}

/// tokens [B, T, D_s] + conditions -> plan [B, P, 2]; `Student::plan_from_tokens`.
fn fuse(g: &mut Graph, s: &Student, tokens: &str, c: &Conditions) -> Result<String> {
    let cfg = &s.config;
    let (ds, p) = (cfg.student.dim as i64, cfg.t_pred as i64);
    let unit = cfg.student.position_unit_m;
    // CLS [1, 1, D_s] broadcast to [B, 1, D_s]: B read off the goal.
    let cls = g.tensor("cls_token", &s.cls.value());
    let cls = layers::expand_to_batch(g, "cls_token", &cls, &c.goal);
    // The goal in model units, as one token [B, 1, D_s].
    let inv_unit = g.scalar("goal_mlp.inv_unit", (1.0 / unit) as f32);
    let goal = g.op("goal_mlp", "Mul", &[&c.goal, &inv_unit], &[]);
    let goal = layers::mlp(g, "goal_mlp", &s.goal_mlp, &goal)?;
    let as_token = g.ints("goal_mlp.token", &[-1, 1, ds]);
    let goal = g.op("goal_mlp", "Reshape", &[&goal, &as_token], &[]);
    let mut parts = vec![cls, tokens.to_string(), goal];
    if let (Some(mlp), Some(odo)) = (&s.odometry_mlp, &c.odometry) {
        // Positions in model units, the heading's cos and sin as they are.
        let per = (1.0 / unit) as f32;
        let scale = g.weight("odometry_mlp.units", &[4], &[per, per, 1.0, 1.0]);
        let r = g.op("odometry_mlp", "Mul", &[odo, &scale], &[]);
        parts.push(layers::mlp(g, "odometry_mlp", mlp, &r)?);
    }
    let refs: Vec<&str> = parts.iter().map(|s| s.as_str()).collect();
    let x = g.op("tokens", "Concat", &refs, &[("axis", Attr::Int(1))]);
    let pos = g.tensor("pos_embed", &s.pos_embed.value());
    let mut x = g.op("pos_embed", "Add", &[&x, &pos], &[]);
    for (i, blk) in s.blocks.iter().enumerate() {
        x = layers::transformer_block(g, &format!("blocks.{i}"), blk, &x, None, None)?;
    }
    // phi(CLS): the first token, projected to the teacher's width, then the head.
    let first = g.int_scalar("cls.index", 0);
    let z = g.op("cls", "Gather", &[&x, &first], &[("axis", Attr::Int(1))]); // [B, D_s]
    let z = layers::linear(g, "projector", &s.projector, &z);
    let out = layers::mlp(g, "head", &s.head, &z)?;
    let unit_m = g.scalar("head.unit", unit as f32);
    let out = g.op("head", "Mul", &[&out, &unit_m], &[]);
    let waypoints = g.ints("head.waypoints", &[-1, p, 2]);
    Ok(g.op("head", "Reshape", &[&out, &waypoints], &[]))
}

fn plan_dims(s: &Student) -> [Dim; 3] {
    [BATCH, Dim::Fixed(s.config.t_pred), Dim::Fixed(2)]
}

/// The whole student: frames and goal (and odometry) to the plan.
pub fn whole(s: &Student) -> Result<Graph> {
    let cfg = &s.config;
    let (t, hw, ds) = (cfg.t_obs, cfg.image_size, cfg.student.dim as i64);
    let mut g = Graph::new();
    let frames = g.input(
        "frames",
        &[
            BATCH,
            Dim::Fixed(t),
            Dim::Fixed(3),
            Dim::Fixed(hw),
            Dim::Fixed(hw),
        ],
        FRAMES_DOC,
    );
    let c = conditions(&mut g, s);
    // [B, T, 3, H, W] -> [B T, 3, H, W] -> tokens [B T, D_s] -> [B, T, D_s]
    let flat = g.ints("frames.flat", &[-1, 3, hw as i64, hw as i64]);
    let x = g.op("frames", "Reshape", &[&frames, &flat], &[]);
    let tok = encode(&mut g, s, &x);
    let per_sample = g.ints("tokens.per_sample", &[-1, t as i64, ds]);
    let tok = g.op("tokens", "Reshape", &[&tok, &per_sample], &[]);
    let plan = fuse(&mut g, s, &tok, &c)?;
    g.output(&plan, "plan", &plan_dims(s), PLAN_DOC);
    Ok(g)
}

/// The per-frame encoder of streaming: one frame to its token.
pub fn encoder(s: &Student) -> Graph {
    let hw = s.config.image_size;
    let mut g = Graph::new();
    let frame = g.input(
        "frame",
        &[BATCH, Dim::Fixed(3), Dim::Fixed(hw), Dim::Fixed(hw)],
        "one camera frame, normalised as the whole model's frames",
    );
    let tok = encode(&mut g, s, &frame);
    g.output(
        &tok,
        "token",
        &[BATCH, Dim::Fixed(s.config.student.dim)],
        "the frame's token: keep the last T, oldest first, for the fusion model",
    );
    g
}

/// The fusion and head of streaming: the last T tokens and the goal to the plan.
pub fn fusion(s: &Student) -> Result<Graph> {
    let cfg = &s.config;
    let mut g = Graph::new();
    let tokens = g.input(
        "tokens",
        &[BATCH, Dim::Fixed(cfg.t_obs), Dim::Fixed(cfg.student.dim)],
        "the encoder's tokens of the last T frames, oldest first",
    );
    let c = conditions(&mut g, s);
    let plan = fuse(&mut g, s, &tokens, &c)?;
    g.output(&plan, "plan", &plan_dims(s), PLAN_DOC);
    Ok(g)
}
