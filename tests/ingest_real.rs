//! The third-party ROS1 bags in `fixtures/third_party` read with the same topics, counts, log times and
//! raw payloads as the Python `rosbags` library.

mod common;

use std::ops::ControlFlow;

use odocal::ingest::{self, TopicFilter};

const ROSBAGS_DUMP: &str = r#"
import sys
from pathlib import Path
from rosbags.rosbag1 import Reader
with Reader(Path(sys.argv[1])) as r:
    for c, t, raw in r.messages():
        print(c.topic, t, raw.hex())
"#;

/// (topic, log time, payload hex) of every message, in read order.
fn odocal_dump(path: &std::path::Path) -> Vec<(String, u64, String)> {
    let rec = ingest::open(&[path.to_path_buf()]).unwrap();
    let mut out = Vec::new();
    let report = rec
        .read(&TopicFilter::All, |m| {
            let hex: String = m.data.iter().map(|b| format!("{b:02x}")).collect();
            out.push((m.connection.topic.clone(), m.log_time_ns, hex));
            ControlFlow::Continue(())
        })
        .unwrap();
    assert!(!report.data_loss, "{:?}", report.warnings);
    assert_eq!(report.messages_read as usize, out.len());
    assert_eq!(rec.message_count() as usize, out.len());
    out
}

fn compare_with_rosbags(name: &str) {
    let path = common::third_party(name);
    let py = common::run_python(ROSBAGS_DUMP, &[&path]);
    let theirs: Vec<(String, u64, String)> = py
        .lines()
        .map(|l| {
            let mut it = l.split(' ');
            let topic = it.next().unwrap().to_string();
            let t = it.next().unwrap().parse().unwrap();
            let hex = it.next().unwrap_or("").to_string();
            (topic, t, hex)
        })
        .collect();
    let ours = odocal_dump(&path);
    assert_eq!(ours.len(), theirs.len());
    // rosbags orders ties arbitrarily: compare per topic, in time order.
    let mut a = ours.clone();
    let mut b = theirs.clone();
    a.sort();
    b.sort();
    assert_eq!(a, b);
    assert!(
        ours.windows(2).all(|w| w[0].1 <= w[1].1),
        "not in log-time order"
    );
}

#[test]
fn jackal_bag_equals_rosbags() {
    compare_with_rosbags("jackal_odom_imu.bag");
}

#[test]
fn joint_state_bag_equals_rosbags() {
    compare_with_rosbags("fake_joint_state.bag");
}

#[test]
fn topic_filter_reads_only_that_topic() {
    let rec = ingest::open(&[common::third_party("jackal_odom_imu.bag")]).unwrap();
    let mut n = 0;
    let report = rec
        .read(&TopicFilter::topics(["/imu/data"]), |m| {
            assert_eq!(m.connection.topic, "/imu/data");
            n += 1;
            ControlFlow::Continue(())
        })
        .unwrap();
    assert_eq!(n, 3061);
    assert_eq!(report.messages_read, 3061);
}
