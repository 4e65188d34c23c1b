//! Full decode of a payload to a [`Value`] tree, and flattening for export.

use std::sync::Arc;

use serde::ser::{SerializeMap, SerializeSeq};
use serde::{Serialize, Serializer};

use super::extract::{read_scalar, Scalar};
use super::parse::{Card, MsgDefs, Prim};
use super::plan::{min_elem, Cursor, Elem, Plan, RawErr, Wire};
use super::{DecodeError, MsgError};

/// A decoded value with its exact wire type.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// `bool`.
    Bool(bool),
    /// `int8` / `byte`.
    I8(i8),
    /// `uint8` / `char`.
    U8(u8),
    /// `int16`.
    I16(i16),
    /// `uint16`.
    U16(u16),
    /// `int32`.
    I32(i32),
    /// `uint32`.
    U32(u32),
    /// `int64`.
    I64(i64),
    /// `uint64`.
    U64(u64),
    /// `float32`.
    F32(f32),
    /// `float64`.
    F64(f64),
    /// `string` (UTF-8, checked).
    String(String),
    /// `uint8[]`, `uint8[N]`, `char[]`: raw bytes.
    Bytes(Vec<u8>),
    /// Any other array, elements in order.
    Array(Vec<Value>),
    /// A nested message: fields in definition order.
    Struct(Vec<(Arc<str>, Value)>),
}

impl Value {
    /// A field of a struct by name.
    pub fn get(&self, name: &str) -> Option<&Value> {
        match self {
            Value::Struct(f) => f.iter().find(|(n, _)| &**n == name).map(|(_, v)| v),
            _ => None,
        }
    }

    /// Numeric value as f64 (integers converted, possibly rounded), `None` for others.
    pub fn as_f64(&self) -> Option<f64> {
        Some(match *self {
            Value::Bool(b) => b as u8 as f64,
            Value::I8(v) => v as f64,
            Value::U8(v) => v as f64,
            Value::I16(v) => v as f64,
            Value::U16(v) => v as f64,
            Value::I32(v) => v as f64,
            Value::U32(v) => v as f64,
            Value::I64(v) => v as f64,
            Value::U64(v) => v as f64,
            Value::F32(v) => v as f64,
            Value::F64(v) => v,
            _ => return None,
        })
    }
}

/// JSON: numbers exact (floats shortest round-trip; NaN and ±inf become `null`, which JSON
/// cannot represent), bytes and arrays as arrays, structs as objects in field order.
impl Serialize for Value {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Value::Bool(v) => s.serialize_bool(*v),
            Value::I8(v) => s.serialize_i8(*v),
            Value::U8(v) => s.serialize_u8(*v),
            Value::I16(v) => s.serialize_i16(*v),
            Value::U16(v) => s.serialize_u16(*v),
            Value::I32(v) => s.serialize_i32(*v),
            Value::U32(v) => s.serialize_u32(*v),
            Value::I64(v) => s.serialize_i64(*v),
            Value::U64(v) => s.serialize_u64(*v),
            Value::F32(v) if v.is_finite() => s.serialize_f32(*v),
            Value::F64(v) if v.is_finite() => s.serialize_f64(*v),
            Value::F32(_) | Value::F64(_) => s.serialize_none(),
            Value::String(v) => s.serialize_str(v),
            Value::Bytes(b) => {
                let mut q = s.serialize_seq(Some(b.len()))?;
                for x in b {
                    q.serialize_element(x)?;
                }
                q.end()
            }
            Value::Array(a) => {
                let mut q = s.serialize_seq(Some(a.len()))?;
                for x in a {
                    q.serialize_element(x)?;
                }
                q.end()
            }
            Value::Struct(f) => {
                let mut m = s.serialize_map(Some(f.len()))?;
                for (k, v) in f {
                    m.serialize_entry(&**k, v)?;
                }
                m.end()
            }
        }
    }
}

/// Flattens a value to leaf columns named by path: `angular_velocity.z`, `position[0]`,
/// `transforms[0].header.frame_id`, `header.stamp.sec` / `.nanosec` (ROS1 `time` too, as
/// rosbags names them). Bytes give one `U8` column per element.
pub fn flatten(v: &Value) -> Vec<(String, Value)> {
    let mut out = Vec::new();
    flatten_into(v, &mut String::new(), &mut out);
    out
}

fn flatten_into(v: &Value, prefix: &mut String, out: &mut Vec<(String, Value)>) {
    let len = prefix.len();
    match v {
        Value::Struct(fields) => {
            for (k, x) in fields {
                if !prefix.is_empty() {
                    prefix.push('.');
                }
                prefix.push_str(k);
                flatten_into(x, prefix, out);
                prefix.truncate(len);
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                prefix.push_str(&format!("[{i}]"));
                flatten_into(x, prefix, out);
                prefix.truncate(len);
            }
        }
        Value::Bytes(b) => {
            for (i, x) in b.iter().enumerate() {
                out.push((format!("{prefix}[{i}]"), Value::U8(*x)));
            }
        }
        leaf => out.push((prefix.clone(), leaf.clone())),
    }
}

/// Full decoder for one message type and wire format (the plan is compiled once).
#[derive(Debug, Clone)]
pub struct Decoder {
    plan: Plan,
}

/// Field path segment, recorded only while an error unwinds.
enum Seg<'p> {
    Field(&'p str),
    Index(usize),
}

fn push_seg(e: (RawErr, Vec<String>), seg: Seg<'_>) -> (RawErr, Vec<String>) {
    let (r, mut p) = e;
    p.push(match seg {
        Seg::Field(n) => format!(".{n}"),
        Seg::Index(i) => format!("[{i}]"),
    });
    (r, p)
}

type DResult<T> = Result<T, (RawErr, Vec<String>)>;

fn raw<T>(r: Result<T, RawErr>) -> DResult<T> {
    r.map_err(|e| (e, Vec::new()))
}

pub(crate) fn path_string(mut segs: Vec<String>) -> String {
    segs.reverse();
    let s: String = segs.concat();
    s.strip_prefix('.').map(str::to_string).unwrap_or(s)
}

impl Decoder {
    /// Compiles the decode plan of `defs`' root type for `wire`.
    pub fn new(defs: &MsgDefs, wire: Wire) -> Result<Decoder, MsgError> {
        Ok(Decoder {
            plan: Plan::compile(defs, wire)?,
        })
    }

    /// Wire format.
    pub fn wire(&self) -> Wire {
        self.plan.wire
    }

    /// Decodes a whole payload. Like rosbags, CDR payloads may carry at most 3 trailing
    /// padding bytes and ROS1 payloads none.
    pub fn decode(&self, data: &[u8]) -> Result<Value, DecodeError> {
        let name = &*self.plan.root_name;
        let mut cur =
            Cursor::open(data, self.plan.wire).map_err(|e| e.into_decode(name, String::new()))?;
        let v = self
            .read_struct(&mut cur, self.plan.root)
            .map_err(|(e, p)| e.into_decode(name, path_string(p)))?;
        let trailing = cur.remaining();
        let allowed = if self.plan.wire == Wire::Cdr { 3 } else { 0 };
        if trailing > allowed {
            return Err(cur
                .err(format!(
                    "end of message, but {trailing} bytes remain (definition does not match the data?)"
                ))
                .into_decode(name, String::new()));
        }
        Ok(v)
    }

    fn read_struct(&self, cur: &mut Cursor<'_>, id: usize) -> DResult<Value> {
        let s = &self.plan.structs[id];
        let mut out = Vec::with_capacity(s.fields.len());
        for f in &s.fields {
            let v = self
                .read_field(cur, f.elem, f.card)
                .map_err(|e| push_seg(e, Seg::Field(&f.name)))?;
            out.push((f.name.clone(), v));
        }
        Ok(Value::Struct(out))
    }

    fn read_field(&self, cur: &mut Cursor<'_>, elem: Elem, card: Card) -> DResult<Value> {
        let n = match card {
            Card::Scalar => return self.read_elem(cur, elem),
            Card::Fixed(n) => raw(cur.fixed_count(n, min_elem(&self.plan, elem)))?,
            Card::Seq(_) => raw(cur.count(min_elem(&self.plan, elem)))?,
        };
        if let Elem::Prim(Prim::U8) = elem {
            let b = raw(cur.take(n))?;
            return Ok(Value::Bytes(b.to_vec()));
        }
        if let Elem::Prim(p) = elem {
            if n > 0 {
                cur.align(p.size());
            }
            // Bounds check of the whole run before allocating.
            if n * p.size() > cur.remaining() {
                return Err((
                    cur.err(format!("{n} elements of {} bytes", p.size())),
                    Vec::new(),
                ));
            }
        }
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            out.push(
                self.read_elem(cur, elem)
                    .map_err(|e| push_seg(e, Seg::Index(i)))?,
            );
        }
        Ok(Value::Array(out))
    }

    fn read_elem(&self, cur: &mut Cursor<'_>, elem: Elem) -> DResult<Value> {
        match elem {
            Elem::Prim(p) => raw(read_prim(cur, p)),
            Elem::Str => Ok(Value::String(raw(cur.str())?.to_string())),
            Elem::Struct(id) => self.read_struct(cur, id),
        }
    }
}

/// A payload's leaves in [`flatten`] order, and its shape (see [`Decoder::leaves`]).
#[derive(Debug, Default, Clone)]
pub struct Leaves<'a> {
    /// Leaf values: integers widened (`I64`, `U64`), `float32` exactly as `F64`, strings
    /// borrowed from the payload; one `U64` per byte of a byte array.
    pub values: Vec<Scalar<'a>>,
    /// The element count of every sequence met, in traversal order.
    pub shape: Vec<u32>,
}

impl<'a> Leaves<'a> {
    /// Empties both buffers, keeping their memory, for a payload of another lifetime.
    pub fn recycle<'b>(mut self) -> Leaves<'b> {
        self.values.clear();
        self.shape.clear();
        // Same layout, no element alive: reuse the allocations.
        Leaves {
            values: self.values.into_iter().map(|_| Scalar::Missing).collect(),
            shape: self.shape,
        }
    }
}

/// Where [`Decoder::leaves_into`] puts a payload's leaves, in order.
pub trait LeafSink<'a> {
    /// The next leaf.
    fn leaf(&mut self, v: Scalar<'a>);
    /// The elements of a primitive array: `bytes` is exactly their run, in the payload's
    /// byte order (`le`).
    fn prims(&mut self, bytes: &[u8], p: Prim, le: bool) {
        for_each_prim(bytes, p, le, |x| self.leaf(x));
    }
    /// A sequence of `n` elements begins (the shape).
    fn sequence(&mut self, n: u32);
}

impl<'a> LeafSink<'a> for Leaves<'a> {
    #[inline]
    fn leaf(&mut self, v: Scalar<'a>) {
        self.values.push(v);
    }
    #[inline]
    fn prims(&mut self, bytes: &[u8], p: Prim, le: bool) {
        push_prims(bytes, p, le, &mut self.values);
    }
    #[inline]
    fn sequence(&mut self, n: u32) {
        self.shape.push(n);
    }
}

impl Decoder {
    /// Decodes a payload into its leaves, in the order and with the values of [`flatten`] of
    /// [`Decoder::decode`] (as [`Scalar`]s), without building the tree: no allocation beyond
    /// the growth of `out`'s buffers, which are cleared first. `out.shape` receives every
    /// sequence's element count; payloads of one type with the same shape have the same leaf
    /// names, [`Decoder::leaf_names`]. A payload [`Decoder::decode`] refuses is refused with
    /// the same error.
    pub fn leaves<'a>(&self, data: &'a [u8], out: &mut Leaves<'a>) -> Result<(), DecodeError> {
        out.values.clear();
        out.shape.clear();
        self.leaves_into(data, out)
    }

    /// [`Decoder::leaves`] into any [`LeafSink`] (which holds a partial payload when this
    /// fails).
    pub fn leaves_into<'a, S: LeafSink<'a>>(
        &self,
        data: &'a [u8],
        out: &mut S,
    ) -> Result<(), DecodeError> {
        let ok = Cursor::open(data, self.plan.wire).ok().and_then(|mut cur| {
            self.leaves_struct(&mut cur, self.plan.root, out).ok()?;
            let allowed = if self.plan.wire == Wire::Cdr { 3 } else { 0 };
            (cur.remaining() <= allowed).then_some(())
        });
        match ok {
            Some(()) => Ok(()),
            // Rare: the full decoder finds the same fault and names its field path.
            None => Err(self.decode(data).err().unwrap_or_else(|| DecodeError {
                msgtype: self.plan.root_name.to_string(),
                path: String::new(),
                offset: 0,
                what: "a payload both decoders accept (internal inconsistency)".into(),
                remaining: data.len(),
            })),
        }
    }

    fn leaves_struct<'a, S: LeafSink<'a>>(
        &self,
        cur: &mut Cursor<'a>,
        id: usize,
        out: &mut S,
    ) -> Result<(), RawErr> {
        for f in &self.plan.structs[id].fields {
            let n = match f.card {
                Card::Scalar => {
                    self.leaves_elem(cur, f.elem, out)?;
                    continue;
                }
                Card::Fixed(n) => cur.fixed_count(n, min_elem(&self.plan, f.elem))?,
                Card::Seq(_) => {
                    let n = cur.count(min_elem(&self.plan, f.elem))?;
                    out.sequence(n as u32);
                    n
                }
            };
            if let Elem::Prim(p) = f.elem {
                if n > 0 {
                    cur.align(p.size());
                }
                let bytes = cur.take(n * p.size())?;
                out.prims(bytes, p, cur.le);
            } else {
                for _ in 0..n {
                    self.leaves_elem(cur, f.elem, out)?;
                }
            }
        }
        Ok(())
    }

    #[inline]
    fn leaves_elem<'a, S: LeafSink<'a>>(
        &self,
        cur: &mut Cursor<'a>,
        elem: Elem,
        out: &mut S,
    ) -> Result<(), RawErr> {
        match elem {
            Elem::Prim(p) => out.leaf(read_scalar(cur, p)?),
            Elem::Str => out.leaf(Scalar::Str(cur.str()?)),
            Elem::Struct(id) => self.leaves_struct(cur, id, out)?,
        }
        Ok(())
    }

    /// The leaf names ([`flatten`]'s column names) of payloads with `shape`; `None` when the
    /// shape does not fit the type (too few or too many counts).
    pub fn leaf_names(&self, shape: &[u32]) -> Option<Vec<String>> {
        let mut names = Vec::new();
        let mut rest = shape;
        self.names_struct(self.plan.root, &mut String::new(), &mut rest, &mut names)?;
        rest.is_empty().then_some(names)
    }

    fn names_struct(
        &self,
        id: usize,
        prefix: &mut String,
        shape: &mut &[u32],
        out: &mut Vec<String>,
    ) -> Option<()> {
        for f in &self.plan.structs[id].fields {
            let len = prefix.len();
            if !prefix.is_empty() {
                prefix.push('.');
            }
            prefix.push_str(&f.name);
            match f.card {
                Card::Scalar => self.names_elem(f.elem, prefix, shape, out)?,
                card => {
                    let n = match card {
                        Card::Fixed(n) => n,
                        _ => {
                            let (&n, tail) = shape.split_first()?;
                            *shape = tail;
                            n
                        }
                    };
                    for i in 0..n {
                        let l = prefix.len();
                        prefix.push('[');
                        prefix.push_str(&i.to_string());
                        prefix.push(']');
                        self.names_elem(f.elem, prefix, shape, out)?;
                        prefix.truncate(l);
                    }
                }
            }
            prefix.truncate(len);
        }
        Some(())
    }

    fn names_elem(
        &self,
        elem: Elem,
        prefix: &mut String,
        shape: &mut &[u32],
        out: &mut Vec<String>,
    ) -> Option<()> {
        match elem {
            Elem::Prim(_) | Elem::Str => out.push(prefix.clone()),
            Elem::Struct(id) => self.names_struct(id, prefix, shape, out)?,
        }
        Some(())
    }
}

/// Calls `f` with every element of a primitive array (`bytes` is exactly their run).
#[inline]
pub fn for_each_prim<'a>(bytes: &[u8], p: Prim, le: bool, mut f: impl FnMut(Scalar<'a>)) {
    macro_rules! each {
        ($t:ty, $n:literal, $v:expr) => {
            bytes.chunks_exact($n).for_each(|c| {
                let a: [u8; $n] = c.try_into().expect("chunks_exact");
                let x = if le {
                    <$t>::from_le_bytes(a)
                } else {
                    <$t>::from_be_bytes(a)
                };
                f($v(x))
            })
        };
    }
    match p {
        Prim::Bool => bytes.iter().for_each(|&b| f(Scalar::Bool(b != 0))),
        Prim::I8 => bytes.iter().for_each(|&b| f(Scalar::I64(b as i8 as i64))),
        Prim::U8 => bytes.iter().for_each(|&b| f(Scalar::U64(b as u64))),
        Prim::I16 => each!(i16, 2, |x| Scalar::I64(x as i64)),
        Prim::U16 => each!(u16, 2, |x| Scalar::U64(x as u64)),
        Prim::I32 => each!(i32, 4, |x| Scalar::I64(x as i64)),
        Prim::U32 => each!(u32, 4, |x| Scalar::U64(x as u64)),
        Prim::I64 => each!(i64, 8, Scalar::I64),
        Prim::U64 => each!(u64, 8, Scalar::U64),
        Prim::F32 => each!(f32, 4, |x| Scalar::F64(x as f64)),
        Prim::F64 => each!(f64, 8, Scalar::F64),
    }
}

/// The elements of a primitive array (`bytes` is exactly their run) as scalars.
pub(crate) fn push_prims<'a>(bytes: &[u8], p: Prim, le: bool, out: &mut Vec<Scalar<'a>>) {
    out.reserve(bytes.len() / p.size());
    for_each_prim(bytes, p, le, |x| out.push(x));
}

pub(crate) fn read_prim(cur: &mut Cursor<'_>, p: Prim) -> Result<Value, RawErr> {
    macro_rules! num {
        ($t:ty, $n:literal, $v:ident) => {{
            let a = cur.arr::<$n>()?;
            Value::$v(if cur.le {
                <$t>::from_le_bytes(a)
            } else {
                <$t>::from_be_bytes(a)
            })
        }};
    }
    Ok(match p {
        Prim::Bool => Value::Bool(cur.arr::<1>()?[0] != 0),
        Prim::I8 => Value::I8(cur.arr::<1>()?[0] as i8),
        Prim::U8 => Value::U8(cur.arr::<1>()?[0]),
        Prim::I16 => num!(i16, 2, I16),
        Prim::U16 => num!(u16, 2, U16),
        Prim::I32 => num!(i32, 4, I32),
        Prim::U32 => num!(u32, 4, U32),
        Prim::I64 => num!(i64, 8, I64),
        Prim::U64 => num!(u64, 8, U64),
        Prim::F32 => num!(f32, 4, F32),
        Prim::F64 => num!(f64, 8, F64),
    })
}
