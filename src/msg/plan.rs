//! Compiled layout of a message type for one wire format, and the bounds-checked cursor both
//! the full decoder and the extractor walk with.
//!
//! CDR (XCDR1): every primitive is aligned to its size relative to the start of the payload
//! after the 4-byte encapsulation header (strings and sequence counts to 4); this is what
//! rosbags does. ROS1: packed little-endian. Sizes of fixed-size regions depend only on the
//! start position modulo 8 under CDR, so they are stored as 8-entry tables.

use std::sync::Arc;

use super::parse::{Card, FieldDef, MsgDefs, Prim, TypeRef};
use super::{DecodeError, MsgError};

/// Wire format of the payloads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Wire {
    /// ROS 2 CDR (XCDR1) with a 4-byte encapsulation header (`00 00` BE or `00 01` LE).
    Cdr,
    /// ROS1 serialization: little-endian, packed.
    Ros1,
}

impl Wire {
    /// Maps an MCAP / rosbag2 message encoding (`cdr`, `ros1`) to a wire format.
    pub fn from_message_encoding(encoding: &str) -> Result<Wire, MsgError> {
        match encoding {
            "cdr" => Ok(Wire::Cdr),
            "ros1" => Ok(Wire::Ros1),
            other => Err(MsgError::Unsupported(format!(
                "unknown message encoding {other:?} (expected cdr or ros1)"
            ))),
        }
    }
}

/// Size of a fixed-size region by start position modulo 8.
pub(crate) type SizeTable = [u32; 8];

/// Element kind of a compiled field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Elem {
    Prim(Prim),
    Str,
    Struct(usize),
}

#[derive(Debug, Clone)]
pub(crate) struct FieldPlan {
    pub name: Arc<str>,
    pub elem: Elem,
    pub card: Card,
    /// Size table when the field is fixed-size.
    pub fixed: Option<SizeTable>,
}

#[derive(Debug, Clone)]
pub(crate) struct StructPlan {
    pub name: Arc<str>,
    pub fields: Vec<FieldPlan>,
    pub fixed: Option<SizeTable>,
    /// Minimum wire size in bytes (for count plausibility checks), at least 1.
    pub min_size: usize,
    /// Two integer fields `sec`/`secs` and `nanosec`/`nsecs`: a time or duration.
    pub is_time: bool,
}

/// A message type compiled for one wire format.
#[derive(Debug, Clone)]
pub(crate) struct Plan {
    pub wire: Wire,
    pub structs: Vec<StructPlan>,
    pub root: usize,
    pub root_name: Arc<str>,
}

fn prim_table(p: Prim, wire: Wire) -> SizeTable {
    let s = p.size() as u32;
    let mut t = [s; 8];
    if wire == Wire::Cdr {
        for (ph, e) in t.iter_mut().enumerate() {
            *e = (s - (ph as u32 % s)) % s + s;
        }
    }
    t
}

/// Table of `a` followed by `b`.
pub(crate) fn compose(a: &SizeTable, b: &SizeTable) -> SizeTable {
    let mut t = [0u32; 8];
    for ph in 0..8 {
        let mid = a[ph];
        t[ph] = mid.saturating_add(b[(ph + mid as usize) % 8]);
    }
    t
}

fn repeat(t: &SizeTable, n: u32) -> Option<SizeTable> {
    if n > 1 << 20 {
        return None;
    }
    let mut acc = [0u32; 8];
    for _ in 0..n {
        acc = compose(&acc, t);
        if acc.iter().any(|&v| v > u32::MAX / 2) {
            return None;
        }
    }
    Some(acc)
}

impl Plan {
    pub fn compile(defs: &MsgDefs, wire: Wire) -> Result<Plan, MsgError> {
        let mut plan = Plan {
            wire,
            structs: Vec::new(),
            root: 0,
            root_name: defs.root().into(),
        };
        let mut ids = std::collections::BTreeMap::new();
        plan.root = plan.add(defs, defs.root(), &mut ids)?;
        Ok(plan)
    }

    fn add(
        &mut self,
        defs: &MsgDefs,
        name: &str,
        ids: &mut std::collections::BTreeMap<String, usize>,
    ) -> Result<usize, MsgError> {
        if let Some(&id) = ids.get(name) {
            return Ok(id);
        }
        let def = defs.get(name).ok_or_else(|| MsgError::Unknown {
            msgtype: name.to_string(),
            needed_by: None,
        })?;
        let mut fields = Vec::with_capacity(def.fields.len());
        for f in &def.fields {
            let field = self.field_plan(defs, f, ids)?;
            fields.push(field);
        }
        if fields.is_empty() && self.wire == Wire::Cdr {
            // An empty ROS 2 message is serialized with one dummy byte (rosbags and rosidl
            // add `uint8 structure_needs_at_least_one_member`).
            fields.push(FieldPlan {
                name: "structure_needs_at_least_one_member".into(),
                elem: Elem::Prim(Prim::U8),
                card: Card::Scalar,
                fixed: Some(prim_table(Prim::U8, self.wire)),
            });
        }
        let fixed = fields.iter().try_fold([0u32; 8], |acc, f| {
            f.fixed.as_ref().map(|t| compose(&acc, t))
        });
        let min_size = self.min_size(&fields);
        let is_time = is_time(&fields);
        let id = self.structs.len();
        self.structs.push(StructPlan {
            name: name.into(),
            fields,
            fixed,
            min_size,
            is_time,
        });
        ids.insert(name.to_string(), id);
        Ok(id)
    }

    /// The plan of field `f` (compiling its message type first, if it has one).
    fn field_plan(
        &mut self,
        defs: &MsgDefs,
        f: &FieldDef,
        ids: &mut std::collections::BTreeMap<String, usize>,
    ) -> Result<FieldPlan, MsgError> {
        let elem = match &f.ty {
            TypeRef::Prim(p) => Elem::Prim(*p),
            TypeRef::String(_) => Elem::Str,
            TypeRef::Msg(m) => Elem::Struct(self.add(defs, m, ids)?),
        };
        let one = match elem {
            Elem::Prim(p) => Some(prim_table(p, self.wire)),
            Elem::Str => None,
            Elem::Struct(id) => self.structs[id].fixed,
        };
        let fixed = match f.card {
            Card::Scalar => one,
            Card::Fixed(n) => one.and_then(|t| repeat(&t, n)),
            Card::Seq(_) => None,
        };
        Ok(FieldPlan {
            name: f.name.as_str().into(),
            elem,
            card: f.card,
            fixed,
        })
    }

    /// The minimum wire size of a struct with `fields`, bytes (at least 1).
    fn min_size(&self, fields: &[FieldPlan]) -> usize {
        fields
            .iter()
            .map(|f| match (f.card, f.elem) {
                (Card::Seq(_), _) => 4,
                (Card::Fixed(0), _) => 0,
                (_, Elem::Prim(p)) => p.size(),
                (_, Elem::Str) => 4,
                (_, Elem::Struct(id)) => self.structs[id].min_size,
            })
            .sum::<usize>()
            .max(1)
    }
}

/// Whether `fields` are a time or duration: integers `sec`/`secs` and `nanosec`/`nsecs`.
fn is_time(fields: &[FieldPlan]) -> bool {
    fields.len() == 2
        && matches!(&*fields[0].name, "sec" | "secs")
        && matches!(&*fields[1].name, "nanosec" | "nsecs")
        && fields.iter().all(|f| {
            f.card == Card::Scalar
                && matches!(
                    f.elem,
                    Elem::Prim(Prim::I32 | Prim::U32 | Prim::I64 | Prim::U64)
                )
        })
}

/// Bounds-checked reader over one payload (CDR: the bytes after the encapsulation header).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Cursor<'a> {
    pub data: &'a [u8],
    pub pos: usize,
    pub le: bool,
    pub cdr: bool,
    /// Added to positions in error messages (4 for CDR: offsets are into the whole payload).
    pub base: usize,
}

/// A decode failure before the field path is known.
#[derive(Debug)]
pub(crate) struct RawErr {
    pub offset: usize,
    pub what: String,
    pub remaining: usize,
}

impl RawErr {
    pub fn into_decode(self, msgtype: &str, path: String) -> DecodeError {
        DecodeError {
            msgtype: msgtype.to_string(),
            path,
            offset: self.offset,
            what: self.what,
            remaining: self.remaining,
        }
    }
}

impl<'a> Cursor<'a> {
    /// Opens a payload: checks the CDR encapsulation header for [`Wire::Cdr`].
    pub fn open(data: &'a [u8], wire: Wire) -> Result<Cursor<'a>, RawErr> {
        match wire {
            Wire::Ros1 => Ok(Cursor {
                data,
                pos: 0,
                le: true,
                cdr: false,
                base: 0,
            }),
            Wire::Cdr => {
                if data.len() < 4 {
                    return Err(RawErr {
                        offset: 0,
                        what: format!(
                            "a 4-byte CDR encapsulation header, but the payload has {} bytes",
                            data.len()
                        ),
                        remaining: data.len(),
                    });
                }
                let le = match (data[0], data[1]) {
                    (0, 0) => false,
                    (0, 1) => true,
                    (0, 2) | (0, 3) => {
                        return Err(RawErr {
                            offset: 0,
                            what: "plain CDR encapsulation, found PL_CDR (parameter list); \
                                   not supported"
                                .into(),
                            remaining: data.len(),
                        })
                    }
                    (0, 6..=0x0b) => {
                        return Err(RawErr {
                            offset: 0,
                            what: format!(
                                "XCDR1 encapsulation (00 00 / 00 01), found XCDR2 \
                                 ({:02x} {:02x}); XCDR2 is not supported",
                                data[0], data[1]
                            ),
                            remaining: data.len(),
                        })
                    }
                    (a, b) => {
                        return Err(RawErr {
                            offset: 0,
                            what: format!(
                                "CDR encapsulation 00 00 (BE) or 00 01 (LE), found {a:02x} {b:02x}"
                            ),
                            remaining: data.len(),
                        })
                    }
                };
                Ok(Cursor {
                    data: &data[4..],
                    pos: 0,
                    le,
                    cdr: true,
                    base: 4,
                })
            }
        }
    }

    #[inline]
    pub fn remaining(&self) -> usize {
        self.data.len().saturating_sub(self.pos)
    }

    #[cold]
    pub fn err(&self, what: impl Into<String>) -> RawErr {
        RawErr {
            offset: self.pos + self.base,
            what: what.into(),
            remaining: self.remaining(),
        }
    }

    #[inline]
    pub fn align(&mut self, n: usize) {
        if self.cdr && n > 1 {
            self.pos = (self.pos + n - 1) & !(n - 1);
        }
    }

    #[inline]
    pub fn take(&mut self, n: usize) -> Result<&'a [u8], RawErr> {
        match self.pos.checked_add(n) {
            Some(end) if end <= self.data.len() => {
                let s = &self.data[self.pos..end];
                self.pos = end;
                Ok(s)
            }
            _ => Err(self.err(format!("{n} more bytes"))),
        }
    }

    #[inline]
    pub fn skip_to(&mut self, end: usize) -> Result<(), RawErr> {
        if end <= self.data.len() {
            self.pos = end;
            Ok(())
        } else {
            Err(self.err(format!("{} more bytes", end - self.pos)))
        }
    }

    #[inline]
    pub fn arr<const N: usize>(&mut self) -> Result<[u8; N], RawErr> {
        self.align(N);
        let s = self.take(N)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }

    #[inline]
    pub fn u32(&mut self) -> Result<u32, RawErr> {
        let a = self.arr::<4>()?;
        Ok(if self.le {
            u32::from_le_bytes(a)
        } else {
            u32::from_be_bytes(a)
        })
    }

    /// Reads a string's bytes (CDR: length includes the NUL, which must be present).
    #[inline]
    pub fn str_bytes(&mut self) -> Result<&'a [u8], RawErr> {
        self.align(4);
        let at = *self;
        let len = self.u32()? as usize;
        if self.cdr {
            if len == 0 {
                return Err(at.err("a CDR string length of at least 1 (for the NUL), found 0"));
            }
            if len > self.remaining() {
                return Err(at.err(format!(
                    "a string of {len} bytes, but only {} remain after its length",
                    self.remaining()
                )));
            }
            let s = self.take(len)?;
            if s[len - 1] != 0 {
                return Err(self.err("a NUL terminating the CDR string"));
            }
            Ok(&s[..len - 1])
        } else {
            if len > self.remaining() {
                return Err(at.err(format!(
                    "a string of {len} bytes, but only {} remain after its length",
                    self.remaining()
                )));
            }
            self.take(len)
        }
    }

    #[inline]
    pub fn str(&mut self) -> Result<&'a str, RawErr> {
        let at = self.pos;
        let b = self.str_bytes()?;
        std::str::from_utf8(b).map_err(|e| RawErr {
            offset: at + self.base,
            what: format!("valid UTF-8 in string: {e}"),
            remaining: self.remaining(),
        })
    }

    /// Reads a sequence count and checks that `count * min_elem` bytes can follow.
    #[inline]
    pub fn count(&mut self, min_elem: usize) -> Result<usize, RawErr> {
        self.align(4);
        let at = *self;
        let n = self.u32()? as usize;
        if n.saturating_mul(min_elem) > self.remaining() {
            return Err(at.err(format!(
                "a sequence count that fits the data, found {n} elements of at least \
                 {min_elem} bytes each but only {} bytes follow the count",
                self.remaining()
            )));
        }
        Ok(n)
    }

    /// Checks that a fixed array of `n` elements of at least `min_elem` bytes can fit.
    #[inline]
    pub fn fixed_count(&self, n: u32, min_elem: usize) -> Result<usize, RawErr> {
        let n = n as usize;
        if n.saturating_mul(min_elem) > self.remaining() {
            return Err(self.err(format!(
                "a fixed array of {n} elements of at least {min_elem} bytes, but only {} bytes remain",
                self.remaining()
            )));
        }
        Ok(n)
    }

    /// Advances over a fixed-size region with the given size table.
    #[inline]
    pub fn skip_fixed(&mut self, t: &SizeTable) -> Result<(), RawErr> {
        let n = if self.cdr { t[self.pos & 7] } else { t[0] } as usize;
        let end = self.pos + n;
        self.skip_to(end)
    }
}

/// Minimum wire size of one element (CDR strings need 5 bytes, ROS1 strings 4).
pub(crate) fn min_elem(plan: &Plan, elem: Elem) -> usize {
    match elem {
        Elem::Prim(p) => p.size(),
        Elem::Str => {
            if plan.wire == Wire::Cdr {
                5
            } else {
                4
            }
        }
        Elem::Struct(id) => plan.structs[id].min_size,
    }
}

impl Plan {
    /// Skips one element of `elem`.
    pub fn skip_elem(&self, cur: &mut Cursor<'_>, elem: Elem) -> Result<(), RawErr> {
        match elem {
            Elem::Prim(p) => {
                cur.align(p.size());
                cur.take(p.size()).map(|_| ())
            }
            Elem::Str => cur.str_bytes().map(|_| ()),
            Elem::Struct(id) => self.skip_struct(cur, id),
        }
    }

    pub fn skip_struct(&self, cur: &mut Cursor<'_>, id: usize) -> Result<(), RawErr> {
        let s = &self.structs[id];
        if let Some(t) = &s.fixed {
            return cur.skip_fixed(t);
        }
        for f in &s.fields {
            self.skip_field(cur, f)?;
        }
        Ok(())
    }

    pub fn skip_field(&self, cur: &mut Cursor<'_>, f: &FieldPlan) -> Result<(), RawErr> {
        if let Some(t) = &f.fixed {
            return cur.skip_fixed(t);
        }
        let n = match f.card {
            Card::Scalar => return self.skip_elem(cur, f.elem),
            Card::Fixed(n) => cur.fixed_count(n, min_elem(self, f.elem))?,
            Card::Seq(_) => cur.count(min_elem(self, f.elem))?,
        };
        if let Elem::Prim(p) = f.elem {
            if n > 0 {
                cur.align(p.size());
                let len = n * p.size();
                let end = cur.pos.saturating_add(len);
                cur.skip_to(end)?;
            }
            return Ok(());
        }
        for _ in 0..n {
            self.skip_elem(cur, f.elem)?;
        }
        Ok(())
    }
}
