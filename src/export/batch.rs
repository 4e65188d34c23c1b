//! Rows in batches and the writer thread that turns them into JSON lines, CSV or Parquet.
//!
//! The reading thread copies each row's cells into a [`Batch`] (one flat cell buffer, one
//! string buffer; no allocation per row once the buffers have grown) and hands full batches to
//! the writer thread, which formats them. Memory is flat in the number of rows: a batch holds
//! at most [`BATCH_ROWS`] rows, [`MAX_CELLS`] cells and [`MAX_STR_BYTES`] of strings, and at
//! most two batches are in flight.

use std::collections::HashMap;
use std::io::Write;
use std::sync::Arc;

use super::{Columns, RowRef, TableFormat, MAX_SHAPES};
use crate::msg::{for_each_prim, LeafSink, Prim, Scalar};

/// Rows per batch.
pub const BATCH_ROWS: usize = 8192;
/// Cells per batch (rows with very many leaves flush early).
pub const MAX_CELLS: usize = 1 << 22;
/// String bytes per batch.
pub const MAX_STR_BYTES: usize = 64 << 20;

/// A cell as stored in a batch (16 bytes): strings are ranges of the batch's string buffer,
/// which a batch keeps below 4 GiB (see [`Batch::cell`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Stored {
    Missing,
    Bool(bool),
    I64(i64),
    U64(u64),
    F64(f64),
    Str(u32, u32),
}

const _: () = assert!(std::mem::size_of::<Stored>() == 16);

/// Rows of any shapes, row-major.
#[derive(Default)]
pub struct Batch {
    /// Rows written before this batch (row numbers in errors count from here).
    first: u64,
    /// Per row: the slot of its columns in `shapes`, and the start of its cells.
    rows: Vec<(usize, usize)>,
    cells: Vec<Stored>,
    strs: String,
    shapes: Vec<Arc<Columns>>,
    /// The first row whose strings did not fit the batch's 4 GiB string buffer (one message
    /// with gigabytes of text); the writer refuses the batch.
    strs_overflow: Option<u64>,
}

impl Batch {
    pub fn push(&mut self, row: RowRef<'_, '_>) {
        let start = self.begin_row();
        for v in row.values {
            self.cell(*v);
        }
        self.end_row(start, row.cols);
    }

    /// Starts a row; its cells follow ([`Batch::cell`], or a [`RowCells`] sink), then
    /// [`Batch::end_row`] or [`Batch::abort_row`] with the returned start.
    pub fn begin_row(&mut self) -> usize {
        self.cells.len()
    }

    #[inline]
    pub fn cell(&mut self, v: Scalar<'_>) {
        let c = match v {
            Scalar::Missing => Stored::Missing,
            Scalar::Bool(b) => Stored::Bool(b),
            Scalar::I64(x) => Stored::I64(x),
            Scalar::U64(x) => Stored::U64(x),
            Scalar::F64(x) => Stored::F64(x),
            Scalar::Str(s) => {
                let a = self.strs.len();
                match u32::try_from(a + s.len()) {
                    Ok(e) => {
                        self.strs.push_str(s);
                        Stored::Str(a as u32, e)
                    }
                    Err(_) => {
                        self.strs_overflow
                            .get_or_insert(self.first + self.rows.len() as u64 + 1);
                        Stored::Missing
                    }
                }
            }
        };
        self.cells.push(c);
    }

    /// The cells of the row begun at `start`, so far.
    pub fn row_cells(&mut self, start: usize) -> &mut [Stored] {
        &mut self.cells[start..]
    }

    /// Ends the row begun at `start`: its columns are `cols`.
    pub fn end_row(&mut self, start: usize, cols: &Arc<Columns>) {
        let id = cols.id();
        let slot = match self.shapes.iter().rposition(|c| c.id() == id) {
            Some(s) => s,
            None => {
                self.shapes.push(cols.clone());
                self.shapes.len() - 1
            }
        };
        self.rows.push((slot, start));
    }

    /// Drops the row begun at `start` (its strings stay in the buffer, unreferenced).
    pub fn abort_row(&mut self, start: usize) {
        self.cells.truncate(start);
    }

    pub fn full(&self) -> bool {
        self.rows.len() >= BATCH_ROWS
            || self.cells.len() >= MAX_CELLS
            || self.strs.len() >= MAX_STR_BYTES
            || self.shapes.len() >= MAX_SHAPES
    }

    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// Row number after this batch's last row.
    pub fn end(&self) -> u64 {
        self.first + self.rows.len() as u64
    }

    /// Emptied, buffers kept.
    pub fn reset(mut self) -> Batch {
        self.rows.clear();
        self.cells.clear();
        self.strs.clear();
        self.shapes.clear();
        self.strs_overflow = None;
        self
    }

    pub fn starting_at(mut self, first: u64) -> Batch {
        self.first = first;
        self
    }

    fn len(&self) -> usize {
        self.rows.len()
    }

    /// Refuses a batch one of whose messages had more strings than a batch can hold.
    fn check_strings(&self) -> anyhow::Result<()> {
        if let Some(row) = self.strs_overflow {
            anyhow::bail!("message {row} holds more than 4 GiB of strings, more than a table row can; leave its string fields out with --fields");
        }
        Ok(())
    }

    /// Row `i`: the slot of its columns in [`Batch::shapes`], and its cells.
    fn row(&self, i: usize) -> (usize, &[Stored]) {
        let (slot, a) = self.rows[i];
        let b = self.rows.get(i + 1).map_or(self.cells.len(), |r| r.1);
        (slot, &self.cells[a..b])
    }

    /// The columns of the batch's rows, by slot.
    fn shapes(&self) -> &[Arc<Columns>] {
        &self.shapes
    }

    /// Number (from 1, counted over the export) of the first row with columns `slot`.
    fn first_row_of(&self, slot: usize) -> u64 {
        let i = self.rows.iter().position(|r| r.0 == slot).unwrap_or(0);
        self.first + i as u64 + 1
    }

    fn str(&self, a: u32, b: u32) -> &str {
        &self.strs[a as usize..b as usize]
    }
}

/// A [`LeafSink`] that decodes a payload straight into a batch row, recording its shape.
pub struct RowCells<'b> {
    pub batch: &'b mut Batch,
    pub shape: &'b mut Vec<u32>,
}

impl<'a> LeafSink<'a> for RowCells<'_> {
    #[inline]
    fn leaf(&mut self, v: Scalar<'a>) {
        self.batch.cell(v);
    }

    #[inline]
    fn prims(&mut self, bytes: &[u8], p: Prim, le: bool) {
        let cells = &mut self.batch.cells;
        cells.reserve(bytes.len() / p.size());
        for_each_prim(bytes, p, le, |x| {
            cells.push(match x {
                Scalar::Bool(b) => Stored::Bool(b),
                Scalar::I64(v) => Stored::I64(v),
                Scalar::U64(v) => Stored::U64(v),
                Scalar::F64(v) => Stored::F64(v),
                Scalar::Missing | Scalar::Str(_) => Stored::Missing,
            })
        });
    }

    #[inline]
    fn sequence(&mut self, n: u32) {
        self.shape.push(n);
    }
}

/// The writer thread's end: one output format.
pub enum Writer<'f> {
    Jsonl(JsonlWriter<'f>),
    Csv(Box<CsvWriter<'f>>),
    #[cfg(feature = "tables")]
    Parquet(Box<parquet::ParquetWriter<'f>>),
}

impl<'f> Writer<'f> {
    pub fn new(format: TableFormat, file: &'f mut std::fs::File) -> anyhow::Result<Writer<'f>> {
        Ok(match format {
            TableFormat::Jsonl => Writer::Jsonl(JsonlWriter {
                w: std::io::BufWriter::with_capacity(1 << 20, file),
            }),
            TableFormat::Csv => Writer::Csv(Box::new(CsvWriter {
                w: std::io::BufWriter::with_capacity(1 << 20, file),
                layout: None,
            })),
            #[cfg(feature = "tables")]
            TableFormat::Parquet => Writer::Parquet(Box::new(parquet::ParquetWriter::new(file))),
            #[cfg(not(feature = "tables"))]
            TableFormat::Parquet => {
                anyhow::bail!(
                    "{}; or use --format csv or jsonl",
                    crate::features::missing("Parquet export", "tables")
                )
            }
            TableFormat::Tum | TableFormat::Json => {
                anyhow::bail!("--format {format:?} is for trajectories (--trajectory)")
            }
        })
    }

    pub fn write(&mut self, b: &Batch) -> anyhow::Result<()> {
        b.check_strings()?;
        match self {
            Writer::Jsonl(w) => w.write(b),
            Writer::Csv(w) => w.write(b),
            #[cfg(feature = "tables")]
            Writer::Parquet(w) => w.write(b),
        }
    }

    pub fn finish(self) -> anyhow::Result<()> {
        match self {
            Writer::Jsonl(mut w) => Ok(w.w.flush()?),
            Writer::Csv(mut w) => {
                if w.layout.is_none() {
                    // No rows: an empty file, as for an empty table.
                    w.write(&Batch::default())?;
                }
                Ok(w.w.flush()?)
            }
            #[cfg(feature = "tables")]
            Writer::Parquet(w) => w.finish(),
        }
    }
}

/// One JSON object per row, keys in column order, absent cells left out; numbers exact
/// (non-finite floats, which JSON cannot hold, as `null`).
pub struct JsonlWriter<'f> {
    w: std::io::BufWriter<&'f mut std::fs::File>,
}

impl JsonlWriter<'_> {
    fn write(&mut self, b: &Batch) -> anyhow::Result<()> {
        // `"name":` of every column, JSON-escaped, per slot.
        let keys = b
            .shapes()
            .iter()
            .map(|cols| {
                cols.names
                    .iter()
                    .map(|n| {
                        let mut k = serde_json::to_vec(n)?;
                        k.push(b':');
                        Ok(k)
                    })
                    .collect::<serde_json::Result<Vec<_>>>()
            })
            .collect::<serde_json::Result<Vec<_>>>()?;
        let (one, two) = halves(b.len(), |rows| jsonl_lines(&keys, b, rows));
        self.w.write_all(&one?)?;
        self.w.write_all(&two?)?;
        Ok(())
    }
}

/// `f` over the first and the second half of `0..n`, side by side when `n` is large enough
/// for it to pay (formatting is most of an export's work).
fn halves<T: Send>(
    n: usize,
    f: impl Fn(std::ops::Range<usize>) -> anyhow::Result<T> + Sync,
) -> (anyhow::Result<T>, anyhow::Result<T>) {
    if n >= 2048 {
        rayon::join(|| f(0..n / 2), || f(n / 2..n))
    } else {
        (f(0..n), f(n..n))
    }
}

/// The JSON lines of rows `rows` of a batch.
fn jsonl_lines(
    keys: &[Vec<Vec<u8>>],
    b: &Batch,
    rows: std::ops::Range<usize>,
) -> anyhow::Result<Vec<u8>> {
    let mut w: Vec<u8> = Vec::with_capacity(rows.len() * 512);
    let mut ints = itoa::Buffer::new();
    for i in rows {
        let (slot, cells) = b.row(i);
        let keys = &keys[slot];
        w.push(b'{');
        let mut first = true;
        for (k, c) in keys.iter().zip(cells) {
            if *c == Stored::Missing {
                continue;
            }
            if !first {
                w.push(b',');
            }
            first = false;
            w.extend_from_slice(k);
            match *c {
                Stored::Missing => {}
                Stored::Bool(x) => w.extend_from_slice(if x { b"true" } else { b"false" }),
                Stored::I64(x) => w.extend_from_slice(ints.format(x).as_bytes()),
                Stored::U64(x) => w.extend_from_slice(ints.format(x).as_bytes()),
                Stored::F64(x) if x.is_finite() => serde_json::to_writer(&mut w, &x)?,
                Stored::F64(_) => w.extend_from_slice(b"null"),
                Stored::Str(a, e) => serde_json::to_writer(&mut w, b.str(a, e))?,
            }
        }
        w.extend_from_slice(b"}\n");
    }
    Ok(w)
}

/// Kind of a table column.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Bool,
    I64,
    U64,
    F64,
    Str,
}

/// The narrowest kind holding both (`None`: no cell seen yet).
fn unify(k: Option<Kind>, c: &Stored) -> Option<Kind> {
    let of = match c {
        Stored::Missing => return k,
        Stored::Bool(_) => Kind::Bool,
        Stored::I64(_) => Kind::I64,
        Stored::U64(_) => Kind::U64,
        Stored::F64(_) => Kind::F64,
        Stored::Str(..) => Kind::Str,
    };
    let numeric = |k: Kind| matches!(k, Kind::I64 | Kind::U64 | Kind::F64);
    Some(match k {
        None => of,
        Some(k) if k == of => k,
        Some(k) if numeric(k) && numeric(of) => Kind::F64,
        Some(_) => Kind::Str,
    })
}

#[inline]
fn fits(kind: Kind, c: &Stored) -> bool {
    match kind {
        Kind::Bool => matches!(c, Stored::Bool(_) | Stored::Missing),
        Kind::I64 => matches!(c, Stored::I64(_) | Stored::Missing),
        Kind::U64 => matches!(c, Stored::U64(_) | Stored::Missing),
        Kind::F64 => matches!(
            c,
            Stored::F64(_) | Stored::I64(_) | Stored::U64(_) | Stored::Missing
        ),
        Kind::Str => true,
    }
}

/// The columns of a table, fixed by its first batch: the union of the rows' columns in
/// first-seen order, typed by their cells (a column without any cell there holds strings).
struct Layout {
    order: Vec<String>,
    index: HashMap<String, usize>,
    kinds: Vec<Kind>,
    /// Messages in the first batch (named in errors).
    seen: usize,
}

impl Layout {
    fn of(b: &Batch) -> Layout {
        let mut order: Vec<String> = Vec::new();
        let mut index: HashMap<String, usize> = HashMap::new();
        let mut kinds: Vec<Option<Kind>> = Vec::new();
        let mut maps: Vec<Option<Vec<usize>>> = vec![None; b.shapes().len()];
        for i in 0..b.len() {
            let (slot, cells) = b.row(i);
            let map = maps[slot].get_or_insert_with(|| {
                b.shapes()[slot]
                    .names
                    .iter()
                    .map(|n| {
                        *index.entry(n.clone()).or_insert_with(|| {
                            order.push(n.clone());
                            kinds.push(None);
                            order.len() - 1
                        })
                    })
                    .collect()
            });
            for (&j, c) in map.iter().zip(cells) {
                kinds[j] = unify(kinds[j], c);
            }
        }
        Layout {
            order,
            index,
            kinds: kinds.into_iter().map(|k| k.unwrap_or(Kind::Str)).collect(),
            seen: b.len(),
        }
    }

    /// The column of every leaf, per slot of `b`; an error names the first message with a
    /// column the layout does not have.
    fn maps(&self, b: &Batch) -> anyhow::Result<Vec<Vec<usize>>> {
        b.shapes()
            .iter()
            .enumerate()
            .map(|(slot, c)| {
                c.names
                    .iter()
                    .map(|k| {
                        self.index.get(k).copied().ok_or_else(|| {
                            anyhow::anyhow!(
                                "message {} has a field `{k}` that none of the first {} messages had, so it has no column in this table; export with --format jsonl, or choose columns with --fields",
                                b.first_row_of(slot),
                                self.seen
                            )
                        })
                    })
                    .collect::<anyhow::Result<Vec<_>>>()
            })
            .collect()
    }

    /// Checks that a cell fits its column.
    #[inline]
    fn check(&self, j: usize, cell: &Stored, row_no: u64) -> anyhow::Result<()> {
        if fits(self.kinds[j], cell) {
            Ok(())
        } else {
            Err(self.misfit(j, cell, row_no))
        }
    }

    #[cold]
    fn misfit(&self, j: usize, cell: &Stored, row_no: u64) -> anyhow::Error {
        anyhow::anyhow!(
            "message {row_no}: field `{}` changed type ({cell:?}) from the first {} messages; export with --format jsonl",
            self.order[j],
            self.seen
        )
    }
}

/// CSV (RFC 4180; a field is quoted only when it holds a comma, a quote, a line break, or
/// leading/trailing spaces, with quotes doubled): a header of the layout's columns, one line
/// per row, absent cells empty. Floats in their shortest round-trip form (`zmij`, as polars
/// writes them; `NaN`, `inf`, `-inf`), integers exact, booleans `true`/`false`.
pub struct CsvWriter<'f> {
    w: std::io::BufWriter<&'f mut std::fs::File>,
    layout: Option<Layout>,
}

/// Appends one CSV field.
pub fn csv_field(out: &mut Vec<u8>, s: &str) {
    let b = s.as_bytes();
    let quote = b.iter().any(|&c| matches!(c, b',' | b'"' | b'\n' | b'\r'))
        || b.first() == Some(&b' ')
        || b.last() == Some(&b' ');
    if !quote {
        out.extend_from_slice(b);
        return;
    }
    out.push(b'"');
    for &c in b {
        if c == b'"' {
            out.push(b'"');
        }
        out.push(c);
    }
    out.push(b'"');
}

impl CsvWriter<'_> {
    fn write(&mut self, b: &Batch) -> anyhow::Result<()> {
        let first = self.layout.is_none();
        let layout = self.layout.get_or_insert_with(|| Layout::of(b));
        if first {
            let mut head = Vec::new();
            for (j, n) in layout.order.iter().enumerate() {
                if j > 0 {
                    head.push(b',');
                }
                csv_field(&mut head, n);
            }
            head.push(b'\n');
            self.w.write_all(&head)?;
        }
        let maps = layout.maps(b)?;
        let layout = &*layout;
        let (one, two) = halves(b.len(), |rows| csv_lines(layout, &maps, b, rows));
        self.w.write_all(&one?)?;
        self.w.write_all(&two?)?;
        Ok(())
    }
}

/// The CSV lines of rows `rows` of a batch.
fn csv_lines(
    layout: &Layout,
    maps: &[Vec<usize>],
    b: &Batch,
    rows: std::ops::Range<usize>,
) -> anyhow::Result<Vec<u8>> {
    let ncols = layout.order.len();
    // Rows whose leaves are the layout's columns in order are written straight.
    let identity: Vec<bool> = maps
        .iter()
        .map(|m| m.len() == ncols && m.iter().enumerate().all(|(k, &j)| k == j))
        .collect();
    let mut placed = vec![Stored::Missing; ncols];
    let mut ints = itoa::Buffer::new();
    let mut floats = zmij::Buffer::new();
    let mut out = Vec::with_capacity(rows.len() * ncols * 12);
    for i in rows {
        let (slot, cells) = b.row(i);
        let row_no = b.first + i as u64 + 1;
        let cells = if identity[slot] {
            for (j, cell) in cells.iter().enumerate() {
                layout.check(j, cell, row_no)?;
            }
            cells
        } else {
            placed.fill(Stored::Missing);
            for (&j, cell) in maps[slot].iter().zip(cells) {
                layout.check(j, cell, row_no)?;
                placed[j] = *cell;
            }
            &placed[..]
        };
        for (j, c) in cells.iter().enumerate() {
            if j > 0 {
                out.push(b',');
            }
            match *c {
                Stored::Missing => {}
                Stored::Bool(x) => out.extend_from_slice(if x { b"true" } else { b"false" }),
                Stored::I64(x) => out.extend_from_slice(ints.format(x).as_bytes()),
                Stored::U64(x) => out.extend_from_slice(ints.format(x).as_bytes()),
                Stored::F64(x) => out.extend_from_slice(floats.format(x).as_bytes()),
                Stored::Str(a, e) => csv_field(&mut out, b.str(a, e)),
            }
        }
        out.push(b'\n');
    }
    Ok(out)
}

/// The end of the export's writer thread: takes full batches, in order, and gives an output
/// when the export ends ([`Writer`]: a file; [`arrow::ArrowBatches`]: record batches).
pub trait Sink: Send {
    type Output: Send;
    fn write(&mut self, b: &Batch) -> anyhow::Result<()>;
    fn finish(self) -> anyhow::Result<Self::Output>;
}

impl Sink for Writer<'_> {
    type Output = ();
    fn write(&mut self, b: &Batch) -> anyhow::Result<()> {
        Writer::write(self, b)
    }
    fn finish(self) -> anyhow::Result<()> {
        Writer::finish(self)
    }
}

/// Rows gathered into Arrow record batches: one column per layout column (types of
/// [`Kind`]: boolean, int64, uint64, float64, utf8), null where a row has no value.
#[cfg(feature = "arrow")]
pub mod arrow {
    use super::{Batch, Kind, Layout, Stored};
    use arrow_array::{
        ArrayRef, BooleanArray, Float64Array, Int64Array, RecordBatch, StringArray, UInt64Array,
    };
    use arrow_buffer::{BooleanBuffer, Buffer, NullBuffer};
    use arrow_schema::{DataType, Field, Schema, SchemaRef};
    use std::sync::Arc;

    /// Rows per record batch (and per Parquet row group). A row group's column chunks stay in
    /// memory until it is written: 65 536 rows of 43 float columns are 22 MB.
    pub const GROUP_ROWS: usize = 65536;

    /// Gathers batches into record batches of [`GROUP_ROWS`] rows, in column builders (no
    /// intermediate rows; the builders' vectors become the arrays without a copy).
    #[derive(Default)]
    pub struct Gather {
        layout: Option<Layout>,
        schema: Option<SchemaRef>,
        group: Vec<Builder>,
        rows: usize,
    }

    impl Gather {
        /// Adds a batch's rows; `ready` gets each record batch that fills up.
        pub fn write(
            &mut self,
            b: &Batch,
            ready: &mut dyn FnMut(RecordBatch) -> anyhow::Result<()>,
        ) -> anyhow::Result<()> {
            self.layout.get_or_insert_with(|| Layout::of(b));
            // A group never outgrows its builders' capacity: it is handed on before a batch
            // that would not fit (with full batches, groups are exactly this size).
            if self.rows > 0 && self.rows + b.len() > GROUP_ROWS {
                let rb = self.take()?;
                ready(rb)?;
            }
            let layout = self.layout.as_ref().expect("set above");
            if self.group.is_empty() {
                self.group = builders(layout);
            }
            append(layout, b, &mut self.group, self.rows)?;
            self.rows += b.len();
            if self.rows >= GROUP_ROWS {
                let rb = self.take()?;
                ready(rb)?;
            }
            Ok(())
        }

        /// The schema: the layout's columns (none before any row).
        pub fn schema(&mut self) -> SchemaRef {
            let layout = self
                .layout
                .get_or_insert_with(|| Layout::of(&Batch::default()));
            self.schema
                .get_or_insert_with(|| {
                    let fields: Vec<Field> = layout
                        .order
                        .iter()
                        .zip(&layout.kinds)
                        .map(|(name, k)| Field::new(name, data_type(*k), true))
                        .collect();
                    Arc::new(Schema::new(fields))
                })
                .clone()
        }

        /// The rows gathered since the last record batch, if any.
        pub fn rest(&mut self) -> anyhow::Result<Option<RecordBatch>> {
            Ok(if self.rows > 0 {
                Some(self.take()?)
            } else {
                None
            })
        }

        fn take(&mut self) -> anyhow::Result<RecordBatch> {
            let schema = self.schema();
            let group = std::mem::take(&mut self.group);
            let n = std::mem::take(&mut self.rows);
            let columns: Vec<ArrayRef> = group.into_iter().map(|b| array(b, n)).collect();
            Ok(RecordBatch::try_new(schema, columns)?)
        }
    }

    fn data_type(k: Kind) -> DataType {
        match k {
            Kind::Bool => DataType::Boolean,
            Kind::I64 => DataType::Int64,
            Kind::U64 => DataType::UInt64,
            Kind::F64 => DataType::Float64,
            Kind::Str => DataType::Utf8,
        }
    }

    /// Every exported row as record batches of [`GROUP_ROWS`] rows, with their schema.
    #[derive(Default)]
    pub struct ArrowBatches {
        gather: Gather,
        out: Vec<RecordBatch>,
    }

    impl super::Sink for ArrowBatches {
        type Output = (SchemaRef, Vec<RecordBatch>);
        fn write(&mut self, b: &Batch) -> anyhow::Result<()> {
            b.check_strings()?;
            let out = &mut self.out;
            self.gather.write(b, &mut |rb| {
                out.push(rb);
                Ok(())
            })
        }
        fn finish(mut self) -> anyhow::Result<Self::Output> {
            if let Some(rb) = self.gather.rest()? {
                self.out.push(rb);
            }
            Ok((self.gather.schema(), self.out))
        }
    }

    /// Column builders, one per layout column: values, and which rows have one.
    enum Builder {
        Bool(Vec<bool>, Valid),
        I64(Vec<i64>, Valid),
        U64(Vec<u64>, Valid),
        F64(Vec<f64>, Valid),
        Str(Vec<Option<String>>),
    }

    /// Which rows of a column have a value, a bit per row (least significant bit first, as
    /// Arrow's validity bitmaps).
    #[derive(Default)]
    struct Valid(Vec<u64>);

    impl Valid {
        fn with_capacity(rows: usize) -> Valid {
            Valid(Vec::with_capacity(rows.div_ceil(64)))
        }

        /// Room for `rows` rows; new rows have no value.
        fn resize(&mut self, rows: usize) {
            self.0.resize(rows.div_ceil(64), 0);
        }

        /// Row `r` of `values` is `x`.
        fn put<T>(&mut self, values: &mut [T], r: usize, x: T) {
            values[r] = x;
            self.0[r / 64] |= 1 << (r % 64);
        }

        /// Whether each of the first `rows` rows has a value.
        fn all(&self, rows: usize) -> bool {
            let (full, rest) = (rows / 64, rows % 64);
            self.0[..full].iter().all(|&w| w == u64::MAX)
                && (rest == 0 || self.0[full] == (1 << rest) - 1)
        }

        /// The validity bitmap of `rows` rows (none when every row has a value).
        fn nulls(self, rows: usize) -> Option<NullBuffer> {
            if self.all(rows) {
                return None;
            }
            let bits = BooleanBuffer::new(Buffer::from_vec(self.0), 0, rows);
            Some(NullBuffer::new(bits))
        }
    }

    /// Empty builders for a group of the layout.
    fn builders(layout: &Layout) -> Vec<Builder> {
        let n = GROUP_ROWS;
        layout
            .kinds
            .iter()
            .map(|k| match k {
                Kind::Bool => Builder::Bool(Vec::with_capacity(n), Valid::with_capacity(n)),
                Kind::I64 => Builder::I64(Vec::with_capacity(n), Valid::with_capacity(n)),
                Kind::U64 => Builder::U64(Vec::with_capacity(n), Valid::with_capacity(n)),
                Kind::F64 => Builder::F64(Vec::with_capacity(n), Valid::with_capacity(n)),
                Kind::Str => Builder::Str(Vec::with_capacity(n)),
            })
            .collect()
    }

    /// The builder's `n` rows as an array (values and bitmap move into it).
    fn array(b: Builder, n: usize) -> ArrayRef {
        match b {
            Builder::Bool(v, ok) => Arc::new(BooleanArray::new(v.into(), ok.nulls(n))),
            Builder::I64(v, ok) => Arc::new(Int64Array::new(v.into(), ok.nulls(n))),
            Builder::U64(v, ok) => Arc::new(UInt64Array::new(v.into(), ok.nulls(n))),
            Builder::F64(v, ok) => Arc::new(Float64Array::new(v.into(), ok.nulls(n))),
            Builder::Str(v) => Arc::new(StringArray::from(v)),
        }
    }

    /// Appends the batch's rows to the builders, which hold `base` rows.
    fn append(layout: &Layout, b: &Batch, cols: &mut [Builder], base: usize) -> anyhow::Result<()> {
        let n = base + b.len();
        for c in cols.iter_mut() {
            match c {
                Builder::Bool(v, ok) => (v.resize(n, false), ok.resize(n)),
                Builder::I64(v, ok) => (v.resize(n, 0), ok.resize(n)),
                Builder::U64(v, ok) => (v.resize(n, 0), ok.resize(n)),
                Builder::F64(v, ok) => (v.resize(n, 0.0), ok.resize(n)),
                Builder::Str(v) => (v.resize(n, None), ()),
            };
        }
        let maps = layout.maps(b)?;
        for i in 0..b.len() {
            let (slot, cells) = b.row(i);
            let row_no = b.first + i as u64 + 1;
            let r = base + i;
            for (&j, cell) in maps[slot].iter().zip(cells) {
                layout.check(j, cell, row_no)?;
                match (&mut cols[j], *cell) {
                    (_, Stored::Missing) => {}
                    (Builder::Bool(v, ok), Stored::Bool(x)) => ok.put(v, r, x),
                    (Builder::I64(v, ok), Stored::I64(x)) => ok.put(v, r, x),
                    (Builder::U64(v, ok), Stored::U64(x)) => ok.put(v, r, x),
                    (Builder::F64(v, ok), Stored::F64(x)) => ok.put(v, r, x),
                    (Builder::F64(v, ok), Stored::I64(x)) => ok.put(v, r, x as f64),
                    (Builder::F64(v, ok), Stored::U64(x)) => ok.put(v, r, x as f64),
                    (Builder::Str(v), c) => {
                        v[r] = Some(match c {
                            Stored::Str(a, e) => b.str(a, e).to_string(),
                            Stored::Bool(x) => x.to_string(),
                            Stored::I64(x) => x.to_string(),
                            Stored::U64(x) => x.to_string(),
                            Stored::F64(x) => x.to_string(),
                            Stored::Missing => unreachable!("skipped above"),
                        })
                    }
                    _ => unreachable!("Layout::check() checked the kind"),
                }
            }
        }
        Ok(())
    }
}

#[cfg(feature = "tables")]
pub use parquet::properties as parquet_properties;

/// Parquet files through arrow-rs' writer: the record batches of [`arrow::Gather`], one row
/// group each, zstd-compressed.
#[cfg(feature = "tables")]
mod parquet {
    use super::arrow::{Gather, GROUP_ROWS};
    use super::Batch;
    use ::parquet::arrow::ArrowWriter;
    use ::parquet::basic::{Compression, ZstdLevel};
    use ::parquet::file::properties::{EnabledStatistics, WriterProperties};

    /// Gives the allocator's free pages back to the system. Writing a row group frees tens of
    /// megabytes of column buffers between long-lived allocations, and glibc keeps such holes
    /// resident; trimming after each group keeps the resident size near what is allocated.
    fn return_free_memory() {
        #[cfg(all(target_os = "linux", target_env = "gnu"))]
        // SAFETY: malloc_trim only releases free memory; it has no preconditions.
        unsafe {
            libc::malloc_trim(0);
        }
    }

    /// The writer's properties: zstd (level 3), row groups of [`GROUP_ROWS`] rows, statistics
    /// per column chunk and no page index: the page index (column and offset indexes) is kept
    /// in memory until the end of the file, so without it memory is flat in the file size.
    pub fn properties() -> WriterProperties {
        WriterProperties::builder()
            .set_compression(Compression::ZSTD(ZstdLevel::default()))
            .set_statistics_enabled(EnabledStatistics::Chunk)
            .set_offset_index_disabled(true)
            .set_max_row_group_row_count(Some(GROUP_ROWS))
            .build()
    }

    /// Streams batches into a Parquet file, one row group per [`GROUP_ROWS`] rows.
    pub struct ParquetWriter<'f> {
        file: Option<&'f mut std::fs::File>,
        gather: Gather,
        sink: Option<ArrowWriter<&'f mut std::fs::File>>,
    }

    impl<'f> ParquetWriter<'f> {
        pub fn new(file: &'f mut std::fs::File) -> Self {
            ParquetWriter {
                file: Some(file),
                gather: Gather::default(),
                sink: None,
            }
        }

        fn open(
            file: &mut Option<&'f mut std::fs::File>,
            sink: &mut Option<ArrowWriter<&'f mut std::fs::File>>,
            gather: &mut Gather,
        ) -> anyhow::Result<()> {
            if sink.is_none() {
                let f = file.take().expect("file until the writer is open");
                *sink = Some(ArrowWriter::try_new(
                    f,
                    gather.schema(),
                    Some(properties()),
                )?);
            }
            Ok(())
        }

        pub fn write(&mut self, b: &Batch) -> anyhow::Result<()> {
            let (file, sink) = (&mut self.file, &mut self.sink);
            let mut groups = Vec::new();
            self.gather.write(b, &mut |rb| {
                groups.push(rb);
                Ok(())
            })?;
            for rb in groups {
                Self::open(file, sink, &mut self.gather)?;
                let w = sink.as_mut().expect("opened above");
                w.write(&rb)?;
                w.flush()?;
                drop(rb);
                return_free_memory();
            }
            Ok(())
        }

        pub fn finish(mut self) -> anyhow::Result<()> {
            let rest = self.gather.rest()?;
            Self::open(&mut self.file, &mut self.sink, &mut self.gather)?;
            let mut w = self.sink.take().expect("opened above");
            if let Some(rb) = rest {
                w.write(&rb)?;
            }
            w.close()?;
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::csv_field;

    fn field(s: &str) -> String {
        let mut out = Vec::new();
        csv_field(&mut out, s);
        String::from_utf8(out).unwrap()
    }

    #[test]
    fn csv_fields_are_quoted_only_where_rfc_4180_needs_it() {
        assert_eq!(field("base_link"), "base_link");
        assert_eq!(field(""), "");
        assert_eq!(field("a,b"), "\"a,b\"");
        assert_eq!(field("say \"hi\""), "\"say \"\"hi\"\"\"");
        assert_eq!(field("two\nlines"), "\"two\nlines\"");
        assert_eq!(field("cr\r"), "\"cr\r\"");
        assert_eq!(field(" padded"), "\" padded\"");
        assert_eq!(field("ünïcode"), "ünïcode");
    }
}
