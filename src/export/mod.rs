//! Messages of one topic as rows of a table: each payload is decoded straight into a batch
//! of rows ([`crate::msg::Decoder::leaves_into`], or a compiled [`crate::msg::Extractor`] for
//! selected fields), and a writer thread hands full batches to a [`Sink`]: a file writer
//! (JSON lines, CSV, Parquet with `tables`) or Arrow record batches (`arrow`, what the Python
//! binding returns). Used by `odocal export` and [`crate::api::export`].

use std::collections::HashMap;
use std::ops::ControlFlow;
use std::sync::Arc;

use anyhow::{bail, Context};

use crate::ingest::{ReadReport, Recording, TopicFilter};
use crate::msg::{header_stamp_path, Decoder, Extractor, FieldPath, Leaves, Scalar, Wire};

pub mod batch;
#[cfg(feature = "arrow")]
pub use batch::arrow::ArrowBatches;
pub use batch::{Sink, Writer};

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
            let e = crate::Error::bad_input(format!(
                "topic {topic} is not in the recording (topics: {})",
                names.join(", ")
            ))
            .on_topic(topic);
            return Err(match rec.paths.as_slice() {
                [p] => e.in_file(p),
                _ => e,
            }
            .into());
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

    /// Decodes one payload into the next row of `batch`. `scratch` and `shape` are reused
    /// buffers. On error the batch is as before.
    fn row_into<'a>(
        &mut self,
        log_time: u64,
        data: &'a [u8],
        batch: &mut batch::Batch,
        scratch: &mut Leaves<'a>,
        shape: &mut Vec<u32>,
    ) -> anyhow::Result<()> {
        match self {
            RowMaker::Full {
                dec,
                stamp,
                shapes,
                last,
                next_id,
            } => {
                let start = batch.begin_row();
                batch.cell(Scalar::U64(log_time));
                if *stamp {
                    batch.cell(Scalar::Missing);
                }
                let base = if *stamp { 2 } else { 1 };
                shape.clear();
                let decoded = dec.leaves_into(data, &mut batch::RowCells { batch, shape });
                if let Err(e) = decoded {
                    batch.abort_row(start);
                    return Err(e.into());
                }
                let info = match shape_info(dec, *stamp, shapes, last, next_id, shape) {
                    Ok(i) => i,
                    Err(e) => {
                        batch.abort_row(start);
                        return Err(e);
                    }
                };
                if *stamp {
                    let cells = batch.row_cells(start);
                    let int = |i: usize| match cells[base + i] {
                        batch::Stored::I64(v) => Some(v),
                        batch::Stored::U64(v) => Some(v as i64),
                        _ => None,
                    };
                    cells[1] = info
                        .stamp_at
                        .and_then(|(a, b)| Some((int(a)?, int(b)?)))
                        .map_or(batch::Stored::Missing, |(s, n)| {
                            batch::Stored::I64(s.wrapping_mul(1_000_000_000).wrapping_add(n))
                        });
                }
                batch.end_row(start, &info.cols);
                Ok(())
            }
            RowMaker::Fields { ex, cols, stamp } => {
                let row = &mut scratch.values;
                row.clear();
                row.push(Scalar::U64(log_time));
                let n = ex.paths().len();
                let base = row.len();
                row.resize(base + n, Scalar::Missing);
                ex.extract(data, &mut row[base..])?;
                if *stamp {
                    // The stamp is compiled last; its column comes first.
                    row[base..].rotate_right(1);
                }
                batch.push(RowRef { cols, values: row });
                Ok(())
            }
        }
    }
}

/// The columns of payloads with `shape` (cached; the last shape first).
fn shape_info(
    dec: &Decoder,
    stamp: bool,
    shapes: &mut HashMap<Vec<u32>, Arc<ShapeInfo>>,
    last: &mut Option<(Vec<u32>, Arc<ShapeInfo>)>,
    next_id: &mut u64,
    shape: &[u32],
) -> anyhow::Result<Arc<ShapeInfo>> {
    // (Length first: most types have no sequence, and slice equality of two empty vectors
    // still calls memcmp.)
    if let Some((s, info)) = last.as_ref() {
        if s.len() == shape.len() && (s.is_empty() || s == shape) {
            return Ok(info.clone());
        }
    }
    let info = match shapes.get(shape) {
        Some(i) => i.clone(),
        None => {
            let leaf_names = dec
                .leaf_names(shape)
                .ok_or_else(|| anyhow::anyhow!("internal: a payload shape without names"))?;
            let at = |n: &str| leaf_names.iter().position(|x| x == n);
            let stamp_at = match (at("header.stamp.sec"), at("header.stamp.nanosec")) {
                (Some(a), Some(b)) if stamp => Some((a, b)),
                _ => None,
            };
            let mut names = vec!["log_time_ns".to_string()];
            if stamp {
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
            shapes.insert(shape.to_vec(), info.clone());
            info
        }
    };
    *last = Some((shape.to_vec(), info.clone()));
    Ok(info)
}

/// Progress is counted in steps of this many messages (reading the clock per message costs
/// more than decoding some of them).
const PROGRESS_STEP: u64 = 4096;

/// Exports `topic` of `rec` into `sink`: the reading thread decodes each payload straight
/// into a batch of rows; full batches go to a writer thread that formats them (two halves
/// side by side) and writes them. At most two batches exist, so memory is flat in the number
/// of messages. Decoding errors stop the export with the topic, log time and reason.
pub fn export_messages<S: Sink>(
    rec: &Recording,
    topic: &str,
    fields: &[String],
    sink: S,
    progress: &indicatif::ProgressBar,
) -> anyhow::Result<(ReadReport, S::Output)> {
    let mut maker = RowMaker::new(rec, topic, fields)?;
    let (to_writer, batches) = std::sync::mpsc::sync_channel::<batch::Batch>(1);
    let (give_back, spare) = std::sync::mpsc::channel::<batch::Batch>();
    std::thread::scope(|scope| {
        let writer = scope.spawn(move || write_batches(sink, batches, give_back));
        let mut handoff = Handoff {
            to_writer,
            spare,
            made: 1,
        };
        let mut current = batch::Batch::default();
        let mut failure: Option<anyhow::Error> = None;
        let mut stopped = false;
        let mut scratch = Leaves::<'static>::default();
        let mut shape: Vec<u32> = Vec::new();
        let mut count = 0u64;
        let report = rec.read(&TopicFilter::topics([topic]), |m| {
            count += 1;
            if count.is_multiple_of(PROGRESS_STEP) {
                progress.inc(PROGRESS_STEP);
            }
            let mut lv = std::mem::take(&mut scratch).recycle();
            let res = maker
                .row_into(m.log_time_ns, m.data, &mut current, &mut lv, &mut shape)
                .with_context(|| {
                    format!("topic {topic}, message at log time {} ns", m.log_time_ns)
                });
            scratch = lv.recycle();
            if let Err(e) = res {
                failure = Some(e);
                return ControlFlow::Break(());
            }
            if current.full() && !handoff.pass_full(&mut current) {
                stopped = true;
                return ControlFlow::Break(());
            }
            ControlFlow::Continue(())
        });
        progress.inc(count % PROGRESS_STEP);
        if failure.is_none() && !stopped && !current.is_empty() {
            let _ = handoff.to_writer.send(current);
        }
        drop(handoff);
        let written = writer
            .join()
            .map_err(|_| anyhow::anyhow!("the output writer panicked"))?;
        // A writer error explains a stopped read; then a decoding error; then the read's own.
        let output = written?;
        if let Some(e) = failure {
            return Err(e);
        }
        if stopped {
            bail!("the output writer stopped");
        }
        Ok((report?, output))
    })
}

/// The writer thread's work: writes each batch into `sink` and hands it back; returns the
/// sink's output.
fn write_batches<S: Sink>(
    sink: S,
    batches: std::sync::mpsc::Receiver<batch::Batch>,
    give_back: std::sync::mpsc::Sender<batch::Batch>,
) -> anyhow::Result<S::Output> {
    let mut w = sink;
    for b in batches {
        w.write(&b)?;
        let _ = give_back.send(b);
    }
    w.finish()
}

/// The reading side's ends of the channels to and from the writer thread.
struct Handoff {
    to_writer: std::sync::mpsc::SyncSender<batch::Batch>,
    /// Batches the writer has written, for reuse.
    spare: std::sync::mpsc::Receiver<batch::Batch>,
    /// Batches made so far.
    made: usize,
}

impl Handoff {
    /// Sends the full batch `current` to the writer and puts an empty one in its place;
    /// false when the writer has gone.
    fn pass_full(&mut self, current: &mut batch::Batch) -> bool {
        // Two batches in all: this one, and the one being written (returned when written),
        // so memory does not grow with the number of rows.
        let next = if self.made < 2 {
            self.made += 1;
            self.spare.try_recv().unwrap_or_default()
        } else {
            match self.spare.recv() {
                Ok(b) => b,
                Err(_) => return false,
            }
        }
        .reset();
        let end = current.end();
        let full = std::mem::replace(current, next.starting_at(end));
        self.to_writer.send(full).is_ok()
    }
}
