//! Parser for ROS1 and ROS2 `.msg` definitions, including the concatenated form found in
//! MCAP schemas, ROS1 connection headers and rosbag2 `message_definitions` (top-level text,
//! then sections separated by a line of `=` and `MSG: pkg/Type`).
//!
//! Type names are normalised to `pkg/msg/Type`. `Header` means `std_msgs/msg/Header`, `time`
//! and `duration` mean `builtin_interfaces/msg/Time` / `Duration` (`int32 sec`, `uint32
//! nanosec`, as rosbags represents them). Dependencies missing from the text are taken from the
//! built-in registry of the dialect ([`super::builtin`]).

use std::collections::BTreeMap;
use std::fmt;

use super::builtin;
use super::MsgError;

/// Message definition dialect. Matters for built-in fallbacks (ROS1 `std_msgs/Header` has
/// `uint32 seq`) and the `char`/`byte` aliases.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Dialect {
    /// ROS1 `.msg` (`ros1msg` schema encoding).
    Ros1,
    /// ROS2 `.msg` (`ros2msg` schema encoding).
    Ros2,
}

impl Dialect {
    /// Maps an MCAP / rosbag2 schema encoding to a dialect: `ros1msg` → ROS1, `ros2msg` →
    /// ROS2. `ros2idl` and anything else are refused with a reason.
    pub fn from_schema_encoding(encoding: &str) -> Result<Dialect, MsgError> {
        match encoding {
            "ros1msg" => Ok(Dialect::Ros1),
            "ros2msg" => Ok(Dialect::Ros2),
            "ros2idl" => Err(MsgError::Unsupported(
                "schema encoding 'ros2idl' (ROS 2 IDL definitions) is not supported; \
                 record with .msg definitions (ros2msg)"
                    .into(),
            )),
            other => Err(MsgError::Unsupported(format!(
                "unknown schema encoding {other:?} (expected ros1msg or ros2msg)"
            ))),
        }
    }
}

/// Primitive (fixed-size) wire types.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Prim {
    /// `bool` (one byte, non-zero is true).
    Bool,
    /// `int8`, and `byte` (decoded signed like rosbags in both dialects).
    I8,
    /// `uint8`, and `char`.
    U8,
    /// `int16`.
    I16,
    /// `uint16`.
    U16,
    /// `int32`.
    I32,
    /// `uint32`.
    U32,
    /// `int64`.
    I64,
    /// `uint64`.
    U64,
    /// `float32`.
    F32,
    /// `float64`.
    F64,
}

impl Prim {
    /// Size in bytes (also the CDR alignment).
    pub fn size(self) -> usize {
        match self {
            Prim::Bool | Prim::I8 | Prim::U8 => 1,
            Prim::I16 | Prim::U16 => 2,
            Prim::I32 | Prim::U32 | Prim::F32 => 4,
            Prim::I64 | Prim::U64 | Prim::F64 => 8,
        }
    }

    /// The `.msg` spelling.
    pub fn name(self) -> &'static str {
        match self {
            Prim::Bool => "bool",
            Prim::I8 => "int8",
            Prim::U8 => "uint8",
            Prim::I16 => "int16",
            Prim::U16 => "uint16",
            Prim::I32 => "int32",
            Prim::U32 => "uint32",
            Prim::I64 => "int64",
            Prim::U64 => "uint64",
            Prim::F32 => "float32",
            Prim::F64 => "float64",
        }
    }
}

/// Element type of a field.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TypeRef {
    /// A primitive.
    Prim(Prim),
    /// `string` or `string<=N` (the bound is informational; it is not enforced on decode,
    /// as in rosbags). `wstring` is not supported.
    String(Option<u32>),
    /// A nested message, normalised `pkg/msg/Type`.
    Msg(String),
}

/// Array cardinality of a field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Card {
    /// A single value.
    Scalar,
    /// `T[N]`: exactly N elements, no length on the wire.
    Fixed(u32),
    /// `T[]` (`None`) or `T[<=N]` (`Some(N)`): u32 count then elements.
    Seq(Option<u32>),
}

/// One field of a message.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldDef {
    /// Field name.
    pub name: String,
    /// Element type.
    pub ty: TypeRef,
    /// Cardinality.
    pub card: Card,
    /// ROS2 default value, as written (not used on the wire).
    pub default: Option<String>,
}

/// A constant (`int32 FOO=3`); never on the wire.
#[derive(Debug, Clone, PartialEq)]
pub struct ConstDef {
    /// Constant name.
    pub name: String,
    /// Type as written (`int32`, `string`, ...).
    pub ty: String,
    /// Value as written (strings unquoted).
    pub value: String,
}

/// One message type.
#[derive(Debug, Clone, PartialEq)]
pub struct MsgDef {
    /// Normalised `pkg/msg/Type`.
    pub name: String,
    /// Wire fields in order.
    pub fields: Vec<FieldDef>,
    /// Constants.
    pub constants: Vec<ConstDef>,
}

/// Deepest nesting of message types accepted (bounds recursion on hostile definitions).
pub const MAX_DEPTH: usize = 64;

/// Where a type definition came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DefSource {
    /// From the text given to [`MsgDefs::parse`].
    Embedded,
    /// From the built-in registry.
    Builtin,
}

/// A root message type with all types it depends on, resolved.
#[derive(Debug, Clone)]
pub struct MsgDefs {
    root: String,
    dialect: Dialect,
    types: BTreeMap<String, (MsgDef, DefSource)>,
}

/// Normalises `pkg/Type` and `pkg/msg/Type` to `pkg/msg/Type` (other middle parts such as
/// `srv` or `action` are kept).
pub fn normalize_type_name(name: &str) -> String {
    let name = name.trim();
    let parts: Vec<&str> = name.split('/').collect();
    match parts.as_slice() {
        [pkg, ty] => format!("{pkg}/msg/{ty}"),
        _ => name.to_string(),
    }
}

/// `pkg/msg/Type` → `pkg/Type` (the ROS1 spelling).
pub fn short_type_name(name: &str) -> String {
    let parts: Vec<&str> = name.split('/').collect();
    match parts.as_slice() {
        [pkg, "msg", ty] => format!("{pkg}/{ty}"),
        _ => name.to_string(),
    }
}

fn package_of(name: &str) -> &str {
    name.split('/').next().unwrap_or("")
}

fn is_ident(s: &str) -> bool {
    let mut c = s.chars();
    matches!(c.next(), Some(ch) if ch.is_ascii_alphabetic())
        && c.all(|ch| ch.is_ascii_alphanumeric() || ch == '_')
}

fn is_type_name(s: &str) -> bool {
    !s.is_empty() && s.split('/').all(is_ident) && s.split('/').count() <= 3
}

/// Strips a `#` comment outside quotes.
fn strip_comment(s: &str) -> &str {
    let mut quote: Option<char> = None;
    let mut prev = '\0';
    for (i, ch) in s.char_indices() {
        match quote {
            Some(q) if ch == q && prev != '\\' => quote = None,
            Some(_) => {}
            None if ch == '"' || ch == '\'' => quote = Some(ch),
            None if ch == '#' => return &s[..i],
            None => {}
        }
        prev = ch;
    }
    s
}

fn unquote(s: &str) -> String {
    let s = s.trim();
    if s.len() >= 2
        && ((s.starts_with('"') && s.ends_with('"')) || (s.starts_with('\'') && s.ends_with('\'')))
    {
        s[1..s.len() - 1].to_string()
    } else {
        s.to_string()
    }
}

struct Section<'a> {
    name: String,
    /// 1-based line number of the first body line in the whole text.
    first_line: usize,
    lines: Vec<&'a str>,
}

fn split_sections<'a>(root: &str, text: &'a str) -> Result<Vec<Section<'a>>, MsgError> {
    let mut sections = vec![Section {
        name: normalize_type_name(root),
        first_line: 1,
        lines: Vec::new(),
    }];
    let mut expect_header = false;
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim_end_matches('\r');
        let t = line.trim();
        if t.len() >= 3 && t.chars().all(|c| c == '=') {
            expect_header = true;
            continue;
        }
        if expect_header {
            if t.is_empty() {
                continue;
            }
            let Some(name) = t.strip_prefix("MSG:") else {
                return Err(MsgError::Parse {
                    msgtype: sections.last().map(|s| s.name.clone()).unwrap_or_default(),
                    line: i + 1,
                    what: format!("expected 'MSG: pkg/Type' after a separator line, found {t:?}"),
                });
            };
            let name = name.trim();
            if !is_type_name(name) || !name.contains('/') {
                return Err(MsgError::Parse {
                    msgtype: name.to_string(),
                    line: i + 1,
                    what: format!("bad type name {name:?} in MSG: line"),
                });
            }
            sections.push(Section {
                name: normalize_type_name(name),
                first_line: i + 2,
                lines: Vec::new(),
            });
            expect_header = false;
            continue;
        }
        if let Some(last) = sections.last_mut() {
            last.lines.push(line);
        }
    }
    if text.trim_start().starts_with("IDL:") {
        return Err(MsgError::Unsupported(
            "ROS 2 IDL definitions (ros2idl) are not supported".into(),
        ));
    }
    Ok(sections)
}

fn parse_prim(base: &str) -> Option<Prim> {
    Some(match base {
        "bool" => Prim::Bool,
        "int8" | "byte" => Prim::I8,
        "uint8" | "char" => Prim::U8,
        "int16" => Prim::I16,
        "uint16" => Prim::U16,
        "int32" => Prim::I32,
        "uint32" => Prim::U32,
        "int64" => Prim::I64,
        "uint64" => Prim::U64,
        "float32" => Prim::F32,
        "float64" => Prim::F64,
        _ => return None,
    })
}

/// A type token that does not parse; the message quotes it.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
enum TypeError {
    #[error("unterminated array brackets in {0:?}")]
    Unterminated(String),
    #[error("bad array bound {bound:?} in {tok:?}")]
    ArrayBound { bound: String, tok: String },
    #[error("bad array size {size:?} in {tok:?}")]
    ArraySize { size: String, tok: String },
    #[error("bad string bound {bound:?} in {tok:?}")]
    StringBound { bound: String, tok: String },
    #[error("wstring is not supported")]
    Wstring,
    #[error("unknown or malformed type {0:?}")]
    Unknown(String),
}

/// Parses one type token (`float64[<=3]`, `string<=5[]`, `Header`, `geometry_msgs/Point[2]`).
fn parse_type(tok: &str, pkg: &str) -> Result<(TypeRef, Card), TypeError> {
    let (base, card) = match tok.find('[') {
        None => (tok, Card::Scalar),
        Some(b) => {
            let inner = tok[b + 1..]
                .strip_suffix(']')
                .ok_or_else(|| TypeError::Unterminated(tok.to_string()))?;
            let card = if inner.is_empty() {
                Card::Seq(None)
            } else if let Some(n) = inner.strip_prefix("<=") {
                Card::Seq(Some(n.trim().parse().map_err(|_| {
                    TypeError::ArrayBound {
                        bound: n.to_string(),
                        tok: tok.to_string(),
                    }
                })?))
            } else {
                Card::Fixed(inner.trim().parse().map_err(|_| TypeError::ArraySize {
                    size: inner.to_string(),
                    tok: tok.to_string(),
                })?)
            };
            (&tok[..b], card)
        }
    };
    if let Some(p) = parse_prim(base) {
        return Ok((TypeRef::Prim(p), card));
    }
    if base == "string" {
        return Ok((TypeRef::String(None), card));
    }
    if let Some(n) = base.strip_prefix("string<=") {
        let n = n.parse().map_err(|_| TypeError::StringBound {
            bound: n.to_string(),
            tok: tok.to_string(),
        })?;
        return Ok((TypeRef::String(Some(n)), card));
    }
    if base == "wstring" || base.starts_with("wstring<=") {
        return Err(TypeError::Wstring);
    }
    let name = match base {
        "time" => "builtin_interfaces/msg/Time".to_string(),
        "duration" => "builtin_interfaces/msg/Duration".to_string(),
        "Header" => "std_msgs/msg/Header".to_string(),
        _ if !is_type_name(base) => return Err(TypeError::Unknown(base.to_string())),
        _ if !base.contains('/') => format!("{pkg}/msg/{base}"),
        _ => normalize_type_name(base),
    };
    Ok((TypeRef::Msg(name), card))
}

fn parse_body(sec: &Section<'_>) -> Result<MsgDef, MsgError> {
    let pkg = package_of(&sec.name).to_string();
    let mut fields = Vec::new();
    let mut constants = Vec::new();
    for (k, raw) in sec.lines.iter().enumerate() {
        let lineno = sec.first_line + k;
        let err = |what: String| MsgError::Parse {
            msgtype: sec.name.clone(),
            line: lineno,
            what,
        };
        let t = raw.trim();
        if t.is_empty() || t.starts_with('#') || t.starts_with('@') {
            continue;
        }
        let mut split = t.splitn(2, [' ', '\t']);
        let tok = split.next().unwrap_or("");
        let rest = split.next().unwrap_or("").trim_start();
        // A constant has '=' right after its name (`int32 FOO=3`, `string S = abc`).
        let name_end = rest
            .find(|c: char| c.is_whitespace() || c == '=')
            .unwrap_or(rest.len());
        let name = &rest[..name_end];
        let after = rest[name_end..].trim_start();
        if name.is_empty() {
            return Err(err(format!("field {t:?} has a type but no name")));
        }
        if !is_ident(name) {
            return Err(err(format!("bad field name {name:?}")));
        }
        if let Some(value) = after.strip_prefix('=') {
            let (ty, card) = parse_type(tok, &pkg).map_err(|e| err(e.to_string()))?;
            if card != Card::Scalar || matches!(ty, TypeRef::Msg(_)) {
                return Err(err(format!(
                    "constant {name} must have a primitive or string type, not {tok:?}"
                )));
            }
            let value = if matches!(ty, TypeRef::String(_)) {
                // ROS1: the rest of the line is the value, '#' included; ROS2 quotes it.
                unquote(value)
            } else {
                strip_comment(value).trim().to_string()
            };
            constants.push(ConstDef {
                name: name.to_string(),
                ty: tok.to_string(),
                value,
            });
            continue;
        }
        let (ty, card) = parse_type(tok, &pkg).map_err(|e| err(e.to_string()))?;
        let default = strip_comment(after).trim();
        fields.push(FieldDef {
            name: name.to_string(),
            ty,
            card,
            default: (!default.is_empty()).then(|| default.to_string()),
        });
    }
    Ok(MsgDef {
        name: sec.name.clone(),
        fields,
        constants,
    })
}

impl MsgDefs {
    /// Parses a (possibly concatenated) definition text for `msgtype` (`pkg/Type` or
    /// `pkg/msg/Type`). Types referenced but not defined in the text are taken from the
    /// built-in registry of `dialect`; if still unknown, an error names the type.
    pub fn parse(msgtype: &str, text: &str, dialect: Dialect) -> Result<MsgDefs, MsgError> {
        let root = normalize_type_name(msgtype);
        if !is_type_name(msgtype.trim()) || !msgtype.contains('/') {
            return Err(MsgError::Parse {
                msgtype: msgtype.to_string(),
                line: 0,
                what: "message type must look like pkg/Type or pkg/msg/Type".into(),
            });
        }
        let mut types = BTreeMap::new();
        for sec in split_sections(&root, text)? {
            let def = parse_body(&sec)?;
            // The first definition of a name wins (duplicates are legal in ROS1 bags).
            types
                .entry(def.name.clone())
                .or_insert((def, DefSource::Embedded));
        }
        let mut defs = MsgDefs {
            root,
            dialect,
            types,
        };
        defs.resolve()?;
        Ok(defs)
    }

    /// The built-in definition of `msgtype` (with its dependencies) for files that carry none.
    pub fn builtin(msgtype: &str, dialect: Dialect) -> Result<MsgDefs, MsgError> {
        let root = normalize_type_name(msgtype);
        let text = builtin::builtin(&root, dialect).ok_or_else(|| MsgError::Unknown {
            msgtype: root.clone(),
            needed_by: None,
        })?;
        let mut defs = MsgDefs::parse(&root, text, dialect)?;
        for v in defs.types.values_mut() {
            v.1 = DefSource::Builtin;
        }
        Ok(defs)
    }

    /// Adds missing dependencies from the built-in registry; fixes relative names that point
    /// to a type defined under another package (unique short name) in the same text.
    fn resolve(&mut self) -> Result<(), MsgError> {
        let mut todo: Vec<String> = self.types.keys().cloned().collect();
        while let Some(name) = todo.pop() {
            self.resolve_fields(&name, &mut todo)?;
        }
        if !self.types.contains_key(&self.root) {
            return Err(MsgError::Unknown {
                msgtype: self.root.clone(),
                needed_by: None,
            });
        }
        // Reject recursive types (they cannot be decoded finitely).
        let mut state: BTreeMap<&str, u8> = BTreeMap::new();
        check_acyclic(&self.types, &self.root, &mut state, 0)
    }

    /// Resolves the message-typed fields of type `name` (if defined): adds built-in
    /// dependencies (queued on `todo`) and fixes relative names; errs on an unknown type.
    fn resolve_fields(&mut self, name: &str, todo: &mut Vec<String>) -> Result<(), MsgError> {
        let Some((def, _)) = self.types.get(name) else {
            return Ok(());
        };
        let def = def.clone();
        let mut fixes = Vec::new();
        for (i, f) in def.fields.iter().enumerate() {
            let TypeRef::Msg(dep) = &f.ty else { continue };
            if self.types.contains_key(dep) {
                continue;
            }
            if let Some(text) = builtin::builtin(dep, self.dialect) {
                let sec = Section {
                    name: dep.clone(),
                    first_line: 1,
                    lines: text.lines().collect(),
                };
                let d = parse_body(&sec)?;
                self.types.insert(dep.clone(), (d, DefSource::Builtin));
                todo.push(dep.clone());
                continue;
            }
            // Relative name that exists under another package in the text.
            let short = dep.rsplit('/').next().unwrap_or("");
            let cands: Vec<&String> = self
                .types
                .keys()
                .filter(|k| k.rsplit('/').next() == Some(short))
                .collect();
            if let [only] = cands.as_slice() {
                fixes.push((i, (*only).clone()));
                continue;
            }
            return Err(MsgError::Unknown {
                msgtype: dep.clone(),
                needed_by: Some(format!("{name}.{}", f.name)),
            });
        }
        if !fixes.is_empty() {
            if let Some((def, _)) = self.types.get_mut(name) {
                for (i, to) in fixes {
                    def.fields[i].ty = TypeRef::Msg(to);
                }
            }
        }
        Ok(())
    }

    /// Normalised root type name (`pkg/msg/Type`).
    pub fn root(&self) -> &str {
        &self.root
    }

    /// Dialect the definitions were parsed as.
    pub fn dialect(&self) -> Dialect {
        self.dialect
    }

    /// A type by normalised name.
    pub fn get(&self, name: &str) -> Option<&MsgDef> {
        self.types.get(name).map(|(d, _)| d)
    }

    /// Where a type came from (embedded text or built-in registry).
    pub fn source(&self, name: &str) -> Option<DefSource> {
        self.types.get(name).map(|(_, s)| *s)
    }

    /// The root type.
    pub fn root_def(&self) -> &MsgDef {
        // `resolve` guarantees the root exists.
        &self.types[&self.root].0
    }

    /// All types (root and dependencies), by name.
    pub fn types(&self) -> impl Iterator<Item = &MsgDef> {
        self.types.values().map(|(d, _)| d)
    }

    /// True when the root has a field `header` of type `std_msgs/msg/Header`.
    pub fn has_header(&self) -> bool {
        self.root_def().fields.iter().any(|f| {
            f.name == "header"
                && f.card == Card::Scalar
                && f.ty == TypeRef::Msg("std_msgs/msg/Header".into())
        })
    }
}

/// Ok when type `n` and everything it uses are defined without recursion and at most
/// `MAX_DEPTH` levels deep (`state`: 1 while visiting, 2 when done).
fn check_acyclic<'a>(
    defs: &'a BTreeMap<String, (MsgDef, DefSource)>,
    n: &'a str,
    state: &mut BTreeMap<&'a str, u8>,
    depth: usize,
) -> Result<(), MsgError> {
    if depth > MAX_DEPTH {
        return Err(MsgError::Parse {
            msgtype: n.to_string(),
            line: 0,
            what: format!("message types nested more than {MAX_DEPTH} levels deep"),
        });
    }
    match state.get(n) {
        Some(2) => return Ok(()),
        Some(_) => {
            return Err(MsgError::Parse {
                msgtype: n.to_string(),
                line: 0,
                what: "recursive message type".into(),
            })
        }
        None => {}
    }
    state.insert(n, 1);
    if let Some((d, _)) = defs.get(n) {
        for f in &d.fields {
            if let TypeRef::Msg(dep) = &f.ty {
                check_acyclic(defs, dep, state, depth + 1)?;
            }
        }
    }
    state.insert(n, 2);
    Ok(())
}

impl fmt::Display for TypeRef {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TypeRef::Prim(p) => f.write_str(p.name()),
            TypeRef::String(None) => f.write_str("string"),
            TypeRef::String(Some(n)) => write!(f, "string<={n}"),
            TypeRef::Msg(m) => f.write_str(m),
        }
    }
}
