//! The safetensors format, read and written by hand (no dependency):
//!
//!   [u64 little-endian: header length n][n bytes: JSON header][raw little-endian data]
//!
//! The header maps each tensor name to {"dtype", "shape", "data_offsets": [begin, end]}
//! (offsets relative to the start of the data) and may hold "__metadata__", a string map.
//! We write the header padded with spaces to a multiple of 8 bytes, tensors in name order.
//!
//! The reader trusts nothing: the header length is bounded by the file and by 100 MB,
//! every offset and shape product is checked (with overflow checks) against the data, the
//! tensors must tile the data exactly (no overlap, no gap, no trailing bytes), and each
//! problem is a clear error naming the tensor. It never panics or reads out of bounds
//! (proptest-fuzzed in nn/tests/safetensors_fuzz.rs).
//!
//! Dtypes: F32, F64, F16 and BF16 load as themselves; I64 (PyTorch's num_batches_tracked)
//! loads as F64. Tensors whose name ends in `num_batches_tracked` are written as I64.

use crate::json::{self, Json};
use humain_tensor::{DType, Error, Result, Storage, Tensor};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

/// Upper bound of a header we accept (the reference implementation's limit).
pub const MAX_HEADER: u64 = 100_000_000;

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

/// The file's bytes for these tensors (non-contiguous views are gathered).
pub fn serialize(
    tensors: &BTreeMap<String, Tensor>,
    metadata: &BTreeMap<String, String>,
) -> Result<Vec<u8>> {
    let mut header = Vec::new();
    if !metadata.is_empty() {
        header.push(format!("\"__metadata__\":{}", json::string_map(metadata)));
    }
    let mut blobs: Vec<Vec<u8>> = Vec::with_capacity(tensors.len());
    let mut off = 0usize;
    for (name, t) in tensors {
        if name == "__metadata__" {
            return Err(bad("a tensor cannot be named __metadata__"));
        }
        let (dtype, bytes) = if is_int_counter(name) {
            let v: Vec<u8> = t
                .to_vec_f64()
                .iter()
                .flat_map(|&x| (x.round() as i64).to_le_bytes())
                .collect();
            ("I64", v)
        } else {
            // A contiguous view may still sit inside a larger buffer: cut out its bytes.
            let c = t.contiguous();
            let es = c.dtype().size_in_bytes();
            let (o, n) = (c.layout().offset() * es, c.numel() * es);
            let all = c.storage().to_le_bytes();
            (c.dtype().name(), all[o..o + n].to_vec())
        };
        let n = bytes.len();
        let shape: Vec<String> = t.shape().iter().map(|d| d.to_string()).collect();
        header.push(format!(
            "{}:{{\"dtype\":\"{dtype}\",\"shape\":[{}],\"data_offsets\":[{off},{}]}}",
            json::quote(name),
            shape.join(","),
            off + n
        ));
        off += n;
        blobs.push(bytes);
    }
    let mut h = format!("{{{}}}", header.join(",")).into_bytes();
    while h.len() % 8 != 0 {
        h.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + h.len() + off);
    out.extend_from_slice(&(h.len() as u64).to_le_bytes());
    out.extend_from_slice(&h);
    for b in blobs {
        out.extend_from_slice(&b);
    }
    Ok(out)
}

/// Parses a whole file's bytes.
pub fn deserialize(bytes: &[u8]) -> Result<SafeTensors> {
    let Some(len_bytes) = bytes.get(..8) else {
        return Err(bad(format!(
            "file too short for the 8-byte header length ({} bytes)",
            bytes.len()
        )));
    };
    let n = u64::from_le_bytes(len_bytes.try_into().expect("8 bytes"));
    if n > MAX_HEADER {
        return Err(bad(format!(
            "header length {n} exceeds the {MAX_HEADER}-byte limit"
        )));
    }
    let rest = (bytes.len() - 8) as u64;
    if n > rest {
        return Err(bad(format!(
            "truncated: the header claims {n} bytes, the file has {rest} after the length"
        )));
    }
    let n = n as usize;
    let header = &bytes[8..8 + n];
    let data = &bytes[8 + n..];
    let root = json::parse(header).map_err(|e| bad(format!("header is not valid JSON: {e}")))?;
    let Json::Object(entries) = root else {
        return Err(bad("header is not a JSON object"));
    };
    let mut out = SafeTensors::default();
    let mut spans: Vec<(u64, u64, String)> = Vec::new();
    let mut problems = Vec::new();
    for (name, v) in &entries {
        if name == "__metadata__" {
            let Json::Object(kv) = v else {
                return Err(bad("__metadata__ is not an object"));
            };
            for (k, s) in kv {
                let Some(s) = s.as_str() else {
                    return Err(bad(format!("__metadata__.{k} is not a string")));
                };
                out.metadata.insert(k.clone(), s.to_string());
            }
            continue;
        }
        match read_tensor(name, v, data) {
            Ok((t, b, e)) => {
                spans.push((b, e, name.clone()));
                out.tensors.insert(name.clone(), t);
            }
            Err(e) => problems.push(e),
        }
    }
    if !problems.is_empty() {
        return Err(bad(problems.join("; ")));
    }
    // The tensors must tile the data: sorted by start, each starts where the last ended.
    spans.sort();
    let mut end = 0u64;
    for (b, e, name) in &spans {
        if *b != end {
            return Err(bad(format!(
                "{name}: data starts at {b}, expected {end} ({})",
                if *b < end {
                    "overlaps the previous tensor"
                } else {
                    "leaves a gap"
                }
            )));
        }
        end = *e;
    }
    if end != data.len() as u64 {
        return Err(bad(format!(
            "{} bytes of data after the last tensor (expected {end})",
            data.len() as u64 - end.min(data.len() as u64)
        )));
    }
    Ok(out)
}

/// One header entry -> (tensor, begin, end).
fn read_tensor(
    name: &str,
    v: &Json,
    data: &[u8],
) -> std::result::Result<(Tensor, u64, u64), String> {
    let e = |why: &str| format!("{name}: {why}");
    let dtype = v
        .get("dtype")
        .and_then(|d| d.as_str())
        .ok_or_else(|| e("no dtype string"))?;
    let (elem, dt) = match dtype {
        "I64" => (8u64, None),
        s => match DType::from_name(s) {
            Some(d) => (d.size_in_bytes() as u64, Some(d)),
            None => return Err(e(&format!("unsupported dtype {s}"))),
        },
    };
    let Some(Json::Array(dims)) = v.get("shape") else {
        return Err(e("no shape array"));
    };
    let mut shape = Vec::with_capacity(dims.len());
    let mut numel: u64 = 1;
    for d in dims {
        let d = d
            .as_u64()
            .ok_or_else(|| e("shape entries must be non-negative integers"))?;
        numel = numel
            .checked_mul(d)
            .ok_or_else(|| e("shape product overflows"))?;
        shape.push(usize::try_from(d).map_err(|_| e("dimension too large"))?);
    }
    let Some(Json::Array(offs)) = v.get("data_offsets") else {
        return Err(e("no data_offsets array"));
    };
    let [b, end] = offs.as_slice() else {
        return Err(e("data_offsets must be [begin, end]"));
    };
    let (b, end) = (
        b.as_u64()
            .ok_or_else(|| e("offsets must be non-negative integers"))?,
        end.as_u64()
            .ok_or_else(|| e("offsets must be non-negative integers"))?,
    );
    if b > end {
        return Err(e(&format!("data_offsets [{b}, {end}] are reversed")));
    }
    let want = numel
        .checked_mul(elem)
        .ok_or_else(|| e("byte size overflows"))?;
    if end - b != want {
        return Err(e(&format!(
            "shape {shape:?} of {dtype} needs {want} bytes, data_offsets [{b}, {end}] hold {}",
            end - b
        )));
    }
    if end > data.len() as u64 {
        return Err(e(&format!(
            "data_offsets end {end} is past the data ({} bytes): truncated file?",
            data.len()
        )));
    }
    let raw = &data[b as usize..end as usize];
    let storage = match dt {
        Some(d) => Storage::from_le_bytes(d, raw).ok_or_else(|| e("bad byte length"))?,
        None => Storage::F64(
            raw.chunks_exact(8)
                .map(|c| i64::from_le_bytes(c.try_into().expect("8 bytes")) as f64)
                .collect(),
        ),
    };
    let t = Tensor::from_storage(storage, &shape).map_err(|x| e(&x.to_string()))?;
    Ok((t, b, end))
}

/// Writes `bytes` to `path` atomically: a temporary file in the same directory, fsync,
/// rename over the target, then fsync of the directory (best effort). A crash leaves
/// either the old file or the new one, never a torn one.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let io = |what: &str, e: std::io::Error| bad(format!("{what} {}: {e}", path.display()));
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let fname = path
        .file_name()
        .ok_or_else(|| bad(format!("{} is not a file path", path.display())))?;
    let tmp = dir.join(format!(
        ".{}.tmp.{}",
        fname.to_string_lossy(),
        std::process::id()
    ));
    let res = (|| {
        let mut f =
            std::fs::File::create(&tmp).map_err(|e| io("cannot create a temporary file for", e))?;
        f.write_all(bytes).map_err(|e| io("cannot write", e))?;
        f.sync_all().map_err(|e| io("cannot fsync", e))?;
        drop(f);
        std::fs::rename(&tmp, path).map_err(|e| io("cannot rename the temporary file to", e))
    })();
    if res.is_err() {
        let _ = std::fs::remove_file(&tmp);
        return res;
    }
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

pub fn save(
    path: &Path,
    tensors: &BTreeMap<String, Tensor>,
    metadata: &BTreeMap<String, String>,
) -> Result<()> {
    write_atomic(path, &serialize(tensors, metadata)?)
}

pub fn load(path: &Path) -> Result<SafeTensors> {
    let bytes =
        std::fs::read(path).map_err(|e| bad(format!("cannot read {}: {e}", path.display())))?;
    deserialize(&bytes).map_err(|e| match e {
        Error::Other { why, .. } => bad(format!("{}: {why}", path.display())),
        e => e,
    })
}
