//! MCAP record layer for the chunked-container engine (`chunked.rs`): the summary (chunk
//! indexes, channels, statistics) when it is intact, lists every channel and has chunk
//! indexes; else a linear scan at open for channels, counts and damage (tolerating a missing
//! end, a damaged summary and missing message-index records). Chunk CRCs are checked by the
//! engine whenever the writer stored one.

use std::collections::{BTreeMap, HashMap};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use mcap::records::{op, Record};

use super::chunked::{self, ChunkFault, ChunkFormat, ChunkRef, MsgAt, RawChunk, Top};
use super::decompress::Codec;
use super::error::{IngestError, Location, Warning, WarningKind};
use super::{map_file, rosbag2, Connection, LocalMap, Sink, SourceInfo, MCAP_MAGIC};

/// Size of an MCAP record's opcode + length prefix.
const RECORD_PREFIX: usize = 9;
/// Size of a message record's fixed header (channel, sequence, log and publish time).
const MESSAGE_HEADER: usize = 22;

/// An open MCAP file (plain or rosbag2 storage).
pub struct McapFile {
    path: PathBuf,
    map: memmap2::Mmap,
    /// Chunks to read in index order, or `None` for a linear scan.
    chunks: Option<Vec<ChunkRef>>,
    /// Local channel id → topic (for messages).
    topics: HashMap<u16, String>,
    /// rosbag2 `compression_mode: message`: every payload is a zstd frame.
    per_message_zstd: bool,
}

/// A top-level or in-chunk record.
struct Rec<'a> {
    op: u8,
    body: &'a [u8],
    /// Offset of the opcode byte within the buffer walked.
    offset: usize,
}

/// Reads the record at `pos` of `buf`; `Ok(None)` at the end of `buf`.
fn record_at(buf: &[u8], pos: usize) -> Result<Option<Rec<'_>>, String> {
    if pos >= buf.len() {
        return Ok(None);
    }
    let rest = &buf[pos..];
    if rest.len() < RECORD_PREFIX {
        return Err(format!(
            "record header needs {RECORD_PREFIX} bytes but only {} are left",
            rest.len()
        ));
    }
    let op = rest[0];
    let len = u64::from_le_bytes(rest[1..9].try_into().expect("8 bytes"));
    let avail = (rest.len() - RECORD_PREFIX) as u64;
    if len > avail {
        return Err(format!(
            "record (opcode 0x{op:02x}) declares {len} bytes but only {avail} are left"
        ));
    }
    Ok(Some(Rec {
        op,
        body: &rest[RECORD_PREFIX..RECORD_PREFIX + len as usize],
        offset: pos,
    }))
}

/// Channel id and log time of a message record body.
fn message_header(body: &[u8]) -> Option<(u16, u64)> {
    if body.len() < MESSAGE_HEADER {
        return None;
    }
    let chan = u16::from_le_bytes([body[0], body[1]]);
    let t = u64::from_le_bytes(body[6..14].try_into().ok()?);
    Some((chan, t))
}

/// Maps an MCAP chunk compression string to a codec.
fn codec(name: &str) -> Option<Codec> {
    match name {
        "" => Some(Codec::None),
        "zstd" => Some(Codec::Zstd),
        "lz4" => Some(Codec::Lz4Frame),
        _ => None,
    }
}

/// Checks every length prefix of a record's layout (schema, channel, chunk and the summary
/// records) against the bytes left. The `mcap` crate allocates a field's declared length
/// before reading it, so a corrupt 4-byte length would otherwise cost up to 4 GiB (found by
/// fuzzing; tests/ingest_fuzz_regressions.rs). Records of other kinds pass unchecked.
fn check_lengths(op: u8, body: &[u8]) -> Result<(), String> {
    // Fixed bytes, then u32- or u64-prefixed fields, in layout order (MCAP spec).
    enum F {
        Fixed(usize),
        Len32,
        Len64,
        /// A u32-byte-length map of u32-length-prefixed key and value strings.
        StrMap,
    }
    use F::*;
    let layout: &[F] = match op {
        op::SCHEMA => &[Fixed(2), Len32, Len32, Len32],
        op::CHANNEL => &[Fixed(4), Len32, Len32, StrMap],
        op::CHUNK => &[Fixed(28), Len32, Len64],
        op::CHUNK_INDEX => &[Fixed(32), Len32, Fixed(8), Len32, Fixed(16)],
        op::STATISTICS => &[Fixed(42), Len32],
        op::METADATA_INDEX => &[Fixed(16), Len32],
        op::ATTACHMENT_INDEX => &[Fixed(40), Len32, Len32],
        _ => &[],
    };
    let mut pos = 0usize;
    for f in layout {
        let left = body.len().saturating_sub(pos);
        let (width, len) = match f {
            Fixed(n) => (0, *n as u64),
            Len32 if left >= 4 => (
                4,
                u64::from(u32::from_le_bytes(
                    body[pos..pos + 4].try_into().unwrap_or_default(),
                )),
            ),
            Len64 if left >= 8 => (
                8,
                u64::from_le_bytes(body[pos..pos + 8].try_into().unwrap_or_default()),
            ),
            StrMap if left >= 4 => {
                let len = u64::from(u32::from_le_bytes(
                    body[pos..pos + 4].try_into().unwrap_or_default(),
                ));
                if len <= (left - 4) as u64 {
                    check_string_map(&body[pos + 4..pos + 4 + len as usize])
                        .map_err(|e| format!("map at byte {pos}: {e}"))?;
                }
                (4, len)
            }
            _ => return Err(format!("record ends inside a length field at byte {pos}")),
        };
        if len > (left - width) as u64 {
            return Err(format!(
                "a field at byte {pos} declares {len} bytes but only {} remain in the record",
                left - width
            ));
        }
        pos += width + len as usize;
    }
    Ok(())
}

/// Every key and value of a string map fits in the map's bytes.
fn check_string_map(mut m: &[u8]) -> Result<(), String> {
    while !m.is_empty() {
        for _ in 0..2 {
            if m.len() < 4 {
                return Err("entry ends inside a length field".into());
            }
            let len = u32::from_le_bytes(m[..4].try_into().unwrap_or_default()) as usize;
            if len > m.len() - 4 {
                return Err(format!(
                    "a string declares {len} bytes but only {} remain",
                    m.len() - 4
                ));
            }
            m = &m[4 + len..];
        }
    }
    Ok(())
}

/// `mcap::parse_record` after [`check_lengths`].
fn parse_record_checked(op: u8, body: &[u8]) -> Result<Record<'_>, String> {
    check_lengths(op, body)?;
    mcap::parse_record(op, body).map_err(|e| e.to_string())
}

/// Whether the summary section can be handed to `mcap::Summary::read` safely: the footer is
/// where it should be and every summary record fits and passes [`check_lengths`].
fn summary_is_sane(map: &[u8]) -> bool {
    let n = map.len();
    if n < MCAP_MAGIC.len() * 2 + 29 {
        return false;
    }
    let f = n - MCAP_MAGIC.len() - 29;
    let u64_at = |p: usize| u64::from_le_bytes(map[p..p + 8].try_into().unwrap_or_default());
    if map[f] != op::FOOTER || u64_at(f + 1) != 20 {
        return false;
    }
    let start = u64_at(f + 9);
    if start == 0 {
        return true;
    }
    let Ok(mut pos) = usize::try_from(start) else {
        return false;
    };
    while pos < f {
        if pos + 9 > f {
            return false;
        }
        let len = u64_at(pos + 1);
        let Some(end) = usize::try_from(len)
            .ok()
            .and_then(|l| (pos + 9).checked_add(l))
        else {
            return false;
        };
        if end > f || check_lengths(map[pos], &map[pos + 9..end]).is_err() {
            return false;
        }
        pos = end;
    }
    pos == f
}

/// Schemas and channels met so far, turned into connections.
#[derive(Default)]
struct Catalog {
    schemas: HashMap<u16, (String, String, String)>,
    channels: BTreeMap<u16, Connection>,
    counts: BTreeMap<u16, u64>,
}

impl Catalog {
    fn add_record(&mut self, op: u8, body: &[u8]) -> Result<(), String> {
        match op {
            op::SCHEMA => {
                if let Record::Schema { header, data } =
                    parse_record_checked(op, body).map_err(|e| format!("bad schema record: {e}"))?
                {
                    let text = String::from_utf8_lossy(&data).into_owned();
                    self.schemas
                        .insert(header.id, (header.name, header.encoding, text));
                }
            }
            op::CHANNEL => {
                if let Record::Channel(c) = parse_record_checked(op, body)
                    .map_err(|e| format!("bad channel record: {e}"))?
                {
                    let (name, enc, def) =
                        self.schemas.get(&c.schema_id).cloned().unwrap_or_default();
                    self.channels.entry(c.id).or_insert(Connection {
                        topic: c.topic,
                        msgtype: name,
                        message_encoding: c.message_encoding,
                        schema_encoding: enc,
                        definition: def,
                        type_hash: c
                            .metadata
                            .get("type_description_hash")
                            .cloned()
                            .unwrap_or_default(),
                        ..Connection::default()
                    });
                }
            }
            _ => {}
        }
        Ok(())
    }

    fn into_conns(self) -> Vec<(u64, Connection)> {
        let counts = self.counts;
        self.channels
            .into_iter()
            .map(|(id, mut c)| {
                c.message_count = counts.get(&id).copied().unwrap_or(0);
                (u64::from(id), c)
            })
            .collect()
    }
}

impl McapFile {
    /// Opens an MCAP file: summary when usable, else a full linear scan for channels/counts.
    pub fn open(
        path: &Path,
        meta: Option<&rosbag2::Metadata>,
    ) -> Result<(Self, SourceInfo), IngestError> {
        let tmp = rosbag2::decompressed_copy(path)?;
        let map = map_file(tmp.as_ref().map_or(path, |t| t.path()))?;
        drop(tmp); // the map keeps the data of the (now unlinked) temporary file
        if !map.starts_with(MCAP_MAGIC) {
            return Err(IngestError::corrupt(
                Location::at(path, 0),
                "missing MCAP magic",
            ));
        }
        let mut file = McapFile {
            path: path.to_path_buf(),
            map,
            chunks: None,
            topics: HashMap::new(),
            per_message_zstd: false,
        };
        let mut info = SourceInfo::default();
        if let Some(m) = meta {
            if m.per_message() {
                info.compression
                    .insert(format!("{} (message)", m.compression_format));
                file.per_message_zstd = true;
            } else if m.compression_mode.eq_ignore_ascii_case("file") {
                info.compression
                    .insert(format!("{} (file)", m.compression_format));
            }
        }
        let indexed = match file.summary() {
            Ok(Some(s)) => file.use_summary(&s, &mut info),
            Ok(None) => false,
            Err(what) => {
                info.warnings.push(Warning::new(
                    WarningKind::IndexUnusable,
                    Location::file(path),
                    format!("summary unreadable ({what}); scanning the whole file"),
                ));
                false
            }
        };
        if !indexed {
            info.conns.clear();
            file.scan(&mut info);
        }
        file.topics = info
            .conns
            .iter()
            .map(|(id, c)| (*id as u16, c.topic.clone()))
            .collect();
        Ok((file, info))
    }

    /// `Summary::read`, with a panic in the crate turned into an error.
    fn summary(&self) -> Result<Option<mcap::Summary>, String> {
        let map: &[u8] = &self.map;
        if !summary_is_sane(map) {
            return Err("the summary section is damaged (a record length does not fit)".into());
        }
        match std::panic::catch_unwind(|| mcap::Summary::read(map)) {
            Ok(Ok(s)) => Ok(s),
            Ok(Err(e)) => Err(e.to_string()),
            Err(_) => Err("the mcap crate panicked on the summary".into()),
        }
    }

    /// Uses a summary if it is complete; returns whether the file can be read by index.
    fn use_summary(&mut self, s: &mcap::Summary, info: &mut SourceInfo) -> bool {
        let Some(stats) = &s.stats else { return false };
        let known = |id: &u16| s.channels.contains_key(id);
        let complete = !s.channels.is_empty()
            && stats.channel_message_counts.keys().all(known)
            && s.chunk_indexes
                .iter()
                .all(|c| c.message_index_offsets.keys().all(known));
        let len = self.map.len() as u64;
        let in_file = s.chunk_indexes.iter().all(|c| {
            c.chunk_start_offset
                .checked_add(c.chunk_length)
                .is_some_and(|end| end <= len)
        });
        if !complete || !in_file || s.chunk_indexes.is_empty() {
            return false;
        }
        // The summary's channels are a hash map: in channel-id order, so that connections
        // (and `inspect`'s topics) come in the same order on every run.
        let mut channels: Vec<_> = s.channels.iter().collect();
        channels.sort_by_key(|(id, _)| **id);
        for (id, ch) in channels {
            let (name, enc, def) = match &ch.schema {
                Some(sc) => (
                    sc.name.clone(),
                    sc.encoding.clone(),
                    String::from_utf8_lossy(&sc.data).into_owned(),
                ),
                None => Default::default(),
            };
            info.conns.push((
                u64::from(*id),
                Connection {
                    topic: ch.topic.clone(),
                    msgtype: name,
                    message_encoding: ch.message_encoding.clone(),
                    schema_encoding: enc,
                    definition: def,
                    type_hash: ch
                        .metadata
                        .get("type_description_hash")
                        .cloned()
                        .unwrap_or_default(),
                    message_count: stats.channel_message_counts.get(id).copied().unwrap_or(0),
                    ..Connection::default()
                },
            ));
        }
        if stats.message_count > 0 {
            info.see_time(stats.message_start_time);
            info.see_time(stats.message_end_time);
        }
        let mut chunks: Vec<ChunkRef> = s
            .chunk_indexes
            .iter()
            .map(|c| {
                info.compression
                    .insert(chunked::compression_name(&c.compression));
                ChunkRef {
                    start_time: c.message_start_time,
                    end_time: c.message_end_time,
                    offset: c.chunk_start_offset,
                    locals: c.message_index_offsets.keys().map(|&k| k.into()).collect(),
                }
            })
            .collect();
        chunks.sort_by_key(|c| (c.start_time, c.offset));
        self.chunks = Some(chunks);
        true
    }

    /// Linear scan collecting channels, counts, times and damage.
    fn scan(&self, info: &mut SourceInfo) {
        let mut cat = Catalog::default();
        let mut buf = Vec::new();
        let mut times: (Option<u64>, Option<u64>) = (None, None);
        let end = self.walk_records(|rec| {
            match rec.op {
                op::CHUNK => {
                    let (name, damage) = chunked::decompress_chunk(self, rec.offset, &mut buf);
                    info.compression.extend(name);
                    let inner = walk_chunk(&buf, |inner| {
                        if inner.op == op::MESSAGE {
                            if let Some((ch, t)) = message_header(inner.body) {
                                *cat.counts.entry(ch).or_default() += 1;
                                see(&mut times, t);
                            }
                        } else {
                            let _ = cat.add_record(inner.op, inner.body);
                        }
                    });
                    match (damage, inner) {
                        (Some(w), _) => info.warnings.push(w),
                        (None, Err(what)) => info
                            .warnings
                            .push(chunked::inner_damage(&self.path, rec.offset, &what)),
                        (None, Ok(())) => {}
                    }
                }
                op::MESSAGE => {
                    if let Some((ch, t)) = message_header(rec.body) {
                        *cat.counts.entry(ch).or_default() += 1;
                        see(&mut times, t);
                    }
                    info.compression.insert("none (unchunked)".into());
                }
                _ => {
                    if let Err(what) = cat.add_record(rec.op, rec.body) {
                        info.warnings.push(Warning::new(
                            WarningKind::BadRecord,
                            Location::at(&self.path, rec.offset as u64),
                            what,
                        ));
                    }
                }
            }
            ControlFlow::Continue(())
        });
        if let Some(w) = end {
            info.warnings.push(w);
        }
        if let (Some(s), Some(e)) = times {
            info.see_time(s);
            info.see_time(e);
        }
        for id in cat.counts.keys() {
            if !cat.channels.contains_key(id) {
                info.warnings.push(Warning::new(
                    WarningKind::UnknownConnection,
                    Location::file(&self.path),
                    format!(
                        "{} messages on channel {id} which has no Channel record; they are skipped",
                        cat.counts[id]
                    ),
                ));
            }
        }
        info.conns = cat.into_conns();
    }

    /// Walks the top-level records of the data section until the data end/footer; returns a
    /// warning if the file ends early or a record is damaged.
    fn walk_records(&self, mut f: impl FnMut(&Rec<'_>) -> ControlFlow<()>) -> Option<Warning> {
        let buf: &[u8] = &self.map;
        let mut pos = MCAP_MAGIC.len();
        loop {
            match record_at(buf, pos) {
                Ok(Some(rec)) => {
                    if rec.op == op::DATA_END || rec.op == op::FOOTER {
                        return None;
                    }
                    let next = pos + RECORD_PREFIX + rec.body.len();
                    if f(&rec).is_break() {
                        return None;
                    }
                    pos = next;
                }
                Ok(None) => {
                    return Some(chunked::truncated(
                        &self.path,
                        self.map.len(),
                        pos,
                        "the file ends without a data-end record",
                    ))
                }
                Err(what) => {
                    return Some(chunked::truncated(&self.path, self.map.len(), pos, &what))
                }
            }
        }
    }

    /// Streams the wanted messages in log-time order.
    pub fn read(
        &self,
        map: &LocalMap,
        sink: &mut Sink<'_, '_>,
    ) -> Result<ControlFlow<()>, IngestError> {
        sink.payload_zstd = self.per_message_zstd;
        let flow = chunked::read(self, self.chunks.as_deref(), map, sink);
        sink.payload_zstd = false;
        Ok(flow)
    }
}

impl ChunkFormat for McapFile {
    fn path(&self) -> &Path {
        &self.path
    }

    fn bytes(&self) -> &memmap2::Mmap {
        &self.map
    }

    fn chunk_at(&self, offset: usize) -> Result<RawChunk<'_>, ChunkFault> {
        let rec = match record_at(&self.map, offset) {
            Ok(Some(r)) => r,
            Ok(None) => {
                return Err(ChunkFault::Damaged(
                    "offset beyond the end of the file".into(),
                ))
            }
            Err(what) => return Err(ChunkFault::Damaged(what)),
        };
        if rec.op != op::CHUNK {
            return Err(ChunkFault::NotAChunk);
        }
        let b = rec.body;
        check_lengths(op::CHUNK, b).map_err(ChunkFault::BadHeader)?;
        // Layout (checked above): start u64, end u64, uncompressed size u64, CRC u32,
        // compression (u32 length + bytes), records (u64 length + bytes).
        let u64_at = |p: usize| u64::from_le_bytes(b[p..p + 8].try_into().unwrap_or_default());
        let crc = u32::from_le_bytes(b[24..28].try_into().unwrap_or_default());
        let clen = u32::from_le_bytes(b[28..32].try_into().unwrap_or_default()) as usize;
        let name = String::from_utf8_lossy(&b[32..32 + clen]).into_owned();
        let rlen = u64_at(32 + clen) as usize;
        let data = &b[40 + clen..40 + clen + rlen];
        Ok(RawChunk {
            codec: codec(&name),
            compression: name,
            data,
            declared: u64_at(16),
            crc: (crc != 0).then_some(crc),
            start_time: Some(u64_at(0)),
            record_len: RECORD_PREFIX + b.len(),
            cut_short: false,
        })
    }

    fn chunk_messages(&self, buf: &[u8], f: &mut dyn FnMut(MsgAt)) -> Result<(), String> {
        walk_chunk(buf, |r| {
            if r.op != op::MESSAGE {
                return;
            }
            if let Some((ch, t)) = message_header(r.body) {
                f(MsgAt {
                    local: u64::from(ch),
                    log_time: t,
                    start: r.offset + RECORD_PREFIX + MESSAGE_HEADER,
                    len: r.body.len() - MESSAGE_HEADER,
                });
            }
        })
    }

    fn walk(&self, f: &mut dyn FnMut(Top) -> ControlFlow<()>) -> Option<Warning> {
        self.walk_records(|rec| match rec.op {
            op::CHUNK => f(Top::Chunk(rec.offset)),
            op::MESSAGE => match message_header(rec.body) {
                Some((ch, t)) => f(Top::Message(MsgAt {
                    local: u64::from(ch),
                    log_time: t,
                    start: rec.offset + RECORD_PREFIX + MESSAGE_HEADER,
                    len: rec.body.len() - MESSAGE_HEADER,
                })),
                None => ControlFlow::Continue(()),
            },
            _ => ControlFlow::Continue(()),
        })
    }
}

/// Calls `f` on every intact record of a decompressed chunk; what stopped it early.
fn walk_chunk(buf: &[u8], mut f: impl FnMut(&Rec<'_>)) -> Result<(), String> {
    let mut pos = 0;
    loop {
        match record_at(buf, pos) {
            Ok(Some(r)) => {
                pos += RECORD_PREFIX + r.body.len();
                f(&r);
            }
            Ok(None) => return Ok(()),
            Err(what) => return Err(format!("at byte {pos} of the decompressed chunk: {what}")),
        }
    }
}

fn see(times: &mut (Option<u64>, Option<u64>), t: u64) {
    times.0 = Some(times.0.map_or(t, |s| s.min(t)));
    times.1 = Some(times.1.map_or(t, |e| e.max(t)));
}

#[cfg(test)]
mod tests {
    use super::summary_is_sane;

    #[test]
    fn summaries_of_well_formed_files_pass_the_length_check() {
        let root = env!("CARGO_MANIFEST_DIR");
        for f in [
            "fixtures/demo/session.mcap",
            "fixtures/ingest/recordings/plain_lz4.mcap",
            "fixtures/ingest/recordings/plain_none.mcap",
            "fixtures/ingest/recordings/plain_ros1_zstd.mcap",
        ] {
            let data = std::fs::read(format!("{root}/{f}")).unwrap();
            assert!(summary_is_sane(&data), "{f}");
        }
        for f in ["mcap-oom-declared-1gb.mcap", "mcap-oom-declared-2gb.mcap"] {
            let data = std::fs::read(format!("{root}/fixtures/ingest/fuzz/{f}")).unwrap();
            let _ = summary_is_sane(&data); // must not panic; either answer is fine
        }
        assert!(!summary_is_sane(b"\x89MCAP0\r\n"));
    }
}
