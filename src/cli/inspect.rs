//! `odocal inspect`: what a recording holds (format, compression, time range, and per topic
//! type, count, rate, definition source, encoding). Does not read message payloads.

use std::path::PathBuf;

use super::Outcome;
use crate::ingest::{self, Connection, Recording};
pub use crate::msg::DefinitionSource;
use crate::msg::Wire;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Recording(s): MCAP files, ROS1 bags, rosbag2 directories or storage files. Files
    /// whose time ranges overlap or follow each other (split bags) are one recording; files
    /// far apart in time are shown one recording after the other.
    #[arg(required = true)]
    pub rec: Vec<PathBuf>,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Config file (as for `calibrate`) for the role assignment shown.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// With --start/--end the messages in the window are counted (reading only the chunks
    /// that overlap it); without, counts come from the summary.
    #[command(flatten)]
    pub window: super::input::WindowArgs,
    /// Read every chunk and record of every file (like `mcap doctor`): decompression, CRCs,
    /// record lengths, message counts against the index; report what is damaged and which
    /// time ranges and topics are lost; exit 3 when anything is.
    #[arg(long)]
    pub check: bool,
}

/// What `--check` found.
#[derive(Debug, Default, serde::Serialize)]
pub struct CheckReport {
    pub messages_read: u64,
    /// Every problem met while reading.
    pub problems: Vec<String>,
    /// Damaged chunks: file, time range and topics lost.
    pub lost: Vec<ingest::LostRange>,
    /// Topics whose messages read differ from the count in the file's index/summary.
    pub count_mismatches: Vec<CountMismatch>,
    /// Nothing lost.
    pub ok: bool,
}

/// A topic whose read count differs from the index.
#[derive(Debug, serde::Serialize)]
pub struct CountMismatch {
    pub topic: String,
    pub indexed: u64,
    pub read: u64,
}

/// Reads everything and compares with the index.
pub fn check(rec: &Recording) -> anyhow::Result<CheckReport> {
    let mut counts = vec![0u64; rec.connections().len()];
    let read = rec.read(&ingest::TopicFilter::All, |m| {
        counts[m.connection.id as usize] += 1;
        std::ops::ControlFlow::Continue(())
    })?;
    let mut out = CheckReport {
        messages_read: read.messages_read,
        problems: read.warnings.iter().map(|w| w.to_string()).collect(),
        lost: read.lost.clone(),
        ..CheckReport::default()
    };
    if rec.window().is_all() {
        for c in rec.connections() {
            let n = counts[c.id as usize];
            if n != c.message_count {
                out.count_mismatches.push(CountMismatch {
                    topic: c.topic.clone(),
                    indexed: c.message_count,
                    read: n,
                });
            }
        }
    }
    out.ok = !read.data_loss && out.count_mismatches.is_empty();
    Ok(out)
}

fn print_check(c: &CheckReport) {
    outln!("\nCheck (every chunk and record read):");
    outln!("  messages read: {}", c.messages_read);
    for p in &c.problems {
        outln!("  problem: {p}");
    }
    for l in &c.lost {
        outln!(
            "  lost: {} from {} to {} s ({:.3} s) on {}",
            l.file.display(),
            secs(Some(l.start_ns)),
            secs(Some(l.end_ns)),
            l.end_ns.saturating_sub(l.start_ns) as f64 * 1e-9,
            if l.topics.is_empty() {
                "unknown topics".to_string()
            } else {
                l.topics.join(", ")
            }
        );
    }
    for m in &c.count_mismatches {
        outln!(
            "  {}: the index lists {} messages, {} were read",
            m.topic,
            m.indexed,
            m.read
        );
    }
    outln!(
        "  result: {}",
        if c.ok { "intact" } else { "DAMAGED (exit 3)" }
    );
}

/// One line of the per-topic table.
#[derive(Debug, serde::Serialize)]
pub struct TopicInfo {
    pub name: String,
    #[serde(rename = "type")]
    pub msgtype: String,
    pub count: u64,
    pub rate_hz: f64,
    pub message_encoding: String,
    pub schema_encoding: String,
    pub definition_source: DefinitionSource,
    /// Why the topic cannot be decoded, if it cannot.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub problem: Option<String>,
}

/// The whole report.
#[derive(Debug, serde::Serialize)]
pub struct Report {
    pub format: ingest::Format,
    pub files: Vec<PathBuf>,
    pub compression: Vec<String>,
    pub start_ns: Option<u64>,
    pub end_ns: Option<u64>,
    pub duration_s: f64,
    pub message_count: u64,
    pub topics: Vec<TopicInfo>,
    pub warnings: Vec<String>,
    pub data_loss: bool,
    /// How the given files were joined into this recording.
    pub joined: ingest::Joined,
}

/// Builds the report of an opened recording.
pub fn report(rec: &Recording) -> Report {
    let duration_s = rec.duration_ns() as f64 * 1e-9;
    let topics = rec
        .connections()
        .iter()
        .map(|c| topic_info(c, duration_s))
        .collect();
    Report {
        format: rec.format,
        files: rec.files.clone(),
        compression: rec.compression.iter().cloned().collect(),
        start_ns: rec.start_ns,
        end_ns: rec.end_ns,
        duration_s,
        message_count: rec.message_count(),
        topics,
        warnings: rec.open_warnings().iter().map(|w| w.to_string()).collect(),
        data_loss: rec.open_warnings().iter().any(|w| w.data_loss),
        joined: if rec.files.len() > 1 {
            if rec.overlapping() {
                ingest::Joined::Overlapping
            } else {
                ingest::Joined::Consecutive
            }
        } else {
            ingest::Joined::Single
        },
    }
}

fn topic_info(c: &Connection, duration_s: f64) -> TopicInfo {
    let (source, problem) = match c.definitions() {
        Ok((_, s)) => (s, None),
        Err(e) => (
            if c.definition.trim().is_empty() {
                DefinitionSource::Missing
            } else {
                DefinitionSource::Embedded
            },
            Some(e.to_string()),
        ),
    };
    let problem = match Wire::from_message_encoding(&c.message_encoding) {
        Err(e) => Some(e.to_string()),
        Ok(_) => problem,
    };
    TopicInfo {
        name: c.topic.clone(),
        msgtype: c.msgtype.clone(),
        count: c.message_count,
        rate_hz: if duration_s > 0.0 && c.message_count > 1 {
            (c.message_count - 1) as f64 / duration_s
        } else {
            0.0
        },
        message_encoding: c.message_encoding.clone(),
        schema_encoding: c.schema_encoding.clone(),
        definition_source: source,
        problem,
    }
}

/// Formats a nanosecond timestamp as seconds.
fn secs(t: Option<u64>) -> String {
    t.map_or("-".into(), |t| {
        format!("{}.{:09}", t / 1_000_000_000, t % 1_000_000_000)
    })
}

fn print_table(r: &Report) {
    outln!("format:      {}", r.format);
    for f in &r.files {
        outln!("file:        {}", f.display());
    }
    if r.files.len() > 1 {
        outln!("joined:      {}", r.joined.describe(r.files.len()));
    }
    outln!("compression: {}", r.compression.join(", "));
    outln!("start:       {} s", secs(r.start_ns));
    outln!("end:         {} s", secs(r.end_ns));
    outln!("duration:    {:.3} s", r.duration_s);
    outln!("messages:    {}", r.message_count);
    outln!();
    outln!(
        "{:<32} {:<36} {:>9} {:>9}  {:<9} {:<8}",
        "topic",
        "type",
        "count",
        "rate Hz",
        "def",
        "encoding"
    );
    for t in &r.topics {
        let def = match t.definition_source {
            DefinitionSource::Embedded => "embedded",
            DefinitionSource::BuiltIn => "built-in",
            DefinitionSource::Missing => "missing",
        };
        outln!(
            "{:<32} {:<36} {:>9} {:>9.2}  {:<9} {:<8}",
            t.name,
            t.msgtype,
            t.count,
            t.rate_hz,
            def,
            t.message_encoding
        );
    }
    let problems: Vec<&TopicInfo> = r.topics.iter().filter(|t| t.problem.is_some()).collect();
    if !problems.is_empty() {
        outln!("\ncannot be decoded:");
        for t in problems {
            outln!("  {}: {}", t.name, t.problem.as_deref().unwrap_or_default());
        }
    }
}

pub fn run(args: &Args) -> anyhow::Result<Outcome> {
    let groups = ingest::open_grouped(&args.rec)?;
    let cfg = super::input::load_config(&args.config)?;
    let mut data_loss = false;
    let mut json = Vec::new();
    let n = groups.len();
    for (k, mut g) in groups.into_iter().enumerate() {
        args.window.apply(&mut g.recording)?;
        let mut r = report(&g.recording);
        r.joined = g.info.joined;
        if !g.recording.window().is_all() {
            count_in_window(&g.recording, &mut r)?;
        }
        let checked = if args.check {
            let c = check(&g.recording)?;
            data_loss |= !c.ok;
            Some(c)
        } else {
            None
        };
        data_loss |= r.data_loss;
        let infos = crate::calibrate::extract::topic_infos(&g.recording);
        let roles = crate::calibrate::roles::assign(&infos, &cfg);
        if args.json {
            let mut v = serde_json::to_value(&r)?;
            v["roles"] = match &roles {
                Ok(roles) => serde_json::to_value(roles)?,
                Err(e) => serde_json::json!({"error": format!("{e:#}")}),
            };
            if let Some(c) = &checked {
                v["check"] = serde_json::to_value(c)?;
            }
            json.push(v);
        } else {
            if n > 1 {
                if k > 0 {
                    outln!();
                }
                outln!(
                    "== recording {} of {n} (separate in time: analysed as separate sessions, pooled unless --each)",
                    k + 1
                );
            }
            print_table(&r);
            print_roles(&roles);
            if let Some(c) = &checked {
                print_check(c);
            }
        }
        for w in &r.warnings {
            eprintln!("warning: {w}");
        }
    }
    if args.json {
        let v = if json.len() == 1 {
            json.remove(0)
        } else {
            serde_json::json!({ "recordings": json })
        };
        outln!("{}", serde_json::to_string_pretty(&v)?);
    }
    Ok(if data_loss {
        Outcome::DataLoss
    } else {
        Outcome::Clean
    })
}

/// Replaces the summary's counts and time range by those of the messages in the window.
fn count_in_window(rec: &Recording, r: &mut Report) -> anyhow::Result<()> {
    let mut counts = vec![0u64; rec.connections().len()];
    let (mut first, mut last) = (None::<u64>, None::<u64>);
    let read = rec.read(&ingest::TopicFilter::All, |m| {
        counts[m.connection.id as usize] += 1;
        first = Some(first.map_or(m.log_time_ns, |f| f.min(m.log_time_ns)));
        last = Some(last.map_or(m.log_time_ns, |l| l.max(m.log_time_ns)));
        std::ops::ControlFlow::Continue(())
    })?;
    r.start_ns = first;
    r.end_ns = last;
    r.duration_s = match (first, last) {
        (Some(a), Some(b)) => (b - a) as f64 * 1e-9,
        _ => 0.0,
    };
    r.message_count = counts.iter().sum();
    r.topics = rec
        .connections()
        .iter()
        .map(|c| {
            let c = Connection {
                message_count: counts[c.id as usize],
                ..c.clone()
            };
            topic_info(&c, r.duration_s)
        })
        .collect();
    for w in &read.warnings {
        r.warnings.push(w.to_string());
    }
    r.data_loss |= read.data_loss;
    Ok(())
}

fn print_roles(roles: &anyhow::Result<crate::calibrate::roles::Roles>) {
    outln!("\nRoles for calibrate:");
    match roles {
        Ok(roles) => {
            let show = |name: &str, v: Option<(&str, &str)>| match v {
                Some((topic, why)) => outln!("  {name:<13} {topic}  ({why})"),
                None => outln!("  {name:<13} none found"),
            };
            show(
                "wheels",
                roles
                    .encoder
                    .as_ref()
                    .map(|e| (e.topic.as_str(), e.reason.as_str())),
            );
            show(
                "gyro",
                roles
                    .gyro
                    .as_ref()
                    .map(|e| (e.topic.as_str(), e.reason.as_str())),
            );
            show(
                "ground truth",
                roles
                    .ground_truth
                    .as_ref()
                    .map(|e| (e.topic.as_str(), e.reason.as_str())),
            );
        }
        Err(e) => outln!("  {e:#}"),
    }
}
