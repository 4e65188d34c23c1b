//! Errors and warnings of the container readers. Every message names the file, and where known
//! the byte offset (or record), the topic, what is wrong and what the user can do about it.

use std::fmt;
use std::path::{Path, PathBuf};

/// Where in a recording something went wrong.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Location {
    /// The file (or bag directory) being read.
    pub path: PathBuf,
    /// Byte offset in the file (or in the decompressed chunk, see `what`), when known.
    pub offset: Option<u64>,
    /// Topic of the affected message or connection, when known.
    pub topic: Option<String>,
}

impl Location {
    /// A location naming only the file.
    pub fn file(path: &Path) -> Self {
        Location {
            path: path.to_path_buf(),
            offset: None,
            topic: None,
        }
    }

    /// A location naming the file and a byte offset.
    pub fn at(path: &Path, offset: u64) -> Self {
        Location {
            path: path.to_path_buf(),
            offset: Some(offset),
            topic: None,
        }
    }

    /// The same location with a topic attached.
    pub fn with_topic(mut self, topic: impl Into<String>) -> Self {
        self.topic = Some(topic.into());
        self
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.path.display())?;
        if let Some(o) = self.offset {
            write!(f, " at byte {o}")?;
        }
        if let Some(t) = &self.topic {
            write!(f, " (topic {t})")?;
        }
        Ok(())
    }
}

/// A fatal error while opening or reading a recording.
#[derive(Debug, thiserror::Error)]
pub enum IngestError {
    /// The file could not be opened, mapped or read.
    // The cause is not part of the message: it is the error's `source()`, printed after it
    // by whoever prints the chain (the command line prints `{:#}`), so it appears once.
    #[error("{loc}: {what}")]
    Io {
        loc: Location,
        what: String,
        #[source]
        source: Box<std::io::Error>,
    },
    /// The input is not a recording format odocal knows.
    #[error(
        "{loc}: {what}; expected an MCAP file (starts with \\x89MCAP0), a ROS1 bag v2.0 \
         (starts with #ROSBAG V2.0) or a rosbag2 directory with metadata.yaml"
    )]
    UnknownFormat { loc: Location, what: String },
    /// The file is damaged so early (or so badly) that nothing can be read.
    #[error("{loc}: {what}; {hint}")]
    Corrupt {
        loc: Location,
        what: String,
        hint: &'static str,
    },
    /// A feature of the container that odocal does not read.
    #[error("{loc}: {what}")]
    Unsupported { loc: Location, what: String },
    /// An SQLite error in a rosbag2 `.db3` storage file.
    #[error("{loc}: SQLite (the .db3 file may be damaged or not a rosbag2 storage file)")]
    Sqlite {
        loc: Location,
        #[source]
        source: Box<rusqlite::Error>,
    },
    /// `metadata.yaml` of a rosbag2 directory could not be parsed.
    #[error("{loc}: cannot parse metadata.yaml")]
    Metadata {
        loc: Location,
        #[source]
        source: serde_yaml::Error,
    },
}

/// Hint for a file damaged beyond recovery.
pub const HINT_DAMAGED: &str =
    "the file is damaged; re-copy or re-record it (for ROS1 bags `rosbag reindex` may help)";
/// Hint for a truncated file.
pub const HINT_TRUNCATED: &str =
    "the file was cut short (recorder killed or copy interrupted); the messages before the damage were kept";

impl IngestError {
    /// Shorthand for [`IngestError::Corrupt`].
    pub fn corrupt(loc: Location, what: impl Into<String>) -> Self {
        IngestError::Corrupt {
            loc,
            what: what.into(),
            hint: HINT_DAMAGED,
        }
    }

    /// Shorthand for [`IngestError::Io`].
    pub fn io(loc: Location, what: impl Into<String>, source: std::io::Error) -> Self {
        IngestError::Io {
            loc,
            what: what.into(),
            source: Box::new(source),
        }
    }
}

/// What kind of problem a [`Warning`] reports: one policy for every container (see
/// `ingest::chunked`). Whether messages were lost follows from the kind.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum WarningKind {
    /// The file ends early or a top-level record is damaged: nothing after it is read.
    Truncated,
    /// A chunk could not be used at all (bad header, unsupported compression, CRC mismatch,
    /// the index points at something else): all its messages are lost.
    ChunkLost,
    /// A chunk was read up to damage inside it (decompression error, wrong size, a damaged
    /// record): the messages before the damage were kept, those after it are lost.
    ChunkPartlyLost,
    /// Messages on a connection (channel) the file never defines: skipped.
    UnknownConnection,
    /// One message could not be read (its payload does not decompress, no blob): skipped.
    MessageLost,
    /// The storage backend stopped delivering messages (SQLite error): the rest is lost.
    StorageError,
    /// The index or summary is unusable: the file was scanned instead (nothing lost).
    IndexUnusable,
    /// A record that loses no message (e.g. a schema) could not be parsed.
    BadRecord,
}

impl WarningKind {
    /// Whether messages are lost with a problem of this kind (exit code 3).
    pub fn data_loss(self) -> bool {
        !matches!(self, WarningKind::IndexUnusable | WarningKind::BadRecord)
    }
}

/// A non-fatal problem: reading went on, but (usually) some data was lost.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Warning {
    pub kind: WarningKind,
    pub loc: Location,
    /// What happened and what was lost.
    pub what: String,
    /// Whether messages were lost (drives exit code 3); `kind.data_loss()`.
    pub data_loss: bool,
}

impl Warning {
    /// A warning of `kind` at `loc`.
    pub fn new(kind: WarningKind, loc: Location, what: impl Into<String>) -> Self {
        Warning {
            kind,
            loc,
            what: what.into(),
            data_loss: kind.data_loss(),
        }
    }
}

impl fmt::Display for Warning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.loc, self.what)
    }
}
