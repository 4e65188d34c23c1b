//! End-to-end container benchmark (issue 9): for a zstd MCAP, an lz4 ROS1 bag and a bz2 ROS1
//! bag of at least 30 minutes of simulated recording, `odocal export REC --topic /imu
//! --format csv` against
//!
//! 1. the **single-thread decompression floor** of the file: the same decompressor (libzstd
//!    through `zstd`, `lz4_flex`, libbz2 through `bzip2`) over every chunk, one after the
//!    other, nothing else (no parsing, no merge, no output);
//! 2. **rosbags** (Python, `benches/rosbags_export.py`) doing the same extraction: every
//!    `/imu` message deserialized and written as one CSV row of all its fields;
//!
//! and the peak resident memory of `odocal export` for every `--format` (csv, parquet, jsonl).
//! Two more measurements: a narrow extraction (`--fields angular_velocity.z` to CSV) against
//! the floor, and the peak memory on the zstd MCAP's messages repeated `ODOCAL_BENCH_REPEAT`
//! times (default 8; memory must stay below the target however long the file).
//!
//! The recordings are made at bench time: `odocal simulate` writes the MCAP (zstd chunks),
//! rosbags' `rosbags-convert` turns it into the two ROS1 bags (rosbag's 1 MB chunks, lz4 and
//! bz2). Nothing is committed.
//!
//! Targets (the process exits with status 1 when one is missed):
//! - odocal's end-to-end CSV export faster than the single-thread floor on every container
//!   (possible only by decompressing on several cores: `--threads`, default all);
//! - ≥ [`ROSBAGS_TARGET_BZ2`]× rosbags on the bz2 bag, ≥ [`ROSBAGS_TARGET_ZSTD`]× on the zstd
//!   MCAP (the lz4 bag's ratio is printed, no target);
//! - peak RSS below [`RSS_TARGET_MB`] for every format on every container.
//!
//! Times are the best of [`RUNS`] runs (page cache warm; the csv export is timed again after
//! rosbags, whose tens of seconds the machine's speed drifts over). The peak RSS of a child is
//! its VmHWM polled from /proc every 2 ms until it exits (Linux only).
//!
//! Run (Parquet needs the `tables` feature; without it Parquet is not measured and its memory
//! target counts as missed):
//! ```sh
//! nice cargo bench --no-default-features --features tables --bench containers  # -- --write-docs: into docs/benchmarks.md
//! ODOCAL_BENCH_KEEP=/tmp/odocal-bench ODOCAL_BENCH_BACK_AND_FORTH=14 \
//!     cargo bench --no-default-features --features tables --bench containers
//! ```
//! The Python oracle is `.venv/bin/python` (created by `.ci/run`); `ODOCAL_PYTHON` overrides.

#[path = "doc_section.rs"]
#[macro_use]
mod doc_section;

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// Required speed-up over rosbags on the bz2 bag.
const ROSBAGS_TARGET_BZ2: f64 = 10.0;
/// Required speed-up over rosbags on the zstd MCAP.
const ROSBAGS_TARGET_ZSTD: f64 = 40.0;
/// Peak resident memory of `odocal export`, MB.
const RSS_TARGET_MB: f64 = 100.0;
/// Shortest recording benchmarked, s.
const MIN_DURATION_S: f64 = 1800.0;
/// Timed runs of each odocal command and of the floor (the best counts).
const RUNS: usize = 3;

const TOPIC: &str = "/imu";

fn odocal() -> Command {
    Command::new(env!("CARGO_BIN_EXE_odocal"))
}

fn python() -> PathBuf {
    if let Ok(p) = std::env::var("ODOCAL_PYTHON") {
        return p.into();
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python")
}

/// Runs a command to completion; wall time and peak RSS (MB). Panics with its stderr on
/// failure.
fn run(mut cmd: Command) -> (Duration, f64) {
    let t = Instant::now();
    let mut child = cmd
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run {cmd:?}: {e}"));
    let status_path = format!("/proc/{}/status", child.id());
    let mut hwm_kb = 0.0f64;
    let status = loop {
        if let Ok(s) = std::fs::read_to_string(&status_path) {
            if let Some(kb) = s
                .lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse::<f64>().ok())
            {
                hwm_kb = hwm_kb.max(kb);
            }
        }
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        std::thread::sleep(Duration::from_millis(2));
    };
    let wall = t.elapsed();
    let mut err = String::new();
    if let Some(mut e) = child.stderr.take() {
        let _ = e.read_to_string(&mut err);
    }
    assert!(status.success(), "{cmd:?} failed ({status}): {err}");
    (wall, hwm_kb / 1024.0)
}

fn best<T>(n: usize, mut f: impl FnMut() -> (Duration, T)) -> (Duration, Vec<T>) {
    let mut best = Duration::MAX;
    let mut extra = Vec::new();
    for _ in 0..n {
        let (d, x) = f();
        best = best.min(d);
        extra.push(x);
    }
    (best, extra)
}

/// Decompresses every chunk of an MCAP with libzstd (or lz4), one after the other.
fn floor_mcap(path: &Path) -> (Duration, usize) {
    let bytes = std::fs::read(path).unwrap();
    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("an MCAP summary");
    let mut chunks = Vec::new();
    for ci in &summary.chunk_indexes {
        let at = ci.chunk_start_offset as usize;
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        match mcap::parse_record(bytes[at], &bytes[at + 9..at + 9 + len]).unwrap() {
            mcap::records::Record::Chunk { header, data } => chunks.push((
                header.compression.clone(),
                header.uncompressed_size as usize,
                data.into_owned(),
            )),
            _ => panic!("chunk index points elsewhere"),
        }
    }
    let mut out = Vec::new();
    let mut dz = zstd::bulk::Decompressor::new().unwrap();
    let t = Instant::now();
    for (comp, size, data) in &chunks {
        out.clear();
        out.reserve(*size);
        match comp.as_str() {
            "zstd" => {
                dz.decompress_to_buffer(data, &mut out).unwrap();
            }
            "lz4" => {
                lz4_flex::frame::FrameDecoder::new(&data[..])
                    .read_to_end(&mut out)
                    .unwrap();
            }
            "" => out.extend_from_slice(data),
            c => panic!("compression {c}"),
        }
        assert_eq!(out.len(), *size);
        std::hint::black_box(&out);
    }
    (t.elapsed(), chunks.len())
}

/// Decompresses every chunk of a ROS1 bag with its codec, one after the other.
fn floor_bag(path: &Path) -> (Duration, usize) {
    let bytes = std::fs::read(path).unwrap();
    let field = |h: &[u8], name: &[u8]| -> Option<Vec<u8>> {
        let mut h = h;
        while h.len() >= 4 {
            let l = u32::from_le_bytes(h[..4].try_into().unwrap()) as usize;
            let f = &h[4..4 + l];
            h = &h[4 + l..];
            let eq = f.iter().position(|&b| b == b'=')?;
            if &f[..eq] == name {
                return Some(f[eq + 1..].to_vec());
            }
        }
        None
    };
    let mut chunks = Vec::new();
    let mut pos = 13;
    while pos + 8 <= bytes.len() {
        let hl = u32::from_le_bytes(bytes[pos..pos + 4].try_into().unwrap()) as usize;
        let h = &bytes[pos + 4..pos + 4 + hl];
        let dl_at = pos + 4 + hl;
        let dl = u32::from_le_bytes(bytes[dl_at..dl_at + 4].try_into().unwrap()) as usize;
        let data = &bytes[dl_at + 4..dl_at + 4 + dl];
        if field(h, b"op").as_deref() == Some(&[5]) {
            let comp = String::from_utf8(field(h, b"compression").unwrap()).unwrap();
            let size = u32::from_le_bytes(field(h, b"size").unwrap()[..4].try_into().unwrap());
            chunks.push((comp, size as usize, data.to_vec()));
        }
        pos = dl_at + 4 + dl;
    }
    let mut out = Vec::new();
    let t = Instant::now();
    for (comp, size, data) in &chunks {
        out.clear();
        out.reserve(*size);
        match comp.as_str() {
            "bz2" => {
                bzip2::read::BzDecoder::new(&data[..])
                    .read_to_end(&mut out)
                    .unwrap();
            }
            "lz4" => {
                lz4_flex::frame::FrameDecoder::new(&data[..])
                    .read_to_end(&mut out)
                    .unwrap();
            }
            "none" => out.extend_from_slice(data),
            c => panic!("compression {c}"),
        }
        assert_eq!(out.len(), *size);
        std::hint::black_box(&out);
    }
    (t.elapsed(), chunks.len())
}

/// Writes `src`'s messages `times` times, each copy shifted by the recording's span, into a
/// zstd MCAP (the memory-flatness file: the same content, `times` × longer).
fn repeat_mcap(src: &Path, dst: &Path, times: u64) {
    use std::collections::BTreeMap;
    let bytes = std::fs::read(src).unwrap();
    let msgs: Vec<_> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .collect();
    let t0 = msgs.iter().map(|m| m.log_time).min().unwrap();
    let span = msgs.iter().map(|m| m.log_time).max().unwrap() - t0 + 1_000_000_000;
    let tmp = dst.with_extension("partial");
    let out = std::io::BufWriter::new(std::fs::File::create(&tmp).unwrap());
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .create(out)
        .unwrap();
    let mut ids: BTreeMap<u16, u16> = BTreeMap::new();
    for m in &msgs {
        if let std::collections::btree_map::Entry::Vacant(e) = ids.entry(m.channel.id) {
            let schema = m.channel.schema.as_ref().unwrap();
            let sid = w
                .add_schema(&schema.name, &schema.encoding, &schema.data)
                .unwrap();
            let cid = w
                .add_channel(
                    sid,
                    &m.channel.topic,
                    &m.channel.message_encoding,
                    &m.channel.metadata,
                )
                .unwrap();
            e.insert(cid);
        }
    }
    for k in 0..times {
        for m in &msgs {
            let h = mcap::records::MessageHeader {
                channel_id: ids[&m.channel.id],
                sequence: m.sequence,
                log_time: m.log_time + k * span,
                publish_time: m.publish_time + k * span,
            };
            w.write_to_known_channel(&h, &m.data).unwrap();
        }
    }
    w.finish().unwrap();
    drop(w);
    std::fs::rename(&tmp, dst).unwrap();
}

struct Row {
    name: &'static str,
    size_mb: f64,
    chunks: usize,
    floor: Duration,
    csv: Duration,
    csv_1thread: Duration,
    jsonl: Duration,
    jsonl_1thread: Duration,
    /// `--fields angular_velocity.z` to CSV.
    narrow: Duration,
    rosbags: Duration,
    rss: Vec<(&'static str, f64)>,
    rosbags_target: Option<f64>,
}

/// The narrow extraction: one field (plus the two time columns).
const NARROW: &str = "angular_velocity.z";

/// `odocal export REC --topic /imu --format F` (all fields, or `fields`); time and peak RSS.
fn export(
    dir: &Path,
    rec: &Path,
    format: &str,
    threads: Option<&str>,
    fields: Option<&str>,
) -> (Duration, f64) {
    let out = dir.join(format!("out.{format}"));
    let mut c = odocal();
    c.args(["export", "--quiet", "--force", "--topic", TOPIC, "--format"])
        .arg(format)
        .arg("--out")
        .arg(&out)
        .arg(rec);
    if let Some(t) = threads {
        c.args(["--threads", t]);
    }
    if let Some(f) = fields {
        c.args(["--fields", f]);
    }
    run(c)
}

fn export_fields(dir: &Path, rec: &Path, format: &str, fields: &str) -> (Duration, f64) {
    export(dir, rec, format, None, Some(fields))
}

fn secs(d: Duration) -> f64 {
    d.as_secs_f64()
}

fn main() {
    let keep = std::env::var("ODOCAL_BENCH_KEEP").ok().map(PathBuf::from);
    let tmp = tempfile::tempdir().unwrap();
    let dir = keep.clone().unwrap_or_else(|| tmp.path().to_path_buf());
    std::fs::create_dir_all(&dir).unwrap();
    let py = python();
    assert!(
        py.exists(),
        "the rosbags oracle needs {} (run .ci/run once, or set ODOCAL_PYTHON)",
        py.display()
    );
    let convert = py.with_file_name("rosbags-convert");
    let back_and_forth = std::env::var("ODOCAL_BENCH_BACK_AND_FORTH").unwrap_or("14".into());

    // The recordings.
    let mcap = dir.join("session.mcap");
    let lz4 = dir.join("session_lz4.bag");
    let bz2 = dir.join("session_bz2.bag");
    if !mcap.exists() {
        let mut c = odocal();
        c.args(["simulate", "--seed", "9", "--back-and-forth"])
            .arg(&back_and_forth)
            .arg("--out")
            .arg(&mcap);
        run(c);
    }
    for (bag, comp) in [(&lz4, "lz4"), (&bz2, "bz2")] {
        if !bag.exists() {
            let mut c = Command::new(&convert);
            c.arg("--src").arg(&mcap).arg("--dst").arg(bag);
            c.args(["--compress", comp]);
            run(c);
        }
    }
    let mut c = odocal();
    c.args(["inspect", "--json"]).arg(&mcap);
    let out = c.output().unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let duration = v["duration_s"].as_f64().unwrap();
    out!(
        "recording: {:.1} min simulated ({} back-and-forth runs + squares), topic {TOPIC}, {} threads",
        duration / 60.0,
        back_and_forth,
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    assert!(
        duration >= MIN_DURATION_S,
        "the simulated recording lasts {duration:.0} s, less than {MIN_DURATION_S} s"
    );

    let mut rows = Vec::new();
    for (name, path, is_mcap, target) in [
        ("zstd MCAP", &mcap, true, Some(ROSBAGS_TARGET_ZSTD)),
        ("lz4 ROS1 bag", &lz4, false, None),
        ("bz2 ROS1 bag", &bz2, false, Some(ROSBAGS_TARGET_BZ2)),
    ] {
        let size_mb = std::fs::metadata(path).unwrap().len() as f64 / 1e6;
        let (floor, chunks) = best(RUNS, || {
            if is_mcap {
                floor_mcap(path)
            } else {
                floor_bag(path)
            }
        });
        let chunks = chunks[0];
        let export =
            |format: &str, threads: Option<&str>| export(&dir, path, format, threads, None);
        let tables = cfg!(feature = "tables");
        let mut rss = Vec::new();
        let (t, r) = best(RUNS, || export("csv", None));
        let mut csv = t;
        rss.push(("csv", r.iter().copied().fold(0.0, f64::max)));
        let csv_1thread = best(RUNS, || export("csv", Some("1"))).0;
        let (jsonl, r) = best(RUNS, || export("jsonl", None));
        rss.push(("jsonl", r.iter().copied().fold(0.0, f64::max)));
        let (jsonl_1thread, _) = best(RUNS, || export("jsonl", Some("1")));
        let narrow = best(RUNS, || export_fields(&dir, path, "csv", NARROW)).0;
        if tables {
            let (_, r) = best(1, || export("parquet", None));
            rss.push(("parquet", r[0]));
        }
        let odocal_rows = std::fs::read_to_string(dir.join("out.jsonl"))
            .unwrap()
            .lines()
            .count();
        let rosbags_csv = dir.join("rosbags.csv");
        let mut c = Command::new(&py);
        c.arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/rosbags_export.py"))
            .arg(path)
            .arg(TOPIC)
            .arg(&rosbags_csv);
        let (rosbags, _) = run(c);
        // The machine's speed drifts over the tens of seconds rosbags takes: odocal is timed
        // again after it, and the best of both sets counts, so the ratio does not hinge on
        // when the odocal runs happened to fall.
        let (t, _) = best(RUNS, || export("csv", None));
        csv = csv.min(t);
        let rosbags_rows = std::fs::read_to_string(&rosbags_csv)
            .unwrap()
            .lines()
            .count();
        assert_eq!(
            odocal_rows, rosbags_rows,
            "{name}: odocal and rosbags export different numbers of rows"
        );
        out!(
            "{name}: {size_mb:.1} MB, {chunks} chunks, {odocal_rows} rows; floor {:.3} s, csv {:.3} s ({:.3} s on 1 thread), jsonl {:.3} s ({:.3} s on 1 thread), rosbags {:.2} s",
            secs(floor),
            secs(csv),
            secs(csv_1thread),
            secs(jsonl),
            secs(jsonl_1thread),
            secs(rosbags)
        );
        rows.push(Row {
            name,
            size_mb,
            chunks,
            floor,
            csv,
            csv_1thread,
            jsonl,
            jsonl_1thread,
            narrow,
            rosbags,
            rss,
            rosbags_target: target,
        });
    }

    out!();
    out!(
        "| container | MB | chunks | floor 1 thread s | odocal csv s | floor/csv | csv 1 thread s | jsonl s | floor/jsonl | jsonl 1 thread s | rosbags s | rosbags/csv (target) | rosbags/jsonl | peak RSS MB |"
    );
    out!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let mut missed = Vec::new();
    for r in &rows {
        let floor_csv = secs(r.floor) / secs(r.csv);
        let rb_csv = secs(r.rosbags) / secs(r.csv);
        out!(
            "| {} | {:.1} | {} | {:.3} | {:.3} | {:.2} | {:.3} | {:.3} | {:.2} | {:.3} | {:.2} | {:.1}{} | {:.1} | {} |",
            r.name,
            r.size_mb,
            r.chunks,
            secs(r.floor),
            secs(r.csv),
            floor_csv,
            secs(r.csv_1thread),
            secs(r.jsonl),
            secs(r.floor) / secs(r.jsonl),
            secs(r.jsonl_1thread),
            secs(r.rosbags),
            rb_csv,
            r.rosbags_target
                .map_or(String::new(), |t| format!(" (≥ {t})")),
            secs(r.rosbags) / secs(r.jsonl),
            r.rss
                .iter()
                .map(|(f, m)| format!("{f} {m:.0}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        if floor_csv <= 1.0 {
            missed.push(format!(
                "{}: odocal's csv export ({:.3} s) is not faster than the single-thread decompression floor ({:.3} s)",
                r.name,
                secs(r.csv),
                secs(r.floor)
            ));
        }
        if let Some(t) = r.rosbags_target.filter(|&t| rb_csv < t) {
            missed.push(format!("{}: {rb_csv:.1}× rosbags, target {t}×", r.name));
        }
        for (f, m) in &r.rss {
            if *m >= RSS_TARGET_MB {
                missed.push(format!(
                    "{}: peak RSS of --format {f} is {m:.0} MB, target < {RSS_TARGET_MB} MB",
                    r.name
                ));
            }
        }
    }
    out!();
    out!("narrow extraction (`--fields {NARROW}`, csv):");
    out!("| container | floor 1 thread s | odocal s | floor/odocal |");
    out!("|---|---|---|---|");
    for r in &rows {
        out!(
            "| {} | {:.3} | {:.3} | {:.2} |",
            r.name,
            secs(r.floor),
            secs(r.narrow),
            secs(r.floor) / secs(r.narrow)
        );
    }

    // Memory flat in the file size: the zstd MCAP's messages REPEAT times over.
    let repeat: u64 = std::env::var("ODOCAL_BENCH_REPEAT")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(8);
    if !cfg!(feature = "tables") {
        missed.push("parquet not measured (built without the `tables` feature)".into());
    }
    if repeat > 1 {
        let big = dir.join(format!("session_x{repeat}.mcap"));
        if !big.exists() {
            repeat_mcap(&mcap, &big, repeat);
        }
        let big_mb = std::fs::metadata(&big).unwrap().len() as f64 / 1e6;
        let small = &rows[0].rss;
        out!();
        out!(
            "memory: the zstd MCAP repeated {repeat} times ({big_mb:.0} MB) against the original ({:.0} MB):",
            rows[0].size_mb
        );
        out!("| --format | peak RSS MB, original | peak RSS MB, ×{repeat} | time s, ×{repeat} |");
        out!("|---|---|---|---|");
        // JSON lines are 20× the file; beyond ×8 they would fill the disk of a small machine.
        let mut formats: Vec<(&str, Option<&str>)> = vec![("csv", None)];
        if cfg!(feature = "tables") {
            formats.push(("parquet", None));
        }
        if repeat <= 8 {
            formats.push(("jsonl", None));
        }
        formats.push(("csv", Some(NARROW)));
        for (f, fields) in formats {
            let (t, mb) = export(&dir, &big, f, None, fields);
            let name = if fields.is_some() {
                format!("{f} --fields {NARROW}")
            } else {
                f.to_string()
            };
            let orig = small
                .iter()
                .find(|(g, _)| *g == f && fields.is_none())
                .map_or("-".into(), |(_, m)| format!("{m:.0}"));
            out!("| {name} | {orig} | {mb:.0} | {:.2} |", secs(t));
            if mb >= RSS_TARGET_MB {
                missed.push(format!(
                    "×{repeat} file: peak RSS of --format {name} is {mb:.0} MB, target < {RSS_TARGET_MB} MB"
                ));
            }
        }
        let _ = std::fs::remove_file(dir.join("out.csv"));
        let _ = std::fs::remove_file(dir.join("out.parquet"));
        let _ = std::fs::remove_file(dir.join("out.jsonl"));
    }

    if let Some(k) = keep {
        println!("recordings kept in {}", k.display());
    }
    if missed.is_empty() {
        out!("\nall targets met");
    } else {
        out!("\nMISSED:");
        for m in &missed {
            out!("  {m}");
        }
    }
    doc_section::write_section(
        "containers",
        "nice cargo bench --no-default-features --features tables --bench containers -- --write-docs",
    );
    if !missed.is_empty() {
        std::process::exit(1);
    }
}
