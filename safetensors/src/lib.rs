//! The safetensors format at the byte level, the one reader and writer of the project:
//! model checkpoints (`humain-nn`, as tensors) and dataset episodes (`humain-schema`,
//! `humain-data`) both go through it.
//!
//!   [u64 little-endian: header length n][n bytes: JSON header][raw little-endian data]
//!
//! The header maps each tensor name to {"dtype", "shape", "data_offsets": [begin, end]}
//! (offsets relative to the start of the data) and may hold "__metadata__", a string map.
//! We write the header padded with spaces to a multiple of 8 bytes, tensors in name order,
//! so the same tensors give the same bytes.
//!
//! The reader trusts nothing: the header length is bounded by the file and by
//! [`MAX_HEADER`], every offset and shape product is checked (with overflow checks)
//! against the data, the tensors must tile the data exactly (no overlap, no gap, no
//! trailing bytes), and each problem is a clear error naming the tensor. It never panics
//! or reads out of bounds (proptest-fuzzed here and in nn/tests/safetensors_fuzz.rs).

pub mod json;

use json::Json;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

/// Upper bound of a header we accept (the reference implementation's limit).
pub const MAX_HEADER: u64 = 100_000_000;

/// The element types of the format that this project reads or writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Dtype {
    F64,
    F32,
    F16,
    BF16,
    I64,
    I32,
    U8,
}

impl Dtype {
    pub fn name(self) -> &'static str {
        match self {
            Dtype::F64 => "F64",
            Dtype::F32 => "F32",
            Dtype::F16 => "F16",
            Dtype::BF16 => "BF16",
            Dtype::I64 => "I64",
            Dtype::I32 => "I32",
            Dtype::U8 => "U8",
        }
    }
    pub fn from_name(s: &str) -> Option<Dtype> {
        [
            Dtype::F64,
            Dtype::F32,
            Dtype::F16,
            Dtype::BF16,
            Dtype::I64,
            Dtype::I32,
            Dtype::U8,
        ]
        .into_iter()
        .find(|d| d.name() == s)
    }
    pub fn size(self) -> usize {
        match self {
            Dtype::F64 | Dtype::I64 => 8,
            Dtype::F32 | Dtype::I32 => 4,
            Dtype::F16 | Dtype::BF16 => 2,
            Dtype::U8 => 1,
        }
    }
}

/// One tensor of a parsed file: its type, its shape and its bytes (little-endian, in the
/// file's buffer).
#[derive(Clone, Debug, PartialEq)]
pub struct View<'a> {
    pub dtype: Dtype,
    pub shape: Vec<usize>,
    pub data: &'a [u8],
}

/// A parsed file: tensors by name (sorted) and the metadata string map.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct File<'a> {
    pub tensors: BTreeMap<String, View<'a>>,
    pub metadata: BTreeMap<String, String>,
}

/// One tensor to write.
pub struct Entry<'a> {
    pub name: &'a str,
    pub dtype: Dtype,
    pub shape: &'a [usize],
    pub data: &'a [u8],
}

/// The file's bytes for these tensors (written in name order) and metadata.
pub fn serialize(
    entries: &[Entry],
    metadata: &BTreeMap<String, String>,
) -> Result<Vec<u8>, String> {
    let mut order: Vec<&Entry> = entries.iter().collect();
    order.sort_by(|a, b| a.name.cmp(b.name));
    let mut header = Vec::new();
    if !metadata.is_empty() {
        header.push(format!("\"__metadata__\":{}", json::string_map(metadata)));
    }
    let mut off = 0usize;
    for (i, e) in order.iter().enumerate() {
        if e.name == "__metadata__" {
            return Err("a tensor cannot be named __metadata__".into());
        }
        if i > 0 && order[i - 1].name == e.name {
            return Err(format!("two tensors are named {}", e.name));
        }
        let want = e
            .shape
            .iter()
            .try_fold(e.dtype.size(), |a, &d| a.checked_mul(d))
            .ok_or_else(|| format!("{}: byte size overflows", e.name))?;
        if want != e.data.len() {
            return Err(format!(
                "{}: shape {:?} of {} needs {want} bytes, got {}",
                e.name,
                e.shape,
                e.dtype.name(),
                e.data.len()
            ));
        }
        let shape: Vec<String> = e.shape.iter().map(|d| d.to_string()).collect();
        header.push(format!(
            "{}:{{\"dtype\":\"{}\",\"shape\":[{}],\"data_offsets\":[{off},{}]}}",
            json::quote(e.name),
            e.dtype.name(),
            shape.join(","),
            off + want
        ));
        off += want;
    }
    let mut h = format!("{{{}}}", header.join(",")).into_bytes();
    while h.len() % 8 != 0 {
        h.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + h.len() + off);
    out.extend_from_slice(&(h.len() as u64).to_le_bytes());
    out.extend_from_slice(&h);
    for e in order {
        out.extend_from_slice(e.data);
    }
    Ok(out)
}

/// Where one tensor's bytes are, as its header entry says (checked against the data).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TensorInfo {
    pub dtype: Dtype,
    pub shape: Vec<usize>,
    /// Offsets of its bytes from the start of the data: [begin, end).
    pub begin: u64,
    pub end: u64,
}

impl TensorInfo {
    /// Its size in bytes.
    pub fn len(&self) -> u64 {
        self.end - self.begin
    }
    pub fn is_empty(&self) -> bool {
        self.begin == self.end
    }
}

/// A parsed header: every tensor's place and the metadata string map.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Header {
    pub tensors: BTreeMap<String, TensorInfo>,
    pub metadata: BTreeMap<String, String>,
}

/// The header length that the first 8 bytes give, checked against [`MAX_HEADER`] and
/// against the `rest` bytes that follow them.
fn header_len(len_bytes: [u8; 8], rest: u64) -> Result<u64, String> {
    let n = u64::from_le_bytes(len_bytes);
    if n > MAX_HEADER {
        return Err(format!(
            "header length {n} exceeds the {MAX_HEADER}-byte limit"
        ));
    }
    if n > rest {
        return Err(format!(
            "truncated: the header claims {n} bytes, the file has {rest} after the length"
        ));
    }
    Ok(n)
}

/// Parses a header (the JSON after the length) for `data_len` bytes of data: every
/// entry's dtype, shape and offsets checked, and the tensors tiling the data exactly.
pub fn parse_header(header: &[u8], data_len: u64) -> Result<Header, String> {
    let root = json::parse(header).map_err(|e| format!("header is not valid JSON: {e}"))?;
    let Json::Object(entries) = root else {
        return Err("header is not a JSON object".into());
    };
    let mut out = Header::default();
    let mut spans: Vec<(u64, u64, &str)> = Vec::new();
    let mut problems = Vec::new();
    for (name, v) in &entries {
        if name == "__metadata__" {
            let Json::Object(kv) = v else {
                return Err("__metadata__ is not an object".into());
            };
            for (k, s) in kv {
                let Some(s) = s.as_str() else {
                    return Err(format!("__metadata__.{k} is not a string"));
                };
                out.metadata.insert(k.clone(), s.to_string());
            }
            continue;
        }
        match read_info(name, v, data_len) {
            Ok(info) => {
                spans.push((info.begin, info.end, name));
                out.tensors.insert(name.clone(), info);
            }
            Err(e) => problems.push(e),
        }
    }
    if !problems.is_empty() {
        return Err(problems.join("; "));
    }
    // The tensors must tile the data: sorted by start, each starts where the last ended.
    spans.sort();
    let mut end = 0u64;
    for (b, e, name) in &spans {
        if *b != end {
            return Err(format!(
                "{name}: data starts at {b}, expected {end} ({})",
                if *b < end {
                    "overlaps the previous tensor"
                } else {
                    "leaves a gap"
                }
            ));
        }
        end = *e;
    }
    if end != data_len {
        return Err(format!(
            "{} bytes of data after the last tensor (expected {end})",
            data_len - end.min(data_len)
        ));
    }
    Ok(out)
}

/// Parses a whole file's bytes; the views borrow them.
pub fn parse(bytes: &[u8]) -> Result<File<'_>, String> {
    let Some(len_bytes) = bytes.get(..8) else {
        return Err(format!(
            "file too short for the 8-byte header length ({} bytes)",
            bytes.len()
        ));
    };
    let n = header_len(
        len_bytes.try_into().expect("8 bytes"),
        (bytes.len() - 8) as u64,
    )? as usize;
    let header = &bytes[8..8 + n];
    let data = &bytes[8 + n..];
    let h = parse_header(header, data.len() as u64)?;
    Ok(File {
        tensors: h
            .tensors
            .into_iter()
            .map(|(name, t)| {
                let view = View {
                    dtype: t.dtype,
                    // Within the data: `parse_header` checked every end against its length.
                    data: &data[t.begin as usize..t.end as usize],
                    shape: t.shape,
                };
                (name, view)
            })
            .collect(),
        metadata: h.metadata,
    })
}

/// One header entry, checked against `data_len` bytes of data.
fn read_info(name: &str, v: &Json, data_len: u64) -> Result<TensorInfo, String> {
    let e = |why: &str| format!("{name}: {why}");
    let dtype = v
        .get("dtype")
        .and_then(|d| d.as_str())
        .ok_or_else(|| e("no dtype string"))?;
    let dt = Dtype::from_name(dtype).ok_or_else(|| e(&format!("unsupported dtype {dtype}")))?;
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
        .checked_mul(dt.size() as u64)
        .ok_or_else(|| e("byte size overflows"))?;
    if end - b != want {
        return Err(e(&format!(
            "shape {shape:?} of {dtype} needs {want} bytes, data_offsets [{b}, {end}] hold {}",
            end - b
        )));
    }
    if end > data_len {
        return Err(e(&format!(
            "data_offsets end {end} is past the data ({data_len} bytes): truncated file?"
        )));
    }
    Ok(TensorInfo {
        dtype: dt,
        shape,
        begin: b,
        end,
    })
}

/// Removes what killed writers of `fname` left in `dir`: `.{fname}.tmp.{pid}` files whose
/// process no longer runs (on Linux, where `/proc` says; elsewhere none are touched).
fn sweep_stale_temporaries(dir: &Path, fname: &str) {
    let proc_fs = Path::new("/proc/self");
    if !proc_fs.exists() {
        return;
    }
    let prefix = format!(".{fname}.tmp.");
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name();
        let Some(pid) = name.to_str().and_then(|n| n.strip_prefix(&prefix)) else {
            continue;
        };
        let alive = pid
            .parse::<u32>()
            .map(|p| Path::new("/proc").join(p.to_string()).exists());
        if alive == Ok(false) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// Writes `bytes` to `path` atomically: a temporary file in the same directory, fsync,
/// rename over the target, then fsync of the directory (best effort). A crash leaves
/// either the old file or the new one, never a torn one; the temporary a killed writer
/// left is removed by the next write of the same file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), String> {
    let io = |what: &str, e: std::io::Error| format!("{what} {}: {e}", path.display());
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let fname = path
        .file_name()
        .ok_or_else(|| format!("{} is not a file path", path.display()))?;
    sweep_stale_temporaries(dir, &fname.to_string_lossy());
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

/// The largest safetensors file read (a checkpoint, an episode): 64 GiB, far above any this
/// project writes, so a device or an endless file is never read to exhaustion.
pub const MAX_FILE_BYTES: u64 = 64 << 30;

/// Checks, from its metadata and so before it is opened (a pipe would block the open), that
/// a file is a regular file of at most `max_bytes`.
fn check_regular(md: &std::fs::Metadata, max_bytes: u64) -> std::io::Result<()> {
    use std::io::{Error, ErrorKind};
    if !md.is_file() {
        return Err(Error::new(
            ErrorKind::InvalidInput,
            "not a regular file (a device, a pipe or a directory)",
        ));
    }
    if md.len() > max_bytes {
        return Err(Error::new(
            ErrorKind::InvalidData,
            format!(
                "{} bytes, more than the {max_bytes} this kind of file may have",
                md.len()
            ),
        ));
    }
    Ok(())
}

/// An empty buffer with room for `n` bytes, or an error if that much memory cannot be had
/// (never an abort).
fn with_room(n: u64) -> std::io::Result<Vec<u8>> {
    let fail = || {
        std::io::Error::new(
            std::io::ErrorKind::OutOfMemory,
            format!("cannot allocate the {n} bytes needed to read it"),
        )
    };
    let n = usize::try_from(n).map_err(|_| fail())?;
    let mut v = Vec::new();
    v.try_reserve_exact(n).map_err(|_| fail())?;
    Ok(v)
}

/// `n` zero bytes (see [`with_room`]).
fn zeroed(n: u64) -> std::io::Result<Vec<u8>> {
    let mut v = with_room(n)?;
    v.resize(n as usize, 0);
    Ok(v)
}

/// Reads a whole file that must be a regular file (not a device such as /dev/zero, a pipe
/// or a directory: checked before it is opened) of at most `max_bytes`; at most
/// `max_bytes` are read even if it grows meanwhile, and memory that cannot be had is an
/// error, not an abort. The error says which rule failed, for the caller to prefix with
/// the path.
pub fn read_regular_file(path: &Path, max_bytes: u64) -> std::io::Result<Vec<u8>> {
    use std::io::{Error, ErrorKind, Read};
    check_regular(&std::fs::metadata(path)?, max_bytes)?;
    let mut f = std::fs::File::open(path)?;
    // What was opened, in case the path was replaced since.
    let md = f.metadata()?;
    check_regular(&md, max_bytes)?;
    let mut out = with_room(md.len())?;
    (&mut f).take(max_bytes + 1).read_to_end(&mut out)?;
    if out.len() as u64 > max_bytes {
        return Err(Error::new(
            ErrorKind::InvalidData,
            format!("grew past the {max_bytes} bytes this kind of file may have while read"),
        ));
    }
    Ok(out)
}

/// Why a safetensors file could not be read: the file system (missing, not a regular file,
/// too large, unreadable) or the format (the header, a tensor, memory for a tensor).
#[derive(Debug)]
pub enum ReadError {
    Io(std::io::Error),
    Format(String),
}

impl std::fmt::Display for ReadError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ReadError::Io(e) => write!(f, "{e}"),
            ReadError::Format(s) => write!(f, "{s}"),
        }
    }
}

impl std::error::Error for ReadError {}

impl From<std::io::Error> for ReadError {
    fn from(e: std::io::Error) -> Self {
        ReadError::Io(e)
    }
}

/// A safetensors file opened for reading tensor by tensor. [`Reader::open`] checks that it
/// is a regular file within its kind's limit (before opening it), then reads and checks
/// its header against the file's length (bounds, overflow, tiling) before any tensor data
/// is read; [`Reader::read`] then reads one tensor's bytes, so nothing is held but what
/// the caller asks for, and memory that cannot be had is an error, never an abort.
#[derive(Debug)]
pub struct Reader {
    file: std::fs::File,
    data_start: u64,
    header: Header,
}

impl Reader {
    pub fn open(path: &Path, max_bytes: u64) -> Result<Reader, ReadError> {
        use std::io::Read;
        check_regular(&std::fs::metadata(path)?, max_bytes)?;
        let mut file = std::fs::File::open(path)?;
        let md = file.metadata()?;
        check_regular(&md, max_bytes)?;
        let len = md.len();
        if len < 8 {
            return Err(ReadError::Format(format!(
                "file too short for the 8-byte header length ({len} bytes)"
            )));
        }
        let mut len_bytes = [0u8; 8];
        file.read_exact(&mut len_bytes)?;
        let n = header_len(len_bytes, len - 8).map_err(ReadError::Format)?;
        // At most MAX_HEADER, and within the file.
        let mut header = zeroed(n)?;
        file.read_exact(&mut header)
            .map_err(|e| ReadError::Format(format!("truncated: the header of {n} bytes: {e}")))?;
        let data_start = 8 + n;
        let header = parse_header(&header, len - data_start).map_err(ReadError::Format)?;
        Ok(Reader {
            file,
            data_start,
            header,
        })
    }

    /// Every tensor's place, and the metadata.
    pub fn header(&self) -> &Header {
        &self.header
    }

    /// Where the data begins in the file: tensor bytes [begin, end) are at this plus them
    /// (for a reader that reads parts of a tensor itself, later).
    pub fn data_start(&self) -> u64 {
        self.data_start
    }

    /// The bytes of tensor `name` (little-endian, as stored).
    pub fn read(&self, name: &str) -> Result<Vec<u8>, ReadError> {
        let info = self
            .header
            .tensors
            .get(name)
            .ok_or_else(|| ReadError::Format(format!("no tensor \"{name}\"")))?;
        self.read_info(name, info)
    }

    fn read_info(&self, name: &str, info: &TensorInfo) -> Result<Vec<u8>, ReadError> {
        use std::io::{Read, Seek, SeekFrom};
        let mut buf = zeroed(info.len()).map_err(|e| ReadError::Format(format!("{name}: {e}")))?;
        let mut f = &self.file;
        f.seek(SeekFrom::Start(self.data_start + info.begin))?;
        f.read_exact(&mut buf).map_err(|e| {
            ReadError::Format(format!("{name}: {e} (the file shrank while it was read?)"))
        })?;
        Ok(buf)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn a_write_removes_the_temporaries_killed_writers_left() {
        let dir = std::env::temp_dir().join(format!("st-sweep-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("m.safetensors");
        // No process has a pid this large (Linux caps them at 2^22); the parent runs.
        let dead = dir.join(".m.safetensors.tmp.999999999");
        let alive = dir.join(format!(
            ".m.safetensors.tmp.{}",
            std::os::unix::process::parent_id()
        ));
        let other = dir.join(".n.safetensors.tmp.999999999");
        for p in [&dead, &alive, &other] {
            std::fs::write(p, b"torn").unwrap();
        }
        write_atomic(&path, b"whole").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"whole");
        if Path::new("/proc/self").exists() {
            assert!(!dead.exists(), "a dead writer's temporary is left");
        } else {
            eprintln!("no /proc here: stale temporaries are not swept, not tested");
        }
        assert!(alive.exists(), "a running writer's temporary was removed");
        assert!(other.exists(), "another file's temporary was removed");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn only_regular_files_within_their_limit_are_read() {
        let dir = std::env::temp_dir().join(format!("st-read-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("f.bin");
        std::fs::write(&p, [1u8, 2, 3]).unwrap();
        assert_eq!(read_regular_file(&p, 3).unwrap(), vec![1, 2, 3]);
        let e = read_regular_file(&p, 2).unwrap_err().to_string();
        assert!(e.contains("3 bytes, more than the 2"), "{e}");
        let e = read_regular_file(&dir, 10).unwrap_err().to_string();
        assert!(e.contains("not a regular file"), "{e}");
        if Path::new("/dev/zero").exists() {
            let e = read_regular_file(Path::new("/dev/zero"), 10)
                .unwrap_err()
                .to_string();
            assert!(e.contains("not a regular file"), "{e}");
        }
        assert!(read_regular_file(&dir.join("missing"), 10).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn sample() -> Vec<u8> {
        let a: Vec<u8> = (0..24).collect();
        let b = [7u8, 8, 9];
        let c: Vec<u8> = (0..2i32).flat_map(|v| v.to_le_bytes()).collect();
        let mut m = BTreeMap::new();
        m.insert("format".to_string(), "test".to_string());
        serialize(
            &[
                Entry {
                    name: "b",
                    dtype: Dtype::U8,
                    shape: &[3],
                    data: &b,
                },
                Entry {
                    name: "a",
                    dtype: Dtype::F32,
                    shape: &[2, 3],
                    data: &a,
                },
                Entry {
                    name: "c",
                    dtype: Dtype::I32,
                    shape: &[2],
                    data: &c,
                },
            ],
            &m,
        )
        .unwrap()
    }

    #[test]
    fn the_reader_reads_what_parse_does_tensor_by_tensor() {
        let dir = std::env::temp_dir().join(format!("st-reader-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("s.safetensors");
        let bytes = sample();
        std::fs::write(&p, &bytes).unwrap();
        let whole = parse(&bytes).unwrap();
        let r = Reader::open(&p, MAX_FILE_BYTES).unwrap();
        assert_eq!(r.header().metadata, whole.metadata);
        for (name, v) in &whole.tensors {
            let info = &r.header().tensors[name];
            assert_eq!((info.dtype, &info.shape), (v.dtype, &v.shape));
            assert_eq!(r.read(name).unwrap(), v.data);
        }
        assert!(r
            .read("missing")
            .unwrap_err()
            .to_string()
            .contains("no tensor"));
        // Within its kind's limit, checked before it is opened.
        let e = Reader::open(&p, 10).unwrap_err().to_string();
        assert!(e.contains("more than the 10"), "{e}");
        let e = Reader::open(&dir, MAX_FILE_BYTES).unwrap_err().to_string();
        assert!(e.contains("not a regular file"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_huge_sparse_file_is_refused_or_listed_without_reading_its_data() {
        let dir = std::env::temp_dir().join(format!("st-sparse-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // 5 GiB of zeros: a header length of 0, refused at once (the data never read).
        let zeros = dir.join("zeros.safetensors");
        std::fs::File::create(&zeros)
            .unwrap()
            .set_len(5 << 30)
            .unwrap();
        let t = std::time::Instant::now();
        let e = Reader::open(&zeros, MAX_FILE_BYTES)
            .unwrap_err()
            .to_string();
        assert!(e.contains("header is not valid JSON"), "{e}");
        // A valid header naming a 5 GiB tensor beside a small one: opened from the header
        // alone; the small tensor reads without the huge one.
        let mut head = sample();
        let n = u64::from_le_bytes(head[..8].try_into().unwrap()) as usize;
        let data = head.split_off(8 + n);
        let text = String::from_utf8(head[8..].to_vec()).unwrap();
        let (off, huge) = (data.len() as u64, 5u64 << 30);
        let text = format!(
            "{},\"huge\":{{\"dtype\":\"U8\",\"shape\":[{huge}],\"data_offsets\":[{off},{}]}}}}",
            text.trim_end().strip_suffix('}').unwrap(),
            off + huge
        );
        let mut bytes = (text.len() as u64).to_le_bytes().to_vec();
        bytes.extend_from_slice(text.as_bytes());
        bytes.extend_from_slice(&data);
        let big = dir.join("big.safetensors");
        std::fs::write(&big, &bytes).unwrap();
        std::fs::OpenOptions::new()
            .write(true)
            .open(&big)
            .unwrap()
            .set_len(bytes.len() as u64 + huge)
            .unwrap();
        let r = Reader::open(&big, MAX_FILE_BYTES).unwrap();
        assert_eq!(r.header().tensors["huge"].len(), huge);
        assert_eq!(r.read("b").unwrap(), [7, 8, 9]);
        assert!(t.elapsed().as_secs() < 5, "{:?}", t.elapsed());
        // Past its kind's limit: refused by its size.
        let e = Reader::open(&big, 1 << 30).unwrap_err().to_string();
        assert!(e.contains("more than the 1073741824"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_fifo_is_refused_without_blocking() {
        let dir = std::env::temp_dir().join(format!("st-fifo-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("pipe.safetensors");
        let made = std::process::Command::new("mkfifo")
            .arg(&p)
            .status()
            .is_ok_and(|s| s.success());
        if !made {
            eprintln!("no mkfifo here: not tested");
            return;
        }
        // Opening a FIFO for reading blocks until a writer comes: the check comes first.
        let e = Reader::open(&p, MAX_FILE_BYTES).unwrap_err().to_string();
        assert!(e.contains("not a regular file"), "{e}");
        let e = read_regular_file(&p, MAX_FILE_BYTES)
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a regular file"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn what_is_written_reads_back_in_name_order_with_its_metadata() {
        let bytes = sample();
        let f = parse(&bytes).unwrap();
        assert_eq!(f.tensors.keys().collect::<Vec<_>>(), ["a", "b", "c"]);
        assert_eq!(f.tensors["a"].dtype, Dtype::F32);
        assert_eq!(f.tensors["a"].shape, [2, 3]);
        assert_eq!(f.tensors["a"].data, (0..24).collect::<Vec<u8>>().as_slice());
        assert_eq!(f.tensors["b"].data, [7, 8, 9]);
        assert_eq!(f.metadata["format"], "test");
        // The header is padded to 8 bytes; the same input gives the same bytes.
        let n = u64::from_le_bytes(bytes[..8].try_into().unwrap());
        assert_eq!(n % 8, 0);
        assert_eq!(bytes, sample());
    }

    #[test]
    fn inconsistent_input_is_refused_with_the_tensor_named() {
        let e = serialize(
            &[Entry {
                name: "x",
                dtype: Dtype::F32,
                shape: &[2],
                data: &[0; 7],
            }],
            &BTreeMap::new(),
        )
        .unwrap_err();
        assert!(
            e.contains("x: shape [2] of F32 needs 8 bytes, got 7"),
            "{e}"
        );
        let twice = [
            Entry {
                name: "x",
                dtype: Dtype::U8,
                shape: &[1],
                data: &[0],
            },
            Entry {
                name: "x",
                dtype: Dtype::U8,
                shape: &[1],
                data: &[1],
            },
        ];
        assert!(serialize(&twice, &BTreeMap::new())
            .unwrap_err()
            .contains("two tensors"));
        let bytes = sample();
        assert!(parse(&bytes[..bytes.len() - 1])
            .unwrap_err()
            .contains("past the data"));
        let mut extra = bytes.clone();
        extra.push(0);
        assert!(parse(&extra).unwrap_err().contains("after the last tensor"));
        assert!(parse(&[1, 2, 3]).unwrap_err().contains("too short"));
        let mut huge = bytes;
        huge[..8].copy_from_slice(&(MAX_HEADER + 1).to_le_bytes());
        assert!(parse(&huge).unwrap_err().contains("exceeds"));
    }

    proptest! {
        #[test]
        fn corrupted_files_never_panic(edits in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..8)) {
            let mut b = sample();
            for (at, v) in edits {
                let n = b.len();
                b[at % n] = v;
            }
            if let Ok(f) = parse(&b) {
                for v in f.tensors.values() {
                    let numel: usize = v.shape.iter().product();
                    prop_assert_eq!(v.data.len(), numel * v.dtype.size());
                }
            }
        }
    }
}
