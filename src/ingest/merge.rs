//! Log-time ordering over overlapping chunks. Each decompressed chunk becomes a [`Window`] of
//! message slices sorted by log time; messages are emitted from the open windows in time order
//! once no later chunk can hold an earlier message (chunks are visited by start time). Memory is
//! bounded by the chunks whose time ranges overlap; payloads are borrowed from the chunk buffers.

use std::borrow::Cow;
use std::ops::ControlFlow;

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
