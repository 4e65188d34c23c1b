//! `inspect`: what a recording holds (format, compression, time range, and per topic type,
//! count, rate, definition source, encoding), the roles `calibrate` would assign, and with
//! `check` what reading every chunk finds. Does not decode message payloads.

use std::path::PathBuf;

use super::{Error, ErrorKind, Result};
use crate::calibrate::config::Config;
use crate::ingest::{self, Connection, Recording, WindowSpec};
pub use crate::msg::DefinitionSource;
use crate::msg::Wire;

/// One recording of an inspection: its report, the role assignment, the check.
pub struct Inspected {
    pub report: Report,
    pub roles: anyhow::Result<crate::calibrate::roles::Roles>,
    pub check: Option<CheckReport>,
}

/// Every recording of an inspection.
pub struct Inspection {
    pub recordings: Vec<Inspected>,
}

impl Inspection {
    /// Whether data was lost (in the files' index, or found by the check).
    pub fn data_loss(&self) -> bool {
        self.recordings
            .iter()
            .any(|r| r.report.data_loss || r.check.as_ref().is_some_and(|c| !c.ok))
    }

    /// `inspect --json`'s document.
    pub fn json(&self) -> Result<serde_json::Value> {
        let mut all = Vec::new();
        for r in &self.recordings {
            let mut v = serde_json::to_value(&r.report).map_err(super::internal)?;
            v["roles"] = match &r.roles {
                Ok(roles) => serde_json::to_value(roles).map_err(super::internal)?,
                Err(e) => serde_json::json!({"error": format!("{e:#}")}),
            };
            if let Some(c) = &r.check {
                v["check"] = serde_json::to_value(c).map_err(super::internal)?;
            }
            all.push(v);
        }
        Ok(if all.len() == 1 {
            all.remove(0)
        } else {
            serde_json::json!({ "recordings": all })
        })
    }
}

/// Inspects the recordings: files grouped into recordings as `calibrate` groups them.
pub fn inspect(
    paths: &[PathBuf],
    cfg: &Config,
    window: &WindowSpec,
    check_all: bool,
) -> Result<Inspection> {
    let classify = |e: anyhow::Error| Error::classify(&e, ErrorKind::BadInput);
    let groups = ingest::open_grouped(paths).map_err(|e| classify(e.into()))?;
    let mut recordings = Vec::new();
    for mut g in groups {
        let w = window
            .resolve(g.recording.start_ns)
            .map_err(|e| Error::bad_input(e.to_string()))?;
        g.recording.set_window(w);
        let mut r = report(&g.recording);
        r.joined = g.info.joined;
        if !g.recording.window().is_all() {
            count_in_window(&g.recording, &mut r).map_err(classify)?;
        }
        let checked = if check_all {
            Some(check(&g.recording).map_err(classify)?)
        } else {
            None
        };
        let infos = crate::calibrate::extract::topic_infos(&g.recording);
        let roles = crate::calibrate::roles::assign(&infos, cfg);
        recordings.push(Inspected {
            report: r,
            roles,
            check: checked,
        });
    }
    Ok(Inspection { recordings })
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
