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
use crate::msg::Scalar;

/// Rows per batch.
pub const BATCH_ROWS: usize = 8192;
/// Cells per batch (rows with very many leaves flush early).
pub const MAX_CELLS: usize = 1 << 22;
/// String bytes per batch.
pub const MAX_STR_BYTES: usize = 64 << 20;

/// A cell as stored in a batch: strings are ranges of the batch's string buffer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Stored {
    Missing,
    Bool(bool),
    I64(i64),
    U64(u64),
    F64(f64),
    Str(usize, usize),
}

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
}

impl Batch {
    pub fn push(&mut self, row: RowRef<'_, '_>) {
        let id = row.cols.id();
        let slot = match self.shapes.iter().rposition(|c| c.id() == id) {
            Some(s) => s,
            None => {
                self.shapes.push(row.cols.clone());
                self.shapes.len() - 1
            }
        };
        self.rows.push((slot, self.cells.len()));
        for v in row.values {
            self.cells.push(match *v {
                Scalar::Missing => Stored::Missing,
                Scalar::Bool(b) => Stored::Bool(b),
                Scalar::I64(x) => Stored::I64(x),
                Scalar::U64(x) => Stored::U64(x),
                Scalar::F64(x) => Stored::F64(x),
                Scalar::Str(s) => {
                    let a = self.strs.len();
                    self.strs.push_str(s);
                    Stored::Str(a, self.strs.len())
                }
            });
        }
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
        self
    }

    pub fn starting_at(mut self, first: u64) -> Batch {
        self.first = first;
        self
    }

    fn len(&self) -> usize {
        self.rows.len()
    }

    /// Row `i`: its columns and cells.
    fn row(&self, i: usize) -> (&Arc<Columns>, &[Stored]) {
        let (slot, a) = self.rows[i];
        let b = self.rows.get(i + 1).map_or(self.cells.len(), |r| r.1);
        (&self.shapes[slot], &self.cells[a..b])
    }

    fn str(&self, a: usize, b: usize) -> &str {
        &self.strs[a..b]
    }
}

/// The writer thread's end: one output format.
pub enum Writer<'f> {
    Jsonl(JsonlWriter<'f>),
    #[cfg(feature = "tables")]
    Table(Box<tables::TableWriter<'f>>),
}

impl<'f> Writer<'f> {
    /// `threads` formats CSV (0: all cores).
    pub fn new(
        format: TableFormat,
        file: &'f mut std::fs::File,
        threads: usize,
    ) -> anyhow::Result<Writer<'f>> {
        Ok(match format {
            TableFormat::Jsonl => Writer::Jsonl(JsonlWriter {
                w: std::io::BufWriter::with_capacity(1 << 20, file),
                keys: HashMap::new(),
            }),
            #[cfg(feature = "tables")]
            TableFormat::Csv | TableFormat::Parquet => {
                Writer::Table(Box::new(tables::TableWriter::new(format, file, threads)))
            }
            #[cfg(not(feature = "tables"))]
            TableFormat::Csv | TableFormat::Parquet => {
                let _ = threads;
                anyhow::bail!("odocal was built without the `tables` feature: CSV/Parquet export is unavailable; use --format jsonl")
            }
            TableFormat::Tum | TableFormat::Json => {
                anyhow::bail!("--format {format:?} is for trajectories (--trajectory)")
            }
        })
    }

    pub fn write(&mut self, b: &Batch) -> anyhow::Result<()> {
        match self {
            Writer::Jsonl(w) => w.write(b),
            #[cfg(feature = "tables")]
            Writer::Table(w) => w.write(b),
        }
    }

    pub fn finish(self) -> anyhow::Result<()> {
        match self {
            Writer::Jsonl(mut w) => Ok(w.w.flush()?),
            #[cfg(feature = "tables")]
            Writer::Table(w) => w.finish(),
        }
    }
}

/// One JSON object per row, keys in column order, absent cells left out; numbers exact
/// (non-finite floats, which JSON cannot hold, as `null`).
pub struct JsonlWriter<'f> {
    w: std::io::BufWriter<&'f mut std::fs::File>,
    /// `"name":` of every column, JSON-escaped, per columns id.
    keys: HashMap<u64, Vec<Vec<u8>>>,
}

impl JsonlWriter<'_> {
    fn write(&mut self, b: &Batch) -> anyhow::Result<()> {
        for i in 0..b.len() {
            let (cols, cells) = b.row(i);
            if !self.keys.contains_key(&cols.id()) {
                if self.keys.len() >= MAX_SHAPES {
                    self.keys.clear();
                }
                let keys = cols
                    .names
                    .iter()
                    .map(|n| {
                        let mut k = serde_json::to_vec(n)?;
                        k.push(b':');
                        Ok(k)
                    })
                    .collect::<serde_json::Result<Vec<_>>>()?;
                self.keys.insert(cols.id(), keys);
            }
            let keys = &self.keys[&cols.id()];
            let w = &mut self.w;
            w.write_all(b"{")?;
            let mut first = true;
            for (k, c) in keys.iter().zip(cells) {
                if *c == Stored::Missing {
                    continue;
                }
                if !first {
                    w.write_all(b",")?;
                }
                first = false;
                w.write_all(k)?;
                match *c {
                    Stored::Missing => {}
                    Stored::Bool(x) => w.write_all(if x { b"true" } else { b"false" })?,
                    Stored::I64(x) => serde_json::to_writer(&mut *w, &x)?,
                    Stored::U64(x) => serde_json::to_writer(&mut *w, &x)?,
                    Stored::F64(x) if x.is_finite() => serde_json::to_writer(&mut *w, &x)?,
                    Stored::F64(_) => w.write_all(b"null")?,
                    Stored::Str(a, e) => serde_json::to_writer(&mut *w, b.str(a, e))?,
                }
            }
            w.write_all(b"}\n")?;
        }
        Ok(())
    }
}

#[cfg(feature = "tables")]
mod tables {
    use super::{Batch, Stored, TableFormat, BATCH_ROWS, MAX_SHAPES};
    use anyhow::bail;
    use polars::prelude::*;
    use std::collections::HashMap;

    enum Sink<'f> {
        Csv(polars::io::csv::write::BatchedWriter<&'f mut std::fs::File>),
        // Boxed: the Parquet writer is several times the size of the CSV one.
        Parquet(Box<polars::io::parquet::write::BatchedWriter<&'f mut std::fs::File>>),
    }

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

    /// The columns fixed by the first batch: the union of its rows' columns in first-seen
    /// order, typed by their cells (a column without any cell there holds strings).
    struct Layout {
        order: Vec<String>,
        index: HashMap<String, usize>,
        kinds: Vec<Kind>,
    }

    impl Layout {
        fn of(b: &Batch) -> Layout {
            let mut order: Vec<String> = Vec::new();
            let mut index: HashMap<String, usize> = HashMap::new();
            let mut kinds: Vec<Option<Kind>> = Vec::new();
            let mut maps: HashMap<u64, Vec<usize>> = HashMap::new();
            for i in 0..b.len() {
                let (cols, cells) = b.row(i);
                let map = maps.entry(cols.id()).or_insert_with(|| {
                    cols.names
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
            }
        }
    }

    /// Streams batches into a CSV or Parquet file.
    pub struct TableWriter<'f> {
        format: TableFormat,
        threads: usize,
        file: Option<&'f mut std::fs::File>,
        layout: Option<Layout>,
        /// Column of every leaf, per columns id.
        maps: HashMap<u64, Vec<usize>>,
        sink: Option<Sink<'f>>,
    }

    impl<'f> TableWriter<'f> {
        pub fn new(format: TableFormat, file: &'f mut std::fs::File, threads: usize) -> Self {
            TableWriter {
                format,
                threads,
                file: Some(file),
                layout: None,
                maps: HashMap::new(),
                sink: None,
            }
        }

        pub fn write(&mut self, b: &Batch) -> anyhow::Result<()> {
            let layout = self.layout.get_or_insert_with(|| Layout::of(b));
            let df = frame(layout, &mut self.maps, b)?;
            if self.sink.is_none() {
                let file = self.file.take().expect("file until the first batch");
                let schema = df.schema().as_ref().clone();
                self.sink = Some(match self.format {
                    TableFormat::Csv => {
                        let threads = match self.threads {
                            0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
                            n => n,
                        };
                        Sink::Csv(CsvWriter::new(file).n_threads(threads).batched(&schema)?)
                    }
                    _ => Sink::Parquet(Box::new(ParquetWriter::new(file).batched(&schema)?)),
                });
            }
            if df.height() > 0 {
                match self.sink.as_mut().expect("opened above") {
                    Sink::Csv(w) => w.write_batch(&df)?,
                    Sink::Parquet(w) => w.write_batch(&df)?,
                }
            }
            Ok(())
        }

        pub fn finish(mut self) -> anyhow::Result<()> {
            if self.sink.is_none() {
                // No rows: the header (CSV) or an empty file with no columns (Parquet).
                self.write(&Batch::default())?;
            }
            match self.sink.as_mut() {
                Some(Sink::Csv(w)) => w.finish()?,
                Some(Sink::Parquet(w)) => {
                    w.finish()?;
                }
                None => {}
            }
            Ok(())
        }
    }

    /// Column builders, one per layout column: values, and which rows have one.
    enum Builder<'b> {
        Bool(Vec<bool>, Vec<bool>),
        I64(Vec<i64>, Vec<bool>),
        U64(Vec<u64>, Vec<bool>),
        F64(Vec<f64>, Vec<bool>),
        Str(Vec<Option<std::borrow::Cow<'b, str>>>),
    }

    /// A column from values and validity (no copy when every row has a value).
    macro_rules! column_of {
        ($name:expr, $v:expr, $valid:expr) => {{
            let (v, valid) = ($v, $valid);
            if valid.iter().all(|&b| b) {
                Column::new($name, v)
            } else {
                let o: Vec<Option<_>> = v
                    .into_iter()
                    .zip(valid)
                    .map(|(x, ok)| ok.then_some(x))
                    .collect();
                Column::new($name, o)
            }
        }};
    }

    /// The batch as a data frame with the layout; rows are numbered from the batch's first in
    /// errors.
    fn frame(
        layout: &Layout,
        maps: &mut HashMap<u64, Vec<usize>>,
        b: &Batch,
    ) -> anyhow::Result<DataFrame> {
        let n = b.len();
        let mut cols: Vec<Builder<'_>> = layout
            .kinds
            .iter()
            .map(|k| match k {
                Kind::Bool => Builder::Bool(vec![false; n], vec![false; n]),
                Kind::I64 => Builder::I64(vec![0; n], vec![false; n]),
                Kind::U64 => Builder::U64(vec![0; n], vec![false; n]),
                Kind::F64 => Builder::F64(vec![0.0; n], vec![false; n]),
                Kind::Str => Builder::Str(vec![None; n]),
            })
            .collect();
        for i in 0..n {
            let (c, cells) = b.row(i);
            let row_no = b.first + i as u64 + 1;
            if !maps.contains_key(&c.id()) {
                if maps.len() >= MAX_SHAPES {
                    maps.clear();
                }
                let map = c
                    .names
                    .iter()
                    .map(|k| {
                        layout.index.get(k).copied().ok_or_else(|| {
                            anyhow::anyhow!(
                                "message {row_no} has a field `{k}` that none of the first {} messages had, so it has no column in this table; export with --format jsonl, or choose columns with --fields",
                                BATCH_ROWS
                            )
                        })
                    })
                    .collect::<anyhow::Result<Vec<_>>>()?;
                maps.insert(c.id(), map);
            }
            let map = &maps[&c.id()];
            for (&j, cell) in map.iter().zip(cells) {
                if !fits(layout.kinds[j], cell) {
                    bail!(
                        "message {row_no}: field `{}` changed type ({cell:?}) from the first {} messages; export with --format jsonl",
                        layout.order[j],
                        BATCH_ROWS
                    );
                }
                match (&mut cols[j], *cell) {
                    (_, Stored::Missing) => {}
                    (Builder::Bool(v, ok), Stored::Bool(x)) => (v[i], ok[i]) = (x, true),
                    (Builder::I64(v, ok), Stored::I64(x)) => (v[i], ok[i]) = (x, true),
                    (Builder::U64(v, ok), Stored::U64(x)) => (v[i], ok[i]) = (x, true),
                    (Builder::F64(v, ok), Stored::F64(x)) => (v[i], ok[i]) = (x, true),
                    (Builder::F64(v, ok), Stored::I64(x)) => (v[i], ok[i]) = (x as f64, true),
                    (Builder::F64(v, ok), Stored::U64(x)) => (v[i], ok[i]) = (x as f64, true),
                    (Builder::Str(v), c) => {
                        v[i] = Some(match c {
                            Stored::Str(a, e) => b.str(a, e).into(),
                            Stored::Bool(x) => x.to_string().into(),
                            Stored::I64(x) => x.to_string().into(),
                            Stored::U64(x) => x.to_string().into(),
                            Stored::F64(x) => x.to_string().into(),
                            Stored::Missing => unreachable!("skipped above"),
                        })
                    }
                    _ => unreachable!("fits() checked the kind"),
                }
            }
        }
        let columns: Vec<Column> = layout
            .order
            .iter()
            .zip(cols)
            .map(|(name, b)| {
                let name = PlSmallStr::from_str(name);
                match b {
                    Builder::Bool(v, ok) => column_of!(name, v, ok),
                    Builder::I64(v, ok) => column_of!(name, v, ok),
                    Builder::U64(v, ok) => column_of!(name, v, ok),
                    Builder::F64(v, ok) => column_of!(name, v, ok),
                    Builder::Str(v) => {
                        let v: Vec<Option<&str>> = v.iter().map(|s| s.as_deref()).collect();
                        Column::new(name, v)
                    }
                }
            })
            .collect();
        Ok(DataFrame::new(n, columns)?)
    }
}
