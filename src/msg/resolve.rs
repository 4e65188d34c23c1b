//! Which definition decodes a stream: the text the file carries (embedded) or odocal's built-in
//! table when the file carries none, and the dialect it is parsed in (from the schema encoding,
//! else from the message encoding).

use super::{Dialect, MsgDefs, MsgError, Wire};

/// Where a topic's message definition comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DefinitionSource {
    /// Carried by the file.
    Embedded,
    /// From odocal's built-in table (file carries none).
    BuiltIn,
    /// Neither: the topic cannot be decoded.
    Missing,
}

/// The decoding dialect of a stream from its schema encoding (`ros1msg`, `ros2msg`) or, when
/// that is empty, its message encoding (`ros1`, `cdr`).
pub fn dialect_of(schema_encoding: &str, message_encoding: &str) -> Result<Dialect, MsgError> {
    if !schema_encoding.is_empty() {
        return Dialect::from_schema_encoding(schema_encoding);
    }
    match Wire::from_message_encoding(message_encoding)? {
        Wire::Ros1 => Ok(Dialect::Ros1),
        Wire::Cdr => Ok(Dialect::Ros2),
    }
}

/// Parses the definitions of `msgtype`: the embedded text when there is one, else the
/// built-in definition; says which was used.
pub fn resolve_definitions(
    msgtype: &str,
    definition: &str,
    schema_encoding: &str,
    message_encoding: &str,
) -> Result<(MsgDefs, DefinitionSource), MsgError> {
    let dialect = dialect_of(schema_encoding, message_encoding)?;
    if definition.trim().is_empty() {
        Ok((
            MsgDefs::builtin(msgtype, dialect)?,
            DefinitionSource::BuiltIn,
        ))
    } else {
        Ok((
            MsgDefs::parse(msgtype, definition, dialect)?,
            DefinitionSource::Embedded,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_when_the_file_carries_nothing_embedded_otherwise() {
        let (_, s) = resolve_definitions("std_msgs/msg/Float64", "  \n", "", "cdr").unwrap();
        assert_eq!(s, DefinitionSource::BuiltIn);
        let (d, s) =
            resolve_definitions("my/msg/X", "float64 a\nint32 b\n", "ros2msg", "cdr").unwrap();
        assert_eq!(s, DefinitionSource::Embedded);
        assert_eq!(d.dialect(), Dialect::Ros2);
        assert_eq!(dialect_of("", "ros1").unwrap(), Dialect::Ros1);
        assert!(resolve_definitions("my/msg/Unknown", "", "", "cdr").is_err());
        assert!(dialect_of("", "json").is_err());
    }
}
