//! Log-time ordering over overlapping chunks. Each decompressed chunk becomes a [`Window`] of
//! message slices sorted by log time; messages are emitted from the open windows in time order
//! once no later chunk can hold an earlier message (chunks are visited by start time). Memory is
//! bounded by the chunks whose time ranges overlap; payloads are borrowed from the chunk buffers.

use std::borrow::Cow;
use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::ops::ControlFlow;
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};

/// One message inside a window buffer.
#[derive(Clone, Copy, Debug)]
pub struct Entry {
    pub log_time: u64,
    /// Global connection id.
    pub conn: u32,
    pub start: usize,
    pub len: usize,
}

/// A decompressed chunk (or a run of unchunked messages borrowed from the file).
pub struct Window<'m> {
    pub buf: Cow<'m, [u8]>,
    pub entries: Vec<Entry>,
    pos: usize,
}

impl<'m> Window<'m> {
    /// A window over `buf`; `entries` need not be sorted.
    pub fn new(buf: Cow<'m, [u8]>, mut entries: Vec<Entry>) -> Self {
        if !entries.windows(2).all(|w| w[0].log_time <= w[1].log_time) {
            entries.sort_by_key(|e| e.log_time);
        }
        Window {
            buf,
            entries,
            pos: 0,
        }
    }

    fn head_time(&self) -> Option<u64> {
        self.entries.get(self.pos).map(|e| e.log_time)
    }
}

/// A message handed to the reader's callback by the merger.
pub struct Emitted<'a> {
    pub conn: u32,
    pub log_time: u64,
    pub data: &'a [u8],
}

/// The set of open windows.
#[derive(Default)]
pub struct Merger<'m> {
    windows: Vec<Window<'m>>,
    /// Spare buffers from finished windows, reused for the next chunk.
    spare: Vec<Vec<u8>>,
}

impl<'m> Merger<'m> {
    /// A buffer for decompressing the next chunk into.
    pub fn take_buffer(&mut self) -> Vec<u8> {
        self.spare.pop().unwrap_or_default()
    }

    /// A spare buffer, if the pool holds one.
    pub fn pop_spare(&mut self) -> Option<Vec<u8>> {
        self.spare.pop()
    }

    /// Returns an unused buffer to the pool.
    pub fn give_back(&mut self, buf: Vec<u8>) {
        if self.spare.len() < 4 {
            self.spare.push(buf);
        }
    }

    /// Adds a window whose messages are all at or after the windows added later start.
    pub fn push(&mut self, w: Window<'m>) {
        if w.entries.is_empty() {
            if let Cow::Owned(b) = w.buf {
                self.give_back(b);
            }
            return;
        }
        self.windows.push(w);
    }

    /// Emits, in log-time order, every pending message with `log_time <= until`.
    pub fn drain(
        &mut self,
        until: u64,
        f: &mut dyn FnMut(Emitted<'_>) -> ControlFlow<()>,
    ) -> ControlFlow<()> {
        loop {
            let best = self
                .windows
                .iter()
                .enumerate()
                .filter_map(|(i, w)| w.head_time().map(|t| (t, i)))
                .min();
            let Some((t, i)) = best else { break };
            if t > until {
                break;
            }
            // Emit the run of this window up to the next window's head (fast path for the
            // common case of one open window). `t` is the global minimum, so at least one
            // message is emitted per iteration.
            let limit = self
                .windows
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .filter_map(|(_, w)| w.head_time())
                .min()
                .unwrap_or(u64::MAX)
                .min(until);
            let w = &mut self.windows[i];
            while let Some(e) = w.entries.get(w.pos).copied() {
                if e.log_time > limit {
                    break;
                }
                w.pos += 1;
                f(Emitted {
                    conn: e.conn,
                    log_time: e.log_time,
                    data: &w.buf[e.start..e.start + e.len],
                })?;
            }
            if w.pos == w.entries.len() {
                let done = self.windows.swap_remove(i);
                if let Cow::Owned(b) = done.buf {
                    self.give_back(b);
                }
            }
        }
        ControlFlow::Continue(())
    }

    /// Emits everything still pending.
    pub fn finish(&mut self, f: &mut dyn FnMut(Emitted<'_>) -> ControlFlow<()>) -> ControlFlow<()> {
        self.drain(u64::MAX, f)
    }
}

/// Messages of one file copied out of its chunks, handed from the file's reading thread to the
/// merging one.
#[derive(Default)]
struct Batch {
    conn: Vec<u32>,
    time: Vec<u64>,
    /// End offset of each payload in `data`.
    end: Vec<usize>,
    data: Vec<u8>,
}

impl Batch {
    const MAX_BYTES: usize = 1 << 20;
    const MAX_MESSAGES: usize = 4096;

    fn push(&mut self, m: &super::MessageRef<'_>) {
        self.conn.push(m.connection.id);
        self.time.push(m.log_time_ns);
        self.data.extend_from_slice(m.data);
        self.end.push(self.data.len());
    }

    fn full(&self) -> bool {
        self.data.len() >= Self::MAX_BYTES || self.time.len() >= Self::MAX_MESSAGES
    }

    fn len(&self) -> usize {
        self.time.len()
    }

    fn payload(&self, i: usize) -> &[u8] {
        let start = if i == 0 { 0 } else { self.end[i - 1] };
        &self.data[start..self.end[i]]
    }
}

/// Reads every file of `rec` on its own thread and merges their streams into one log-time
/// order (k-way merge; ties by the order the files were given, each file's own order kept).
/// Memory is bounded by two batches of about 1 MiB in flight per file.
pub(super) fn read_files(
    rec: &super::Recording,
    wanted: &[bool],
    f: &mut dyn FnMut(super::MessageRef<'_>) -> ControlFlow<()>,
) -> Result<super::ReadReport, super::IngestError> {
    let conns = &rec.connections;
    // The files are read at the same time: share the decompression threads among them.
    let threads = (rec.threads() / rec.sources.len().max(1)).max(1);
    std::thread::scope(|scope| {
        let mut rxs = Vec::new();
        let mut handles = Vec::new();
        for s in &rec.sources {
            let (tx, rx) = sync_channel::<Batch>(1);
            let wanted = wanted.to_vec();
            let window = rec.window;
            handles.push(scope.spawn(move || read_batches(s, conns, wanted, window, threads, tx)));
            rxs.push((s.given, rx));
        }
        let (delivered, stopped) = merge_batches(&rxs, conns, f);
        // Dropping the receivers stops threads still sending after an early stop.
        drop(rxs);
        join_readers(handles, delivered, stopped)
    })
}

/// What a file's reading thread ends with: the reader's result and its report.
type FileRead = (
    Result<ControlFlow<()>, super::IngestError>,
    super::ReadReport,
);

/// Reads one file, sending its wanted messages to `tx` in batches; returns the reader's
/// result and report.
fn read_batches(
    s: &super::Source,
    conns: &[super::Connection],
    wanted: Vec<bool>,
    window: super::TimeWindow,
    threads: usize,
    tx: SyncSender<Batch>,
) -> FileRead {
    let mut batch = Batch::default();
    let mut closed = false;
    let (res, report) = {
        let mut cb = |m: super::MessageRef<'_>| {
            batch.push(&m);
            if batch.full() && tx.send(std::mem::take(&mut batch)).is_err() {
                closed = true;
                return ControlFlow::Break(());
            }
            ControlFlow::Continue(())
        };
        let mut sink = super::Sink {
            conns,
            wanted,
            f: &mut cb,
            report: super::ReadReport::default(),
            payload_zstd: false,
            scratch: Vec::new(),
            window,
            threads,
        };
        let res = s.reader.read(&s.map, &mut sink);
        (res, sink.report)
    };
    if !closed && batch.len() > 0 {
        let _ = tx.send(batch);
    }
    (res, report)
}

/// Hands the files' batches to `f` in one log-time order (ties by the files' given order);
/// returns how many messages were delivered and whether `f` stopped the reading.
fn merge_batches(
    rxs: &[(usize, Receiver<Batch>)],
    conns: &[super::Connection],
    f: &mut dyn FnMut(super::MessageRef<'_>) -> ControlFlow<()>,
) -> (u64, bool) {
    let mut heads: Vec<Option<(Batch, usize)>> = rxs
        .iter()
        .map(|(_, rx)| rx.recv().ok().map(|b| (b, 0)))
        .collect();
    let mut heap = BinaryHeap::new();
    for (i, h) in heads.iter().enumerate() {
        if let Some((b, _)) = h {
            heap.push(Reverse((b.time[0], rxs[i].0, i)));
        }
    }
    let mut delivered = 0u64;
    let mut stopped = false;
    while let Some(Reverse((_, given, i))) = heap.pop() {
        let Some((b, pos)) = heads[i].as_mut() else {
            continue;
        };
        delivered += 1;
        let flow = f(super::MessageRef {
            connection: &conns[b.conn[*pos] as usize],
            log_time_ns: b.time[*pos],
            data: b.payload(*pos),
        });
        if flow.is_break() {
            stopped = true;
            break;
        }
        *pos += 1;
        if *pos == b.len() {
            heads[i] = rxs[i].1.recv().ok().map(|b| (b, 0));
        }
        if let Some((b, pos)) = &heads[i] {
            heap.push(Reverse((b.time[*pos], given, i)));
        }
    }
    (delivered, stopped)
}

/// The recording's read report from the reading threads' ones (the first error unless the
/// reading was stopped).
fn join_readers(
    handles: Vec<std::thread::ScopedJoinHandle<'_, FileRead>>,
    delivered: u64,
    stopped: bool,
) -> Result<super::ReadReport, super::IngestError> {
    let mut report = super::ReadReport {
        messages_read: delivered,
        stopped,
        ..super::ReadReport::default()
    };
    let mut first_err = None;
    for h in handles {
        let (res, r) = match h.join() {
            Ok(v) => v,
            Err(p) => std::panic::resume_unwind(p),
        };
        report.data_loss |= r.data_loss;
        report.warnings.extend(r.warnings);
        report.lost.extend(r.lost);
        if let Err(e) = res {
            first_err.get_or_insert(e);
        }
    }
    match first_err {
        Some(e) if !stopped => Err(e),
        _ => Ok(report),
    }
}
