//! Container readers: MCAP, ROS1 bag v2.0 and rosbag2 (sqlite3 or MCAP storage) behind one
//! format-neutral view.
//!
//! [`open`] detects the format of one or more paths and reads the container's summary (or scans
//! it when there is none) into a [`Recording`]: its [`Connection`]s (topic, type, definition,
//! encodings, message count), time range and compression. [`Recording::read`] then streams the
//! messages in log-time order to a callback, borrowing each payload from the decompressed chunk
//! (no allocation per message), reading only the chunks that hold wanted topics where the index
//! allows. Damaged input never panics: it is either a fatal [`IngestError`] naming file, offset
//! and topic, or a [`Warning`] in the [`ReadReport`] after every intact message was delivered.
//!
//! Container code does not decode payloads; see `crate::msg` for that.

mod chunked;
mod decompress;
mod error;
mod group;
mod mcap_file;
mod merge;
mod ros1;
mod rosbag2;

use std::collections::{BTreeSet, HashMap};
use std::fmt;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

pub use chunked::IN_FLIGHT_PER_THREAD;
pub use error::{IngestError, Location, Warning, WarningKind};
pub use group::{group_by_time, open_grouped, GroupInfo, Grouped, Joined, SPLIT_GAP_NS};
use merge::Emitted;

/// MCAP file magic.
pub const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";
/// ROS1 bag v2.0 magic.
pub const ROS1_MAGIC: &[u8] = b"#ROSBAG V2.0\n";

/// Container format of a recording.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Format {
    /// A plain MCAP file.
    Mcap,
    /// A ROS1 bag v2.0.
    Ros1Bag,
    /// A rosbag2 bag with sqlite3 (`.db3`) storage.
    Rosbag2Sqlite3,
    /// A rosbag2 bag with MCAP storage.
    Rosbag2Mcap,
}

impl fmt::Display for Format {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Format::Mcap => "MCAP",
            Format::Ros1Bag => "ROS1 bag v2.0",
            Format::Rosbag2Sqlite3 => "rosbag2 (sqlite3)",
            Format::Rosbag2Mcap => "rosbag2 (mcap)",
        })
    }
}

/// A stream of messages of one topic and type (an MCAP channel, a ROS1 connection, a rosbag2
/// topic). Connections of several files (split bags) with the same topic, type and encoding
/// are merged into one.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct Connection {
    /// Index into [`Recording::connections`].
    pub id: u32,
    pub topic: String,
    /// Message type, e.g. `sensor_msgs/msg/Imu` or `sensor_msgs/Imu`.
    pub msgtype: String,
    /// Payload encoding: `cdr` (ROS 2), `ros1`, or whatever the file says.
    pub message_encoding: String,
    /// Encoding of [`Connection::definition`]: `ros2msg`, `ros1msg`, `ros2idl` or empty.
    pub schema_encoding: String,
    /// The message definition the file carries (may be empty: older rosbag2 `.db3` bags).
    pub definition: String,
    /// ROS1 md5sum or rosbag2 type hash, when the file has one.
    pub type_hash: String,
    /// Number of messages (from the summary/index when present, else counted).
    pub message_count: u64,
}

impl Connection {
    /// The parsed definitions of this stream's type and where they came from (embedded or
    /// built-in); see [`crate::msg::resolve_definitions`].
    pub fn definitions(
        &self,
    ) -> Result<(crate::msg::MsgDefs, crate::msg::DefinitionSource), crate::msg::MsgError> {
        crate::msg::resolve_definitions(
            &self.msgtype,
            &self.definition,
            &self.schema_encoding,
            &self.message_encoding,
        )
    }

    /// The decoding dialect of this stream.
    pub fn dialect(&self) -> Result<crate::msg::Dialect, crate::msg::MsgError> {
        crate::msg::dialect_of(&self.schema_encoding, &self.message_encoding)
    }
}

/// A message handed to the [`Recording::read`] callback. The payload borrows from the
/// decompressed chunk and is only valid during the call.
#[derive(Clone, Copy, Debug)]
pub struct MessageRef<'a> {
    pub connection: &'a Connection,
    pub log_time_ns: u64,
    /// Raw serialized payload (CDR with its 4-byte encapsulation header, or ROS1).
    pub data: &'a [u8],
}

/// Which topics to deliver.
#[derive(Clone, Debug, Default)]
pub enum TopicFilter {
    /// Every topic.
    #[default]
    All,
    /// Only these topics.
    Topics(BTreeSet<String>),
}

impl TopicFilter {
    /// A filter for the given topic names.
    pub fn topics<I: IntoIterator<Item = S>, S: Into<String>>(t: I) -> Self {
        TopicFilter::Topics(t.into_iter().map(Into::into).collect())
    }

    fn wants(&self, topic: &str) -> bool {
        match self {
            TopicFilter::All => true,
            TopicFilter::Topics(t) => t.contains(topic),
        }
    }
}

/// A log-time window: only messages with `start_ns <= t <= end_ns` are delivered, and chunks
/// whose time range (from the index) lies outside are not read at all.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct TimeWindow {
    pub start_ns: Option<u64>,
    pub end_ns: Option<u64>,
}

impl TimeWindow {
    /// Whether a message time lies in the window.
    pub fn contains(&self, t: u64) -> bool {
        self.start_ns.is_none_or(|s| t >= s) && self.end_ns.is_none_or(|e| t <= e)
    }

    /// Whether a time range [a, b] meets the window.
    pub fn overlaps(&self, a: u64, b: u64) -> bool {
        self.start_ns.is_none_or(|s| b >= s) && self.end_ns.is_none_or(|e| a <= e)
    }

    /// Whether the window restricts anything.
    pub fn is_all(&self) -> bool {
        self.start_ns.is_none() && self.end_ns.is_none()
    }
}

/// A time given on the command line: seconds from the recording's first message, or an
/// absolute log time in ns since the Unix epoch (an integer of 13 digits or more).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TimePoint {
    FromStart(f64),
    Absolute(u64),
}

/// A `--start`/`--end` value that is no time, or a window that ends before it starts.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum TimeError {
    #[error("`{text}`: {err}")]
    Absolute {
        text: String,
        err: std::num::ParseIntError,
    },
    #[error("`{0}` is neither seconds from the recording start (e.g. 90.5) nor an absolute time in ns (e.g. 1765584000000000000)")]
    NotATime(String),
    #[error("the time window ends ({end_ns} ns) before it starts ({start_ns} ns)")]
    Empty { start_ns: u64, end_ns: u64 },
}

impl std::str::FromStr for TimePoint {
    type Err = TimeError;

    fn from_str(s: &str) -> Result<Self, TimeError> {
        let s = s.trim();
        if s.len() >= 13 && s.bytes().all(|b| b.is_ascii_digit()) {
            return s
                .parse()
                .map(TimePoint::Absolute)
                .map_err(|err| TimeError::Absolute {
                    text: s.to_string(),
                    err,
                });
        }
        match s.parse::<f64>() {
            Ok(v) if v.is_finite() && v >= 0.0 => Ok(TimePoint::FromStart(v)),
            _ => Err(TimeError::NotATime(s.to_string())),
        }
    }
}

impl TimePoint {
    /// The log time it means for a recording starting at `start_ns`.
    pub fn resolve(self, start_ns: Option<u64>) -> u64 {
        match self {
            TimePoint::Absolute(t) => t,
            TimePoint::FromStart(s) => start_ns
                .unwrap_or(0)
                .saturating_add((s * 1e9).round() as u64),
        }
    }
}

/// `--start`/`--end` as given, resolved per recording by [`WindowSpec::resolve`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WindowSpec {
    pub start: Option<TimePoint>,
    pub end: Option<TimePoint>,
}

impl WindowSpec {
    /// An error when the window is empty whatever the recording: `end` before `start`, both
    /// from the start or both absolute (checked before any recording is read).
    pub fn check(&self) -> Result<(), TimeError> {
        match (self.start, self.end) {
            (Some(TimePoint::FromStart(a)), Some(TimePoint::FromStart(b))) if b < a => {
                self.resolve(Some(0)).map(|_| ())
            }
            (Some(TimePoint::Absolute(a)), Some(TimePoint::Absolute(b))) if b < a => {
                self.resolve(None).map(|_| ())
            }
            _ => Ok(()),
        }
    }

    /// The window for a recording starting at `start_ns`; an error if it is empty.
    pub fn resolve(&self, start_ns: Option<u64>) -> Result<TimeWindow, TimeError> {
        let w = TimeWindow {
            start_ns: self.start.map(|t| t.resolve(start_ns)),
            end_ns: self.end.map(|t| t.resolve(start_ns)),
        };
        if let (Some(a), Some(b)) = (w.start_ns, w.end_ns) {
            if b < a {
                return Err(TimeError::Empty {
                    start_ns: a,
                    end_ns: b,
                });
            }
        }
        Ok(w)
    }
}

/// What [`Recording::read`] did.
#[derive(Clone, Debug, Default)]
pub struct ReadReport {
    /// Messages delivered to the callback.
    pub messages_read: u64,
    /// Problems met on the way (also those found when opening).
    pub warnings: Vec<Warning>,
    /// Whether any message was lost (truncation, corrupt chunk, …): exit code 3.
    pub data_loss: bool,
    /// Whether the callback stopped the read early.
    pub stopped: bool,
    /// Time ranges and topics of indexed chunks that could not be read.
    pub lost: Vec<LostRange>,
}

/// Messages lost with one damaged chunk: its file, time range (from the index) and topics.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct LostRange {
    pub file: PathBuf,
    pub start_ns: u64,
    pub end_ns: u64,
    pub topics: Vec<String>,
}

impl ReadReport {
    fn warn(&mut self, w: Warning) {
        self.data_loss |= w.data_loss;
        self.warnings.push(w);
    }
}

/// Maps a reader's local connection ids (MCAP channel id, ROS1 conn, sqlite topic id) to
/// global [`Connection::id`]s.
#[derive(Clone, Debug, Default)]
pub(crate) struct LocalMap {
    map: HashMap<u64, u32>,
    dense: Vec<u32>,
}

impl LocalMap {
    const NONE: u32 = u32::MAX;

    fn insert(&mut self, local: u64, global: u32) {
        if local < 1 << 16 {
            let i = local as usize;
            if self.dense.len() <= i {
                self.dense.resize(i + 1, Self::NONE);
            }
            self.dense[i] = global;
        } else {
            self.map.insert(local, global);
        }
    }

    /// The global id of a local one.
    pub(crate) fn get(&self, local: u64) -> Option<u32> {
        if local < 1 << 16 {
            self.dense
                .get(local as usize)
                .copied()
                .filter(|&g| g != Self::NONE)
        } else {
            self.map.get(&local).copied()
        }
    }
}

/// What a reader learnt about one file when opening it.
#[derive(Debug, Default)]
pub(crate) struct SourceInfo {
    /// Local id and connection (its `id` is ignored, `message_count` is the file's count).
    pub conns: Vec<(u64, Connection)>,
    pub start_ns: Option<u64>,
    pub end_ns: Option<u64>,
    pub compression: BTreeSet<String>,
    pub warnings: Vec<Warning>,
}

impl SourceInfo {
    /// Extends the time range by one message time.
    pub fn see_time(&mut self, t: u64) {
        self.start_ns = Some(self.start_ns.map_or(t, |s| s.min(t)));
        self.end_ns = Some(self.end_ns.map_or(t, |e| e.max(t)));
    }
}

/// Shared state while reading: delivers merged messages to the user's callback.
pub(crate) struct Sink<'c, 'f> {
    conns: &'c [Connection],
    /// Per global connection: wanted by the filter.
    pub wanted: Vec<bool>,
    f: &'f mut dyn FnMut(MessageRef<'_>) -> ControlFlow<()>,
    pub report: ReadReport,
    /// Payloads are zstd frames (rosbag2 per-message compression of MCAP storage).
    pub payload_zstd: bool,
    scratch: Vec<u8>,
    /// Only messages in this window are delivered.
    pub window: TimeWindow,
    /// Threads decompressing chunks (1: on the reading thread).
    pub threads: usize,
}

impl Sink<'_, '_> {
    /// Delivers one message.
    pub fn emit(&mut self, e: Emitted<'_>) -> ControlFlow<()> {
        if !self.window.contains(e.log_time) {
            return ControlFlow::Continue(());
        }
        let connection = &self.conns[e.conn as usize];
        let data = if self.payload_zstd {
            if let Err(what) = rosbag2::unzstd(e.data, &mut self.scratch) {
                self.report.warn(Warning::new(
                    WarningKind::MessageLost,
                    Location::default().with_topic(connection.topic.clone()),
                    format!("message at {} ns: {what}; skipped", e.log_time),
                ));
                return ControlFlow::Continue(());
            }
            &self.scratch[..]
        } else {
            e.data
        };
        self.report.messages_read += 1;
        (self.f)(MessageRef {
            connection,
            log_time_ns: e.log_time,
            data,
        })
    }

    /// Whether a global connection is wanted.
    pub fn wants(&self, global: u32) -> bool {
        self.wanted.get(global as usize).copied().unwrap_or(false)
    }

    /// Topic of a global connection (for messages).
    pub fn topic(&self, global: u32) -> &str {
        &self.conns[global as usize].topic
    }

    /// Records a warning.
    pub fn warn(&mut self, w: Warning) {
        self.report.warn(w);
    }

    /// Records the loss of an indexed chunk when reading it added a data-loss warning since
    /// `warnings_before`; `locals` are its connections' local ids.
    pub fn note_lost(
        &mut self,
        warnings_before: usize,
        file: &Path,
        (start_ns, end_ns): (u64, u64),
        locals: impl Iterator<Item = u64>,
        map: &LocalMap,
    ) {
        if !self.report.warnings[warnings_before.min(self.report.warnings.len())..]
            .iter()
            .any(|w| w.data_loss)
        {
            return;
        }
        let mut topics: Vec<String> = locals
            .filter_map(|l| map.get(l))
            .map(|g| self.topic(g).to_string())
            .collect();
        topics.sort();
        topics.dedup();
        self.report.lost.push(LostRange {
            file: file.to_path_buf(),
            start_ns,
            end_ns,
            topics,
        });
    }
}

/// One file of a recording with its reader.
enum Reader {
    Mcap(mcap_file::McapFile),
    Ros1(ros1::BagFile),
    Sqlite(rosbag2::SqliteFile),
}

impl Reader {
    fn read(
        &self,
        map: &LocalMap,
        sink: &mut Sink<'_, '_>,
    ) -> Result<ControlFlow<()>, IngestError> {
        match self {
            Reader::Mcap(r) => r.read(map, sink),
            Reader::Ros1(r) => r.read(map, sink),
            Reader::Sqlite(r) => r.read(map, sink),
        }
    }
}

struct Source {
    reader: Reader,
    map: LocalMap,
    start_ns: Option<u64>,
    end_ns: Option<u64>,
    /// The file's own connections (local id, connection with this file's message count), kept
    /// so that recordings can be joined later ([`join`]).
    conns: Vec<(u64, Connection)>,
    /// Position of the file in the order the files were given (ties of the log-time merge).
    given: usize,
}

/// An opened recording: one file, a rosbag2 directory, or several files read as one.
pub struct Recording {
    pub format: Format,
    /// The paths given to [`open`].
    pub paths: Vec<PathBuf>,
    /// Storage files actually read, in time order.
    pub files: Vec<PathBuf>,
    /// Chunk/file/message compressions met (`zstd`, `lz4`, `bz2`, `none`, …).
    pub compression: BTreeSet<String>,
    pub start_ns: Option<u64>,
    pub end_ns: Option<u64>,
    connections: Vec<Connection>,
    sources: Vec<Source>,
    open_warnings: Vec<Warning>,
    window: TimeWindow,
    threads: Option<usize>,
}

/// Process-wide number of chunk-decompression threads (0: all cores); see
/// [`set_default_threads`].
static DEFAULT_THREADS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// Sets how many threads every later read decompresses chunks on, unless the recording
/// says otherwise ([`Recording::set_threads`]); 0 means all cores (the default). The
/// delivered messages and their order do not depend on it.
pub fn set_default_threads(n: usize) {
    DEFAULT_THREADS.store(n, std::sync::atomic::Ordering::Relaxed);
}

/// The number of decompression threads a read uses by default.
pub fn default_threads() -> usize {
    match DEFAULT_THREADS.load(std::sync::atomic::Ordering::Relaxed) {
        0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
        n => n,
    }
}

impl fmt::Debug for Recording {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Recording")
            .field("format", &self.format)
            .field("files", &self.files)
            .field("connections", &self.connections)
            .finish_non_exhaustive()
    }
}

impl Recording {
    /// Restricts every later [`Recording::read`] to a log-time window (chunks outside it are
    /// skipped by the index).
    pub fn set_window(&mut self, w: TimeWindow) {
        self.window = w;
    }

    /// The window reads are restricted to.
    pub fn window(&self) -> TimeWindow {
        self.window
    }

    /// Decompresses chunks on `n` threads in later reads (at least 1; 1 reads on the calling
    /// thread only). Without it, [`default_threads`].
    pub fn set_threads(&mut self, n: usize) {
        self.threads = Some(n.max(1));
    }

    /// The number of threads reads decompress chunks on.
    pub fn threads(&self) -> usize {
        self.threads.unwrap_or_else(default_threads).max(1)
    }

    /// All connections, indexed by [`Connection::id`].
    pub fn connections(&self) -> &[Connection] {
        &self.connections
    }

    /// Connections of a topic.
    pub fn connections_of<'a>(&'a self, topic: &'a str) -> impl Iterator<Item = &'a Connection> {
        self.connections.iter().filter(move |c| c.topic == topic)
    }

    /// Total number of messages (summary or counted).
    pub fn message_count(&self) -> u64 {
        self.connections.iter().map(|c| c.message_count).sum()
    }

    /// Problems found while opening (e.g. a truncated file found by the scan).
    pub fn open_warnings(&self) -> &[Warning] {
        &self.open_warnings
    }

    /// Duration from first to last message, in nanoseconds.
    pub fn duration_ns(&self) -> u64 {
        match (self.start_ns, self.end_ns) {
            (Some(s), Some(e)) => e.saturating_sub(s),
            _ => 0,
        }
    }

    /// Streams the messages of the wanted topics in log-time order to `f`, which may return
    /// `ControlFlow::Break(())` to stop. Returns what was read, with warnings about lost data.
    pub fn read(
        &self,
        filter: &TopicFilter,
        mut f: impl FnMut(MessageRef<'_>) -> ControlFlow<()>,
    ) -> Result<ReadReport, IngestError> {
        let wanted = self
            .connections
            .iter()
            .map(|c| filter.wants(&c.topic))
            .collect();
        let mut sink = Sink {
            conns: &self.connections,
            wanted,
            f: &mut f,
            report: ReadReport::default(),
            payload_zstd: false,
            scratch: Vec::new(),
            window: self.window,
            threads: self.threads(),
        };
        for w in &self.open_warnings {
            sink.warn(w.clone());
        }
        if self.overlapping() {
            let wanted = std::mem::take(&mut sink.wanted);
            let mut report = sink.report;
            let merged = merge::read_files(self, &wanted, &mut f)?;
            report.messages_read += merged.messages_read;
            report.data_loss |= merged.data_loss;
            report.warnings.extend(merged.warnings);
            report.lost.extend(merged.lost);
            report.stopped = merged.stopped;
            return Ok(report);
        }
        for s in &self.sources {
            if s.reader.read(&s.map, &mut sink)?.is_break() {
                sink.report.stopped = true;
                break;
            }
        }
        Ok(sink.report)
    }

    /// Whether the time ranges of any two files touch or overlap: then their messages are
    /// merged into one log-time order (ties by the order the files were given) instead of
    /// read one file after the other.
    pub fn overlapping(&self) -> bool {
        let mut end: Option<u64> = None;
        for s in &self.sources {
            if let (Some(e), Some(st)) = (end, s.start_ns) {
                if st <= e {
                    return true;
                }
            }
            end = max_opt(end, s.end_ns);
        }
        false
    }

    /// Indices into [`Recording::files`] of the files holding messages of `topic`.
    pub fn files_with_topic(&self, topic: &str) -> Vec<usize> {
        self.sources
            .iter()
            .enumerate()
            .filter(|(_, s)| {
                s.conns
                    .iter()
                    .any(|(_, c)| c.topic == topic && c.message_count > 0)
            })
            .map(|(i, _)| i)
            .collect()
    }

    /// Time range (log time) of each file, aligned with [`Recording::files`].
    pub fn file_ranges(&self) -> Vec<(Option<u64>, Option<u64>)> {
        self.sources
            .iter()
            .map(|s| (s.start_ns, s.end_ns))
            .collect()
    }
}

/// Opens one recording from one or more paths: MCAP files, ROS1 bags, rosbag2 directories or
/// their storage files. Several paths are read as one recording: files that follow each other
/// (split bags) one after the other, files whose time ranges overlap (e.g. recorded on two
/// machines) merged into one log-time order, ties broken by the order given.
pub fn open(paths: &[PathBuf]) -> Result<Recording, IngestError> {
    if paths.is_empty() {
        return Err(IngestError::UnknownFormat {
            loc: Location::default(),
            what: "no recording given".into(),
        });
    }
    let mut files: Vec<(Format, PathBuf, Option<rosbag2::Metadata>)> = Vec::new();
    for p in paths {
        files.extend(expand(p)?);
    }
    // Files of different formats may form one recording (e.g. the robot's ROS1 bag and the
    // motion-capture host's MCAP); `format` is that of the first.
    let format = files[0].0;
    let mut builder = Builder::default();
    for (fmt_, path, meta) in files {
        let (reader, info) = match fmt_ {
            Format::Mcap | Format::Rosbag2Mcap => {
                let (r, i) = mcap_file::McapFile::open(&path, meta.as_ref())?;
                (Reader::Mcap(r), i)
            }
            Format::Ros1Bag => {
                let (r, i) = ros1::BagFile::open(&path)?;
                (Reader::Ros1(r), i)
            }
            Format::Rosbag2Sqlite3 => {
                let (r, i) = rosbag2::SqliteFile::open(&path, meta.as_ref())?;
                (Reader::Sqlite(r), i)
            }
        };
        builder.add(path, reader, info);
    }
    Ok(builder.finish(format, paths.to_vec()))
}

/// Accumulates files into a [`Recording`], merging their connections.
#[derive(Default)]
struct Builder {
    connections: Vec<Connection>,
    by_key: HashMap<(String, String, String), u32>,
    sources: Vec<(PathBuf, Source)>,
    compression: BTreeSet<String>,
    start_ns: Option<u64>,
    end_ns: Option<u64>,
    warnings: Vec<Warning>,
}

impl Builder {
    fn add(&mut self, path: PathBuf, reader: Reader, info: SourceInfo) {
        self.compression.extend(info.compression);
        self.warnings.extend(info.warnings);
        self.add_source(path, reader, info.conns, info.start_ns, info.end_ns);
    }

    fn add_source(
        &mut self,
        path: PathBuf,
        reader: Reader,
        conns: Vec<(u64, Connection)>,
        start_ns: Option<u64>,
        end_ns: Option<u64>,
    ) {
        let mut map = LocalMap::default();
        for (local, c) in conns.iter().cloned() {
            let key = (
                c.topic.clone(),
                c.msgtype.clone(),
                c.message_encoding.clone(),
            );
            let global = match self.by_key.get(&key) {
                Some(&g) => {
                    let existing = &mut self.connections[g as usize];
                    existing.message_count += c.message_count;
                    if existing.definition.is_empty() && !c.definition.is_empty() {
                        existing.definition = c.definition;
                        existing.schema_encoding = c.schema_encoding;
                    }
                    g
                }
                None => {
                    let g = self.connections.len() as u32;
                    self.connections.push(Connection { id: g, ..c });
                    self.by_key.insert(key, g);
                    g
                }
            };
            map.insert(local, global);
        }
        self.start_ns = min_opt(self.start_ns, start_ns);
        self.end_ns = max_opt(self.end_ns, end_ns);
        let given = self.sources.len();
        self.sources.push((
            path,
            Source {
                reader,
                map,
                start_ns,
                end_ns,
                conns,
                given,
            },
        ));
    }

    fn finish(mut self, format: Format, paths: Vec<PathBuf>) -> Recording {
        self.sources
            .sort_by_key(|(_, s)| s.start_ns.unwrap_or(u64::MAX));
        let warnings = self.warnings;
        Recording {
            format,
            paths,
            files: self.sources.iter().map(|(p, _)| p.clone()).collect(),
            compression: self.compression,
            start_ns: self.start_ns,
            end_ns: self.end_ns,
            connections: self.connections,
            sources: self.sources.into_iter().map(|(_, s)| s).collect(),
            open_warnings: warnings,
            window: TimeWindow::default(),
            threads: None,
        }
    }
}

/// Joins recordings opened separately into one (their files in the order given), as if
/// their paths had been given to [`open`] together.
pub fn join(recs: Vec<Recording>) -> Recording {
    let format = recs.first().map_or(Format::Mcap, |r| r.format);
    let mut paths = Vec::new();
    let mut parts = Vec::new();
    let mut builder = Builder::default();
    for r in recs {
        paths.extend(r.paths);
        builder.compression.extend(r.compression);
        builder.warnings.extend(r.open_warnings);
        let mut sources: Vec<(PathBuf, Source)> = r.files.into_iter().zip(r.sources).collect();
        sources.sort_by_key(|(_, s)| s.given);
        parts.extend(sources);
    }
    for (path, s) in parts {
        builder.add_source(path, s.reader, s.conns, s.start_ns, s.end_ns);
    }
    builder.finish(format, paths)
}

fn min_opt(a: Option<u64>, b: Option<u64>) -> Option<u64> {
    match (a, b) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    }
}

fn max_opt(a: Option<u64>, b: Option<u64>) -> Option<u64> {
    match (a, b) {
        (Some(a), Some(b)) => Some(a.max(b)),
        (a, b) => a.or(b),
    }
}

/// Detects the format of a path; a rosbag2 directory expands to its storage files.
fn expand(p: &Path) -> Result<Vec<(Format, PathBuf, Option<rosbag2::Metadata>)>, IngestError> {
    if p.is_dir() {
        return rosbag2::expand_dir(p);
    }
    let magic = read_magic(p)?;
    if magic.starts_with(MCAP_MAGIC) {
        let fmt_ = if rosbag2::has_sibling_metadata(p) {
            Format::Rosbag2Mcap
        } else {
            Format::Mcap
        };
        return Ok(vec![(fmt_, p.to_path_buf(), rosbag2::sibling_metadata(p))]);
    }
    if magic.starts_with(ROS1_MAGIC) {
        return Ok(vec![(Format::Ros1Bag, p.to_path_buf(), None)]);
    }
    if magic.starts_with(b"SQLite format 3\0") {
        return Ok(vec![(
            Format::Rosbag2Sqlite3,
            p.to_path_buf(),
            rosbag2::sibling_metadata(p),
        )]);
    }
    if p.file_name().is_some_and(|n| n == "metadata.yaml") {
        if let Some(dir) = p.parent() {
            return rosbag2::expand_dir(dir);
        }
    }
    if magic.starts_with(&[0x28, 0xb5, 0x2f, 0xfd]) {
        return rosbag2::expand_compressed_file(p);
    }
    let what = if magic.is_empty() {
        "the file is empty (0 bytes)".to_string()
    } else {
        format!("unrecognised first bytes {}", show_bytes(&magic))
    };
    Err(IngestError::UnknownFormat {
        loc: Location::file(p),
        what,
    })
}

/// First 16 bytes of a file.
fn read_magic(p: &Path) -> Result<Vec<u8>, IngestError> {
    use std::io::Read;
    let mut f =
        std::fs::File::open(p).map_err(|e| IngestError::io(Location::file(p), "cannot open", e))?;
    let mut buf = Vec::with_capacity(16);
    f.by_ref()
        .take(16)
        .read_to_end(&mut buf)
        .map_err(|e| IngestError::io(Location::file(p), "cannot read", e))?;
    Ok(buf)
}

/// Bytes as an escaped string for error messages.
fn show_bytes(b: &[u8]) -> String {
    format!("\"{}\"", b.escape_ascii())
}

/// Memory-maps a file read-only.
pub(crate) fn map_file(path: &Path) -> Result<memmap2::Mmap, IngestError> {
    let f = std::fs::File::open(path)
        .map_err(|e| IngestError::io(Location::file(path), "cannot open", e))?;
    // SAFETY: the map is read-only. A recording that another process modifies while we read
    // it can give wrong bytes (caught as corrupt input), not unsoundness in our safe slice
    // handling. One that another process truncates makes the next access past the new end
    // raise SIGBUS, which no safe code can catch: the command line installs a handler
    // (`cli::install_sigbus_message`) that names the cause and exits with 1, and
    // docs/ingest.md ("Limits") tells users to copy a recording that is still being written.
    let map = unsafe { memmap2::Mmap::map(&f) }
        .map_err(|e| IngestError::io(Location::file(path), "cannot memory-map", e))?;
    #[cfg(feature = "test-hooks")]
    if std::env::var_os("ODOCAL_TEST_TRUNCATE_AFTER_MAP").is_some() {
        // Test hook (feature `test-hooks`, in no shipped build): another process truncating
        // the file while odocal reads it.
        let _ = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .and_then(|w| w.set_len(0));
    }
    Ok(map)
}

/// Tells the kernel that the mapped bytes of a chunk already decompressed (or copied) are no
/// longer needed, so resident memory stays bounded by the chunks in flight instead of growing
/// with the file size.
pub(crate) fn release(map: &memmap2::Mmap, offset: usize, len: usize) {
    // A fault maps more than the page touched: fault-around maps its aligned neighbourhood
    // (64 KiB by default), and with large page-cache folios (ext4 since Linux 6.16, XFS) the
    // whole folio, up to 2 MiB, e.g. the end of the record before this one, released already,
    // or the message indexes after it, never touched. So the release covers the 2 MiB-aligned
    // windows around the record. Releasing pages that another thread is still reading, or
    // has not read yet, is harmless: they are faulted in again from the page cache.
    const WINDOW: usize = 2 << 20;
    let start = offset / WINDOW * WINDOW;
    let end = offset
        .saturating_add(len)
        .div_ceil(WINDOW)
        .saturating_mul(WINDOW)
        .min(map.len());
    if end > start {
        // SAFETY: the map is a read-only, file-backed shared mapping and the range lies inside
        // it; after MADV_DONTNEED a later access re-reads the same bytes from the file, so no
        // slice observes changed contents. Only chunk records whose bytes were copied out are
        // released.
        let _ = unsafe {
            map.unchecked_advise_range(memmap2::UncheckedAdvice::DontNeed, start, end - start)
        };
    }
}
