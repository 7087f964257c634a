//! Our own outputs on real dataset samples, beside each exported model: a safetensors file
//! holding, under the ONNX graph's input and output names, the inputs we fed and what our
//! engine computed. Any runtime (ONNX Runtime, TensorRT) is checked against it by running
//! the model on those inputs (tools/onnx_check.py does it for ONNX Runtime, in CI).
//!
//! N samples, T frames, D_s token width, H = W image size, P waypoints.

use super::Part;
use crate::model::batch::{check_dataset, ModelBatch};
use crate::model::Student;
use crate::{Error, Result};
use humain_autograd::{no_grad, Var};
use humain_data::loader::Batch;
use humain_data::Dataset;
use humain_tensor::Tensor;
use std::collections::BTreeMap;
use std::path::Path;

/// `n` samples spread evenly over the dataset (all of them if it has fewer), stacked.
pub fn samples(dir: &Path, n: usize, s: &Student) -> Result<ModelBatch> {
    let ds = Dataset::open(dir)?;
    check_dataset(&ds, &s.config)?;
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
    ModelBatch::from_batch(&Batch::stack(&picked), &s.config)
}

/// The inputs and our outputs of one exported part, by ONNX name.
pub fn student_part(s: &Student, part: Part, b: &ModelBatch) -> Result<BTreeMap<String, Tensor>> {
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
