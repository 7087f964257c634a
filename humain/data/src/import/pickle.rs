//! A reader of Python pickle streams that accepts only data.
//!
//! Written from the opcode documentation of the pickle protocol (protocols 0 to 5), not from
//! any implementation. A pickle is a program for a small stack machine; the standard
//! unpickler will import and call any global the stream names, so loading an untrusted
//! pickle can run arbitrary code. This reader never imports or calls anything: it knows a
//! short list of NumPy and codec globals and *interprets* them as data constructors.
//!
//! Accepted: dicts (string or int keys, insertion order kept), lists, tuples, `str`, `bytes`,
//! `bytearray`, ints that fit an `i64` (including `LONG1`/`LONG4`), floats, bools, `None`,
//! and NumPy arrays and scalars pickled by NumPy (`numpy[._]core.multiarray._reconstruct` +
//! `numpy.ndarray` + `numpy.dtype` with `BUILD` states; the protocol-5
//! `numpy[._]core.numeric._frombuffer` form with in-band `BYTEARRAY8` or out-of-band
//! `NEXT_BUFFER` buffers; `numpy[._]core.multiarray.scalar`), with dtypes
//! bool/uint8/int32/int64/float32/float64, little- or big-endian, C or Fortran order.
//! `_codecs.encode(str, "latin1")` is accepted because protocol-2 pickles written by Python 3
//! use it to spell `bytes`; `builtins.bytes` and `builtins.bytearray` (with no argument, a
//! `bytes`, or a `str` and `"latin-1"`) likewise.
//!
//! Refused, with an error naming the opcode or class and the byte offset: every other
//! global (`GLOBAL`, `STACK_GLOBAL`), `INST`, `OBJ`, `NEWOBJ`, `NEWOBJ_EX`, `PERSID`,
//! `BINPERSID`, `EXT1/2/4`, sets, `BUILD` on anything but a NumPy array or dtype, object
//! (`O`) and structured dtypes, and integers beyond `i64`.
//!
//! Safety against hostile input: every length read from the stream is checked against the
//! bytes that remain before anything is allocated; the machine's stack and memo grow by at
//! most one entry per opcode; containers live in an arena and refer to each other by index,
//! so deep nesting cannot overflow the Rust stack while parsing; the final conversion to a
//! [`PyValue`] tree is limited to [`MAX_DEPTH`] levels (which also catches self-referencing
//! containers) and to an output budget proportional to the input size (which catches
//! exponential blow-up through shared memo references).

use std::collections::HashMap;
use std::fmt;
use std::rc::Rc;

/// Deepest nesting of containers accepted in the result (also stops reference cycles).
pub const MAX_DEPTH: usize = 256;

/// A value read from a pickle.
#[derive(Clone, Debug, PartialEq)]
pub enum PyValue {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
    /// `bytes`, `bytearray`, and Python 2 `str` that is not valid UTF-8.
    Bytes(Vec<u8>),
    List(Vec<PyValue>),
    Tuple(Vec<PyValue>),
    /// Entries in insertion order (a repeated key keeps its first position, last value).
    Dict(Vec<(DictKey, PyValue)>),
    Array(NdArray),
}

/// Keys of a pickled dict: only strings and ints are accepted.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum DictKey {
    Str(String),
    Int(i64),
}

/// Element types of NumPy arrays this reader accepts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dtype {
    Bool,
    U8,
    I32,
    I64,
    F32,
    F64,
}

impl Dtype {
    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            Dtype::Bool | Dtype::U8 => 1,
            Dtype::I32 | Dtype::F32 => 4,
            Dtype::I64 | Dtype::F64 => 8,
        }
    }
}

/// Typed elements of an array, always in C (row-major) order.
#[derive(Clone, Debug, PartialEq)]
pub enum ArrayData {
    Bool(Vec<bool>),
    U8(Vec<u8>),
    I32(Vec<i32>),
    I64(Vec<i64>),
    F32(Vec<f32>),
    F64(Vec<f64>),
}

/// A NumPy array. `data` is in C order whatever the order of the pickled array.
#[derive(Clone, Debug, PartialEq)]
pub struct NdArray {
    pub dtype: Dtype,
    pub shape: Vec<usize>,
    pub data: ArrayData,
}

impl NdArray {
    /// Number of elements.
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// All elements converted to `f64` (bools as 0/1), in C order.
    pub fn to_f64(&self) -> Vec<f64> {
        match &self.data {
            ArrayData::Bool(v) => v.iter().map(|&b| b as u8 as f64).collect(),
            ArrayData::U8(v) => v.iter().map(|&x| x as f64).collect(),
            ArrayData::I32(v) => v.iter().map(|&x| x as f64).collect(),
            ArrayData::I64(v) => v.iter().map(|&x| x as f64).collect(),
            ArrayData::F32(v) => v.iter().map(|&x| x as f64).collect(),
            ArrayData::F64(v) => v.clone(),
        }
    }
}

impl PyValue {
    /// The value stored under a string key, if this is a dict.
    pub fn get(&self, key: &str) -> Option<&PyValue> {
        match self {
            PyValue::Dict(entries) => entries.iter().find_map(|(k, v)| match k {
                DictKey::Str(s) if s == key => Some(v),
                _ => None,
            }),
            _ => None,
        }
    }

    /// The value stored under an int key, if this is a dict.
    pub fn get_int(&self, key: i64) -> Option<&PyValue> {
        match self {
            PyValue::Dict(entries) => entries.iter().find_map(|(k, v)| match k {
                DictKey::Int(i) if *i == key => Some(v),
                _ => None,
            }),
            _ => None,
        }
    }

    pub fn as_str(&self) -> Option<&str> {
        match self {
            PyValue::Str(s) => Some(s),
            _ => None,
        }
    }

    /// The items of a list or a tuple.
    pub fn as_seq(&self) -> Option<&[PyValue]> {
        match self {
            PyValue::List(v) | PyValue::Tuple(v) => Some(v),
            _ => None,
        }
    }

    /// A short name of the value's Python type, for error messages.
    pub fn type_name(&self) -> &'static str {
        match self {
            PyValue::None => "None",
            PyValue::Bool(_) => "bool",
            PyValue::Int(_) => "int",
            PyValue::Float(_) => "float",
            PyValue::Str(_) => "str",
            PyValue::Bytes(_) => "bytes",
            PyValue::List(_) => "list",
            PyValue::Tuple(_) => "tuple",
            PyValue::Dict(_) => "dict",
            PyValue::Array(_) => "numpy.ndarray",
        }
    }

    /// A number as `f64` (ints, floats, bools).
    pub fn as_f64(&self) -> Option<f64> {
        match *self {
            PyValue::Int(i) => Some(i as f64),
            PyValue::Float(f) => Some(f),
            PyValue::Bool(b) => Some(b as u8 as f64),
            _ => None,
        }
    }

    /// A numeric array or (nested) list/tuple of numbers as shape + C-order `f64` values.
    /// Nested sequences must be rectangular. `None` for anything else.
    pub fn to_f64_array(&self) -> Option<(Vec<usize>, Vec<f64>)> {
        match self {
            PyValue::Array(a) => Some((a.shape.clone(), a.to_f64())),
            PyValue::List(items) | PyValue::Tuple(items) => {
                let mut inner_shape: Option<Vec<usize>> = None;
                let mut out = Vec::new();
                for it in items {
                    let (shape, vals) = match it.as_f64() {
                        Some(x) => (Vec::new(), vec![x]),
                        None => it.to_f64_array()?,
                    };
                    match &inner_shape {
                        None => inner_shape = Some(shape),
                        Some(s) if *s == shape => {}
                        Some(_) => return None,
                    }
                    out.extend(vals);
                }
                let mut shape = vec![items.len()];
                shape.extend(inner_shape.unwrap_or_default());
                Some((shape, out))
            }
            _ => None,
        }
    }
}

/// Why a pickle was refused. `offset` is the byte offset of the opcode concerned.
#[derive(Clone, Debug, PartialEq)]
pub struct PickleError {
    pub offset: usize,
    pub message: String,
}

impl fmt::Display for PickleError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "pickle: at byte {}: {}", self.offset, self.message)
    }
}

impl std::error::Error for PickleError {}

/// Read one pickle (up to its `STOP`) from `data`. Trailing bytes after `STOP` are ignored,
/// as Python does.
pub fn from_bytes(data: &[u8]) -> Result<PyValue, PickleError> {
    from_bytes_with_buffers(data, &[])
}

/// As [`from_bytes`], with the out-of-band buffers of a protocol-5 pickle (the ones Python's
/// `buffer_callback` received), consumed in order by `NEXT_BUFFER`.
pub fn from_bytes_with_buffers(data: &[u8], buffers: &[&[u8]]) -> Result<PyValue, PickleError> {
    let mut m = Machine {
        data,
        pos: 0,
        op_pos: 0,
        stack: Vec::new(),
        marks: Vec::new(),
        memo: HashMap::new(),
        objs: Vec::new(),
        buffers,
        next_buffer: 0,
    };
    let top = m.run()?;
    let mut conv = Converter {
        objs: &m.objs,
        budget: data.len().saturating_mul(16).saturating_add(4096),
    };
    conv.convert(&top, 0).map_err(|message| PickleError {
        offset: m.op_pos,
        message,
    })
}

/// Read a pickle file.
pub fn from_path(path: &std::path::Path) -> humain_schema::Result<PyValue> {
    use humain_schema::Error;
    let bytes = humain_safetensors::read_regular_file(path, crate::files::MAX_TEXT_BYTES)
        .map_err(|e| Error::io(path, e))?;
    from_bytes(&bytes).map_err(|e| Error::format(path, e.to_string()))
}

// ---------------------------------------------------------------------------------------
// The machine.

/// Globals this reader knows how to interpret as data constructors.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Global {
    Reconstruct,
    NdArrayClass,
    DtypeClass,
    Scalar,
    FromBuffer,
    CodecsEncode,
    ByteArray,
    Bytes,
}

/// A value on the stack or in the memo. Containers live in the arena (`Obj`).
#[derive(Clone, Debug)]
enum Val {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(Rc<str>),
    Bytes(Rc<[u8]>),
    /// Python 2 `str` (STRING/BINSTRING/SHORT_BINSTRING): bytes that become `Str` if UTF-8.
    Str8(Rc<[u8]>),
    Obj(usize),
    Global(Global),
}

#[derive(Debug)]
enum Obj {
    List(Vec<Val>),
    Tuple(Vec<Val>),
    Dict(Vec<(DictKey, Val)>, HashMap<DictKey, usize>),
    /// An ndarray made by `_reconstruct`, filled in by `BUILD`.
    Array(Option<Rc<NdArray>>),
    /// A dtype made by `numpy.dtype(code, False, True)`; `BUILD` sets the byte order.
    Dtype {
        dtype: Dtype,
        big_endian: bool,
    },
}

struct Machine<'a> {
    data: &'a [u8],
    pos: usize,
    op_pos: usize,
    stack: Vec<Val>,
    marks: Vec<usize>,
    memo: HashMap<u64, Val>,
    objs: Vec<Obj>,
    buffers: &'a [&'a [u8]],
    next_buffer: usize,
}

type R<T> = Result<T, PickleError>;

fn opname(op: u8) -> &'static str {
    match op {
        b'(' => "MARK",
        b'.' => "STOP",
        b'0' => "POP",
        b'1' => "POP_MARK",
        b'2' => "DUP",
        b'F' => "FLOAT",
        b'I' => "INT",
        b'J' => "BININT",
        b'K' => "BININT1",
        b'L' => "LONG",
        b'M' => "BININT2",
        b'N' => "NONE",
        b'P' => "PERSID",
        b'Q' => "BINPERSID",
        b'R' => "REDUCE",
        b'S' => "STRING",
        b'T' => "BINSTRING",
        b'U' => "SHORT_BINSTRING",
        b'V' => "UNICODE",
        b'X' => "BINUNICODE",
        b'a' => "APPEND",
        b'b' => "BUILD",
        b'c' => "GLOBAL",
        b'd' => "DICT",
        b'}' => "EMPTY_DICT",
        b'e' => "APPENDS",
        b'g' => "GET",
        b'h' => "BINGET",
        b'i' => "INST",
        b'j' => "LONG_BINGET",
        b'l' => "LIST",
        b']' => "EMPTY_LIST",
        b'o' => "OBJ",
        b'p' => "PUT",
        b'q' => "BINPUT",
        b'r' => "LONG_BINPUT",
        b's' => "SETITEM",
        b't' => "TUPLE",
        b')' => "EMPTY_TUPLE",
        b'u' => "SETITEMS",
        b'G' => "BINFLOAT",
        b'B' => "BINBYTES",
        b'C' => "SHORT_BINBYTES",
        0x80 => "PROTO",
        0x81 => "NEWOBJ",
        0x82 => "EXT1",
        0x83 => "EXT2",
        0x84 => "EXT4",
        0x85 => "TUPLE1",
        0x86 => "TUPLE2",
        0x87 => "TUPLE3",
        0x88 => "NEWTRUE",
        0x89 => "NEWFALSE",
        0x8a => "LONG1",
        0x8b => "LONG4",
        0x8c => "SHORT_BINUNICODE",
        0x8d => "BINUNICODE8",
        0x8e => "BINBYTES8",
        0x8f => "EMPTY_SET",
        0x90 => "ADDITEMS",
        0x91 => "FROZENSET",
        0x92 => "NEWOBJ_EX",
        0x93 => "STACK_GLOBAL",
        0x94 => "MEMOIZE",
        0x95 => "FRAME",
        0x96 => "BYTEARRAY8",
        0x97 => "NEXT_BUFFER",
        0x98 => "READONLY_BUFFER",
        _ => "unknown",
    }
}

impl<'a> Machine<'a> {
    fn err<T>(&self, msg: impl Into<String>) -> R<T> {
        Err(PickleError {
            offset: self.op_pos,
            message: msg.into(),
        })
    }

    fn take(&mut self, n: usize) -> R<&'a [u8]> {
        let rest = self.data.len() - self.pos;
        if n > rest {
            return self.err(format!(
                "truncated: {} needs {n} bytes, only {rest} remain",
                opname(self.data[self.op_pos])
            ));
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn u8(&mut self) -> R<u8> {
        Ok(self.take(1)?[0])
    }
    fn u16(&mut self) -> R<u16> {
        Ok(u16::from_le_bytes(self.take(2)?.try_into().unwrap()))
    }
    fn u32(&mut self) -> R<u32> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().unwrap()))
    }
    fn i32(&mut self) -> R<i32> {
        Ok(i32::from_le_bytes(self.take(4)?.try_into().unwrap()))
    }
    fn u64(&mut self) -> R<u64> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().unwrap()))
    }

    /// A length read from the stream, checked against what remains.
    fn len_checked(&self, n: u64) -> R<usize> {
        let rest = (self.data.len() - self.pos) as u64;
        if n > rest {
            return self.err(format!(
                "truncated: {} declares {n} bytes, only {rest} remain",
                opname(self.data[self.op_pos])
            ));
        }
        Ok(n as usize)
    }

    /// A newline-terminated argument of the text opcodes (without the newline).
    fn line(&mut self) -> R<&'a [u8]> {
        let rest = &self.data[self.pos..];
        match rest.iter().position(|&b| b == b'\n') {
            Some(i) => {
                self.pos += i + 1;
                Ok(&rest[..i])
            }
            None => self.err(format!(
                "truncated: {} argument has no terminating newline",
                opname(self.data[self.op_pos])
            )),
        }
    }

    fn line_str(&mut self) -> R<&'a str> {
        let l = self.line()?;
        match std::str::from_utf8(l) {
            Ok(s) => Ok(s),
            Err(_) => self.err("text argument is not valid UTF-8"),
        }
    }

    fn push(&mut self, v: Val) {
        self.stack.push(v);
    }

    fn pop(&mut self) -> R<Val> {
        let floor = self.marks.last().copied().unwrap_or(0);
        if self.stack.len() <= floor {
            return self.err(format!(
                "{}: stack underflow",
                opname(self.data[self.op_pos])
            ));
        }
        Ok(self.stack.pop().unwrap())
    }

    fn top(&self) -> R<&Val> {
        let floor = self.marks.last().copied().unwrap_or(0);
        if self.stack.len() <= floor {
            return self.err(format!(
                "{}: stack underflow",
                opname(self.data[self.op_pos])
            ));
        }
        Ok(self.stack.last().unwrap())
    }

    /// Pop everything above the topmost mark, and the mark.
    fn pop_mark(&mut self) -> R<Vec<Val>> {
        match self.marks.pop() {
            Some(m) => Ok(self.stack.split_off(m)),
            None => self.err(format!(
                "{}: no MARK on the stack",
                opname(self.data[self.op_pos])
            )),
        }
    }

    fn new_obj(&mut self, o: Obj) -> Val {
        self.objs.push(o);
        Val::Obj(self.objs.len() - 1)
    }

    fn memo_get(&self, idx: u64) -> R<Val> {
        match self.memo.get(&idx) {
            Some(v) => Ok(v.clone()),
            None => self.err(format!("memo key {idx} was never stored")),
        }
    }

    fn memo_put(&mut self, idx: u64) -> R<()> {
        let v = self.top()?.clone();
        self.memo.insert(idx, v);
        Ok(())
    }

    fn key(&self, v: &Val) -> R<DictKey> {
        match v {
            Val::Str(s) => Ok(DictKey::Str(s.to_string())),
            Val::Str8(b) => match std::str::from_utf8(b) {
                Ok(s) => Ok(DictKey::Str(s.to_string())),
                Err(_) => self.err("dict key is a byte string that is not UTF-8"),
            },
            Val::Int(i) => Ok(DictKey::Int(*i)),
            other => self.err(format!(
                "dict key must be a str or an int, found {}",
                self.kind(other)
            )),
        }
    }

    fn kind(&self, v: &Val) -> &'static str {
        match v {
            Val::None => "None",
            Val::Bool(_) => "bool",
            Val::Int(_) => "int",
            Val::Float(_) => "float",
            Val::Str(_) | Val::Str8(_) => "str",
            Val::Bytes(_) => "bytes",
            Val::Global(_) => "global",
            Val::Obj(i) => match &self.objs[*i] {
                Obj::List(_) => "list",
                Obj::Tuple(_) => "tuple",
                Obj::Dict(..) => "dict",
                Obj::Array(_) => "ndarray",
                Obj::Dtype { .. } => "dtype",
            },
        }
    }

    fn set_items(&mut self, dict: &Val, items: Vec<Val>) -> R<()> {
        if !items.len().is_multiple_of(2) {
            return self.err("SETITEMS with an odd number of items");
        }
        let mut pairs = Vec::with_capacity(items.len() / 2);
        let mut it = items.into_iter();
        while let (Some(k), Some(v)) = (it.next(), it.next()) {
            pairs.push((self.key(&k)?, v));
        }
        let idx = match dict {
            Val::Obj(i) if matches!(self.objs[*i], Obj::Dict(..)) => *i,
            other => {
                let k = self.kind(other);
                return self.err(format!("SETITEM(S) on a {k}, not a dict"));
            }
        };
        if let Obj::Dict(entries, index) = &mut self.objs[idx] {
            for (k, v) in pairs {
                match index.get(&k) {
                    Some(&at) => entries[at].1 = v,
                    None => {
                        index.insert(k.clone(), entries.len());
                        entries.push((k, v));
                    }
                }
            }
        }
        Ok(())
    }

    fn append(&mut self, list: &Val, items: Vec<Val>) -> R<()> {
        match list {
            Val::Obj(i) if matches!(self.objs[*i], Obj::List(_)) => {
                if let Obj::List(v) = &mut self.objs[*i] {
                    v.extend(items);
                }
                Ok(())
            }
            other => {
                let k = self.kind(other);
                self.err(format!("APPEND(S) on a {k}, not a list"))
            }
        }
    }

    fn resolve_global(&self, module: &str, name: &str) -> R<Global> {
        let g = match (module, name) {
            ("numpy.core.multiarray" | "numpy._core.multiarray", "_reconstruct") => {
                Global::Reconstruct
            }
            ("numpy.core.multiarray" | "numpy._core.multiarray", "scalar") => Global::Scalar,
            ("numpy.core.numeric" | "numpy._core.numeric", "_frombuffer") => Global::FromBuffer,
            ("numpy", "ndarray") => Global::NdArrayClass,
            ("numpy", "dtype") => Global::DtypeClass,
            ("_codecs", "encode") => Global::CodecsEncode,
            ("builtins" | "__builtin__", "bytearray") => Global::ByteArray,
            // Protocol 2 writes an empty `bytes` as `bytes()`.
            ("builtins" | "__builtin__", "bytes") => Global::Bytes,
            _ => {
                return self.err(format!(
                    "{} of {module}.{name} refused: only data (and NumPy arrays) may be unpickled",
                    opname(self.data[self.op_pos])
                ))
            }
        };
        Ok(g)
    }

    fn as_text(&self, v: &Val) -> Option<String> {
        match v {
            Val::Str(s) => Some(s.to_string()),
            Val::Str8(b) => std::str::from_utf8(b).ok().map(str::to_string),
            _ => None,
        }
    }

    fn as_bytes(&self, v: &Val) -> Option<Rc<[u8]>> {
        match v {
            Val::Bytes(b) | Val::Str8(b) => Some(b.clone()),
            _ => None,
        }
    }

    fn tuple_items(&self, v: &Val) -> R<Vec<Val>> {
        match v {
            Val::Obj(i) => match &self.objs[*i] {
                Obj::Tuple(t) => Ok(t.clone()),
                _ => self.err(format!("expected a tuple, found {}", self.kind(v))),
            },
            _ => self.err(format!("expected a tuple, found {}", self.kind(v))),
        }
    }

    fn shape(&self, v: &Val) -> R<Vec<usize>> {
        let items = match v {
            Val::Int(n) => vec![Val::Int(*n)],
            _ => self.tuple_items(v)?,
        };
        let mut shape = Vec::with_capacity(items.len());
        for it in items {
            match it {
                Val::Int(n) if n >= 0 => shape.push(n as usize),
                _ => return self.err("array shape must be a tuple of non-negative ints"),
            }
        }
        Ok(shape)
    }

    fn dtype_of(&self, v: &Val) -> R<(Dtype, bool)> {
        match v {
            Val::Obj(i) => match self.objs[*i] {
                Obj::Dtype { dtype, big_endian } => Ok((dtype, big_endian)),
                _ => self.err(format!("expected a dtype, found {}", self.kind(v))),
            },
            _ => self.err(format!("expected a dtype, found {}", self.kind(v))),
        }
    }

    fn reduce(&mut self, callable: Val, args: Val) -> R<Val> {
        let g = match callable {
            Val::Global(g) => g,
            other => {
                let k = self.kind(&other);
                return self.err(format!("REDUCE: calling a {k} is refused"));
            }
        };
        let args = self.tuple_items(&args)?;
        match g {
            Global::Reconstruct => {
                // _reconstruct(numpy.ndarray, (0,), b'b'): an empty array that BUILD fills.
                if args.len() != 3 || !matches!(args[0], Val::Global(Global::NdArrayClass)) {
                    return self.err("_reconstruct is only accepted with numpy.ndarray");
                }
                Ok(self.new_obj(Obj::Array(None)))
            }
            Global::DtypeClass => {
                let code = match args.first().and_then(|a| self.as_text(a)) {
                    Some(c) => c,
                    None => return self.err("numpy.dtype needs a type code string"),
                };
                let (dtype, big) = match parse_dtype_code(&code) {
                    Some(d) => d,
                    None => {
                        return self.err(format!(
                            "numpy dtype {code:?} refused: only bool, uint8, int32, int64, \
                             float32 and float64 are accepted"
                        ))
                    }
                };
                Ok(self.new_obj(Obj::Dtype {
                    dtype,
                    big_endian: big,
                }))
            }
            Global::Scalar => {
                if args.len() != 2 {
                    return self.err("numpy scalar needs (dtype, bytes)");
                }
                let (dtype, big) = self.dtype_of(&args[0])?;
                let raw = match self.as_bytes(&args[1]) {
                    Some(b) => b,
                    None => return self.err("numpy scalar data must be bytes"),
                };
                if raw.len() != dtype.size() {
                    return self.err(format!(
                        "numpy scalar of {dtype:?} has {} bytes of data",
                        raw.len()
                    ));
                }
                let a = decode_elements(dtype, big, &raw, &[], false);
                Ok(match a.data {
                    ArrayData::Bool(v) => Val::Bool(v[0]),
                    ArrayData::U8(v) => Val::Int(v[0] as i64),
                    ArrayData::I32(v) => Val::Int(v[0] as i64),
                    ArrayData::I64(v) => Val::Int(v[0]),
                    ArrayData::F32(v) => Val::Float(v[0] as f64),
                    ArrayData::F64(v) => Val::Float(v[0]),
                })
            }
            Global::FromBuffer => {
                // _frombuffer(buffer, dtype, shape, order)
                if args.len() != 4 {
                    return self.err("_frombuffer needs (buffer, dtype, shape, order)");
                }
                let raw = match self.as_bytes(&args[0]) {
                    Some(b) => b,
                    None => return self.err("_frombuffer: the buffer must be bytes"),
                };
                let (dtype, big) = self.dtype_of(&args[1])?;
                let shape = self.shape(&args[2])?;
                let fortran = match self.as_text(&args[3]).as_deref() {
                    Some("C") => false,
                    Some("F") => true,
                    _ => return self.err("_frombuffer: order must be 'C' or 'F'"),
                };
                let a = self.make_array(dtype, big, &shape, &raw, fortran)?;
                Ok(self.new_obj(Obj::Array(Some(Rc::new(a)))))
            }
            Global::CodecsEncode => {
                let ok_enc = matches!(
                    args.get(1).and_then(|a| self.as_text(a)).as_deref(),
                    Some("latin1" | "latin-1" | "iso-8859-1")
                );
                let s = match args.first() {
                    Some(Val::Str(s)) if args.len() == 2 && ok_enc => s.clone(),
                    _ => {
                        return self.err("_codecs.encode is only accepted as encode(str, 'latin1')")
                    }
                };
                let mut out = Vec::with_capacity(s.len());
                for c in s.chars() {
                    if (c as u32) > 0xff {
                        return self.err("_codecs.encode: character outside latin-1");
                    }
                    out.push(c as u32 as u8);
                }
                Ok(Val::Bytes(out.into()))
            }
            Global::ByteArray | Global::Bytes => match args.as_slice() {
                [] => Ok(Val::Bytes(Rc::from(Vec::new()))),
                [b] if self.as_bytes(b).is_some() => Ok(Val::Bytes(self.as_bytes(b).unwrap())),
                [s, enc] => {
                    let t = self.new_obj(Obj::Tuple(vec![s.clone(), enc.clone()]));
                    self.reduce(Val::Global(Global::CodecsEncode), t)
                }
                _ => self.err("bytes(...) or bytearray(...) with unsupported arguments"),
            },
            Global::NdArrayClass => self.err("calling numpy.ndarray directly is refused"),
        }
    }

    fn make_array(
        &self,
        dtype: Dtype,
        big: bool,
        shape: &[usize],
        raw: &[u8],
        fortran: bool,
    ) -> R<NdArray> {
        let n = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
        let need = n.and_then(|n| n.checked_mul(dtype.size()));
        match need {
            Some(need) if need == raw.len() => {}
            _ => {
                return self.err(format!(
                    "array of shape {shape:?} and dtype {dtype:?} needs {} bytes, data has {}",
                    need.map(|n| n.to_string())
                        .unwrap_or_else(|| "too many".into()),
                    raw.len()
                ))
            }
        }
        Ok(decode_elements(dtype, big, raw, shape, fortran))
    }

    fn build(&mut self, obj: &Val, state: Val) -> R<()> {
        let idx = match obj {
            Val::Obj(i) => *i,
            other => {
                let k = self.kind(other);
                return self.err(format!("BUILD on a {k} refused"));
            }
        };
        match self.objs[idx] {
            Obj::Dtype { dtype, .. } => {
                // (version, byteorder, subarray, names, fields, elsize, alignment, flags[, metadata])
                let st = self.tuple_items(&state)?;
                let order = st.get(1).and_then(|v| self.as_text(v));
                let big = match order.as_deref() {
                    Some("<") | Some("|") | Some("=") => false,
                    Some(">") => true,
                    _ => return self.err("dtype state without a byte order"),
                };
                for v in st.iter().skip(2) {
                    if !matches!(v, Val::None | Val::Int(_)) {
                        return self.err("structured or sub-array dtypes are refused");
                    }
                }
                self.objs[idx] = Obj::Dtype {
                    dtype,
                    big_endian: big && dtype.size() > 1,
                };
                Ok(())
            }
            Obj::Array(None) => {
                // (version, shape, dtype, is_fortran, data) or without the version.
                let mut st = self.tuple_items(&state)?;
                if st.len() == 5 {
                    st.remove(0);
                }
                if st.len() != 4 {
                    return self.err("ndarray state must have 4 or 5 items");
                }
                let shape = self.shape(&st[0])?;
                let (dtype, big) = self.dtype_of(&st[1])?;
                let fortran = match st[2] {
                    Val::Bool(b) => b,
                    Val::Int(i) => i != 0,
                    _ => return self.err("ndarray state: is_fortran must be a bool"),
                };
                let raw = match self.as_bytes(&st[3]) {
                    Some(b) => b,
                    None => {
                        return self.err(format!(
                            "ndarray data is a {}, not bytes (object arrays are refused)",
                            self.kind(&st[3])
                        ))
                    }
                };
                let a = self.make_array(dtype, big, &shape, &raw, fortran)?;
                self.objs[idx] = Obj::Array(Some(Rc::new(a)));
                Ok(())
            }
            _ => {
                let k = self.kind(obj);
                self.err(format!("BUILD on a {k} refused"))
            }
        }
    }

    fn run(&mut self) -> R<Val> {
        loop {
            self.op_pos = self.pos;
            if self.pos >= self.data.len() {
                return self.err("truncated: stream ended before STOP");
            }
            let op = self.data[self.pos];
            self.pos += 1;
            match op {
                b'.' => {
                    let v = self.pop()?;
                    if !self.stack.is_empty() || !self.marks.is_empty() {
                        return self.err("STOP with values or marks left on the stack");
                    }
                    return Ok(v);
                }
                0x80 => {
                    let v = self.u8()?;
                    if v > 5 {
                        return self.err(format!("unsupported pickle protocol {v}"));
                    }
                }
                0x95 => {
                    let n = self.u64()?;
                    self.len_checked(n)?;
                }
                b'(' => self.marks.push(self.stack.len()),
                b'0' => {
                    // As Python: POP with nothing above the top mark removes the mark.
                    let floor = self.marks.last().copied().unwrap_or(0);
                    if self.stack.len() > floor {
                        self.stack.pop();
                    } else if self.marks.pop().is_none() {
                        return self.err("POP: stack underflow");
                    }
                }
                b'1' => {
                    self.pop_mark()?;
                }
                b'2' => {
                    let v = self.top()?.clone();
                    self.push(v);
                }
                // Numbers.
                b'N' => self.push(Val::None),
                0x88 => self.push(Val::Bool(true)),
                0x89 => self.push(Val::Bool(false)),
                b'K' => {
                    let v = self.u8()?;
                    self.push(Val::Int(v as i64))
                }
                b'M' => {
                    let v = self.u16()?;
                    self.push(Val::Int(v as i64))
                }
                b'J' => {
                    let v = self.i32()?;
                    self.push(Val::Int(v as i64))
                }
                0x8a | 0x8b => {
                    let n = if op == 0x8a {
                        self.u8()? as u64
                    } else {
                        self.u32()? as u64
                    };
                    let n = self.len_checked(n)?;
                    let b = self.take(n)?;
                    let v = match long_le(b) {
                        Some(v) => v,
                        None => {
                            return self.err(format!("{}: integer does not fit in i64", opname(op)))
                        }
                    };
                    self.push(Val::Int(v));
                }
                b'I' => {
                    let s = self.line_str()?;
                    let v = match s {
                        "00" => Val::Bool(false),
                        "01" => Val::Bool(true),
                        _ => match s.trim().parse::<i64>() {
                            Ok(i) => Val::Int(i),
                            Err(_) => return self.err(format!("INT: bad integer {s:?}")),
                        },
                    };
                    self.push(v);
                }
                b'L' => {
                    let s = self.line_str()?;
                    let t = s.trim().trim_end_matches('L');
                    match t.parse::<i64>() {
                        Ok(i) => self.push(Val::Int(i)),
                        Err(_) => return self.err(format!("LONG: bad or too large integer {s:?}")),
                    }
                }
                b'F' => {
                    let s = self.line_str()?;
                    match s.trim().parse::<f64>() {
                        Ok(f) => self.push(Val::Float(f)),
                        Err(_) => return self.err(format!("FLOAT: bad float {s:?}")),
                    }
                }
                b'G' => {
                    let b = self.take(8)?;
                    self.push(Val::Float(f64::from_be_bytes(b.try_into().unwrap())));
                }
                // Strings and bytes.
                b'X' | 0x8c | 0x8d => {
                    let n = match op {
                        b'X' => self.u32()? as u64,
                        0x8c => self.u8()? as u64,
                        _ => self.u64()?,
                    };
                    let n = self.len_checked(n)?;
                    let b = self.take(n)?;
                    match std::str::from_utf8(b) {
                        Ok(s) => self.push(Val::Str(Rc::from(s))),
                        Err(_) => return self.err(format!("{}: not valid UTF-8", opname(op))),
                    }
                }
                b'V' => {
                    let l = self.line()?;
                    match raw_unicode_escape(l) {
                        Some(s) => self.push(Val::Str(Rc::from(s.as_str()))),
                        None => return self.err("UNICODE: bad escape"),
                    }
                }
                b'B' | b'C' | 0x8e | 0x96 => {
                    let n = match op {
                        b'B' => self.u32()? as u64,
                        b'C' => self.u8()? as u64,
                        _ => self.u64()?,
                    };
                    let n = self.len_checked(n)?;
                    let b = self.take(n)?;
                    self.push(Val::Bytes(Rc::from(b)));
                }
                b'T' | b'U' => {
                    let n = if op == b'T' {
                        let n = self.i32()?;
                        if n < 0 {
                            return self.err("BINSTRING with a negative length");
                        }
                        n as u64
                    } else {
                        self.u8()? as u64
                    };
                    let n = self.len_checked(n)?;
                    let b = self.take(n)?;
                    self.push(Val::Str8(Rc::from(b)));
                }
                b'S' => {
                    let l = self.line()?;
                    match python_string_literal(l) {
                        Some(b) => self.push(Val::Str8(Rc::from(b))),
                        None => return self.err("STRING: not a quoted string literal"),
                    }
                }
                0x97 => {
                    if self.next_buffer >= self.buffers.len() {
                        return self.err(
                            "NEXT_BUFFER: the pickle uses out-of-band buffers that were not supplied",
                        );
                    }
                    let b = self.buffers[self.next_buffer];
                    self.next_buffer += 1;
                    self.push(Val::Bytes(Rc::from(b)));
                }
                0x98 => {
                    if !matches!(self.top()?, Val::Bytes(_)) {
                        return self.err("READONLY_BUFFER on something that is not a buffer");
                    }
                }
                // Containers.
                b']' => {
                    let v = self.new_obj(Obj::List(Vec::new()));
                    self.push(v)
                }
                b'}' => {
                    let v = self.new_obj(Obj::Dict(Vec::new(), HashMap::new()));
                    self.push(v)
                }
                b')' => {
                    let v = self.new_obj(Obj::Tuple(Vec::new()));
                    self.push(v)
                }
                b'l' => {
                    let items = self.pop_mark()?;
                    let v = self.new_obj(Obj::List(items));
                    self.push(v)
                }
                b't' => {
                    let items = self.pop_mark()?;
                    let v = self.new_obj(Obj::Tuple(items));
                    self.push(v)
                }
                0x85..=0x87 => {
                    let n = (op - 0x84) as usize;
                    let mut items = Vec::with_capacity(n);
                    for _ in 0..n {
                        items.push(self.pop()?);
                    }
                    items.reverse();
                    let v = self.new_obj(Obj::Tuple(items));
                    self.push(v)
                }
                b'd' => {
                    let items = self.pop_mark()?;
                    let v = self.new_obj(Obj::Dict(Vec::new(), HashMap::new()));
                    self.set_items(&v, items)?;
                    self.push(v)
                }
                b'a' => {
                    let item = self.pop()?;
                    let list = self.top()?.clone();
                    self.append(&list, vec![item])?;
                }
                b'e' => {
                    let items = self.pop_mark()?;
                    let list = self.top()?.clone();
                    self.append(&list, items)?;
                }
                b's' => {
                    let v = self.pop()?;
                    let k = self.pop()?;
                    let d = self.top()?.clone();
                    self.set_items(&d, vec![k, v])?;
                }
                b'u' => {
                    let items = self.pop_mark()?;
                    let d = self.top()?.clone();
                    self.set_items(&d, items)?;
                }
                // Memo.
                b'p' => {
                    let s = self.line_str()?;
                    match s.trim().parse::<u64>() {
                        Ok(i) => self.memo_put(i)?,
                        Err(_) => return self.err(format!("PUT: bad memo key {s:?}")),
                    }
                }
                b'q' => {
                    let i = self.u8()? as u64;
                    self.memo_put(i)?
                }
                b'r' => {
                    let i = self.u32()? as u64;
                    self.memo_put(i)?
                }
                0x94 => {
                    let i = self.memo.len() as u64;
                    self.memo_put(i)?
                }
                b'g' => {
                    let s = self.line_str()?;
                    let v = match s.trim().parse::<u64>() {
                        Ok(i) => self.memo_get(i)?,
                        Err(_) => return self.err(format!("GET: bad memo key {s:?}")),
                    };
                    self.push(v)
                }
                b'h' => {
                    let i = self.u8()? as u64;
                    let v = self.memo_get(i)?;
                    self.push(v)
                }
                b'j' => {
                    let i = self.u32()? as u64;
                    let v = self.memo_get(i)?;
                    self.push(v)
                }
                // Globals and calls: only the known data constructors.
                b'c' => {
                    let module = self.line_str()?;
                    let name = self.line_str()?;
                    let g = self.resolve_global(module, name)?;
                    self.push(Val::Global(g))
                }
                0x93 => {
                    let name = self.pop()?;
                    let module = self.pop()?;
                    let (module, name) = match (self.as_text(&module), self.as_text(&name)) {
                        (Some(m), Some(n)) => (m, n),
                        _ => return self.err("STACK_GLOBAL needs two strings"),
                    };
                    let g = self.resolve_global(&module, &name)?;
                    self.push(Val::Global(g))
                }
                b'R' => {
                    let args = self.pop()?;
                    let callable = self.pop()?;
                    let v = self.reduce(callable, args)?;
                    self.push(v)
                }
                b'b' => {
                    let state = self.pop()?;
                    let obj = self.top()?.clone();
                    self.build(&obj, state)?;
                }
                b'i' | b'o' | 0x81 | 0x92 | b'P' | b'Q' | 0x82 | 0x83 | 0x84 => {
                    let mut msg = format!(
                        "opcode {} refused: it creates objects or calls code",
                        opname(op)
                    );
                    if op == b'i' {
                        // INST names its class inline: report it.
                        if let (Ok(m), Ok(n)) = (self.line_str(), self.line_str()) {
                            msg = format!("opcode INST of {m}.{n} refused: it creates objects");
                        }
                    }
                    return self.err(msg);
                }
                0x8f..=0x91 => {
                    return self.err(format!(
                        "opcode {} refused: sets are not accepted",
                        opname(op)
                    ))
                }
                _ => return self.err(format!("unknown opcode 0x{op:02x}")),
            }
        }
    }
}

/// A little-endian two's-complement integer of any length (LONG1/LONG4), if it fits i64.
fn long_le(b: &[u8]) -> Option<i64> {
    if b.is_empty() {
        return Some(0);
    }
    let neg = b[b.len() - 1] & 0x80 != 0;
    let fill = if neg { 0xff } else { 0x00 };
    if b.len() > 8 {
        // Longer encodings fit only if the extra bytes are sign extension.
        if b[8..].iter().any(|&x| x != fill) || ((b[7] & 0x80 != 0) != neg) {
            return None;
        }
    }
    let mut buf = [fill; 8];
    let n = b.len().min(8);
    buf[..n].copy_from_slice(&b[..n]);
    Some(i64::from_le_bytes(buf))
}

/// NumPy type codes: `f8`, `<f8`, `float64`, ... Returns the dtype and whether the code
/// itself says big-endian.
fn parse_dtype_code(code: &str) -> Option<(Dtype, bool)> {
    let (big, rest) = match code.as_bytes().first() {
        Some(b'>') => (true, &code[1..]),
        Some(b'<' | b'|' | b'=') => (false, &code[1..]),
        _ => (false, code),
    };
    let d = match rest {
        "b1" | "?" | "bool" => Dtype::Bool,
        "u1" | "B" | "uint8" => Dtype::U8,
        "i4" | "int32" => Dtype::I32,
        "i8" | "int64" => Dtype::I64,
        "f4" | "float32" => Dtype::F32,
        "f8" | "float64" => Dtype::F64,
        _ => return None,
    };
    Some((d, big))
}

/// Decode `raw` (already checked to hold `product(shape)` elements) into C order.
fn decode_elements(dtype: Dtype, big: bool, raw: &[u8], shape: &[usize], fortran: bool) -> NdArray {
    let sz = dtype.size();
    let n = raw.len() / sz;
    // Memory position of each C-order element.
    let order: Option<Vec<usize>> = if fortran && shape.len() > 1 {
        let mut idx = Vec::with_capacity(n);
        let mut strides = vec![1usize; shape.len()];
        for k in 1..shape.len() {
            strides[k] = strides[k - 1] * shape[k - 1];
        }
        let mut ix = vec![0usize; shape.len()];
        for _ in 0..n {
            idx.push(ix.iter().zip(&strides).map(|(i, s)| i * s).sum());
            for k in (0..shape.len()).rev() {
                ix[k] += 1;
                if ix[k] < shape[k] {
                    break;
                }
                ix[k] = 0;
            }
        }
        Some(idx)
    } else {
        None
    };
    let elem = |i: usize| -> &[u8] {
        let j = order.as_ref().map_or(i, |o| o[i]);
        &raw[j * sz..(j + 1) * sz]
    };
    macro_rules! conv {
        ($t:ty, $n:literal) => {
            (0..n)
                .map(|i| {
                    let a: [u8; $n] = elem(i).try_into().unwrap();
                    if big {
                        <$t>::from_be_bytes(a)
                    } else {
                        <$t>::from_le_bytes(a)
                    }
                })
                .collect()
        };
    }
    let data = match dtype {
        Dtype::Bool => ArrayData::Bool((0..n).map(|i| elem(i)[0] != 0).collect()),
        Dtype::U8 => ArrayData::U8((0..n).map(|i| elem(i)[0]).collect()),
        Dtype::I32 => ArrayData::I32(conv!(i32, 4)),
        Dtype::I64 => ArrayData::I64(conv!(i64, 8)),
        Dtype::F32 => ArrayData::F32(conv!(f32, 4)),
        Dtype::F64 => ArrayData::F64(conv!(f64, 8)),
    };
    NdArray {
        dtype,
        shape: shape.to_vec(),
        data,
    }
}

/// Python's `raw-unicode-escape`: bytes are Latin-1 characters, except `\uXXXX` and
/// `\UXXXXXXXX`.
fn raw_unicode_escape(b: &[u8]) -> Option<String> {
    let mut s = String::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'\\' && i + 1 < b.len() && (b[i + 1] == b'u' || b[i + 1] == b'U') {
            let n = if b[i + 1] == b'u' { 4 } else { 8 };
            let hex = b.get(i + 2..i + 2 + n)?;
            let code = u32::from_str_radix(std::str::from_utf8(hex).ok()?, 16).ok()?;
            s.push(char::from_u32(code)?);
            i += 2 + n;
        } else {
            s.push(b[i] as char);
            i += 1;
        }
    }
    Some(s)
}

/// A Python 2 `repr` of a byte string, as the STRING opcode carries it: quoted with ' or ",
/// with backslash escapes.
fn python_string_literal(l: &[u8]) -> Option<Vec<u8>> {
    let l = l.strip_suffix(b"\r").unwrap_or(l);
    if l.len() < 2 || (l[0] != b'\'' && l[0] != b'"') || l[l.len() - 1] != l[0] {
        return None;
    }
    let body = &l[1..l.len() - 1];
    let mut out = Vec::with_capacity(body.len());
    let mut i = 0;
    while i < body.len() {
        let c = body[i];
        if c != b'\\' {
            out.push(c);
            i += 1;
            continue;
        }
        let e = *body.get(i + 1)?;
        i += 2;
        match e {
            b'\\' => out.push(b'\\'),
            b'\'' => out.push(b'\''),
            b'"' => out.push(b'"'),
            b'n' => out.push(b'\n'),
            b'r' => out.push(b'\r'),
            b't' => out.push(b'\t'),
            b'a' => out.push(7),
            b'b' => out.push(8),
            b'f' => out.push(12),
            b'v' => out.push(11),
            b'x' => {
                let h = body.get(i..i + 2)?;
                out.push(u8::from_str_radix(std::str::from_utf8(h).ok()?, 16).ok()?);
                i += 2;
            }
            b'0'..=b'7' => {
                let mut v = (e - b'0') as u32;
                let mut k = 0;
                while k < 2 && i < body.len() && (b'0'..=b'7').contains(&body[i]) {
                    v = v * 8 + (body[i] - b'0') as u32;
                    i += 1;
                    k += 1;
                }
                out.push(v as u8);
            }
            _ => return None,
        }
    }
    Some(out)
}

// ---------------------------------------------------------------------------------------
// Arena -> tree.

struct Converter<'a> {
    objs: &'a [Obj],
    /// Remaining output size (nodes plus bytes/elements), so shared references cannot
    /// expand into an exponentially large tree.
    budget: usize,
}

impl Converter<'_> {
    fn spend(&mut self, n: usize) -> Result<(), String> {
        if n > self.budget {
            return Err(
                "the result would be far larger than the pickle (too many shared \
                        references)"
                    .into(),
            );
        }
        self.budget -= n;
        Ok(())
    }

    fn convert(&mut self, v: &Val, depth: usize) -> Result<PyValue, String> {
        if depth > MAX_DEPTH {
            return Err(format!(
                "containers nested deeper than {MAX_DEPTH} levels (or a container that contains itself)"
            ));
        }
        self.spend(1)?;
        let objs = self.objs;
        Ok(match v {
            Val::None => PyValue::None,
            Val::Bool(b) => PyValue::Bool(*b),
            Val::Int(i) => PyValue::Int(*i),
            Val::Float(f) => PyValue::Float(*f),
            Val::Str(s) => {
                self.spend(s.len())?;
                PyValue::Str(s.to_string())
            }
            Val::Bytes(b) => {
                self.spend(b.len())?;
                PyValue::Bytes(b.to_vec())
            }
            Val::Str8(b) => {
                self.spend(b.len())?;
                match std::str::from_utf8(b) {
                    Ok(s) => PyValue::Str(s.to_string()),
                    Err(_) => PyValue::Bytes(b.to_vec()),
                }
            }
            Val::Global(g) => return Err(format!("a bare global ({g:?}) is not data")),
            Val::Obj(i) => match &objs[*i] {
                Obj::List(items) => PyValue::List(self.seq(items, depth)?),
                Obj::Tuple(items) => PyValue::Tuple(self.seq(items, depth)?),
                Obj::Dict(entries, _) => {
                    let mut out = Vec::with_capacity(entries.len());
                    for (k, v) in entries {
                        out.push((k.clone(), self.convert(v, depth + 1)?));
                    }
                    PyValue::Dict(out)
                }
                Obj::Array(Some(a)) => {
                    self.spend(a.len())?;
                    PyValue::Array((**a).clone())
                }
                Obj::Array(None) => return Err("an ndarray without its BUILD state".into()),
                Obj::Dtype { .. } => {
                    return Err("a bare numpy dtype is not accepted as data".into())
                }
            },
        })
    }

    fn seq(&mut self, items: &[Val], depth: usize) -> Result<Vec<PyValue>, String> {
        let mut out = Vec::with_capacity(items.len());
        for it in items {
            out.push(self.convert(it, depth + 1)?);
        }
        Ok(out)
    }
}

#[cfg(test)]
#[path = "pickle_tests.rs"]
mod tests;
