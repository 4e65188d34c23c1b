//! rosbag2: the bag directory (`metadata.yaml`), sqlite3 `.db3` storage, and zstd compression
//! per file (decompressed to a temporary file) or per message. MCAP storage files are read by
//! the MCAP reader.

use std::collections::HashMap;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use rusqlite::OpenFlags;

use super::error::{IngestError, Location, Warning, WarningKind};
use super::merge::Emitted;
use super::{Connection, Format, LocalMap, Sink, SourceInfo};

/// zstd frame magic.
pub const ZSTD_MAGIC: [u8; 4] = [0x28, 0xb5, 0x2f, 0xfd];

/// The parts of `metadata.yaml` odocal uses.
#[derive(Clone, Debug, Default, serde::Deserialize)]
#[serde(default)]
pub struct Metadata {
    pub version: u32,
    pub storage_identifier: String,
    pub relative_file_paths: Vec<String>,
    pub compression_format: String,
    pub compression_mode: String,
    pub topics_with_message_count: Vec<TopicCount>,
}

/// One topic entry of `metadata.yaml`.
#[derive(Clone, Debug, Default, serde::Deserialize)]
#[serde(default)]
pub struct TopicCount {
    pub topic_metadata: TopicMetadata,
    pub message_count: u64,
}

/// Topic metadata of `metadata.yaml`.
#[derive(Clone, Debug, Default, serde::Deserialize)]
#[serde(default)]
pub struct TopicMetadata {
    pub name: String,
    #[serde(rename = "type")]
    pub msgtype: String,
    pub serialization_format: String,
}

#[derive(serde::Deserialize)]
struct MetadataFile {
    rosbag2_bagfile_information: Metadata,
}

impl Metadata {
    /// Whether payloads are zstd-compressed one by one.
    pub fn per_message(&self) -> bool {
        self.compression_mode.eq_ignore_ascii_case("message") && !self.compression_format.is_empty()
    }
}

/// Reads `dir/metadata.yaml`.
fn read_metadata(dir: &Path) -> Result<Option<Metadata>, IngestError> {
    let p = dir.join("metadata.yaml");
    let text = match std::fs::read_to_string(&p) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(IngestError::io(Location::file(&p), "cannot read", e)),
    };
    let m: MetadataFile = serde_yaml::from_str(&text).map_err(|source| IngestError::Metadata {
        loc: Location::file(&p),
        source,
    })?;
    Ok(Some(m.rosbag2_bagfile_information))
}

/// Whether a storage file sits in a rosbag2 directory.
pub fn has_sibling_metadata(p: &Path) -> bool {
    p.parent()
        .is_some_and(|d| d.join("metadata.yaml").is_file())
}

/// The metadata of the bag directory holding a storage file, if readable.
pub fn sibling_metadata(p: &Path) -> Option<Metadata> {
    read_metadata(p.parent()?).ok().flatten()
}

/// Storage format from a file name (`x.db3`, `x.mcap`, `x.db3.zstd`, …).
fn format_of_name(p: &Path) -> Option<Format> {
    let name = p.file_name()?.to_string_lossy().to_ascii_lowercase();
    let name = name.strip_suffix(".zstd").unwrap_or(&name);
    if name.ends_with(".db3") {
        Some(Format::Rosbag2Sqlite3)
    } else if name.ends_with(".mcap") {
        Some(Format::Rosbag2Mcap)
    } else {
        None
    }
}

/// A directory without metadata.yaml is read as a rosbag2 directory whose recorder stopped
/// before writing it only when its storage files are named as rosbag2 names them
/// (`NAME_0.db3`, `NAME_1.mcap`, … for the directory NAME); any other directory is refused,
/// naming the files to give instead (a folder of separate recordings is not one recording).
fn not_a_folder_of_recordings(dir: &Path, files: &[PathBuf]) -> Result<(), IngestError> {
    let bag = dir
        .file_name()
        .map(|n| n.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let rosbag2_named = |f: &PathBuf| {
        let name = f.file_name().unwrap_or_default().to_string_lossy();
        let name = name.to_ascii_lowercase();
        let name = name.strip_suffix(".zstd").unwrap_or(&name);
        let stem = name
            .strip_suffix(".db3")
            .or_else(|| name.strip_suffix(".mcap"))
            .unwrap_or(name);
        stem.strip_prefix(bag.as_str())
            .and_then(|r| r.strip_prefix('_'))
            .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
    };
    if files.is_empty() || files.iter().all(rosbag2_named) {
        return Ok(());
    }
    let names: Vec<String> = files
        .iter()
        .take(3)
        .map(|f| f.display().to_string())
        .collect();
    Err(IngestError::UnknownFormat {
        loc: Location::file(dir),
        what: format!(
            "a directory without metadata.yaml is not a recording (a rosbag2 directory has one); to \
             analyse the {} file(s) in it, give them as recordings ({}{})",
            files.len(),
            names.join(" "),
            if files.len() > 3 { " ..." } else { "" }
        ),
    })
}

/// A bag directory → its storage files in order.
pub fn expand_dir(
    dir: &Path,
) -> Result<Vec<(Format, PathBuf, Option<super::rosbag2::Metadata>)>, IngestError> {
    let meta = read_metadata(dir)?;
    let mut files: Vec<PathBuf> = match &meta {
        Some(m) if !m.relative_file_paths.is_empty() => {
            m.relative_file_paths.iter().map(|r| dir.join(r)).collect()
        }
        _ => {
            let rd = std::fs::read_dir(dir)
                .map_err(|e| IngestError::io(Location::file(dir), "cannot list directory", e))?;
            let mut v: Vec<PathBuf> = rd
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| format_of_name(p).is_some())
                .collect();
            v.sort();
            not_a_folder_of_recordings(dir, &v)?;
            v
        }
    };
    if files.is_empty() {
        return Err(IngestError::UnknownFormat {
            loc: Location::file(dir),
            what: "directory holds no metadata.yaml and no .db3/.mcap storage file".into(),
        });
    }
    let mut out = Vec::new();
    for f in files.drain(..) {
        let by_id = meta
            .as_ref()
            .and_then(|m| match m.storage_identifier.as_str() {
                "sqlite3" => Some(Format::Rosbag2Sqlite3),
                "mcap" => Some(Format::Rosbag2Mcap),
                _ => None,
            });
        let Some(fmt_) = by_id.or_else(|| format_of_name(&f)) else {
            return Err(IngestError::Unsupported {
                loc: Location::file(&f),
                what: "unknown rosbag2 storage (neither sqlite3 nor mcap)".into(),
            });
        };
        if !f.is_file() {
            return Err(IngestError::io(
                Location::file(&f),
                "storage file listed in metadata.yaml",
                std::io::Error::from(std::io::ErrorKind::NotFound),
            ));
        }
        out.push((fmt_, f, meta.clone()));
    }
    Ok(out)
}

/// A zstd-compressed storage file given directly.
pub fn expand_compressed_file(
    p: &Path,
) -> Result<Vec<(Format, PathBuf, Option<Metadata>)>, IngestError> {
    match format_of_name(p) {
        Some(f) => Ok(vec![(f, p.to_path_buf(), sibling_metadata(p))]),
        None => Err(IngestError::UnknownFormat {
            loc: Location::file(p),
            what: "a zstd-compressed file, but the name says neither .db3 nor .mcap".into(),
        }),
    }
}

/// Most bytes a zstd-compressed storage file of `compressed` bytes may decompress to:
/// 1000× plus 64 MiB (recordings compress 3–20×; a file that claims more is refused rather
/// than allowed to fill the disk).
pub fn file_decompression_cap(compressed: u64) -> u64 {
    compressed.saturating_mul(1000).saturating_add(64 << 20)
}

/// A decompressed copy of a storage file in the temporary directory (`TMPDIR`), removed when
/// dropped and, if the process is interrupted (SIGINT/SIGTERM), by the interrupt handler.
pub struct TempCopy(tempfile::NamedTempFile);

impl TempCopy {
    pub fn path(&self) -> &Path {
        self.0.path()
    }
}

impl Drop for TempCopy {
    fn drop(&mut self) {
        crate::output::atomic::untrack_temp(self.0.path());
    }
}

/// If `path` is a zstd-compressed storage file, decompresses it to a temporary file in the
/// system's temporary directory (`TMPDIR`), at most [`file_decompression_cap`] bytes, and
/// never more than that directory has room for.
pub fn decompressed_copy(path: &Path) -> Result<Option<TempCopy>, IngestError> {
    use std::io::Read;
    let loc = || Location::file(path);
    let mut f = std::fs::File::open(path).map_err(|e| IngestError::io(loc(), "cannot open", e))?;
    let mut head = [0u8; 18];
    let n = f
        .read(&mut head)
        .map_err(|e| IngestError::io(loc(), "cannot read", e))?;
    if n < 4 || head[..4] != ZSTD_MAGIC {
        return Ok(None);
    }
    let compressed = f
        .metadata()
        .map_err(|e| IngestError::io(loc(), "cannot read the size of", e))?
        .len();
    let cap = file_decompression_cap(compressed);
    let dir = std::env::temp_dir();
    let too_big = |what: String| IngestError::Unsupported {
        loc: loc(),
        what: format!(
            "{what}; decompress it yourself (`zstd -d`) where there is room and give odocal the \
             uncompressed storage file, or set TMPDIR to a directory with more space"
        ),
    };
    let declared = zstd::zstd_safe::get_frame_content_size(&head[..n])
        .ok()
        .flatten();
    if let Some(d) = declared.filter(|&d| d > cap) {
        return Err(too_big(format!(
            "the zstd storage file declares {d} bytes uncompressed, more than odocal decompresses \
             from {compressed} bytes ({cap})"
        )));
    }
    if let (Some(d), Some(free)) = (declared, free_bytes(&dir)) {
        if d > free {
            return Err(too_big(format!(
                "the zstd storage file decompresses to {d} bytes, but {} has {free} bytes free",
                dir.display()
            )));
        }
    }
    let tmp = tempfile::Builder::new()
        .prefix("odocal-storage-")
        .tempfile_in(&dir)
        .map_err(|e| {
            IngestError::io(
                loc(),
                format!("cannot create a temporary file in {}", dir.display()),
                e,
            )
        })?;
    crate::output::atomic::track_temp(tmp.path());
    let mut copy = TempCopy(tmp);
    let f = std::fs::File::open(path).map_err(|e| IngestError::io(loc(), "cannot open", e))?;
    let dec = zstd::stream::read::Decoder::new(f).map_err(|e| IngestError::io(loc(), "zstd", e))?;
    let written = std::io::copy(&mut dec.take(cap + 1), copy.0.as_file_mut())
        .map_err(|e| IngestError::io(loc(), "cannot decompress the zstd storage file", e))?;
    if written > cap {
        return Err(too_big(format!(
            "the zstd storage file decompresses to more than {cap} bytes (1000× its {compressed} \
             bytes and 64 MiB)"
        )));
    }
    Ok(Some(copy))
}

/// Free bytes for an unprivileged writer in the file system holding `dir` (None if unknown).
fn free_bytes(dir: &Path) -> Option<u64> {
    #[cfg(unix)]
    {
        use std::os::unix::ffi::OsStrExt;
        let c = std::ffi::CString::new(dir.as_os_str().as_bytes()).ok()?;
        let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
        // SAFETY: `c` is a valid NUL-terminated path and `st` a writable statvfs.
        if unsafe { libc::statvfs(c.as_ptr(), &mut st) } != 0 {
            return None;
        }
        Some((st.f_bavail as u64).saturating_mul(st.f_frsize as u64))
    }
    #[cfg(not(unix))]
    {
        let _ = dir;
        None
    }
}

/// An open `.db3` storage file.
pub struct SqliteFile {
    path: PathBuf,
    /// Behind a mutex so that a recording can be read from several threads (files whose
    /// time ranges overlap are read in parallel and merged); only one read uses it at a time.
    db: std::sync::Mutex<rusqlite::Connection>,
    per_message_zstd: bool,
    /// Keeps a decompressed copy alive.
    _tmp: Option<TempCopy>,
}

impl SqliteFile {
    /// Opens a `.db3` file and reads its topics, definitions, counts and time range.
    pub fn open(path: &Path, meta: Option<&Metadata>) -> Result<(Self, SourceInfo), IngestError> {
        let tmp = decompressed_copy(path)?;
        let real = tmp.as_ref().map_or(path, |t| t.path());
        let sql = |source| IngestError::Sqlite {
            loc: Location::file(path),
            source: Box::new(source),
        };
        let db = rusqlite::Connection::open_with_flags(
            real,
            OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )
        .map_err(sql)?;
        let mut info = SourceInfo::default();
        info.compression.insert(match (&tmp, meta) {
            (Some(_), _) => "zstd (file)".to_string(),
            (None, Some(m)) if m.per_message() => format!("{} (message)", m.compression_format),
            _ => "none".to_string(),
        });
        let defs = definitions(&db).map_err(sql)?;
        let counts = counts(&db).map_err(sql)?;
        let mut stmt = db
            .prepare("SELECT id, name, type, serialization_format FROM topics")
            .map_err(sql)?;
        let rows = stmt
            .query_map([], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    r.get::<_, String>(1)?,
                    r.get::<_, String>(2)?,
                    r.get::<_, String>(3)?,
                ))
            })
            .map_err(sql)?;
        for row in rows {
            let (id, name, msgtype, ser) = row.map_err(sql)?;
            let (enc, def, hash) = defs.get(&msgtype).cloned().unwrap_or_default();
            let (n, t0, t1) = counts.get(&id).copied().unwrap_or((0, 0, 0));
            if n > 0 {
                info.see_time(t0);
                info.see_time(t1);
            }
            info.conns.push((
                id as u64,
                Connection {
                    topic: name,
                    msgtype,
                    message_encoding: ser,
                    schema_encoding: enc,
                    definition: def,
                    type_hash: hash,
                    message_count: n,
                    ..Connection::default()
                },
            ));
        }
        drop(stmt);
        let per_message_zstd = meta.is_some_and(Metadata::per_message);
        Ok((
            SqliteFile {
                path: path.to_path_buf(),
                db: std::sync::Mutex::new(db),
                per_message_zstd,
                _tmp: tmp,
            },
            info,
        ))
    }

    /// Streams the wanted messages ordered by timestamp.
    pub fn read(
        &self,
        map: &LocalMap,
        sink: &mut Sink<'_, '_>,
    ) -> Result<ControlFlow<()>, IngestError> {
        let sql = |source| IngestError::Sqlite {
            loc: Location::file(&self.path),
            source: Box::new(source),
        };
        let db = self.db.lock().unwrap_or_else(|p| p.into_inner());
        let mut stmt = db
            .prepare("SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp, id")
            .map_err(sql)?;
        let mut rows = stmt.query([]).map_err(sql)?;
        let mut scratch = Vec::new();
        let mut n = 0u64;
        loop {
            let row = match rows.next() {
                Ok(Some(r)) => r,
                Ok(None) => break,
                Err(e) => {
                    sink.warn(Warning::new(
                        WarningKind::StorageError,
                        Location::file(&self.path),
                        format!("reading stopped after {n} messages: {e}; the rest of this file is lost"),
                    ));
                    break;
                }
            };
            n += 1;
            let Some((g, log_time, data)) = self.row_message(row, n, map, sink, &mut scratch)
            else {
                continue;
            };
            if sink
                .emit(Emitted {
                    conn: g,
                    log_time,
                    data,
                })
                .is_break()
            {
                return Ok(ControlFlow::Break(()));
            }
        }
        Ok(ControlFlow::Continue(()))
    }

    /// Row `n`'s global connection, log time and payload (decompressed into `scratch`), or
    /// None when the row is skipped: not wanted, or unreadable (with a warning).
    fn row_message<'a>(
        &self,
        row: &'a rusqlite::Row<'_>,
        n: u64,
        map: &LocalMap,
        sink: &mut Sink<'_, '_>,
        scratch: &'a mut Vec<u8>,
    ) -> Option<(u32, u64, &'a [u8])> {
        let (tid, ts) = match (row.get::<_, i64>(0), row.get::<_, i64>(1)) {
            (Ok(tid), Ok(ts)) => (tid, ts),
            (Err(e), _) | (_, Err(e)) => {
                sink.warn(Warning::new(
                    WarningKind::MessageLost,
                    Location::file(&self.path),
                    format!("message row {n}: unreadable topic id or timestamp ({e}); skipped"),
                ));
                return None;
            }
        };
        let Some(g) = u64::try_from(tid).ok().and_then(|t| map.get(t)) else {
            sink.warn(Warning::new(
                WarningKind::MessageLost,
                Location::file(&self.path),
                format!("message row {n} at {ts} ns: topic id {tid} is not in the topics table; skipped"),
            ));
            return None;
        };
        if !sink.wants(g) {
            return None;
        }
        let Ok(log_time) = u64::try_from(ts) else {
            sink.warn(Warning::new(
                WarningKind::MessageLost,
                Location::file(&self.path).with_topic(sink.topic(g)),
                format!("message row {n}: negative timestamp {ts} ns (before 1970); skipped"),
            ));
            return None;
        };
        let Ok(data) = row.get_ref(2).and_then(|v| Ok(v.as_blob()?)) else {
            sink.warn(Warning::new(
                WarningKind::MessageLost,
                Location::file(&self.path).with_topic(sink.topic(g)),
                format!("message {n} has no blob payload; skipped"),
            ));
            return None;
        };
        if !self.per_message_zstd {
            return Some((g, log_time, data));
        }
        match unzstd(data, scratch) {
            Ok(()) => Some((g, log_time, &scratch[..])),
            Err(what) => {
                sink.warn(Warning::new(
                    WarningKind::MessageLost,
                    Location::file(&self.path).with_topic(sink.topic(g)),
                    format!("message at {ts} ns: {what}; skipped"),
                ));
                None
            }
        }
    }
}

/// Decompresses one zstd payload, bounded by the sane ratio.
pub fn unzstd(data: &[u8], out: &mut Vec<u8>) -> Result<(), String> {
    use std::io::Read;
    out.clear();
    let cap = super::decompress::size_cap(data.len());
    let d = zstd::stream::read::Decoder::with_buffer(data).map_err(|e| format!("zstd: {e}"))?;
    d.take(cap + 1)
        .read_to_end(out)
        .map_err(|e| format!("zstd: {e}"))?;
    if out.len() as u64 > cap {
        out.clear();
        return Err(format!(
            "zstd: decompresses to more than {cap} bytes from {} (beyond any real message)",
            data.len()
        ));
    }
    Ok(())
}

/// `message_definitions` (newer bags): type → (encoding, text, hash).
fn definitions(
    db: &rusqlite::Connection,
) -> rusqlite::Result<HashMap<String, (String, String, String)>> {
    let mut out = HashMap::new();
    let exists: i64 = db.query_row(
        "SELECT COUNT(*) FROM sqlite_master WHERE type='table' AND name='message_definitions'",
        [],
        |r| r.get(0),
    )?;
    if exists == 0 {
        return Ok(out);
    }
    let mut stmt = db.prepare(
        "SELECT topic_type, encoding, encoded_message_definition, type_description_hash FROM message_definitions",
    )?;
    let rows = stmt.query_map([], |r| {
        Ok((
            r.get::<_, String>(0)?,
            r.get::<_, String>(1)?,
            r.get::<_, String>(2)?,
            r.get::<_, Option<String>>(3)?.unwrap_or_default(),
        ))
    })?;
    for row in rows {
        let (t, e, d, h) = row?;
        out.insert(t, (e, d, h));
    }
    Ok(out)
}

/// Per topic id: count, first and last timestamp.
fn counts(db: &rusqlite::Connection) -> rusqlite::Result<HashMap<i64, (u64, u64, u64)>> {
    let mut stmt = db.prepare(
        "SELECT topic_id, COUNT(*), MIN(timestamp), MAX(timestamp) FROM messages \
         WHERE typeof(timestamp) = 'integer' AND timestamp >= 0 AND typeof(topic_id) = 'integer' \
         GROUP BY topic_id",
    )?;
    let rows = stmt.query_map([], |r| {
        Ok((
            r.get::<_, i64>(0)?,
            r.get::<_, i64>(1)?.max(0) as u64,
            r.get::<_, i64>(2)?.max(0) as u64,
            r.get::<_, i64>(3)?.max(0) as u64,
        ))
    })?;
    let mut out = HashMap::new();
    for row in rows {
        let (id, n, a, b) = row?;
        out.insert(id, (n, a, b));
    }
    Ok(out)
}
