//! Model checkpoints as safetensors files: tensors in, tensors out. The format itself
//! (its bounds, tiling and overflow checks, the deterministic writer) is
//! `humain-safetensors`, the project's one reader and writer; this module maps its
//! typed byte views to and from [`Tensor`]s.
//!
//! Dtypes: F32, F64, F16 and BF16 load as themselves; I64 (PyTorch's num_batches_tracked)
//! loads as F64, and only under a name ending in `num_batches_tracked`: an integer tensor
//! anywhere else would be cast into a weight. Tensors whose name ends in
//! `num_batches_tracked` are written as I64.

use humain_safetensors::{self as format, Dtype, Entry};
use humain_tensor::{DType, Error, Result, Storage, Tensor};
use std::collections::BTreeMap;
use std::path::Path;

pub use humain_safetensors::MAX_HEADER;

/// Tensors by name, in a fixed (sorted) order, plus the metadata string map.
#[derive(Clone, Debug, Default)]
pub struct SafeTensors {
    pub tensors: BTreeMap<String, Tensor>,
    pub metadata: BTreeMap<String, String>,
}

fn bad(why: impl Into<String>) -> Error {
    Error::other("safetensors", why)
}

fn is_int_counter(name: &str) -> bool {
    name.ends_with("num_batches_tracked")
}

fn file_dtype(d: DType) -> Result<Dtype> {
    Dtype::from_name(d.name()).ok_or_else(|| bad(format!("no safetensors dtype for {d:?}")))
}

/// The file's bytes for these tensors (non-contiguous views are gathered).
pub fn serialize(
    tensors: &BTreeMap<String, Tensor>,
    metadata: &BTreeMap<String, String>,
) -> Result<Vec<u8>> {
    let mut blobs: Vec<(Dtype, Vec<u8>)> = Vec::with_capacity(tensors.len());
    for (name, t) in tensors {
        blobs.push(if is_int_counter(name) {
            let v: Vec<u8> = t
                .to_vec_f64()
                .iter()
                .flat_map(|&x| (x.round() as i64).to_le_bytes())
                .collect();
            (Dtype::I64, v)
        } else {
            // A contiguous view may still sit inside a larger buffer: cut out its bytes.
            let c = t.contiguous();
            let es = c.dtype().size_in_bytes();
            let (o, n) = (c.layout().offset() * es, c.numel() * es);
            let all = c.storage().to_le_bytes();
            (file_dtype(c.dtype())?, all[o..o + n].to_vec())
        });
    }
    let entries: Vec<Entry> = tensors
        .iter()
        .zip(&blobs)
        .map(|((name, t), (dtype, data))| Entry {
            name,
            dtype: *dtype,
            shape: t.shape(),
            data,
        })
        .collect();
    format::serialize(&entries, metadata).map_err(bad)
}

/// A tensor's dtype, refused before its data is read if it is not one a checkpoint holds.
fn check_dtype(name: &str, d: Dtype) -> Result<Option<DType>> {
    match d {
        Dtype::I64 if !is_int_counter(name) => Err(bad(format!(
            "{name}: an integer (I64) tensor where a float weight belongs (only a BatchNorm's num_batches_tracked may be I64)"
        ))),
        Dtype::I64 => Ok(None),
        d => DType::from_name(d.name())
            .map(Some)
            .ok_or_else(|| bad(format!("{name}: unsupported dtype {}", d.name()))),
    }
}

/// One tensor from its stored bytes.
fn to_tensor(name: &str, d: Dtype, shape: &[usize], data: &[u8]) -> Result<Tensor> {
    let storage = match check_dtype(name, d)? {
        None => Storage::F64(
            data.chunks_exact(8)
                .map(|c| i64::from_le_bytes(c.try_into().expect("8 bytes")) as f64)
                .collect(),
        ),
        Some(dt) => Storage::from_le_bytes(dt, data)
            .ok_or_else(|| bad(format!("{name}: bad byte length")))?,
    };
    Tensor::from_storage(storage, shape).map_err(|x| bad(format!("{name}: {x}")))
}

/// Parses a whole file's bytes.
pub fn deserialize(bytes: &[u8]) -> Result<SafeTensors> {
    let f = format::parse(bytes).map_err(bad)?;
    let mut out = SafeTensors {
        tensors: BTreeMap::new(),
        metadata: f.metadata,
    };
    for (name, v) in f.tensors {
        let t = to_tensor(&name, v.dtype, &v.shape, v.data)?;
        out.tensors.insert(name, t);
    }
    Ok(out)
}

/// Writes `bytes` to `path` atomically (`humain_safetensors::write_atomic`).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    format::write_atomic(path, bytes).map_err(bad)
}

pub fn save(
    path: &Path,
    tensors: &BTreeMap<String, Tensor>,
    metadata: &BTreeMap<String, String>,
) -> Result<()> {
    write_atomic(path, &serialize(tensors, metadata)?)
}

/// Opens a checkpoint file: a regular file of at most `MAX_FILE_BYTES` (checked before it
/// is opened), its header read and checked, with every dtype, before any tensor is.
pub fn open(path: &Path) -> Result<format::Reader> {
    let r = format::Reader::open(path, format::MAX_FILE_BYTES).map_err(|e| match e {
        format::ReadError::Io(e) => bad(format!("cannot read {}: {e}", path.display())),
        format::ReadError::Format(why) => bad(format!("{}: {why}", path.display())),
    })?;
    for (name, info) in &r.header().tensors {
        check_dtype(name, info.dtype).map_err(|e| named(path, e))?;
    }
    Ok(r)
}

/// An error of this module, prefixed with the file's path.
fn named(path: &Path, e: Error) -> Error {
    match e {
        Error::Other { why, .. } => bad(format!("{}: {why}", path.display())),
        e => e,
    }
}

/// Reads every tensor of an opened file, one at a time: what is held is the tensors read so
/// far, never the whole file besides them.
pub fn read_all(path: &Path, r: &format::Reader) -> Result<SafeTensors> {
    let h = r.header();
    let mut out = SafeTensors {
        tensors: BTreeMap::new(),
        metadata: h.metadata.clone(),
    };
    for (name, info) in &h.tensors {
        let bytes = r
            .read(name)
            .map_err(|e| bad(format!("{}: {e}", path.display())))?;
        let t = to_tensor(name, info.dtype, &info.shape, &bytes).map_err(|e| named(path, e))?;
        out.tensors.insert(name.clone(), t);
    }
    Ok(out)
}

/// Reads a checkpoint file ([`open`], then [`read_all`]).
pub fn load(path: &Path) -> Result<SafeTensors> {
    read_all(path, &open(path)?)
}
