//! The one engine for chunked containers (MCAP, ROS1 bag v2.0, rosbag2's MCAP storage).
//!
//! A format implements [`ChunkFormat`]: where a chunk record's compressed bytes are and how
//! they are compressed ([`ChunkFormat::chunk_at`]), the message records of a decompressed
//! chunk ([`ChunkFormat::chunk_messages`]) and a linear walk of the top-level records
//! ([`ChunkFormat::walk`]). Everything else lives here, once:
//!
//! - **chunk selection**: from the format's chunk index ([`ChunkRef`]s), only chunks that hold a
//!   wanted connection and meet the time window are read;
//! - **decompression** (`decompress.rs`, sizes bounded by the compressed length) and the CRC
//!   check, in parallel on up to `threads` worker threads with at most [`IN_FLIGHT_PER_THREAD`]
//!   × threads decompressed chunks waiting, consumed in index order (so memory is flat in the
//!   file size and the delivered order does not depend on the thread count);
//! - **entries** (connection, log time, payload range) and the **k-way merge** of overlapping
//!   chunks in log-time order (`merge::Merger`);
//! - the **linear scan** when the index is missing or damaged;
//! - **one warning and data-loss policy**, with typed [`WarningKind`]s:
//!   * a chunk whose stored CRC does not match, whose header is unusable or whose compression
//!     is unknown is lost whole ([`WarningKind::ChunkLost`]);
//!   * a chunk that fails to decompress, decompresses to the wrong size or holds a damaged
//!     record keeps the records before the damage ([`WarningKind::ChunkPartlyLost`]);
//!   * the first damaged top-level record ends the file ([`WarningKind::Truncated`]); the
//!     intact part of a chunk cut short by the end of the file is kept;
//!   * damage is reported once: by the read for indexed files (with the lost time range and
//!     topics from the index), by the scan at open for files read linearly.

use std::borrow::Cow;
use std::ops::ControlFlow;
use std::path::Path;
use std::sync::{Condvar, Mutex, MutexGuard};

use super::decompress::{decompress, Codec};
use super::error::{Location, Warning, WarningKind, HINT_TRUNCATED};
use super::merge::{Entry, Merger, Window};
use super::{LocalMap, Sink};

/// Decompressed chunks allowed to wait per worker thread (bounds memory with many threads).
pub const IN_FLIGHT_PER_THREAD: usize = 2;

/// One chunk of a format's index.
#[derive(Clone, Debug)]
pub(crate) struct ChunkRef {
    /// Log-time range of the chunk's messages (from the index).
    pub start_time: u64,
    pub end_time: u64,
    /// File offset of the chunk record.
    pub offset: u64,
    /// Local connection ids with messages in the chunk; empty when the index does not say.
    pub locals: Vec<u64>,
}

/// A chunk record's compressed payload as its header describes it.
pub(crate) struct RawChunk<'a> {
    /// `None` for a compression odocal does not read.
    pub codec: Option<Codec>,
    /// The compression as the file names it (`zstd`, `bz2`, `` for none, …).
    pub compression: String,
    pub data: &'a [u8],
    /// Declared uncompressed size.
    pub declared: u64,
    /// CRC-32 of the uncompressed bytes, when the writer stored one.
    pub crc: Option<u32>,
    /// Earliest message time, when the chunk header has it.
    pub start_time: Option<u64>,
    /// Length of the whole record in the file (released from memory after decompression).
    pub record_len: usize,
    /// The record is cut short by the end of the file; `data` is what is there.
    pub cut_short: bool,
}

/// Why [`ChunkFormat::chunk_at`] found no chunk.
pub(crate) enum ChunkFault {
    /// The record there is intact but not a chunk.
    NotAChunk,
    /// The record's framing is damaged (length beyond the file, …).
    Damaged(String),
    /// A chunk record whose header cannot be used.
    BadHeader(String),
}

/// A message record: local connection id, log time and payload range in the walked buffer.
#[derive(Clone, Copy, Debug)]
pub(crate) struct MsgAt {
    pub local: u64,
    pub log_time: u64,
    pub start: usize,
    pub len: usize,
}

/// A top-level record met by [`ChunkFormat::walk`].
pub(crate) enum Top {
    /// A chunk record at this offset.
    Chunk(usize),
    /// A chunk record cut short by the end of the file (the walk then ends with a
    /// [`truncated`] warning, which covers the chunk's loss).
    CutChunk(usize),
    /// A message outside chunks; the payload range is in the file.
    Message(MsgAt),
}

/// The record layer of a chunked container.
pub(crate) trait ChunkFormat: Sync {
    /// The file, for warnings.
    fn path(&self) -> &Path;
    /// The file's bytes.
    fn bytes(&self) -> &memmap2::Mmap;
    /// The chunk record at `offset`.
    fn chunk_at(&self, offset: usize) -> Result<RawChunk<'_>, ChunkFault>;
    /// Calls `f` for every message record of a decompressed chunk, in record order; the
    /// description of the first damaged record, if any, after the intact ones.
    fn chunk_messages(&self, buf: &[u8], f: &mut dyn FnMut(MsgAt)) -> Result<(), String>;
    /// Walks the top-level records after the file header up to the end of the data; a
    /// [`truncated`] warning when the file ends early or a record is damaged.
    fn walk(&self, f: &mut dyn FnMut(Top) -> ControlFlow<()>) -> Option<Warning>;
}

/// The warning for a file that ends early (or is damaged) at `pos`.
pub(crate) fn truncated(path: &Path, file_len: usize, pos: usize, what: &str) -> Warning {
    Warning::new(
        WarningKind::Truncated,
        Location::at(path, pos as u64),
        format!(
            "truncated or damaged: {what}; the {} bytes from here on were not read ({HINT_TRUNCATED})",
            file_len.saturating_sub(pos)
        ),
    )
}

/// The warning for a damaged record inside the chunk at `offset`.
pub(crate) fn inner_damage(path: &Path, offset: usize, what: &str) -> Warning {
    Warning::new(
        WarningKind::ChunkPartlyLost,
        Location::at(path, offset as u64),
        format!("damaged record inside the chunk ({what}); the rest of the chunk is lost"),
    )
}

/// Display name of a chunk compression.
pub(crate) fn compression_name(c: &str) -> String {
    if c.is_empty() {
        "none".into()
    } else {
        c.to_string()
    }
}

/// Decompresses the chunk at `offset` into `buf` (checking its CRC when stored). On return
/// `buf` holds the bytes that may be walked for records: all of them, the part before the
/// damage, or nothing (chunk lost). Returns the chunk's compression name (if the header was
/// read) and the damage, if any.
pub(crate) fn decompress_chunk<F: ChunkFormat + ?Sized>(
    fmt: &F,
    offset: usize,
    buf: &mut Vec<u8>,
) -> (Option<String>, Option<Warning>) {
    buf.clear();
    let loc = Location::at(fmt.path(), offset as u64);
    let raw = match fmt.chunk_at(offset) {
        Ok(r) => r,
        Err(fault) => return (None, Some(fault_warning(fmt, offset, &loc, fault))),
    };
    let name = compression_name(&raw.compression);
    let Some(codec) = raw.codec else {
        return (
            Some(name),
            Some(chunk_lost(
                &loc,
                format!("unsupported compression `{}`", raw.compression),
            )),
        );
    };
    let res = decompress(codec, raw.data, raw.declared, buf);
    super::release(fmt.bytes(), offset, raw.record_len);
    (Some(name), damage(res, &raw, &loc, buf))
}

/// The warning for a chunk lost whole.
fn chunk_lost(loc: &Location, what: String) -> Warning {
    Warning::new(
        WarningKind::ChunkLost,
        loc.clone(),
        format!("chunk skipped, its messages are lost: {what}"),
    )
}

/// The warning for a chunk whose messages after the damage are lost.
fn chunk_partly_lost(loc: &Location, what: String) -> Warning {
    Warning::new(
        WarningKind::ChunkPartlyLost,
        loc.clone(),
        format!("chunk damaged ({what}); the messages after the damage in this chunk are lost"),
    )
}

/// The warning for an index entry at `offset` that leads to no usable chunk record.
fn fault_warning<F: ChunkFormat + ?Sized>(
    fmt: &F,
    offset: usize,
    loc: &Location,
    fault: ChunkFault,
) -> Warning {
    match fault {
        ChunkFault::NotAChunk => chunk_lost(
            loc,
            "the chunk index points at a record that is not a chunk".into(),
        ),
        ChunkFault::Damaged(what) => truncated(fmt.path(), fmt.bytes().len(), offset, &what),
        ChunkFault::BadHeader(what) => chunk_lost(loc, format!("bad chunk header: {what}")),
    }
}

/// The damage of a decompressed chunk (`res` the decompression's outcome), if any; `buf` is
/// cleared when nothing of it can be kept.
fn damage(
    res: Result<(), String>,
    raw: &RawChunk<'_>,
    loc: &Location,
    buf: &mut Vec<u8>,
) -> Option<Warning> {
    match res {
        Err(what) => {
            // Without a CRC the bytes before the damage are as good as the format's record
            // framing makes them; with one, nothing of the chunk can be verified.
            if raw.crc.is_some() {
                buf.clear();
                return Some(chunk_lost(loc, what));
            }
            let what = if raw.cut_short {
                format!("the record is cut short by the end of the file: {what}")
            } else {
                what
            };
            Some(chunk_partly_lost(loc, what))
        }
        Ok(()) => {
            if let Some(stored) = raw.crc {
                let crc = crc32fast::hash(buf);
                if crc != stored {
                    buf.clear();
                    return Some(chunk_lost(
                        loc,
                        format!("CRC mismatch (stored {stored:08x}, computed {crc:08x})"),
                    ));
                }
            }
            if raw.cut_short {
                return Some(chunk_partly_lost(
                    loc,
                    "the record is cut short by the end of the file".into(),
                ));
            }
            None
        }
    }
}

/// A chunk made ready for the merger.
struct Loaded {
    buf: Vec<u8>,
    entries: Vec<Entry>,
    warnings: Vec<Warning>,
}

/// Decompresses a chunk and collects its wanted messages; damage becomes warnings.
fn load<F: ChunkFormat + ?Sized>(
    fmt: &F,
    offset: usize,
    map: &LocalMap,
    wanted: &[bool],
    mut buf: Vec<u8>,
) -> Loaded {
    let (_, damage) = decompress_chunk(fmt, offset, &mut buf);
    let mut warnings: Vec<Warning> = damage.into_iter().collect();
    let mut entries = Vec::new();
    let mut unknown = 0u64;
    let inner = fmt.chunk_messages(&buf, &mut |m| match map.get(m.local) {
        Some(g) if wanted.get(g as usize).copied().unwrap_or(false) => entries.push(Entry {
            log_time: m.log_time,
            conn: g,
            start: m.start,
            len: m.len,
        }),
        Some(_) => {}
        None => unknown += 1,
    });
    if let (Err(what), true) = (inner, warnings.is_empty()) {
        warnings.push(inner_damage(fmt.path(), offset, &what));
    }
    if unknown > 0 {
        warnings.push(Warning::new(
            WarningKind::UnknownConnection,
            Location::at(fmt.path(), offset as u64),
            format!(
                "{unknown} messages in this chunk are on connections the file does not define; skipped"
            ),
        ));
    }
    Loaded {
        buf,
        entries,
        warnings,
    }
}

/// Streams the wanted messages of one file in log-time order: by the index when there is one,
/// else by a linear walk.
pub(crate) fn read<F: ChunkFormat>(
    fmt: &F,
    index: Option<&[ChunkRef]>,
    map: &LocalMap,
    sink: &mut Sink<'_, '_>,
) -> ControlFlow<()> {
    let mut merger = Merger::default();
    let flow = match index {
        Some(index) => {
            let plan = select(index, map, sink);
            if sink.threads > 1 && plan.len() > 1 {
                read_parallel(fmt, &plan, map, sink, &mut merger)
            } else {
                read_sequential(fmt, &plan, map, sink, &mut merger)
            }
        }
        None => read_linear(fmt, map, sink, &mut merger),
    };
    if flow.is_break() {
        return flow;
    }
    merger.finish(&mut |e| sink.emit(e))
}

/// The chunks of the index that meet the window and hold a wanted connection, in index
/// order (start time, then offset).
fn select<'a>(index: &'a [ChunkRef], map: &LocalMap, sink: &Sink<'_, '_>) -> Vec<&'a ChunkRef> {
    index
        .iter()
        .filter(|c| sink.window.overlaps(c.start_time, c.end_time))
        .filter(|c| {
            c.locals.is_empty()
                || c.locals
                    .iter()
                    .any(|&l| map.get(l).is_some_and(|g| sink.wants(g)))
        })
        .collect()
}

/// Hands one loaded chunk of the plan to the merger, after emitting what no later chunk can
/// precede.
fn consume(
    fmt_path: &Path,
    c: &ChunkRef,
    loaded: Loaded,
    map: &LocalMap,
    sink: &mut Sink<'_, '_>,
    merger: &mut Merger<'_>,
) -> ControlFlow<()> {
    merger.drain(c.start_time, &mut |e| sink.emit(e))?;
    let before = sink.report.warnings.len();
    let topic = loaded
        .entries
        .first()
        .map(|e| sink.topic(e.conn).to_string());
    for mut w in loaded.warnings {
        if w.loc.topic.is_none() {
            w.loc.topic.clone_from(&topic);
        }
        sink.warn(w);
    }
    merger.push(Window::new(Cow::Owned(loaded.buf), loaded.entries));
    sink.note_lost(
        before,
        fmt_path,
        (c.start_time, c.end_time),
        c.locals.iter().copied(),
        map,
    );
    ControlFlow::Continue(())
}

fn read_sequential<F: ChunkFormat>(
    fmt: &F,
    plan: &[&ChunkRef],
    map: &LocalMap,
    sink: &mut Sink<'_, '_>,
    merger: &mut Merger<'_>,
) -> ControlFlow<()> {
    for c in plan {
        let buf = merger.take_buffer();
        let loaded = load(fmt, c.offset as usize, map, &sink.wanted, buf);
        consume(fmt.path(), c, loaded, map, sink, merger)?;
    }
    ControlFlow::Continue(())
}

/// Shared state of the decompression workers and the consuming thread.
struct Pipeline {
    /// Next plan position a worker takes.
    next: usize,
    /// Plan positions below this were consumed.
    consumed: usize,
    /// Loaded chunks waiting for the consumer, by plan position (or a worker's panic).
    ready: std::collections::BTreeMap<usize, std::thread::Result<Loaded>>,
    /// Buffers of consumed chunks, reused by the workers.
    spare: Vec<Vec<u8>>,
    /// The consumer stopped early.
    stop: bool,
}

/// Decompresses the plan on `sink.threads` worker threads, at most
/// `IN_FLIGHT_PER_THREAD × threads` chunks ahead of the consumer, and consumes the chunks in
/// plan order on this thread (so the delivered sequence equals the sequential read's).
fn read_parallel<F: ChunkFormat>(
    fmt: &F,
    plan: &[&ChunkRef],
    map: &LocalMap,
    sink: &mut Sink<'_, '_>,
    merger: &mut Merger<'_>,
) -> ControlFlow<()> {
    let threads = sink.threads.min(plan.len());
    let shared = Shared {
        state: Mutex::new(Pipeline {
            next: 0,
            consumed: 0,
            ready: Default::default(),
            spare: Vec::new(),
            stop: false,
        }),
        cv: Condvar::new(),
        len: plan.len(),
        ahead: IN_FLIGHT_PER_THREAD * threads,
    };
    let wanted = sink.wanted.clone();
    std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| load_claimed(&shared, fmt, plan, map, &wanted));
        }
        let mut flow = ControlFlow::Continue(());
        for (i, c) in plan.iter().enumerate() {
            let loaded = shared.wait_for(i);
            flow = consume(fmt.path(), c, loaded, map, sink, merger);
            shared.consumed(i, merger, threads, flow.is_break());
            if flow.is_break() {
                break;
            }
        }
        flow
    })
}

/// A worker's loop: loads the chunks it claims until the plan is done or the consumer stops.
fn load_claimed<F: ChunkFormat>(
    shared: &Shared,
    fmt: &F,
    plan: &[&ChunkRef],
    map: &LocalMap,
    wanted: &[bool],
) {
    while let Some((i, buf)) = shared.claim() {
        let loaded = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            load(fmt, plan[i].offset as usize, map, wanted, buf)
        }));
        shared.deliver(i, loaded);
    }
}

/// The [`Pipeline`] with its lock and condition variable, shared by workers and consumer.
struct Shared {
    state: Mutex<Pipeline>,
    cv: Condvar,
    /// Length of the plan.
    len: usize,
    /// How many chunks the workers may load ahead of the consumer.
    ahead: usize,
}

impl Shared {
    /// The locked state (also after a panic poisoned the lock).
    fn lock(&self) -> MutexGuard<'_, Pipeline> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The next plan position to load and a buffer for it, once it is less than `ahead`
    /// beyond the consumer; None when the plan is done or the consumer stopped.
    fn claim(&self) -> Option<(usize, Vec<u8>)> {
        let mut s = self.lock();
        while !s.stop && s.next < self.len && s.next >= s.consumed + self.ahead {
            s = self.cv.wait(s).unwrap_or_else(|p| p.into_inner());
        }
        if s.stop || s.next >= self.len {
            return None;
        }
        s.next += 1;
        Some((s.next - 1, s.spare.pop().unwrap_or_default()))
    }

    /// Hands the loaded chunk at plan position `i` (or its worker's panic) to the consumer.
    fn deliver(&self, i: usize, loaded: std::thread::Result<Loaded>) {
        self.lock().ready.insert(i, loaded);
        self.cv.notify_all();
    }

    /// The loaded chunk at plan position `i`, once a worker has it (a worker's panic is
    /// passed on after telling the others to end).
    fn wait_for(&self, i: usize) -> Loaded {
        let mut s = self.lock();
        loop {
            match s.ready.remove(&i) {
                Some(Ok(l)) => break l,
                Some(Err(panic)) => {
                    // Let the other workers end, then pass the panic on.
                    s.stop = true;
                    drop(s);
                    self.cv.notify_all();
                    std::panic::resume_unwind(panic);
                }
                None => s = self.cv.wait(s).unwrap_or_else(|p| p.into_inner()),
            }
        }
    }

    /// Records plan position `i` as consumed (and whether the consumer stops) and passes the
    /// merger's spare buffers (up to `threads`) to the workers.
    fn consumed(&self, i: usize, merger: &mut Merger<'_>, threads: usize, stop: bool) {
        {
            let mut s = self.lock();
            s.consumed = i + 1;
            while let Some(b) = merger.pop_spare() {
                if s.spare.len() < threads {
                    s.spare.push(b);
                }
            }
            s.stop = stop;
        }
        self.cv.notify_all();
    }
}

/// Reads the whole data section in file order (no usable index). Damage was reported by the
/// scan at open time, which walked the same records.
fn read_linear<'m, F: ChunkFormat>(
    fmt: &'m F,
    map: &LocalMap,
    sink: &mut Sink<'_, '_>,
    merger: &mut Merger<'m>,
) -> ControlFlow<()> {
    let file: &[u8] = fmt.bytes();
    // Messages outside chunks, borrowed from the file, one window per run of them.
    let mut loose: Vec<Entry> = Vec::new();
    let mut stop = false;
    fmt.walk(&mut |top| {
        let flow = match top {
            Top::Chunk(offset) | Top::CutChunk(offset) => {
                merger.push(Window::new(Cow::Borrowed(file), std::mem::take(&mut loose)));
                let start = fmt.chunk_at(offset).ok().and_then(|r| r.start_time);
                let buf = merger.take_buffer();
                let loaded = load(fmt, offset, map, &sink.wanted, buf);
                let first = start.or_else(|| loaded.entries.iter().map(|e| e.log_time).min());
                let flow = match first {
                    Some(t) => merger.drain(t, &mut |e| sink.emit(e)),
                    None => ControlFlow::Continue(()),
                };
                merger.push(Window::new(Cow::Owned(loaded.buf), loaded.entries));
                flow
            }
            Top::Message(m) => match map.get(m.local).filter(|&g| sink.wants(g)) {
                Some(g) => {
                    let flow = if loose.is_empty() {
                        merger.drain(m.log_time, &mut |e| sink.emit(e))
                    } else {
                        ControlFlow::Continue(())
                    };
                    loose.push(Entry {
                        log_time: m.log_time,
                        conn: g,
                        start: m.start,
                        len: m.len,
                    });
                    flow
                }
                None => ControlFlow::Continue(()),
            },
        };
        stop |= flow.is_break();
        flow
    });
    merger.push(Window::new(Cow::Borrowed(file), loose));
    if stop {
        ControlFlow::Break(())
    } else {
        ControlFlow::Continue(())
    }
}
