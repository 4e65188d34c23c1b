//! Extraction benchmark: a large zstd-chunked ROS 2 MCAP (sensor_msgs/Imu at 100 Hz and
//! sensor_msgs/JointState at 50 Hz, hand-encoded CDR) is generated in a temp dir, then timed:
//!
//! 1. raw `mcap` iteration (`sans_io::IndexedReader` over a memory map): the baseline;
//! 2. odocal's reader (`ingest::open` + `Recording::read`, all topics);
//! 3. field extraction through `msg::Extractor`: Imu `angular_velocity.z`, JointState
//!    `position[0]` and `position[1]` (wheel positions).
//!
//! Each prints messages/s and MB/s (payload bytes) and the ratio to the baseline, then the peak
//! resident memory (VmHWM).
//!
//! Targets (checked; the process exits with status 1 when one is missed):
//! - odocal's reader at least [`READ_TARGET`] of the raw `mcap` rate measured in the same run;
//! - read + extraction of 3 fields at least [`EXTRACT_TARGET`] of it;
//! - peak resident memory below [`MEMORY_TARGET_MB`] (the reader streams chunks; the file is
//!   memory-mapped, not loaded).
//!
//! Run (release):
//! ```sh
//! cargo bench --no-default-features --bench extract            # 1.2 M messages (default)
//! ODOCAL_BENCH_MESSAGES=6000000 ODOCAL_BENCH_KEEP=/tmp/bench.mcap \
//!     cargo bench --no-default-features --bench extract        # bigger, keep the file
//! ```
//! Python `rosbags` on the same file (keep it with `ODOCAL_BENCH_KEEP`), for the ≥ 20× check:
//! ```sh
//! time .venv/bin/python -c '
//! import sys; from mcap.reader import make_reader
//! from rosbags.typesys import Stores, get_typestore
//! ts = get_typestore(Stores.ROS2_HUMBLE); s = 0.0; n = 0
//! for sch, ch, m in make_reader(open(sys.argv[1], "rb")).iter_messages():
//!     msg = ts.deserialize_cdr(m.data, sch.name); n += 1
//!     s += msg.angular_velocity.z if ch.topic == "/imu" else msg.position[0] + msg.position[1]
//! print(n, s)' /tmp/bench.mcap
//! ```

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::ops::ControlFlow;
use std::path::Path;
use std::time::Instant;

use odocal::ingest::{self, TopicFilter};
use odocal::msg::{Dialect, Extractor, FieldPath, MsgDefs, Scalar, Wire};

/// odocal read rate / raw mcap rate, at least.
const READ_TARGET: f64 = 0.5;
/// odocal read + extract rate / raw mcap rate, at least.
const EXTRACT_TARGET: f64 = 0.4;
/// Peak resident memory of the odocal runs, MB.
const MEMORY_TARGET_MB: f64 = 300.0;

/// Little-endian CDR writer with alignment relative to the byte after the 4-byte header.
struct Cdr(Vec<u8>);

impl Cdr {
    fn new() -> Self {
        Cdr(vec![0, 1, 0, 0])
    }
    fn align(&mut self, n: usize) {
        while !(self.0.len() - 4).is_multiple_of(n) {
            self.0.push(0);
        }
    }
    fn u32(&mut self, v: u32) {
        self.align(4);
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.align(8);
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.0.extend_from_slice(s.as_bytes());
        self.0.push(0);
    }
    fn header(&mut self, t: u64, frame: &str) {
        self.u32((t / 1_000_000_000) as u32);
        self.u32((t % 1_000_000_000) as u32);
        self.string(frame);
    }
}

fn imu(t: u64, i: u64) -> Vec<u8> {
    let mut c = Cdr::new();
    c.header(t, "imu_link");
    for v in [0.0, 0.0, (i as f64 * 1e-3).sin(), 1.0] {
        c.f64(v);
    }
    for k in 0..9 {
        c.f64(if k % 4 == 0 { 1e-4 } else { 0.0 });
    }
    for v in [0.001, -0.002, 0.3 + (i as f64 * 1e-2).cos() * 0.01] {
        c.f64(v);
    }
    for _ in 0..9 {
        c.f64(0.0);
    }
    for v in [0.01, 0.02, 9.81] {
        c.f64(v);
    }
    for _ in 0..9 {
        c.f64(0.0);
    }
    c.0
}

fn joints(t: u64, i: u64) -> Vec<u8> {
    let mut c = Cdr::new();
    c.header(t, "base_link");
    c.u32(2);
    c.string("wheel_left_joint");
    c.string("wheel_right_joint");
    c.u32(2);
    c.f64(i as f64 * 0.01);
    c.f64(i as f64 * 0.0101);
    c.u32(2);
    c.f64(0.5);
    c.f64(0.505);
    c.u32(0);
    c.0
}

/// Writes `n` messages (2/3 Imu at 100 Hz, 1/3 JointState at 50 Hz) with zstd chunks.
fn generate(path: &Path, n: u64) {
    let f = BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .compression(Some(mcap::Compression::Zstd))
        .create(f)
        .unwrap();
    let s_imu = w.add_schema("sensor_msgs/msg/Imu", "ros2msg", b"").unwrap();
    let s_js = w
        .add_schema("sensor_msgs/msg/JointState", "ros2msg", b"")
        .unwrap();
    let c_imu = w
        .add_channel(s_imu, "/imu", "cdr", &BTreeMap::new())
        .unwrap();
    let c_js = w
        .add_channel(s_js, "/joint_states", "cdr", &BTreeMap::new())
        .unwrap();
    let t0 = 1_700_000_000_000_000_000u64;
    let mut seq = 0u32;
    let mut put = |w: &mut mcap::Writer<_>, ch: u16, t: u64, data: &[u8]| {
        seq += 1;
        let h = mcap::records::MessageHeader {
            channel_id: ch,
            sequence: seq,
            log_time: t,
            publish_time: t,
        };
        w.write_to_known_channel(&h, data).unwrap();
    };
    let ticks = n / 3;
    for i in 0..ticks {
        let t = t0 + i * 20_000_000;
        put(&mut w, c_imu, t, &imu(t, 2 * i));
        put(&mut w, c_js, t + 1_000, &joints(t + 1_000, i));
        put(
            &mut w,
            c_imu,
            t + 10_000_000,
            &imu(t + 10_000_000, 2 * i + 1),
        );
    }
    w.finish().unwrap();
}

struct Rate {
    msgs: u64,
    bytes: u64,
    secs: f64,
}

impl Rate {
    fn per_s(&self) -> f64 {
        self.msgs as f64 / self.secs
    }
    fn print(&self, what: &str, base: Option<&Rate>) {
        let ratio = base.map_or(String::new(), |b| {
            format!("  ratio {:.2}× raw", self.per_s() / b.per_s())
        });
        println!(
            "{what:<34} {:>10} msgs in {:.3} s = {:>6.2} M msg/s, {:>7.1} MB/s{ratio}",
            self.msgs,
            self.secs,
            self.per_s() / 1e6,
            self.bytes as f64 / self.secs / 1e6
        );
    }
}

fn raw_mcap(path: &Path) -> Rate {
    use mcap::sans_io::indexed_reader::{IndexedReadEvent, IndexedReader};
    let file = std::fs::File::open(path).unwrap();
    let map = unsafe { memmap2::Mmap::map(&file) }.unwrap();
    let start = Instant::now();
    let summary = mcap::Summary::read(&map).unwrap().unwrap();
    let mut r = IndexedReader::new(&summary).unwrap();
    let (mut msgs, mut bytes) = (0u64, 0u64);
    while let Some(ev) = r.next_event() {
        match ev.unwrap() {
            IndexedReadEvent::ReadChunkRequest { offset, length } => {
                let o = offset as usize;
                r.insert_chunk_record_data(offset, &map[o..o + length])
                    .unwrap();
            }
            IndexedReadEvent::Message { data, .. } => {
                msgs += 1;
                bytes += data.len() as u64;
            }
        }
    }
    Rate {
        msgs,
        bytes,
        secs: start.elapsed().as_secs_f64(),
    }
}

fn odocal_read(path: &Path) -> Rate {
    let start = Instant::now();
    let rec = ingest::open(&[path.to_path_buf()]).unwrap();
    let (mut msgs, mut bytes) = (0u64, 0u64);
    rec.read(&TopicFilter::All, |m| {
        msgs += 1;
        bytes += m.data.len() as u64;
        ControlFlow::Continue(())
    })
    .unwrap();
    Rate {
        msgs,
        bytes,
        secs: start.elapsed().as_secs_f64(),
    }
}

fn odocal_extract(path: &Path) -> (Rate, f64) {
    let paths = |v: &[&str]| {
        v.iter()
            .map(|p| FieldPath::parse(p).unwrap())
            .collect::<Vec<_>>()
    };
    let imu_defs = MsgDefs::builtin("sensor_msgs/msg/Imu", Dialect::Ros2).unwrap();
    let js_defs = MsgDefs::builtin("sensor_msgs/msg/JointState", Dialect::Ros2).unwrap();
    let ex_imu = Extractor::compile(&imu_defs, Wire::Cdr, &paths(&["angular_velocity.z"])).unwrap();
    let ex_js =
        Extractor::compile(&js_defs, Wire::Cdr, &paths(&["position[0]", "position[1]"])).unwrap();
    let start = Instant::now();
    let rec = ingest::open(&[path.to_path_buf()]).unwrap();
    let imu_id = rec.connections_of("/imu").next().unwrap().id;
    let (mut msgs, mut bytes, mut sum) = (0u64, 0u64, 0.0f64);
    rec.read(&TopicFilter::All, |m| {
        let mut out = [Scalar::Missing; 2];
        let ex = if m.connection.id == imu_id {
            &ex_imu
        } else {
            &ex_js
        };
        ex.extract(m.data, &mut out).unwrap();
        sum += out.iter().filter_map(Scalar::as_f64).sum::<f64>();
        msgs += 1;
        bytes += m.data.len() as u64;
        ControlFlow::Continue(())
    })
    .unwrap();
    (
        Rate {
            msgs,
            bytes,
            secs: start.elapsed().as_secs_f64(),
        },
        sum,
    )
}

fn vm_hwm_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn vm_hwm() -> String {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM"))
                .map(|l| l.trim().to_string())
        })
        .unwrap_or_else(|| "VmHWM unknown".into())
}

fn main() {
    let n: u64 = std::env::var("ODOCAL_BENCH_MESSAGES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1_200_000);
    let dir = tempfile::tempdir().unwrap();
    let path = match std::env::var("ODOCAL_BENCH_KEEP") {
        Ok(p) => std::path::PathBuf::from(p),
        Err(_) => dir.path().join("bench.mcap"),
    };
    let t = Instant::now();
    generate(&path, n);
    let size = std::fs::metadata(&path).unwrap().len();
    println!(
        "generated {} ({:.1} MB, {n} messages) in {:.1} s; {}",
        path.display(),
        size as f64 / 1e6,
        t.elapsed().as_secs_f64(),
        vm_hwm()
    );
    // odocal first, so its peak memory is not masked by the baseline touching the whole map.
    let ours = odocal_read(&path);
    let (ex, sum) = odocal_extract(&path);
    let peak = vm_hwm_mb();
    println!("peak memory after odocal runs: {}", vm_hwm());
    let raw = raw_mcap(&path);
    raw.print("raw mcap IndexedReader", None);
    ours.print("odocal ingest read", Some(&raw));
    ex.print("odocal read + extract (3 fields)", Some(&raw));
    println!(
        "checksum {sum:.6}; peak memory incl. raw baseline {}",
        vm_hwm()
    );
    let checks = [
        (
            "odocal read / raw mcap",
            ours.per_s() / raw.per_s(),
            READ_TARGET,
            true,
        ),
        (
            "read + extract / raw mcap",
            ex.per_s() / raw.per_s(),
            EXTRACT_TARGET,
            true,
        ),
        ("peak memory MB", peak, MEMORY_TARGET_MB, false),
    ];
    let mut missed = 0;
    println!("\ntarget checks:");
    for (what, got, target, at_least) in checks {
        let ok = if at_least {
            got >= target
        } else {
            got < target
        };
        missed += !ok as u32;
        println!(
            "  {what:<28} {got:>9.3}  target {} {target}  {}",
            if at_least { "≥" } else { "<" },
            if ok { "ok" } else { "MISSED" }
        );
    }
    if missed > 0 {
        eprintln!("{missed} target(s) missed");
        std::process::exit(1);
    }
}
