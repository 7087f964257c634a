//! `humain.load_state_dict`: a checkpoint's tensors by their (PyTorch) names, and its
//! metadata (the model's kind and configuration), without building the model.

use crate::arrays::raw_array;
use crate::error::{os_error, refusal};
use humain_tensor::DType;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

/// (tensors, metadata): each tensor as (bytearray, shape, dtype), f16 and bf16 widened to
/// f32 (exactly; NumPy has no bf16), f64 kept, BatchNorm counters as int64; the metadata
/// as its strings (the pure-Python side parses the JSON ones). An optimiser's state is
/// left out.
#[pyfunction]
pub fn load_state_dict<'py>(
    py: Python<'py>,
    path: PathBuf,
) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyDict>)> {
    if let Err(e) = std::fs::metadata(&path) {
        return Err(os_error(e.kind(), format!("{}: {e}", path.display())));
    }
    let name = path.display().to_string();
    // The messages of the planner's loader (`humain::model::bundle::load_model`).
    let checkpoint = py
        .detach(|| {
            let file = humain_nn::Checkpoint::open(&path)?;
            if !file.metadata().contains_key("model") {
                return Ok(None);
            }
            file.read().map(Some)
        })
        .map_err(|e| refusal(format!("{name}: cannot read the model: {e}")))?
        .ok_or_else(|| {
            refusal(format!(
                "{name}: not a humain model checkpoint (no 'model' in its metadata)"
            ))
        })?;
    let tensors = PyDict::new(py);
    for (k, t) in checkpoint.model.iter() {
        let array = match t.dtype() {
            // A BatchNorm's step counter, written as I64 (as PyTorch keeps it) and read as
            // F64 by the engine: back to int64. (Counts below 2^53: exact.)
            DType::F64 if k.ends_with("num_batches_tracked") => {
                let counts: Vec<i64> = t.to_vec_f64().iter().map(|&v| v as i64).collect();
                raw_array(py, &counts, t.shape())?
            }
            DType::F64 => raw_array(py, &t.to_vec_f64(), t.shape())?,
            DType::F32 | DType::F16 | DType::BF16 => raw_array(py, &t.to_vec_f32(), t.shape())?,
        };
        tensors.set_item(k, array)?;
    }
    let metadata = PyDict::new(py);
    for (k, v) in &checkpoint.metadata {
        metadata.set_item(k, v)?;
    }
    Ok((tensors, metadata))
}
