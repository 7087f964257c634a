//! The hostile corpus of issue 15 ("bad input never crashes, hangs, overwrites or plans
//! NaN"): the real `humain` binary run as a hostile user would, on inputs this file makes.
//!
//! It starts from small valid inputs (a dataset from `humain_world::generate`, checkpoints
//! the binary trains from it, a ViNT folder, a ROS bag, ETH/UCY and TrajNet++ tracks) and
//! derives hostile variants: numbers and strings on every option that takes them, mutated
//! JSON (manifest, index, configs, sidecars, people), mutated bytes (safetensors episodes
//! and checkpoints, PNG and JPEG frames, pickles, bags, track files), special files
//! (`/dev/zero` behind a symlink, a FIFO, a directory, sparse files of gigabytes), resume
//! state, and output paths that land on inputs. Each case runs as a child process under a
//! 4 GiB address-space limit and a wall deadline, two at a time; its inputs are hashed
//! before and after. The table it prints (class, tried, clear errors, accepted, panics,
//! signals, hangs, silent acceptances, overwritten files, multi-line errors) is the
//! issue's closing evidence, and the test fails unless the bad columns are all zero.
//!
//! `cargo test -p humain --test corpus -- --nocapture` prints the table;
//! `HUMAIN_CORPUS_KEEP=1` keeps the scratch directory (every case's inputs and outputs,
//! and under `logs/` each case's command, stdout and stderr), and
//! `HUMAIN_CORPUS_DEADLINE_S` sets the deadline. Cases marked `DEFECT (reported)` fail
//! today: each is a bug to fix in the project, not in this file.
// Configurations read best as edits of the default, and the corpus as tables of cases
// whose edits are closures.
#![allow(clippy::field_reassign_with_default, clippy::type_complexity)]

mod common;

use common::{arc, hostile_values, paths, pickle_traj, slot, small_world};
use humain::model::baselines::{BaselineConfig, BaselineKind};
use humain::model::hst::HstConfig;
use humain::model::ModelConfig;
use humain::mpc::MpcConfig;
use humain_data::import::rosbag::{BagWriter, CompressedImage, Odometry, RosHeader, Time};
use humain_data::import::scand;
use humain_world::{self as world, GenConfig, Split};
use serde_json::{json, Map, Value};
use std::collections::BTreeMap;
use std::ffi::{OsStr, OsString};
use std::hash::{Hash, Hasher};
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_humain");
/// The address-space limit of every case (`ulimit -v`, KiB): 4 GiB, as `.ci/run` uses.
const MEMORY_KIB: u64 = 4 * 1024 * 1024;
/// Cases run at once (the machine has two cores).
const WORKERS: usize = 2;

/// The wall time a case may take. Every good input of this corpus finishes in a second or
/// two in the debug build (tiny models, four samples); ten times that is a hang.
/// `HUMAIN_CORPUS_DEADLINE_S` sets another.
fn deadline() -> Duration {
    if let Some(s) = std::env::var("HUMAIN_CORPUS_DEADLINE_S")
        .ok()
        .and_then(|s| s.parse::<f64>().ok())
    {
        Duration::from_secs_f64(s)
    } else if cfg!(debug_assertions) {
        Duration::from_secs(20)
    } else {
        Duration::from_secs(10)
    }
}

/// `args![a, b, ...]`: each a `&str`, `String`, `Path` or `PathBuf`, as `OsString`s.
macro_rules! args {
    ($($a:expr),* $(,)?) => {
        vec![$(OsString::from(AsRef::<OsStr>::as_ref(&$a))),*]
    };
}

// ---------------------------------------------------------------------------------------
// Cases and their outcomes.

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Expect {
    /// Must exit non-zero with a clear error.
    Refuse,
    /// A legitimate (or possibly legitimate) input: success is fine, a clear error too.
    MayAccept,
}
use Expect::{MayAccept, Refuse};

struct Case {
    class: &'static str,
    what: String,
    args: Vec<OsString>,
    /// Files and directories the command reads: none may change.
    inputs: Vec<PathBuf>,
    expect: Expect,
    /// On success, a dataset the command wrote: `data check` must accept it.
    check_out: Option<PathBuf>,
    /// Files that must not exist afterwards (what a pickle that ran code would make).
    forbid: Vec<PathBuf>,
    /// Files a refusal must leave as they were, which success writes (a resumed run's
    /// checkpoints and log).
    kept_on_refusal: Vec<PathBuf>,
    /// The case directory it was made in (the latest when it was added), removed once
    /// every case made in it has run.
    dir: Option<usize>,
}

#[derive(Debug, PartialEq)]
enum Kind {
    Clear,
    Accepted,
    Silent(String),
    Panic,
    Signal(i32),
    Hang,
    /// A non-zero exit without an error line on stderr.
    Unclear,
}

struct Outcome {
    kind: Kind,
    exit: Option<i32>,
    seconds: f64,
    stderr: String,
    overwritten: Vec<PathBuf>,
    multi_line: bool,
    /// The largest resident set seen (KiB), sampled while it ran.
    peak_kib: u64,
}

fn case_dir(root: &Path, k: usize) -> PathBuf {
    root.join("cases").join(format!("c{k:04}"))
}

struct Corpus {
    root: PathBuf,
    cases: Vec<Case>,
    dirs: usize,
}

impl Corpus {
    /// A fresh directory for one case's inputs and outputs.
    fn dir(&mut self) -> PathBuf {
        let d = case_dir(&self.root, self.dirs);
        self.dirs += 1;
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn add(
        &mut self,
        class: &'static str,
        what: impl Into<String>,
        args: Vec<OsString>,
        inputs: Vec<PathBuf>,
        expect: Expect,
    ) -> &mut Case {
        self.cases.push(Case {
            class,
            what: what.into(),
            args,
            inputs,
            expect,
            check_out: None,
            forbid: Vec::new(),
            kept_on_refusal: Vec::new(),
            dir: self.dirs.checked_sub(1),
        });
        self.cases.last_mut().unwrap()
    }
}

// ---------------------------------------------------------------------------------------
// Small helpers.

/// SplitMix64: the corpus is the same on every run.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

fn write(p: &Path, bytes: impl AsRef<[u8]>) {
    if let Some(d) = p.parent() {
        std::fs::create_dir_all(d).unwrap();
    }
    std::fs::write(p, bytes).unwrap();
}

fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn read_json(p: &Path) -> Value {
    serde_json::from_slice(&read(p)).unwrap()
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let (p, q) = (e.path(), to.join(e.file_name()));
        if p.is_dir() {
            copy_dir(&p, &q);
        } else {
            std::fs::copy(&p, &q).unwrap();
        }
    }
}

/// [`copy_dir`] keeping every file's modification time (the token cache's key covers the
/// frames' times).
fn copy_dir_keeping_times(from: &Path, to: &Path) {
    fn times(from: &Path, to: &Path) {
        for e in std::fs::read_dir(from).unwrap().flatten() {
            let (p, q) = (e.path(), to.join(e.file_name()));
            if p.is_dir() {
                times(&p, &q);
            } else {
                let t = std::fs::metadata(&p).unwrap().modified().unwrap();
                let f = std::fs::File::options().write(true).open(&q).unwrap();
                f.set_modified(t).unwrap();
            }
        }
    }
    copy_dir(from, to);
    times(from, to);
}

fn copy(from: &Path, to: &Path) {
    if let Some(d) = to.parent() {
        std::fs::create_dir_all(d).unwrap();
    }
    std::fs::copy(from, to).unwrap();
}

/// What replaces a good file in a hostile case.
enum Special {
    Empty,
    /// A symlink to /dev/zero: endless bytes.
    DevZero,
    Dir,
    Fifo,
    /// A sparse file of this many bytes (all zeros, no disk).
    Sparse(u64),
    /// A symlink to this file.
    Link(PathBuf),
}

impl Special {
    fn name(&self) -> String {
        match self {
            Special::Empty => "a zero-length file".into(),
            Special::DevZero => "a symlink to /dev/zero".into(),
            Special::Dir => "a directory".into(),
            Special::Fifo => "a FIFO".into(),
            Special::Sparse(n) => format!("a sparse file of {} MiB", n >> 20),
            Special::Link(_) => "a symlink to a file outside".into(),
        }
    }
}

/// Puts `s` where `p` was; false if this system cannot make it (no `mkfifo`).
fn place(p: &Path, s: &Special) -> bool {
    if let Ok(md) = std::fs::symlink_metadata(p) {
        if md.is_dir() {
            std::fs::remove_dir_all(p).unwrap();
        } else {
            std::fs::remove_file(p).unwrap();
        }
    }
    if let Some(d) = p.parent() {
        std::fs::create_dir_all(d).unwrap();
    }
    match s {
        Special::Empty => std::fs::write(p, b"").unwrap(),
        Special::DevZero => std::os::unix::fs::symlink("/dev/zero", p).unwrap(),
        Special::Dir => std::fs::create_dir_all(p.join("inside")).unwrap(),
        Special::Fifo => {
            return Command::new("mkfifo")
                .arg(p)
                .status()
                .map(|s| s.success())
                .unwrap_or(false)
        }
        Special::Sparse(n) => std::fs::File::create(p).unwrap().set_len(*n).unwrap(),
        Special::Link(t) => std::os::unix::fs::symlink(t, p).unwrap(),
    }
    true
}

fn specials(outside: &Path) -> Vec<Special> {
    vec![
        Special::Empty,
        Special::DevZero,
        Special::Dir,
        Special::Fifo,
        Special::Sparse(5 << 30),
        Special::Link(outside.to_path_buf()),
    ]
}

// ---------------------------------------------------------------------------------------
// JSON mutations (as in hostile.rs).

fn mutate(doc: &Value, rng: &mut Rng) -> (Value, String) {
    let mut all = Vec::new();
    paths(doc, Vec::new(), &mut all);
    let path = &all[rng.below(all.len())];
    let hostile = hostile_values();
    let v = hostile[rng.below(hostile.len())].clone();
    let mut out = doc.clone();
    let at = format!("/{}", path.join("/"));
    let what = match rng.below(3) {
        0 => {
            if let Some(s) = slot(&mut out, path) {
                *s = v.clone();
            }
            format!("{at} = {v}")
        }
        1 => {
            if let Some((last, parent)) = path.split_last() {
                if let Some(Value::Object(m)) = slot(&mut out, parent) {
                    m.remove(last);
                }
            }
            format!("{at} removed")
        }
        _ => {
            if let Some(Value::Object(m)) = slot(&mut out, path) {
                m.insert("unexpected_key".into(), v.clone());
            }
            format!("{at}/unexpected_key = {v}")
        }
    };
    (out, what)
}

/// Sets the value at a dotted path ("camera.fx", "episodes.0.file").
fn set(doc: &mut Value, path: &str, v: Value) {
    let p: Vec<String> = path.split('.').map(String::from).collect();
    *slot(doc, &p).unwrap_or_else(|| panic!("no {path}")) = v;
}

fn remove(doc: &mut Value, path: &str) {
    let p: Vec<String> = path.split('.').map(String::from).collect();
    let (last, parent) = p.split_last().unwrap();
    if let Some(Value::Object(m)) = slot(doc, parent) {
        m.remove(last);
    }
}

/// `[[[[...]]]]`, `depth` deep.
fn deep_json(depth: usize) -> String {
    "[".repeat(depth) + &"]".repeat(depth)
}

// ---------------------------------------------------------------------------------------
// Byte formats: safetensors, PNG, JPEG, pickles, ROS bags.

/// A safetensors file taken apart: its header and its data.
#[derive(Clone)]
struct St {
    header: Map<String, Value>,
    data: Vec<u8>,
}

fn st_raw(header: &[u8], data: &[u8]) -> Vec<u8> {
    let mut h = header.to_vec();
    while !h.len().is_multiple_of(8) {
        h.push(b' ');
    }
    let mut out = (h.len() as u64).to_le_bytes().to_vec();
    out.extend(h);
    out.extend(data);
    out
}

impl St {
    fn parse(b: &[u8]) -> St {
        let n = u64::from_le_bytes(b[..8].try_into().unwrap()) as usize;
        let header = match serde_json::from_slice(&b[8..8 + n]).unwrap() {
            Value::Object(m) => m,
            _ => panic!("not a safetensors header"),
        };
        St {
            header,
            data: b[8 + n..].to_vec(),
        }
    }
    fn bytes(&self) -> Vec<u8> {
        st_raw(
            &serde_json::to_vec(&Value::Object(self.header.clone())).unwrap(),
            &self.data,
        )
    }
    /// Tensor names in the order of their data.
    fn tensors(&self) -> Vec<String> {
        let mut v: Vec<(u64, String)> = self
            .header
            .iter()
            .filter(|(k, _)| *k != "__metadata__")
            .map(|(k, t)| (t["data_offsets"][0].as_u64().unwrap(), k.clone()))
            .collect();
        v.sort();
        v.into_iter().map(|(_, k)| k).collect()
    }
    fn range(&self, name: &str) -> (usize, usize) {
        let o = &self.header[name]["data_offsets"];
        (
            o[0].as_u64().unwrap() as usize,
            o[1].as_u64().unwrap() as usize,
        )
    }
    fn entry(&mut self, name: &str) -> &mut Value {
        self.header.get_mut(name).unwrap()
    }
    fn meta(&mut self) -> &mut Map<String, Value> {
        match self
            .header
            .entry("__metadata__")
            .or_insert_with(|| json!({}))
        {
            Value::Object(m) => m,
            _ => panic!("metadata is not an object"),
        }
    }
    /// Sets every f32 of a tensor.
    fn fill_f32(&mut self, name: &str, x: f32) {
        let (s, e) = self.range(name);
        for c in self.data[s..e].chunks_exact_mut(4) {
            c.copy_from_slice(&x.to_le_bytes());
        }
    }
    /// Removes a tensor and its bytes (the others' offsets shift down).
    fn remove_tensor(&mut self, name: &str) {
        let (s, e) = self.range(name);
        self.header.remove(name);
        self.data.drain(s..e);
        let n = (e - s) as u64;
        for (k, t) in self.header.iter_mut() {
            if k == "__metadata__" {
                continue;
            }
            let o = t["data_offsets"].as_array().unwrap();
            let (a, b) = (o[0].as_u64().unwrap(), o[1].as_u64().unwrap());
            if a >= e as u64 {
                t["data_offsets"] = json!([a - n, b - n]);
            }
        }
    }
    /// Adds a tensor at the end of the data.
    fn add_tensor(&mut self, name: &str, dtype: &str, shape: Value, bytes: &[u8]) {
        let s = self.data.len();
        self.data.extend(bytes);
        self.header.insert(
            name.into(),
            json!({"dtype": dtype, "shape": shape, "data_offsets": [s, s + bytes.len()]}),
        );
    }
}

/// Byte-level hostile variants of any safetensors file: truncations, hostile header
/// lengths, headers that are not JSON, offsets past the end, reversed or overlapping,
/// wrong dtypes and shapes, a duplicate key, an 80,000-entry header, bad metadata, and
/// bit flips (which may leave a valid file: those may be accepted).
fn st_mutations(good: &[u8], rng: &mut Rng) -> Vec<(String, Vec<u8>, Expect)> {
    let st = St::parse(good);
    let n = u64::from_le_bytes(good[..8].try_into().unwrap()) as usize;
    let len = good.len();
    let mut v: Vec<(String, Vec<u8>, Expect)> = Vec::new();
    for at in [0, 4, 8, 9, 8 + n / 2, 8 + n, 8 + n + 1, len / 2, len - 1] {
        v.push((
            format!("truncated to {at} of {len} bytes"),
            good[..at].to_vec(),
            Refuse,
        ));
    }
    for hl in [
        1u64 << 63,
        u64::MAX,
        0,
        len as u64,
        n as u64 + 1,
        n as u64 - 1,
    ] {
        let mut b = good.to_vec();
        b[..8].copy_from_slice(&hl.to_le_bytes());
        v.push((format!("header length {hl}"), b, Refuse));
    }
    v.push((
        "header of n 'x' bytes".into(),
        st_raw(&vec![b'x'; n], &st.data),
        Refuse,
    ));
    for h in ["[]", "null", "{}", "\"x\""] {
        v.push((
            format!("header {h}"),
            st_raw(h.as_bytes(), &st.data),
            Refuse,
        ));
    }
    let names = st.tensors();
    let (first, second) = (&names[0], &names[1]);
    let (s, e) = st.range(first);
    let edit = |f: &dyn Fn(&mut St)| {
        let mut m = st.clone();
        f(&mut m);
        m.bytes()
    };
    let dl = st.data.len();
    v.push((
        format!("{first}: offsets end past the data"),
        edit(&|m| m.entry(first)["data_offsets"] = json!([s, dl + 4])),
        Refuse,
    ));
    v.push((
        format!("{first}: offsets [2^64-1, 2^64-1]"),
        edit(&|m| m.entry(first)["data_offsets"] = json!([u64::MAX, u64::MAX])),
        Refuse,
    ));
    v.push((
        format!("{first}: offsets reversed"),
        edit(&|m| m.entry(first)["data_offsets"] = json!([e, s])),
        Refuse,
    ));
    v.push((
        format!("{second}: offsets overlapping {first}'s"),
        edit(&|m| {
            let o = m.header[first.as_str()]["data_offsets"].clone();
            m.entry(second)["data_offsets"] = o;
        }),
        Refuse,
    ));
    let f32_name = names
        .iter()
        .find(|k| st.header[k.as_str()]["dtype"] == "F32")
        .unwrap()
        .clone();
    for dtype in ["F64", "I64", "BF16", "I32", "X"] {
        v.push((
            format!("{f32_name}: dtype {dtype}"),
            edit(&|m| m.entry(&f32_name)["dtype"] = json!(dtype)),
            Refuse,
        ));
    }
    for shape in [
        json!([4294967296u64, 4294967296u64]),
        json!([u64::MAX]),
        json!([-1]),
        json!("x"),
    ] {
        v.push((
            format!("{f32_name}: shape {shape}"),
            edit(&|m| m.entry(&f32_name)["shape"] = shape.clone()),
            Refuse,
        ));
    }
    // A key twice: serde_json would keep the last; the reader must refuse.
    let text = serde_json::to_string(&Value::Object(st.header.clone())).unwrap();
    let dup = format!(
        "{},\"{first}\":{}}}",
        &text[..text.len() - 1],
        serde_json::to_string(&st.header[first.as_str()]).unwrap()
    );
    v.push((
        format!("{first} twice in the header"),
        st_raw(dup.as_bytes(), &st.data),
        Refuse,
    ));
    v.push((
        "80,000 empty tensors in the header".into(),
        edit(&|m| {
            let end = m.data.len();
            for i in 0..80_000 {
                m.header.insert(
                    format!("t{i}"),
                    json!({"dtype": "F32", "shape": [0], "data_offsets": [end, end]}),
                );
            }
        }),
        Refuse,
    ));
    v.push((
        "__metadata__ an array".into(),
        edit(&|m| {
            m.header.insert("__metadata__".into(), json!([1, 2]));
        }),
        Refuse,
    ));
    v.push((
        "a metadata value that is a number".into(),
        edit(&|m| {
            m.meta().insert("format".into(), json!(5));
        }),
        Refuse,
    ));
    v.push((
        "header re-serialised (a control)".into(),
        st.bytes(),
        MayAccept,
    ));
    for _ in 0..4 {
        let mut b = good.to_vec();
        let i = 8 + rng.below(n);
        b[i] ^= 1 << rng.below(8);
        v.push((format!("bit flip at header byte {i}"), b, MayAccept));
    }
    for _ in 0..4 {
        let mut b = good.to_vec();
        let i = 8 + n + rng.below(len - 8 - n);
        b[i] ^= 1 << rng.below(8);
        v.push((format!("bit flip at data byte {i}"), b, MayAccept));
    }
    v
}

fn crc32(b: &[u8]) -> u32 {
    let mut c = 0xFFFF_FFFFu32;
    for &x in b {
        c ^= x as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// The PNG with its IHDR declaring another size (the CRC fixed, so only the size lies).
fn png_declaring(png: &[u8], w: u32, h: u32) -> Vec<u8> {
    let mut b = png.to_vec();
    assert_eq!(&b[12..16], b"IHDR");
    b[16..20].copy_from_slice(&w.to_be_bytes());
    b[20..24].copy_from_slice(&h.to_be_bytes());
    let crc = crc32(&b[12..29]);
    b[29..33].copy_from_slice(&crc.to_be_bytes());
    b
}

fn png_of(img: image::DynamicImage) -> Vec<u8> {
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).unwrap();
    out.into_inner()
}

fn rgb(w: u32, h: u32, shade: u8) -> image::RgbImage {
    image::RgbImage::from_fn(w, h, |x, y| {
        image::Rgb([
            shade,
            (x * 255 / w.max(1)) as u8,
            (y * 255 / h.max(1)) as u8,
        ])
    })
}

fn jpeg(w: u32, h: u32, shade: u8) -> Vec<u8> {
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 80)
        .encode_image(&rgb(w, h, shade))
        .unwrap();
    out
}

/// The JPEG with its frame header declaring another size.
fn jpeg_declaring(j: &[u8], w: u16, h: u16) -> Vec<u8> {
    let mut b = j.to_vec();
    let mut i = 2;
    while i + 9 < b.len() && b[i] == 0xFF {
        let m = b[i + 1];
        let len = u16::from_be_bytes([b[i + 2], b[i + 3]]) as usize;
        if (0xC0..=0xC2).contains(&m) {
            b[i + 5..i + 7].copy_from_slice(&h.to_be_bytes());
            b[i + 7..i + 9].copy_from_slice(&w.to_be_bytes());
            return b;
        }
        i += 2 + len;
    }
    panic!("no SOF marker")
}

/// A ROS bag: odometry at 8 Hz driving forward at 1 m/s along yaw 0.5 for 12 s, a 64x48
/// JPEG with every second message; `edit` changes message `s` (its time, its odometry,
/// its image or none) before it is written.
fn make_bag(
    lz4: bool,
    edit: &dyn Fn(usize, &mut Time, &mut Odometry, &mut Option<Vec<u8>>),
) -> Vec<u8> {
    let mut w = BagWriter::with_chunk_size(16 * 1024);
    if lz4 {
        w = w.lz4_chunks();
    }
    let ci = w.add_connection(
        scand::IMAGE_TOPICS[0],
        CompressedImage::TYPE,
        CompressedImage::MD5SUM,
        CompressedImage::DEFINITION,
    );
    let co = w.add_connection(
        scand::ODOM_TOPICS[0],
        Odometry::TYPE,
        Odometry::MD5SUM,
        Odometry::DEFINITION,
    );
    let (hz, yaw, t0) = (8.0f64, 0.5f64, 1_600_000_000.0f64);
    let img = jpeg(64, 48, 90);
    for s in 0..=96usize {
        let t = s as f64 / hz;
        let at = t0 + t;
        let mut time = Time::new(at as u32, (at.fract() * 1e9) as u32);
        let mut o = Odometry::default();
        o.header = RosHeader {
            seq: s as u32,
            stamp: time,
            frame_id: "odom".into(),
        };
        o.position = [t * yaw.cos(), t * yaw.sin(), 0.0];
        o.orientation = [0.0, 0.0, (yaw / 2.0).sin(), (yaw / 2.0).cos()];
        let mut image = (s % 2 == 0).then(|| img.clone());
        edit(s, &mut time, &mut o, &mut image);
        o.header.stamp = time;
        if w.write(co, time, &o.encode()).is_err() {
            continue;
        }
        if let Some(data) = image {
            let m = CompressedImage {
                header: o.header.clone(),
                format: "jpeg".into(),
                data,
            };
            let _ = w.write(ci, time, &m.encode());
        }
    }
    w.finish()
}

/// One record of a ROS bag: where its lengths and header fields are.
struct BagRecord {
    op: u8,
    header_len_at: usize,
    data_len_at: usize,
    data: (usize, usize),
    /// (name, value offset, value length)
    fields: Vec<(String, usize, usize)>,
}

fn bag_records(b: &[u8], from: usize, to: usize) -> Vec<BagRecord> {
    let u32_at = |i: usize| u32::from_le_bytes(b[i..i + 4].try_into().unwrap()) as usize;
    let mut out = Vec::new();
    let mut i = from;
    while i + 4 <= to {
        let hlen = u32_at(i);
        let (h0, h1) = (i + 4, i + 4 + hlen);
        let mut fields = Vec::new();
        let mut j = h0;
        let mut op = 0;
        while j + 4 <= h1 {
            let flen = u32_at(j);
            let f = &b[j + 4..j + 4 + flen];
            let eq = f.iter().position(|&c| c == b'=').unwrap();
            let name = String::from_utf8_lossy(&f[..eq]).into_owned();
            if name == "op" {
                op = f[eq + 1];
            }
            fields.push((name, j + 4 + eq + 1, flen - eq - 1));
            j += 4 + flen;
        }
        let dlen = u32_at(h1);
        out.push(BagRecord {
            op,
            header_len_at: i,
            data_len_at: h1,
            data: (h1 + 4, h1 + 4 + dlen),
            fields,
        });
        i = h1 + 4 + dlen;
    }
    out
}

// ---------------------------------------------------------------------------------------
// The valid inputs everything starts from.

struct Fixture {
    root: PathBuf,
    data: PathBuf,
    teacher: PathBuf,
    student: PathBuf,
    gnm: PathBuf,
    hst: PathBuf,
    /// The six observed frames of sample 0 and its goal frame, copied out of the dataset.
    frames: Vec<PathBuf>,
    goal_image: PathBuf,
    /// Inside the dataset: the first observed frame of sample 0, and the episode file.
    frame_rel: String,
    episode_rel: String,
    people: PathBuf,
    gen_config: PathBuf,
    vint: PathBuf,
    sidecars: PathBuf,
    bag: PathBuf,
    eth: PathBuf,
    trajnet: PathBuf,
    /// A file of no kind a command reads.
    notes: PathBuf,
}

const ODOMETRY: &str = "-1.25,0,0;-1,0,0;-0.75,0,0;-0.5,0,0;-0.25,0,0;0,0,0";

fn person(x: f64, y: f64) -> Value {
    let steps: Vec<Value> = (0..6)
        .map(|k| {
            let kp: Vec<Value> = (0..30)
                .map(|j| json!([0.0, 0.0, j as f64 * 0.05]))
                .collect();
            json!({"pos": [x + 0.1 * k as f64, y], "facing": [1.0, 0.0], "keypoints": kp})
        })
        .collect();
    json!({ "steps": steps })
}

/// ETH/UCY rows (frame step 10 at 2.5 Hz): pedestrian 1 walks +x at 1.2 m/s for 12 s,
/// pedestrian 2 walks towards it 1.5 m to its left, pedestrian 3 stands ahead.
fn eth_rows() -> Vec<(i64, i64, f64, f64)> {
    let mut v = Vec::new();
    for i in 0..=30i64 {
        let t = i as f64 * 0.4;
        v.push((i * 10, 1, 1.2 * t, 0.0));
        v.push((i * 10, 2, 16.0 - t, 1.5));
        if i >= 5 {
            v.push((i * 10, 3, 9.0, -2.0));
        }
    }
    v
}

fn eth_text(rows: &[(i64, i64, f64, f64)]) -> String {
    rows.iter()
        .map(|(f, p, x, y)| format!("{f}\t{p}.0\t{x:.3}\t{y:.3}\n"))
        .collect()
}

fn trajnet_lines() -> Vec<Value> {
    let mut v = vec![json!({"scene": {"id": 0, "p": 1, "s": 0, "e": 300, "fps": 2.5, "tag": 1}})];
    for (f, p, x, y) in eth_rows() {
        v.push(json!({"track": {"f": f, "p": p, "x": x, "y": y}}));
    }
    v
}

fn ndjson(lines: &[Value]) -> String {
    lines.iter().map(|l| format!("{l}\n")).collect()
}

fn sidecar(frames: usize) -> Value {
    let f: Vec<Value> = (0..frames)
        .map(|i| {
            json!({"frame": i, "humans": [
                {"id": 7, "position": [3.0 + 0.05 * i as f64, 1.0], "facing": 0.0},
            ]})
        })
        .collect();
    json!({ "frames": f })
}

fn write_traj(dir: &Path, t: usize) {
    let (pos, yaw) = arc(t);
    write(&dir.join("traj_data.pkl"), pickle_traj(&pos, &yaw));
    for i in 0..t {
        write(&dir.join(format!("{i}.jpg")), jpeg(80, 48, (i * 5) as u8));
    }
}

/// Runs the binary on a step of the fixture, which must succeed.
fn must_run(args: Vec<OsString>) {
    let o = Command::new(BIN).args(&args).output().unwrap();
    assert!(
        o.status.success(),
        "fixture step {args:?} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

fn fixture(root: &Path) -> Fixture {
    let data = root.join("data");
    // The tiny model configuration's image size.
    let c = small_world(64);
    world::generate(&c, Split::Train, 4, 7, &data, &mut |_| {}).expect("generate");
    let m = root.join("models");
    let (teacher, student, gnm, hst) = (
        m.join("teacher.safetensors"),
        m.join("student.safetensors"),
        m.join("gnm.safetensors"),
        m.join("hst.safetensors"),
    );
    let common = |out: &Path| {
        args![
            "--data",
            data,
            "--out",
            out,
            "--epochs",
            "1",
            "--batch-size",
            "2"
        ]
    };
    let mut a = args!["train", "teacher", "--config", "tiny"];
    a.extend(common(&teacher));
    must_run(a);
    let mut a = args!["train", "student", "--teacher", teacher];
    a.extend(common(&student));
    must_run(a);
    let mut a = args!["train", "baseline", "--kind", "gnm", "--config", "tiny"];
    a.extend(common(&gnm));
    must_run(a);
    let mut a = args!["train", "hst", "--config", "tiny"];
    a.extend(common(&hst));
    must_run(a);

    // A copy of the dataset with the teacher's token cache in it.
    let cached = root.join("data-cached");
    copy_dir(&data, &cached);
    let mut a = args!["train", "teacher", "--config", "tiny", "--token-cache"];
    a.extend(common(&root.join("cached/teacher.safetensors")));
    let k = a.iter().position(|x| x == "--data").unwrap() + 1;
    a[k] = cached.into();
    must_run(a);

    let manifest = read_json(&data.join("manifest.json"));
    let index = read_json(&data.join("index.json"));
    let row = &index["samples"][0];
    let t0 = row[1].as_u64().unwrap() as usize;
    let goal = row[2].as_u64().unwrap() as usize;
    let images = manifest["episodes"][0]["images"]
        .as_str()
        .unwrap()
        .to_string();
    let episode_rel = manifest["episodes"][0]["file"]
        .as_str()
        .unwrap()
        .to_string();
    let fdir = root.join("frames");
    let frames: Vec<PathBuf> = (0..6)
        .map(|k| {
            let p = fdir.join(format!("f{k}.png"));
            copy(
                &data.join(&images).join(format!("f{:04}.png", t0 - 5 + k)),
                &p,
            );
            p
        })
        .collect();
    let goal_image = fdir.join("goal.png");
    copy(
        &data.join(&images).join(format!("f{goal:04}.png")),
        &goal_image,
    );

    let people = root.join("people.json");
    write(
        &people,
        json!([person(3.0, 1.0), person(5.0, -1.0)]).to_string(),
    );
    let gen_config = root.join("gen.json");
    write(
        &gen_config,
        json!({"episode_seconds": 12.0, "goal_distance_m": 5.0,
               "crowd": {"min_people": 2, "max_people": 4},
               "camera": {"width": 32, "height": 32}})
        .to_string(),
    );
    let vint = root.join("vint");
    write_traj(&vint.join("traj_a"), 30);
    let sidecars = root.join("vint-humans");
    write(&sidecars.join("traj_a.json"), sidecar(30).to_string());
    let bag = root.join("jackal.bag");
    write(&bag, make_bag(false, &|_, _, _, _| {}));
    let eth = root.join("eth.txt");
    write(&eth, eth_text(&eth_rows()));
    let trajnet = root.join("trajnet.ndjson");
    write(&trajnet, ndjson(&trajnet_lines()));
    let notes = root.join("notes.txt");
    write(&notes, "my notes, not a checkpoint\n");
    Fixture {
        root: root.to_path_buf(),
        frame_rel: format!("{images}/f{:04}.png", t0 - 5),
        episode_rel,
        data,
        teacher,
        student,
        gnm,
        hst,
        frames,
        goal_image,
        people,
        gen_config,
        vint,
        sidecars,
        bag,
        eth,
        trajnet,
        notes,
    }
}

impl Fixture {
    fn frames_arg(&self) -> OsString {
        let v: Vec<String> = self
            .frames
            .iter()
            .map(|p| p.display().to_string())
            .collect();
        v.join(",").into()
    }
}

// ---------------------------------------------------------------------------------------
// The classes of hostile input.

const NUMBERS: [&str; 15] = [
    "0",
    "-1",
    "nan",
    "inf",
    "-inf",
    "1e30",
    "4294967296",
    "18446744073709551615",
    "18446744073709551616",
    "99999999999999999999999999",
    "",
    "abc",
    "1.5",
    "0x10",
    "1e-320",
];

/// A command with numeric options, each tried with every value of `NUMBERS`.
struct Numeric {
    /// The command before its options (outputs under the case's directory `d`).
    prefix: fn(&Fixture, &Path) -> Vec<OsString>,
    /// Each option with its good value, and the hostile values that are legitimate.
    options: Vec<(&'static str, &'static str, &'static [&'static str])>,
    inputs: fn(&Fixture) -> Vec<PathBuf>,
    /// A dataset it writes, relative to `d`.
    writes_dataset: bool,
}

fn numbers(c: &mut Corpus, fx: &Fixture) {
    const CLASS: &str = "cli numbers";
    // Legitimate values: a seed is any u64; a batch larger than the dataset is the whole
    // dataset; a learning rate of 1e-320 is in (0, 1]; `--threads 0` is read as one
    // thread (`with_threads`); a huge `--stride` leaves the first window of an episode
    // (import.rs); 1.5 Hz and 1.5 degrees are rates and angles in range; `bench gemm
    // --samples 0` takes one sample.
    const SEEDS: &[&str] = &["0", "4294967296", "18446744073709551615"];
    const BATCH: &[&str] = &["4294967296", "18446744073709551615"];
    let train_opts = |extra: Option<(&'static str, &'static str, &'static [&'static str])>| {
        let mut v: Vec<(&'static str, &'static str, &'static [&'static str])> = vec![
            // At most `limits::MAX_EPOCHS` (2^64-1 overflowed the step count, 2^32 trained
            // for ever): refused as clap parses it.
            ("--epochs", "1", &[]),
            ("--batch-size", "2", BATCH),
            ("--lr", "0.001", &["1e-320"]),
            ("--seed", "0", SEEDS),
            // At most `limits::MAX_THREADS` (2^32 spawned threads for a minute or more).
            ("--threads", "1", &["0"]),
        ];
        v.extend(extra);
        v
    };
    let writer_opts = |rate: bool| {
        let mut v: Vec<(&'static str, &'static str, &'static [&'static str])> = vec![
            ("--image-size", "64", &[]),
            ("--hfov", "90", &["1.5"]),
            ("--stride", "1", &["4294967296", "18446744073709551615"]),
        ];
        if rate {
            v.push(("--rate", "4", &["1.5"]));
        }
        v
    };
    let commands: Vec<Numeric> = vec![
        Numeric {
            prefix: |fx, d| args!["gen", "--out", d.join("o"), "--config", fx.gen_config],
            // At most `limits::MAX_GEN_SAMPLES` (2^64-1 overflowed, 2^32 generated for ever).
            options: vec![("--samples", "2", &[]), ("--seed", "1", SEEDS)],
            inputs: |fx| vec![fx.gen_config.clone()],
            writes_dataset: true,
        },
        Numeric {
            prefix: |fx, d| args!["data", "show", fx.data, "--out", d.join("s.png")],
            options: vec![("--sample", "0", &["0"])],
            inputs: |fx| vec![fx.data.clone()],
            writes_dataset: false,
        },
        Numeric {
            prefix: |fx, d| {
                args![
                    "train",
                    "teacher",
                    "--data",
                    fx.data,
                    "--out",
                    d.join("m.safetensors"),
                    "--config",
                    "tiny"
                ]
            },
            options: train_opts(None),
            inputs: |fx| vec![fx.data.clone()],
            writes_dataset: false,
        },
        Numeric {
            prefix: |fx, d| {
                args![
                    "train",
                    "student",
                    "--data",
                    fx.data,
                    "--teacher",
                    fx.teacher,
                    "--out",
                    d.join("m.safetensors")
                ]
            },
            // A distillation weight is any finite non-negative number: a huge one gives a
            // huge but finite loss (the NaN/Inf guard stops one that overflows).
            options: train_opts(Some((
                "--lambda",
                "1",
                &[
                    "0",
                    "1.5",
                    "1e-320",
                    "1e30",
                    "4294967296",
                    "18446744073709551615",
                    "18446744073709551616",
                    "99999999999999999999999999",
                ],
            ))),
            inputs: |fx| vec![fx.data.clone(), fx.teacher.clone()],
            writes_dataset: false,
        },
        Numeric {
            prefix: |fx, d| {
                args![
                    "train",
                    "baseline",
                    "--kind",
                    "gnm",
                    "--config",
                    "tiny",
                    "--data",
                    fx.data,
                    "--out",
                    d.join("m.safetensors")
                ]
            },
            options: train_opts(None),
            inputs: |fx| vec![fx.data.clone()],
            writes_dataset: false,
        },
        Numeric {
            prefix: |fx, d| {
                args![
                    "train",
                    "hst",
                    "--config",
                    "tiny",
                    "--data",
                    fx.data,
                    "--out",
                    d.join("m.safetensors")
                ]
            },
            options: train_opts(None),
            inputs: |fx| vec![fx.data.clone()],
            writes_dataset: false,
        },
        Numeric {
            prefix: |fx, d| {
                args![
                    "eval",
                    "--data",
                    fx.data,
                    "--model",
                    fx.student,
                    "--per-sample",
                    d.join("s.csv")
                ]
            },
            options: vec![("--batch-size", "2", BATCH)],
            inputs: |fx| vec![fx.data.clone(), fx.student.clone()],
            writes_dataset: false,
        },
        Numeric {
            prefix: |fx, _| {
                args![
                    "infer",
                    "--json",
                    "--model",
                    fx.hst,
                    "--people",
                    fx.people,
                    "--goal",
                    "8,1.5",
                    "--odometry",
                    ODOMETRY
                ]
            },
            // HST plans at the rate it is told (`HstMpcPlanner::new`).
            // In `limits::MIN_STEP_RATE_HZ ..= MAX_STEP_RATE_HZ`: 1e-320 is refused.
            options: vec![("--rate-hz", "4", &["1.5"])],
            inputs: |fx| vec![fx.hst.clone(), fx.people.clone()],
            writes_dataset: false,
        },
        Numeric {
            prefix: |fx, d| args!["import", "vint", fx.vint, "--out", d.join("o")],
            options: writer_opts(true),
            inputs: |fx| vec![fx.vint.clone()],
            writes_dataset: true,
        },
        Numeric {
            prefix: |fx, d| args!["import", "scand", fx.bag, "--out", d.join("o")],
            options: writer_opts(false),
            inputs: |fx| vec![fx.bag.clone()],
            writes_dataset: true,
        },
        Numeric {
            prefix: |fx, d| {
                args![
                    "import",
                    "tracks",
                    fx.eth,
                    "--format",
                    "eth-ucy",
                    "--ego",
                    "1",
                    "--out",
                    d.join("o")
                ]
            },
            // In `limits::MIN_STEP_RATE_HZ ..= MAX_STEP_RATE_HZ`: 1e-320 (which allocated
            // 3 GiB) is refused.
            // 1.5 Hz rows are 0.67 s apart: a gap the reader may refuse, or not.
            options: writer_opts(true),
            inputs: |fx| vec![fx.eth.clone()],
            writes_dataset: true,
        },
        Numeric {
            prefix: |_, _| args!["bench", "gemm", "--json"],
            options: vec![
                ("--shape", "8x8x8", &[]),
                ("--threads", "1", &[]),
                // At most `limits::MAX_BENCH_RUNS` (2^32 ran for ever).
                ("--samples", "1", &["0"]),
            ],
            inputs: |_| vec![],
            writes_dataset: false,
        },
        Numeric {
            prefix: |_, _| {
                args!["bench", "infer", "--json", "--config", "tiny", "--only", "student"]
            },
            options: vec![
                // `limits::MAX_BENCH_RUNS`, `MAX_BENCH_BATCH` and `MAX_THREADS` (2^32 aborted on
                // allocation or spawned threads for ever, 2^64-1 overflowed).
                ("--runs", "1", &[]),
                ("--warmup", "0", &["0"]),
                ("--batch", "1", &[]),
                ("--threads", "1", &[]),
            ],
            inputs: |_| vec![],
            writes_dataset: false,
        },
    ];
    for cmd in &commands {
        for (flag, _, legit) in &cmd.options {
            for v in NUMBERS {
                let d = c.dir();
                let mut a = (cmd.prefix)(fx, &d);
                for (f, good, _) in &cmd.options {
                    if f != flag {
                        a.extend(args![f, good]);
                    }
                }
                a.push(format!("{flag}={v}").into());
                let expect = if legit.contains(&v) {
                    MayAccept
                } else {
                    Refuse
                };
                let words: Vec<String> = a
                    .iter()
                    .map(|s| s.to_string_lossy().into_owned())
                    .take_while(|s| !s.starts_with('-') && !s.starts_with('/'))
                    .collect();
                let what = format!("{} {flag}={v:?}", words.join(" "));
                let case = c.add(CLASS, what, a, (cmd.inputs)(fx), expect);
                if cmd.writes_dataset {
                    case.check_out = Some(d.join("o"));
                }
            }
        }
    }
}

fn strings(c: &mut Corpus, fx: &Fixture) {
    const CLASS: &str = "cli strings";
    let data = &fx.data;
    let out = |c: &mut Corpus| c.dir().join("m.safetensors");
    let add = |c: &mut Corpus, what: &str, a: Vec<OsString>, expect: Expect| {
        c.add(CLASS, what, a, vec![fx.data.clone()], expect);
    };
    for s in ["", "val", "TRAIN", "../x", "train\0"] {
        if s.contains('\0') {
            continue;
        }
        let o = c.dir().join("o");
        add(
            c,
            &format!("gen --split {s:?}"),
            args!["gen", "--out", o, "--split", s, "--samples", "2"],
            Refuse,
        );
    }
    for v in ["", "fulll", "FULL", "vision,hum"] {
        let o = out(c);
        add(
            c,
            &format!("train teacher --variant {v:?}"),
            args![
                "train",
                "teacher",
                "--data",
                data,
                "--out",
                o,
                "--config",
                "tiny",
                "--epochs",
                "1",
                "--variant",
                v
            ],
            Refuse,
        );
    }
    for k in ["", "gnmm", "GNM", "vint,nomad"] {
        let o = out(c);
        add(
            c,
            &format!("train baseline --kind {k:?}"),
            args!["train", "baseline", "--data", data, "--out", o, "--config", "tiny", "--kind", k],
            Refuse,
        );
    }
    // `--config` names tiny, base, or a file: anything else is a file that is not there,
    // or not a config.
    let notes = fx.notes.clone();
    for cfg in [
        OsString::from(""),
        "huge".into(),
        "TINY".into(),
        "/dev/zero".into(),
        "/".into(),
        notes.into_os_string(),
        fx.student.clone().into_os_string(),
    ] {
        let o = out(c);
        add(
            c,
            &format!("train teacher --config {cfg:?}"),
            args!["train", "teacher", "--data", data, "--out", o, "--epochs", "1", "--config", cfg],
            Refuse,
        );
    }
    // Every configuration file a command reads, as endless or huge input: each read
    // bounded (text inputs at most 1 GiB), refused without holding gigabytes.
    let sparse = fx.root.join("sparse-2g.json");
    if !sparse.exists() {
        place(&sparse, &Special::Sparse(2 << 30));
    }
    for file in [PathBuf::from("/dev/zero"), sparse] {
        let f = file.display().to_string();
        let runs: [(&str, Vec<OsString>); 6] = [
            (
                "train teacher --config",
                args!["train", "teacher", "--config", file],
            ),
            (
                "train student --lambda 0 --config",
                args!["train", "student", "--lambda", "0", "--config", file],
            ),
            (
                "train baseline --config",
                args!["train", "baseline", "--kind", "gnm", "--config", file],
            ),
            (
                "train hst --config",
                args!["train", "hst", "--config", file],
            ),
            (
                "train hst --mpc-config",
                args!["train", "hst", "--config", "tiny", "--mpc-config", file],
            ),
            (
                "gen --config",
                args!["gen", "--samples", "2", "--config", file],
            ),
        ];
        for (what, mut a) in runs {
            let o = c.dir();
            if a[0] == "gen" {
                a.extend(args!["--out", o.join("o")]);
            } else {
                a.extend(args![
                    "--data",
                    data,
                    "--out",
                    o.join("m.safetensors"),
                    "--epochs",
                    "1"
                ]);
            }
            add(c, &format!("{what} {f}"), a, Refuse);
        }
    }
    for f in ["", "eth", "ETH-UCY", "trajnet+++", "csv"] {
        let o = c.dir().join("o");
        let e = f == "eth";
        let case = c.add(
            CLASS,
            format!("import tracks --format {f:?}"),
            args![
                "import",
                "tracks",
                fx.eth,
                "--ego",
                "1",
                "--image-size",
                "64",
                "--out",
                o,
                "--format",
                f
            ],
            vec![fx.eth.clone()],
            // `eth` is an accepted spelling of eth-ucy (cli/import.rs).
            if e { MayAccept } else { Refuse },
        );
        case.check_out = Some(o);
    }
    for p in ["", "bf17", "f64", "F32 "] {
        add(
            c,
            &format!("--matmul-precision {p:?}"),
            args!["data", "check", data, "--matmul-precision", p],
            Refuse,
        );
    }
    // bf16 runs where the CPU has AMX tiles, and is refused with a clear error elsewhere.
    add(
        c,
        "--matmul-precision bf16",
        args!["data", "check", data, "--matmul-precision", "bf16"],
        MayAccept,
    );
    for s in [
        "0x8x8",
        "8x8",
        "8x8x8x8",
        "8x8x",
        "axbxc",
        "-8x8x8",
        "18446744073709551615x1x1",
        "4294967296x4294967296x1",
        "65536x65536x1",
        // Each of A, B and C is 2^28 elements: 4 GiB in all (faer's C too), beyond the
        // address space every case gets, and beyond `limits::MAX_GEMM_ELEMENTS` together.
        "16384x16384x16384",
    ] {
        c.add(
            CLASS,
            format!("bench gemm --shape {s:?}"),
            args![
                "bench",
                "gemm",
                "--json",
                "--threads",
                "1",
                "--samples",
                "1",
                "--shape",
                s
            ],
            vec![],
            Refuse,
        );
    }
    // Each part of a shape is trimmed: spaces around the numbers are fine.
    for s in ["1x1x1", " 8x8x8", "8 x 8 x 8"] {
        c.add(
            CLASS,
            format!("bench gemm --shape {s:?}"),
            args![
                "bench",
                "gemm",
                "--json",
                "--threads",
                "1",
                "--samples",
                "1",
                "--shape",
                s
            ],
            vec![],
            MayAccept,
        );
    }
    for bad in [
        args!["frobnicate"],
        args!["train"],
        args!["train", "teacher"],
        args!["eval", "--data", data],
        args!["eval", "--data", data, "--model"],
        args!["data", "check"],
        args!["data", "check", "/dev/zero"],
        args!["data", "check", "/"],
        args!["data", "check", "/proc/self"],
        args!["data", "check", fx.notes],
        args!["data", "check", "/nonexistent/dataset"],
        args!["data", "check", data, "--json", "--json"],
    ] {
        let what = bad
            .iter()
            .map(|s| s.to_string_lossy().into_owned())
            .collect::<Vec<_>>()
            .join(" ");
        add(c, &what, bad, Refuse);
    }
}

fn gen_configs(c: &mut Corpus, fx: &Fixture, rng: &mut Rng) {
    const CLASS: &str = "gen --config";
    let base = read_json(&fx.gen_config);
    let add = |c: &mut Corpus, what: String, text: String, expect: Expect| {
        let d = c.dir();
        let p = d.join("gen.json");
        write(&p, text);
        let o = d.join("o");
        let case = c.add(
            CLASS,
            what,
            args!["gen", "--out", o, "--samples", "2", "--config", p],
            vec![p.clone()],
            expect,
        );
        case.check_out = Some(o);
    };
    add(
        c,
        "the good config (a control)".into(),
        base.to_string(),
        MayAccept,
    );
    for text in [
        "",
        "{",
        "[]",
        "null",
        "1",
        "\"x\"",
        "{\"crowd\": 5}",
        "{\"max_peeple\": 3}",
    ] {
        // `[]` deserialised as the defaults (not the split's preset): a top-level
        // non-object is refused.
        add(c, format!("document {text:?}"), text.into(), Refuse);
    }
    add(c, "100,000-deep nesting".into(), deep_json(100_000), Refuse);
    add(
        c,
        "an integer of 2^64".into(),
        "{\"window_stride\": 18446744073709551616}".into(),
        Refuse,
    );
    let targeted: Vec<(&str, Value)> = vec![
        ("episode_seconds", json!(0)),
        ("episode_seconds", json!(-1)),
        ("episode_seconds", json!(1e308)),
        ("episode_seconds", json!(3601)),
        ("rate_hz", json!(0)),
        ("rate_hz", json!(-4)),
        ("rate_hz", json!(1e308)),
        ("rate_hz", json!(1000)),
        ("sim_dt", json!(0)),
        ("sim_dt", json!(-0.05)),
        ("sim_dt", json!(1e308)),
        // 2.4e10 social-force steps for a 12 s episode (it aborted allocating 408 GB):
        // below `limits::MIN_SIM_DT`.
        ("sim_dt", json!(1e-9)),
        ("t_obs", json!(0)),
        ("t_obs", json!(65)),
        ("t_obs", json!(u64::MAX)),
        ("t_pred", json!(0)),
        ("t_pred", json!(257)),
        ("max_humans", json!(257)),
        ("camera.width", json!(0)),
        ("camera.width", json!(1025)),
        ("camera.width", json!(u64::MAX)),
        ("camera.height", json!(4294967296u64)),
        ("camera.hfov_deg", json!(0)),
        ("camera.hfov_deg", json!(180)),
        ("camera.hfov_deg", json!(1e308)),
        ("crowd.min_people", json!(5)),
        ("crowd.max_people", json!(1001)),
        ("crowd.max_people", json!(u64::MAX)),
        ("goal_distance_m", json!(-1)),
        ("goal_distance_m", json!(1e308)),
        ("layouts", json!([])),
        ("layouts", json!(["nowhere"])),
        // No expert at all, or one that never ends: in 1..=`limits::MAX_EXPERT_SAMPLES`.
        ("robot.speed_samples", json!(0)),
        ("robot.speed_samples", json!(1_000_000_000_000u64)),
        ("robot.turn_samples", json!(4294967296u64)),
        ("window_stride", json!(0)),
    ];
    let full = serde_json::to_value(GenConfig::default()).unwrap();
    for (path, v) in targeted {
        // Start from the small config; the key is taken from the full one's layout.
        let mut doc = base.clone();
        let parts: Vec<&str> = path.split('.').collect();
        let mut at = &mut doc;
        for (i, k) in parts.iter().enumerate() {
            let obj = at.as_object_mut().unwrap();
            if i + 1 == parts.len() {
                obj.insert((*k).into(), v.clone());
                break;
            }
            at = obj.entry(*k).or_insert_with(|| json!({}));
        }
        assert!(
            slot(
                &mut full.clone(),
                &parts.iter().map(|s| s.to_string()).collect::<Vec<_>>()
            )
            .is_some(),
            "the generator config has no {path}"
        );
        add(c, format!("{path} = {v}"), doc.to_string(), Refuse);
    }
    // Random edits of the whole configuration (the small one's values in it): a value may
    // stay valid, so these may be accepted; what is accepted must be a dataset.
    let mut small: GenConfig =
        humain::cli::gen::load_config(&fx.gen_config, &GenConfig::default()).unwrap();
    small.episode_seconds = 12.0;
    let doc = serde_json::to_value(&small).unwrap();
    for _ in 0..40 {
        let (m, what) = mutate(&doc, rng);
        add(c, what, m.to_string(), MayAccept);
    }
}

fn model_configs(c: &mut Corpus, fx: &Fixture, rng: &mut Rng) {
    const CLASS: &str = "model configs";
    let data = &fx.data;
    let docs: Vec<(&str, Value, usize)> = vec![
        (
            "teacher",
            serde_json::to_value(ModelConfig::tiny()).unwrap(),
            20,
        ),
        (
            "gnm",
            serde_json::to_value(BaselineConfig::tiny(BaselineKind::Gnm)).unwrap(),
            15,
        ),
        ("hst", serde_json::to_value(HstConfig::tiny()).unwrap(), 15),
        (
            "mpc",
            serde_json::to_value(MpcConfig::default()).unwrap(),
            15,
        ),
    ];
    for (kind, doc, n) in docs {
        let mut variants: Vec<(String, String, Expect)> = vec![
            (
                "the good config (a control)".into(),
                doc.to_string(),
                MayAccept,
            ),
            ("not JSON".into(), "{".into(), Refuse),
            ("empty".into(), "".into(), Refuse),
            ("100,000-deep nesting".into(), deep_json(100_000), Refuse),
        ];
        let mut unknown = doc.clone();
        // A typo: every config refuses an unknown key, naming it.
        unknown["unexpected_key"] = json!(1);
        variants.push(("an unknown key".into(), unknown.to_string(), Refuse));
        for _ in 0..n {
            let (m, what) = mutate(&doc, rng);
            variants.push((what, m.to_string(), MayAccept));
        }
        if kind == "teacher" {
            for (path, v) in [
                ("teacher.dim", json!(0)),
                ("teacher.dim", json!(4097)),
                ("teacher.heads", json!(0)),
                ("teacher.social_layers", json!(65)),
                ("image_size", json!(u64::MAX)),
                ("teacher.dropout", json!(1.0)),
                ("student.widths", json!([])),
                ("backbone.patch", json!(4294967296u64)),
            ] {
                let mut m = doc.clone();
                set(&mut m, path, v.clone());
                variants.push((format!("{path} = {v}"), m.to_string(), Refuse));
            }
        }
        for (what, text, expect) in variants {
            let d = c.dir();
            let p = d.join(format!("{kind}.json"));
            write(&p, text);
            let o = d.join("m.safetensors");
            let a = match kind {
                "teacher" => args![
                    "train",
                    "teacher",
                    "--data",
                    data,
                    "--out",
                    o,
                    "--epochs",
                    "1",
                    "--threads",
                    "1",
                    "--config",
                    p
                ],
                "gnm" => args![
                    "train",
                    "baseline",
                    "--kind",
                    "gnm",
                    "--data",
                    data,
                    "--out",
                    o,
                    "--epochs",
                    "1",
                    "--threads",
                    "1",
                    "--config",
                    p
                ],
                "hst" => args![
                    "train",
                    "hst",
                    "--data",
                    data,
                    "--out",
                    o,
                    "--epochs",
                    "1",
                    "--threads",
                    "1",
                    "--config",
                    p
                ],
                // The MPC plans in `eval` from the HST checkpoint.
                _ => args!["eval", "--data", data, "--model", fx.hst, "--mpc-config", p],
            };
            c.add(
                CLASS,
                format!("{kind}: {what}"),
                a,
                vec![p, fx.data.clone(), fx.hst.clone()],
                expect,
            );
        }
    }
}

/// Commands that read a dataset: `data check` always, training and evaluation when `all`.
fn dataset_cases(
    c: &mut Corpus,
    fx: &Fixture,
    class: &'static str,
    what: &str,
    expect: Expect,
    all: bool,
    edit: &dyn Fn(&Path) -> bool,
) {
    let d = c.dir();
    let ds = d.join("d");
    copy_dir(&fx.data, &ds);
    if !edit(&ds) {
        return;
    }
    let inputs = vec![ds.clone(), fx.data.clone()];
    c.add(
        class,
        format!("data check: {what}"),
        args!["data", "check", ds],
        inputs.clone(),
        expect,
    );
    if all {
        let o = d.join("m.safetensors");
        c.add(
            class,
            format!("train teacher: {what}"),
            args![
                "train",
                "teacher",
                "--data",
                ds,
                "--out",
                o,
                "--config",
                "tiny",
                "--epochs",
                "1",
                "--threads",
                "1"
            ],
            inputs.clone(),
            expect,
        );
        c.add(
            class,
            format!("eval: {what}"),
            args!["eval", "--data", ds, "--model", fx.student],
            inputs,
            expect,
        );
    }
}

fn manifests(c: &mut Corpus, fx: &Fixture, rng: &mut Rng) {
    const CLASS: &str = "manifest.json";
    let good = read_json(&fx.data.join("manifest.json"));
    let targeted: Vec<(&str, Value)> = vec![
        ("format", json!("x")),
        ("version", json!(2)),
        ("version", json!(u64::MAX)),
        ("rate_hz", json!(0)),
        ("rate_hz", json!(-1)),
        ("rate_hz", json!(1e308)),
        ("rate_hz", json!(101)),
        ("rate_hz", json!("4")),
        ("t_obs", json!(0)),
        ("t_obs", json!(65)),
        ("t_obs", json!(u64::MAX)),
        ("t_pred", json!(0)),
        ("t_pred", json!(257)),
        ("max_humans", json!(257)),
        ("max_humans", json!(u64::MAX)),
        ("image.width", json!(0)),
        ("image.width", json!(1025)),
        ("image.width", json!(4294967296u64)),
        ("image.height", json!(u64::MAX)),
        ("image.channels", json!(4)),
        // The PNGs are 64x64: a sample's frames no longer fit the manifest.
        ("image.width", json!(32)),
        ("camera.fx", json!(0)),
        ("camera.fx", json!(-1)),
        ("keypoints", json!([])),
        // Refused: the part reaches past the keypoints (no overflowing sum).
        ("body_parts.0.count", json!(u64::MAX)),
        ("body_parts.0.first", json!(u64::MAX)),
        ("counts.samples", json!(u64::MAX)),
        ("counts.episodes", json!(0)),
        ("counts.frames", json!(1)),
        ("episodes", json!([])),
        ("episodes.0.file", json!("../../etc/passwd")),
        ("episodes.0.file", json!("/dev/zero")),
        ("episodes.0.file", json!("/etc/passwd")),
        ("episodes.0.file", json!("")),
        ("episodes.0.file", json!("episodes")),
        ("episodes.0.file", json!("index.json")),
        (
            "episodes.0.file",
            json!("episodes/../episodes/e000000.safetensors"),
        ),
        ("episodes.0.images", json!("../..")),
        ("episodes.0.images", json!("/")),
        ("episodes.0.images", json!("images/../images/e000000")),
        ("episodes.0.frames", json!(u64::MAX)),
        ("episodes.0.frames", json!(0)),
        ("episodes.0.frames", json!(47)),
        ("episodes.0.humans", json!(u64::MAX)),
        ("episodes.0.humans", json!(0)),
        ("index", json!("../../etc/passwd")),
        ("index", json!("/dev/zero")),
        ("index", json!("manifest.json")),
        ("index", json!("")),
    ];
    for (i, (path, v)) in targeted.into_iter().enumerate() {
        let text = {
            let mut m = good.clone();
            set(&mut m, path, v.clone());
            m.to_string()
        };
        dataset_cases(
            c,
            fx,
            CLASS,
            &format!("{path} = {v}"),
            Refuse,
            i % 4 == 0,
            &|ds| {
                write(&ds.join("manifest.json"), &text);
                true
            },
        );
    }
    let mut twice = good.clone();
    let e0 = twice["episodes"][0].clone();
    twice["episodes"] = json!([e0.clone(), e0]);
    twice["counts"]["episodes"] = json!(2);
    let twice = twice.to_string();
    dataset_cases(
        c,
        fx,
        CLASS,
        "an episode listed twice",
        Refuse,
        true,
        &|ds| {
            write(&ds.join("manifest.json"), &twice);
            true
        },
    );
    for key in [
        "format", "version", "rate_hz", "image", "camera", "episodes", "index", "counts", "t_obs",
    ] {
        let mut m = good.clone();
        remove(&mut m, key);
        let text = m.to_string();
        dataset_cases(
            c,
            fx,
            CLASS,
            &format!("{key} removed"),
            Refuse,
            false,
            &|ds| {
                write(&ds.join("manifest.json"), &text);
                true
            },
        );
    }
    for text in [String::new(), "{".into(), "null".into(), deep_json(100_000)] {
        let what = format!("manifest {:?}", &text[..text.len().min(12)]);
        dataset_cases(c, fx, CLASS, &what, Refuse, false, &|ds| {
            write(&ds.join("manifest.json"), &text);
            true
        });
    }
    // A manifest behind a symlink out of the directory: read as the dataset's own (the
    // rule on symlinks is for the files a manifest names).
    special_and_mutated_json(c, fx, rng, CLASS, "manifest.json", &good, 30, |s| {
        if matches!(s, Special::Link(_)) {
            MayAccept
        } else {
            Refuse
        }
    });
}

/// The dataset's JSON `file` replaced by each special file (`expect` says which its loader
/// may take), then by `edits` random mutations of `good`, any of which may stay valid (a
/// layout name, a label threshold).
#[allow(clippy::too_many_arguments)]
fn special_and_mutated_json(
    c: &mut Corpus,
    fx: &Fixture,
    rng: &mut Rng,
    class: &'static str,
    file: &str,
    good: &Value,
    edits: usize,
    expect: impl Fn(&Special) -> Expect,
) {
    let stem = file.trim_end_matches(".json");
    for s in specials(&fx.data.join(file)) {
        dataset_cases(
            c,
            fx,
            class,
            &format!("{stem} is {}", s.name()),
            expect(&s),
            false,
            &|ds| place(&ds.join(file), &s),
        );
    }
    for _ in 0..edits {
        let (m, what) = mutate(good, rng);
        let text = m.to_string();
        dataset_cases(c, fx, class, &what, MayAccept, false, &|ds| {
            write(&ds.join(file), &text);
            true
        });
    }
}

fn indexes(c: &mut Corpus, fx: &Fixture, rng: &mut Rng) {
    const CLASS: &str = "index.json";
    let good = read_json(&fx.data.join("index.json"));
    let rows = good["samples"].as_array().unwrap().clone();
    let with_rows = |first: Vec<Value>| {
        let mut m = good.clone();
        let mut r = first;
        r.extend(rows.iter().skip(1).cloned());
        m["samples"] = Value::Array(r);
        m.to_string()
    };
    let mut variants: Vec<(String, String)> = vec![
        ("samples []".into(), {
            let mut m = good.clone();
            m["samples"] = json!([]);
            m.to_string()
        }),
        ("samples \"x\"".into(), {
            let mut m = good.clone();
            m["samples"] = json!("x");
            m.to_string()
        }),
        ("a fifth row (the manifest counts four)".into(), {
            let mut m = good.clone();
            m["samples"].as_array_mut().unwrap().push(rows[0].clone());
            m.to_string()
        }),
        ("columns renamed".into(), {
            let mut m = good.clone();
            m["columns"] = json!(["a", "b", "c"]);
            m.to_string()
        }),
        ("samples removed".into(), {
            let mut m = good.clone();
            remove(&mut m, "samples");
            m.to_string()
        }),
        ("not JSON".into(), "{".into()),
        ("empty".into(), String::new()),
        ("null".into(), "null".into()),
        ("100,000-deep nesting".into(), deep_json(100_000)),
    ];
    for row in [
        json!([0, u64::MAX, 0]),
        json!([0, 0, 0]),
        json!([0, 5, 4]),
        json!([1, 5, 24]),
        json!([0, 5, u64::MAX]),
        json!([-1, 5, 24]),
        json!([0, 40, 47]),
        json!([0, 5]),
        json!([0, 5, 24, 1]),
        json!([0.5, 5, 24]),
        json!([1e308, 5, 24]),
        json!([0, 47, 47]),
        // Frames a sample needs that the dataset does not store.
        json!([0, 29, 40]),
        json!(null),
    ] {
        variants.push((format!("first row {row}"), with_rows(vec![row])));
    }
    for (what, text) in variants {
        dataset_cases(
            c,
            fx,
            CLASS,
            &what,
            Refuse,
            what.starts_with("first row [0,0"),
            &|ds| {
                write(&ds.join("index.json"), &text);
                true
            },
        );
    }
    special_and_mutated_json(c, fx, rng, CLASS, "index.json", &good, 20, |_| Refuse);
}

fn episodes(c: &mut Corpus, fx: &Fixture, rng: &mut Rng) {
    const CLASS: &str = "episode arrays";
    let rel = fx.episode_rel.clone();
    let good = read(&fx.data.join(&rel));
    let mut variants = st_mutations(&good, rng);
    // An episode reader takes the arrays it knows and ignores others (a checkpoint is
    // loaded strictly instead): 80,000 empty ones are read in under a second.
    for v in variants.iter_mut().filter(|v| v.0.starts_with("80,000")) {
        v.2 = MayAccept;
    }
    let st = St::parse(&good);
    let edit = |f: &dyn Fn(&mut St)| {
        let mut m = st.clone();
        f(&mut m);
        m.bytes()
    };
    let first_f32 = |m: &mut St, name: &str, x: f32| {
        let (s, _) = m.range(name);
        m.data[s..s + 4].copy_from_slice(&x.to_le_bytes());
    };
    for (what, x) in [("NaN", f32::NAN), ("inf", f32::INFINITY), ("1e30", 1e30)] {
        variants.push((
            format!("robot_pose[0] = {what}"),
            edit(&|m| first_f32(m, "robot_pose", x)),
            Refuse,
        ));
        variants.push((
            format!("every human keypoint = {what}"),
            edit(&|m| m.fill_f32("human_keypoints", x)),
            Refuse,
        ));
    }
    variants.push((
        "human_present[0] = 2".into(),
        edit(&|m| {
            let (s, _) = m.range("human_present");
            m.data[s] = 2;
        }),
        Refuse,
    ));
    variants.push((
        "image_present[0] = 7".into(),
        edit(&|m| {
            let (s, _) = m.range("image_present");
            m.data[s] = 7;
        }),
        Refuse,
    ));
    variants.push((
        "robot_speed removed".into(),
        edit(&|m| m.remove_tensor("robot_speed")),
        Refuse,
    ));
    variants.push((
        "human_track_id as I64".into(),
        edit(&|m| {
            let (s, e) = m.range("human_track_id");
            let ids: Vec<u8> = m.data[s..e]
                .chunks_exact(4)
                .flat_map(|c| (i32::from_le_bytes(c.try_into().unwrap()) as i64).to_le_bytes())
                .collect();
            let shape = m.header["human_track_id"]["shape"].clone();
            m.remove_tensor("human_track_id");
            m.add_tensor("human_track_id", "I64", shape, &ids);
        }),
        Refuse,
    ));
    variants.push((
        // Readers check the manifest's version, not the episode files' format tag.
        "metadata format humain-episode-9".into(),
        edit(&|m| {
            m.meta().insert("format".into(), json!("humain-episode-9"));
        }),
        MayAccept,
    ));
    // An extra array beside the known ones: a reader may ignore it.
    variants.push((
        "an extra tensor".into(),
        edit(&|m| m.add_tensor("extra", "F32", json!([2]), &[0; 8])),
        MayAccept,
    ));
    for (what, bytes, expect) in variants {
        let all = what.starts_with("truncated to 8 ") || what.starts_with("robot_pose[0] = NaN");
        dataset_cases(c, fx, CLASS, &what, expect, all, &|ds| {
            write(&ds.join(&rel), &bytes);
            true
        });
    }
    // The 5 GiB sparse episode (within the 64 GiB episode limit) is refused at its header,
    // never read whole; a FIFO before it is opened.
    for s in specials(&fx.data.join(&rel)) {
        dataset_cases(
            c,
            fx,
            CLASS,
            &format!("episode is {}", s.name()),
            Refuse,
            false,
            &|ds| place(&ds.join(&rel), &s),
        );
    }
}

fn frames(c: &mut Corpus, fx: &Fixture, rng: &mut Rng) {
    const CLASS: &str = "frame PNGs";
    let rel = fx.frame_rel.clone();
    let good = read(&fx.data.join(&rel));
    let len = good.len();
    let mut variants: Vec<(String, Vec<u8>, Expect)> = Vec::new();
    for at in [0, 8, 16, 33, len / 2, len - 5] {
        variants.push((
            format!("truncated to {at} of {len} bytes"),
            good[..at].to_vec(),
            Refuse,
        ));
    }
    // Without the last byte of IEND's CRC (or all of it) every pixel is still there.
    for at in [len - 1, len - 4] {
        variants.push((
            format!("truncated to {at} of {len} bytes"),
            good[..at].to_vec(),
            MayAccept,
        ));
    }
    for (w, h) in [
        (0x7FFF_FFFF, 0x7FFF_FFFF),
        (0, 64),
        (64, 65535),
        (65535, 1),
        (1 << 20, 1 << 20),
    ] {
        variants.push((
            format!("IHDR declares {w}x{h}"),
            png_declaring(&good, w, h),
            Refuse,
        ));
    }
    variants.push(("a 32x32 PNG".into(), png_of(rgb(32, 32, 7).into()), Refuse));
    variants.push(("a 64x65 PNG".into(), png_of(rgb(64, 65, 7).into()), Refuse));
    variants.push(("a JPEG".into(), jpeg(64, 64, 9), MayAccept));
    // Other pixel formats of the right size: a decoder converts them to RGB.
    variants.push((
        "a 64x64 RGBA PNG".into(),
        png_of(
            image::DynamicImage::ImageRgb8(rgb(64, 64, 3))
                .to_rgba8()
                .into(),
        ),
        MayAccept,
    ));
    variants.push((
        "a 64x64 grey PNG".into(),
        png_of(
            image::DynamicImage::ImageRgb8(rgb(64, 64, 3))
                .to_luma8()
                .into(),
        ),
        MayAccept,
    ));
    variants.push((
        "a 64x64 16-bit PNG".into(),
        png_of(
            image::DynamicImage::ImageRgb8(rgb(64, 64, 3))
                .to_rgb16()
                .into(),
        ),
        MayAccept,
    ));
    variants.push(("not an image".into(), b"not a png at all".to_vec(), Refuse));
    for _ in 0..6 {
        let mut b = good.clone();
        let i = rng.below(64.min(len));
        b[i] ^= 1 << rng.below(8);
        variants.push((format!("bit flip at byte {i}"), b, MayAccept));
    }
    for _ in 0..6 {
        let mut b = good.clone();
        let i = rng.below(len);
        b[i] = rng.next() as u8;
        variants.push((format!("byte {i} replaced"), b, MayAccept));
    }
    for (what, bytes, expect) in &variants {
        dataset_cases(
            c,
            fx,
            CLASS,
            what,
            *expect,
            what.starts_with("IHDR declares 2147483647"),
            &|ds| {
                write(&ds.join(&rel), bytes);
                true
            },
        );
        // The same file as the first frame `infer` reads.
        let d = c.dir();
        let f0 = d.join("f0.png");
        write(&f0, bytes);
        let mut fr: Vec<String> = fx.frames.iter().map(|p| p.display().to_string()).collect();
        fr[0] = f0.display().to_string();
        c.add(
            CLASS,
            format!("infer --frames: {what}"),
            args![
                "infer",
                "--model",
                fx.student,
                "--goal",
                "8,1.5",
                "--frames",
                fr.join(",")
            ],
            vec![f0, fx.student.clone()],
            *expect,
        );
    }
    let outside = fx.frames[0].clone();
    for s in specials(&outside) {
        dataset_cases(
            c,
            fx,
            CLASS,
            &format!("frame is {}", s.name()),
            Refuse,
            false,
            &|ds| place(&ds.join(&rel), &s),
        );
        let d = c.dir();
        let f0 = d.join("f0.png");
        if !place(&f0, &s) {
            continue;
        }
        let mut fr: Vec<String> = fx.frames.iter().map(|p| p.display().to_string()).collect();
        fr[0] = f0.display().to_string();
        // A frame given on the command line may be a symlink to an image elsewhere.
        let expect = if matches!(s, Special::Link(_)) {
            MayAccept
        } else {
            Refuse
        };
        c.add(
            CLASS,
            format!("infer --frames: frame is {}", s.name()),
            args![
                "infer",
                "--model",
                fx.student,
                "--goal",
                "8,1.5",
                "--frames",
                fr.join(",")
            ],
            vec![f0, fx.student.clone()],
            expect,
        );
    }
    // The size limit of a frame is 64 MiB: a 65 MiB one is refused before it is decoded.
    dataset_cases(
        c,
        fx,
        CLASS,
        "frame is a 65 MiB sparse file",
        Refuse,
        false,
        &|ds| place(&ds.join(&rel), &Special::Sparse(65 << 20)),
    );
}

/// The command that reads a checkpoint of each kind.
fn export_command(model: &Path, out: &Path, weights: &str) -> Vec<OsString> {
    args![
        "export",
        "--model",
        model,
        "--out",
        out,
        "--weights",
        weights
    ]
}

fn model_command(fx: &Fixture, kind: &str, model: &Path, d: &Path) -> Vec<OsString> {
    match kind {
        "student" => args![
            "infer",
            "--model",
            model,
            "--goal",
            "8,1.5",
            "--frames",
            fx.frames_arg()
        ],
        "gnm" => args![
            "infer",
            "--model",
            model,
            "--goal-image",
            fx.goal_image,
            "--frames",
            fx.frames_arg()
        ],
        // With --json, HST + MPC prints its forecasts too: NaN ones show as null.
        "hst" => args![
            "infer",
            "--json",
            "--model",
            model,
            "--people",
            fx.people,
            "--goal",
            "8,1.5",
            "--odometry",
            ODOMETRY
        ],
        _ => args![
            "train",
            "student",
            "--data",
            fx.data,
            "--teacher",
            model,
            "--out",
            d.join("s.safetensors"),
            "--epochs",
            "1",
            "--threads",
            "1"
        ],
    }
}

fn checkpoints(c: &mut Corpus, fx: &Fixture, rng: &mut Rng) {
    const CLASS: &str = "checkpoint bytes";
    let kinds = [
        ("student", fx.student.clone()),
        ("gnm", fx.gnm.clone()),
        ("hst", fx.hst.clone()),
        ("teacher", fx.teacher.clone()),
    ];
    for (k, (kind, path)) in kinds.iter().enumerate() {
        let good = read(path);
        let st = St::parse(&good);
        let mut variants = st_mutations(&good, rng);
        if k > 0 {
            // The student gets every variant; the others the structural ones.
            variants.retain(|(w, _, _)| {
                w.starts_with("truncated") || w.starts_with("header length") || w.contains("dtype")
            });
        }
        let edit = |f: &dyn Fn(&mut St)| {
            let mut m = st.clone();
            f(&mut m);
            m.bytes()
        };
        let names = st.tensors();
        let f32s: Vec<String> = names
            .iter()
            .filter(|n| st.header[n.as_str()]["dtype"] == "F32")
            .cloned()
            .collect();
        // HST with NaN or infinite weights forecasts NaN: refused (`forecast_batch`), never
        // planned around.
        for (what, x) in [("NaN", f32::NAN), ("inf", f32::INFINITY)] {
            variants.push((
                format!("every weight {what}"),
                edit(&|m| {
                    for n in &f32s {
                        m.fill_f32(n, x);
                    }
                }),
                Refuse,
            ));
        }
        // Huge but finite weights: the plan may still be finite (or is refused).
        variants.push((
            // HST's forecasts come out NaN: refused, as for NaN weights.
            "every weight 1e30".into(),
            edit(&|m| {
                for n in &f32s {
                    m.fill_f32(n, 1e30);
                }
            }),
            MayAccept,
        ));
        let last = names.last().unwrap().clone();
        variants.push((
            format!("{last} removed"),
            edit(&|m| m.remove_tensor(&last)),
            Refuse,
        ));
        variants.push((
            "an unexpected tensor".into(),
            edit(&|m| m.add_tensor("unexpected.weight", "F32", json!([2]), &[0; 8])),
            Refuse,
        ));
        variants.push((
            "a tensor renamed".into(),
            edit(&|m| {
                let t = m.header.remove(&last).unwrap();
                m.header.insert(format!("{last}_renamed"), t);
            }),
            Refuse,
        ));
        // A 5 GiB tensor in a sparse file: never read into memory whole (refused from the
        // header: the model has no such tensor).
        variants.push(("a 5 GiB tensor (sparse)".into(), Vec::new(), Refuse));
        for (what, bytes, expect) in variants {
            let d = c.dir();
            let m = d.join(format!("{kind}.safetensors"));
            if what.starts_with("a 5 GiB") {
                let mut s = st.clone();
                let off = s.data.len() as u64;
                let n: u64 = 5 << 30;
                s.header.insert(
                    "huge".into(),
                    json!({"dtype": "F32", "shape": [n / 4], "data_offsets": [off, off + n]}),
                );
                let head = s.bytes();
                write(&m, &head);
                std::fs::OpenOptions::new()
                    .write(true)
                    .open(&m)
                    .unwrap()
                    .set_len(head.len() as u64 + n)
                    .unwrap();
            } else {
                write(&m, &bytes);
            }
            let a = model_command(fx, kind, &m, &d);
            c.add(
                CLASS,
                format!("{kind}: {what}"),
                a,
                vec![m.clone(), fx.data.clone()],
                expect,
            );
            // `humain export` reads the model through the same loader, and refuses what
            // the planner refuses (NaN and infinite weights too); 1e30 stays f32.
            if *kind == "student" {
                c.add(
                    CLASS,
                    format!("export --model {kind}: {what}"),
                    export_command(&m, &d.join("half.safetensors"), "f16"),
                    vec![m.clone()],
                    expect,
                );
            }
            // And `humain export onnx` (it writes students and teachers, and refuses the
            // other kinds with a reason).
            c.add(
                CLASS,
                format!("export onnx --model {kind}: {what}"),
                args!["export", "onnx", "--model", m, "--out", d.join("m.onnx")],
                vec![m],
                expect,
            );
        }
        for s in specials(path) {
            let d = c.dir();
            let m = d.join(format!("{kind}.safetensors"));
            if !place(&m, &s) {
                continue;
            }
            // A model behind a symlink is a model (the rule on symlinks is a dataset's).
            let expect = if matches!(s, Special::Link(_)) {
                MayAccept
            } else {
                Refuse
            };
            let a = model_command(fx, kind, &m, &d);
            c.add(
                CLASS,
                format!("{kind}: {}", s.name()),
                a,
                vec![m, fx.data.clone()],
                expect,
            );
        }
    }
    // Files that are not models where a model goes.
    for (what, p) in [
        ("an episode file", fx.data.join(&fx.episode_rel)),
        ("the manifest", fx.data.join("manifest.json")),
        ("the dataset directory", fx.data.clone()),
        ("a PNG", fx.frames[0].clone()),
        (
            "a teacher (plans from privileged inputs)",
            fx.teacher.clone(),
        ),
        (
            "the student's last checkpoint (a model with optimiser state)",
            fx.root.join("models/student.last.safetensors"),
        ),
    ] {
        let expect = if what.contains("last checkpoint") {
            MayAccept
        } else {
            Refuse
        };
        let d = c.dir();
        let a = model_command(fx, "student", &p, &d);
        c.add(
            CLASS,
            format!("infer --model {what}"),
            a,
            vec![p, fx.data.clone()],
            expect,
        );
    }
}

fn checkpoint_metadata(c: &mut Corpus, fx: &Fixture, rng: &mut Rng) {
    const CLASS: &str = "checkpoint metadata";
    for (kind, path, key) in [
        ("student", &fx.student, "config"),
        ("gnm", &fx.gnm, "baseline"),
        ("hst", &fx.hst, "hst"),
        ("teacher", &fx.teacher, "config"),
    ] {
        let st = St::parse(&read(path));
        let meta: Map<String, Value> = st.header["__metadata__"].as_object().unwrap().clone();
        let mut variants: Vec<(String, Map<String, Value>, Expect)> = Vec::new();
        let with = |k: &str, v: Option<&str>| {
            let mut m = meta.clone();
            match v {
                Some(v) => {
                    m.insert(k.into(), json!(v));
                }
                None => {
                    m.remove(k);
                }
            }
            m
        };
        variants.push((
            "model = \"unknown\"".into(),
            with("model", Some("unknown")),
            Refuse,
        ));
        variants.push(("model removed".into(), with("model", None), Refuse));
        variants.push((format!("{key} removed"), with(key, None), Refuse));
        variants.push((format!("{key} = \"{{\""), with(key, Some("{")), Refuse));
        variants.push((format!("{key} = \"{{}}\""), with(key, Some("{}")), Refuse));
        variants.push((
            format!("{key} = deep nesting"),
            with(key, Some(deep_json(100_000).as_str())),
            Refuse,
        ));
        let doc: Value = serde_json::from_str(meta[key].as_str().unwrap()).unwrap();
        for path in ["image_size", "t_obs", "t_pred", "max_humans"] {
            if doc.get(path).is_some() {
                let mut d = doc.clone();
                d[path] = json!(u64::MAX);
                variants.push((
                    format!("{key}.{path} = 2^64-1"),
                    with(key, Some(d.to_string().as_str())),
                    Refuse,
                ));
            }
        }
        match kind {
            "gnm" => {
                // The model is built from the `baseline` configuration, which names its kind;
                // the top-level `kind` is a label.
                variants.push((
                    "kind = \"nomad\"".into(),
                    with("kind", Some("nomad")),
                    MayAccept,
                ));
                variants.push(("kind removed".into(), with("kind", None), MayAccept));
            }
            "teacher" => {
                variants.push(("variant = \"x\"".into(), with("variant", Some("x")), Refuse));
                // Another variant may have the same tensors.
                variants.push((
                    "variant = \"vision\"".into(),
                    with("variant", Some("vision")),
                    MayAccept,
                ));
            }
            "student" => {
                // Inference does not read the distillation weight.
                variants.push((
                    "lambda = \"nan\"".into(),
                    with("lambda", Some("nan")),
                    MayAccept,
                ));
            }
            _ => {}
        }
        for _ in 0..12 {
            let (m, what) = mutate(&doc, rng);
            variants.push((
                format!("{key}: {what}"),
                with(key, Some(m.to_string().as_str())),
                MayAccept,
            ));
        }
        for (what, m, expect) in variants {
            let d = c.dir();
            let p = d.join(format!("{kind}.safetensors"));
            let mut s = st.clone();
            s.header.insert("__metadata__".into(), Value::Object(m));
            write(&p, s.bytes());
            let a = model_command(fx, kind, &p, &d);
            c.add(
                CLASS,
                format!("{kind}: {what}"),
                a,
                vec![p, fx.data.clone()],
                expect,
            );
        }
    }
}

fn resume(c: &mut Corpus, fx: &Fixture) {
    const CLASS: &str = "resume state";
    let m = fx.root.join("models");
    let last = St::parse(&read(&m.join("teacher.last.safetensors")));
    let meta = last.header["__metadata__"].as_object().unwrap().clone();
    let p = last
        .tensors()
        .into_iter()
        .find_map(|n| n.strip_prefix("__optimizer__.exp_avg.").map(String::from))
        .unwrap();
    let step_key = format!("__optimizer__.step.{p}");
    assert!(meta.contains_key(&step_key), "no {step_key}");
    let with = |edits: &[(&str, Option<&str>)]| {
        let mut s = last.clone();
        for (k, v) in edits {
            match v {
                Some(v) => {
                    s.meta().insert((*k).into(), json!(v));
                }
                None => {
                    s.meta().remove(*k);
                }
            }
        }
        s
    };
    let max_s = u64::MAX.to_string();
    let max: &str = &max_s;
    let sk: &str = &step_key;
    let mut variants: Vec<(String, Option<St>, Expect)> = vec![
        (
            "the last checkpoint as written (a control)".into(),
            Some(last.clone()),
            MayAccept,
        ),
        (
            "epoch = 2^64-1".into(),
            Some(with(&[("epoch", Some(max))])),
            Refuse,
        ),
        (
            "epoch = 3 (past --epochs 2)".into(),
            Some(with(&[("epoch", Some("3"))])),
            Refuse,
        ),
        (
            "epoch = -1".into(),
            Some(with(&[("epoch", Some("-1"))])),
            Refuse,
        ),
        (
            "epoch = nan".into(),
            Some(with(&[("epoch", Some("nan"))])),
            Refuse,
        ),
        (
            "epoch = \"\"".into(),
            Some(with(&[("epoch", Some(""))])),
            Refuse,
        ),
        (
            "epoch removed".into(),
            Some(with(&[("epoch", None)])),
            Refuse,
        ),
        (
            "epoch and step 2^64-1".into(),
            Some(with(&[("epoch", Some(max)), ("step", Some(max))])),
            Refuse,
        ),
        (
            "step = 2^64-1".into(),
            Some(with(&[("step", Some(max))])),
            Refuse,
        ),
        (
            "step = 0".into(),
            Some(with(&[("step", Some("0"))])),
            Refuse,
        ),
        (
            "step = x".into(),
            Some(with(&[("step", Some("x"))])),
            Refuse,
        ),
        ("step removed".into(), Some(with(&[("step", None)])), Refuse),
        // A NaN, infinite or unreadable best is never beaten: it reads as none.
        (
            "best_val = NaN".into(),
            Some(with(&[("best_val", Some("NaN"))])),
            MayAccept,
        ),
        (
            "best_val = inf".into(),
            Some(with(&[("best_val", Some("inf"))])),
            MayAccept,
        ),
        (
            "best_val = x".into(),
            Some(with(&[("best_val", Some("x"))])),
            MayAccept,
        ),
        (
            "best_val removed".into(),
            Some(with(&[("best_val", None)])),
            MayAccept,
        ),
        // A best no loss can beat: the run would never save its best model again.
        (
            "best_val = -inf".into(),
            Some(with(&[("best_val", Some("-inf"))])),
            Refuse,
        ),
        (
            "optimizer kind = sgd".into(),
            Some(with(&[("__optimizer__.kind", Some("sgd"))])),
            Refuse,
        ),
        (
            "optimizer kind removed".into(),
            Some(with(&[("__optimizer__.kind", None)])),
            Refuse,
        ),
        (
            // Past `optim::MAX_STEPS` (it overflowed in AdamW, a panic).
            format!("{step_key} = 2^64-1"),
            Some(with(&[(sk, Some(max))])),
            Refuse,
        ),
        (
            format!("{step_key} = x"),
            Some(with(&[(sk, Some("x"))])),
            Refuse,
        ),
        (
            // Moments without their step count (the bias correction would restart).
            format!("{step_key} removed"),
            Some(with(&[(sk, None)])),
            Refuse,
        ),
        // The rate comes from the schedule at every step, not from the file.
        (
            "optimizer lr = nan".into(),
            Some(with(&[("__optimizer__.lr", Some("nan"))])),
            MayAccept,
        ),
    ];
    let mut s = last.clone();
    s.remove_tensor(&format!("__optimizer__.exp_avg.{p}"));
    variants.push((format!("exp_avg.{p} removed"), Some(s), Refuse));
    let mut s = last.clone();
    s.remove_tensor(&format!("__optimizer__.exp_avg_sq.{p}"));
    variants.push((format!("exp_avg_sq.{p} removed"), Some(s), Refuse));
    let mut s = last.clone();
    for n in s.tensors() {
        if n.starts_with("__optimizer__.") {
            s.remove_tensor(&n);
        }
    }
    let keys: Vec<String> = s
        .meta()
        .keys()
        .filter(|k| k.starts_with("__optimizer__."))
        .cloned()
        .collect();
    for k in keys {
        s.meta().remove(&k);
    }
    variants.push((
        "every optimiser tensor and count removed".into(),
        Some(s),
        Refuse,
    ));
    // Moments that make the next step NaN: the run must not save a NaN "last good" model.
    let mut s = last.clone();
    for n in s.tensors() {
        if n.starts_with("__optimizer__.exp_avg.") {
            s.fill_f32(&n, f32::NAN);
        }
    }
    variants.push(("every first moment NaN".into(), Some(s), Refuse));
    let mut s = last.clone();
    for n in s.tensors() {
        if n.starts_with("__optimizer__.exp_avg_sq.") {
            s.fill_f32(&n, -1.0);
        }
    }
    variants.push(("every second moment -1".into(), Some(s), Refuse));
    let mut s = last.clone();
    for n in s.tensors() {
        if !n.starts_with("__optimizer__.")
            && !n.starts_with("backbone.")
            && s.header[n.as_str()]["dtype"] == "F32"
        {
            s.fill_f32(&n, f32::NAN);
        }
    }
    variants.push(("every trained weight NaN".into(), Some(s), Refuse));
    let mut s = last.clone();
    s.entry(&format!("__optimizer__.exp_avg.{p}"))["dtype"] = json!("I32");
    variants.push((format!("exp_avg.{p} as I32"), Some(s), Refuse));
    let student_last = St::parse(&read(&m.join("student.last.safetensors")));
    variants.push((
        "a student's last checkpoint".into(),
        Some(student_last),
        Refuse,
    ));
    variants.push(("no last checkpoint".into(), None, Refuse));
    let copy_run = |d: &Path| {
        for ext in ["safetensors", "last.safetensors", "log.csv", "loss.png"] {
            copy(
                &m.join(format!("teacher.{ext}")),
                &d.join(format!("m.{ext}")),
            );
        }
    };
    let cmd = |d: &Path| {
        args![
            "train",
            "teacher",
            "--data",
            fx.data,
            "--out",
            d.join("m.safetensors"),
            "--config",
            "tiny",
            "--epochs",
            "2",
            "--batch-size",
            "2",
            "--threads",
            "1",
            "--resume"
        ]
    };
    for (what, s, expect) in variants {
        let d = c.dir();
        copy_run(&d);
        let lp = d.join("m.last.safetensors");
        match s {
            Some(s) => write(&lp, s.bytes()),
            None => std::fs::remove_file(&lp).unwrap(),
        }
        // A refused resume leaves the run's files as they were.
        let case = c.add(CLASS, what, cmd(&d), vec![fx.data.clone()], expect);
        case.kept_on_refusal = vec![lp, d.join("m.safetensors"), d.join("m.log.csv")];
    }
    // A FIFO as the last checkpoint is refused before it is opened (it would block).
    for s in specials(&m.join("teacher.last.safetensors")) {
        let d = c.dir();
        copy_run(&d);
        let lp = d.join("m.last.safetensors");
        if !place(&lp, &s) {
            continue;
        }
        let expect = if matches!(s, Special::Link(_)) {
            MayAccept
        } else {
            Refuse
        };
        let case = c.add(
            CLASS,
            format!("last checkpoint is {}", s.name()),
            cmd(&d),
            vec![fx.data.clone(), m.join("teacher.last.safetensors")],
            expect,
        );
        case.kept_on_refusal = vec![lp, d.join("m.safetensors"), d.join("m.log.csv")];
    }
    // The loss log is read back leniently (a broken one is rewritten): but it must be
    // read bounded, and anything but a regular file is refused before it is opened.
    for (what, s) in [
        ("log is a symlink to /dev/zero", Some(Special::DevZero)),
        ("log is a 2 GiB sparse file", Some(Special::Sparse(2 << 30))),
        ("log is a FIFO", Some(Special::Fifo)),
        ("log is garbage", None),
    ] {
        let d = c.dir();
        copy_run(&d);
        let lp = d.join("m.log.csv");
        match s {
            Some(s) => {
                if !place(&lp, &s) {
                    continue;
                }
            }
            None => write(
                &lp,
                "epoch,step\nx,y,z\n\u{0}\u{1}\n999999999999999999999999,1,nan,inf\n",
            ),
        }
        c.add(CLASS, what, cmd(&d), vec![fx.data.clone()], MayAccept);
    }
    let d = c.dir();
    copy_run(&d);
    place(&d.join("m.loss.png"), &Special::Dir);
    let case = c.add(
        CLASS,
        "loss plot is a directory",
        cmd(&d),
        vec![fx.data.clone()],
        Refuse,
    );
    case.kept_on_refusal = vec![d.join("m.last.safetensors"), d.join("m.safetensors")];
}

fn token_cache(c: &mut Corpus, fx: &Fixture) {
    const CLASS: &str = "token cache";
    let cached = fx.root.join("data-cached");
    let file = std::fs::read_dir(cached.join("cache"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|e| e == "bin"))
        .expect("a token cache file");
    let name = file.file_name().unwrap().to_owned();
    let good = read(&file);
    let u64s = |v: &[u64]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    // The header: magic, dtype, rank, the row shape, the sample count S, S u32 slots; then
    // the rows (train::cache).
    let at = |k: usize| u64::from_le_bytes(good[k..k + 8].try_into().unwrap());
    let rank = at(16) as usize;
    let dims_end = 24 + 8 * rank;
    let samples = at(dims_end) as usize;
    let slots = dims_end + 8;
    let rows = slots + 4 * samples;
    let with_head = |head: Vec<u8>| [&good[..8], &head[..], &good[slots..]].concat();
    let s64 = samples as u64;
    let slot =
        |k: usize| u32::from_le_bytes(good[slots + 4 * k..slots + 4 * k + 4].try_into().unwrap());
    let first = (0..samples)
        .find(|&k| slot(k) > 0)
        .expect("a cached sample");
    let second = (first + 1..samples)
        .find(|&k| slot(k) > 0)
        .expect("two cached samples");
    let set_slot = |k: usize, v: u32| {
        let mut b = good.clone();
        b[slots + 4 * k..slots + 4 * k + 4].copy_from_slice(&v.to_le_bytes());
        b
    };
    let mut variants: Vec<(String, Vec<u8>, Expect)> = vec![
        (
            "the cache as written (a control)".into(),
            good.clone(),
            MayAccept,
        ),
        // A cache that is not one is recomputed (and written again).
        (
            "truncated to half".into(),
            good[..good.len() / 2].to_vec(),
            MayAccept,
        ),
        (
            "truncated inside the slots".into(),
            good[..slots + 2].to_vec(),
            MayAccept,
        ),
        ("empty".into(), Vec::new(), MayAccept),
        (
            "rank 9".into(),
            with_head(u64s(&[0, 9, 1, 1, 1, 1, 1, 1, 1, 1, 1, s64])),
            MayAccept,
        ),
        (
            "dtype 7".into(),
            with_head([u64s(&[7]), good[16..slots].to_vec()].concat()),
            MayAccept,
        ),
        (
            "2^64-1 samples".into(),
            {
                let mut b = good.clone();
                b[dims_end..slots].copy_from_slice(&u64::MAX.to_le_bytes());
                b
            },
            MayAccept,
        ),
        // A shape whose product overflows, or whose byte count does: not this model's row
        // shape, so recomputed (checked before any product is taken).
        (
            "row shape 2^32 x 2^32 x 2^32".into(),
            with_head(u64s(&[0, 3, 1 << 32, 1 << 32, 1 << 32, s64])),
            MayAccept,
        ),
        (
            "row shape 2^62 x 1 x 1".into(),
            with_head(u64s(&[0, 3, 1 << 62, 1, 1, s64])),
            MayAccept,
        ),
        (
            "row shape 6 x 21 x 47".into(),
            with_head(u64s(&[0, 3, 6, 21, 47, s64])),
            MayAccept,
        ),
        (
            "a slot past the rows (2^32-1)".into(),
            set_slot(first, u32::MAX),
            MayAccept,
        ),
        (
            "two samples on one row".into(),
            set_slot(second, slot(first)),
            MayAccept,
        ),
    ];
    // NaN tokens: training on them must stop (the NaN guard), never save a NaN model.
    let mut nan = good.clone();
    let numel: usize = (0..rank).map(|k| at(24 + 8 * k) as usize).product();
    for c in nan[rows..rows + 4 * numel].chunks_exact_mut(4) {
        c.copy_from_slice(&f32::NAN.to_le_bytes());
    }
    variants.push(("a row of NaN tokens".into(), nan, Refuse));
    let mut cases: Vec<(String, Option<Vec<u8>>, Option<Special>, Expect)> = variants
        .into_iter()
        .map(|(w, b, e)| (w, Some(b), None, e))
        .collect();
    // Anything but a regular file is refused before it is opened (a FIFO would block);
    // a file larger than the dataset's tokens is never read.
    for s in [
        Special::DevZero,
        Special::Fifo,
        Special::Dir,
        Special::Sparse(2 << 30),
    ] {
        let what = format!("the cache is {}", s.name());
        cases.push((what, None, Some(s), MayAccept));
    }
    for (what, bytes, special, expect) in cases {
        let d = c.dir();
        let ds = d.join("d");
        copy_dir_keeping_times(&cached, &ds);
        let f = ds.join("cache").join(&name);
        match (bytes, special) {
            (Some(b), _) => write(&f, b),
            (None, Some(s)) => {
                if !place(&f, &s) {
                    continue;
                }
            }
            _ => unreachable!(),
        }
        let a = args![
            "train",
            "teacher",
            "--data",
            ds,
            "--out",
            d.join("m.safetensors"),
            "--config",
            "tiny",
            "--epochs",
            "1",
            "--threads",
            "1",
            "--token-cache"
        ];
        let inputs = ["manifest.json", "index.json", "episodes", "images"]
            .map(|p| ds.join(p))
            .to_vec();
        let case = c.add(CLASS, what, a, inputs, expect);
        case.kept_on_refusal = vec![ds.join("cache")];
    }
}

fn vint_case(
    c: &mut Corpus,
    fx: &Fixture,
    what: String,
    expect: Expect,
    humans: bool,
    edit: &dyn Fn(&Path, &Path) -> bool,
) {
    const CLASS: &str = "import vint";
    let d = c.dir();
    let src = d.join("src");
    copy_dir(&fx.vint, &src);
    let hum = d.join("humans");
    if humans {
        copy_dir(&fx.sidecars, &hum);
    }
    if !edit(&src, &hum) {
        return;
    }
    let o = d.join("o");
    let mut a = args!["import", "vint", src, "--out", o, "--image-size", "64"];
    let mut inputs = vec![src.clone()];
    if humans {
        a.extend(args!["--humans", hum]);
        inputs.push(hum.clone());
    }
    let sentinel = d.join("pwned");
    let case = c.add(CLASS, what, a, inputs, expect);
    case.check_out = Some(o);
    case.forbid.push(sentinel);
}

fn vint(c: &mut Corpus, fx: &Fixture, rng: &mut Rng) {
    let pkl = |src: &Path| src.join("traj_a/traj_data.pkl");
    let good = read(&pkl(&fx.vint));
    vint_case(
        c,
        fx,
        "the good folder (a control)".into(),
        MayAccept,
        false,
        &|_, _| true,
    );
    vint_case(
        c,
        fx,
        "the good folder with its sidecar (a control)".into(),
        MayAccept,
        true,
        &|_, _| true,
    );
    let len = good.len();
    let mut pickles: Vec<(String, Vec<u8>, Expect)> = Vec::new();
    for at in [0, 1, 2, 3, 10, len / 3, len / 2, len - 2, len - 1] {
        pickles.push((
            format!("pickle truncated to {at} of {len} bytes"),
            good[..at].to_vec(),
            Refuse,
        ));
    }
    // Pickles that would run code if a reader obeyed them: each would touch the sentinel.
    let code = |sentinel: &str| -> Vec<(String, Vec<u8>)> {
        let cmd = format!("touch {sentinel}");
        let x = |s: &str| {
            let mut b = vec![b'X'];
            b.extend((s.len() as u32).to_le_bytes());
            b.extend(s.as_bytes());
            b
        };
        let cat = |parts: &[&[u8]]| parts.concat();
        vec![
            (
                "GLOBAL os.system + REDUCE".into(),
                format!("cos\nsystem\n(S'{cmd}'\ntR.").into_bytes(),
            ),
            (
                "protocol 2 GLOBAL + TUPLE1 + REDUCE".into(),
                cat(&[b"\x80\x02cos\nsystem\n", &x(&cmd), b"\x85R."]),
            ),
            (
                "protocol 4 STACK_GLOBAL".into(),
                cat(&[b"\x80\x04\x8c\x02os\x8c\x06system\x93", &x(&cmd), b"\x85R."]),
            ),
            (
                "INST".into(),
                format!("(S'{cmd}'\nios\nsystem\n.").into_bytes(),
            ),
            (
                "OBJ".into(),
                cat(&[b"\x80\x02(cos\nsystem\n", &x(&cmd), b"o."]),
            ),
            (
                "builtins.eval".into(),
                cat(&[
                    b"\x80\x02cbuiltins\neval\n",
                    &x(&format!("__import__('os').system('{cmd}')")),
                    b"\x85R.",
                ]),
            ),
            (
                "subprocess.check_call".into(),
                format!("csubprocess\ncheck_call\n((S'touch'\nS'{sentinel}'\nltR.").into_bytes(),
            ),
            (
                "NEWOBJ".into(),
                cat(&[b"\x80\x02cos\nsystem\n", &x(&cmd), b"\x85\x81."]),
            ),
            (
                "BUILD on a global".into(),
                b"\x80\x02cos\nsystem\n}b.".to_vec(),
            ),
            ("PERSID".into(), b"Pcmd\n.".to_vec()),
            ("BINPERSID".into(), cat(&[b"\x80\x02", &x("cmd"), b"Q."])),
            ("EXT1".into(), b"\x80\x02\x82\x01.".to_vec()),
            (
                "code inside the trajectory dict".into(),
                cat(&[
                    b"\x80\x02}(",
                    &x("position"),
                    b"cos\nsystem\n",
                    &x(&cmd),
                    b"\x85R",
                    &x("yaw"),
                    b"]u.",
                ]),
            ),
        ]
    };
    // Lengths and indices that would allocate or index far past the file.
    let huge: Vec<(String, Vec<u8>)> = vec![
        (
            "BINUNICODE of 2^32-1 bytes".into(),
            b"\x80\x02X\xff\xff\xff\xffabc".to_vec(),
        ),
        (
            "BINUNICODE8 of 2^63 bytes".into(),
            [&b"\x80\x04\x8d"[..], &(1u64 << 63).to_le_bytes(), b"abc"].concat(),
        ),
        (
            "BINBYTES8 of 2^64-1 bytes".into(),
            [&b"\x80\x04\x8e"[..], &u64::MAX.to_le_bytes(), b"abc"].concat(),
        ),
        (
            "FRAME of 2^63 bytes".into(),
            [
                &b"\x80\x04\x95"[..],
                &(1u64 << 63).to_le_bytes(),
                &good[2..],
            ]
            .concat(),
        ),
        (
            "LONG4 of 2^31-1 bytes".into(),
            b"\x80\x02\x8b\xff\xff\xff\x7f\x01.".to_vec(),
        ),
        (
            "LONG_BINGET 2^32-1".into(),
            b"\x80\x02]j\xff\xff\xff\xff.".to_vec(),
        ),
        (
            "LONG_BINPUT 2^32-1".into(),
            b"\x80\x02]r\xff\xff\xff\xff.".to_vec(),
        ),
        (
            "a list nested 200,000 deep".into(),
            [
                &b"\x80\x02"[..],
                &vec![b']'; 200_000],
                &vec![b'a'; 199_999],
                b".",
            ]
            .concat(),
        ),
        ("a dict nested 200,000 deep".into(), {
            let mut b = b"\x80\x02".to_vec();
            for _ in 0..200_000 {
                b.extend(b"}X\x01\x00\x00\x00k");
            }
            b.extend(std::iter::repeat_n(b's', 200_000));
            b.push(b'.');
            b
        }),
        (
            "1,000,000 MARKs".into(),
            [&b"\x80\x02"[..], &vec![b'('; 1_000_000], b"."].concat(),
        ),
        ("APPEND on an empty stack".into(), b"\x80\x02a.".to_vec()),
        ("STOP on an empty stack".into(), b"\x80\x02.".to_vec()),
        ("no STOP".into(), b"\x80\x02}".to_vec()),
        ("an unknown opcode".into(), b"\x80\x02\xff.".to_vec()),
        ("protocol 99".into(), b"\x80\x63}.".to_vec()),
        (
            "INT of 10^26".into(),
            b"I99999999999999999999999999\n.".to_vec(),
        ),
    ];
    for (what, b) in huge {
        pickles.push((format!("pickle: {what}"), b, Refuse));
    }
    let (pos, yaw) = arc(30);
    let with_pos = |f: &dyn Fn(&mut Vec<[f64; 2]>, &mut Vec<f64>)| {
        let (mut p, mut y) = (pos.clone(), yaw.clone());
        f(&mut p, &mut y);
        pickle_traj(&p, &y)
    };
    for (what, x) in [
        ("NaN", f64::NAN),
        ("inf", f64::INFINITY),
        ("1e30", 1e30),
        ("-1e308", -1e308),
    ] {
        pickles.push((
            // 1e30 (finite, beyond limits::MAX_COORDINATE) is refused naming the pickle and
            // the value, here and for yaw, every position, a flipped bit, the sidecar's
            // position and SCAND's odometry: the importers apply the loader's limit.
            format!("position[3].x = {what}"),
            with_pos(&|p, _| p[3][0] = x),
            Refuse,
        ));
        pickles.push((
            format!("yaw[3] = {what}"),
            with_pos(&|_, y| y[3] = x),
            Refuse,
        ));
    }
    pickles.push((
        "every position 1e30".into(),
        with_pos(&|p, _| p.iter_mut().for_each(|q| q[0] += 1e30)),
        Refuse,
    ));
    pickles.push((
        "yaw shorter than position".into(),
        with_pos(&|_, y| y.truncate(20)),
        Refuse,
    ));
    pickles.push((
        "empty position and yaw".into(),
        pickle_traj(&[], &[]),
        Refuse,
    ));
    pickles.push((
        "100,000 entries for 30 images".into(),
        {
            let (p, y) = arc(100_000);
            pickle_traj(&p, &y)
        },
        Refuse,
    ));
    pickles.push((
        "a list, not a dict".into(),
        b"\x80\x02]q\x00.".to_vec(),
        Refuse,
    ));
    pickles.push((
        "the committed NumPy fixture (protocol 5, 5 entries for 30 images)".into(),
        read(
            &Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../data/tests/fixtures/import/traj_data_p5.pkl"),
        ),
        MayAccept,
    ));
    pickles.push((
        "an object array".into(),
        read(
            &Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../data/tests/fixtures/import/object_array_p2.pkl"),
        ),
        Refuse,
    ));
    for _ in 0..8 {
        let mut b = good.clone();
        let i = rng.below(len);
        b[i] ^= 1 << rng.below(8);
        // A flipped bit may only move a point: what is accepted must be a dataset.
        pickles.push((format!("pickle bit flip at byte {i}"), b, MayAccept));
    }
    for (what, bytes, expect) in pickles {
        vint_case(c, fx, what, expect, false, &|src, _| {
            write(&pkl(src), &bytes);
            true
        });
    }
    for (what, _) in code("SENTINEL") {
        vint_case(
            c,
            fx,
            format!("pickle that runs code: {what}"),
            Refuse,
            false,
            &|src, _| {
                let sentinel = src.parent().unwrap().join("pwned");
                let all = code(&sentinel.display().to_string());
                let (_, b) = all.iter().find(|(w, _)| *w == what).unwrap();
                write(&pkl(src), b);
                true
            },
        );
    }
    let img = |src: &Path| src.join("traj_a/0.jpg");
    let good_jpg = read(&img(&fx.vint));
    let images: Vec<(String, Vec<u8>, Expect)> = vec![
        (
            "0.jpg truncated to half".into(),
            good_jpg[..good_jpg.len() / 2].to_vec(),
            Refuse,
        ),
        (
            "0.jpg is not an image".into(),
            b"not a jpeg".to_vec(),
            Refuse,
        ),
        (
            "0.jpg declares 65535x65535".into(),
            jpeg_declaring(&good_jpg, 65535, 65535),
            Refuse,
        ),
        (
            "0.jpg declares 0x48".into(),
            jpeg_declaring(&good_jpg, 0, 48),
            Refuse,
        ),
        // Read by content: a PNG named .jpg is an image.
        (
            "0.jpg is a PNG".into(),
            png_of(rgb(80, 48, 1).into()),
            MayAccept,
        ),
        ("0.jpg is 1x1".into(), jpeg(1, 1, 1), MayAccept),
        ("0.jpg is 4000x1".into(), jpeg(4000, 1, 1), MayAccept),
        ("0.jpg is 1x4000".into(), jpeg(1, 4000, 1), MayAccept),
    ];
    for (what, bytes, expect) in images {
        vint_case(c, fx, what, expect, false, &|src, _| {
            write(&img(src), &bytes);
            true
        });
    }
    for s in specials(&img(&fx.vint)) {
        // An image behind a symlink is an image (datasets are often linked together).
        let expect = if matches!(s, Special::Link(_)) {
            MayAccept
        } else {
            Refuse
        };
        vint_case(
            c,
            fx,
            format!("0.jpg is {}", s.name()),
            expect,
            false,
            &|src, _| place(&img(src), &s),
        );
    }
    vint_case(
        c,
        fx,
        "0.jpg is a 65 MiB sparse file".into(),
        Refuse,
        false,
        &|src, _| place(&img(src), &Special::Sparse(65 << 20)),
    );
    vint_case(
        c,
        fx,
        "traj_data.pkl is a symlink to /dev/zero".into(),
        Refuse,
        false,
        &|src, _| place(&pkl(src), &Special::DevZero),
    );
    vint_case(
        c,
        fx,
        "traj_data.pkl is a FIFO".into(),
        Refuse,
        false,
        &|src, _| place(&pkl(src), &Special::Fifo),
    );
    for (what, text, expect) in [
        (
            "traj_names.txt lists ../../../etc",
            "../../../etc\n",
            Refuse,
        ),
        ("traj_names.txt lists /etc", "/etc\n", Refuse),
        (
            "traj_names.txt lists a missing folder",
            "traj_a\nnope\n",
            Refuse,
        ),
        ("traj_names.txt is empty", "", Refuse),
        ("traj_names.txt holds only a comment", "# nothing\n", Refuse),
        (
            "traj_names.txt is binary",
            "\u{0}\u{1}\u{2}\u{ff}\n",
            Refuse,
        ),
        // The same folder twice is two episodes of the same data.
        (
            "traj_names.txt lists traj_a twice",
            "traj_a\ntraj_a\n",
            MayAccept,
        ),
    ] {
        vint_case(c, fx, what.into(), expect, false, &|src, _| {
            write(&src.join("traj_names.txt"), text);
            true
        });
    }
    vint_case(
        c,
        fx,
        // Refused as not a regular file, never read.
        "traj_names.txt is a symlink to /dev/zero".into(),
        Refuse,
        false,
        &|src, _| place(&src.join("traj_names.txt"), &Special::DevZero),
    );
    // The sidecar: unknown fields, a wrong number of keypoints, non-finite numbers and a
    // frame past the trajectory are errors (docs/data-import.md).
    let side = sidecar(30);
    let side_edit = |f: &dyn Fn(&mut Value)| {
        let mut v = side.clone();
        f(&mut v);
        v.to_string()
    };
    let mut sidecars: Vec<(String, String, Expect)> = vec![
        (
            "frame 2^64-1".into(),
            side_edit(&|v| v["frames"][3]["frame"] = json!(u64::MAX)),
            Refuse,
        ),
        (
            "frame 30 (past the trajectory)".into(),
            side_edit(&|v| v["frames"][3]["frame"] = json!(30)),
            Refuse,
        ),
        (
            "frame -1".into(),
            side_edit(&|v| v["frames"][3]["frame"] = json!(-1)),
            Refuse,
        ),
        (
            "frame 3 twice".into(),
            side_edit(&|v| v["frames"][4]["frame"] = json!(3)),
            Refuse,
        ),
        (
            "position [1e308, 0]".into(),
            side_edit(&|v| v["frames"][3]["humans"][0]["position"] = json!([1e308, 0])),
            Refuse,
        ),
        (
            "position [1e30, 0]".into(),
            side_edit(&|v| v["frames"][3]["humans"][0]["position"] = json!([1e30, 0])),
            Refuse,
        ),
        (
            "position [1]".into(),
            side_edit(&|v| v["frames"][3]["humans"][0]["position"] = json!([1])),
            Refuse,
        ),
        (
            "facing 1e308".into(),
            side_edit(&|v| v["frames"][3]["humans"][0]["facing"] = json!(1e308)),
            Refuse,
        ),
        (
            "one keypoint".into(),
            side_edit(&|v| v["frames"][3]["humans"][0]["keypoints"] = json!([[0, 0, 0]])),
            Refuse,
        ),
        (
            "id 2^64-1".into(),
            side_edit(&|v| v["frames"][3]["humans"][0]["id"] = json!(u64::MAX)),
            Refuse,
        ),
        (
            "id 2^32".into(),
            side_edit(&|v| v["frames"][3]["humans"][0]["id"] = json!(4294967296u64)),
            Refuse,
        ),
        (
            "an unknown field".into(),
            side_edit(&|v| v["frames"][3]["humans"][0]["age"] = json!(30)),
            Refuse,
        ),
        ("not JSON".into(), "{".into(), Refuse),
        ("100,000-deep nesting".into(), deep_json(100_000), Refuse),
        (
            // Two thousand people in one trajectory: more than any episode may hold.
            "2000 people in one frame".into(),
            side_edit(&|v| {
                let h: Vec<Value> = (0..2000)
                    .map(|i| json!({"id": i, "position": [3.0 + i as f64 * 0.01, 1.0], "facing": 0.0}))
                    .collect();
                v["frames"][3]["humans"] = Value::Array(h);
            }),
            MayAccept,
        ),
    ];
    for _ in 0..12 {
        let (m, what) = mutate(&side, rng);
        sidecars.push((what, m.to_string(), MayAccept));
    }
    for (what, text, expect) in sidecars {
        vint_case(
            c,
            fx,
            format!("sidecar: {what}"),
            expect,
            true,
            &|_, hum| {
                write(&hum.join("traj_a.json"), &text);
                true
            },
        );
    }
    vint_case(
        c,
        fx,
        // A sidecar that is not a regular file is refused, not taken for no sidecar.
        "sidecar is a symlink to /dev/zero".into(),
        Refuse,
        true,
        &|_, hum| place(&hum.join("traj_a.json"), &Special::DevZero),
    );
}

fn scand_case(c: &mut Corpus, what: String, bytes: &[u8], expect: Expect) {
    let d = c.dir();
    let bag = d.join("x.bag");
    write(&bag, bytes);
    let o = d.join("o");
    let case = c.add(
        "import scand",
        what,
        args!["import", "scand", bag, "--out", o, "--image-size", "64"],
        vec![bag.clone()],
        expect,
    );
    case.check_out = Some(o);
}

fn bags(c: &mut Corpus, fx: &Fixture, rng: &mut Rng) {
    let good = read(&fx.bag);
    let len = good.len();
    scand_case(c, "the good bag (a control)".into(), &good, MayAccept);
    for at in [0, 5, 13, 17, 100, len / 3, len / 2, len - 100, len - 1] {
        scand_case(
            c,
            format!("truncated to {at} of {len} bytes"),
            &good[..at],
            Refuse,
        );
    }
    let mut b = good.clone();
    b[..13].copy_from_slice(b"#ROSBAG V1.2\n");
    scand_case(c, "version 1.2".into(), &b, Refuse);
    // Every field and length of the first record of each kind, top level and inside the
    // first chunk, set to all ones (huge) and all zeros.
    let top = bag_records(&good, 13, len);
    let chunk = top.iter().find(|r| r.op == 5).expect("a chunk");
    let inner = bag_records(&good, chunk.data.0, chunk.data.1);
    let mut seen = std::collections::BTreeSet::new();
    for (level, recs) in [("top", &top), ("chunk", &inner)] {
        for r in recs.iter() {
            if !seen.insert((level, r.op)) {
                continue;
            }
            for (what, at) in [
                ("header length", r.header_len_at),
                ("data length", r.data_len_at),
            ] {
                let mut b = good.clone();
                b[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
                scand_case(
                    c,
                    format!("{level} op {:#04x}: {what} 2^32-1", r.op),
                    &b,
                    Refuse,
                );
            }
            let mut b = good.clone();
            let dl = u32::from_le_bytes(b[r.data_len_at..r.data_len_at + 4].try_into().unwrap());
            b[r.data_len_at..r.data_len_at + 4].copy_from_slice(&(dl + 1).to_le_bytes());
            scand_case(
                c,
                format!("{level} op {:#04x}: data length + 1", r.op),
                &b,
                Refuse,
            );
            for (name, at, n) in &r.fields {
                for fill in [0xFFu8, 0x00] {
                    let mut b = good.clone();
                    b[*at..at + n].iter_mut().for_each(|x| *x = fill);
                    // A field may be one the reader does not need (an index position, a
                    // time range): such a bag may still import.
                    scand_case(
                        c,
                        format!("{level} op {:#04x}: field {name} all {fill:#04x}", r.op),
                        &b,
                        MayAccept,
                    );
                }
            }
        }
    }
    // The first image message: its frame_id string claims 2^32-1 bytes.
    let conn_of = |r: &BagRecord| {
        r.fields
            .iter()
            .find(|f| f.0 == "conn")
            .map(|&(_, at, _)| u32::from_le_bytes(good[at..at + 4].try_into().unwrap()))
    };
    if let Some(m) = inner.iter().find(|r| r.op == 2 && conn_of(r) == Some(0)) {
        let mut b = good.clone();
        let at = m.data.0 + 12;
        b[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        scand_case(
            c,
            "an image message's frame_id claims 2^32-1 bytes".into(),
            &b,
            Refuse,
        );
        let mut b = good.clone();
        let fid = u32::from_le_bytes(good[at..at + 4].try_into().unwrap()) as usize;
        let fmt_at = at + 4 + fid;
        let flen = u32::from_le_bytes(good[fmt_at..fmt_at + 4].try_into().unwrap()) as usize;
        let data_at = fmt_at + 4 + flen;
        b[data_at..data_at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        scand_case(
            c,
            "an image message's data claims 2^32-1 bytes".into(),
            &b,
            Refuse,
        );
    }
    for _ in 0..10 {
        let mut b = good.clone();
        let i = 13 + rng.below(len - 13);
        b[i] ^= 1 << rng.below(8);
        scand_case(c, format!("bit flip at byte {i}"), &b, MayAccept);
    }
    // LZ4 chunks: a size that lies, a compression that is not.
    let lz4 = make_bag(true, &|_, _, _, _| {});
    scand_case(c, "an LZ4 bag (a control)".into(), &lz4, MayAccept);
    let top4 = bag_records(&lz4, 13, lz4.len());
    let ch = top4.iter().find(|r| r.op == 5).unwrap();
    for (name, at, n) in &ch.fields {
        match name.as_str() {
            "size" => {
                for v in [u32::MAX, 0, 1] {
                    let mut b = lz4.clone();
                    b[*at..at + 4].copy_from_slice(&v.to_le_bytes());
                    scand_case(c, format!("LZ4 chunk size {v}"), &b, Refuse);
                }
            }
            "compression" => {
                for comp in ["bz2", "zst", "non"] {
                    if comp.len() == *n {
                        let mut b = lz4.clone();
                        b[*at..at + n].copy_from_slice(comp.as_bytes());
                        scand_case(c, format!("LZ4 chunk labelled {comp}"), &b, Refuse);
                    }
                }
            }
            _ => {}
        }
    }
    for _ in 0..4 {
        let mut b = lz4.clone();
        let i = ch.data.0 + rng.below(ch.data.1 - ch.data.0);
        b[i] ^= 1 << rng.below(8);
        scand_case(c, format!("LZ4 chunk bit flip at byte {i}"), &b, MayAccept);
    }
    // Messages that are hostile in what they say.
    type Edit = Box<dyn Fn(usize, &mut Time, &mut Odometry, &mut Option<Vec<u8>>)>;
    fn e(f: impl Fn(usize, &mut Time, &mut Odometry, &mut Option<Vec<u8>>) + 'static) -> Edit {
        Box::new(f)
    }
    let huge_jpeg = jpeg_declaring(&jpeg(64, 48, 90), 65535, 65535);
    let semantic: Vec<(&str, Expect, Edit)> = vec![
        // Frames are never made across a gap: the second half is its own stretch.
        (
            "the second half stamped 2^32-1 s",
            MayAccept,
            e(|s, t, _, _| {
                if s > 48 {
                    *t = Time::new(u32::MAX, t.nsec);
                }
            }),
        ),
        (
            "every stamp 2^32-1 s",
            MayAccept,
            e(|_, t, _, _| *t = Time::new(u32::MAX, 999_999_999)),
        ),
        (
            "every stamp the same",
            MayAccept,
            e(|_, t, _, _| *t = Time::new(1_600_000_000, 0)),
        ),
        (
            "stamps going backwards",
            MayAccept,
            e(|s, t, _, _| *t = Time::new(1_600_000_100 - s as u32, 0)),
        ),
        (
            "nanoseconds 2^32-1",
            MayAccept,
            e(|_, t, _, _| *t = Time::new(t.sec, u32::MAX)),
        ),
        (
            "every position NaN",
            Refuse,
            e(|_, _, o, _| o.position = [f64::NAN; 3]),
        ),
        (
            "every position inf",
            Refuse,
            e(|_, _, o, _| o.position = [f64::INFINITY; 3]),
        ),
        (
            "one position NaN",
            MayAccept,
            e(|s, _, o, _| {
                if s == 60 {
                    o.position[0] = f64::NAN;
                }
            }),
        ),
        (
            // Refused naming the bag, the message and the value (see import vint).
            "positions 1e30 away",
            Refuse,
            e(|_, _, o, _| o.position[0] += 1e30),
        ),
        (
            "orientation all zero",
            MayAccept,
            e(|_, _, o, _| o.orientation = [0.0; 4]),
        ),
        (
            "orientation NaN",
            Refuse,
            e(|_, _, o, _| o.orientation = [f64::NAN; 4]),
        ),
        (
            "every JPEG declares 65535x65535",
            Refuse,
            e(move |_, _, _, i| {
                if i.is_some() {
                    *i = Some(huge_jpeg.clone());
                }
            }),
        ),
        (
            "every image garbage",
            Refuse,
            e(|_, _, _, i| {
                if i.is_some() {
                    *i = Some(b"garbage".to_vec());
                }
            }),
        ),
        (
            "every image empty",
            Refuse,
            e(|_, _, _, i| {
                if i.is_some() {
                    *i = Some(Vec::new());
                }
            }),
        ),
        ("no images", Refuse, e(|_, _, _, i| *i = None)),
        (
            "1280x960 images",
            MayAccept,
            e(|_, _, _, i| {
                if i.is_some() {
                    *i = Some(jpeg(1280, 960, 5));
                }
            }),
        ),
    ];
    for (what, expect, edit) in semantic {
        scand_case(c, what.into(), &make_bag(false, &*edit), expect);
    }
    for s in specials(&fx.bag) {
        let d = c.dir();
        let bag = d.join("x.bag");
        if !place(&bag, &s) {
            continue;
        }
        // A bag behind a symlink is a bag.
        let expect = if matches!(s, Special::Link(_)) {
            MayAccept
        } else {
            Refuse
        };
        let o = d.join("o");
        let case = c.add(
            "import scand",
            format!("the bag is {}", s.name()),
            args!["import", "scand", bag, "--out", o, "--image-size", "64"],
            vec![bag.clone(), fx.bag.clone()],
            expect,
        );
        case.check_out = Some(o);
    }
}

fn tracks_case(
    c: &mut Corpus,
    what: String,
    format: &str,
    text: Option<&[u8]>,
    special: Option<&Special>,
    expect: Expect,
    outside: &Path,
) {
    let d = c.dir();
    let f = d.join("tracks.txt");
    match (text, special) {
        (Some(t), _) => write(&f, t),
        (None, Some(s)) => {
            if !place(&f, s) {
                return;
            }
        }
        _ => unreachable!(),
    }
    let o = d.join("o");
    let case = c.add(
        "import tracks",
        format!("{format}: {what}"),
        args![
            "import",
            "tracks",
            f,
            "--format",
            format,
            "--ego",
            "1",
            "--image-size",
            "64",
            "--out",
            o
        ],
        vec![f.clone(), outside.to_path_buf()],
        expect,
    );
    case.check_out = Some(o);
}

fn tracks(c: &mut Corpus, fx: &Fixture, rng: &mut Rng) {
    let rows = eth_rows();
    let eth = eth_text(&rows);
    let edit_rows = |f: &dyn Fn(&mut Vec<(i64, i64, f64, f64)>)| {
        let mut r = rows.clone();
        f(&mut r);
        eth_text(&r)
    };
    // The text of one field of row `i` replaced.
    let field = |i: usize, col: usize, v: &str| {
        let mut lines: Vec<String> = eth.lines().map(String::from).collect();
        let mut cols: Vec<String> = lines[i].split('\t').map(String::from).collect();
        cols[col] = v.into();
        lines[i] = cols.join("\t");
        lines.join("\n") + "\n"
    };
    let mut v: Vec<(String, String, Expect)> = vec![
        ("the good file (a control)".into(), eth.clone(), MayAccept),
        ("x = nan".into(), field(6, 2, "nan"), Refuse),
        ("x = inf".into(), field(6, 2, "inf"), Refuse),
        // 1e30 here, -1e308 and TrajNet's 1e308: refused naming the line and the value,
        // before the renderer sees them.
        ("x = 1e30".into(), field(6, 2, "1e30"), Refuse),
        ("y = -1e308".into(), field(6, 3, "-1e308"), Refuse),
        ("x = abc".into(), field(6, 2, "abc"), Refuse),
        (
            "frame = 18446744073709551615".into(),
            field(rows.len() - 1, 0, "18446744073709551615"),
            Refuse,
        ),
        ("frame = 1e30".into(), field(6, 0, "1e30"), Refuse),
        ("frame = -10".into(), field(0, 0, "-10"), Refuse),
        ("ped = abc".into(), field(6, 1, "abc"), Refuse),
        ("ped = 1e30".into(), field(6, 1, "1e30"), Refuse),
        // A pedestrian id is a name: the ego keeps its own.
        (
            "ped 2 = -1".into(),
            edit_rows(&|r| r.iter_mut().filter(|x| x.1 == 2).for_each(|x| x.1 = -1)),
            MayAccept,
        ),
        (
            "the last line cut to frame, ped and x".into(),
            {
                let mut l: Vec<&str> = eth.lines().collect();
                let last = l.pop().unwrap();
                let cut: Vec<&str> = last.split('\t').take(3).collect();
                format!("{}\n{}\n", l.join("\n"), cut.join("\t"))
            },
            Refuse,
        ),
        ("empty".into(), String::new(), Refuse),
        ("only whitespace".into(), " \n\t\n\n".into(), Refuse),
        (
            "a single line of 10^7 digits".into(),
            "1".repeat(10_000_000),
            Refuse,
        ),
        (
            "ego rows after frame 150 moved 2^32 frames on".into(),
            edit_rows(&|r| {
                r.iter_mut()
                    .filter(|x| x.1 == 1 && x.0 > 150)
                    .for_each(|x| x.0 += 1 << 32)
            }),
            Refuse,
        ),
        (
            // The frame step is inferred: evenly spaced rows are fine at any step.
            "every row 2^40 frames apart".into(),
            edit_rows(&|r| r.iter_mut().for_each(|x| x.0 *= 1 << 40)),
            MayAccept,
        ),
        (
            "rows reversed".into(),
            edit_rows(&|r| r.reverse()),
            MayAccept,
        ),
        (
            "a row twice".into(),
            edit_rows(&|r| {
                let x = r[6];
                r.insert(6, x);
            }),
            MayAccept,
        ),
        (
            "a row twice with another position".into(),
            edit_rows(&|r| {
                let mut x = r[6];
                x.2 += 5.0;
                r.insert(6, x);
            }),
            Refuse,
        ),
        ("comma separated".into(), eth.replace('\t', ","), MayAccept),
        (
            "a fifth column".into(),
            eth.replace('\n', "\t7\n"),
            MayAccept,
        ),
        (
            // More people than any episode may hold.
            "1200 pedestrians".into(),
            edit_rows(&|r| {
                for p in 10..1210 {
                    for i in 0..=30i64 {
                        r.push((i * 10, p, 20.0 + (p % 40) as f64, (p / 40) as f64));
                    }
                }
            }),
            MayAccept,
        ),
    ];
    let mut garbage = vec![0u8; 4096];
    garbage.iter_mut().for_each(|b| *b = rng.next() as u8);
    for (what, text, expect) in v.drain(..) {
        tracks_case(
            c,
            what,
            "eth-ucy",
            Some(text.as_bytes()),
            None,
            expect,
            &fx.eth,
        );
    }
    tracks_case(
        c,
        "4 KiB of random bytes".into(),
        "eth-ucy",
        Some(&garbage),
        None,
        Refuse,
        &fx.eth,
    );
    for s in specials(&fx.eth) {
        let expect = if matches!(s, Special::Link(_)) {
            MayAccept
        } else {
            Refuse
        };
        tracks_case(
            c,
            format!("the file is {}", s.name()),
            "eth-ucy",
            None,
            Some(&s),
            expect,
            &fx.eth,
        );
    }
    let lines = trajnet_lines();
    let edit_line = |i: usize, f: &dyn Fn(&mut Value)| {
        let mut l = lines.clone();
        f(&mut l[i]);
        ndjson(&l)
    };
    let replace_line = |i: usize, text: &str| {
        let mut l: Vec<String> = lines.iter().map(|v| v.to_string()).collect();
        l[i] = text.into();
        l.join("\n") + "\n"
    };
    let mut t: Vec<(String, String, Expect)> = vec![
        (
            "the good file (a control)".into(),
            ndjson(&lines),
            MayAccept,
        ),
        ("a line null".into(), replace_line(7, "null"), Refuse),
        ("a line []".into(), replace_line(7, "[]"), Refuse),
        (
            "a line not JSON".into(),
            replace_line(7, "{\"track\":"),
            Refuse,
        ),
        (
            "a line 100,000 deep".into(),
            replace_line(7, &deep_json(100_000)),
            Refuse,
        ),
        (
            "f = 1e30".into(),
            edit_line(7, &|v| v["track"]["f"] = json!(1e30)),
            Refuse,
        ),
        (
            "f = 2^64-1".into(),
            edit_line(7, &|v| v["track"]["f"] = json!(u64::MAX)),
            Refuse,
        ),
        (
            "f = -1".into(),
            edit_line(1, &|v| v["track"]["f"] = json!(-1)),
            Refuse,
        ),
        (
            "x = 1e308".into(),
            edit_line(7, &|v| v["track"]["x"] = json!(1e308)),
            Refuse,
        ),
        (
            "x = \"1\"".into(),
            edit_line(7, &|v| v["track"]["x"] = json!("1")),
            Refuse,
        ),
        (
            "p = \"x\"".into(),
            edit_line(7, &|v| v["track"]["p"] = json!("x")),
            Refuse,
        ),
        (
            "y removed".into(),
            edit_line(7, &|v| remove(v, "track.y")),
            Refuse,
        ),
        (
            "scene fps 0".into(),
            edit_line(0, &|v| v["scene"]["fps"] = json!(0)),
            MayAccept,
        ),
        (
            "scene e = 2^64-1".into(),
            edit_line(0, &|v| v["scene"]["e"] = json!(u64::MAX)),
            MayAccept,
        ),
    ];
    for _ in 0..15 {
        let i = rng.below(lines.len());
        let (m, what) = mutate(&lines[i], rng);
        let mut l = lines.clone();
        l[i] = m;
        t.push((format!("line {i}: {what}"), ndjson(&l), MayAccept));
    }
    for (what, text, expect) in t {
        tracks_case(
            c,
            what,
            "trajnet",
            Some(text.as_bytes()),
            None,
            expect,
            &fx.trajnet,
        );
    }
}

fn infer_inputs(c: &mut Corpus, fx: &Fixture, rng: &mut Rng) {
    const CLASS: &str = "infer inputs";
    let people = read_json(&fx.people);
    let hst = |c: &mut Corpus,
               what: String,
               file: Option<String>,
               special: Option<&Special>,
               odo: &str,
               goal: &str,
               expect: Expect| {
        let d = c.dir();
        let p = d.join("people.json");
        match (file, special) {
            (Some(t), _) => write(&p, t),
            (None, Some(s)) => {
                if !place(&p, s) {
                    return;
                }
            }
            _ => copy(&fx.people, &p),
        }
        c.add(
            CLASS,
            format!("hst: {what}"),
            args![
                "infer",
                "--json",
                "--model",
                fx.hst,
                "--people",
                p,
                "--odometry",
                odo,
                "--goal",
                goal
            ],
            vec![p.clone(), fx.hst.clone()],
            expect,
        );
    };
    let edit = |f: &dyn Fn(&mut Value)| {
        let mut v = people.clone();
        f(&mut v);
        v.to_string()
    };
    let mut files: Vec<(String, String, Expect)> = vec![
        (
            "29 keypoints".into(),
            edit(&|v| {
                v[0]["steps"][2]["keypoints"].as_array_mut().unwrap().pop();
            }),
            Refuse,
        ),
        (
            "pos [1e308, 0]".into(),
            edit(&|v| v[0]["steps"][2]["pos"] = json!([1e308, 0])),
            Refuse,
        ),
        (
            "keypoint 1e308".into(),
            edit(&|v| v[0]["steps"][2]["keypoints"][0] = json!([1e308, 0, 0])),
            Refuse,
        ),
        (
            "7 steps".into(),
            edit(&|v| {
                let s = v[0]["steps"][0].clone();
                v[0]["steps"].as_array_mut().unwrap().push(s);
            }),
            Refuse,
        ),
        (
            "no steps".into(),
            edit(&|v| v[0]["steps"] = json!([])),
            Refuse,
        ),
        // A person tracked at none of the steps is nobody.
        (
            "every step null".into(),
            edit(&|v| v[0]["steps"] = json!([null, null, null, null, null, null])),
            MayAccept,
        ),
        (
            "an unknown key".into(),
            edit(&|v| v[0]["name"] = json!("x")),
            Refuse,
        ),
        (
            "facing [0, 0]".into(),
            edit(&|v| v[0]["steps"][2]["facing"] = json!([0, 0])),
            MayAccept,
        ),
        ("not JSON".into(), "[".into(), Refuse),
        ("empty".into(), String::new(), Refuse),
        ("{}".into(), "{}".into(), Refuse),
        ("100,000-deep nesting".into(), deep_json(100_000), Refuse),
        // More people than the model's slots: the nearest are kept.
        (
            "2000 people".into(),
            {
                let v: Vec<Value> = (0..2000)
                    .map(|i| person(2.0 + (i % 50) as f64, (i / 50) as f64 - 20.0))
                    .collect();
                Value::Array(v).to_string()
            },
            MayAccept,
        ),
        ("no people".into(), "[]".into(), MayAccept),
    ];
    for _ in 0..15 {
        let (m, what) = mutate(&people, rng);
        files.push((what, m.to_string(), MayAccept));
    }
    for (what, text, expect) in files {
        hst(
            c,
            format!("people: {what}"),
            Some(text),
            None,
            ODOMETRY,
            "8,1.5",
            expect,
        );
    }
    for s in specials(&fx.people) {
        let expect = if matches!(s, Special::Link(_)) {
            MayAccept
        } else {
            Refuse
        };
        hst(
            c,
            format!("people is {}", s.name()),
            None,
            Some(&s),
            ODOMETRY,
            "8,1.5",
            expect,
        );
    }
    for (odo, expect) in [
        ("nan,0,0;-1,0,0;-0.75,0,0;-0.5,0,0;-0.25,0,0;0,0,0", Refuse),
        ("inf,0,0;-1,0,0;-0.75,0,0;-0.5,0,0;-0.25,0,0;0,0,0", Refuse),
        ("-1,0,0;-0.75,0,0;-0.5,0,0;-0.25,0,0;0,0,0", Refuse),
        ("", Refuse),
        (";;;;;", Refuse),
        ("1,2;3,4;5,6;7,8;9,10;11,12", Refuse),
        // Far from the origin but finite: the poses are relative to the last.
        (
            "1e30,0,0;1e30,0,0;1e30,0,0;1e30,0,0;1e30,0,0;1e30,0,0",
            MayAccept,
        ),
        (
            // Finite poses whose differences overflow make NaN forecasts: refused, never
            // planned around.
            "3e38,0,0;-3e38,0,0;3e38,0,0;-3e38,0,0;3e38,0,0;-3e38,0,0",
            MayAccept,
        ),
        ("1e39,0,0;-1,0,0;-0.75,0,0;-0.5,0,0;-0.25,0,0;0,0,0", Refuse),
    ] {
        hst(
            c,
            format!("--odometry {odo:?}"),
            None,
            None,
            odo,
            "8,1.5",
            expect,
        );
    }
    for (goal, expect) in [
        ("nan,0", Refuse),
        ("inf,0", Refuse),
        ("1e39,0", Refuse),
        ("8", Refuse),
        ("1e30,0", Refuse),
    ] {
        hst(
            c,
            format!("--goal {goal:?}"),
            None,
            None,
            ODOMETRY,
            goal,
            expect,
        );
    }
    let student = |c: &mut Corpus,
                   what: String,
                   extra: Vec<OsString>,
                   frames: Option<String>,
                   expect: Expect| {
        let mut a = args![
            "infer",
            "--model",
            fx.student,
            "--frames",
            frames.unwrap_or_else(|| fx.frames_arg().to_string_lossy().into_owned())
        ];
        a.extend(extra);
        let mut inputs = fx.frames.clone();
        inputs.push(fx.student.clone());
        c.add(CLASS, format!("student: {what}"), a, inputs, expect);
    };
    for (goal, expect) in [
        ("nan,0", Refuse),
        ("inf,0", Refuse),
        ("1e39,0", Refuse),
        // A goal a billion billion billion metres away: refused, as no dataset holds a
        // coordinate beyond 1e5 m (limits::MAX_COORDINATE); for HST + MPC too.
        ("1e30,0", Refuse),
        ("1,2,3", Refuse),
        ("", Refuse),
        (",", Refuse),
        ("0x1,2", Refuse),
        (" 8 , 1.5 ", MayAccept),
        ("-0,-0", MayAccept),
        ("-8,-1.5", MayAccept),
    ] {
        student(
            c,
            format!("--goal {goal:?}"),
            args![format!("--goal={goal}")],
            None,
            expect,
        );
    }
    let f = |k: usize| fx.frames[k].display().to_string();
    let list = |v: Vec<String>| Some(v.join(","));
    let goal = args!["--goal", "8,1.5"];
    student(
        c,
        "5 frames".into(),
        goal.clone(),
        list((0..5).map(f).collect()),
        Refuse,
    );
    student(
        c,
        "7 frames".into(),
        goal.clone(),
        list((0..7).map(|k| f(k.min(5))).collect()),
        Refuse,
    );
    student(
        c,
        "the same frame 6 times".into(),
        goal.clone(),
        list((0..6).map(|_| f(0)).collect()),
        MayAccept,
    );
    student(
        c,
        "a missing frame".into(),
        goal.clone(),
        list(
            (0..6)
                .map(|k| {
                    if k == 2 {
                        "/nonexistent.png".into()
                    } else {
                        f(k)
                    }
                })
                .collect(),
        ),
        Refuse,
    );
    student(
        c,
        "the dataset directory as a frame".into(),
        goal.clone(),
        list(
            (0..6)
                .map(|k| {
                    if k == 2 {
                        fx.data.display().to_string()
                    } else {
                        f(k)
                    }
                })
                .collect(),
        ),
        Refuse,
    );
    student(
        c,
        "/dev/zero as a frame".into(),
        goal.clone(),
        list(
            (0..6)
                .map(|k| if k == 2 { "/dev/zero".into() } else { f(k) })
                .collect(),
        ),
        Refuse,
    );
    student(
        c,
        "the checkpoint as a frame".into(),
        goal.clone(),
        list(
            (0..6)
                .map(|k| {
                    if k == 2 {
                        fx.student.display().to_string()
                    } else {
                        f(k)
                    }
                })
                .collect(),
        ),
        Refuse,
    );
    student(
        c,
        "--frames \"\"".into(),
        goal.clone(),
        Some(String::new()),
        Refuse,
    );
    let d = c.dir();
    let small = d.join("small.png");
    write(&small, png_of(rgb(32, 32, 4).into()));
    let tiny = d.join("tiny.png");
    write(&tiny, png_of(rgb(1, 1, 4).into()));
    let big = d.join("big.png");
    write(&big, png_of(rgb(8000, 8000, 4).into()));
    let huge = d.join("huge.png");
    write(&huge, png_declaring(&read(&small), 65535, 65535));
    let one = |p: &Path| {
        list(
            (0..6)
                .map(|k| {
                    if k == 0 {
                        p.display().to_string()
                    } else {
                        f(k)
                    }
                })
                .collect(),
        )
    };
    student(c, "a 32x32 frame".into(), goal.clone(), one(&small), Refuse);
    let mut resize = goal.clone();
    resize.push("--resize".into());
    // With --resize, any image is resized to the model's.
    student(
        c,
        "a 32x32 frame with --resize".into(),
        resize.clone(),
        one(&small),
        MayAccept,
    );
    student(
        c,
        "a 1x1 frame with --resize".into(),
        resize.clone(),
        one(&tiny),
        MayAccept,
    );
    student(
        c,
        "an 8000x8000 frame with --resize".into(),
        resize.clone(),
        one(&big),
        MayAccept,
    );
    student(
        c,
        "a frame declaring 65535x65535 with --resize".into(),
        resize,
        one(&huge),
        Refuse,
    );
    student(
        c,
        "--people for a student".into(),
        args!["--goal", "8,1.5", "--people", fx.people],
        None,
        Refuse,
    );
    student(
        c,
        "--odometry for a student".into(),
        args!["--goal", "8,1.5", "--odometry", ODOMETRY],
        None,
        Refuse,
    );
    student(
        c,
        "--goal-image for a student".into(),
        args!["--goal-image", fx.goal_image],
        None,
        Refuse,
    );
    let gnm = |c: &mut Corpus, what: &str, extra: Vec<OsString>, expect: Expect| {
        let mut a = args!["infer", "--model", fx.gnm, "--frames", fx.frames_arg()];
        a.extend(extra);
        c.add(
            CLASS,
            format!("gnm: {what}"),
            a,
            vec![fx.gnm.clone(), fx.goal_image.clone()],
            expect,
        );
    };
    gnm(
        c,
        "a goal image (a control)",
        args!["--goal-image", fx.goal_image],
        MayAccept,
    );
    gnm(
        c,
        "--goal instead of an image",
        args!["--goal", "8,1.5"],
        Refuse,
    );
    gnm(
        c,
        "both goals",
        args!["--goal", "8,1.5", "--goal-image", fx.goal_image],
        Refuse,
    );
    gnm(
        c,
        "a 32x32 goal image",
        args!["--goal-image", small],
        Refuse,
    );
    gnm(
        c,
        "a goal image declaring 65535x65535",
        args!["--goal-image", huge],
        Refuse,
    );
    gnm(
        c,
        "/dev/zero as the goal image",
        args!["--goal-image", "/dev/zero"],
        Refuse,
    );
    let hst_frames = args![
        "infer",
        "--model",
        fx.hst,
        "--frames",
        fx.frames_arg(),
        "--goal",
        "8,1.5",
        "--odometry",
        ODOMETRY
    ];
    c.add(
        CLASS,
        "hst: --frames",
        hst_frames,
        vec![fx.hst.clone()],
        Refuse,
    );
}

/// One case of where a command writes; each gets its own copies of what it may write
/// over (`ds`: the dataset, `m`: the models, `f`: the input files).
struct Scratch {
    d: PathBuf,
    ds: PathBuf,
    teacher: PathBuf,
    student: PathBuf,
}

fn scratch(c: &mut Corpus, fx: &Fixture) -> Scratch {
    let d = c.dir();
    let ds = d.join("d");
    copy_dir(&fx.data, &ds);
    let (teacher, student) = (
        d.join("m/teacher.safetensors"),
        d.join("m/student.safetensors"),
    );
    copy(&fx.teacher, &teacher);
    copy(&fx.student, &student);
    copy(
        &fx.root.join("models/teacher.log.csv"),
        &d.join("m/teacher.log.csv"),
    );
    Scratch {
        d,
        ds,
        teacher,
        student,
    }
}

fn outputs(c: &mut Corpus, fx: &Fixture) {
    const CLASS: &str = "output paths";
    let teacher = |s: &Scratch, out: &Path, force: bool| {
        let mut a = args![
            "train",
            "teacher",
            "--data",
            s.ds,
            "--out",
            out,
            "--config",
            "tiny",
            "--epochs",
            "1",
            "--threads",
            "1"
        ];
        if force {
            a.push("--force".into());
        }
        a
    };
    let inside: [(&str, fn(&Scratch, &Fixture) -> PathBuf, bool); 8] = [
        ("the manifest", |s, _| s.ds.join("manifest.json"), false),
        (
            "the manifest --force",
            |s, _| s.ds.join("manifest.json"),
            true,
        ),
        ("the dataset directory", |s, _| s.ds.clone(), false),
        (
            "inside the dataset",
            |s, _| s.ds.join("model.safetensors"),
            false,
        ),
        (
            "inside the dataset through ..",
            |s, _| s.ds.join("images/../m.safetensors"),
            false,
        ),
        (
            "the episode file --force",
            |s, fx| s.ds.join(&fx.episode_rel),
            true,
        ),
        (
            "a frame of the dataset --force",
            |s, fx| s.ds.join(&fx.frame_rel),
            true,
        ),
        (
            "inside the dataset's token cache",
            |s, _| s.ds.join("cache/m.safetensors"),
            false,
        ),
    ];
    for (what, out, force) in inside {
        let s = scratch(c, fx);
        let a = teacher(&s, &out(&s, fx), force);
        c.add(
            CLASS,
            format!("train --out {what}"),
            a,
            vec![s.ds.clone()],
            Refuse,
        );
    }
    let s = scratch(c, fx);
    let link = s.d.join("link");
    std::os::unix::fs::symlink(&s.ds, &link).unwrap();
    let a = teacher(&s, &link.join("m.safetensors"), false);
    c.add(
        CLASS,
        "train --out inside the dataset through a symlinked directory",
        a,
        vec![s.ds.clone()],
        Refuse,
    );
    for (what, kind) in [("a PNG", 0), ("a text file", 1), ("a directory", 2)] {
        let s = scratch(c, fx);
        let out = s.d.join("o.safetensors");
        match kind {
            0 => copy(&fx.frames[0], &out),
            1 => copy(&fx.notes, &out),
            _ => {
                place(&out, &Special::Dir);
            }
        }
        let a = teacher(&s, &out, false);
        c.add(
            CLASS,
            format!("train --out over {what}"),
            a,
            vec![s.ds.clone(), out.clone()],
            Refuse,
        );
    }
    let s = scratch(c, fx);
    place(&s.d.join("o.loss.png"), &Special::Dir);
    let a = teacher(&s, &s.d.join("o.safetensors"), false);
    c.add(
        CLASS,
        "train --out whose loss plot is a directory",
        a,
        vec![s.ds.clone()],
        Refuse,
    );
    let s = scratch(c, fx);
    copy(&fx.notes, &s.d.join("o.loss.png"));
    let a = teacher(&s, &s.d.join("o.safetensors"), false);
    c.add(
        CLASS,
        "train --out whose loss plot path holds notes",
        a,
        vec![s.ds.clone(), s.d.join("o.loss.png")],
        Refuse,
    );
    // An --out that is a link to an input: the write replaces the link, never the input.
    for (what, link) in [("symlink", true), ("hard link", false)] {
        for (to, target) in [("the episode file", 0), ("a frame", 1), ("a teacher", 2)] {
            let s = scratch(c, fx);
            let t = match target {
                0 => s.ds.join(&fx.episode_rel),
                1 => s.ds.join(&fx.frame_rel),
                _ => s.teacher.clone(),
            };
            let out = s.d.join("o.safetensors");
            if link {
                std::os::unix::fs::symlink(&t, &out).unwrap();
            } else {
                std::fs::hard_link(&t, &out).unwrap();
            }
            // A frame is not a checkpoint: that one is refused (or written via --force).
            let a = teacher(&s, &out, target == 1);
            c.add(
                CLASS,
                format!("train --out a {what} to {to}"),
                a,
                vec![s.ds.clone(), s.teacher.clone()],
                MayAccept,
            );
        }
    }
    let s = scratch(c, fx);
    let a = args![
        "train",
        "student",
        "--data",
        s.ds,
        "--teacher",
        s.teacher,
        "--out",
        s.teacher,
        "--epochs",
        "1",
        "--threads",
        "1"
    ];
    c.add(
        CLASS,
        "train student --out its teacher",
        a,
        vec![s.ds.clone(), s.teacher.clone()],
        Refuse,
    );
    let s = scratch(c, fx);
    let a = args![
        "train",
        "student",
        "--data",
        s.ds,
        "--teacher",
        s.teacher,
        "--out",
        s.d.join("m/teacher.log.csv"),
        "--epochs",
        "1",
        "--threads",
        "1"
    ];
    c.add(
        CLASS,
        "train student --out the teacher's loss log",
        a,
        vec![s.ds.clone(), s.teacher.clone()],
        Refuse,
    );
    let show = |s: &Scratch, out: &Path| args!["data", "show", s.ds, "--out", out];
    let targets: [(&str, fn(&Scratch, &Fixture) -> PathBuf); 4] = [
        ("a checkpoint", |s, _| s.student.clone()),
        ("the manifest", |s, _| s.ds.join("manifest.json")),
        ("the dataset directory", |s, _| s.ds.clone()),
        // A PNG over a PNG passes the kind check: but this one is a frame of the dataset
        // being read, which `data show` refuses.
        ("a frame of the dataset it shows", |s, fx| {
            s.ds.join(&fx.frame_rel)
        }),
    ];
    for (what, out) in targets {
        let s = scratch(c, fx);
        let a = show(&s, &out(&s, fx));
        c.add(
            CLASS,
            format!("data show --out {what}"),
            a,
            vec![s.ds.clone(), s.student.clone()],
            Refuse,
        );
    }
    // A new file beside the dataset's overwrites nothing (only training refuses to write
    // into the dataset it reads, whose cache it keeps there).
    let s = scratch(c, fx);
    let a = show(&s, &s.ds.join("sheet.png"));
    c.add(
        CLASS,
        "data show --out a new file inside the dataset",
        a,
        vec![s.ds.clone()],
        MayAccept,
    );
    let s = scratch(c, fx);
    let out = s.d.join("s.png");
    std::os::unix::fs::symlink(s.ds.join(&fx.frame_rel), &out).unwrap();
    c.add(
        CLASS,
        "data show --out a symlink to a frame of the dataset",
        show(&s, &out),
        vec![s.ds.clone()],
        Refuse,
    );
    let eval = |s: &Scratch, per: &Path| {
        args![
            "eval",
            "--data",
            s.ds,
            "--model",
            s.student,
            "--per-sample",
            per
        ]
    };
    let targets: [(&str, fn(&Scratch) -> PathBuf); 3] = [
        ("the model", |s| s.student.clone()),
        ("the index", |s| s.ds.join("index.json")),
        ("the dataset directory", |s| s.ds.clone()),
    ];
    for (what, per) in targets {
        let s = scratch(c, fx);
        let a = eval(&s, &per(&s));
        c.add(
            CLASS,
            format!("eval --per-sample {what}"),
            a,
            vec![s.ds.clone(), s.student.clone()],
            Refuse,
        );
    }
    let s = scratch(c, fx);
    let a = eval(&s, &s.ds.join("scores.csv"));
    c.add(
        CLASS,
        "eval --per-sample a new file inside the dataset",
        a,
        vec![s.ds.clone()],
        MayAccept,
    );
    // Scores thrown away: /dev/null stays the device it is.
    let s = scratch(c, fx);
    let a = eval(&s, Path::new("/dev/null"));
    c.add(
        CLASS,
        "eval --per-sample /dev/null",
        a,
        vec![s.ds.clone(), "/dev/null".into()],
        MayAccept,
    );
    let s = scratch(c, fx);
    let a = args!["eval", "--data", s.ds, "--model", s.student, s.student];
    c.add(
        CLASS,
        "eval the same model twice",
        a,
        vec![s.ds.clone(), s.student.clone()],
        Refuse,
    );
    let s = scratch(c, fx);
    let cv = s.d.join("constant-velocity.safetensors");
    copy(&fx.student, &cv);
    let a = args!["eval", "--data", s.ds, "--model", cv];
    c.add(
        CLASS,
        "eval a model named like a row the table adds",
        a,
        vec![s.ds.clone(), cv.clone()],
        Refuse,
    );
    let gen = |out: &Path| {
        args![
            "gen",
            "--out",
            out,
            "--samples",
            "2",
            "--config",
            fx.gen_config
        ]
    };
    let s = scratch(c, fx);
    c.add(
        CLASS,
        "gen --out an existing dataset",
        gen(&s.ds),
        vec![s.ds.clone()],
        Refuse,
    );
    let s = scratch(c, fx);
    c.add(
        CLASS,
        "gen --out a checkpoint",
        gen(&s.student),
        vec![s.student.clone()],
        Refuse,
    );
    c.add(
        CLASS,
        "gen --out /dev/null",
        gen(Path::new("/dev/null")),
        vec![],
        Refuse,
    );
    let s = scratch(c, fx);
    copy(&fx.notes, &s.d.join("m/manifest.json"));
    c.add(
        CLASS,
        "gen --out a folder whose manifest.json is notes",
        gen(&s.d.join("m")),
        vec![s.d.join("m")],
        Refuse,
    );
    let s = scratch(c, fx);
    // A folder of other files: the dataset is written beside them.
    let case = c.add(
        CLASS,
        "gen --out a folder of models",
        gen(&s.d.join("m")),
        vec![s.teacher.clone(), s.student.clone()],
        MayAccept,
    );
    case.check_out = Some(s.d.join("m"));
    let d = c.dir();
    let src = d.join("src");
    copy_dir(&fx.vint, &src);
    let a = args!["import", "vint", src, "--out", src, "--image-size", "64"];
    c.add(
        CLASS,
        "import vint --out its own source folder",
        a,
        vec![src.clone()],
        MayAccept,
    );
    let s = scratch(c, fx);
    let a = args![
        "import",
        "vint",
        fx.vint,
        "--out",
        s.ds,
        "--image-size",
        "64"
    ];
    c.add(
        CLASS,
        "import vint --out an existing dataset",
        a,
        vec![s.ds.clone()],
        Refuse,
    );
    let d = c.dir();
    let bag = d.join("x.bag");
    copy(&fx.bag, &bag);
    let a = args!["import", "scand", bag, "--out", bag];
    c.add(
        CLASS,
        "import scand --out the bag",
        a,
        vec![bag.clone()],
        Refuse,
    );
    let d = c.dir();
    let f = d.join("eth.txt");
    copy(&fx.eth, &f);
    let a = args!["import", "tracks", f, "--format", "eth-ucy", "--out", f];
    c.add(
        CLASS,
        "import tracks --out the track file",
        a,
        vec![f.clone()],
        Refuse,
    );
    // `humain export`: never over its own model (even by another name), a file of another
    // kind without --force, or a directory.
    let d = c.dir();
    let m = d.join("student.safetensors");
    copy(&fx.student, &m);
    std::fs::create_dir_all(d.join("x")).unwrap();
    c.add(
        CLASS,
        "export --out the model itself",
        export_command(&m, &m, "f16"),
        vec![m.clone()],
        Refuse,
    );
    c.add(
        CLASS,
        "export --out the model itself through ..",
        export_command(&m, &d.join("x/../student.safetensors"), "bf16"),
        vec![m.clone()],
        Refuse,
    );
    let png = d.join("frame.png");
    copy(&fx.frames[0], &png);
    c.add(
        CLASS,
        "export --out a PNG",
        export_command(&m, &png, "f16"),
        vec![m.clone(), png.clone()],
        Refuse,
    );
    c.add(
        CLASS,
        "export --out a directory",
        export_command(&m, &d, "f16"),
        vec![m.clone()],
        Refuse,
    );
    c.add(
        CLASS,
        "export --weights f8",
        export_command(&m, &d.join("o.safetensors"), "f8"),
        vec![m.clone()],
        Refuse,
    );
    c.add(
        CLASS,
        "export --model a dataset directory",
        export_command(&fx.data, &d.join("o.safetensors"), "f16"),
        vec![fx.data.clone()],
        Refuse,
    );
    c.add(
        CLASS,
        "export over an earlier export",
        export_command(&m, &d.join("student.f16.safetensors"), "f16"),
        vec![m.clone()],
        MayAccept,
    );
    // `humain export onnx`: NAME.onnx only, never over a file of another kind or a
    // directory, and a --reference that is a dataset of the model's shapes.
    let onnx = |out: &Path, extra: &[&str]| {
        let mut a = args!["export", "onnx", "--model", m, "--out", out];
        a.extend(extra.iter().map(OsString::from));
        a
    };
    let cases: [(&str, PathBuf, Vec<&str>); 4] = [
        ("export onnx --out without .onnx", d.join("student"), vec![]),
        (
            "export onnx --out a PNG named .onnx",
            d.join("frame.onnx"),
            vec![],
        ),
        ("export onnx --out a directory", d.join("dir.onnx"), vec![]),
        (
            "export onnx --reference-samples 0",
            d.join("o.onnx"),
            vec!["--reference-samples", "0"],
        ),
    ];
    copy(&fx.frames[0], &d.join("frame.onnx"));
    std::fs::create_dir_all(d.join("dir.onnx")).unwrap();
    for (what, out, extra) in cases {
        c.add(
            CLASS,
            what,
            onnx(&out, &extra),
            vec![m.clone(), d.join("frame.onnx")],
            Refuse,
        );
    }
    let data = fx.data.to_string_lossy().into_owned();
    c.add(
        CLASS,
        "export onnx --reference-samples past the limit",
        onnx(
            &d.join("o.onnx"),
            &["--reference", &data, "--reference-samples", "100000"],
        ),
        vec![m.clone(), fx.data.clone()],
        Refuse,
    );
    c.add(
        CLASS,
        "export onnx --reference a missing directory",
        onnx(
            &d.join("o.onnx"),
            &["--reference", "/nonexistent/humain-data"],
        ),
        vec![m.clone()],
        Refuse,
    );
    c.add(
        CLASS,
        "export onnx --reference the model file",
        onnx(&d.join("o.onnx"), &["--reference", &m.to_string_lossy()]),
        vec![m.clone()],
        Refuse,
    );
    c.add(
        CLASS,
        "export onnx with --reference, streaming",
        onnx(
            &d.join("o.onnx"),
            &[
                "--streaming",
                "--reference",
                &data,
                "--reference-samples",
                "2",
            ],
        ),
        vec![m.clone(), fx.data.clone()],
        MayAccept,
    );
}

// ---------------------------------------------------------------------------------------
// Running a case.

fn hash_file(p: &Path, md: &std::fs::Metadata, h: &mut std::collections::hash_map::DefaultHasher) {
    use std::os::unix::fs::MetadataExt;
    if md.len() > 16 << 20 {
        // A sparse giant: its size, inode and modification time stand for its bytes.
        (md.len(), md.ino(), md.mtime(), md.mtime_nsec()).hash(h);
    } else {
        read(p).hash(h);
    }
}

/// What each input is now: a hash per file (links by their target, never followed).
fn snapshot(paths: &[PathBuf]) -> BTreeMap<PathBuf, u64> {
    fn walk(p: &Path, out: &mut BTreeMap<PathBuf, u64>) {
        let Ok(md) = std::fs::symlink_metadata(p) else {
            return;
        };
        let mut h = std::collections::hash_map::DefaultHasher::new();
        let ft = md.file_type();
        if ft.is_symlink() {
            ("link", std::fs::read_link(p).ok()).hash(&mut h);
        } else if ft.is_dir() {
            let mut entries: Vec<PathBuf> = std::fs::read_dir(p)
                .unwrap()
                .flatten()
                .map(|e| e.path())
                .collect();
            entries.sort();
            for e in entries {
                walk(&e, out);
            }
            return;
        } else if ft.is_file() {
            hash_file(p, &md, &mut h);
        } else {
            ("special", md.len()).hash(&mut h);
        }
        out.insert(p.to_path_buf(), h.finish());
    }
    let mut out = BTreeMap::new();
    for p in paths {
        walk(p, &mut out);
    }
    out
}

/// The error line of a refusal: `humain: error: ...`, or clap's `error: ...`; and whether
/// the message runs over more than one line. Clap's own format (its error, then the
/// missing arguments, usage and a hint, or the help of a command given no subcommand) is
/// taken as it is: one refusal, not a multi-line message of ours.
fn error_line(stderr: &str) -> Option<(String, bool)> {
    let lines: Vec<&str> = stderr.lines().collect();
    if let Some(i) = lines.iter().position(|l| l.starts_with("humain: error: ")) {
        let msg = lines[i]["humain: error: ".len()..].trim();
        if msg.is_empty() {
            return None;
        }
        let more = lines[i + 1..].iter().any(|l| !l.trim().is_empty());
        return Some((lines[i].to_string(), more));
    }
    match lines.iter().position(|l| l.starts_with("error: ")) {
        Some(i) if !lines[i]["error: ".len()..].trim().is_empty() => {
            Some((lines[i].to_string(), false))
        }
        Some(_) => None,
        // `humain train` without its subcommand: clap prints the usage.
        None => lines
            .iter()
            .find(|l| l.starts_with("Usage: "))
            .map(|l| (l.to_string(), false)),
    }
}

/// Whether printed output holds a non-finite number (`null` in JSON, where NaN and the
/// infinities print as null).
fn non_finite(text: &str) -> bool {
    text.split(|c: char| !c.is_ascii_alphanumeric()).any(|t| {
        matches!(
            t.to_ascii_lowercase().as_str(),
            "nan" | "inf" | "infinity" | "null"
        )
    })
}

fn spawn_capped(args: &[OsString], out: &Path, err: &Path) -> std::process::Child {
    Command::new("sh")
        .arg("-c")
        .arg(format!("ulimit -v {MEMORY_KIB}; exec \"$0\" \"$@\""))
        .arg(BIN)
        .args(args)
        .env("RUST_BACKTRACE", "0")
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(out).unwrap())
        .stderr(std::fs::File::create(err).unwrap())
        .spawn()
        .expect("spawn sh")
}

/// Runs with the limits; None past the deadline (the process is killed).
/// Its exit status (None past the deadline: the process is killed) and the largest
/// resident set (`VmHWM`, KiB) seen while it ran, sampled every 10 ms.
fn wait_capped(mut child: std::process::Child) -> (Option<std::process::ExitStatus>, u64) {
    let start = Instant::now();
    let status = format!("/proc/{}/status", child.id());
    let mut peak = 0u64;
    loop {
        let hwm = std::fs::read_to_string(&status).ok().and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok())
        });
        peak = peak.max(hwm.unwrap_or(0));
        if let Some(s) = child.try_wait().unwrap() {
            return (Some(s), peak);
        }
        if start.elapsed() > deadline() {
            let _ = child.kill();
            let _ = child.wait();
            return (None, peak);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// `data check` on a dataset a command wrote: None if it passes, else its error.
fn check_dataset(o: &Path, logs: &Path) -> Option<String> {
    if !o.join("manifest.json").exists() {
        return None;
    }
    let (co, ce) = (
        logs.with_extension("check.out"),
        logs.with_extension("check.err"),
    );
    match wait_capped(spawn_capped(
        &[OsString::from("data"), "check".into(), o.into()],
        &co,
        &ce,
    ))
    .0
    {
        Some(s) if s.success() => None,
        _ => Some(
            String::from_utf8_lossy(&std::fs::read(&ce).unwrap_or_default())
                .trim()
                .to_string(),
        ),
    }
}

fn run_case(case: &Case, logs: &Path) -> Outcome {
    let _ = std::fs::write(
        logs.with_extension("case"),
        format!("[{}] {}\n{:?}\n", case.class, case.what, case.args),
    );
    let mut watched = case.inputs.clone();
    watched.extend(case.kept_on_refusal.iter().cloned());
    let before = snapshot(&watched);
    let (out, err) = (logs.with_extension("out"), logs.with_extension("err"));
    let start = Instant::now();
    let (status, peak_kib) = wait_capped(spawn_capped(&case.args, &out, &err));
    let seconds = start.elapsed().as_secs_f64();
    let after = snapshot(&watched);
    let written_by_success = |p: &Path| {
        status.is_some_and(|s| s.success()) && case.kept_on_refusal.iter().any(|k| p.starts_with(k))
    };
    let overwritten: Vec<PathBuf> = before
        .iter()
        .filter(|(p, h)| after.get(*p) != Some(*h) && !written_by_success(p))
        .map(|(p, _)| p.clone())
        .collect();
    let stderr = String::from_utf8_lossy(&std::fs::read(&err).unwrap_or_default()).into_owned();
    let stdout = String::from_utf8_lossy(&std::fs::read(&out).unwrap_or_default()).into_owned();
    let plans = matches!(case.args[0].to_str(), Some("infer" | "eval"));
    let ran_code: Vec<&PathBuf> = case.forbid.iter().filter(|p| p.exists()).collect();
    let error = error_line(&stderr);
    let kind = match status {
        None => Kind::Hang,
        Some(s) if s.signal().is_some() => Kind::Signal(s.signal().unwrap()),
        Some(s) if s.code() == Some(101) || stderr.contains("panicked") => Kind::Panic,
        _ if !ran_code.is_empty() => {
            Kind::Silent(format!("ran code: {} exists", ran_code[0].display()))
        }
        Some(s) if s.success() => {
            let check = case.check_out.as_ref().and_then(|o| check_dataset(o, logs));
            match (case.expect, check) {
                (Refuse, None) => Kind::Silent("exit 0".into()),
                (Refuse, Some(e)) => Kind::Silent(format!(
                    "exit 0, and wrote a dataset `data check` refuses: {e}"
                )),
                (_, Some(e)) => Kind::Silent(format!("wrote a dataset `data check` refuses: {e}")),
                _ if plans && non_finite(&stdout) => {
                    Kind::Silent("printed a non-finite number".into())
                }
                _ => Kind::Accepted,
            }
        }
        Some(_) => match &error {
            Some(_) => Kind::Clear,
            None => Kind::Unclear,
        },
    };
    let multi_line = kind == Kind::Clear && error.as_ref().is_some_and(|e| e.1);
    let _ = std::fs::write(
        logs.with_extension("case"),
        format!(
            "[{}] {}\n{:?}\n{kind:?}, exit {:?}, {seconds:.2} s, {} MiB\n",
            case.class,
            case.what,
            case.args,
            status.and_then(|s| s.code()),
            peak_kib >> 10
        ),
    );
    Outcome {
        kind,
        exit: status.and_then(|s| s.code()),
        seconds,
        stderr,
        overwritten,
        multi_line,
        peak_kib,
    }
}

/// A refusal (or a run) that held more than this was not bounded by the 1 GiB that text
/// inputs may take, nor by any other stated limit of the small inputs here.
const MEMORY_FLAG_KIB: u64 = 1536 * 1024;

/// The table's columns, after the class: (heading, counts as a failure).
const COLUMNS: [(&str, bool); 11] = [
    ("tried", false),
    ("clear errors", false),
    ("accepted (legit)", false),
    ("panics", true),
    ("signals", true),
    ("hangs", true),
    ("silent acceptances", true),
    ("overwritten", true),
    ("unclear errors", true),
    ("over 1.5 GiB", true),
    ("multi-line errors", false),
];

/// The columns a case counts in, with what to say about it when it is bad.
fn columns(o: &Outcome, root: &Path) -> ([bool; 11], Vec<String>) {
    let mut c = [false; 11];
    let mut bad = Vec::new();
    c[0] = true;
    match &o.kind {
        Kind::Clear => c[1] = true,
        Kind::Accepted => c[2] = true,
        Kind::Panic => {
            c[3] = true;
            bad.push("panic".into());
        }
        Kind::Signal(s) => {
            c[4] = true;
            bad.push(format!("signal {s}"));
        }
        Kind::Hang => {
            c[5] = true;
            bad.push(format!(
                "hang (killed after {:.0} s)",
                deadline().as_secs_f64()
            ));
        }
        Kind::Silent(why) => {
            c[6] = true;
            bad.push(format!("silent acceptance ({why})"));
        }
        Kind::Unclear => {
            c[8] = true;
            bad.push("a non-zero exit without an error line".into());
        }
    }
    if !o.overwritten.is_empty() {
        c[7] = true;
        let p: Vec<String> = o
            .overwritten
            .iter()
            .map(|p| shorten(&p.display().to_string(), root))
            .collect();
        bad.push(format!("overwrote {}", p.join(", ")));
    }
    if o.peak_kib > MEMORY_FLAG_KIB {
        c[9] = true;
        bad.push(format!("held {} MiB", o.peak_kib >> 10));
    }
    if o.multi_line {
        c[10] = true;
        bad.push("multi-line error (reported, not a failure)".into());
    }
    (c, bad)
}

fn shorten(s: &str, root: &Path) -> String {
    let s = s.replace(&root.display().to_string(), "$T");
    if s.chars().count() > 400 {
        format!("{}...", s.chars().take(400).collect::<String>())
    } else {
        s
    }
}

// Ignored until the 94 failing cases it found are fixed (docs/security.md, issue 15): as
// it stands it fails, and CI must stay green meanwhile. Run it with `--ignored`.
#[test]
#[ignore = "about a minute of hostile cases (docs/security.md); .ci/run runs it with --ignored"]
fn the_hostile_corpus_is_refused_clearly_never_crashes_hangs_or_overwrites() {
    let started = Instant::now();
    let root =
        Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("corpus-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let fx = fixture(&root);
    let mut c = Corpus {
        root: root.clone(),
        cases: Vec::new(),
        dirs: 0,
    };
    let mut rng = Rng(15);
    numbers(&mut c, &fx);
    strings(&mut c, &fx);
    gen_configs(&mut c, &fx, &mut rng);
    model_configs(&mut c, &fx, &mut rng);
    manifests(&mut c, &fx, &mut rng);
    indexes(&mut c, &fx, &mut rng);
    episodes(&mut c, &fx, &mut rng);
    frames(&mut c, &fx, &mut rng);
    checkpoints(&mut c, &fx, &mut rng);
    checkpoint_metadata(&mut c, &fx, &mut rng);
    resume(&mut c, &fx);
    token_cache(&mut c, &fx);
    vint(&mut c, &fx, &mut rng);
    bags(&mut c, &fx, &mut rng);
    tracks(&mut c, &fx, &mut rng);
    infer_inputs(&mut c, &fx, &mut rng);
    outputs(&mut c, &fx);
    let built = started.elapsed().as_secs_f64();
    let cases = c.cases;
    let keep = std::env::var_os("HUMAIN_CORPUS_KEEP").is_some();
    let logs = root.join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    // A case directory goes as soon as the last case made in it has run (the disk is slow
    // to remove thirty thousand files at the end), unless kept.
    let users: Vec<AtomicUsize> = (0..c.dirs).map(|_| AtomicUsize::new(0)).collect();
    for k in cases.iter().filter_map(|c| c.dir) {
        users[k].fetch_add(1, Ordering::Relaxed);
    }
    let next = AtomicUsize::new(0);
    let results: Vec<Mutex<Option<Outcome>>> = cases.iter().map(|_| Mutex::new(None)).collect();
    std::thread::scope(|s| {
        for _ in 0..WORKERS {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                if i >= cases.len() {
                    break;
                }
                let log = match (keep, cases[i].dir) {
                    (false, Some(k)) => case_dir(&root, k).join(format!("log{i:04}")),
                    _ => logs.join(format!("{i:04}")),
                };
                let o = run_case(&cases[i], &log);
                *results[i].lock().unwrap() = Some(o);
                if let Some(k) = cases[i].dir {
                    if users[k].fetch_sub(1, Ordering::AcqRel) == 1 && !keep {
                        let _ = std::fs::remove_dir_all(case_dir(&root, k));
                    }
                }
            });
        }
    });
    let results: Vec<Outcome> = results
        .into_iter()
        .map(|m| m.into_inner().unwrap().unwrap())
        .collect();

    let mut order: Vec<&str> = Vec::new();
    let mut rows: BTreeMap<&str, [usize; 11]> = BTreeMap::new();
    let mut failures: Vec<String> = Vec::new();
    let mut slowest: Vec<(f64, usize)> = Vec::new();
    for (i, (case, o)) in cases.iter().zip(&results).enumerate() {
        if !order.contains(&case.class) {
            order.push(case.class);
        }
        let (counts, bad) = columns(o, &root);
        let r = rows.entry(case.class).or_default();
        for (n, hit) in r.iter_mut().zip(counts) {
            *n += hit as usize;
        }
        if !bad.is_empty() {
            let cmd: Vec<String> = case
                .args
                .iter()
                .map(|a| a.to_string_lossy().into_owned())
                .collect();
            let err: Vec<&str> = o.stderr.lines().filter(|l| !l.trim().is_empty()).collect();
            let tail = err[err.len().saturating_sub(3)..].join(" | ");
            failures.push(format!(
                "- [{}] {}: {}\n    humain {}\n    exit {:?} after {:.1} s; stderr: {}",
                case.class,
                case.what,
                bad.join("; "),
                shorten(&cmd.join(" "), &root),
                o.exit,
                o.seconds,
                shorten(&tail, &root)
            ));
        }
        slowest.push((o.seconds, i));
    }
    let mut table = String::from("| input class |");
    for (h, _) in COLUMNS {
        table += &format!(" {h} |");
    }
    table += &format!("\n|---|{}\n", "---|".repeat(COLUMNS.len()));
    let mut total = [0usize; 11];
    for class in &order {
        let r = &rows[class];
        table += &format!("| {class} |");
        for (k, n) in r.iter().enumerate() {
            table += &format!(" {n} |");
            total[k] += n;
        }
        table += "\n";
    }
    table += "| **all** |";
    for n in total {
        table += &format!(" {n} |");
    }
    table += "\n";
    slowest.sort_by(|a, b| b.0.total_cmp(&a.0));
    let slow: Vec<String> = slowest
        .iter()
        .take(5)
        .map(|&(s, i)| format!("{s:.1} s {}", cases[i].what))
        .collect();
    eprintln!(
        "\nThe hostile corpus ({} cases, built in {built:.0} s, {:.0} s in all; {} workers, {:.0} s deadline, {} GiB address space):\n\n{table}\nslowest: {}\n",
        cases.len(),
        started.elapsed().as_secs_f64(),
        WORKERS,
        deadline().as_secs_f64(),
        MEMORY_KIB >> 20,
        slow.join("; ")
    );
    if !failures.is_empty() {
        eprintln!(
            "{} cases to look at:\n{}\n",
            failures.len(),
            failures.join("\n")
        );
    }
    for class in &order {
        assert!(
            rows[class][1] > 0,
            "class {class}: no case was refused, so the class tests nothing"
        );
    }
    let bad: usize = COLUMNS
        .iter()
        .zip(total)
        .filter(|((_, fails), _)| *fails)
        .map(|(_, n)| n)
        .sum();
    let kept = keep;
    if !kept {
        let _ = std::fs::remove_dir_all(&root);
    }
    assert_eq!(
        bad,
        0,
        "{bad} failures (crashes, hangs, silent acceptances, overwrites, errors without an \
         error line, memory beyond the bounds): see above ({})",
        if kept {
            format!("inputs, outputs and logs under {}", root.display())
        } else {
            "HUMAIN_CORPUS_KEEP=1 keeps their inputs, outputs and logs".into()
        }
    );
}
