//! Dynamic ROS message decoding, value-compatible with the Python `rosbags` library.
//!
//! # API
//! - [`MsgDefs::parse`]`(msgtype, text, Dialect) -> Result<MsgDefs>`: parse a (concatenated)
//!   `.msg` definition; [`resolve_definitions`] picks the embedded text or the built-in one
//!   and says which ([`DefinitionSource`]); [`MsgDefs::builtin`]`(msgtype, Dialect)` for files without one;
//!   [`builtin`]`(msgtype, Dialect) -> Option<&'static str>` gives a built-in type's own text.
//! - [`Dialect::from_schema_encoding`] (`ros1msg`, `ros2msg`; `ros2idl` refused) and
//!   [`Wire::from_message_encoding`] (`cdr`, `ros1`).
//! - [`Decoder::new`]`(&MsgDefs, Wire)` then [`Decoder::decode`]`(&[u8]) -> Result<Value>`:
//!   full decode to a typed [`Value`] tree; [`flatten`] gives export columns.
//!   [`Decoder::leaves`]`(&[u8], &mut Leaves)` gives the same leaves without the tree (no
//!   allocation per payload), [`Decoder::leaf_names`] their names for a payload shape.
//! - [`FieldPath::parse`] and [`Extractor::compile`]`(&MsgDefs, Wire, &[FieldPath])`, then
//!   [`Extractor::extract`]`(&[u8], &mut [Scalar])`: decodes only the requested paths,
//!   skipping the rest, without heap allocation. [`header_stamp_path`] gives `header.stamp`
//!   when the type has a top-level `std_msgs/Header`.
//!
//! # Example
//! ```
//! use odocal::msg::{Dialect, Extractor, FieldPath, MsgDefs, Scalar, Wire};
//! // A std_msgs/Float64 as rosbags serializes it (CDR little endian).
//! let defs = MsgDefs::builtin("std_msgs/msg/Float64", Dialect::Ros2)?;
//! let mut raw = vec![0u8, 1, 0, 0];
//! raw.extend_from_slice(&2.5f64.to_le_bytes());
//! let ex = Extractor::compile(&defs, Wire::Cdr, &[FieldPath::parse("data")?])?;
//! let mut out = [Scalar::Missing];
//! ex.extract(&raw, &mut out)?;
//! assert_eq!(out[0], Scalar::F64(2.5));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # Wire rules (as rosbags)
//! CDR: 4-byte encapsulation header `00 00` (big endian) or `00 01` (little endian), every
//! primitive aligned to its size relative to the byte after the header, strings as u32 length
//! including a NUL, sequences as u32 count; up to 3 trailing padding bytes are accepted. ROS1:
//! little endian, packed, strings without NUL. Every count and length is checked against the
//! bytes left before anything is allocated. ROS1 `time`/`duration` decode as
//! `builtin_interfaces/Time`/`Duration` (`int32 sec`, `uint32 nanosec`) and `byte` as `int8`,
//! `char` as `uint8` in both dialects, exactly as rosbags does.

mod builtin;
mod decode;
mod extract;
mod parse;
mod plan;
mod resolve;

pub use builtin::{builtin, BUILTIN_TYPES};
pub use decode::{flatten, for_each_prim, Decoder, LeafSink, Leaves, Value};
pub use extract::{header_stamp_path, Extractor, FieldPath, Index, Scalar, Segment};
pub use parse::{
    normalize_type_name, short_type_name, Card, ConstDef, DefSource, Dialect, FieldDef, MsgDef,
    MsgDefs, Prim, TypeRef,
};
pub use plan::Wire;
pub use resolve::{dialect_of, resolve_definitions, DefinitionSource};

/// A payload that does not match its definition.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "cannot decode {msgtype}{}: at byte {offset} expected {what} ({remaining} bytes left)",
    if path.is_empty() { String::new() } else { format!(" field {path}") }
)]
pub struct DecodeError {
    /// Root message type.
    pub msgtype: String,
    /// Field path where decoding failed (`header.frame_id`, `position[3]`), empty for the
    /// message as a whole.
    pub path: String,
    /// Byte offset in the payload (CDR: counted from the start of the encapsulation header).
    pub offset: usize,
    /// What was expected there.
    pub what: String,
    /// Bytes left from `offset` to the end of the payload (CDR: after the header).
    pub remaining: usize,
}

/// Errors of definition parsing, plan compilation and decoding.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MsgError {
    /// Bad definition text.
    #[error("message definition of {msgtype}, line {line}: {what}")]
    Parse {
        /// Type whose section failed.
        msgtype: String,
        /// 1-based line in the whole text (0: not line-specific).
        line: usize,
        /// What is wrong.
        what: String,
    },
    /// A type that neither the text nor the built-in registry defines.
    #[error("no definition for message type {msgtype}{}; the file carries none and it is not built in",
        needed_by.as_ref().map(|n| format!(" (needed by {n})")).unwrap_or_default())]
    Unknown {
        /// Missing type.
        msgtype: String,
        /// Field that references it.
        needed_by: Option<String>,
    },
    /// An unsupported encoding or feature.
    #[error("unsupported: {0}")]
    Unsupported(String),
    /// A field path that does not exist in the type or ends at a non-scalar.
    #[error("field path {path:?} in {msgtype}: {what}")]
    Path {
        /// Root type.
        msgtype: String,
        /// The path as given.
        path: String,
        /// What is wrong.
        what: String,
    },
    /// A payload that does not match its definition.
    #[error(transparent)]
    Decode(#[from] DecodeError),
}
