//! `odocal export`: messages of one topic as rows (CSV, Parquet, JSON lines).
//!
//! [`export_messages`] turns a topic into rows and is independent of the output format, so other
//! export modes (e.g. a reconstructed trajectory) can sit beside it and share [`write_rows`].

use std::io::Write;
use std::ops::ControlFlow;
use std::path::PathBuf;

use anyhow::{bail, Context};

use super::Outcome;
use crate::ingest::{self, ReadReport, Recording, TopicFilter};
use crate::msg::{flatten, header_stamp_path, Decoder, Extractor, FieldPath, Scalar, Value, Wire};

/// Output file formats: `csv`, `parquet`, `jsonl` for messages; `tum`, `csv`, `parquet`,
/// `json` for trajectories.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum TableFormat {
    Csv,
    Parquet,
    Jsonl,
    Tum,
    Json,
}

/// Which trajectory `export --trajectory` writes.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrajectoryKind {
    GroundTruth,
    Nominal,
    Umbmark,
    Heading,
}

#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// Recording(s) (see `odocal inspect`).
    #[arg(required = true)]
    pub rec: Vec<PathBuf>,
    /// Topic to export.
    #[arg(
        long,
        required_unless_present = "trajectory",
        conflicts_with = "trajectory"
    )]
    pub topic: Option<String>,
    /// Export a reconstructed trajectory instead of messages (calibrating first where the
    /// trajectory needs it): every run replayed from its measured start pose.
    #[arg(long, value_enum)]
    pub trajectory: Option<TrajectoryKind>,
    /// Config file for --trajectory (as for `calibrate`).
    #[arg(long, requires = "trajectory")]
    pub config: Option<PathBuf>,
    /// Comma-separated field paths (e.g. `angular_velocity.z,position[name=wheel_left]`);
    /// default: every field, flattened.
    #[arg(long, value_delimiter = ',')]
    pub fields: Vec<String>,
    /// Output format.
    #[arg(long, value_enum)]
    pub format: TableFormat,
    /// Output file.
    #[arg(long)]
    pub out: PathBuf,
    /// Overwrite an existing output file.
    #[arg(long)]
    pub force: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    #[command(flatten)]
    pub window: super::input::WindowArgs,
}

/// One cell of a row.
#[derive(Clone, Debug, PartialEq)]
pub enum Cell {
    Bool(bool),
    I64(i64),
    U64(u64),
    F64(f64),
    Str(String),
}

/// A row: named cells in column order.
pub type Row = Vec<(String, Cell)>;

fn cell_of_value(v: &Value) -> Option<Cell> {
    Some(match v {
        Value::Bool(b) => Cell::Bool(*b),
        Value::I8(x) => Cell::I64(i64::from(*x)),
        Value::I16(x) => Cell::I64(i64::from(*x)),
        Value::I32(x) => Cell::I64(i64::from(*x)),
        Value::I64(x) => Cell::I64(*x),
        Value::U8(x) => Cell::U64(u64::from(*x)),
        Value::U16(x) => Cell::U64(u64::from(*x)),
        Value::U32(x) => Cell::U64(u64::from(*x)),
        Value::U64(x) => Cell::U64(*x),
        Value::F32(x) => Cell::F64(f64::from(*x)),
        Value::F64(x) => Cell::F64(*x),
        Value::String(s) => Cell::Str(s.clone()),
        Value::Bytes(_) | Value::Array(_) | Value::Struct(_) => return None,
    })
}

fn cell_of_scalar(s: &Scalar<'_>) -> Option<Cell> {
    Some(match *s {
        Scalar::Missing => return None,
        Scalar::Bool(b) => Cell::Bool(b),
        Scalar::I64(v) => Cell::I64(v),
        Scalar::U64(v) => Cell::U64(v),
        Scalar::F64(v) => Cell::F64(v),
        Scalar::Str(v) => Cell::Str(v.to_string()),
    })
}

/// Turns one message into a row.
enum RowMaker {
    /// Every field, flattened.
    Full { dec: Decoder, stamp: bool },
    /// Selected fields (plus `header.stamp` last when the type has a header).
    Fields {
        ex: Extractor,
        names: Vec<String>,
        stamp: bool,
    },
}

impl RowMaker {
    fn new(rec: &Recording, topic: &str, fields: &[String]) -> anyhow::Result<Self> {
        let conns: Vec<_> = rec.connections_of(topic).collect();
        let Some(c) = conns.first() else {
            let names: Vec<&str> = rec.connections().iter().map(|c| c.topic.as_str()).collect();
            bail!(
                "topic {topic} is not in the recording (topics: {})",
                names.join(", ")
            );
        };
        if conns.iter().any(|o| o.msgtype != c.msgtype) {
            bail!("topic {topic} carries several message types; cannot export it as one table");
        }
        let wire = Wire::from_message_encoding(&c.message_encoding)
            .with_context(|| format!("cannot export topic {topic}"))?;
        let (defs, _) = c
            .definitions()
            .with_context(|| format!("cannot export topic {topic} ({})", c.msgtype))?;
        let stamp_path = header_stamp_path(&defs);
        let stamp = stamp_path.is_some();
        if fields.is_empty() {
            return Ok(RowMaker::Full {
                dec: Decoder::new(&defs, wire)?,
                stamp,
            });
        }
        let mut paths = fields
            .iter()
            .map(|f| FieldPath::parse(f.trim()))
            .collect::<Result<Vec<_>, _>>()?;
        paths.extend(stamp_path);
        let ex = Extractor::compile(&defs, wire, &paths)
            .with_context(|| format!("topic {topic} ({})", c.msgtype))?;
        let names = fields.iter().map(|f| f.trim().to_string()).collect();
        Ok(RowMaker::Fields { ex, names, stamp })
    }

    fn row(&self, log_time: u64, data: &[u8]) -> anyhow::Result<Row> {
        let mut row: Row = vec![("log_time_ns".into(), Cell::U64(log_time))];
        match self {
            RowMaker::Full { dec, stamp } => {
                let v = dec.decode(data)?;
                if *stamp {
                    let sec = v
                        .get("header")
                        .and_then(|h| h.get("stamp"))
                        .and_then(|s| s.get("sec"));
                    let ns = v
                        .get("header")
                        .and_then(|h| h.get("stamp"))
                        .and_then(|s| s.get("nanosec"));
                    if let (Some(s), Some(n)) =
                        (sec.and_then(Value::as_f64), ns.and_then(Value::as_f64))
                    {
                        row.push((
                            "stamp_ns".into(),
                            Cell::I64(s as i64 * 1_000_000_000 + n as i64),
                        ));
                    }
                }
                for (name, val) in flatten(&v) {
                    if let Some(c) = cell_of_value(&val) {
                        row.push((name, c));
                    }
                }
            }
            RowMaker::Fields { ex, names, stamp } => {
                let mut out = vec![Scalar::Missing; ex.paths().len()];
                ex.extract(data, &mut out)?;
                if *stamp {
                    if let Some(c) = out.last().and_then(cell_of_scalar) {
                        row.push(("stamp_ns".into(), c));
                    }
                }
                for (name, s) in names.iter().zip(&out) {
                    if let Some(c) = cell_of_scalar(s) {
                        row.push((name.clone(), c));
                    }
                }
            }
        }
        Ok(row)
    }
}

/// Reads `topic` and hands one row per message to `sink`. Decoding errors stop the export with
/// the topic, log time and reason.
pub fn export_messages(
    rec: &Recording,
    topic: &str,
    fields: &[String],
    progress: &indicatif::ProgressBar,
    sink: &mut dyn FnMut(Row) -> anyhow::Result<()>,
) -> anyhow::Result<ReadReport> {
    let maker = RowMaker::new(rec, topic, fields)?;
    let mut failure: Option<anyhow::Error> = None;
    let report = rec.read(&TopicFilter::topics([topic]), |m| {
        progress.inc(1);
        let res = maker
            .row(m.log_time_ns, m.data)
            .with_context(|| format!("topic {topic}, message at log time {} ns", m.log_time_ns))
            .and_then(&mut *sink);
        match res {
            Ok(()) => ControlFlow::Continue(()),
            Err(e) => {
                failure = Some(e);
                ControlFlow::Break(())
            }
        }
    })?;
    match failure {
        Some(e) => Err(e),
        None => Ok(report),
    }
}

/// Writes a JSON value for a cell (numbers exact; non-finite floats as null).
fn json_cell(c: &Cell) -> serde_json::Value {
    match c {
        Cell::Bool(b) => (*b).into(),
        Cell::I64(v) => (*v).into(),
        Cell::U64(v) => (*v).into(),
        Cell::F64(v) => {
            serde_json::Number::from_f64(*v).map_or(serde_json::Value::Null, Into::into)
        }
        Cell::Str(s) => s.clone().into(),
    }
}

/// Writes one JSON object per row.
/// Writes one JSON object per row, keys in column order.
fn write_jsonl_row(w: &mut impl Write, row: &Row) -> anyhow::Result<()> {
    w.write_all(b"{")?;
    for (i, (k, c)) in row.iter().enumerate() {
        if i > 0 {
            w.write_all(b",")?;
        }
        serde_json::to_writer(&mut *w, k)?;
        w.write_all(b":")?;
        serde_json::to_writer(&mut *w, &json_cell(c))?;
    }
    w.write_all(b"}\n")?;
    Ok(())
}

/// Something that hands rows to a row sink (e.g. [`export_messages`] bound to its arguments).
pub type Producer<'a> =
    dyn FnMut(&mut dyn FnMut(Row) -> anyhow::Result<()>) -> anyhow::Result<ReadReport> + 'a;

/// Writes the rows as they come: JSON lines one by one, CSV and Parquet in batches of
/// 8192 rows (memory flat in the number of rows; the columns and their
/// types are those of the first batch).
pub fn write_rows(
    format: TableFormat,
    file: &mut std::fs::File,
    produce: &mut Producer<'_>,
) -> anyhow::Result<ReadReport> {
    match format {
        TableFormat::Jsonl => {
            let mut w = std::io::BufWriter::new(&mut *file);
            let report = produce(&mut |row| write_jsonl_row(&mut w, &row))?;
            w.flush()?;
            Ok(report)
        }
        TableFormat::Csv | TableFormat::Parquet => {
            let mut w = tables::TableWriter::new(format, file);
            let report = produce(&mut |row| w.push(row))?;
            w.finish()?;
            Ok(report)
        }
        TableFormat::Tum | TableFormat::Json => {
            bail!("--format {format:?} is for trajectories (--trajectory)")
        }
    }
}

fn progress_bar(rec: &Recording, topic: &str, quiet: bool) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    if quiet || !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let total: u64 = rec.connections_of(topic).map(|c| c.message_count).sum();
    let pb = indicatif::ProgressBar::new(total);
    if let Ok(style) =
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} messages {eta}")
    {
        pb.set_style(style);
    }
    pb
}

pub fn run(args: &Args) -> anyhow::Result<Outcome> {
    if let Some(kind) = args.trajectory {
        return export_trajectory(args, kind);
    }
    let topic = args.topic.clone().unwrap_or_default();
    let args = &Args {
        topic: Some(topic.clone()),
        ..args.clone()
    };
    if matches!(args.format, TableFormat::Tum | TableFormat::Json) {
        bail!("--format {:?} is for trajectories (--trajectory); messages export as csv, parquet or jsonl", args.format);
    }
    if args.format != TableFormat::Jsonl && !cfg!(feature = "tables") {
        bail!("odocal was built without the `tables` feature: CSV/Parquet export is unavailable; use --format jsonl or rebuild with `--features tables`");
    }
    let tmp = crate::output::atomic::TempTarget::new(&args.out, args.force)?;
    let mut file = tmp.create_file()?;
    let mut rec = ingest::open(&args.rec)?;
    args.window.apply(&mut rec)?;
    let pb = progress_bar(&rec, &topic, args.quiet);
    let report = write_rows(args.format, &mut file, &mut |sink| {
        export_messages(&rec, &topic, &args.fields, &pb, sink)
    })?;
    pb.finish_and_clear();
    file.sync_all()
        .with_context(|| format!("cannot write {}", tmp.path().display()))?;
    drop(file);
    crate::output::atomic::test_stall_point();
    tmp.commit()?;
    for w in &report.warnings {
        eprintln!("warning: {w}");
    }
    Ok(if report.data_loss {
        Outcome::DataLoss
    } else {
        Outcome::Clean
    })
}

#[cfg(feature = "tables")]
mod tables {
    use super::{Cell, Row, TableFormat};
    use anyhow::bail;
    use polars::prelude::*;
    use std::collections::HashMap;

    /// Rows per batch written.
    pub const BATCH_ROWS: usize = 8192;

    enum Sink<'f> {
        Csv(polars::io::csv::write::BatchedWriter<&'f mut std::fs::File>),
        // Boxed: the Parquet writer is several times the size of the CSV one.
        Parquet(Box<polars::io::parquet::write::BatchedWriter<&'f mut std::fs::File>>),
    }

    /// The columns fixed by the first batch.
    struct Layout {
        order: Vec<String>,
        index: HashMap<String, usize>,
        kinds: Vec<Kind>,
    }

    /// Streams rows into a CSV or Parquet file in batches.
    pub struct TableWriter<'f> {
        format: TableFormat,
        file: Option<&'f mut std::fs::File>,
        rows: Vec<Row>,
        layout: Option<Layout>,
        sink: Option<Sink<'f>>,
        written: u64,
    }

    impl<'f> TableWriter<'f> {
        pub fn new(format: TableFormat, file: &'f mut std::fs::File) -> Self {
            TableWriter {
                format,
                file: Some(file),
                rows: Vec::with_capacity(BATCH_ROWS),
                layout: None,
                sink: None,
                written: 0,
            }
        }

        pub fn push(&mut self, row: Row) -> anyhow::Result<()> {
            self.rows.push(row);
            if self.rows.len() >= BATCH_ROWS {
                self.flush()?;
            }
            Ok(())
        }

        fn flush(&mut self) -> anyhow::Result<()> {
            if self.rows.is_empty() && self.sink.is_some() {
                return Ok(());
            }
            let layout = self.layout.get_or_insert_with(|| Layout::of(&self.rows));
            let mut df = layout.frame(&self.rows, self.written)?;
            self.written += self.rows.len() as u64;
            self.rows.clear();
            if self.sink.is_none() {
                let file = self.file.take().expect("file until the first batch");
                let schema = df.schema().as_ref().clone();
                self.sink = Some(match self.format {
                    TableFormat::Csv => Sink::Csv(CsvWriter::new(file).batched(&schema)?),
                    _ => Sink::Parquet(Box::new(ParquetWriter::new(file).batched(&schema)?)),
                });
            }
            if df.height() > 0 {
                df.rechunk_mut();
                match self.sink.as_mut().expect("opened above") {
                    Sink::Csv(w) => w.write_batch(&df)?,
                    Sink::Parquet(w) => w.write_batch(&df)?,
                }
            }
            Ok(())
        }

        pub fn finish(mut self) -> anyhow::Result<()> {
            self.flush()?;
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

    #[derive(Clone, Copy, Debug, PartialEq, Eq)]
    enum Kind {
        Bool,
        I64,
        U64,
        F64,
        Str,
    }

    impl Layout {
        /// Union of the rows' columns in first-seen order, typed by their cells.
        fn of(rows: &[Row]) -> Layout {
            let mut order: Vec<String> = Vec::new();
            let mut index: HashMap<String, usize> = HashMap::new();
            let mut seen: Vec<Vec<&Cell>> = Vec::new();
            for row in rows {
                for (k, c) in row {
                    let i = *index.entry(k.clone()).or_insert_with(|| {
                        order.push(k.clone());
                        seen.push(Vec::new());
                        order.len() - 1
                    });
                    seen[i].push(c);
                }
            }
            let kinds = seen.iter().map(|cells| kind_of(cells)).collect();
            Layout {
                order,
                index,
                kinds,
            }
        }

        /// The rows as a data frame with this layout; rows are numbered from `first` in errors.
        fn frame(&self, rows: &[Row], first: u64) -> anyhow::Result<DataFrame> {
            let mut cols: Vec<Vec<Option<&Cell>>> = vec![vec![None; rows.len()]; self.order.len()];
            for (i, row) in rows.iter().enumerate() {
                for (k, c) in row {
                    let Some(&j) = self.index.get(k) else {
                        bail!(
                            "message {} has a field `{k}` that none of the first {} messages had, so it has no column in this table; export with --format jsonl, or choose columns with --fields",
                            first + i as u64 + 1,
                            BATCH_ROWS
                        );
                    };
                    if !fits(self.kinds[j], c) {
                        bail!(
                            "message {}: field `{k}` changed type ({c:?}) from the first {} messages; export with --format jsonl",
                            first + i as u64 + 1,
                            BATCH_ROWS
                        );
                    }
                    cols[j][i] = Some(c);
                }
            }
            let columns: Vec<Column> = self
                .order
                .iter()
                .zip(&cols)
                .zip(&self.kinds)
                .map(|((name, cells), &kind)| column(name, cells, kind))
                .collect();
            Ok(DataFrame::new(rows.len(), columns)?)
        }
    }

    fn kind_of(cells: &[&Cell]) -> Kind {
        let all = |f: fn(&Cell) -> bool| cells.iter().all(|c| f(c));
        if all(|c| matches!(c, Cell::Bool(_))) {
            Kind::Bool
        } else if all(|c| matches!(c, Cell::I64(_))) {
            Kind::I64
        } else if all(|c| matches!(c, Cell::U64(_))) {
            Kind::U64
        } else if all(|c| matches!(c, Cell::F64(_) | Cell::I64(_) | Cell::U64(_))) {
            Kind::F64
        } else {
            Kind::Str
        }
    }

    fn fits(kind: Kind, c: &Cell) -> bool {
        match kind {
            Kind::Bool => matches!(c, Cell::Bool(_)),
            Kind::I64 => matches!(c, Cell::I64(_)),
            Kind::U64 => matches!(c, Cell::U64(_)),
            Kind::F64 => matches!(c, Cell::F64(_) | Cell::I64(_) | Cell::U64(_)),
            Kind::Str => true,
        }
    }

    fn column(name: &str, cells: &[Option<&Cell>], kind: Kind) -> Column {
        let name = PlSmallStr::from_str(name);
        match kind {
            Kind::Bool => {
                let v: Vec<Option<bool>> = cells
                    .iter()
                    .map(|c| match c {
                        Some(Cell::Bool(b)) => Some(*b),
                        _ => None,
                    })
                    .collect();
                Column::new(name, v)
            }
            Kind::I64 => {
                let v: Vec<Option<i64>> = cells
                    .iter()
                    .map(|c| match c {
                        Some(Cell::I64(x)) => Some(*x),
                        _ => None,
                    })
                    .collect();
                Column::new(name, v)
            }
            Kind::U64 => {
                let v: Vec<Option<u64>> = cells
                    .iter()
                    .map(|c| match c {
                        Some(Cell::U64(x)) => Some(*x),
                        _ => None,
                    })
                    .collect();
                Column::new(name, v)
            }
            Kind::F64 => {
                let v: Vec<Option<f64>> = cells
                    .iter()
                    .map(|c| match c {
                        Some(Cell::F64(x)) => Some(*x),
                        Some(Cell::I64(x)) => Some(*x as f64),
                        Some(Cell::U64(x)) => Some(*x as f64),
                        _ => None,
                    })
                    .collect();
                Column::new(name, v)
            }
            Kind::Str => {
                let v: Vec<Option<String>> = cells
                    .iter()
                    .map(|c| {
                        c.map(|c| match c {
                            Cell::Str(s) => s.clone(),
                            Cell::Bool(b) => b.to_string(),
                            Cell::I64(x) => x.to_string(),
                            Cell::U64(x) => x.to_string(),
                            Cell::F64(x) => x.to_string(),
                        })
                    })
                    .collect();
                Column::new(name, v)
            }
        }
    }
}
#[cfg(not(feature = "tables"))]
mod tables {
    use super::{Row, TableFormat};

    /// Refuses: CSV/Parquet need the `tables` feature.
    pub struct TableWriter;

    impl TableWriter {
        pub fn new(_: TableFormat, _: &mut std::fs::File) -> Self {
            TableWriter
        }

        pub fn push(&mut self, _: Row) -> anyhow::Result<()> {
            anyhow::bail!("odocal was built without the `tables` feature: CSV/Parquet export is unavailable; use --format jsonl")
        }

        pub fn finish(self) -> anyhow::Result<()> {
            anyhow::bail!("odocal was built without the `tables` feature: CSV/Parquet export is unavailable; use --format jsonl")
        }
    }
}

/// `export --trajectory`: load, calibrate where needed, replay, and write one trajectory.
fn export_trajectory(args: &Args, kind: TrajectoryKind) -> anyhow::Result<Outcome> {
    use crate::calibrate::scene::{method_trajectory, truth_trajectory};
    use crate::output::trajectory::{write_trajectory, TrajectoryFormat};
    let format = match args.format {
        TableFormat::Tum => TrajectoryFormat::Tum,
        TableFormat::Csv => TrajectoryFormat::Csv,
        TableFormat::Parquet => TrajectoryFormat::Parquet,
        TableFormat::Json | TableFormat::Jsonl => TrajectoryFormat::Json,
    };
    crate::output::atomic::check_target(&args.out, args.force)?;
    let cfg = super::input::load_config(&args.config)?;
    args.window.set_threads();
    let loaded = crate::calibrate::session::load_all_in(
        &args.rec,
        &cfg,
        false,
        args.quiet,
        &args.window.spec(),
    )?;
    let l = &loaded[0];
    let mut opt = crate::calibrate::session::options(&cfg);
    opt.estimate = !matches!(kind, TrajectoryKind::GroundTruth | TrajectoryKind::Nominal);
    let c = crate::calibrate::pipeline::calibrate(&l.signals, &opt);
    let traj = match kind {
        TrajectoryKind::GroundTruth => truth_trajectory(&c, &l.signals).ok_or_else(|| {
            anyhow::anyhow!("{}: no ground-truth topic found (see `odocal inspect`; set [ground_truth] in a config)", l.names.join(", "))
        })?,
        TrajectoryKind::Nominal => method_trajectory(&c, &l.signals, "nominal", &opt.belief),
        TrajectoryKind::Umbmark | TrajectoryKind::Heading => {
            let (name, est) = if kind == TrajectoryKind::Umbmark { ("umbmark", &c.umbmark) } else { ("heading", &c.heading) };
            let est = est.as_ref().ok_or_else(|| {
                anyhow::anyhow!("no {name} estimate from {}, so no {name} trajectory: {}", l.names.join(", "), crate::diagnosis::Diagnoses::joined(&c.warnings))
            })?;
            method_trajectory(&c, &l.signals, name, &est.params)
        }
    };
    write_trajectory(&traj, &args.out, format, args.force)?;
    eprintln!("wrote {} ({} poses)", args.out.display(), traj.t_ns.len());
    Ok(if l.data_loss {
        Outcome::DataLoss
    } else {
        Outcome::Clean
    })
}
