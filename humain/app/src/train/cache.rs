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

/// What [`load_rows`] found at a cache's path.
pub enum CacheFile {
    /// Nothing there (not even a dangling symlink's target).
    Absent,
    Loaded(SampleCache),
    /// A regular file that is not a cache of these rows (truncated, of another shape, too
    /// large, garbage): why. It is recomputed and written again.
    Unusable(String),
}

/// The header's bytes at most: magic, rank, a shape of up to 8 dimensions, the row count.
const MAX_HEAD: u64 = 8 + 8 + 8 * 8 + 8;

/// Reads a file written by `save_rows` whose rows must have shape `want` and be for
/// samples below `samples` (so the file is at most the header and `samples` rows: never
/// more memory than the cache itself would take). Anything but a regular file is an error,
/// found before it is opened (a pipe would block, a device never end); a file that is not
/// such a cache is [`CacheFile::Unusable`], its sizes checked (no overflow) before anything
/// is allocated from them.
pub fn load_rows(path: &std::path::Path, want: &[usize], samples: usize) -> Result<CacheFile> {
    let md = match std::fs::metadata(path) {
        Ok(md) => md,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(CacheFile::Absent),
        Err(e) => return Ok(CacheFile::Unusable(e.to_string())),
    };
    if !md.is_file() {
        return Err(Error::format(
            path,
            "the token cache is not a regular file (a device, a pipe or a directory): remove it, or train without --token-cache",
        ));
    }
    let unusable = |why: String| Ok(CacheFile::Unusable(why));
    let row_bytes = want
        .iter()
        .try_fold(4u64, |a, &d| a.checked_mul(d as u64))
        .and_then(|b| b.checked_add(8));
    let max = row_bytes
        .and_then(|r| r.checked_mul(samples as u64))
        .and_then(|b| b.checked_add(MAX_HEAD))
        .ok_or_else(|| Error::invalid(format!("token rows of shape {want:?} overflow")))?;
    if md.len() > max {
        return unusable(format!(
            "{} bytes, more than the {max} the tokens of {samples} samples take",
            md.len()
        ));
    }
    let bytes = match humain_data::files::read_bytes(path, max) {
        Ok(b) => b,
        Err(e) => return unusable(e.to_string()),
    };
    match parse_rows(&bytes, want, samples) {
        Ok(c) => Ok(CacheFile::Loaded(c)),
        Err(why) => unusable(why),
    }
}

/// The rows of a cache file's bytes, every size checked before it is used.
fn parse_rows(
    bytes: &[u8],
    want: &[usize],
    samples: usize,
) -> std::result::Result<SampleCache, String> {
    let mut pos = 0usize;
    let u64_at = |pos: &mut usize| -> std::result::Result<u64, String> {
        let b = bytes
            .get(*pos..*pos + 8)
            .ok_or_else(|| format!("truncated at byte {pos}"))?;
        *pos += 8;
        Ok(u64::from_le_bytes(b.try_into().expect("8 bytes")))
    };
    if bytes.get(..8) != Some(b"HMTOKEN1".as_slice()) {
        return Err("not a token cache (no HMTOKEN1 magic)".into());
    }
    pos += 8;
    let rank = u64_at(&mut pos)?;
    if rank > 8 {
        return Err(format!("rank {rank}, more than 8"));
    }
    let shape: Vec<u64> = (0..rank)
        .map(|_| u64_at(&mut pos))
        .collect::<std::result::Result<_, _>>()?;
    let want64: Vec<u64> = want.iter().map(|&d| d as u64).collect();
    if shape != want64 {
        return Err(format!(
            "rows of shape {shape:?}, this backbone's tokens are {want:?}"
        ));
    }
    let count = u64_at(&mut pos)?;
    if count > samples as u64 {
        return Err(format!(
            "{count} rows, more than the dataset's {samples} samples"
        ));
    }
    // `want` fits: `load_rows` bounded the file by its row size without overflow.
    let numel: usize = want.iter().product();
    let row = 8 + 4 * numel;
    let body = bytes.len() - pos;
    if Some(body) != (count as usize).checked_mul(row) {
        return Err(format!(
            "{body} bytes of rows, {count} rows of {row} bytes expected"
        ));
    }
    let mut cache = SampleCache::default();
    for _ in 0..count {
        let idx = u64_at(&mut pos)?;
        if idx >= samples as u64 {
            return Err(format!(
                "a row for sample {idx}, past the dataset's {samples}"
            ));
        }
        let raw = &bytes[pos..pos + 4 * numel];
        pos += 4 * numel;
        let vals: Vec<f32> = raw
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        let t = Tensor::from_vec(vals, want).map_err(|e| e.to_string())?;
        cache.insert(idx as usize, t);
    }
    Ok(cache)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cache_of(rows: &[(usize, f32)], shape: &[usize]) -> SampleCache {
        let n: usize = shape.iter().product();
        let mut c = SampleCache::default();
        for &(i, v) in rows {
            c.insert(i, Tensor::from_vec(vec![v; n], shape).unwrap());
        }
        c
    }

    fn u64s(v: &[u64]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    #[test]
    fn a_saved_cache_loads_back() {
        let dir = std::env::temp_dir().join(format!("humain-cache-{}", std::process::id()));
        let p = dir.join("c.bin");
        save_rows(&p, &cache_of(&[(0, 1.0), (2, 3.0)], &[2, 3])).unwrap();
        let CacheFile::Loaded(c) = load_rows(&p, &[2, 3], 3).unwrap() else {
            panic!("not loaded")
        };
        assert_eq!(c.len(), 2);
        assert_eq!(c.get(2).unwrap().to_vec_f32(), vec![3.0; 6]);
        // Another shape, or more rows than samples: not this cache.
        assert!(matches!(
            load_rows(&p, &[3, 2], 3).unwrap(),
            CacheFile::Unusable(_)
        ));
        assert!(matches!(
            load_rows(&p, &[2, 3], 2).unwrap(),
            CacheFile::Unusable(_)
        ));
        assert!(matches!(
            load_rows(&dir.join("none.bin"), &[2, 3], 3).unwrap(),
            CacheFile::Absent
        ));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_hostile_header_is_unusable_without_overflow_or_allocation() {
        let dir = std::env::temp_dir().join(format!("humain-cache-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("c.bin");
        let row = [u64s(&[0]), vec![0u8; 24]].concat();
        for (what, head) in [
            ("2^32 cubed", u64s(&[3, 1 << 32, 1 << 32, 1 << 32, 1])),
            ("2^62", u64s(&[3, 1 << 62, 1, 1, 1])),
            ("rank 9", u64s(&[9, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1])),
            ("2^64-1 rows", u64s(&[2, 2, 3, u64::MAX])),
            ("another shape", u64s(&[3, 6, 21, 47, 1])),
        ] {
            std::fs::write(&p, [b"HMTOKEN1".to_vec(), head, row.clone()].concat()).unwrap();
            match load_rows(&p, &[2, 3], 4).unwrap() {
                CacheFile::Unusable(_) => {}
                _ => panic!("{what}: accepted"),
            }
        }
        // A row for a sample past the dataset.
        let far = [
            b"HMTOKEN1".to_vec(),
            u64s(&[2, 2, 3, 1, u64::MAX]),
            vec![0; 24],
        ]
        .concat();
        std::fs::write(&p, far).unwrap();
        assert!(matches!(
            load_rows(&p, &[2, 3], 4).unwrap(),
            CacheFile::Unusable(_)
        ));
        // Token shapes whose byte count overflows: an error, not a panic.
        assert!(load_rows(&p, &[1 << 32, 1 << 32, 1 << 32], 4).is_err());
        // A sparse file larger than the dataset's tokens: never read.
        std::fs::File::create(&p).unwrap().set_len(2 << 30).unwrap();
        let CacheFile::Unusable(why) = load_rows(&p, &[2, 3], 4).unwrap() else {
            panic!("a 2 GiB cache of 4 rows accepted")
        };
        assert!(why.contains("more than the"), "{why}");
        // Not a regular file: an error naming it.
        let e = load_rows(&dir, &[2, 3], 4)
            .err()
            .expect("a directory")
            .to_string();
        assert!(e.contains("not a regular file"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
