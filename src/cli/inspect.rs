//! `odocal inspect`: what a recording holds (format, compression, time range, and per topic
//! type, count, rate, definition source, encoding). Does not read message payloads.

use std::path::PathBuf;

use super::Outcome;
use crate::ingest::{self, Connection, Recording};
use crate::msg::{Dialect, MsgDefs, MsgError, Wire};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Recording(s): MCAP files, ROS1 bags, rosbag2 directories or storage files. Several
    /// files (split bags) are read as one recording.
    #[arg(required = true)]
    pub rec: Vec<PathBuf>,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Config file (as for `calibrate`) for the role assignment shown.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// Where a topic's message definition comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DefinitionSource {
    /// Carried by the file.
    Embedded,
    /// From odocal's built-in table (file carries none).
    BuiltIn,
    /// Neither: the topic cannot be decoded.
    Missing,
}

/// The decoding dialect of a connection (from its schema or message encoding).
pub fn dialect_of(c: &Connection) -> Result<Dialect, MsgError> {
    if !c.schema_encoding.is_empty() {
        return Dialect::from_schema_encoding(&c.schema_encoding);
    }
    match Wire::from_message_encoding(&c.message_encoding)? {
        Wire::Ros1 => Ok(Dialect::Ros1),
        Wire::Cdr => Ok(Dialect::Ros2),
    }
}

/// The parsed definitions of a connection's type and where they came from.
pub fn definitions(c: &Connection) -> Result<(MsgDefs, DefinitionSource), MsgError> {
    let dialect = dialect_of(c)?;
    if c.definition.trim().is_empty() {
        Ok((
            MsgDefs::builtin(&c.msgtype, dialect)?,
            DefinitionSource::BuiltIn,
        ))
    } else {
        Ok((
            MsgDefs::parse(&c.msgtype, &c.definition, dialect)?,
            DefinitionSource::Embedded,
        ))
    }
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
    }
}

fn topic_info(c: &Connection, duration_s: f64) -> TopicInfo {
    let (source, problem) = match definitions(c) {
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
    println!("format:      {}", r.format);
    for f in &r.files {
        println!("file:        {}", f.display());
    }
    println!("compression: {}", r.compression.join(", "));
    println!("start:       {} s", secs(r.start_ns));
    println!("end:         {} s", secs(r.end_ns));
    println!("duration:    {:.3} s", r.duration_s);
    println!("messages:    {}", r.message_count);
    println!();
    println!(
        "{:<32} {:<36} {:>9} {:>9}  {:<9} {:<8}",
        "topic", "type", "count", "rate Hz", "def", "encoding"
    );
    for t in &r.topics {
        let def = match t.definition_source {
            DefinitionSource::Embedded => "embedded",
            DefinitionSource::BuiltIn => "built-in",
            DefinitionSource::Missing => "missing",
        };
        println!(
            "{:<32} {:<36} {:>9} {:>9.2}  {:<9} {:<8}",
            t.name, t.msgtype, t.count, t.rate_hz, def, t.message_encoding
        );
    }
    let problems: Vec<&TopicInfo> = r.topics.iter().filter(|t| t.problem.is_some()).collect();
    if !problems.is_empty() {
        println!("\ncannot be decoded:");
        for t in problems {
            println!("  {}: {}", t.name, t.problem.as_deref().unwrap_or_default());
        }
    }
}

pub fn run(args: &Args) -> anyhow::Result<Outcome> {
    let rec = ingest::open(&args.rec)?;
    let r = report(&rec);
    let cfg = super::input::load_config(&args.config)?;
    let infos = crate::calibrate::extract::topic_infos(&rec);
    let roles = crate::calibrate::roles::assign(&infos, &cfg);
    if args.json {
        let mut v = serde_json::to_value(&r)?;
        v["roles"] = match &roles {
            Ok(roles) => serde_json::to_value(roles)?,
            Err(e) => serde_json::json!({"error": format!("{e:#}")}),
        };
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        print_table(&r);
        println!("\nRoles for calibrate:");
        match &roles {
            Ok(roles) => {
                let show = |name: &str, v: Option<(&str, &str)>| match v {
                    Some((topic, why)) => println!("  {name:<13} {topic}  ({why})"),
                    None => println!("  {name:<13} none found"),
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
            Err(e) => println!("  {e:#}"),
        }
    }
    for w in &r.warnings {
        eprintln!("warning: {w}");
    }
    Ok(if r.data_loss {
        Outcome::DataLoss
    } else {
        Outcome::Clean
    })
}
