//! rosbag2 bags written by Python `rosbags` (sqlite3 and MCAP storage, no/file/message zstd
//! compression, version 8 and 9): odocal reads the same topics, counts, log times and payloads
//! as rosbags' reader.

mod common;

use std::ops::ControlFlow;

use odocal::ingest::{self, Format, TopicFilter};

/// Writes a bag at argv[1] (storage argv[2], compression argv[3], version argv[4]) with two
/// topics, then prints every message as rosbags reads it back.
const WRITE_AND_DUMP: &str = r#"
import sys
from pathlib import Path
from rosbags.rosbag2 import Writer, Reader, StoragePlugin, CompressionMode, CompressionFormat
from rosbags.typesys import Stores, get_typestore
ts = get_typestore(Stores.ROS2_HUMBLE)
Vector3 = ts.types['geometry_msgs/msg/Vector3']
String = ts.types['std_msgs/msg/String']
path = Path(sys.argv[1])
plugin = {'sqlite3': StoragePlugin.SQLITE3, 'mcap': StoragePlugin.MCAP}[sys.argv[2]]
w = Writer(path, version=int(sys.argv[4]), storage_plugin=plugin)
mode = {'none': None, 'file': CompressionMode.FILE, 'message': CompressionMode.MESSAGE}[sys.argv[3]]
if mode is not None:
    w.set_compression(mode, CompressionFormat.ZSTD)
with w:
    a = w.add_connection('/vec', 'geometry_msgs/msg/Vector3', typestore=ts)
    b = w.add_connection('/text', 'std_msgs/msg/String', typestore=ts)
    for i in range(300):
        t = 1_700_000_000_000_000_000 + i * 10_000_000
        w.write(a, t, ts.serialize_cdr(Vector3(x=i * 0.5, y=-i / 3, z=1e-300 * i), 'geometry_msgs/msg/Vector3'))
        if i % 3 == 0:
            w.write(b, t + 5, ts.serialize_cdr(String(data='m%d' % i), 'std_msgs/msg/String'))
with Reader(path) as r:
    for c, t, raw in r.messages():
        print(c.topic, t, bytes(raw).hex())
"#;

fn check(storage: &str, compression: &str, version: u32) {
    let dir = common::tempdir();
    let bag = dir.path().join("bag");
    let v = version.to_string();
    let py = common::run_python(WRITE_AND_DUMP, &[&bag, &storage, &compression, &v]);
    let mut theirs: Vec<(String, u64, String)> = py
        .lines()
        .map(|l| {
            let mut it = l.split(' ');
            (
                it.next().unwrap().to_string(),
                it.next().unwrap().parse().unwrap(),
                it.next().unwrap_or("").to_string(),
            )
        })
        .collect();
    theirs.sort_by_key(|m| m.1);
    let rec = ingest::open(std::slice::from_ref(&bag)).unwrap();
    let want_format = if storage == "mcap" {
        Format::Rosbag2Mcap
    } else {
        Format::Rosbag2Sqlite3
    };
    assert_eq!(rec.format, want_format);
    assert_eq!(rec.message_count(), theirs.len() as u64);
    let mut ours = Vec::new();
    let report = rec
        .read(&TopicFilter::All, |m| {
            let hex: String = m.data.iter().map(|b| format!("{b:02x}")).collect();
            ours.push((m.connection.topic.clone(), m.log_time_ns, hex));
            ControlFlow::Continue(())
        })
        .unwrap();
    assert!(!report.data_loss, "{:?}", report.warnings);
    assert_eq!(ours, theirs, "{storage} {compression} v{version}");
    let c = rec.connections_of("/vec").next().unwrap();
    assert_eq!(c.msgtype, "geometry_msgs/msg/Vector3");
    assert_eq!(c.message_encoding, "cdr");
    // The storage file given directly reads the same.
    if compression != "file" {
        let files = rec.files.clone();
        let direct = ingest::open(&files).unwrap();
        assert_eq!(direct.message_count(), theirs.len() as u64);
    }
}

#[test]
fn sqlite3_uncompressed() {
    check("sqlite3", "none", 8);
    check("sqlite3", "none", 9);
}

#[test]
fn sqlite3_zstd_file_and_message() {
    check("sqlite3", "file", 8);
    check("sqlite3", "message", 8);
}

#[test]
fn mcap_storage() {
    check("mcap", "none", 8);
    check("mcap", "file", 8);
    check("mcap", "message", 8);
}

/// A zstd storage file that decompresses far beyond its size (a "bomb") is refused with the
/// file named and what to do, after writing at most the cap (1000× plus 64 MiB) to the
/// temporary directory, and the temporary copy is gone afterwards. Both the streamed case (no
/// size in the frame header) and a frame that declares its size are checked.
#[test]
fn zstd_storage_bomb_is_refused() {
    use std::io::Write;
    let dir = common::tempdir();
    let bag = dir.path().join("bag");
    common::run_python(WRITE_AND_DUMP, &[&bag, &"sqlite3", &"file", &"8"]);
    let storage = std::fs::read_dir(&bag)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "zstd"))
        .expect("rosbags wrote a .zstd storage file");
    let zeros = vec![0u8; 1 << 20];
    for declare in [false, true] {
        let mut enc = zstd::stream::write::Encoder::new(Vec::new(), 3).unwrap();
        let total: u64 = 100 << 20;
        if declare {
            enc.set_pledged_src_size(Some(total)).unwrap();
            enc.include_contentsize(true).unwrap();
        } else {
            enc.include_contentsize(false).unwrap();
        }
        for _ in 0..100 {
            enc.write_all(&zeros).unwrap();
        }
        let bomb = enc.finish().unwrap();
        assert!(bomb.len() < 20_000, "{} bytes", bomb.len());
        std::fs::write(&storage, &bomb).unwrap();
        let tmp = dir.path().join(format!("tmp-{declare}"));
        std::fs::create_dir(&tmp).unwrap();
        let out = common::odocal()
            .arg("inspect")
            .arg(&bag)
            .env("TMPDIR", &tmp)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{err}");
        assert!(
            err.contains(&storage.display().to_string())
                && err.contains("more than")
                && err.contains("zstd -d"),
            "{err}"
        );
        assert_eq!(
            std::fs::read_dir(&tmp).unwrap().count(),
            0,
            "temporary copy left behind"
        );
    }
}

/// Edits a rosbags-written sqlite3 bag (argv[1], its .db3 file) with rows no reader can use
/// as they are: a negative timestamp, a timestamp stored as text, a topic id the topics table
/// lacks; with argv[2] == "bomb", also a per-message zstd payload far beyond the size cap.
const DAMAGE_ROWS: &str = r#"
import sqlite3, sys
con = sqlite3.connect(sys.argv[1])
tid = con.execute("SELECT id FROM topics WHERE name = '/vec'").fetchone()[0]
blob = con.execute("SELECT data FROM messages WHERE topic_id = ? LIMIT 1", (tid,)).fetchone()[0]
rows = [(tid, -5, blob), (tid, 'late', blob), (tid + 100, 1_700_000_000_500_000_000, blob)]
if sys.argv[2] == 'bomb':
    import zstandard
    rows.append((tid, 1_700_000_000_600_000_000, zstandard.ZstdCompressor().compress(bytes(64 << 20))))
con.executemany("INSERT INTO messages (topic_id, timestamp, data) VALUES (?, ?, ?)", rows)
con.commit()
"#;

/// rosbag2 rows with an unreadable or negative timestamp, an unknown topic id, or a
/// per-message zstd payload beyond the cap are each reported as lost messages (data loss,
/// exit code 3), never skipped silently, clamped or cut; the good messages still read.
#[test]
fn unusable_rosbag2_rows_reach_the_data_loss_report() {
    for compression in ["none", "message"] {
        let dir = common::tempdir();
        let bag = dir.path().join("bag");
        common::run_python(WRITE_AND_DUMP, &[&bag, &"sqlite3", &compression, &"8"]);
        let db3 = std::fs::read_dir(&bag)
            .unwrap()
            .map(|e| e.unwrap().path())
            .find(|p| p.extension().is_some_and(|e| e == "db3"))
            .unwrap();
        let bomb = if compression == "message" { "bomb" } else { "" };
        common::run_python(DAMAGE_ROWS, &[&db3, &bomb]);
        let rec = ingest::open(std::slice::from_ref(&bag)).unwrap();
        let mut n = 0u64;
        let report = rec
            .read(&TopicFilter::All, |_| {
                n += 1;
                ControlFlow::Continue(())
            })
            .unwrap();
        assert_eq!(n, 400, "{compression}: the 300 + 100 good messages");
        let lost: Vec<&str> = report
            .warnings
            .iter()
            .filter(|w| w.kind == ingest::WarningKind::MessageLost)
            .map(|w| w.what.as_str())
            .collect();
        assert!(report.data_loss, "{compression}: {lost:?}");
        let expect = if bomb.is_empty() { 3 } else { 4 };
        assert_eq!(lost.len(), expect, "{compression}: {lost:?}");
        assert!(
            lost.iter().any(|w| w.contains("negative timestamp -5")),
            "{lost:?}"
        );
        assert!(lost.iter().any(|w| w.contains("unreadable")), "{lost:?}");
        assert!(
            lost.iter().any(|w| w.contains("not in the topics table")),
            "{lost:?}"
        );
        if !bomb.is_empty() {
            assert!(lost.iter().any(|w| w.contains("more than")), "{lost:?}");
        }
        let out = common::odocal()
            .arg("inspect")
            .arg("--check")
            .arg(&bag)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(3), "{compression}");
    }
}
