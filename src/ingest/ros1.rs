//! ROS1 bag v2.0 record layer for the chunked-container engine (`chunked.rs`). Uses the index
//! section (connection and chunk-info records) when the bag header points at one, a linear
//! scan otherwise (unindexed `.bag.active` files). Chunks may be uncompressed, bz2 or lz4 (LZ4
//! frames). A truncated bag yields every intact message and a data-loss warning.

use std::collections::{BTreeMap, BTreeSet};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use super::chunked::{self, ChunkFault, ChunkFormat, ChunkRef, MsgAt, RawChunk, Top};
use super::decompress::Codec;
use super::error::{IngestError, Location, Warning, WarningKind};
use super::{map_file, Connection, LocalMap, Sink, SourceInfo, ROS1_MAGIC};

const OP_MSG_DATA: u8 = 0x02;
const OP_BAG_HEADER: u8 = 0x03;
const OP_CHUNK: u8 = 0x05;
const OP_CHUNK_INFO: u8 = 0x06;
const OP_CONNECTION: u8 = 0x07;

/// One record: header fields and data.
struct Rec<'a> {
    header: &'a [u8],
    data: &'a [u8],
    /// Offset of the record within the buffer walked.
    offset: usize,
    /// Offset just past the record.
    end: usize,
}

impl<'a> Rec<'a> {
    /// The value of header field `name`.
    fn field(&self, name: &[u8]) -> Option<&'a [u8]> {
        field(self.header, name)
    }

    fn op(&self) -> Option<u8> {
        self.field(b"op").and_then(|v| v.first().copied())
    }

    fn u32(&self, name: &[u8]) -> Option<u32> {
        self.field(name)
            .and_then(|v| v.try_into().ok())
            .map(u32::from_le_bytes)
    }

    fn u64(&self, name: &[u8]) -> Option<u64> {
        self.field(name)
            .and_then(|v| v.try_into().ok())
            .map(u64::from_le_bytes)
    }

    /// A ROS time field (sec, nsec as two u32) in nanoseconds.
    fn time(&self, name: &[u8]) -> Option<u64> {
        self.field(name).and_then(ros_time)
    }
}

/// ROS time (u32 sec, u32 nsec) → ns.
fn ros_time(v: &[u8]) -> Option<u64> {
    if v.len() != 8 {
        return None;
    }
    let sec = u32::from_le_bytes(v[0..4].try_into().ok()?);
    let nsec = u32::from_le_bytes(v[4..8].try_into().ok()?);
    Some(u64::from(sec) * 1_000_000_000 + u64::from(nsec))
}

/// Iterates `len`-prefixed `name=value` fields; returns the value of `name`.
fn field<'a>(mut h: &'a [u8], name: &[u8]) -> Option<&'a [u8]> {
    while h.len() >= 4 {
        let len = u32::from_le_bytes(h[0..4].try_into().ok()?) as usize;
        let f = h.get(4..4 + len)?;
        h = &h[4 + len..];
        let eq = f.iter().position(|&b| b == b'=')?;
        if &f[..eq] == name {
            return Some(&f[eq + 1..]);
        }
    }
    None
}

/// Reads the record at `pos`; `Ok(None)` at the end of `buf`.
fn record_at(buf: &[u8], pos: usize) -> Result<Option<Rec<'_>>, String> {
    if pos >= buf.len() {
        return Ok(None);
    }
    let take_len = |at: usize, what: &str| -> Result<(usize, usize), String> {
        let b = buf
            .get(at..at + 4)
            .ok_or_else(|| format!("{what} length cut off"))?;
        let len = u32::from_le_bytes(b.try_into().expect("4 bytes")) as usize;
        let start = at + 4;
        let left = buf.len() - start;
        if len > left {
            return Err(format!(
                "{what} declares {len} bytes but only {left} are left"
            ));
        }
        Ok((start, len))
    };
    let (hs, hl) = take_len(pos, "record header")?;
    let (ds, dl) = take_len(hs + hl, "record data")?;
    Ok(Some(Rec {
        header: &buf[hs..hs + hl],
        data: &buf[ds..ds + dl],
        offset: pos,
        end: ds + dl,
    }))
}

/// An open ROS1 bag.
pub struct BagFile {
    path: PathBuf,
    map: memmap2::Mmap,
    /// Offset of the first record after the bag header.
    data_start: usize,
    /// Chunks from the index, or `None` for a linear scan.
    chunks: Option<Vec<ChunkRef>>,
}

impl BagFile {
    /// Opens a bag: its index when present, else a linear scan.
    pub fn open(path: &Path) -> Result<(Self, SourceInfo), IngestError> {
        let map = map_file(path)?;
        if !map.starts_with(ROS1_MAGIC) {
            return Err(IngestError::corrupt(
                Location::at(path, 0),
                "missing ROS1 bag magic",
            ));
        }
        let pos = ROS1_MAGIC.len();
        let header = match record_at(&map, pos) {
            Ok(Some(r)) if r.op() == Some(OP_BAG_HEADER) => r,
            Ok(_) => {
                return Err(IngestError::corrupt(
                    Location::at(path, pos as u64),
                    "the bag header record is missing",
                ))
            }
            Err(what) => {
                return Err(IngestError::corrupt(
                    Location::at(path, pos as u64),
                    format!("bad bag header record: {what}"),
                ))
            }
        };
        let index_pos = header.u64(b"index_pos").unwrap_or(0);
        let chunk_count = header.u32(b"chunk_count").unwrap_or(0);
        let mut bag = BagFile {
            path: path.to_path_buf(),
            data_start: header.end,
            chunks: None,
            map,
        };
        let mut info = SourceInfo::default();
        let indexed = index_pos > 0
            && (index_pos as usize) < bag.map.len()
            && bag.read_index(index_pos as usize, chunk_count, &mut info);
        if !indexed {
            if index_pos != 0 {
                info.warnings.push(Warning::new(
                    WarningKind::IndexUnusable,
                    Location::at(path, index_pos),
                    "the bag index is missing or damaged; scanning the whole bag",
                ));
            }
            info = SourceInfo {
                warnings: std::mem::take(&mut info.warnings),
                ..SourceInfo::default()
            };
            bag.scan(&mut info);
        }
        Ok((bag, info))
    }

    /// Reads the index section; false if it is unusable.
    fn read_index(&mut self, index_pos: usize, chunk_count: u32, info: &mut SourceInfo) -> bool {
        let mut conns: BTreeMap<u32, Connection> = BTreeMap::new();
        let mut counts: BTreeMap<u32, u64> = BTreeMap::new();
        let mut chunks = Vec::new();
        let mut pos = index_pos;
        loop {
            let rec = match record_at(&self.map, pos) {
                Ok(Some(r)) => r,
                Ok(None) => break,
                Err(_) => return false,
            };
            pos = rec.end;
            match rec.op() {
                Some(OP_CONNECTION) => match connection(&rec) {
                    Some((id, c)) => {
                        conns.insert(id, c);
                    }
                    None => return false,
                },
                Some(OP_CHUNK_INFO) => match chunk_info(&rec) {
                    Some((c, per_conn)) => {
                        if let Some(e) = rec.time(b"end_time") {
                            info.see_time(e);
                        }
                        for (conn, n) in per_conn {
                            *counts.entry(conn).or_default() += u64::from(n);
                        }
                        if c.offset >= self.map.len() as u64 {
                            return false;
                        }
                        chunks.push(c);
                    }
                    None => return false,
                },
                _ => {}
            }
        }
        if chunks.len() != chunk_count as usize || conns.is_empty() && !chunks.is_empty() {
            return false;
        }
        for c in &chunks {
            info.compression
                .insert(self.chunk_compression(c.offset as usize));
        }
        for (id, mut c) in conns {
            c.message_count = counts.get(&id).copied().unwrap_or(0);
            info.conns.push((u64::from(id), c));
        }
        for c in &chunks {
            info.see_time(c.start_time);
        }
        chunks.sort_by_key(|c| (c.start_time, c.offset));
        self.chunks = Some(chunks);
        true
    }

    /// The compression field of the chunk record at `pos`.
    fn chunk_compression(&self, pos: usize) -> String {
        record_at(&self.map, pos)
            .ok()
            .flatten()
            .and_then(|r| {
                r.field(b"compression")
                    .map(|v| String::from_utf8_lossy(v).into_owned())
            })
            .unwrap_or_else(|| "?".into())
    }

    /// Linear scan for connections, counts, times and damage.
    fn scan(&self, info: &mut SourceInfo) {
        let mut conns: BTreeMap<u32, Connection> = BTreeMap::new();
        let mut counts: BTreeMap<u32, u64> = BTreeMap::new();
        let mut buf = Vec::new();
        let mut see_msg = |rec: &Rec<'_>, info: &mut SourceInfo| {
            if let (Some(c), Some(t)) = (rec.u32(b"conn"), rec.time(b"time")) {
                *counts.entry(c).or_default() += 1;
                info.see_time(t);
            }
        };
        let end = self.walk_records(|top| {
            match top {
                Walked::Record(rec) => match rec.op() {
                    Some(OP_CONNECTION) => add_conn(&mut conns, &rec),
                    Some(OP_MSG_DATA) => see_msg(&rec, info),
                    _ => {}
                },
                Walked::Chunk(offset, cut_short) => {
                    let (name, damage) = chunked::decompress_chunk(self, offset, &mut buf);
                    info.compression.extend(name);
                    let inner = walk_inner(&buf, |r| match r.op() {
                        Some(OP_MSG_DATA) => see_msg(r, info),
                        Some(OP_CONNECTION) => add_conn(&mut conns, r),
                        _ => {}
                    });
                    // A chunk cut short by the end of the file: the truncation warning of
                    // the walk covers it.
                    if !cut_short {
                        match (damage, inner) {
                            (Some(w), _) => info.warnings.push(w),
                            (None, Some(what)) => info
                                .warnings
                                .push(chunked::inner_damage(&self.path, offset, &what)),
                            (None, None) => {}
                        }
                    }
                }
            }
            ControlFlow::Continue(())
        });
        info.warnings.extend(end);
        for (id, mut c) in conns {
            c.message_count = counts.get(&id).copied().unwrap_or(0);
            info.conns.push((u64::from(id), c));
        }
    }

    /// Walks the top-level records from the first after the bag header to the end of the
    /// file; a chunk record cut short by the end of the file is handed on before the
    /// truncation warning is returned.
    fn walk_records(&self, mut f: impl FnMut(Walked<'_>) -> ControlFlow<()>) -> Option<Warning> {
        let mut pos = self.data_start;
        loop {
            match record_at(&self.map, pos) {
                Ok(Some(rec)) => {
                    pos = rec.end;
                    let flow = if rec.op() == Some(OP_CHUNK) {
                        f(Walked::Chunk(rec.offset, false))
                    } else {
                        f(Walked::Record(rec))
                    };
                    if flow.is_break() {
                        return None;
                    }
                }
                Ok(None) => return None,
                Err(what) => {
                    if self.chunk_header_at(pos).is_some() {
                        let _ = f(Walked::Chunk(pos, true));
                    }
                    return Some(chunked::truncated(&self.path, self.map.len(), pos, &what));
                }
            }
        }
    }

    /// The header fields of a chunk record at `pos` whose header is intact (its data may be
    /// cut short).
    fn chunk_header_at(&self, pos: usize) -> Option<&[u8]> {
        let hl = u32::from_le_bytes(self.map.get(pos..pos + 4)?.try_into().ok()?) as usize;
        let header = self.map.get(pos + 4..(pos + 4).checked_add(hl)?)?;
        (field(header, b"op") == Some(&[OP_CHUNK][..])).then_some(header)
    }

    /// Streams the wanted messages in log-time order.
    pub fn read(
        &self,
        map: &LocalMap,
        sink: &mut Sink<'_, '_>,
    ) -> Result<ControlFlow<()>, IngestError> {
        Ok(chunked::read(self, self.chunks.as_deref(), map, sink))
    }
}

/// A top-level record met by [`BagFile::walk_records`].
enum Walked<'a> {
    Record(Rec<'a>),
    /// A chunk record at this offset; whether it is cut short by the end of the file.
    Chunk(usize, bool),
}

impl ChunkFormat for BagFile {
    fn path(&self) -> &Path {
        &self.path
    }

    fn bytes(&self) -> &memmap2::Mmap {
        &self.map
    }

    fn chunk_at(&self, offset: usize) -> Result<RawChunk<'_>, ChunkFault> {
        let (header, data, record_len, cut_short) = match record_at(&self.map, offset) {
            Ok(Some(r)) => {
                if r.op() != Some(OP_CHUNK) {
                    return Err(ChunkFault::NotAChunk);
                }
                (r.header, r.data, r.end - offset, false)
            }
            Ok(None) => {
                return Err(ChunkFault::Damaged(
                    "offset beyond the end of the file".into(),
                ))
            }
            Err(what) => {
                // A chunk cut short by the end of the file: what is there may be salvaged.
                let Some(header) = self.chunk_header_at(offset) else {
                    return Err(ChunkFault::Damaged(what));
                };
                let ds = (offset + 4 + header.len() + 4).min(self.map.len());
                (header, &self.map[ds..], self.map.len() - offset, true)
            }
        };
        let name = field(header, b"compression")
            .map(|v| String::from_utf8_lossy(v).into_owned())
            .unwrap_or_default();
        let Some(size) = field(header, b"size")
            .and_then(|v| v.try_into().ok())
            .map(u32::from_le_bytes)
        else {
            return Err(ChunkFault::BadHeader("the chunk header has no size".into()));
        };
        Ok(RawChunk {
            codec: chunk_codec(name.as_bytes()),
            compression: name,
            data,
            declared: u64::from(size),
            crc: None,
            start_time: None,
            record_len,
            cut_short,
        })
    }

    fn chunk_messages(&self, buf: &[u8], f: &mut dyn FnMut(MsgAt)) -> Result<(), String> {
        match walk_inner(buf, |r| {
            if r.op() != Some(OP_MSG_DATA) {
                return;
            }
            if let (Some(c), Some(t)) = (r.u32(b"conn"), r.time(b"time")) {
                f(MsgAt {
                    local: u64::from(c),
                    log_time: t,
                    start: r.end - r.data.len(),
                    len: r.data.len(),
                });
            }
        }) {
            None => Ok(()),
            Some(what) => Err(what),
        }
    }

    fn walk(&self, f: &mut dyn FnMut(Top) -> ControlFlow<()>) -> Option<Warning> {
        self.walk_records(|w| match w {
            Walked::Chunk(offset, false) => f(Top::Chunk(offset)),
            Walked::Chunk(offset, true) => f(Top::CutChunk(offset)),
            Walked::Record(rec) if rec.op() == Some(OP_MSG_DATA) => {
                match (rec.u32(b"conn"), rec.time(b"time")) {
                    (Some(c), Some(t)) => f(Top::Message(MsgAt {
                        local: u64::from(c),
                        log_time: t,
                        start: rec.end - rec.data.len(),
                        len: rec.data.len(),
                    })),
                    _ => ControlFlow::Continue(()),
                }
            }
            Walked::Record(_) => ControlFlow::Continue(()),
        })
    }
}

/// Calls `f` on every intact record of a decompressed chunk; returns what stopped it early.
fn walk_inner(buf: &[u8], mut f: impl FnMut(&Rec<'_>)) -> Option<String> {
    let mut pos = 0;
    loop {
        match record_at(buf, pos) {
            Ok(Some(r)) => {
                pos = r.end;
                f(&r);
            }
            Ok(None) => return None,
            Err(what) => return Some(format!("at byte {pos} of the decompressed chunk: {what}")),
        }
    }
}

/// A ROS1 chunk compression name → codec.
fn chunk_codec(v: &[u8]) -> Option<Codec> {
    match v {
        b"none" => Some(Codec::None),
        b"bz2" => Some(Codec::Bz2),
        b"lz4" => Some(Codec::Lz4Frame),
        _ => None,
    }
}

/// Adds a connection record to the table (first definition wins).
fn add_conn(conns: &mut BTreeMap<u32, Connection>, rec: &Rec<'_>) {
    if let Some((id, c)) = connection(rec) {
        conns.entry(id).or_insert(c);
    }
}

/// Parses a connection record.
fn connection(rec: &Rec<'_>) -> Option<(u32, Connection)> {
    let id = rec.u32(b"conn")?;
    let text = |name: &[u8]| {
        field(rec.data, name)
            .map(|v| String::from_utf8_lossy(v).into_owned())
            .unwrap_or_default()
    };
    let topic = rec
        .field(b"topic")
        .map(|v| String::from_utf8_lossy(v).into_owned())
        .unwrap_or_else(|| text(b"topic"));
    Some((
        id,
        Connection {
            topic,
            msgtype: text(b"type"),
            message_encoding: "ros1".into(),
            schema_encoding: "ros1msg".into(),
            definition: text(b"message_definition"),
            type_hash: text(b"md5sum"),
            ..Connection::default()
        },
    ))
}

/// Parses a chunk-info record: the chunk and its per-connection counts.
fn chunk_info(rec: &Rec<'_>) -> Option<(ChunkRef, Vec<(u32, u32)>)> {
    let pos = rec.u64(b"chunk_pos")?;
    let start_time = rec.time(b"start_time")?;
    let count = rec.u32(b"count")? as usize;
    if rec.data.len() < count.checked_mul(8)? {
        return None;
    }
    let per_conn: Vec<(u32, u32)> = rec.data[..count * 8]
        .chunks_exact(8)
        .map(|b| {
            (
                u32::from_le_bytes(b[0..4].try_into().expect("4")),
                u32::from_le_bytes(b[4..8].try_into().expect("4")),
            )
        })
        .collect();
    let conns = per_conn
        .iter()
        .map(|p| u64::from(p.0))
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect();
    Some((
        ChunkRef {
            start_time,
            end_time: rec.time(b"end_time").unwrap_or(u64::MAX).max(start_time),
            offset: pos,
            locals: conns,
        },
        per_conn,
    ))
}
