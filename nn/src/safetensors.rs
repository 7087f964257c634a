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

/// Parses a whole file's bytes.
pub fn deserialize(bytes: &[u8]) -> Result<SafeTensors> {
    let f = format::parse(bytes).map_err(bad)?;
    let mut out = SafeTensors {
        tensors: BTreeMap::new(),
        metadata: f.metadata,
    };
    for (name, v) in f.tensors {
        let storage = match v.dtype {
            Dtype::I64 if !name.ends_with("num_batches_tracked") => {
                return Err(bad(format!(
                    "{name}: an integer (I64) tensor where a float weight belongs (only a BatchNorm's num_batches_tracked may be I64)"
                )))
            }
            Dtype::I64 => Storage::F64(
                v.data
                    .chunks_exact(8)
                    .map(|c| i64::from_le_bytes(c.try_into().expect("8 bytes")) as f64)
                    .collect(),
            ),
            d => {
                let dt = DType::from_name(d.name())
                    .ok_or_else(|| bad(format!("{name}: unsupported dtype {}", d.name())))?;
                Storage::from_le_bytes(dt, v.data)
                    .ok_or_else(|| bad(format!("{name}: bad byte length")))?
            }
        };
        let t = Tensor::from_storage(storage, &v.shape).map_err(|x| bad(format!("{name}: {x}")))?;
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

pub fn load(path: &Path) -> Result<SafeTensors> {
    let bytes = humain_safetensors::read_regular_file(path, humain_safetensors::MAX_FILE_BYTES)
        .map_err(|e| bad(format!("cannot read {}: {e}", path.display())))?;
    deserialize(&bytes).map_err(|e| match e {
        Error::Other { why, .. } => bad(format!("{}: {why}", path.display())),
        e => e,
    })
}
