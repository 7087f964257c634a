//! A reader (and a small writer) of ROS 1 bag files, format version 2.0, without ROS.
//!
//! Written from the published format description (wiki.ros.org/Bags/Format/2.0). A bag is
//! the line `#ROSBAG V2.0\n` followed by records `<header_len u32><header><data_len u32>
//! <data>`; a header is a sequence of `<len u32>name=value` fields, one of them `op`:
//! bag header 0x03, chunk 0x05, connection 0x07, message data 0x02, index data 0x04, chunk
//! info 0x06. Messages and their connections live inside chunks.
//!
//! The reader scans the file record by record (it does not need the index section, so a
//! bag whose index was never written, `index_pos=0`, still reads). While scanning it keeps
//! only the connections and, per message, its connection, time and where its bytes are; a
//! message's bytes are read when the message is asked for. Each chunk is read whole once
//! during the scan. Messages come out in time order (ties in file order).
//!
//! Accepted: uncompressed chunks (`compression=none`), and `lz4` and `bz2` chunks decoded
//! by `lz4_flex` and `bzip2` with a size cap ([`super::compressed`]); a message in a compressed chunk is read by
//! decompressing its chunk again, with the last chunk cached, so reading in time order
//! decompresses each chunk about once (plus once during the scan). Refused with an error
//! naming the byte offset of the record: any other compression, unknown record ops, records that run past the end of the
//! file or of their chunk, missing or malformed header fields, messages on connections
//! that are never defined, a bag header whose counts disagree with what the file holds.
//! Lengths are checked against the bytes that exist before anything is allocated; record
//! headers are limited to [`MAX_HEADER`] bytes and chunks to [`MAX_CHUNK`].

use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;
use std::sync::{Arc, Mutex};

use super::compressed;

pub const MAGIC: &[u8] = b"#ROSBAG V2.0\n";
/// Largest record header accepted (real ones are a few hundred bytes).
pub const MAX_HEADER: usize = 1 << 20;
/// Largest chunk accepted (rosbag's default chunk is 768 KiB; one huge message can make a
/// chunk bigger).
pub const MAX_CHUNK: usize = 1 << 30;

pub const OP_MSG_DATA: u8 = 0x02;
pub const OP_BAG_HEADER: u8 = 0x03;
pub const OP_INDEX_DATA: u8 = 0x04;
pub const OP_CHUNK: u8 = 0x05;
pub const OP_CHUNK_INFO: u8 = 0x06;
pub const OP_CONNECTION: u8 = 0x07;

/// A ROS time: seconds and nanoseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Time {
    pub sec: u32,
    pub nsec: u32,
}

impl Time {
    pub fn new(sec: u32, nsec: u32) -> Time {
        Time { sec, nsec }
    }

    pub fn as_secs_f64(self) -> f64 {
        self.sec as f64 + self.nsec as f64 * 1e-9
    }

    fn from_le(b: &[u8]) -> Time {
        Time {
            sec: u32::from_le_bytes(b[0..4].try_into().unwrap()),
            nsec: u32::from_le_bytes(b[4..8].try_into().unwrap()),
        }
    }

    fn to_le(self) -> [u8; 8] {
        let mut b = [0u8; 8];
        b[..4].copy_from_slice(&self.sec.to_le_bytes());
        b[4..].copy_from_slice(&self.nsec.to_le_bytes());
        b
    }
}

/// An error reading a bag: what, and at which byte of the file.
#[derive(Clone, Debug, PartialEq)]
pub struct BagError {
    /// The file, when the bag was opened from a path.
    pub path: Option<String>,
    pub offset: u64,
    pub message: String,
}

impl fmt::Display for BagError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.path {
            Some(p) => write!(f, "{p}: rosbag: at byte {}: {}", self.offset, self.message),
            None => write!(f, "rosbag: at byte {}: {}", self.offset, self.message),
        }
    }
}

impl std::error::Error for BagError {}

/// A bag error on the dataset side's scale: `Format` naming the file (and the byte).
impl From<BagError> for humain_schema::Error {
    fn from(e: BagError) -> Self {
        let at = format!("rosbag: at byte {}: {}", e.offset, e.message);
        humain_schema::Error::format(e.path.as_deref().unwrap_or("<bag>"), at)
    }
}

fn err<T>(offset: u64, msg: impl Into<String>) -> Result<T, BagError> {
    Err(BagError {
        path: None,
        offset,
        message: msg.into(),
    })
}

/// A connection: a topic with its message type.
#[derive(Clone, Debug, PartialEq)]
pub struct Connection {
    pub id: u32,
    pub topic: String,
    pub msg_type: String,
    pub md5sum: String,
    pub message_definition: String,
    pub callerid: Option<String>,
    pub latching: bool,
}

/// Where one message is: its connection, time, and its bytes in the file.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MessageRef {
    pub conn: u32,
    pub time: Time,
    /// Byte offset of the serialised message in the file; for a message inside a
    /// compressed chunk, the offset of that chunk's record.
    pub offset: u64,
    pub len: u32,
    /// For a message inside a compressed chunk: (chunk number, offset in the decompressed
    /// chunk).
    in_chunk: Option<(u32, u32)>,
}

/// One message with its serialised bytes.
#[derive(Clone, Debug, PartialEq)]
pub struct Message {
    pub conn: u32,
    pub time: Time,
    pub data: Vec<u8>,
}

enum Source {
    Mem(Vec<u8>),
    File(Mutex<std::fs::File>),
}

/// An opened bag. `Send + Sync`: message reads from several threads take turns on the file.
pub struct Bag {
    source: Source,
    len: u64,
    path: Option<String>,
    connections: Vec<Connection>,
    by_id: HashMap<u32, usize>,
    messages: Vec<MessageRef>,
    chunk_count: usize,
    /// Compressed chunks: (record offset, data offset, data length, uncompressed size, bz2?).
    packed: Vec<(u64, u64, u64, usize, bool)>,
    /// The last decompressed chunk.
    cache: Mutex<Option<(u32, Arc<Vec<u8>>)>>,
}

impl fmt::Debug for Bag {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Bag")
            .field("path", &self.path)
            .field("len", &self.len)
            .field("connections", &self.connections)
            .field("messages", &self.messages.len())
            .finish()
    }
}

/// The fields of one record header.
struct Fields {
    at: u64,
    fields: Vec<(String, Vec<u8>)>,
}

impl Fields {
    fn parse(b: &[u8], at: u64) -> Result<Fields, BagError> {
        let mut fields = Vec::new();
        let mut p = 0usize;
        while p < b.len() {
            if b.len() - p < 4 {
                return err(at, "record header ends inside a field length");
            }
            let n = u32::from_le_bytes(b[p..p + 4].try_into().unwrap()) as usize;
            p += 4;
            if n > b.len() - p {
                return err(
                    at,
                    format!("header field of {n} bytes runs past the end of the record header"),
                );
            }
            let f = &b[p..p + n];
            p += n;
            let eq = match f.iter().position(|&c| c == b'=') {
                Some(i) => i,
                None => return err(at, "header field without '='"),
            };
            let name = match std::str::from_utf8(&f[..eq]) {
                Ok(s) if s.bytes().all(|c| (0x20..0x7f).contains(&c)) => s.to_string(),
                _ => return err(at, "header field name is not printable ASCII"),
            };
            fields.push((name, f[eq + 1..].to_vec()));
        }
        Ok(Fields { at, fields })
    }

    fn get(&self, name: &str) -> Option<&[u8]> {
        self.fields
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_slice())
    }

    fn need(&self, name: &str, len: usize) -> Result<&[u8], BagError> {
        match self.get(name) {
            Some(v) if v.len() == len => Ok(v),
            Some(v) => err(
                self.at,
                format!(
                    "header field '{name}' has {} bytes, expected {len}",
                    v.len()
                ),
            ),
            None => err(self.at, format!("record header has no '{name}' field")),
        }
    }

    fn op(&self) -> Result<u8, BagError> {
        Ok(self.need("op", 1)?[0])
    }
    fn u32(&self, name: &str) -> Result<u32, BagError> {
        Ok(u32::from_le_bytes(self.need(name, 4)?.try_into().unwrap()))
    }
    fn u64(&self, name: &str) -> Result<u64, BagError> {
        Ok(u64::from_le_bytes(self.need(name, 8)?.try_into().unwrap()))
    }
    fn time(&self, name: &str) -> Result<Time, BagError> {
        Ok(Time::from_le(self.need(name, 8)?))
    }
    fn string(&self, name: &str) -> Result<String, BagError> {
        match self.get(name) {
            Some(v) => match std::str::from_utf8(v) {
                Ok(s) => Ok(s.to_string()),
                Err(_) => err(self.at, format!("header field '{name}' is not UTF-8")),
            },
            None => err(self.at, format!("record header has no '{name}' field")),
        }
    }
}

/// One record located in a byte range: its header fields and where its data is.
struct Rec {
    fields: Fields,
    data_at: u64,
    data_len: u64,
    end: u64,
}

fn op_name(op: u8) -> String {
    match op {
        OP_MSG_DATA => "message data".into(),
        OP_BAG_HEADER => "bag header".into(),
        OP_INDEX_DATA => "index data".into(),
        OP_CHUNK => "chunk".into(),
        OP_CHUNK_INFO => "chunk info".into(),
        OP_CONNECTION => "connection".into(),
        _ => format!("op 0x{op:02x}"),
    }
}

impl Bag {
    /// Open and scan a bag file.
    pub fn open(path: impl AsRef<Path>) -> Result<Bag, BagError> {
        let path = path.as_ref();
        let name = path.display().to_string();
        let with_path = |mut e: BagError| {
            e.path = Some(name.clone());
            e
        };
        let file = std::fs::File::open(path).map_err(|e| BagError {
            path: Some(name.clone()),
            offset: 0,
            message: format!("cannot open: {e}"),
        })?;
        let len = file
            .metadata()
            .map_err(|e| {
                with_path(BagError {
                    path: None,
                    offset: 0,
                    message: e.to_string(),
                })
            })?
            .len();
        let mut bag = Bag::empty(Source::File(Mutex::new(file)), len);
        bag.path = Some(name.clone());
        bag.scan().map_err(with_path)?;
        Ok(bag)
    }

    /// Scan a bag held in memory.
    pub fn from_bytes(bytes: Vec<u8>) -> Result<Bag, BagError> {
        let len = bytes.len() as u64;
        let mut bag = Bag::empty(Source::Mem(bytes), len);
        bag.scan()?;
        Ok(bag)
    }

    fn empty(source: Source, len: u64) -> Bag {
        Bag {
            source,
            len,
            path: None,
            connections: Vec::new(),
            by_id: HashMap::new(),
            messages: Vec::new(),
            chunk_count: 0,
            packed: Vec::new(),
            cache: Mutex::new(None),
        }
    }

    /// The connections, ordered by id.
    pub fn connections(&self) -> &[Connection] {
        &self.connections
    }

    pub fn connection(&self, id: u32) -> Option<&Connection> {
        self.by_id.get(&id).map(|&i| &self.connections[i])
    }

    /// Connections on a topic (a bag may hold several for one topic).
    pub fn connections_on(&self, topic: &str) -> Vec<&Connection> {
        self.connections
            .iter()
            .filter(|c| c.topic == topic)
            .collect()
    }

    /// All messages in time order (without their bytes).
    pub fn message_refs(&self) -> &[MessageRef] {
        &self.messages
    }

    pub fn message_count(&self) -> usize {
        self.messages.len()
    }

    pub fn chunk_count(&self) -> usize {
        self.chunk_count
    }

    /// Time of the first and last message, if any.
    pub fn time_range(&self) -> Option<(Time, Time)> {
        Some((self.messages.first()?.time, self.messages.last()?.time))
    }

    /// The bytes of one message.
    pub fn read(&self, m: &MessageRef) -> Result<Vec<u8>, BagError> {
        let r = match m.in_chunk {
            None => self.read_at(m.offset, m.len as u64),
            Some((chunk, off)) => self.unpacked(chunk).map(|d| {
                // Offsets were checked against the decompressed chunk during the scan.
                d[off as usize..off as usize + m.len as usize].to_vec()
            }),
        };
        r.map_err(|mut e| {
            e.path = self.path.clone();
            e
        })
    }

    /// A compressed chunk's records, decompressed (the last one is cached).
    fn unpacked(&self, chunk: u32) -> Result<Arc<Vec<u8>>, BagError> {
        if let Some((c, d)) = &*self.cache.lock().unwrap_or_else(|p| p.into_inner()) {
            if *c == chunk {
                return Ok(d.clone());
            }
        }
        let (at, data_at, data_len, size, is_bz2) = self.packed[chunk as usize];
        let raw = self.read_at(data_at, data_len)?;
        let d = if is_bz2 {
            compressed::bz2_streams(&raw, size)
        } else {
            compressed::lz4_frames(&raw, size)
        };
        let d = Arc::new(d.map_err(|e| BagError {
            path: None,
            offset: at,
            message: format!("chunk: {e}"),
        })?);
        if d.len() != size {
            return err(
                at,
                format!(
                    "chunk decompresses to {} bytes, its header says size={size}",
                    d.len()
                ),
            );
        }
        *self.cache.lock().unwrap_or_else(|p| p.into_inner()) = Some((chunk, d.clone()));
        Ok(d)
    }

    /// All messages in time order, bytes read as they are reached.
    pub fn messages(&self) -> impl Iterator<Item = Result<Message, BagError>> + '_ {
        self.messages.iter().map(move |m| {
            Ok(Message {
                conn: m.conn,
                time: m.time,
                data: self.read(m)?,
            })
        })
    }

    /// Messages on the given topics, in time order.
    pub fn messages_on<'a>(
        &'a self,
        topics: &'a [&'a str],
    ) -> impl Iterator<Item = Result<Message, BagError>> + 'a {
        self.messages
            .iter()
            .filter(move |m| {
                self.connection(m.conn)
                    .is_some_and(|c| topics.contains(&c.topic.as_str()))
            })
            .map(move |m| {
                Ok(Message {
                    conn: m.conn,
                    time: m.time,
                    data: self.read(m)?,
                })
            })
    }

    fn read_at(&self, at: u64, n: u64) -> Result<Vec<u8>, BagError> {
        if at > self.len || n > self.len - at {
            return err(
                at,
                format!(
                    "truncated: {n} bytes needed at byte {at}, the file has {}",
                    self.len
                ),
            );
        }
        match &self.source {
            Source::Mem(b) => Ok(b[at as usize..(at + n) as usize].to_vec()),
            Source::File(f) => {
                let mut f = f.lock().unwrap_or_else(|p| p.into_inner());
                let mut buf = vec![0u8; n as usize];
                f.seek(SeekFrom::Start(at))
                    .and_then(|_| f.read_exact(&mut buf))
                    .map_err(|e| BagError {
                        path: None,
                        offset: at,
                        message: format!("read error: {e}"),
                    })?;
                Ok(buf)
            }
        }
    }

    /// Locate the record at `at` in the file.
    fn record_at(&self, at: u64) -> Result<Rec, BagError> {
        let hl = self.read_at(at, 4).map_err(|_| BagError {
            path: None,
            offset: at,
            message: "truncated: record header length cut off by the end of the file".into(),
        })?;
        let hl = u32::from_le_bytes(hl.try_into().unwrap()) as u64;
        if hl as usize > MAX_HEADER {
            return err(
                at,
                format!("record header of {hl} bytes is implausibly large"),
            );
        }
        if hl + 8 > self.len - at {
            return err(
                at,
                format!("truncated: record header of {hl} bytes runs past the end of the file"),
            );
        }
        let header = self.read_at(at + 4, hl)?;
        let fields = Fields::parse(&header, at)?;
        let dl_at = at + 4 + hl;
        let dl = u32::from_le_bytes(self.read_at(dl_at, 4)?.try_into().unwrap()) as u64;
        let data_at = dl_at + 4;
        if dl > self.len - data_at {
            let op = fields.op().map(op_name).unwrap_or_else(|_| "record".into());
            return err(
                at,
                format!(
                    "truncated: {op} record declares {dl} data bytes, only {} remain",
                    self.len - data_at
                ),
            );
        }
        Ok(Rec {
            fields,
            data_at,
            data_len: dl,
            end: data_at + dl,
        })
    }

    fn add_connection(&mut self, fields: &Fields, data: &[u8], at: u64) -> Result<(), BagError> {
        let id = fields.u32("conn")?;
        let topic = fields.string("topic")?;
        let c = Fields::parse(data, at)?;
        let conn = Connection {
            id,
            topic,
            msg_type: c.string("type")?,
            md5sum: c.string("md5sum")?,
            message_definition: c.string("message_definition").unwrap_or_default(),
            callerid: c.string("callerid").ok(),
            latching: c.get("latching") == Some(b"1"),
        };
        match self.by_id.get(&id) {
            Some(&i) => {
                let old = &self.connections[i];
                if old.topic != conn.topic || old.msg_type != conn.msg_type {
                    return err(
                        at,
                        format!(
                            "connection {id} redefined: {} ({}) then {} ({})",
                            old.topic, old.msg_type, conn.topic, conn.msg_type
                        ),
                    );
                }
            }
            None => {
                self.by_id.insert(id, self.connections.len());
                self.connections.push(conn);
            }
        }
        Ok(())
    }

    fn scan(&mut self) -> Result<(), BagError> {
        let magic = self.read_at(0, MAGIC.len() as u64).map_err(|_| BagError {
            path: None,
            offset: 0,
            message: "not a ROS bag: file too short for the #ROSBAG V2.0 line".into(),
        })?;
        if magic != MAGIC {
            let shown = String::from_utf8_lossy(&magic[..magic.len().min(12)]).to_string();
            return err(
                0,
                format!(
                    "not a ROS bag 2.0 file (starts with {shown:?}, expected \"#ROSBAG V2.0\")"
                ),
            );
        }
        let mut at = MAGIC.len() as u64;
        let mut header: Option<(u64, u32, u32)> = None;
        let mut chunk_infos = 0usize;
        let mut order: Vec<MessageRef> = Vec::new();
        while at < self.len {
            let rec = self.record_at(at)?;
            let op = rec.fields.op()?;
            if header.is_none() && op != OP_BAG_HEADER {
                return err(
                    at,
                    format!("first record is a {}, not the bag header", op_name(op)),
                );
            }
            match op {
                OP_BAG_HEADER => {
                    if header.is_some() {
                        return err(at, "a second bag header");
                    }
                    header = Some((
                        rec.fields.u64("index_pos")?,
                        rec.fields.u32("conn_count")?,
                        rec.fields.u32("chunk_count")?,
                    ));
                }
                OP_CHUNK => {
                    self.chunk_count += 1;
                    let comp = rec.fields.string("compression")?;
                    let size = rec.fields.u32("size")? as u64;
                    if size as usize > MAX_CHUNK || rec.data_len as usize > MAX_CHUNK {
                        return err(at, format!("chunk of {size} bytes is too large"));
                    }
                    match comp.as_str() {
                        "none" => {
                            if size != rec.data_len {
                                return err(
                                    at,
                                    format!(
                                        "uncompressed chunk says size={size} but holds {} bytes",
                                        rec.data_len
                                    ),
                                );
                            }
                            let data = self.read_at(rec.data_at, rec.data_len)?;
                            self.scan_chunk(&data, rec.data_at, None, at, &mut order)?;
                        }
                        "lz4" | "bz2" => {
                            let n = self.packed.len() as u32;
                            let is_bz2 = comp == "bz2";
                            self.packed.push((
                                at,
                                rec.data_at,
                                rec.data_len,
                                size as usize,
                                is_bz2,
                            ));
                            let data = self.unpacked(n)?;
                            self.scan_chunk(&data, rec.data_at, Some(n), at, &mut order)?;
                        }
                        _ => {
                            return err(
                                at,
                                format!(
                                    "chunk compressed with '{comp}' is not supported (only \
                                     'none', 'lz4' and 'bz2' are read)"
                                ),
                            )
                        }
                    }
                }
                OP_CONNECTION => {
                    let data = self.read_at(rec.data_at, rec.data_len)?;
                    self.add_connection(&rec.fields, &data, at)?;
                }
                OP_MSG_DATA => {
                    if rec.data_len > u32::MAX as u64 {
                        return err(at, "message too large");
                    }
                    order.push(MessageRef {
                        conn: rec.fields.u32("conn")?,
                        time: rec.fields.time("time")?,
                        offset: rec.data_at,
                        len: rec.data_len as u32,
                        in_chunk: None,
                    });
                }
                OP_INDEX_DATA => {
                    let ver = rec.fields.u32("ver")?;
                    rec.fields.u32("conn")?;
                    let count = rec.fields.u32("count")? as u64;
                    if ver != 1 || count * 12 != rec.data_len {
                        return err(
                            at,
                            format!(
                                "index data record (ver {ver}) with count {count} holds {} bytes",
                                rec.data_len
                            ),
                        );
                    }
                }
                OP_CHUNK_INFO => {
                    let ver = rec.fields.u32("ver")?;
                    rec.fields.u64("chunk_pos")?;
                    let count = rec.fields.u32("count")? as u64;
                    if ver != 1 || count * 8 != rec.data_len {
                        return err(
                            at,
                            format!(
                                "chunk info record (ver {ver}) with count {count} holds {} bytes",
                                rec.data_len
                            ),
                        );
                    }
                    chunk_infos += 1;
                }
                other => return err(at, format!("unknown record op 0x{other:02x}")),
            }
            at = rec.end;
        }
        let (index_pos, conn_count, chunk_count) = match header {
            Some(h) => h,
            None => return err(at, "no bag header: the file holds only the #ROSBAG line"),
        };
        if index_pos != 0 {
            let empty = conn_count == 0 && chunk_count == 0;
            if index_pos > self.len || (index_pos == self.len && !empty) {
                return err(
                    index_pos,
                    format!(
                        "truncated: the index should start at byte {index_pos} but the file has {} bytes",
                        self.len
                    ),
                );
            }
            if conn_count as usize != self.connections.len()
                || chunk_count as usize != self.chunk_count
            {
                return err(
                    0,
                    format!(
                        "bag header promises {conn_count} connections and {chunk_count} chunks, \
                         the file holds {} and {}",
                        self.connections.len(),
                        self.chunk_count
                    ),
                );
            }
            if chunk_infos != self.chunk_count {
                return err(
                    index_pos,
                    format!(
                        "{} chunks but {chunk_infos} chunk info records",
                        self.chunk_count
                    ),
                );
            }
        }
        for m in &order {
            if !self.by_id.contains_key(&m.conn) {
                return err(
                    m.offset,
                    format!(
                        "message refers to connection {} that the bag never defines",
                        m.conn
                    ),
                );
            }
        }
        order.sort_by_key(|m| m.time); // stable: ties keep file order
        self.messages = order;
        let mut conns = std::mem::take(&mut self.connections);
        conns.sort_by_key(|c| c.id);
        self.by_id = conns.iter().enumerate().map(|(i, c)| (c.id, i)).collect();
        self.connections = conns;
        Ok(())
    }

    /// Records inside a chunk (`data`, decompressed): connections and messages only.
    /// Offsets in errors are those of the chunk's data in the file plus the offset in the
    /// (decompressed) data.
    fn scan_chunk(
        &mut self,
        data: &[u8],
        data_at: u64,
        packed: Option<u32>,
        chunk_at: u64,
        order: &mut Vec<MessageRef>,
    ) -> Result<(), BagError> {
        let mut p = 0usize;
        while p < data.len() {
            let at = data_at + p as u64;
            let rest = data.len() - p;
            let what = |m: String| format!("{m} (in the chunk at byte {chunk_at})");
            if rest < 4 {
                return err(
                    at,
                    what("truncated: record header length cut off by the end of the chunk".into()),
                );
            }
            let hl = u32::from_le_bytes(data[p..p + 4].try_into().unwrap()) as usize;
            if hl > rest - 4 || rest - 4 - hl < 4 {
                return err(
                    at,
                    what(format!(
                        "truncated: record header of {hl} bytes runs past the end of the chunk"
                    )),
                );
            }
            let fields = Fields::parse(&data[p + 4..p + 4 + hl], at)?;
            let q = p + 4 + hl;
            let dl = u32::from_le_bytes(data[q..q + 4].try_into().unwrap()) as usize;
            let d0 = q + 4;
            if dl > data.len() - d0 {
                return err(
                    at,
                    what(format!(
                        "truncated: record declares {dl} data bytes, only {} remain in the chunk",
                        data.len() - d0
                    )),
                );
            }
            match fields.op()? {
                OP_CONNECTION => self.add_connection(&fields, &data[d0..d0 + dl], at)?,
                OP_MSG_DATA => order.push(MessageRef {
                    conn: fields.u32("conn")?,
                    time: fields.time("time")?,
                    offset: match packed {
                        None => data_at + d0 as u64,
                        Some(_) => chunk_at,
                    },
                    len: dl as u32,
                    in_chunk: packed.map(|c| (c, d0 as u32)),
                }),
                other => {
                    return err(
                        at,
                        what(format!("{} record inside a chunk", op_name(other))),
                    )
                }
            }
            p = d0 + dl;
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------
// Writer.

fn field(out: &mut Vec<u8>, name: &str, value: &[u8]) {
    out.extend(((name.len() + 1 + value.len()) as u32).to_le_bytes());
    out.extend(name.as_bytes());
    out.push(b'=');
    out.extend(value);
}

fn record(out: &mut Vec<u8>, header: &[u8], data: &[u8]) {
    out.extend((header.len() as u32).to_le_bytes());
    out.extend(header);
    out.extend((data.len() as u32).to_le_bytes());
    out.extend(data);
}

struct ChunkInfo {
    pos: u64,
    start: Time,
    end: Time,
    counts: BTreeMap<u32, u32>,
}

/// Writes an uncompressed bag (format 2.0) in memory: connections, then messages in any
/// order, then [`BagWriter::finish`]. Chunks are closed when they pass the chunk size.
pub struct BagWriter {
    out: Vec<u8>,
    conns: Vec<Connection>,
    chunk: Vec<u8>,
    chunk_start: Option<Time>,
    chunk_end: Time,
    in_chunk: Vec<u32>,
    index: BTreeMap<u32, Vec<(Time, u32)>>,
    infos: Vec<ChunkInfo>,
    chunk_size: usize,
    lz4: bool,
}

impl Default for BagWriter {
    fn default() -> Self {
        Self::new()
    }
}

const BAG_HEADER_RECORD: usize = 4096;

impl BagWriter {
    /// A writer with rosbag's default chunk size (768 KiB).
    pub fn new() -> BagWriter {
        Self::with_chunk_size(768 * 1024)
    }

    pub fn with_chunk_size(chunk_size: usize) -> BagWriter {
        let mut out = MAGIC.to_vec();
        out.resize(MAGIC.len() + BAG_HEADER_RECORD, b' ');
        BagWriter {
            out,
            conns: Vec::new(),
            chunk: Vec::new(),
            chunk_start: None,
            chunk_end: Time::default(),
            in_chunk: Vec::new(),
            index: BTreeMap::new(),
            infos: Vec::new(),
            chunk_size: chunk_size.max(1),
            lz4: false,
        }
    }

    /// Write chunks with `compression=lz4`, as LZ4 frames (`compressed::lz4_frame_of`).
    pub fn lz4_chunks(mut self) -> BagWriter {
        self.lz4 = true;
        self
    }

    /// Declare a connection; returns its id.
    pub fn add_connection(
        &mut self,
        topic: &str,
        msg_type: &str,
        md5sum: &str,
        message_definition: &str,
    ) -> u32 {
        let id = self.conns.len() as u32;
        self.conns.push(Connection {
            id,
            topic: topic.into(),
            msg_type: msg_type.into(),
            md5sum: md5sum.into(),
            message_definition: message_definition.into(),
            callerid: None,
            latching: false,
        });
        id
    }

    fn connection_record(c: &Connection) -> Vec<u8> {
        let mut h = Vec::new();
        field(&mut h, "op", &[OP_CONNECTION]);
        field(&mut h, "conn", &c.id.to_le_bytes());
        field(&mut h, "topic", c.topic.as_bytes());
        let mut d = Vec::new();
        field(&mut d, "topic", c.topic.as_bytes());
        field(&mut d, "type", c.msg_type.as_bytes());
        field(&mut d, "md5sum", c.md5sum.as_bytes());
        field(
            &mut d,
            "message_definition",
            c.message_definition.as_bytes(),
        );
        let mut r = Vec::new();
        record(&mut r, &h, &d);
        r
    }

    /// Add a message (its ROS serialisation) on connection `conn`.
    pub fn write(&mut self, conn: u32, time: Time, data: &[u8]) -> Result<(), String> {
        let c = match self.conns.get(conn as usize) {
            Some(c) => c,
            None => return Err(format!("no connection {conn}")),
        };
        if data.len() > u32::MAX as usize - 64 {
            return Err("message too large for a bag record".into());
        }
        if !self.in_chunk.contains(&conn) {
            let r = Self::connection_record(c);
            self.chunk.extend(r);
            self.in_chunk.push(conn);
        }
        let offset = self.chunk.len() as u32;
        let mut h = Vec::new();
        field(&mut h, "op", &[OP_MSG_DATA]);
        field(&mut h, "conn", &conn.to_le_bytes());
        field(&mut h, "time", &time.to_le());
        record(&mut self.chunk, &h, data);
        self.index.entry(conn).or_default().push((time, offset));
        self.chunk_start = Some(self.chunk_start.map_or(time, |s| s.min(time)));
        self.chunk_end = self.chunk_end.max(time);
        if self.chunk.len() >= self.chunk_size {
            self.flush_chunk();
        }
        Ok(())
    }

    fn flush_chunk(&mut self) {
        let start = match self.chunk_start.take() {
            Some(s) => s,
            None => return,
        };
        let pos = self.out.len() as u64;
        let mut h = Vec::new();
        field(&mut h, "op", &[OP_CHUNK]);
        let comp: &[u8] = if self.lz4 { b"lz4" } else { b"none" };
        field(&mut h, "compression", comp);
        field(&mut h, "size", &(self.chunk.len() as u32).to_le_bytes());
        let mut chunk = std::mem::take(&mut self.chunk);
        if self.lz4 {
            chunk = compressed::lz4_frame_of(&chunk);
        }
        record(&mut self.out, &h, &chunk);
        let mut counts = BTreeMap::new();
        for (conn, entries) in std::mem::take(&mut self.index) {
            let mut h = Vec::new();
            field(&mut h, "op", &[OP_INDEX_DATA]);
            field(&mut h, "ver", &1u32.to_le_bytes());
            field(&mut h, "conn", &conn.to_le_bytes());
            field(&mut h, "count", &(entries.len() as u32).to_le_bytes());
            let mut d = Vec::with_capacity(entries.len() * 12);
            for (t, off) in &entries {
                d.extend(t.to_le());
                d.extend(off.to_le_bytes());
            }
            record(&mut self.out, &h, &d);
            counts.insert(conn, entries.len() as u32);
        }
        self.infos.push(ChunkInfo {
            pos,
            start,
            end: self.chunk_end,
            counts,
        });
        self.chunk_end = Time::default();
        self.in_chunk.clear();
    }

    /// Close the last chunk, write the index section and the bag header; the bag's bytes.
    pub fn finish(mut self) -> Vec<u8> {
        self.flush_chunk();
        let index_pos = self.out.len() as u64;
        for c in &self.conns {
            let r = Self::connection_record(c);
            self.out.extend(r);
        }
        for info in &self.infos {
            let mut h = Vec::new();
            field(&mut h, "op", &[OP_CHUNK_INFO]);
            field(&mut h, "ver", &1u32.to_le_bytes());
            field(&mut h, "chunk_pos", &info.pos.to_le_bytes());
            field(&mut h, "start_time", &info.start.to_le());
            field(&mut h, "end_time", &info.end.to_le());
            field(&mut h, "count", &(info.counts.len() as u32).to_le_bytes());
            let mut d = Vec::new();
            for (conn, n) in &info.counts {
                d.extend(conn.to_le_bytes());
                d.extend(n.to_le_bytes());
            }
            record(&mut self.out, &h, &d);
        }
        let mut h = Vec::new();
        field(&mut h, "op", &[OP_BAG_HEADER]);
        field(&mut h, "index_pos", &index_pos.to_le_bytes());
        field(
            &mut h,
            "conn_count",
            &(self.conns.len() as u32).to_le_bytes(),
        );
        field(
            &mut h,
            "chunk_count",
            &(self.infos.len() as u32).to_le_bytes(),
        );
        let pad = vec![b' '; BAG_HEADER_RECORD - 8 - h.len()];
        let mut r = Vec::new();
        record(&mut r, &h, &pad);
        debug_assert_eq!(r.len(), BAG_HEADER_RECORD);
        self.out[MAGIC.len()..MAGIC.len() + BAG_HEADER_RECORD].copy_from_slice(&r);
        self.out
    }
}

// ---------------------------------------------------------------------------------------
// Message (de)serialisation: little-endian; strings and variable arrays as u32 length +
// elements; fixed arrays without a length.

/// A reader of one serialised ROS message.
pub struct RosReader<'a> {
    data: &'a [u8],
    pos: usize,
    what: &'static str,
}

impl<'a> RosReader<'a> {
    pub fn new(data: &'a [u8], what: &'static str) -> Self {
        RosReader { data, pos: 0, what }
    }

    fn fail<T>(&self, msg: impl fmt::Display) -> Result<T, String> {
        Err(format!(
            "{}: at byte {} of the message: {msg}",
            self.what, self.pos
        ))
    }

    pub fn bytes(&mut self, n: usize) -> Result<&'a [u8], String> {
        if n > self.data.len() - self.pos {
            return self.fail(format!(
                "truncated: {n} bytes needed, {} remain",
                self.data.len() - self.pos
            ));
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }
    pub fn u32(&mut self) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.bytes(4)?.try_into().unwrap()))
    }
    pub fn f64(&mut self) -> Result<f64, String> {
        Ok(f64::from_le_bytes(self.bytes(8)?.try_into().unwrap()))
    }
    pub fn time(&mut self) -> Result<Time, String> {
        Ok(Time::from_le(self.bytes(8)?))
    }
    pub fn string(&mut self) -> Result<String, String> {
        let n = self.u32()? as usize;
        let b = self.bytes(n)?;
        match std::str::from_utf8(b) {
            Ok(s) => Ok(s.to_string()),
            Err(_) => self.fail("string is not UTF-8"),
        }
    }
    /// `uint8[]`: length-prefixed bytes.
    pub fn byte_array(&mut self) -> Result<&'a [u8], String> {
        let n = self.u32()? as usize;
        self.bytes(n)
    }
    pub fn f64s<const N: usize>(&mut self) -> Result<[f64; N], String> {
        let mut out = [0.0; N];
        for x in &mut out {
            *x = self.f64()?;
        }
        Ok(out)
    }
    pub fn header(&mut self) -> Result<RosHeader, String> {
        Ok(RosHeader {
            seq: self.u32()?,
            stamp: self.time()?,
            frame_id: self.string()?,
        })
    }
    /// Error unless every byte was consumed (a type mismatch usually leaves some).
    pub fn end(&self) -> Result<(), String> {
        if self.pos != self.data.len() {
            return self.fail(format!("{} bytes left over", self.data.len() - self.pos));
        }
        Ok(())
    }
}

fn put_str(out: &mut Vec<u8>, s: &str) {
    out.extend((s.len() as u32).to_le_bytes());
    out.extend(s.as_bytes());
}

fn put_f64s(out: &mut Vec<u8>, v: &[f64]) {
    for x in v {
        out.extend(x.to_le_bytes());
    }
}

/// `std_msgs/Header`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RosHeader {
    pub seq: u32,
    pub stamp: Time,
    pub frame_id: String,
}

impl RosHeader {
    fn encode(&self, out: &mut Vec<u8>) {
        out.extend(self.seq.to_le_bytes());
        out.extend(self.stamp.to_le());
        put_str(out, &self.frame_id);
    }
}

/// `sensor_msgs/CompressedImage`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CompressedImage {
    pub header: RosHeader,
    /// e.g. "jpeg", "png", "rgb8; jpeg compressed bgr8".
    pub format: String,
    pub data: Vec<u8>,
}

impl CompressedImage {
    pub const TYPE: &'static str = "sensor_msgs/CompressedImage";
    pub const MD5SUM: &'static str = "8f7a12909da2c9d3332d540a0977563f";
    pub const DEFINITION: &'static str = "std_msgs/Header header\nstring format\nuint8[] data\n\
        ================================================================================\n\
        MSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n";

    pub fn decode(data: &[u8]) -> Result<Self, String> {
        let mut r = RosReader::new(data, Self::TYPE);
        let m = CompressedImage {
            header: r.header()?,
            format: r.string()?,
            data: r.byte_array()?.to_vec(),
        };
        r.end()?;
        Ok(m)
    }

    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.data.len() + 64);
        self.header.encode(&mut out);
        put_str(&mut out, &self.format);
        out.extend((self.data.len() as u32).to_le_bytes());
        out.extend(&self.data);
        out
    }
}

/// `nav_msgs/Odometry`.
#[derive(Clone, Debug, PartialEq)]
pub struct Odometry {
    pub header: RosHeader,
    pub child_frame_id: String,
    /// pose.pose.position x, y, z.
    pub position: [f64; 3],
    /// pose.pose.orientation x, y, z, w.
    pub orientation: [f64; 4],
    /// pose.covariance, row-major 6x6.
    pub pose_covariance: [f64; 36],
    /// twist.twist.linear x, y, z.
    pub linear: [f64; 3],
    /// twist.twist.angular x, y, z.
    pub angular: [f64; 3],
    /// twist.covariance, row-major 6x6.
    pub twist_covariance: [f64; 36],
}

impl Default for Odometry {
    fn default() -> Self {
        Odometry {
            header: RosHeader::default(),
            child_frame_id: String::new(),
            position: [0.0; 3],
            orientation: [0.0, 0.0, 0.0, 1.0],
            pose_covariance: [0.0; 36],
            linear: [0.0; 3],
            angular: [0.0; 3],
            twist_covariance: [0.0; 36],
        }
    }
}

impl Odometry {
    pub const TYPE: &'static str = "nav_msgs/Odometry";
    pub const MD5SUM: &'static str = "cd5e73d190d741a2f92e81eda573aca7";
    pub const DEFINITION: &'static str = "std_msgs/Header header\nstring child_frame_id\n\
        geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n\
        ================================================================================\n\
        MSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n\
        ================================================================================\n\
        MSG: geometry_msgs/PoseWithCovariance\nPose pose\nfloat64[36] covariance\n\
        ================================================================================\n\
        MSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation\n\
        ================================================================================\n\
        MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n\
        ================================================================================\n\
        MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n\
        ================================================================================\n\
        MSG: geometry_msgs/TwistWithCovariance\nTwist twist\nfloat64[36] covariance\n\
        ================================================================================\n\
        MSG: geometry_msgs/Twist\nVector3 linear\nVector3 angular\n\
        ================================================================================\n\
        MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n";

    pub fn decode(data: &[u8]) -> Result<Self, String> {
        let mut r = RosReader::new(data, Self::TYPE);
        let m = Odometry {
            header: r.header()?,
            child_frame_id: r.string()?,
            position: r.f64s()?,
            orientation: r.f64s()?,
            pose_covariance: r.f64s()?,
            linear: r.f64s()?,
            angular: r.f64s()?,
            twist_covariance: r.f64s()?,
        };
        r.end()?;
        Ok(m)
    }

    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(760);
        self.header.encode(&mut out);
        put_str(&mut out, &self.child_frame_id);
        put_f64s(&mut out, &self.position);
        put_f64s(&mut out, &self.orientation);
        put_f64s(&mut out, &self.pose_covariance);
        put_f64s(&mut out, &self.linear);
        put_f64s(&mut out, &self.angular);
        put_f64s(&mut out, &self.twist_covariance);
        out
    }

    /// Heading about +z (radians, in (-pi, pi]) of the orientation quaternion.
    pub fn yaw(&self) -> f64 {
        let [x, y, z, w] = self.orientation;
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
    }
}

#[cfg(test)]
#[path = "rosbag_tests.rs"]
mod tests;
