//! Per-sample caches of frozen computations: the backbone's visual tokens (so teacher
//! epochs do not pay for the ViT) and the teacher's latents and plans (so distillation does
//! not re-run the teacher). Computed once, under no_grad, kept in memory.

use crate::model::batch::ModelBatch;
use crate::{Error, Result};
use humain_tensor::Tensor;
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
    pub fn insert(&mut self, idx: usize, t: Tensor) {
        self.map.insert(idx, t);
    }
    pub fn get(&self, idx: usize) -> Option<&Tensor> {
        self.map.get(&idx)
    }
    /// Entries by sample index, in index order.
    pub fn sorted(&self) -> Vec<(usize, &Tensor)> {
        let mut v: Vec<(usize, &Tensor)> = self.map.iter().map(|(k, t)| (*k, t)).collect();
        v.sort_by_key(|e| e.0);
        v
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
                    .ok_or_else(|| Error::invalid(format!("cache: sample {i} was never cached")))
            })
            .collect::<Result<_>>()?;
        Ok(Tensor::stack(&rows, 0)?)
    }
}

/// The on-disk form of a cache of same-shaped f32 rows: `HMTOKEN1`, the row shape, the row
/// count, then per row its sample index (u64) and values (f32), all little-endian. Written
/// atomically (temporary file, then rename).
pub fn save_rows(path: &std::path::Path, cache: &SampleCache) -> Result<()> {
    let rows = cache.sorted();
    let Some((_, first)) = rows.first() else {
        return Ok(());
    };
    let shape = first.shape().to_vec();
    let mut out: Vec<u8> = Vec::new();
    out.extend_from_slice(b"HMTOKEN1");
    out.extend_from_slice(&(shape.len() as u64).to_le_bytes());
    for d in &shape {
        out.extend_from_slice(&(*d as u64).to_le_bytes());
    }
    out.extend_from_slice(&(rows.len() as u64).to_le_bytes());
    for (idx, t) in &rows {
        if t.shape() != shape.as_slice() {
            return Err(Error::invalid("token cache rows differ in shape"));
        }
        out.extend_from_slice(&(*idx as u64).to_le_bytes());
        for v in t.to_vec_f32() {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let tmp = path.with_extension(format!("tmp{}", std::process::id()));
    std::fs::write(&tmp, &out).map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// Reads a file written by `save_rows`; None if it is absent, truncated or not one.
pub fn load_rows(path: &std::path::Path) -> Option<SampleCache> {
    let bytes = std::fs::read(path).ok()?;
    let mut pos = 0usize;
    let u64_at = |pos: &mut usize| -> Option<u64> {
        let b = bytes.get(*pos..*pos + 8)?;
        *pos += 8;
        Some(u64::from_le_bytes(b.try_into().ok()?))
    };
    if bytes.get(..8)? != b"HMTOKEN1" {
        return None;
    }
    pos += 8;
    let rank = u64_at(&mut pos)? as usize;
    if rank > 8 {
        return None;
    }
    let shape: Vec<usize> = (0..rank)
        .map(|_| u64_at(&mut pos).map(|d| d as usize))
        .collect::<Option<_>>()?;
    let count = u64_at(&mut pos)? as usize;
    let numel: usize = shape.iter().product();
    let mut cache = SampleCache::default();
    for _ in 0..count {
        let idx = u64_at(&mut pos)? as usize;
        let raw = bytes.get(pos..pos + 4 * numel)?;
        pos += 4 * numel;
        let vals: Vec<f32> = raw
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        cache.insert(idx, Tensor::from_vec(vals, &shape).ok()?);
    }
    (pos == bytes.len()).then_some(cache)
}
