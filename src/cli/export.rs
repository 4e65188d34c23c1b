//! `odocal export`: messages of one topic as rows (CSV, Parquet, JSON lines).
//!
//! [`export_messages`] turns a topic into rows and is independent of the output format, so other
//! export modes (e.g. a reconstructed trajectory) can sit beside it and share [`write_rows`].

use std::io::Write;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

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

/// A temporary file beside `out`, renamed onto it by [`finish_output`].
fn temp_beside(out: &Path, force: bool) -> anyhow::Result<tempfile::NamedTempFile> {
    if out.exists() && !force {
        bail!("{} exists; pass --force to overwrite it", out.display());
    }
    let dir = out
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    tempfile::Builder::new()
        .prefix(".odocal-export-")
        .tempfile_in(dir)
        .with_context(|| format!("cannot create a temporary file in {}", dir.display()))
}

fn finish_output(tmp: tempfile::NamedTempFile, out: &Path, force: bool) -> anyhow::Result<()> {
    let res = if force {
        tmp.persist(out)
    } else {
        tmp.persist_noclobber(out)
    };
    res.map_err(|e| anyhow::anyhow!("cannot write {}: {}", out.display(), e.error))?;
    Ok(())
}

/// Something that hands rows to a row sink (e.g. [`export_messages`] bound to its arguments).
pub type Producer<'a> =
    dyn FnMut(&mut dyn FnMut(Row) -> anyhow::Result<()>) -> anyhow::Result<ReadReport> + 'a;

/// Rows of a table format are buffered and written at the end; JSON lines are streamed.
pub fn write_rows(
    format: TableFormat,
    tmp: &mut tempfile::NamedTempFile,
    produce: &mut Producer<'_>,
) -> anyhow::Result<ReadReport> {
    match format {
        TableFormat::Jsonl => {
            let mut w = std::io::BufWriter::new(tmp.as_file_mut());
            let report = produce(&mut |row| write_jsonl_row(&mut w, &row))?;
            w.flush()?;
            Ok(report)
        }
        TableFormat::Csv | TableFormat::Parquet => {
            let mut rows = Vec::new();
            let report = produce(&mut |row| {
                rows.push(row);
                Ok(())
            })?;
            tables::write(format, tmp.as_file_mut(), &rows)?;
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
    let mut tmp = temp_beside(&args.out, args.force)?;
    let rec = ingest::open(&args.rec)?;
    let pb = progress_bar(&rec, &topic, args.quiet);
    let report = write_rows(args.format, &mut tmp, &mut |sink| {
        export_messages(&rec, &topic, &args.fields, &pb, sink)
    })?;
    pb.finish_and_clear();
    finish_output(tmp, &args.out, args.force)?;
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
    use polars::prelude::*;
    use std::collections::HashMap;

    /// Union of the rows' columns in first-seen order, typed by their cells.
    pub fn write(
        format: TableFormat,
        file: &mut std::fs::File,
        rows: &[Row],
    ) -> anyhow::Result<()> {
        let mut order: Vec<String> = Vec::new();
        let mut index: HashMap<String, usize> = HashMap::new();
        for row in rows {
            for (k, _) in row {
                if !index.contains_key(k) {
                    index.insert(k.clone(), order.len());
                    order.push(k.clone());
                }
            }
        }
        let mut cols: Vec<Vec<Option<&Cell>>> = vec![vec![None; rows.len()]; order.len()];
        for (i, row) in rows.iter().enumerate() {
            for (k, c) in row {
                cols[index[k]][i] = Some(c);
            }
        }
        let columns: Vec<Column> = order
            .iter()
            .zip(&cols)
            .map(|(name, cells)| column(name, cells))
            .collect();
        let mut df = DataFrame::new_infer_height(columns)?;
        match format {
            TableFormat::Csv => CsvWriter::new(file).finish(&mut df)?,
            TableFormat::Parquet => {
                ParquetWriter::new(file).finish(&mut df)?;
            }
            TableFormat::Jsonl | TableFormat::Tum | TableFormat::Json => {
                unreachable!("streamed or refused before")
            }
        }
        Ok(())
    }

    fn column(name: &str, cells: &[Option<&Cell>]) -> Column {
        let name = PlSmallStr::from_str(name);
        let all = |f: fn(&Cell) -> bool| cells.iter().flatten().all(|c| f(c));
        if all(|c| matches!(c, Cell::Bool(_))) {
            let v: Vec<Option<bool>> = cells
                .iter()
                .map(|c| match c {
                    Some(Cell::Bool(b)) => Some(*b),
                    _ => None,
                })
                .collect();
            Column::new(name, v)
        } else if all(|c| matches!(c, Cell::I64(_))) {
            let v: Vec<Option<i64>> = cells
                .iter()
                .map(|c| match c {
                    Some(Cell::I64(x)) => Some(*x),
                    _ => None,
                })
                .collect();
            Column::new(name, v)
        } else if all(|c| matches!(c, Cell::U64(_))) {
            let v: Vec<Option<u64>> = cells
                .iter()
                .map(|c| match c {
                    Some(Cell::U64(x)) => Some(*x),
                    _ => None,
                })
                .collect();
            Column::new(name, v)
        } else if all(|c| matches!(c, Cell::F64(_) | Cell::I64(_) | Cell::U64(_))) {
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
        } else {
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

#[cfg(not(feature = "tables"))]
mod tables {
    use super::{Row, TableFormat};

    pub fn write(_: TableFormat, _: &mut std::fs::File, _: &[Row]) -> anyhow::Result<()> {
        anyhow::bail!("odocal was built without the `tables` feature: CSV/Parquet export is unavailable; use --format jsonl")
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
    let loaded = super::input::load_all(&args.rec, &cfg, false, args.quiet)?;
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
                anyhow::anyhow!("no {name} estimate from {}, so no {name} trajectory: {}", l.names.join(", "), c.warnings.join("; "))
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
