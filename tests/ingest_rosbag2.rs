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
