//! `odocal inspect`: what a recording holds (format, compression, time range, and per topic
//! type, count, rate, definition source, encoding). Does not read message payloads.

use std::path::PathBuf;

use super::Outcome;
pub use crate::api::inspect::{CheckReport, Report, TopicInfo};
pub use crate::msg::DefinitionSource;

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
    let cfg = super::input::load_config(&args.config)?;
    args.window.set_threads();
    let ins = crate::api::inspect::inspect(&args.rec, &cfg, &args.window.spec(), args.check)?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&ins.json()?)?);
    }
    let n = ins.recordings.len();
    for (k, r) in ins.recordings.iter().enumerate() {
        if !args.json {
            if n > 1 {
                if k > 0 {
                    outln!();
                }
                outln!(
                    "== recording {} of {n} (separate in time: analysed as separate sessions, pooled unless --each)",
                    k + 1
                );
            }
            print_table(&r.report);
            print_roles(&r.roles);
            if let Some(c) = &r.check {
                print_check(c);
            }
        }
        for w in &r.report.warnings {
            eprintln!("warning: {w}");
        }
    }
    Ok(if ins.data_loss() {
        Outcome::DataLoss
    } else {
        Outcome::Clean
    })
}

fn print_roles(roles: &anyhow::Result<crate::calibrate::roles::Roles>) {
    outln!("\nRoles for calibrate:");
    match roles {
        Ok(roles) => {
            let show = |name: &str, v: Option<(&str, &str)>| match v {
                Some((topic, why)) => outln!("  {name:<13} {topic}  ({why})"),
                None => outln!("  {name:<13} none found"),
            };
            let wheels = roles.encoder.as_ref().map(|e| (e.describe(), e));
            show(
                "wheels",
                wheels
                    .as_ref()
                    .map(|(d, e)| (d.as_str(), e.reason.as_str())),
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
