//! The library's error at its boundary ([`crate::api`]): what kind of failure it is, where
//! (file, topic, byte offset) and why, with the diagnosis codes that explain it.
//!
//! Internally the layers report with their own types (`IngestError`, `MsgError`, …) wrapped in
//! `anyhow` contexts that name what was being done; [`Error::classify`] turns such a chain
//! into one [`Error`] whose message is the chain as the command line prints it (`{:#}`), so a
//! Python exception and `odocal`'s `error:` line say the same thing. Context is added the way
//! ripgrep's `ignore::Error::WithPath` does: [`Error::in_file`], [`Error::on_topic`],
//! [`Error::at_offset`] wrap it around the cause and fill the structured fields.

use std::path::{Path, PathBuf};

use crate::diagnosis::Code;
use crate::ingest::IngestError;
use crate::msg::MsgError;

/// What kind of failure an [`Error`] is (the Python exception classes mirror these).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ErrorKind {
    /// The input cannot be used as given: an unknown format, a missing or ambiguous topic, a
    /// bad config file or option. The message says what to change.
    BadInput,
    /// A recording is damaged beyond what odocal recovers from (corrupt records, payloads that
    /// do not match their definition).
    Damaged,
    /// The recordings were read, but no method could estimate anything from them; the report
    /// (with the warnings saying what was found and what each method needs) is attached.
    NothingEstimable,
    /// A file could not be opened, read or written.
    Io,
}

impl ErrorKind {
    pub fn as_str(self) -> &'static str {
        match self {
            ErrorKind::BadInput => "bad-input",
            ErrorKind::Damaged => "damaged",
            ErrorKind::NothingEstimable => "nothing-estimable",
            ErrorKind::Io => "io",
        }
    }
}

/// A failure at the library boundary.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The cause: a kind and the whole message.
    #[error("{message}")]
    Cause {
        kind: ErrorKind,
        message: String,
        /// Diagnosis codes that explain it (e.g. the warnings of a calibration that estimated
        /// nothing), in report order.
        codes: Vec<Code>,
        /// For [`ErrorKind::NothingEstimable`]: the report that was produced (`calibrate
        /// --json`'s document).
        report: Option<Box<serde_json::Value>>,
    },
    /// The cause happened in this file.
    #[error("{}", prefixed(&path.display().to_string(), err))]
    WithPath { path: PathBuf, err: Box<Error> },
    /// The cause happened on this topic.
    #[error("{}", prefixed(&format!("topic {topic}"), err))]
    WithTopic { topic: String, err: Box<Error> },
    /// The cause happened at this byte offset of the file.
    #[error("{}", prefixed(&format!("byte {offset}"), err))]
    WithOffset { offset: u64, err: Box<Error> },
}

/// `"{what}: {err}"`, unless the message already names `what` (the readers' messages name
/// their file, topic and offset themselves; the wrapper then only adds the field).
fn prefixed(what: &str, err: &Error) -> String {
    let msg = err.to_string();
    if msg.contains(what) {
        msg
    } else {
        format!("{what}: {msg}")
    }
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// A cause of `kind` with `message`.
    pub fn new(kind: ErrorKind, message: impl Into<String>) -> Error {
        Error::Cause {
            kind,
            message: message.into(),
            codes: Vec::new(),
            report: None,
        }
    }

    pub fn bad_input(message: impl Into<String>) -> Error {
        Error::new(ErrorKind::BadInput, message)
    }

    /// Nothing could be estimated: `message`, the warnings' `codes`, the `report`.
    pub fn nothing_estimable(
        message: impl Into<String>,
        codes: Vec<Code>,
        report: serde_json::Value,
    ) -> Error {
        Error::Cause {
            kind: ErrorKind::NothingEstimable,
            message: message.into(),
            codes,
            report: Some(Box::new(report)),
        }
    }

    /// Turns an internal error chain into an [`Error`]: the kind from the first typed cause
    /// found (reader, decoder, I/O), `default` when none is; the file, topic and offset from a
    /// reader's location; the message as the command line prints it.
    pub fn classify(e: &anyhow::Error, default: ErrorKind) -> Error {
        if let Some(inner) = e.chain().find_map(|c| c.downcast_ref::<Error>()) {
            // Already classified further down: keep its kind and fields, take the fuller text.
            return inner.with_message(format!("{e:#}"));
        }
        let message = format!("{e:#}");
        for cause in e.chain() {
            if let Some(ie) = cause.downcast_ref::<IngestError>() {
                let (kind, loc) = match ie {
                    IngestError::Io { loc, .. } => (ErrorKind::Io, loc),
                    IngestError::UnknownFormat { loc, .. }
                    | IngestError::Unsupported { loc, .. } => (ErrorKind::BadInput, loc),
                    IngestError::Corrupt { loc, .. }
                    | IngestError::Sqlite { loc, .. }
                    | IngestError::Metadata { loc, .. } => (ErrorKind::Damaged, loc),
                };
                let mut err = Error::new(kind, message);
                if let Some(t) = &loc.topic {
                    err = err.on_topic(t);
                }
                if let Some(o) = loc.offset {
                    err = err.at_offset(o);
                }
                return err.in_file(&loc.path);
            }
            if let Some(me) = cause.downcast_ref::<MsgError>() {
                let kind = match me {
                    MsgError::Decode(_) | MsgError::Parse { .. } => ErrorKind::Damaged,
                    MsgError::Unknown { .. } | MsgError::Unsupported(_) | MsgError::Path { .. } => {
                        ErrorKind::BadInput
                    }
                };
                return Error::new(kind, message);
            }
            if cause.downcast_ref::<std::io::Error>().is_some() {
                return Error::new(ErrorKind::Io, message);
            }
        }
        Error::new(default, message)
    }

    /// Wraps the error with the file it happened in.
    pub fn in_file(self, path: &Path) -> Error {
        Error::WithPath {
            path: path.to_path_buf(),
            err: Box::new(self),
        }
    }

    /// Wraps the error with the topic it happened on.
    pub fn on_topic(self, topic: &str) -> Error {
        Error::WithTopic {
            topic: topic.to_string(),
            err: Box::new(self),
        }
    }

    /// Wraps the error with the byte offset it happened at.
    pub fn at_offset(self, offset: u64) -> Error {
        Error::WithOffset {
            offset,
            err: Box::new(self),
        }
    }

    /// The cause under the context wrappers.
    fn cause(&self) -> &Error {
        match self {
            Error::Cause { .. } => self,
            Error::WithPath { err, .. }
            | Error::WithTopic { err, .. }
            | Error::WithOffset { err, .. } => err.cause(),
        }
    }

    pub fn kind(&self) -> ErrorKind {
        match self.cause() {
            Error::Cause { kind, .. } => *kind,
            _ => unreachable!("cause() ends at a Cause"),
        }
    }

    /// The cause's message, without the context wrappers' prefixes.
    pub fn message(&self) -> &str {
        match self.cause() {
            Error::Cause { message, .. } => message,
            _ => unreachable!("cause() ends at a Cause"),
        }
    }

    pub fn codes(&self) -> &[Code] {
        match self.cause() {
            Error::Cause { codes, .. } => codes,
            _ => unreachable!("cause() ends at a Cause"),
        }
    }

    /// The report produced before a [`ErrorKind::NothingEstimable`] failure.
    pub fn report(&self) -> Option<&serde_json::Value> {
        match self.cause() {
            Error::Cause { report, .. } => report.as_deref(),
            _ => unreachable!("cause() ends at a Cause"),
        }
    }

    /// The innermost file named by a wrapper.
    pub fn file(&self) -> Option<&Path> {
        match self {
            Error::Cause { .. } => None,
            Error::WithPath { path, err } => err.file().or(Some(path)),
            Error::WithTopic { err, .. } | Error::WithOffset { err, .. } => err.file(),
        }
    }

    pub fn topic(&self) -> Option<&str> {
        match self {
            Error::Cause { .. } => None,
            Error::WithTopic { topic, err } => err.topic().or(Some(topic)),
            Error::WithPath { err, .. } | Error::WithOffset { err, .. } => err.topic(),
        }
    }

    pub fn offset(&self) -> Option<u64> {
        match self {
            Error::Cause { .. } => None,
            Error::WithOffset { offset, err } => err.offset().or(Some(*offset)),
            Error::WithPath { err, .. } | Error::WithTopic { err, .. } => err.offset(),
        }
    }

    /// The same error with the cause's message replaced.
    fn with_message(&self, text: String) -> Error {
        match self {
            Error::Cause {
                kind,
                codes,
                report,
                ..
            } => Error::Cause {
                kind: *kind,
                message: text,
                codes: codes.clone(),
                report: report.clone(),
            },
            Error::WithPath { path, err } => err.with_message(text).in_file(path),
            Error::WithTopic { topic, err } => err.with_message(text).on_topic(topic),
            Error::WithOffset { offset, err } => err.with_message(text).at_offset(*offset),
        }
    }

    /// Replaces `from` by `to` in the message (a temporary file by the name the caller gave).
    pub fn renamed(self, from: &str, to: &str) -> Error {
        if from.is_empty() {
            return self;
        }
        let text = self.message().replace(from, to);
        let mut e = self.with_message(text);
        fn rename_path(e: &mut Error, from: &str, to: &str) {
            match e {
                Error::Cause { report, .. } => {
                    if let Some(r) = report {
                        crate::api::rename_in_json(r, from, to);
                    }
                }
                Error::WithPath { path, err } => {
                    let p = path.display().to_string();
                    if p.contains(from) {
                        *path = PathBuf::from(p.replace(from, to));
                    }
                    rename_path(err, from, to);
                }
                Error::WithTopic { err, .. } | Error::WithOffset { err, .. } => {
                    rename_path(err, from, to)
                }
            }
        }
        rename_path(&mut e, from, to);
        e
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ingest::Location;

    #[test]
    fn reader_errors_keep_their_message_and_give_kind_file_and_offset() {
        let ie = IngestError::corrupt(
            Location::at(Path::new("run3.bag"), 0x1A2B).with_topic("/wheels"),
            "record length 99 exceeds the chunk",
        );
        let chain = anyhow::Error::new(ie).context("cannot open the recordings");
        let e = Error::classify(&chain, ErrorKind::BadInput);
        assert_eq!(e.kind(), ErrorKind::Damaged);
        assert_eq!(e.file(), Some(Path::new("run3.bag")));
        assert_eq!(e.topic(), Some("/wheels"));
        assert_eq!(e.offset(), Some(0x1A2B));
        // The text is the command line's `{:#}`: the context, then the reader's message.
        assert_eq!(e.to_string(), format!("{chain:#}"));
        assert!(e
            .to_string()
            .starts_with("cannot open the recordings: run3.bag at byte 6699"));
    }

    #[test]
    fn untyped_chains_take_the_default_kind_and_io_errors_are_io() {
        let e = Error::classify(
            &anyhow::anyhow!("topic /x is not in the recording"),
            ErrorKind::BadInput,
        );
        assert_eq!(e.kind(), ErrorKind::BadInput);
        assert_eq!(e.file(), None);
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file");
        let e = Error::classify(
            &anyhow::Error::new(io).context("cannot read a.toml"),
            ErrorKind::BadInput,
        );
        assert_eq!(e.kind(), ErrorKind::Io);
        assert_eq!(e.to_string(), "cannot read a.toml: No such file");
    }

    #[test]
    fn wrappers_prefix_what_the_message_does_not_name_yet() {
        let e = Error::bad_input("no such field")
            .on_topic("/imu")
            .in_file(Path::new("a.mcap"));
        assert_eq!(e.to_string(), "a.mcap: topic /imu: no such field");
        assert_eq!(e.message(), "no such field");
        let e = Error::bad_input("a.mcap: no such field").in_file(Path::new("a.mcap"));
        assert_eq!(e.to_string(), "a.mcap: no such field");
    }

    #[test]
    fn an_error_classified_twice_keeps_its_kind_and_takes_the_outer_context() {
        let inner = Error::nothing_estimable("nothing", vec![Code::ALL[0]], serde_json::json!({}));
        let chain = anyhow::Error::new(inner).context("calibrate");
        let e = Error::classify(&chain, ErrorKind::BadInput);
        assert_eq!(e.kind(), ErrorKind::NothingEstimable);
        assert_eq!(e.codes(), &[Code::ALL[0]]);
        assert_eq!(e.to_string(), "calibrate: nothing");
    }
}
