//! Field-path extraction: decodes only requested paths and skips the rest of the message,
//! without heap allocation per message.
//!
//! Path syntax: segments separated by `.`; a segment is a field name, optionally indexed by
//! position (`position[1]`) or by key (`position[name=wheel_left_joint]`: the index of the
//! first element equal to `wheel_left_joint` in the sibling string array `name` of the same
//! message). A path must end at a primitive, a string, or a time/duration (which yields
//! nanoseconds as `I64`), e.g. `header.stamp`, `angular_velocity.z`,
//! `transforms[0].header.frame_id`.

use std::collections::BTreeMap;
use std::fmt;
use std::str::FromStr;

use super::decode::path_string;
use super::parse::{Card, MsgDefs, Prim};
use super::plan::{compose, min_elem, Cursor, Elem, Plan, RawErr, SizeTable, Wire};
use super::{DecodeError, MsgError};

/// Index of an array segment.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Index {
    /// `[N]`.
    Pos(u32),
    /// `[field=value]`: position of `value` in the sibling string array `field`.
    Key {
        /// Sibling string array (e.g. `name`).
        field: String,
        /// Value to look for.
        value: String,
    },
}

/// One segment of a [`FieldPath`].
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Segment {
    /// Field name.
    pub name: String,
    /// Array index, if any.
    pub index: Option<Index>,
}

/// A parsed field path such as `pose.pose.position.x` or `position[name=wheel_left_joint]`.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct FieldPath {
    text: String,
    segs: Vec<Segment>,
}

impl FieldPath {
    /// Parses a path; see the module docs for the syntax.
    pub fn parse(text: &str) -> Result<FieldPath, MsgError> {
        let bad = |what: String| MsgError::Path {
            msgtype: String::new(),
            path: text.to_string(),
            what,
        };
        let mut segs = Vec::new();
        let mut rest = text.trim();
        if rest.is_empty() {
            return Err(bad("empty path".into()));
        }
        loop {
            let end = rest.find(['.', '[']).unwrap_or(rest.len());
            let name = &rest[..end];
            if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
                return Err(bad(format!("bad field name {name:?}")));
            }
            rest = &rest[end..];
            let mut index = None;
            if let Some(r) = rest.strip_prefix('[') {
                let close = r.find(']').ok_or_else(|| bad("missing ']'".into()))?;
                let inner = &r[..close];
                index = Some(if let Some((f, v)) = inner.split_once('=') {
                    let f = f.trim();
                    if f.is_empty() {
                        return Err(bad(format!("bad key index [{inner}]")));
                    }
                    Index::Key {
                        field: f.to_string(),
                        value: v.trim().to_string(),
                    }
                } else {
                    Index::Pos(inner.trim().parse().map_err(|_| {
                        bad(format!(
                            "bad index [{inner}] (expected [N] or [field=value])"
                        ))
                    })?)
                });
                rest = &r[close + 1..];
            }
            segs.push(Segment {
                name: name.to_string(),
                index,
            });
            if rest.is_empty() {
                break;
            }
            rest = rest
                .strip_prefix('.')
                .ok_or_else(|| bad(format!("expected '.' before {rest:?}")))?;
        }
        Ok(FieldPath {
            text: text.trim().to_string(),
            segs,
        })
    }

    /// The path as written.
    pub fn as_str(&self) -> &str {
        &self.text
    }

    /// Its segments.
    pub fn segments(&self) -> &[Segment] {
        &self.segs
    }
}

impl FromStr for FieldPath {
    type Err = MsgError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        FieldPath::parse(s)
    }
}

impl fmt::Display for FieldPath {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.text)
    }
}

/// An extracted value. Signed integers widen to `I64`, unsigned to `U64`, `float32` to `F64`
/// (exactly), times/durations to nanoseconds (`I64`); strings borrow from the payload.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Scalar<'a> {
    /// Index out of range or key not found in this message.
    #[default]
    Missing,
    /// `bool`.
    Bool(bool),
    /// Signed integer, or time/duration in ns.
    I64(i64),
    /// Unsigned integer.
    U64(u64),
    /// Float.
    F64(f64),
    /// String.
    Str(&'a str),
}

impl Scalar<'_> {
    /// Numeric value as f64 (`None` for strings and missing values).
    pub fn as_f64(&self) -> Option<f64> {
        match *self {
            Scalar::Bool(b) => Some(b as u8 as f64),
            Scalar::I64(v) => Some(v as f64),
            Scalar::U64(v) => Some(v as f64),
            Scalar::F64(v) => Some(v),
            Scalar::Missing | Scalar::Str(_) => None,
        }
    }
}

/// `header.stamp` when the root type has a `header` field of type `std_msgs/Header`.
pub fn header_stamp_path(defs: &MsgDefs) -> Option<FieldPath> {
    defs.has_header()
        .then(|| FieldPath::parse("header.stamp").ok())
        .flatten()
}

#[derive(Debug, Clone, Copy)]
enum Leaf {
    Prim(Prim),
    Str,
    Time(Prim, Prim),
}

#[derive(Debug, Clone)]
enum ElemNeed {
    Leaf(Leaf, Vec<usize>),
    Sub(Box<Sel>),
}

#[derive(Debug, Clone)]
enum Need {
    Scalar(ElemNeed),
    At(u32, ElemNeed),
}

#[derive(Debug, Clone)]
enum Skip {
    Fixed(SizeTable),
    Field(usize),
}

#[derive(Debug, Clone)]
struct Item {
    field: usize,
    pre: Vec<Skip>,
    record: Option<usize>,
    needs: Vec<Need>,
}

#[derive(Debug, Clone)]
struct Keyed {
    key_field: usize,
    key_rec: usize,
    value_rec: usize,
    value_field: usize,
    key: Box<str>,
    then: ElemNeed,
}

#[derive(Debug, Clone)]
struct Sel {
    sid: usize,
    items: Vec<Item>,
    tail: Vec<Skip>,
    keyed: Vec<Keyed>,
}

const MAX_RECORDS: usize = 8;

/// Extracts selected field paths from payloads of one type and wire format.
#[derive(Debug, Clone)]
pub struct Extractor {
    plan: Plan,
    root: Sel,
    paths: Vec<FieldPath>,
}

fn skips(plan: &Plan, sid: usize, from: usize, to: usize) -> Vec<Skip> {
    let mut out = Vec::new();
    let fields = &plan.structs[sid].fields;
    for (i, f) in fields.iter().enumerate().take(to).skip(from) {
        match (&f.fixed, out.last_mut()) {
            (Some(t), Some(Skip::Fixed(acc))) => *acc = compose(acc, t),
            (Some(t), _) => out.push(Skip::Fixed(*t)),
            (None, _) => out.push(Skip::Field(i)),
        }
    }
    out
}

type Req<'p> = (usize, &'p [Segment]);

impl Extractor {
    /// Compiles an extractor for `paths` (output slot `i` is `paths[i]`).
    pub fn compile(defs: &MsgDefs, wire: Wire, paths: &[FieldPath]) -> Result<Extractor, MsgError> {
        let plan = Plan::compile(defs, wire)?;
        let reqs: Vec<Req<'_>> = paths
            .iter()
            .enumerate()
            .map(|(i, p)| (i, p.segments()))
            .collect();
        let root = compile_sel(&plan, plan.root, &reqs).map_err(|(slot, what)| MsgError::Path {
            msgtype: defs.root().to_string(),
            path: paths[slot].as_str().to_string(),
            what,
        })?;
        Ok(Extractor {
            plan,
            root,
            paths: paths.to_vec(),
        })
    }

    /// The compiled paths, in slot order.
    pub fn paths(&self) -> &[FieldPath] {
        &self.paths
    }

    /// Extracts all paths of one payload into `out` (at least `paths().len()` long).
    /// Indices out of range and keys not found give [`Scalar::Missing`].
    pub fn extract<'a>(&self, data: &'a [u8], out: &mut [Scalar<'a>]) -> Result<(), DecodeError> {
        let name = &*self.plan.root_name;
        if out.len() < self.paths.len() {
            return Err(DecodeError {
                msgtype: name.to_string(),
                path: String::new(),
                offset: 0,
                what: format!("an output buffer of {} slots", self.paths.len()),
                remaining: data.len(),
            });
        }
        for o in out.iter_mut() {
            *o = Scalar::Missing;
        }
        let mut cur =
            Cursor::open(data, self.plan.wire).map_err(|e| e.into_decode(name, String::new()))?;
        self.walk(&mut cur, &self.root, false, out)
            .map_err(|(e, p)| e.into_decode(name, path_string(p)))
    }

    fn walk<'a>(
        &self,
        cur: &mut Cursor<'a>,
        sel: &Sel,
        need_end: bool,
        out: &mut [Scalar<'a>],
    ) -> Result<(), (RawErr, Vec<String>)> {
        let s = &self.plan.structs[sel.sid];
        let mut recs = [0usize; MAX_RECORDS];
        let n = sel.items.len();
        for (k, item) in sel.items.iter().enumerate() {
            let f = &s.fields[item.field];
            let wrap = |e: RawErr| (e, vec![format!(".{}", f.name)]);
            let pre = |e: (RawErr, Vec<String>)| {
                let (r, mut p) = e;
                p.push(format!(".{}", f.name));
                (r, p)
            };
            self.skip_run(cur, sel.sid, &item.pre)?;
            let start = *cur;
            if let Some(r) = item.record {
                recs[r] = cur.pos;
            }
            let more = need_end || k + 1 < n;
            let mut at_end = false;
            for need in &item.needs {
                *cur = start;
                match need {
                    Need::Scalar(en) => {
                        self.elem_need(cur, f.elem, en, more, out).map_err(pre)?;
                        at_end = true;
                    }
                    Need::At(i, en) => {
                        self.at(cur, f.elem, f.card, *i as usize, en, out)
                            .map_err(pre)?;
                        at_end = false;
                    }
                }
            }
            if more && !at_end {
                *cur = start;
                self.plan.skip_field(cur, f).map_err(wrap)?;
            }
        }
        for kn in &sel.keyed {
            let mut kc = *cur;
            kc.pos = recs[kn.key_rec];
            let f = &s.fields[kn.value_field];
            let pre = |e: (RawErr, Vec<String>)| {
                let (r, mut p) = e;
                p.push(format!(".{}", f.name));
                (r, p)
            };
            let found = find_key(&mut kc, &kn.key)
                .map_err(|e| (e, vec![format!(".{}", s.fields[kn.key_field].name)]))?;
            if let Some(i) = found {
                kc.pos = recs[kn.value_rec];
                self.at(&mut kc, f.elem, f.card, i, &kn.then, out)
                    .map_err(pre)?;
            }
        }
        if need_end {
            self.skip_run(cur, sel.sid, &sel.tail)?;
        }
        Ok(())
    }

    #[inline]
    fn skip_run(
        &self,
        cur: &mut Cursor<'_>,
        sid: usize,
        run: &[Skip],
    ) -> Result<(), (RawErr, Vec<String>)> {
        for sk in run {
            match sk {
                Skip::Fixed(t) => cur.skip_fixed(t).map_err(|e| (e, Vec::new()))?,
                Skip::Field(i) => {
                    let f = &self.plan.structs[sid].fields[*i];
                    self.plan
                        .skip_field(cur, f)
                        .map_err(|e| (e, vec![format!(".{}", f.name)]))?
                }
            }
        }
        Ok(())
    }

    /// Array element `i` of a field (Missing when out of range).
    fn at<'a>(
        &self,
        cur: &mut Cursor<'a>,
        elem: Elem,
        card: Card,
        i: usize,
        en: &ElemNeed,
        out: &mut [Scalar<'a>],
    ) -> Result<(), (RawErr, Vec<String>)> {
        let raw = |e: RawErr| (e, Vec::new());
        let n = match card {
            Card::Fixed(n) => n as usize,
            Card::Seq(_) => cur.count(min_elem(&self.plan, elem)).map_err(raw)?,
            Card::Scalar => return Ok(()),
        };
        if i >= n {
            return Ok(());
        }
        match elem {
            Elem::Prim(p) => {
                cur.align(p.size());
                let end = cur.pos.saturating_add(i * p.size());
                cur.skip_to(end).map_err(raw)?;
            }
            _ => {
                for _ in 0..i {
                    self.plan.skip_elem(cur, elem).map_err(raw)?;
                }
            }
        }
        self.elem_need(cur, elem, en, false, out)
            .map_err(|(r, mut p)| {
                p.push(format!("[{i}]"));
                (r, p)
            })
    }

    #[inline]
    fn elem_need<'a>(
        &self,
        cur: &mut Cursor<'a>,
        elem: Elem,
        en: &ElemNeed,
        need_end: bool,
        out: &mut [Scalar<'a>],
    ) -> Result<(), (RawErr, Vec<String>)> {
        match en {
            ElemNeed::Leaf(leaf, slots) => {
                let v = read_leaf(cur, *leaf).map_err(|e| (e, Vec::new()))?;
                for &s in slots {
                    out[s] = v;
                }
                Ok(())
            }
            ElemNeed::Sub(sel) => {
                debug_assert!(matches!(elem, Elem::Struct(_)));
                self.walk(cur, sel, need_end, out)
            }
        }
    }
}

fn find_key(cur: &mut Cursor<'_>, key: &str) -> Result<Option<usize>, RawErr> {
    let min = if cur.cdr { 5 } else { 4 };
    let n = cur.count(min)?;
    for i in 0..n {
        if cur.str_bytes()? == key.as_bytes() {
            return Ok(Some(i));
        }
    }
    Ok(None)
}

#[inline]
fn read_int(cur: &mut Cursor<'_>, p: Prim) -> Result<i64, RawErr> {
    Ok(match read_leaf(cur, Leaf::Prim(p))? {
        Scalar::I64(v) => v,
        Scalar::U64(v) => v as i64,
        _ => 0,
    })
}

#[inline]
fn read_leaf<'a>(cur: &mut Cursor<'a>, leaf: Leaf) -> Result<Scalar<'a>, RawErr> {
    Ok(match leaf {
        Leaf::Prim(p) => read_scalar(cur, p)?,
        Leaf::Str => Scalar::Str(cur.str()?),
        Leaf::Time(a, b) => {
            let sec = read_int(cur, a)?;
            let nsec = read_int(cur, b)?;
            Scalar::I64(sec.wrapping_mul(1_000_000_000).wrapping_add(nsec))
        }
    })
}

/// One primitive as a [`Scalar`]: signed integers widened to `I64`, unsigned to `U64`,
/// `float32` exactly to `F64`.
#[inline]
pub(crate) fn read_scalar<'a>(cur: &mut Cursor<'a>, p: Prim) -> Result<Scalar<'a>, RawErr> {
    macro_rules! num {
        ($t:ty, $n:literal) => {{
            let a = cur.arr::<$n>()?;
            if cur.le {
                <$t>::from_le_bytes(a)
            } else {
                <$t>::from_be_bytes(a)
            }
        }};
    }
    Ok(match p {
        Prim::Bool => Scalar::Bool(cur.arr::<1>()?[0] != 0),
        Prim::I8 => Scalar::I64(cur.arr::<1>()?[0] as i8 as i64),
        Prim::U8 => Scalar::U64(cur.arr::<1>()?[0] as u64),
        Prim::I16 => Scalar::I64(num!(i16, 2) as i64),
        Prim::U16 => Scalar::U64(num!(u16, 2) as u64),
        Prim::I32 => Scalar::I64(num!(i32, 4) as i64),
        Prim::U32 => Scalar::U64(num!(u32, 4) as u64),
        Prim::I64 => Scalar::I64(num!(i64, 8)),
        Prim::U64 => Scalar::U64(num!(u64, 8)),
        Prim::F32 => Scalar::F64(num!(f32, 4) as f64),
        Prim::F64 => Scalar::F64(num!(f64, 8)),
    })
}

type CErr = (usize, String);

fn leaf_of(plan: &Plan, elem: Elem) -> Option<Leaf> {
    match elem {
        Elem::Prim(p) => Some(Leaf::Prim(p)),
        Elem::Str => Some(Leaf::Str),
        Elem::Struct(id) if plan.structs[id].is_time => {
            let f = &plan.structs[id].fields;
            match (f[0].elem, f[1].elem) {
                (Elem::Prim(a), Elem::Prim(b)) => Some(Leaf::Time(a, b)),
                _ => None,
            }
        }
        Elem::Struct(_) => None,
    }
}

fn field_list(plan: &Plan, sid: usize) -> String {
    plan.structs[sid]
        .fields
        .iter()
        .map(|f| &*f.name)
        .collect::<Vec<_>>()
        .join(", ")
}

fn elem_need(plan: &Plan, elem: Elem, reqs: &[Req<'_>], what: &str) -> Result<ElemNeed, CErr> {
    // Either all requests end here (leaf) or all continue into a struct.
    let leaf_slots: Vec<usize> = reqs
        .iter()
        .filter(|r| r.1.is_empty())
        .map(|r| r.0)
        .collect();
    let deeper: Vec<Req<'_>> = reqs.iter().filter(|r| !r.1.is_empty()).copied().collect();
    if !leaf_slots.is_empty() {
        let Some(leaf) = leaf_of(plan, elem) else {
            let Elem::Struct(id) = elem else {
                unreachable!("primitives and strings are leaves")
            };
            return Err((
                leaf_slots[0],
                format!(
                    "{what} is a {} message, not a value; add one of its fields: {}",
                    plan.structs[id].name,
                    field_list(plan, id)
                ),
            ));
        };
        if let Some(d) = deeper.first() {
            return Err((d.0, format!("{what} is a value, it has no fields")));
        }
        return Ok(ElemNeed::Leaf(leaf, leaf_slots));
    }
    match elem {
        Elem::Struct(id) => Ok(ElemNeed::Sub(Box::new(compile_sel(plan, id, &deeper)?))),
        _ => Err((deeper[0].0, format!("{what} is a value, it has no fields"))),
    }
}

fn compile_sel(plan: &Plan, sid: usize, reqs: &[Req<'_>]) -> Result<Sel, CErr> {
    let s = &plan.structs[sid];
    let by_field = group_by_field(plan, sid, reqs)?;
    let (record, keyed, mut needs) = field_needs(plan, sid, &by_field)?;
    let mut fields: Vec<usize> = needs.keys().chain(record.keys()).copied().collect();
    fields.sort_unstable();
    fields.dedup();
    let mut items = Vec::new();
    let mut prev = 0;
    for fi in fields {
        items.push(Item {
            field: fi,
            pre: skips(plan, sid, prev, fi),
            record: record.get(&fi).copied(),
            needs: needs.remove(&fi).unwrap_or_default(),
        });
        prev = fi + 1;
    }
    Ok(Sel {
        sid,
        items,
        tail: skips(plan, sid, prev, s.fields.len()),
        keyed,
    })
}

/// The requests of one field grouped by index (none, a position or a key), each with the
/// rest of its path.
type Groups<'p> = Vec<(Option<Index>, Vec<Req<'p>>)>;

/// The requests on struct `sid` by field index, each field's grouped by index.
fn group_by_field<'p>(
    plan: &Plan,
    sid: usize,
    reqs: &[Req<'p>],
) -> Result<BTreeMap<usize, Groups<'p>>, CErr> {
    let mut by_field: BTreeMap<usize, Groups<'_>> = Default::default();
    for &(slot, segs) in reqs {
        let seg = &segs[0];
        let fi = check_segment(plan, sid, slot, seg)?;
        let groups = by_field.entry(fi).or_default();
        match groups.iter_mut().find(|g| g.0 == seg.index) {
            Some(g) => g.1.push((slot, &segs[1..])),
            None => groups.push((seg.index.clone(), vec![(slot, &segs[1..])])),
        }
    }
    Ok(by_field)
}

/// The index of the field `seg` names in struct `sid`, once its index fits the field's
/// cardinality (and a key names a string array).
fn check_segment(plan: &Plan, sid: usize, slot: usize, seg: &Segment) -> Result<usize, CErr> {
    let s = &plan.structs[sid];
    let Some(fi) = s.fields.iter().position(|f| *f.name == *seg.name) else {
        return Err((
            slot,
            format!(
                "{} has no field {:?} (fields: {})",
                s.name,
                seg.name,
                field_list(plan, sid)
            ),
        ));
    };
    let f = &s.fields[fi];
    match (&seg.index, f.card) {
        (None, Card::Scalar) | (Some(_), Card::Fixed(_) | Card::Seq(_)) => {}
        (Some(_), Card::Scalar) => {
            return Err((slot, format!("{} is not an array", seg.name)));
        }
        (None, _) => {
            return Err((
                slot,
                format!(
                    "{} is an array; select an element: {}[0] or {}[name=...]",
                    seg.name, seg.name, seg.name
                ),
            ));
        }
    }
    if let Some(Index::Key { field, .. }) = &seg.index {
        let Some(kf) = s.fields.iter().find(|f| *f.name == **field) else {
            return Err((slot, format!("{} has no key field {field:?}", s.name)));
        };
        if kf.elem != Elem::Str || kf.card == Card::Scalar {
            return Err((slot, format!("key field {field:?} is not a string array")));
        }
    }
    Ok(fi)
}

/// Record slots of keyed lookups (key array and value array start positions, by field),
/// the keyed lookups, and the needs by field.
type FieldNeeds = (
    BTreeMap<usize, usize>,
    Vec<Keyed>,
    BTreeMap<usize, Vec<Need>>,
);

/// What struct `sid`'s requested fields need (see [`FieldNeeds`]).
fn field_needs(
    plan: &Plan,
    sid: usize,
    by_field: &BTreeMap<usize, Groups<'_>>,
) -> Result<FieldNeeds, CErr> {
    let s = &plan.structs[sid];
    let mut record: BTreeMap<usize, usize> = Default::default();
    let mut keyed = Vec::new();
    let mut needs: BTreeMap<usize, Vec<Need>> = Default::default();
    for (&fi, groups) in by_field {
        let f = &s.fields[fi];
        for (idx, rs) in groups {
            let what = f.name.to_string();
            match idx {
                None => needs
                    .entry(fi)
                    .or_default()
                    .push(Need::Scalar(elem_need(plan, f.elem, rs, &what)?)),
                Some(Index::Pos(i)) => needs
                    .entry(fi)
                    .or_default()
                    .push(Need::At(*i, elem_need(plan, f.elem, rs, &what)?)),
                Some(Index::Key { field, value }) => {
                    let kfi = s
                        .fields
                        .iter()
                        .position(|f| *f.name == **field)
                        .unwrap_or(0);
                    let nrec = record.len();
                    let key_rec = *record.entry(kfi).or_insert(nrec);
                    let nrec = record.len();
                    let value_rec = *record.entry(fi).or_insert(nrec);
                    if record.len() > MAX_RECORDS {
                        return Err((
                            rs[0].0,
                            format!("more than {MAX_RECORDS} keyed arrays in one message"),
                        ));
                    }
                    keyed.push(Keyed {
                        key_field: kfi,
                        key_rec,
                        value_rec,
                        value_field: fi,
                        key: value.as_str().into(),
                        then: elem_need(plan, f.elem, rs, &what)?,
                    });
                }
            }
        }
    }
    Ok((record, keyed, needs))
}
