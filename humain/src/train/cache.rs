//! Per-sample caches of frozen computations: the backbone's visual tokens (so teacher
//! epochs do not pay for the ViT) and the teacher's latents and plans (so distillation does
//! not re-run the teacher). Computed once, under no_grad, kept in memory.

use super::batch::ModelBatch;
use humain_tensor::{Error, Result, Tensor};
use std::collections::HashMap;

/// Sample index -> one tensor per sample (e.g. [T, N, Dv] tokens or a [D] latent).
#[derive(Default)]
pub struct SampleCache {
    map: HashMap<usize, Tensor>,
}

impl SampleCache {
    pub fn len(&self) -> usize {
        self.map.len()
    }
    pub fn is_empty(&self) -> bool {
        self.map.is_empty()
    }
    /// Stores row i of `batched` ([B, ...]) under the batch's i-th sample index.
    pub fn insert_batch(&mut self, b: &ModelBatch, batched: &Tensor) -> Result<()> {
        for (i, &idx) in b.indices.iter().enumerate() {
            let row = batched.narrow(0, i, 1)?.contiguous();
            let shape = row.shape()[1..].to_vec();
            self.map.insert(idx, row.reshape(&shape)?);
        }
        Ok(())
    }
    pub fn contains(&self, b: &ModelBatch) -> bool {
        b.indices.iter().all(|i| self.map.contains_key(i))
    }
    /// The cached rows of a batch, stacked: [B, ...].
    pub fn gather(&self, b: &ModelBatch) -> Result<Tensor> {
        let rows: Vec<&Tensor> = b
            .indices
            .iter()
            .map(|i| {
                self.map
                    .get(i)
                    .ok_or_else(|| Error::other("cache", format!("sample {i} was never cached")))
            })
            .collect::<Result<_>>()?;
        Tensor::stack(&rows, 0)
    }
}
