//! Per-sample caches of frozen computations: the backbone's visual tokens (so teacher
//! epochs do not pay for the ViT) and the teacher's latents (so distillation does not
//! re-run the teacher). Computed once, under no_grad, and kept in a file, not in memory: a
//! batch's rows are read back when the batch comes (from the page cache, mostly), so the
//! memory of a training run does not grow with its dataset (docs/scale.md). The base
//! configuration's tokens are 189 KB a sample (6 x 41 x 192 f32), 19 GB for 100k samples.
//!
//! The file is a scratch file, removed with the cache (on Unix at once: an unlinked file
//! lives until it is closed, so even a killed run leaves nothing), or the `--token-cache`
//! file beside the dataset, kept for later runs and replaced atomically.
//!
//! Layout, all little-endian: `HMTOKEN2`; u64s: the rows' dtype (0 f32, 1 f16), the rank,
//! the row shape, the dataset's sample count S; S u32 slots (1 + the row of sample i, 0
//! for none); then the rows, in the order they were computed.

use crate::model::batch::ModelBatch;
use crate::{Error, Result};
use humain_tensor::Tensor;
use std::fs::File;
use std::path::{Path, PathBuf};

/// How a cache stores its rows. f16 halves the file (and the page cache it needs) at a
/// rounding of 2^-11 relative (docs/scale.md measures what it costs a teacher).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RowDtype {
    F32,
    F16,
}

impl RowDtype {
    pub fn parse(s: &str) -> Result<RowDtype> {
        match s {
            "f32" => Ok(RowDtype::F32),
            "f16" => Ok(RowDtype::F16),
            _ => Err(Error::invalid(format!(
                "a cache's rows are f32 or f16, not '{s}'"
            ))),
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            RowDtype::F32 => "f32",
            RowDtype::F16 => "f16",
        }
    }
    fn size(self) -> usize {
        match self {
            RowDtype::F32 => 4,
            RowDtype::F16 => 2,
        }
    }
    fn code(self) -> u64 {
        match self {
            RowDtype::F32 => 0,
            RowDtype::F16 => 1,
        }
    }
    fn encode(self, values: &[f32], out: &mut Vec<u8>) {
        match self {
            RowDtype::F32 => out.extend(values.iter().flat_map(|v| v.to_le_bytes())),
            RowDtype::F16 => out.extend(
                values
                    .iter()
                    .flat_map(|v| half::f16::from_f32(*v).to_bits().to_le_bytes()),
            ),
        }
    }
    fn decode(self, bytes: &[u8], out: &mut Vec<f32>) {
        match self {
            RowDtype::F32 => out.extend(
                bytes
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])),
            ),
            RowDtype::F16 => out.extend(
                bytes
                    .chunks_exact(2)
                    .map(|c| half::f16::from_bits(u16::from_le_bytes([c[0], c[1]])).to_f32()),
            ),
        }
    }
}

const MAGIC: &[u8; 8] = b"HMTOKEN2";
/// Rows of more dimensions than this are no cache of ours.
const MAX_RANK: u64 = 8;

/// Sample index -> one row of a fixed shape (e.g. [T, N, Dv] tokens or a [D] latent), in a
/// file. Memory: 4 bytes per sample of the dataset (the slots), whatever the rows' size.
pub struct SampleCache {
    file: File,
    shape: Vec<usize>,
    numel: usize,
    dtype: RowDtype,
    /// Per sample of the dataset: 1 + its row, or 0.
    slots: Vec<u32>,
    rows: u32,
    /// Where the rows begin.
    head: u64,
    /// The file, while it has a name that is ours to remove: a named scratch file (where
    /// an open file cannot be unlinked) or a `--token-cache` file not yet persisted.
    temporary: Option<PathBuf>,
    writable: bool,
}

/// What [`SampleCache::open`] found at a cache's path.
pub enum CacheFile {
    /// Nothing there.
    Absent,
    Loaded(SampleCache),
    /// A regular file that is not a cache of these rows (truncated, of another shape or
    /// dtype, for another dataset, garbage): why. It is recomputed and written again.
    Unusable(String),
}

/// `row_bytes` of a shape and dtype, None on overflow.
fn row_bytes(shape: &[usize], dtype: RowDtype) -> Option<u64> {
    shape
        .iter()
        .try_fold(dtype.size() as u64, |a, &d| a.checked_mul(d as u64))
}

fn header_bytes(rank: usize, samples: usize) -> Option<u64> {
    (samples as u64)
        .checked_mul(4)?
        .checked_add(8 + 8 + 8 + 8 * rank as u64 + 8)
}

use humain_data::files::{read_exact_at as read_at, write_all_at as write_at};

impl SampleCache {
    /// An empty cache of `samples` slots in a new scratch file in `dir`, gone when the
    /// cache is dropped (or the process dies, on Unix).
    pub fn scratch(
        dir: &Path,
        shape: &[usize],
        dtype: RowDtype,
        samples: usize,
    ) -> Result<SampleCache> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let stamp = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        let path = dir.join(format!(
            ".humain-cache-{}-{stamp:x}.tmp",
            std::process::id()
        ));
        let mut c = Self::create(&path, shape, dtype, samples)?;
        #[cfg(unix)]
        if std::fs::remove_file(&path).is_ok() {
            c.temporary = None;
        }
        Ok(c)
    }

    /// An empty cache in a new file at `path` (which must not exist), removed when the
    /// cache is dropped unless [`SampleCache::persist`] gives it its final name first.
    pub fn create(
        path: &Path,
        shape: &[usize],
        dtype: RowDtype,
        samples: usize,
    ) -> Result<SampleCache> {
        if shape.len() as u64 > MAX_RANK || samples > u32::MAX as usize - 1 {
            return Err(Error::invalid(format!(
                "a cache of {samples} rows of shape {shape:?} is beyond its format"
            )));
        }
        let (Some(_), Some(head)) = (row_bytes(shape, dtype), header_bytes(shape.len(), samples))
        else {
            return Err(Error::invalid(format!(
                "cache rows of shape {shape:?} overflow"
            )));
        };
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .open(path)
            .map_err(|e| Error::io(path, e))?;
        let mut c = SampleCache {
            file,
            shape: shape.to_vec(),
            numel: shape.iter().product(),
            dtype,
            slots: vec![0; samples],
            rows: 0,
            head,
            temporary: Some(path.to_path_buf()),
            writable: true,
        };
        c.write_header().map_err(|e| Error::io(path, e))?;
        Ok(c)
    }

    fn write_header(&mut self) -> std::io::Result<()> {
        let mut h: Vec<u8> = Vec::with_capacity(self.head as usize);
        h.extend_from_slice(MAGIC);
        for v in [self.dtype.code(), self.shape.len() as u64] {
            h.extend_from_slice(&v.to_le_bytes());
        }
        for d in &self.shape {
            h.extend_from_slice(&(*d as u64).to_le_bytes());
        }
        h.extend_from_slice(&(self.slots.len() as u64).to_le_bytes());
        for s in &self.slots {
            h.extend_from_slice(&s.to_le_bytes());
        }
        write_at(&self.file, &h, 0)
    }

    /// Writes the slots, flushes the file to the disk and renames it to `path`
    /// (atomically: a reader sees the old cache or the whole new one). The cache stays
    /// open for reading.
    pub fn persist(&mut self, path: &Path) -> Result<()> {
        let Some(tmp) = self.temporary.clone() else {
            return Err(Error::invalid("a scratch cache has no name to persist"));
        };
        self.write_header().map_err(|e| Error::io(&tmp, e))?;
        self.file.sync_all().map_err(|e| Error::io(&tmp, e))?;
        std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))?;
        self.temporary = None;
        Ok(())
    }

    /// Opens a cache written by [`SampleCache::persist`] for reading, if its rows have
    /// shape `want` and dtype `dtype` and it is for a dataset of `samples` samples. Anything
    /// but a regular file is an error, found before it is opened (a pipe would block); a
    /// file that is not such a cache is [`CacheFile::Unusable`], its sizes checked (no
    /// overflow) before anything is allocated from them, and only its header is read.
    pub fn open(path: &Path, want: &[usize], dtype: RowDtype, samples: usize) -> Result<CacheFile> {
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
        let (Some(row), Some(head)) = (row_bytes(want, dtype), header_bytes(want.len(), samples))
        else {
            return Err(Error::invalid(format!(
                "cache rows of shape {want:?} overflow"
            )));
        };
        let unusable = |why: String| Ok(CacheFile::Unusable(why));
        if md.len() < head {
            return unusable(format!(
                "{} bytes, less than the {head}-byte header of {samples} samples' rows of shape {want:?}",
                md.len()
            ));
        }
        let file = match File::open(path) {
            Ok(f) => f,
            Err(e) => return unusable(e.to_string()),
        };
        let mut h = vec![0u8; head as usize];
        if let Err(e) = read_at(&file, &mut h, 0) {
            return unusable(e.to_string());
        }
        let mut expect: Vec<u8> = MAGIC.to_vec();
        for v in [dtype.code(), want.len() as u64] {
            expect.extend_from_slice(&v.to_le_bytes());
        }
        for d in want {
            expect.extend_from_slice(&(*d as u64).to_le_bytes());
        }
        expect.extend_from_slice(&(samples as u64).to_le_bytes());
        if h[..8] != MAGIC[..] {
            return unusable("not a cache of ours (no HMTOKEN2 magic)".into());
        }
        if h[..expect.len()] != expect[..] {
            return unusable(format!(
                "not rows of shape {want:?} in {} for {samples} samples",
                dtype.name()
            ));
        }
        let slots: Vec<u32> = h[expect.len()..]
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        // Every row is some sample's, once.
        let rows = slots.iter().filter(|&&s| s > 0).count() as u64;
        let mut seen = vec![false; rows as usize];
        for &s in slots.iter().filter(|&&s| s > 0) {
            match seen.get_mut(s as usize - 1) {
                Some(x) if !*x => *x = true,
                _ => return unusable(format!("slot {s} out of place ({rows} rows)")),
            }
        }
        let body = md.len() - head;
        if Some(body) != rows.checked_mul(row) {
            return unusable(format!(
                "{body} bytes of rows, {rows} rows of {row} bytes expected"
            ));
        }
        Ok(CacheFile::Loaded(SampleCache {
            file,
            shape: want.to_vec(),
            numel: want.iter().product(),
            dtype,
            slots,
            rows: rows as u32,
            head,
            temporary: None,
            writable: false,
        }))
    }

    pub fn shape(&self) -> &[usize] {
        &self.shape
    }
    /// How many samples have a row.
    pub fn len(&self) -> usize {
        self.rows as usize
    }
    pub fn is_empty(&self) -> bool {
        self.rows == 0
    }
    pub fn has(&self, idx: usize) -> bool {
        self.slots.get(idx).is_some_and(|&s| s > 0)
    }
    /// Whether every sample of `indices` (a batch's) has a row.
    pub fn contains(&self, indices: &[usize]) -> bool {
        indices.iter().all(|&i| self.has(i))
    }
    /// The samples that have a row, in index order.
    pub fn indices(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.slots.len()).filter(|&i| self.has(i))
    }

    fn row_len(&self) -> u64 {
        (self.numel * self.dtype.size()) as u64
    }

    /// Stores `values` (one row, f32) as sample `idx`'s row, in place of any it had.
    fn put(&mut self, idx: usize, values: &[f32]) -> Result<()> {
        if !self.writable {
            return Err(Error::invalid("cache: this cache was opened for reading"));
        }
        if values.len() != self.numel || idx >= self.slots.len() {
            return Err(Error::invalid(format!(
                "cache: a row of {} values for sample {idx}; rows of {:?} for {} samples",
                values.len(),
                self.shape,
                self.slots.len()
            )));
        }
        let row = match self.slots[idx] {
            0 => {
                self.rows += 1;
                self.slots[idx] = self.rows;
                self.rows - 1
            }
            s => s - 1,
        };
        let mut bytes = Vec::with_capacity(self.row_len() as usize);
        self.dtype.encode(values, &mut bytes);
        write_at(&self.file, &bytes, self.head + row as u64 * self.row_len())
            .map_err(|e| Error::invalid(format!("cache: cannot write a row: {e}")))
    }

    /// Stores row i of `batched` ([B, ...]) as the batch's i-th sample's.
    pub fn insert_batch(&mut self, b: &ModelBatch, batched: &Tensor) -> Result<()> {
        let v = batched.contiguous().to_vec_f32();
        if v.len() != b.indices.len() * self.numel {
            return Err(Error::invalid(format!(
                "cache: {} values for {} rows of shape {:?}",
                v.len(),
                b.indices.len(),
                self.shape
            )));
        }
        for (i, &idx) in b.indices.iter().enumerate() {
            self.put(idx, &v[i * self.numel..(i + 1) * self.numel])?;
        }
        Ok(())
    }

    pub fn insert(&mut self, idx: usize, t: &Tensor) -> Result<()> {
        self.put(idx, &t.contiguous().to_vec_f32())
    }

    /// Copies every row of `other` (of the same shape) into this cache.
    pub fn extend_from(&mut self, other: &SampleCache) -> Result<()> {
        if other.shape != self.shape {
            return Err(Error::invalid("cache: rows of another shape"));
        }
        let (mut bytes, mut v) = (Vec::new(), Vec::with_capacity(self.numel));
        for idx in other.indices() {
            v.clear();
            other.read_row(idx, &mut bytes, &mut v)?;
            self.put(idx, &v)?;
        }
        Ok(())
    }

    /// Appends sample `idx`'s row (f32) to `out`, reading it through `bytes` (resized to a
    /// row; one buffer serves a whole batch).
    fn read_row(&self, idx: usize, bytes: &mut Vec<u8>, out: &mut Vec<f32>) -> Result<()> {
        let s = match self.slots.get(idx) {
            Some(&s) if s > 0 => s,
            _ => {
                return Err(Error::invalid(format!(
                    "cache: sample {idx} was never cached"
                )))
            }
        };
        bytes.resize(self.row_len() as usize, 0);
        read_at(
            &self.file,
            bytes,
            self.head + (s - 1) as u64 * self.row_len(),
        )
        .map_err(|e| {
            Error::invalid(format!(
                "cache: cannot read sample {idx}'s row: {e} (the file shrank?)"
            ))
        })?;
        self.dtype.decode(bytes, out);
        Ok(())
    }

    /// Sample `idx`'s row, if it has one.
    pub fn get(&self, idx: usize) -> Result<Option<Tensor>> {
        if !self.has(idx) {
            return Ok(None);
        }
        let mut v = Vec::with_capacity(self.numel);
        self.read_row(idx, &mut Vec::new(), &mut v)?;
        Ok(Some(Tensor::from_vec(v, &self.shape)?))
    }

    /// The rows of `indices` (a batch's samples), stacked: [B, ...].
    pub fn gather(&self, indices: &[usize]) -> Result<Tensor> {
        let mut v = Vec::with_capacity(indices.len() * self.numel);
        let mut bytes = Vec::new();
        for &i in indices {
            self.read_row(i, &mut bytes, &mut v)?;
        }
        let mut shape = vec![indices.len()];
        shape.extend(&self.shape);
        Ok(Tensor::from_vec(v, &shape)?)
    }
}

impl Drop for SampleCache {
    fn drop(&mut self) {
        if let Some(p) = self.temporary.take() {
            let _ = std::fs::remove_file(p);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("humain-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn filled(path: &Path, rows: &[(usize, f32)], shape: &[usize], n: usize) -> SampleCache {
        let k: usize = shape.iter().product();
        let mut c = SampleCache::create(path, shape, RowDtype::F32, n).unwrap();
        for &(i, v) in rows {
            c.insert(i, &Tensor::from_vec(vec![v; k], shape).unwrap())
                .unwrap();
        }
        c
    }

    #[test]
    fn a_persisted_cache_opens_again_with_the_same_rows() {
        let d = dir("cache");
        let p = d.join("c.bin");
        let mut c = filled(&d.join("c.tmp"), &[(2, 3.0), (0, 1.0)], &[2, 3], 3);
        // Written over in place: still two rows.
        c.insert(2, &Tensor::from_vec(vec![4.0; 6], &[2, 3]).unwrap())
            .unwrap();
        c.persist(&p).unwrap();
        assert!(!d.join("c.tmp").exists());
        let CacheFile::Loaded(c) = SampleCache::open(&p, &[2, 3], RowDtype::F32, 3).unwrap() else {
            panic!("not loaded")
        };
        assert_eq!(c.len(), 2);
        assert_eq!(c.indices().collect::<Vec<_>>(), vec![0, 2]);
        assert_eq!(c.get(2).unwrap().unwrap().to_vec_f32(), vec![4.0; 6]);
        assert_eq!(c.get(0).unwrap().unwrap().to_vec_f32(), vec![1.0; 6]);
        assert!(c.get(1).unwrap().is_none());
        // Read-only: no writes.
        let mut c = c;
        assert!(c
            .insert(1, &Tensor::from_vec(vec![0.0; 6], &[2, 3]).unwrap())
            .is_err());
        // Another shape, dtype or dataset size: not this cache. Nothing there: absent.
        for (shape, dtype, n) in [
            (&[3usize, 2][..], RowDtype::F32, 3),
            (&[2, 3], RowDtype::F16, 3),
            (&[2, 3], RowDtype::F32, 4),
        ] {
            assert!(
                matches!(
                    SampleCache::open(&p, shape, dtype, n).unwrap(),
                    CacheFile::Unusable(_)
                ),
                "{shape:?} {dtype:?} {n}"
            );
        }
        assert!(matches!(
            SampleCache::open(&d.join("none"), &[2, 3], RowDtype::F32, 3).unwrap(),
            CacheFile::Absent
        ));
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_scratch_cache_leaves_no_file_and_f16_rows_round_to_half_precision() {
        let d = dir("cache-scratch");
        let mut c = SampleCache::scratch(&d, &[4], RowDtype::F16, 5).unwrap();
        let v = [1.0f32, -2.5e-3, 2.71, 60000.0];
        c.insert(4, &Tensor::from_vec(v.to_vec(), &[4]).unwrap())
            .unwrap();
        c.insert(1, &Tensor::from_vec(vec![0.5; 4], &[4]).unwrap())
            .unwrap();
        #[cfg(unix)]
        assert_eq!(
            std::fs::read_dir(&d).unwrap().count(),
            0,
            "unlinked at once"
        );
        assert!(c.contains(&[4, 1]) && !c.contains(&[4, 0]));
        let g = c.gather(&[4, 1]).unwrap();
        assert_eq!(g.shape(), &[2, 4]);
        let g = g.to_vec_f32();
        for (a, x) in g[..4].iter().zip(v) {
            assert!((a - x).abs() <= x.abs() * 1e-3, "{a} vs {x}");
        }
        assert_eq!(&g[4..], &[0.5; 4]);
        assert!(c.gather(&[0]).is_err());
        drop(c);
        assert_eq!(std::fs::read_dir(&d).unwrap().count(), 0);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn an_unpersisted_cache_is_removed_when_dropped() {
        let d = dir("cache-drop");
        let p = d.join("c.tmp");
        drop(filled(&p, &[(0, 1.0)], &[2], 1));
        assert!(!p.exists());
        let _ = std::fs::remove_dir_all(&d);
    }

    fn u64s(v: &[u64]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    #[test]
    fn a_hostile_file_is_unusable_without_overflow_or_allocation() {
        let d = dir("cache-bad");
        let p = d.join("c.bin");
        let head = |slots: &[u32]| {
            let mut h = [MAGIC.to_vec(), u64s(&[0, 2, 2, 3, slots.len() as u64])].concat();
            h.extend(slots.iter().flat_map(|s| s.to_le_bytes()));
            h
        };
        let row = vec![0u8; 24];
        for (what, bytes) in [
            ("no magic", [b"HMTOKEN1".to_vec(), vec![0; 64]].concat()),
            ("truncated header", head(&[1, 0])[..30].to_vec()),
            ("a row too few", head(&[1, 2])),
            (
                "a row too many",
                [head(&[1, 0]), row.clone(), row.clone()].concat(),
            ),
            (
                "a slot past the rows",
                [head(&[3, 0]), row.clone()].concat(),
            ),
            (
                "one row twice",
                [head(&[1, 1]), row.clone(), row.clone()].concat(),
            ),
        ] {
            std::fs::write(&p, bytes).unwrap();
            assert!(
                matches!(
                    SampleCache::open(&p, &[2, 3], RowDtype::F32, 2).unwrap(),
                    CacheFile::Unusable(_)
                ),
                "{what}: accepted"
            );
        }
        // Shapes whose byte count overflows: an error, not a panic.
        assert!(SampleCache::open(&p, &[1 << 32, 1 << 32, 1 << 32], RowDtype::F32, 2).is_err());
        // A sparse file larger than its header says: never read whole.
        std::fs::write(&p, head(&[1, 0])).unwrap();
        std::fs::OpenOptions::new()
            .write(true)
            .open(&p)
            .unwrap()
            .set_len(2 << 30)
            .unwrap();
        assert!(matches!(
            SampleCache::open(&p, &[2, 3], RowDtype::F32, 2).unwrap(),
            CacheFile::Unusable(_)
        ));
        // Not a regular file: an error naming it.
        let e = SampleCache::open(&d, &[2, 3], RowDtype::F32, 2)
            .err()
            .expect("a directory")
            .to_string();
        assert!(e.contains("not a regular file"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }
}
