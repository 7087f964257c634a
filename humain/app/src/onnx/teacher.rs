//! The Oracle Teacher as ONNX graphs, given its privileged inputs: whole (frames through
//! the frozen ViT backbone, then the teacher), or split into the backbone (one frame to
//! its tokens) and the teacher on cached tokens, as training caches them.
//!
//! B batch (dynamic), T frames, M humans, J = 30 keypoints, N visual tokens, Dv backbone
//! width, D teacher width, A = 1 + M agents (the robot first), P waypoints.
//! - whole: frames [B, T, 3, H, W] + the rest -> plan [B, P, 2];
//! - encoder (the backbone): frame [B, 3, H, W] -> tokens [B, N, Dv];
//! - fusion (the teacher): visual_tokens [B, T, N, Dv] + the rest -> plan [B, P, 2].
//!
//! The rest: robot_history [B, T, 4], goal [B, 2] and, for the variants that see people,
//! keypoints [B, T, M, J, 3], positions [B, T, M, 2], facing [B, T, M, 2], present
//! [B, T, M]. The `hum` variant also outputs human_future [B, M, P, 2].

use super::graph::Graph;
use super::layers;
use super::proto::{Attr, Dim, BATCH};
use super::student::{FRAMES_DOC, GOAL_DOC, PLAN_DOC};
use crate::model::bundle::TeacherModel;
use crate::model::config::BODY_PARTS;
use crate::model::Teacher;
use crate::Result;

const F: fn(usize) -> Dim = Dim::Fixed;

/// The privileged inputs' names, when the variant has them.
struct Inputs {
    robot: String,
    goal: String,
    people: Option<People>,
}
struct People {
    keypoints: String,
    pos: String,
    facing: String,
    present: String,
}

fn inputs(g: &mut Graph, t: &Teacher) -> Inputs {
    let c = &t.config;
    let (tt, m) = (c.t_obs, c.max_humans);
    let robot = g.input(
        "robot_history",
        &[BATCH, F(tt), F(4)],
        "the robot's pose at each frame, oldest first: (x, y, cos yaw, sin yaw) in the last frame's robot frame, metres",
    );
    let goal = g.input("goal", &[BATCH, F(2)], GOAL_DOC);
    let people = t.human_encoder.as_ref().map(|_| People {
        keypoints: g.input(
            "keypoints",
            &[BATCH, F(tt), F(m), F(30), F(3)],
            "each human's 30 keypoints (x, y, z), pelvis-centred, in the last frame's robot axes (z up), metres",
        ),
        pos: g.input(
            "positions",
            &[BATCH, F(tt), F(m), F(2)],
            "each human's pelvis ground position in the last frame's robot frame, metres",
        ),
        facing: g.input(
            "facing",
            &[BATCH, F(tt), F(m), F(2)],
            "each human's facing (cos, sin) in the last frame's robot frame",
        ),
        present: g.input(
            "present",
            &[BATCH, F(tt), F(m)],
            "1 where the slot holds a present human, 0 where it is empty",
        ),
    });
    Inputs {
        robot,
        goal,
        people,
    }
}

/// frames [F, 3, H, W] -> tokens [F, N, Dv].
fn backbone(g: &mut Graph, m: &TeacherModel, frames: &str) -> Result<String> {
    layers::vit(g, "backbone", &m.backbone.vit, frames)
}

/// `Teacher::social_tokens`: the agents [B, T, A, D] after the social-robot stage.
fn social_tokens(g: &mut Graph, t: &Teacher, x: &Inputs) -> Result<String> {
    let c = &t.config;
    let (d, tt) = (c.teacher.dim, c.t_obs);
    let inv = (1.0 / c.teacher.position_unit_m) as f32;
    let units = g.weight("robot_mlp.units", &[4], &[inv, inv, 1.0, 1.0]);
    let r = g.op("robot_mlp", "Mul", &[&x.robot, &units], &[]);
    let r = layers::mlp(g, "robot_mlp", &t.robot_mlp, &r)?; // [B, T, D]
    let axis2 = g.ints("agents.axis2", &[2]);
    let r = g.op("robot_mlp", "Unsqueeze", &[&r, &axis2], &[]); // [B, T, 1, D]
                                                                // time [T, 1, D] and the agent types, rows of agent_embed [2, D].
    let time = g.tensor("time_embed", &t.time_embed.value().reshape(&[tt, 1, d])?);
    let types = t.agent_embed.value();
    let robot_type = g.tensor("agent_embed.robot", &types.narrow(0, 0, 1)?.reshape(&[d])?);
    let r = g.op("robot_mlp", "Add", &[&r, &time], &[]);
    let robot = g.op("robot_mlp", "Add", &[&r, &robot_type], &[]);
    let (mut agents, absent, a) = match (&t.human_encoder, &x.people) {
        (Some(enc), Some(p)) => {
            let m = c.max_humans;
            let mut pieces = Vec::new();
            for (k, (mlp, &(_, first, n))) in enc.parts.iter().zip(BODY_PARTS.iter()).enumerate() {
                let s = format!("human_encoder.parts.{k}");
                let (a, b, ax) = (
                    g.ints(&format!("{s}.first"), &[first as i64]),
                    g.ints(&format!("{s}.end"), &[(first + n) as i64]),
                    g.ints(&format!("{s}.axis"), &[3]),
                );
                let part = g.op(&s, "Slice", &[&p.keypoints, &a, &b, &ax], &[]);
                let flat = g.ints(&format!("{s}.flat"), &[0, 0, 0, 3 * n as i64]);
                let part = g.op(&s, "Reshape", &[&part, &flat], &[]);
                let e = layers::mlp(g, &s, mlp, &part)?;
                let row = enc.part_embed.value().narrow(0, k, 1)?.reshape(&[d])?;
                let row = g.tensor(&format!("human_encoder.part_embed.{k}"), &row);
                pieces.push(g.op(&s, "Add", &[&e, &row], &[]));
            }
            let inv_s = g.scalar("human_encoder.inv_unit", inv);
            pieces.push(g.op("human_encoder", "Mul", &[&p.pos, &inv_s], &[]));
            pieces.push(p.facing.clone());
            let refs: Vec<&str> = pieces.iter().map(|s| s.as_str()).collect();
            let cat = g.op("human_encoder", "Concat", &refs, &[("axis", Attr::Int(-1))]);
            let h = layers::mlp(g, "human_encoder.fusion", &enc.fusion, &cat)?; // [B, T, M, D]
            let human_type = g.tensor("agent_embed.human", &types.narrow(0, 1, 1)?.reshape(&[d])?);
            let h = g.op("human_encoder", "Add", &[&h, &time], &[]);
            let h = g.op("human_encoder", "Add", &[&h, &human_type], &[]);
            let agents = g.op("agents", "Concat", &[&robot, &h], &[("axis", Attr::Int(2))]);
            // absent [B, T, A]: 1 - present for the humans, 0 for the robot (always there).
            let one = g.scalar("agents.one", 1.0);
            let gone = g.op("agents", "Sub", &[&one, &p.present], &[]);
            let pads = g.ints("agents.robot_present", &[0, 0, 1, 0, 0, 0]);
            let absent = g.op("agents", "Pad", &[&gone, &pads], &[]);
            (agents, Some(absent), 1 + m)
        }
        // No people: one agent, never absent, so no masks.
        _ => (robot, None, 1),
    };
    let (ti, ai, di) = (tt as i64, a as i64, d as i64);
    let masks = match &absent {
        Some(absent) => {
            let perm = g.op(
                "agents",
                "Transpose",
                &[absent],
                &[("perm", Attr::Ints(vec![0, 2, 1]))],
            );
            let by_agent = g.ints("agents.by_agent", &[-1, ti]);
            let temporal = g.op("agents", "Reshape", &[&perm, &by_agent], &[]); // [B A, T]
            let by_frame = g.ints("agents.by_frame", &[-1, ai]);
            let social = g.op("agents", "Reshape", &[absent, &by_frame], &[]); // [B T, A]
            Some((
                layers::key_padding_mask(g, "temporal_mask", &temporal),
                layers::key_padding_mask(g, "social_mask", &social),
            ))
        }
        None => None,
    };
    let seq_t = g.ints("agents.seq_temporal", &[-1, ti, di]);
    let back_t = g.ints("agents.back_temporal", &[-1, ai, ti, di]);
    let seq_s = g.ints("agents.seq_social", &[-1, ai, di]);
    let back_s = g.ints("agents.back_social", &[-1, ti, ai, di]);
    let swap = || Attr::Ints(vec![0, 2, 1, 3]);
    for (i, layer) in t.social.iter().enumerate() {
        let s = format!("social.{i}");
        // Temporal: each agent over its own T frames.
        let x = g.op(&s, "Transpose", &[&agents], &[("perm", swap())]);
        let x = g.op(&s, "Reshape", &[&x, &seq_t], &[]);
        let tm = masks.as_ref().map(|m| m.0.as_str());
        let x =
            layers::transformer_block(g, &format!("{s}.temporal"), &layer.temporal, &x, None, tm)?;
        let x = g.op(&s, "Reshape", &[&x, &back_t], &[]);
        let x = g.op(&s, "Transpose", &[&x], &[("perm", swap())]);
        // Social: each frame over its A agents.
        let x = g.op(&s, "Reshape", &[&x, &seq_s], &[]);
        let sm = masks.as_ref().map(|m| m.1.as_str());
        let x = layers::transformer_block(g, &format!("{s}.social"), &layer.social, &x, None, sm)?;
        agents = g.op(&s, "Reshape", &[&x, &back_s], &[]);
    }
    Ok(agents)
}

/// `Teacher::forward` from visual tokens [B, T, N, Dv]: (plan, human_future if `hum`).
fn teacher(g: &mut Graph, t: &Teacher, vis: &str, x: &Inputs) -> Result<(String, Option<String>)> {
    let c = &t.config;
    let (d, tt, p) = (c.teacher.dim as i64, c.t_obs as i64, c.t_pred as i64);
    let unit = c.teacher.position_unit_m as f32;
    let agents = social_tokens(g, t, x)?; // [B, T, A, D]
                                          // Grounding: frame t's robot token over frame t's visual tokens.
    let v = layers::linear(g, "vis_proj", &t.vis_proj, vis);
    let per_frame = g.ints("vis_proj.per_frame", &[-1, c.visual_tokens() as i64, d]);
    let v = g.op("vis_proj", "Reshape", &[&v, &per_frame], &[]); // [B T, N, D]
    let (zero, one, axis2) = (
        g.ints("robot.first", &[0]),
        g.ints("robot.end", &[1]),
        g.ints("robot.axis", &[2]),
    );
    let robot = g.op("robot", "Slice", &[&agents, &zero, &one, &axis2], &[]); // [B, T, 1, D]
    let one_token = g.ints("robot.one_token", &[-1, 1, d]);
    let mut robot = g.op("robot", "Reshape", &[&robot, &one_token], &[]); // [B T, 1, D]
    for (i, blk) in t.grounding.iter().enumerate() {
        robot =
            layers::transformer_block(g, &format!("grounding.{i}"), blk, &robot, Some(&v), None)?;
    }
    // Goal-robot reasoning over [robot_1..robot_T, goal].
    let inv = g.scalar("goal_mlp.inv_unit", 1.0 / unit);
    let goal = g.op("goal_mlp", "Mul", &[&x.goal, &inv], &[]);
    let goal = layers::mlp(g, "goal_mlp", &t.goal_mlp, &goal)?;
    let goal = g.op("goal_mlp", "Reshape", &[&goal, &one_token], &[]); // [B, 1, D]
    let by_sample = g.ints("goal.by_sample", &[-1, tt, d]);
    let robot = g.op("goal", "Reshape", &[&robot, &by_sample], &[]);
    let mut seq = g.op(
        "goal",
        "Concat",
        &[&robot, &goal],
        &[("axis", Attr::Int(1))],
    );
    for (i, blk) in t.goal_blocks.iter().enumerate() {
        seq = layers::transformer_block(g, &format!("goal.{i}"), blk, &seq, None, None)?;
    }
    let flat = g.ints("head.flat", &[-1, (tt + 1) * d]);
    let seq = g.op("head", "Reshape", &[&seq, &flat], &[]);
    let out = layers::mlp(g, "head", &t.head, &seq)?;
    let unit_m = g.scalar("head.unit", unit);
    let out = g.op("head", "Mul", &[&out, &unit_m], &[]);
    let waypoints = g.ints("head.waypoints", &[-1, p, 2]);
    let plan = g.op("head", "Reshape", &[&out, &waypoints], &[]);
    let human_future = match &t.human_head {
        Some(h) => {
            let m = c.max_humans as i64;
            let (a, b, ax) = (
                g.ints("human_head.last", &[tt - 1, 1]),
                g.ints("human_head.end", &[tt, i64::MAX]),
                g.ints("human_head.axes", &[1, 2]),
            );
            let last = g.op("human_head", "Slice", &[&agents, &a, &b, &ax], &[]); // [B, 1, M, D]
            let shape = g.ints("human_head.humans", &[-1, m, d]);
            let last = g.op("human_head", "Reshape", &[&last, &shape], &[]);
            let f = layers::mlp(g, "human_head", h, &last)?;
            let f = g.op("human_head", "Mul", &[&f, &unit_m], &[]);
            let shape = g.ints("human_head.futures", &[-1, m, p, 2]);
            Some(g.op("human_head", "Reshape", &[&f, &shape], &[]))
        }
        None => None,
    };
    Ok((plan, human_future))
}

fn outputs(g: &mut Graph, t: &Teacher, plan: &str, human_future: Option<String>) {
    let c = &t.config;
    g.output(plan, "plan", &[BATCH, F(c.t_pred), F(2)], PLAN_DOC);
    if let Some(h) = human_future {
        g.output(
            &h,
            "human_future",
            &[BATCH, F(c.max_humans), F(c.t_pred), F(2)],
            "each human slot's P future positions in metres in the robot frame (the hum variant's auxiliary head)",
        );
    }
}

/// The whole teacher, from frames through its backbone.
pub fn whole(m: &TeacherModel) -> Result<Graph> {
    let t = &m.teacher;
    let c = &t.config;
    let (tt, hw) = (c.t_obs, c.image_size);
    let mut g = Graph::new();
    let frames = g.input("frames", &[BATCH, F(tt), F(3), F(hw), F(hw)], FRAMES_DOC);
    let x = inputs(&mut g, t);
    let flat = g.ints("frames.flat", &[-1, 3, hw as i64, hw as i64]);
    let f = g.op("frames", "Reshape", &[&frames, &flat], &[]);
    let tok = backbone(&mut g, m, &f)?; // [B T, N, Dv]
    let shape = g.ints(
        "visual_tokens.per_sample",
        &[
            -1,
            tt as i64,
            c.visual_tokens() as i64,
            c.backbone.width as i64,
        ],
    );
    let vis = g.op("visual_tokens", "Reshape", &[&tok, &shape], &[]);
    let (plan, hf) = teacher(&mut g, t, &vis, &x)?;
    outputs(&mut g, t, &plan, hf);
    Ok(g)
}

/// The frozen backbone: one frame to its visual tokens.
pub fn encoder(m: &TeacherModel) -> Result<Graph> {
    let c = &m.teacher.config;
    let hw = c.image_size;
    let mut g = Graph::new();
    let frame = g.input(
        "frame",
        &[BATCH, F(3), F(hw), F(hw)],
        "one camera frame, normalised as the whole model's frames",
    );
    let tok = backbone(&mut g, m, &frame)?;
    g.output(
        &tok,
        "tokens",
        &[BATCH, F(c.visual_tokens()), F(c.backbone.width)],
        "the frame's backbone tokens (CLS, registers, patches): stack T of them for the teacher",
    );
    Ok(g)
}

/// The teacher on cached visual tokens.
pub fn fusion(m: &TeacherModel) -> Result<Graph> {
    let t = &m.teacher;
    let c = &t.config;
    let mut g = Graph::new();
    let vis = g.input(
        "visual_tokens",
        &[BATCH, F(c.t_obs), F(c.visual_tokens()), F(c.backbone.width)],
        "the backbone's tokens of the T frames, oldest first",
    );
    let x = inputs(&mut g, t);
    let (plan, hf) = teacher(&mut g, t, &vis, &x)?;
    outputs(&mut g, t, &plan, hf);
    Ok(g)
}
