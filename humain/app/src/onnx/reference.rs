//! Our own outputs on real dataset samples, beside each exported model: a safetensors file
//! holding, under the ONNX graph's input and output names, the inputs we fed and what our
//! engine computed. Any runtime (ONNX Runtime, TensorRT) is checked against it by running
//! the model on those inputs (tools/onnx_check.py does it for ONNX Runtime, in CI).
//!
//! N samples, T frames, D_s token width, H = W image size, P waypoints.

use super::{Exportable, Part};
use crate::model::batch::{check_dataset, ModelBatch};
use crate::model::bundle::{teacher_input, visual_tokens, TeacherModel};
use crate::model::{ModelConfig, Student};
use crate::{Error, Result};
use humain_autograd::{no_grad, Var};
use humain_data::loader::Batch;
use humain_data::Dataset;
use humain_tensor::Tensor;
use std::collections::BTreeMap;
use std::path::Path;

/// `n` samples spread evenly over the dataset (all of them if it has fewer), stacked.
pub fn samples(dir: &Path, n: usize, config: &ModelConfig) -> Result<ModelBatch> {
    let ds = Dataset::open(dir)?;
    check_dataset(&ds, config)?;
    if ds.is_empty() {
        return Err(Error::invalid(format!(
            "--reference {}: the dataset has no samples",
            dir.display()
        )));
    }
    let n = n.clamp(1, ds.len());
    let picked = (0..n)
        .map(|k| ds.sample(k * ds.len() / n))
        .collect::<std::result::Result<Vec<_>, _>>()?;
    ModelBatch::from_batch(&Batch::stack(&picked), config)
}

/// The inputs and our outputs of one exported part, by ONNX name.
pub fn part(m: Exportable<'_>, part: Part, b: &ModelBatch) -> Result<BTreeMap<String, Tensor>> {
    match m {
        Exportable::Student(s) => student_part(s, part, b),
        Exportable::Teacher(t) => teacher_part(t, part, b),
    }
}

fn student_part(s: &Student, part: Part, b: &ModelBatch) -> Result<BTreeMap<String, Tensor>> {
    let mut out = BTreeMap::new();
    let (n, t, ds) = (b.size, s.config.t_obs, s.config.student.dim);
    let odometry = s.takes_odometry().then(|| Var::constant(b.robot.clone()));
    let goal = Var::constant(b.goal.clone());
    no_grad(|| -> Result<()> {
        match part {
            Part::Whole => {
                let y = s.forward(&Var::constant(b.images.clone()), &goal, odometry.as_ref())?;
                out.insert("frames".into(), b.images.clone());
                out.insert("plan".into(), y.traj.value());
            }
            Part::Encoder => {
                // The newest frame of each sample: [N, 3, H, W].
                let last = b.images.narrow(1, t - 1, 1)?.contiguous();
                let hw = s.config.image_size;
                let frame = last.reshape(&[n, 3, hw, hw])?;
                let tok = s.frame_tokens(&Var::constant(frame.clone()))?;
                out.insert("frame".into(), frame);
                out.insert("token".into(), tok.value());
            }
            Part::Fusion => {
                let tok = s.frame_tokens(&Var::constant(b.frames()))?.value();
                let tok = tok.reshape(&[n, t, ds])?;
                let y =
                    s.plan_from_tokens(&Var::constant(tok.clone()), &goal, odometry.as_ref())?;
                out.insert("tokens".into(), tok);
                out.insert("plan".into(), y.traj.value());
            }
        }
        Ok(())
    })?;
    if part != Part::Encoder {
        out.insert("goal".into(), b.goal.clone());
        if s.takes_odometry() {
            out.insert("odometry".into(), b.robot.clone());
        }
    }
    Ok(out)
}

fn teacher_part(m: &TeacherModel, part: Part, b: &ModelBatch) -> Result<BTreeMap<String, Tensor>> {
    let (t, c) = (&m.teacher, &m.teacher.config);
    let mut out = BTreeMap::new();
    if part == Part::Encoder {
        let hw = c.image_size;
        let frame = b
            .images
            .narrow(1, c.t_obs - 1, 1)?
            .contiguous()
            .reshape(&[b.size, 3, hw, hw])?;
        out.insert("tokens".into(), m.backbone.tokens(&frame)?);
        out.insert("frame".into(), frame);
        return Ok(out);
    }
    let vis = visual_tokens(&m.backbone, b, c)?;
    let present = thinned(&b.present)?;
    let mut x = teacher_input(b, vis.clone());
    x.present = present.clone();
    let y = no_grad(|| t.forward(&x))?;
    out.insert("plan".into(), y.traj.value());
    if let Some(h) = &y.human_future {
        out.insert("human_future".into(), h.value());
    }
    match part {
        Part::Whole => out.insert("frames".into(), b.images.clone()),
        _ => out.insert("visual_tokens".into(), vis),
    };
    out.insert("robot_history".into(), b.robot.clone());
    out.insert("goal".into(), b.goal.clone());
    if t.human_encoder.is_some() {
        out.insert("keypoints".into(), b.keypoints.clone());
        out.insert("positions".into(), b.pos.clone());
        out.insert("facing".into(), b.facing.clone());
        out.insert("present".into(), present);
    }
    Ok(out)
}

/// The presence [N, T, M] with slots emptied: in sample k, slot j is absent at every frame
/// when j > k, and at frame f when (j + f + k) % 4 == 0. The synthetic world fills every
/// slot, and without empty ones the teacher's key-padding masks (an agent absent at every
/// frame among them, whose attention row is all masked) would go unchecked.
fn thinned(present: &Tensor) -> Result<Tensor> {
    let s = present.shape().to_vec();
    let (n, t, m) = (s[0], s[1], s[2]);
    let mut v = present.to_vec_f32();
    for k in 0..n {
        for f in 0..t {
            for j in 0..m {
                if j > k || (j + f + k) % 4 == 0 {
                    v[(k * t + f) * m + j] = 0.0;
                }
            }
        }
    }
    Ok(Tensor::from_vec(v, &s)?)
}
