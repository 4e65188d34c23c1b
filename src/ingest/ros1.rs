//! ROS1 bag v2.0 reader over a memory map. Uses the index section (connection and chunk-info
//! records) when the bag header points at one, a linear scan otherwise (unindexed
//! `.bag.active` files). Chunks may be uncompressed, bz2 or lz4 (LZ4 frames). A truncated
//! bag yields every intact message and a data-loss warning.

use std::borrow::Cow;
use std::collections::{BTreeMap, BTreeSet};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use super::decompress::{decompress, Codec};
use super::error::{IngestError, Location, Warning, HINT_TRUNCATED};
use super::merge::{Entry, Merger, Window};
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

/// A chunk to visit, from its chunk-info record.
#[derive(Clone, Debug)]
struct ChunkRef {
    start_time: u64,
    end_time: u64,
    pos: u64,
    conns: Vec<u32>,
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
                info.warnings.push(Warning {
                    loc: Location::at(path, index_pos),
                    what: "the bag index is missing or damaged; scanning the whole bag".into(),
                    data_loss: false,
                });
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
                        if c.pos as usize >= self.map.len() {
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
                .insert(self.chunk_compression(c.pos as usize));
        }
        for (id, mut c) in conns {
            c.message_count = counts.get(&id).copied().unwrap_or(0);
            info.conns.push((u64::from(id), c));
        }
        for c in &chunks {
            info.see_time(c.start_time);
        }
        chunks.sort_by_key(|c| (c.start_time, c.pos));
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

    /// Linear scan for connections, counts and times.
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
        let mut pos = self.data_start;
        loop {
            let rec = match record_at(&self.map, pos) {
                Ok(Some(r)) => r,
                Ok(None) => break,
                Err(what) => {
                    let partial = self.partial_chunk(pos, &mut buf);
                    if let Some(data) = partial {
                        walk_inner(data, |r| match r.op() {
                            Some(OP_MSG_DATA) => see_msg(r, info),
                            Some(OP_CONNECTION) => add_conn(&mut conns, r),
                            _ => {}
                        });
                    }
                    info.warnings.push(self.truncated(pos, &what));
                    break;
                }
            };
            pos = rec.end;
            match rec.op() {
                Some(OP_CONNECTION) => add_conn(&mut conns, &rec),
                Some(OP_MSG_DATA) => see_msg(&rec, info),
                Some(OP_CHUNK) => {
                    let (name, res) = self.decompress_chunk(&rec, &mut buf);
                    info.compression.insert(name);
                    if let Err(w) = &res {
                        info.warnings.push(w.clone());
                    }
                    let bad = walk_inner(&buf, |r| match r.op() {
                        Some(OP_MSG_DATA) => see_msg(r, info),
                        Some(OP_CONNECTION) => add_conn(&mut conns, r),
                        _ => {}
                    });
                    if let (Some(w), Ok(())) = (bad.map(|e| self.inner_damage(&rec, &e)), &res) {
                        info.warnings.push(w);
                    }
                    super::release(&self.map, rec.offset, rec.end - rec.offset);
                }
                _ => {}
            }
        }
        for (id, mut c) in conns {
            c.message_count = counts.get(&id).copied().unwrap_or(0);
            info.conns.push((u64::from(id), c));
        }
    }

    /// A warning for damage inside a chunk's records.
    fn inner_damage(&self, rec: &Rec<'_>, what: &str) -> Warning {
        Warning {
            loc: Location::at(&self.path, rec.offset as u64),
            what: format!(
                "damaged record inside the chunk ({what}); the rest of the chunk is lost"
            ),
            data_loss: true,
        }
    }

    fn truncated(&self, pos: usize, what: &str) -> Warning {
        Warning {
            loc: Location::at(&self.path, pos as u64),
            what: format!(
                "truncated or damaged: {what}; the {} bytes from here on were not read ({HINT_TRUNCATED})",
                self.map.len().saturating_sub(pos)
            ),
            data_loss: true,
        }
    }

    /// For a chunk record cut short by the end of the file, decompresses what is there.
    fn partial_chunk<'b>(&self, pos: usize, buf: &'b mut Vec<u8>) -> Option<&'b [u8]> {
        let hl = u32::from_le_bytes(self.map.get(pos..pos + 4)?.try_into().ok()?) as usize;
        let header = self.map.get(pos + 4..pos + 4 + hl)?;
        if field(header, b"op") != Some(&[OP_CHUNK][..]) {
            return None;
        }
        let ds = pos + 4 + hl + 4;
        let data = self.map.get(ds.min(self.map.len())..)?;
        let codec = chunk_codec(field(header, b"compression")?)?;
        let declared = field(header, b"size")
            .and_then(|v| v.try_into().ok())
            .map(u32::from_le_bytes)?;
        let _ = decompress(codec, data, u64::from(declared), buf);
        if codec == Codec::None {
            buf.clear();
            buf.extend_from_slice(data);
        }
        Some(&buf[..])
    }

    /// Decompresses a chunk record into `buf`; on failure `buf` keeps what could be decoded.
    fn decompress_chunk(&self, rec: &Rec<'_>, buf: &mut Vec<u8>) -> (String, Result<(), Warning>) {
        let name = rec
            .field(b"compression")
            .map(|v| String::from_utf8_lossy(v).into_owned())
            .unwrap_or_default();
        let loc = Location::at(&self.path, rec.offset as u64);
        let fail = |what: String| Warning {
            loc: loc.clone(),
            what: format!(
                "chunk damaged ({what}); the messages after the damage in this chunk are lost"
            ),
            data_loss: true,
        };
        let Some(codec) = rec.field(b"compression").and_then(chunk_codec) else {
            buf.clear();
            return (
                name.clone(),
                Err(fail(format!("unsupported compression `{name}`"))),
            );
        };
        let Some(size) = rec.u32(b"size") else {
            buf.clear();
            return (name, Err(fail("chunk header has no size".into())));
        };
        let res = decompress(codec, rec.data, u64::from(size), buf).map_err(fail);
        (name, res)
    }

    /// Streams the wanted messages in log-time order.
    pub fn read(
        &self,
        map: &LocalMap,
        sink: &mut Sink<'_, '_>,
    ) -> Result<ControlFlow<()>, IngestError> {
        let mut merger = Merger::default();
        let flow = match &self.chunks {
            Some(chunks) => self.read_indexed(chunks, map, sink, &mut merger),
            None => self.read_linear(map, sink, &mut merger),
        };
        if flow.is_break() {
            return Ok(flow);
        }
        Ok(merger.finish(&mut |e| sink.emit(e)))
    }

    fn read_indexed<'m>(
        &'m self,
        chunks: &[ChunkRef],
        map: &LocalMap,
        sink: &mut Sink<'_, '_>,
        merger: &mut Merger<'m>,
    ) -> ControlFlow<()> {
        for c in chunks {
            if !sink.window.overlaps(c.start_time, c.end_time) {
                continue;
            }
            let wanted = c
                .conns
                .iter()
                .any(|&id| map.get(u64::from(id)).is_some_and(|g| sink.wants(g)));
            if !wanted {
                continue;
            }
            merger.drain(c.start_time, &mut |e| sink.emit(e))?;
            let before = sink.report.warnings.len();
            match record_at(&self.map, c.pos as usize) {
                Ok(Some(rec)) if rec.op() == Some(OP_CHUNK) => {
                    let w = self.load_chunk(&rec, map, sink, merger);
                    merger.push(w);
                }
                Ok(_) => sink.warn(Warning {
                    loc: Location::at(&self.path, c.pos),
                    what: "chunk info points at something that is not a chunk; chunk skipped"
                        .into(),
                    data_loss: true,
                }),
                Err(what) => sink.warn(self.truncated(c.pos as usize, &what)),
            }
            sink.note_lost(
                before,
                &self.path,
                (c.start_time, c.end_time),
                c.conns.iter().map(|&id| u64::from(id)),
                map,
            );
        }
        ControlFlow::Continue(())
    }

    fn read_linear<'m>(
        &'m self,
        map: &LocalMap,
        sink: &mut Sink<'_, '_>,
        merger: &mut Merger<'m>,
    ) -> ControlFlow<()> {
        let mut pos = self.data_start;
        loop {
            let rec = match record_at(&self.map, pos) {
                Ok(Some(r)) => r,
                Ok(None) => break,
                Err(_) => {
                    // Salvage the intact records of a chunk cut short; the scan at open
                    // already reported the truncation.
                    let mut buf = merger.take_buffer();
                    if self.partial_chunk(pos, &mut buf).is_some() {
                        let entries = self.entries(&buf, map, sink);
                        let w = Window::new(Cow::Owned(buf), entries);
                        merger.push(w);
                    }
                    break;
                }
            };
            pos = rec.end;
            match rec.op() {
                Some(OP_CHUNK) => {
                    let w = self.load_chunk(&rec, map, sink, merger);
                    let first = w.entries.iter().map(|e| e.log_time).min();
                    if let Some(t) = first {
                        merger.drain(t, &mut |e| sink.emit(e))?;
                    }
                    merger.push(w);
                }
                Some(OP_MSG_DATA) => {
                    let (Some(c), Some(t)) = (rec.u32(b"conn"), rec.time(b"time")) else {
                        continue;
                    };
                    let Some(g) = map.get(u64::from(c)).filter(|&g| sink.wants(g)) else {
                        continue;
                    };
                    merger.drain(t, &mut |e| sink.emit(e))?;
                    let start = rec.end - rec.data.len();
                    let e = Entry {
                        log_time: t,
                        conn: g,
                        start,
                        len: rec.data.len(),
                    };
                    merger.push(Window::new(Cow::Borrowed(&self.map[..]), vec![e]));
                }
                _ => {}
            }
        }
        ControlFlow::Continue(())
    }

    /// Decompresses a chunk and collects its wanted messages into a window.
    fn load_chunk<'m>(
        &'m self,
        rec: &Rec<'_>,
        map: &LocalMap,
        sink: &mut Sink<'_, '_>,
        merger: &mut Merger<'m>,
    ) -> Window<'m> {
        let mut buf = merger.take_buffer();
        let (_, res) = self.decompress_chunk(rec, &mut buf);
        let reported = self.chunks.is_none();
        if let Err(w) = res {
            if !reported {
                sink.warn(w);
            }
        } else if let Some(what) = walk_inner(&buf, |_| {}) {
            if !reported {
                sink.warn(self.inner_damage(rec, &what));
            }
        }
        let entries = self.entries(&buf, map, sink);
        super::release(&self.map, rec.offset, rec.end - rec.offset);
        Window::new(Cow::Owned(buf), entries)
    }

    /// The wanted message-data records of a decompressed chunk.
    fn entries(&self, buf: &[u8], map: &LocalMap, sink: &Sink<'_, '_>) -> Vec<Entry> {
        let mut entries = Vec::new();
        walk_inner(buf, |r| {
            if r.op() != Some(OP_MSG_DATA) {
                return;
            }
            let (Some(c), Some(t)) = (r.u32(b"conn"), r.time(b"time")) else {
                return;
            };
            if let Some(g) = map.get(u64::from(c)).filter(|&g| sink.wants(g)) {
                entries.push(Entry {
                    log_time: t,
                    conn: g,
                    start: r.end - r.data.len(),
                    len: r.data.len(),
                });
            }
        });
        entries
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
        .map(|p| p.0)
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect();
    Some((
        ChunkRef {
            start_time,
            end_time: rec.time(b"end_time").unwrap_or(u64::MAX).max(start_time),
            pos,
            conns,
        },
        per_conn,
    ))
}
