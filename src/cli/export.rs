//! `odocal export`: messages of one topic as rows (CSV, Parquet, JSON lines).
//!
//! [`export_messages`] turns a topic into rows and is independent of the output format, so other
//! export modes (e.g. a reconstructed trajectory) can sit beside it and share [`write_rows`].

use std::ops::ControlFlow;
use std::path::PathBuf;

use anyhow::{bail, Context};

use std::collections::HashMap;
use std::sync::Arc;

use super::Outcome;
use crate::ingest::{self, ReadReport, Recording, TopicFilter};
use crate::msg::{header_stamp_path, Decoder, Extractor, FieldPath, Leaves, Scalar, Wire};

mod batch;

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

/// The columns of the rows of one payload shape: names in order. Rows of one shape share
/// one `Columns` (compared by [`Columns::id`]).
#[derive(Debug)]
pub struct Columns {
    id: u64,
    /// Column names, in row order.
    pub names: Vec<String>,
}

impl Columns {
    /// Identity: equal for rows of one shape within one export.
    pub fn id(&self) -> u64 {
        self.id
    }
}

/// One row handed to a sink: `values[i]` is the cell of column `cols.names[i]`;
/// [`Scalar::Missing`] is an absent cell.
#[derive(Clone, Copy)]
pub struct RowRef<'r, 'a> {
    pub cols: &'r Arc<Columns>,
    pub values: &'r [Scalar<'a>],
}

/// Where rows go.
pub type RowSink<'s> = dyn FnMut(RowRef<'_, '_>) -> anyhow::Result<()> + 's;

/// Distinct payload shapes kept before the cache starts over (bounds memory on a topic whose
/// every message has another shape).
const MAX_SHAPES: usize = 256;

/// What a payload shape gives: its columns and where `header.stamp`'s two leaves are.
struct ShapeInfo {
    cols: Arc<Columns>,
    stamp_at: Option<(usize, usize)>,
}

/// Turns one message into a row.
enum RowMaker {
    /// Every field, flattened: `log_time_ns`, `stamp_ns` (types with a header), the leaves.
    Full {
        dec: Decoder,
        stamp: bool,
        shapes: HashMap<Vec<u32>, Arc<ShapeInfo>>,
        last: Option<(Vec<u32>, Arc<ShapeInfo>)>,
        next_id: u64,
    },
    /// Selected fields: `log_time_ns`, `stamp_ns` (types with a header), the fields.
    Fields {
        ex: Extractor,
        cols: Arc<Columns>,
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
                shapes: HashMap::new(),
                last: None,
                next_id: 0,
            });
        }
        let mut paths = fields
            .iter()
            .map(|f| FieldPath::parse(f.trim()))
            .collect::<Result<Vec<_>, _>>()?;
        paths.extend(stamp_path);
        let ex = Extractor::compile(&defs, wire, &paths)
            .with_context(|| format!("topic {topic} ({})", c.msgtype))?;
        let mut names = vec!["log_time_ns".to_string()];
        if stamp {
            names.push("stamp_ns".into());
        }
        names.extend(fields.iter().map(|f| f.trim().to_string()));
        Ok(RowMaker::Fields {
            ex,
            cols: Arc::new(Columns { id: 0, names }),
            stamp,
        })
    }

    /// The row of one payload in `leaves.values` (buffers reused), and its columns.
    fn row<'a>(
        &mut self,
        log_time: u64,
        data: &'a [u8],
        leaves: &mut Leaves<'a>,
    ) -> anyhow::Result<Arc<Columns>> {
        let row = &mut leaves.values;
        row.clear();
        row.push(Scalar::U64(log_time));
        match self {
            RowMaker::Full {
                dec,
                stamp,
                shapes,
                last,
                next_id,
            } => {
                if *stamp {
                    row.push(Scalar::Missing);
                }
                let base = row.len();
                dec.leaves_after(data, leaves, base)?;
                let info = match last {
                    // (Length first: most types have no sequence, and slice equality of two
                    // empty vectors still calls memcmp.)
                    Some((shape, info))
                        if shape.len() == leaves.shape.len()
                            && (shape.is_empty() || *shape == leaves.shape) =>
                    {
                        info.clone()
                    }
                    _ => {
                        let info = match shapes.get(&leaves.shape) {
                            Some(i) => i.clone(),
                            None => {
                                let leaf_names =
                                    dec.leaf_names(&leaves.shape).ok_or_else(|| {
                                        anyhow::anyhow!("internal: a payload shape without names")
                                    })?;
                                let at = |n: &str| leaf_names.iter().position(|x| x == n);
                                let stamp_at =
                                    match (at("header.stamp.sec"), at("header.stamp.nanosec")) {
                                        (Some(a), Some(b)) if *stamp => Some((a, b)),
                                        _ => None,
                                    };
                                let mut names = vec!["log_time_ns".to_string()];
                                if *stamp {
                                    names.push("stamp_ns".into());
                                }
                                names.extend(leaf_names);
                                *next_id += 1;
                                let info = Arc::new(ShapeInfo {
                                    cols: Arc::new(Columns {
                                        id: *next_id,
                                        names,
                                    }),
                                    stamp_at,
                                });
                                if shapes.len() >= MAX_SHAPES {
                                    shapes.clear();
                                }
                                shapes.insert(leaves.shape.clone(), info.clone());
                                info
                            }
                        };
                        *last = Some((leaves.shape.clone(), info.clone()));
                        info
                    }
                };
                if *stamp {
                    let v = &leaves.values;
                    let int = |i: usize| match v[base + i] {
                        Scalar::I64(v) => Some(v),
                        Scalar::U64(v) => Some(v as i64),
                        _ => None,
                    };
                    let ns = info
                        .stamp_at
                        .and_then(|(a, b)| Some((int(a)?, int(b)?)))
                        .map_or(Scalar::Missing, |(s, n)| {
                            Scalar::I64(s.wrapping_mul(1_000_000_000).wrapping_add(n))
                        });
                    leaves.values[1] = ns;
                }
                Ok(info.cols.clone())
            }
            RowMaker::Fields { ex, cols, stamp } => {
                let n = ex.paths().len();
                let base = row.len();
                row.resize(base + n, Scalar::Missing);
                ex.extract(data, &mut row[base..])?;
                if *stamp {
                    // The stamp is compiled last; its column comes first.
                    row[base..].rotate_right(1);
                }
                Ok(cols.clone())
            }
        }
    }
}

/// Progress is counted in steps of this many messages (reading the clock per message costs
/// more than decoding some of them).
const PROGRESS_STEP: u64 = 4096;

/// Reads `topic` and hands one row per message to `sink`. Decoding errors stop the export with
/// the topic, log time and reason.
pub fn export_messages(
    rec: &Recording,
    topic: &str,
    fields: &[String],
    progress: &indicatif::ProgressBar,
    sink: &mut RowSink<'_>,
) -> anyhow::Result<ReadReport> {
    let mut maker = RowMaker::new(rec, topic, fields)?;
    let mut failure: Option<anyhow::Error> = None;
    let mut leaves = Leaves::<'static>::default();
    let mut count = 0u64;
    let report = rec.read(&TopicFilter::topics([topic]), |m| {
        count += 1;
        if count.is_multiple_of(PROGRESS_STEP) {
            progress.inc(PROGRESS_STEP);
        }
        let mut lv = std::mem::take(&mut leaves).recycle();
        let res = maker
            .row(m.log_time_ns, m.data, &mut lv)
            .with_context(|| format!("topic {topic}, message at log time {} ns", m.log_time_ns))
            .and_then(|cols| {
                sink(RowRef {
                    cols: &cols,
                    values: &lv.values,
                })
            });
        leaves = lv.recycle();
        match res {
            Ok(()) => ControlFlow::Continue(()),
            Err(e) => {
                failure = Some(e);
                ControlFlow::Break(())
            }
        }
    })?;
    progress.inc(count % PROGRESS_STEP);
    match failure {
        Some(e) => Err(e),
        None => Ok(report),
    }
}

/// Something that hands rows to a row sink (e.g. [`export_messages`] bound to its arguments).
pub type Producer<'a> = dyn FnMut(&mut RowSink<'_>) -> anyhow::Result<ReadReport> + 'a;

/// Writes the rows as they come, in batches handed to a writer thread (so decoding and
/// formatting run side by side): JSON lines, CSV and Parquet, memory flat in the number of
/// rows. CSV and Parquet columns and their types are those of the first batch.
pub fn write_rows(
    format: TableFormat,
    file: &mut std::fs::File,
    produce: &mut Producer<'_>,
) -> anyhow::Result<ReadReport> {
    if matches!(format, TableFormat::Tum | TableFormat::Json) {
        bail!("--format {format:?} is for trajectories (--trajectory)");
    }
    let (to_writer, batches) = std::sync::mpsc::sync_channel::<batch::Batch>(1);
    let (give_back, spare) = std::sync::mpsc::channel::<batch::Batch>();
    std::thread::scope(|scope| {
        let writer = scope.spawn(move || -> anyhow::Result<()> {
            let mut w = batch::Writer::new(format, file)?;
            for b in batches {
                w.write(&b)?;
                let _ = give_back.send(b);
            }
            w.finish()
        });
        let mut current = batch::Batch::default();
        let mut made = 1;
        let mut sent_ok = true;
        let res = produce(&mut |row| {
            current.push(row);
            if current.full() {
                // Two batches in all: this one, and the one being written (returned when
                // written), so memory does not grow with the number of rows.
                let next = if made < 2 {
                    made += 1;
                    spare.try_recv().unwrap_or_default()
                } else {
                    match spare.recv() {
                        Ok(b) => b,
                        Err(_) => {
                            sent_ok = false;
                            bail!("the output writer stopped");
                        }
                    }
                }
                .reset();
                let end = current.end();
                let full = std::mem::replace(&mut current, next.starting_at(end));
                if to_writer.send(full).is_err() {
                    sent_ok = false;
                    bail!("the output writer stopped");
                }
            }
            Ok(())
        });
        if sent_ok && !current.is_empty() {
            let _ = to_writer.send(current);
        }
        drop(to_writer);
        let written = writer
            .join()
            .map_err(|_| anyhow::anyhow!("the output writer panicked"))?;
        // A writer error explains a stopped producer; otherwise the producer's own error.
        written?;
        res
    })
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
    if args.format == TableFormat::Parquet && !cfg!(feature = "tables") {
        bail!("odocal was built without the `tables` feature: Parquet export is unavailable; use --format csv or jsonl, or rebuild with `--features tables`");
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
