//! Crafted recordings: MCAP variants written with the `mcap` crate (chunked/unchunked, zstd/lz4/
//! none, without message indexes, without summary), byte-level ROS1 bags (indexed, unindexed,
//! none/bz2/lz4 chunks), and damaged files (truncated, flipped bytes, absurd lengths, empty,
//! random): never a panic, every intact message read, a warning and data loss flagged.

mod common;

use std::collections::BTreeMap;
use std::io::{Cursor, Write};
use std::ops::ControlFlow;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

use odocal::ingest::{self, Format, IngestError, ReadReport, TopicFilter};

/// (topic, log time, payload) of every message written.
type Expected = Vec<(String, u64, Vec<u8>)>;

/// Messages on two topics at different rates, with payloads that identify them.
fn messages() -> Expected {
    let mut v = Vec::new();
    for i in 0..400u64 {
        let t = 1_000_000_000 + i * 10_000_000; // 100 Hz
        v.push(("/imu".to_string(), t, payload(b'i', i, 40)));
        if i % 2 == 0 {
            v.push(("/joints".to_string(), t + 1, payload(b'j', i, 70)));
        }
    }
    v
}

fn payload(tag: u8, i: u64, len: usize) -> Vec<u8> {
    let mut p = vec![0, 1, 0, 0, tag];
    p.extend_from_slice(&i.to_le_bytes());
    p.resize(len, (i % 251) as u8);
    p
}

/// An MCAP file from `opts` holding [`messages`].
fn write_mcap(opts: mcap::WriteOptions) -> Vec<u8> {
    write_mcap_msgs(opts, &messages())
}

/// An MCAP file from `opts` holding `msgs` (topics `/imu` and `/joints`), in the order given.
fn write_mcap_msgs(opts: mcap::WriteOptions, msgs: &Expected) -> Vec<u8> {
    let mut w = opts.create(Cursor::new(Vec::new())).unwrap();
    let s1 = w
        .add_schema("sensor_msgs/msg/Imu", "ros2msg", b"float64 x")
        .unwrap();
    let s2 = w
        .add_schema(
            "sensor_msgs/msg/JointState",
            "ros2msg",
            b"float64[] position",
        )
        .unwrap();
    let c1 = w.add_channel(s1, "/imu", "cdr", &BTreeMap::new()).unwrap();
    let c2 = w
        .add_channel(s2, "/joints", "cdr", &BTreeMap::new())
        .unwrap();
    for (seq, (topic, t, data)) in msgs.iter().enumerate() {
        let channel_id = if topic == "/imu" { c1 } else { c2 };
        let h = mcap::records::MessageHeader {
            channel_id,
            sequence: seq as u32,
            log_time: *t,
            publish_time: *t,
        };
        w.write_to_known_channel(&h, data).unwrap();
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

fn mcap_variants() -> Vec<(&'static str, mcap::WriteOptions)> {
    use mcap::{Compression, WriteOptions};
    let base = || WriteOptions::new().profile("ros2").chunk_size(Some(4096));
    vec![
        ("zstd", base().compression(Some(Compression::Zstd))),
        ("lz4", base().compression(Some(Compression::Lz4))),
        ("none", base().compression(None)),
        ("unchunked", base().use_chunks(false)),
        ("no-message-indexes", base().emit_message_indexes(false)),
        ("no-summary", base().emit_summary_records(false)),
        (
            "no-summary-no-indexes",
            base()
                .emit_summary_records(false)
                .emit_message_indexes(false)
                .emit_summary_offsets(false),
        ),
    ]
}

fn save(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

/// Reads everything; returns the messages and the report.
fn read_all(path: &Path, filter: &TopicFilter) -> Result<(Expected, ReadReport), IngestError> {
    let rec = ingest::open(&[path.to_path_buf()])?;
    let mut got = Vec::new();
    let report = rec.read(filter, |m| {
        got.push((m.connection.topic.clone(), m.log_time_ns, m.data.to_vec()));
        ControlFlow::Continue(())
    })?;
    Ok((got, report))
}

#[test]
fn mcap_variants_read_completely_in_order() {
    let dir = common::tempdir();
    let want = messages();
    for (name, opts) in mcap_variants() {
        let p = save(dir.path(), &format!("{name}.mcap"), &write_mcap(opts));
        let rec = ingest::open(std::slice::from_ref(&p)).unwrap();
        assert_eq!(rec.format, Format::Mcap);
        assert_eq!(rec.message_count(), want.len() as u64, "{name}");
        let (got, report) = read_all(&p, &TopicFilter::All).unwrap();
        assert!(!report.data_loss, "{name}: {:?}", report.warnings);
        assert_eq!(got, want, "{name}");
        let (imu, _) = read_all(&p, &TopicFilter::topics(["/imu"])).unwrap();
        let want_imu: Expected = want.iter().filter(|m| m.0 == "/imu").cloned().collect();
        assert_eq!(imu, want_imu, "{name}");
        let (none, _) = read_all(&p, &TopicFilter::topics(["/nope"])).unwrap();
        assert!(none.is_empty(), "{name}");
    }
}

#[test]
fn mcap_connections_carry_schema() {
    let dir = common::tempdir();
    let p = save(
        dir.path(),
        "a.mcap",
        &write_mcap(mcap_variants().remove(0).1),
    );
    let rec = ingest::open(&[p]).unwrap();
    let c = rec.connections_of("/imu").next().unwrap();
    assert_eq!(c.msgtype, "sensor_msgs/msg/Imu");
    assert_eq!(c.message_encoding, "cdr");
    assert_eq!(c.schema_encoding, "ros2msg");
    assert_eq!(c.definition, "float64 x");
    assert_eq!(c.message_count, 400);
    assert_eq!(rec.start_ns, Some(1_000_000_000));
}

#[test]
fn truncated_mcap_keeps_intact_prefix() {
    let dir = common::tempdir();
    let want = messages();
    for (name, opts) in mcap_variants() {
        let bytes = write_mcap(opts);
        for cut in [bytes.len() / 3, bytes.len() / 2, bytes.len() * 9 / 10] {
            let p = save(dir.path(), &format!("{name}-cut.mcap"), &bytes[..cut]);
            let (got, report) = read_all(&p, &TopicFilter::All).unwrap();
            assert!(!got.is_empty(), "{name} cut at {cut}: nothing recovered");
            assert!(got.len() <= want.len());
            if got.len() < want.len() {
                assert!(
                    report.data_loss,
                    "{name} cut at {cut}: loss not flagged: {:?}",
                    report.warnings
                );
                assert!(report
                    .warnings
                    .iter()
                    .any(|w| w.to_string().contains("truncated")));
            }
            // What is recovered is exactly the first messages written, intact and in order.
            assert_eq!(
                &got[..],
                &want[..got.len()],
                "{name} cut at {cut}: not an intact prefix"
            );
        }
    }
}

#[test]
fn mcap_bad_chunk_crc_loses_only_that_chunk() {
    let dir = common::tempdir();
    let mut bytes = write_mcap(
        mcap::WriteOptions::new()
            .compression(None)
            .chunk_size(Some(4096)),
    );
    // The first chunk's messages, from the intact file's chunk index.
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let first = &summary.chunk_indexes[0];
    assert!(summary.chunk_indexes.len() > 2);
    assert!(
        (first.chunk_start_offset as usize) < 8 + 9 + 60 + 400
            && 8 + 9 + 60 + 400 < (first.chunk_start_offset + first.chunk_length) as usize
    );
    let survivors: Expected = messages()
        .into_iter()
        .filter(|m| !(first.message_start_time..=first.message_end_time).contains(&m.1))
        .collect();
    // Flip a payload byte in the middle of the first chunk (past its header).
    let at = 8 + 9 + 60 + 400;
    bytes[at] ^= 0xff;
    let p = save(dir.path(), "crc.mcap", &bytes);
    let (got, report) = read_all(&p, &TopicFilter::All).unwrap();
    assert!(report.data_loss);
    let text = report
        .warnings
        .iter()
        .map(|w| w.to_string())
        .collect::<Vec<_>>()
        .join("\n");
    assert!(text.contains("CRC"), "{text}");
    assert!(text.contains("crc.mcap"), "{text}");
    // Only that chunk is lost: every other message is read, intact and in order.
    assert!(survivors.len() < messages().len());
    assert_eq!(got, survivors);
}

#[test]
fn bad_files_are_clear_errors() {
    let dir = common::tempdir();
    let cases: Vec<(&str, Vec<u8>)> = vec![
        ("empty.mcap", vec![]),
        (
            "random.bin",
            (0..4096u32)
                .map(|i| (i.wrapping_mul(2654435761) >> 13) as u8)
                .collect(),
        ),
        ("badmagic.bag", b"#ROSBAG V1.2\nxxxxxxxxxxxx".to_vec()),
        ("short.bag", b"#ROSBAG V2.0\n\x10\x00".to_vec()),
        ("magic-only.mcap", b"\x89MCAP0\r\n".to_vec()),
    ];
    for (name, bytes) in cases {
        let p = save(dir.path(), name, &bytes);
        let res = catch_unwind(AssertUnwindSafe(|| read_all(&p, &TopicFilter::All)));
        let res = res.unwrap_or_else(|_| panic!("{name}: panicked"));
        match res {
            Err(e) => assert!(e.to_string().contains(name), "{name}: {e}"),
            Ok((got, report)) => {
                assert!(got.is_empty(), "{name}");
                assert!(report.data_loss, "{name}: {:?}", report.warnings);
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// ROS1 bags crafted byte by byte.

fn field(name: &str, value: &[u8]) -> Vec<u8> {
    let mut f = Vec::new();
    f.extend_from_slice(&((name.len() + 1 + value.len()) as u32).to_le_bytes());
    f.extend_from_slice(name.as_bytes());
    f.push(b'=');
    f.extend_from_slice(value);
    f
}

fn record(fields: &[Vec<u8>], data: &[u8]) -> Vec<u8> {
    let header: Vec<u8> = fields.concat();
    let mut r = Vec::new();
    r.extend_from_slice(&(header.len() as u32).to_le_bytes());
    r.extend_from_slice(&header);
    r.extend_from_slice(&(data.len() as u32).to_le_bytes());
    r.extend_from_slice(data);
    r
}

fn ros_time(t: u64) -> Vec<u8> {
    let mut v = ((t / 1_000_000_000) as u32).to_le_bytes().to_vec();
    v.extend_from_slice(&((t % 1_000_000_000) as u32).to_le_bytes());
    v
}

fn connection_record(id: u32, topic: &str, ty: &str) -> Vec<u8> {
    let data = [
        field("topic", topic.as_bytes()),
        field("type", ty.as_bytes()),
        field("md5sum", b"0123456789abcdef0123456789abcdef"),
        field("message_definition", b"float64 x\n"),
    ]
    .concat();
    record(
        &[
            field("op", &[7]),
            field("conn", &id.to_le_bytes()),
            field("topic", topic.as_bytes()),
        ],
        &data,
    )
}

/// The bag header record (padded like rosbag does; field sizes do not depend on values).
fn bag_header(index_pos: u64, chunk_count: u32) -> Vec<u8> {
    let fields = [
        field("op", &[3]),
        field("index_pos", &index_pos.to_le_bytes()),
        field("conn_count", &2u32.to_le_bytes()),
        field("chunk_count", &chunk_count.to_le_bytes()),
    ];
    record(&fields, &[b' '; 4000])
}

/// A bag with [`messages`] in chunks of 50 messages.
fn write_bag(compression: &str, indexed: bool) -> Vec<u8> {
    write_bag_msgs(compression, indexed, &messages(), 50)
}

/// A bag with `msgs` (topics `/imu` and `/joints`) in the order given, `per_chunk` messages
/// to a chunk.
fn write_bag_msgs(compression: &str, indexed: bool, msgs: &Expected, per_chunk: usize) -> Vec<u8> {
    let conn_of = |topic: &str| if topic == "/imu" { 0u32 } else { 1 };
    let conns = [
        connection_record(0, "/imu", "sensor_msgs/Imu"),
        connection_record(1, "/joints", "sensor_msgs/JointState"),
    ];
    let mut body = Vec::new(); // everything after the bag header
    let header_len = 13 + bag_header(0, 0).len();
    let mut infos = Vec::new();
    for (ci, group) in msgs.chunks(per_chunk).enumerate() {
        let mut plain = Vec::new();
        if ci == 0 {
            plain.extend(conns.concat());
        }
        let mut counts = BTreeMap::new();
        for (topic, t, data) in group {
            let c = conn_of(topic);
            *counts.entry(c).or_insert(0u32) += 1;
            plain.extend(record(
                &[
                    field("op", &[2]),
                    field("conn", &c.to_le_bytes()),
                    field("time", &ros_time(*t)),
                ],
                data,
            ));
        }
        let compressed = match compression {
            "none" => plain.clone(),
            "bz2" => {
                let mut e = bzip2::write::BzEncoder::new(Vec::new(), bzip2::Compression::default());
                e.write_all(&plain).unwrap();
                e.finish().unwrap()
            }
            "lz4" => {
                let mut e = lz4_flex::frame::FrameEncoder::new(Vec::new());
                e.write_all(&plain).unwrap();
                e.finish().unwrap()
            }
            _ => unreachable!(),
        };
        let pos = (header_len + body.len()) as u64;
        body.extend(record(
            &[
                field("op", &[5]),
                field("compression", compression.as_bytes()),
                field("size", &(plain.len() as u32).to_le_bytes()),
            ],
            &compressed,
        ));
        let mut data = Vec::new();
        for (c, n) in &counts {
            data.extend_from_slice(&c.to_le_bytes());
            data.extend_from_slice(&n.to_le_bytes());
        }
        infos.push(record(
            &[
                field("op", &[6]),
                field("ver", &1u32.to_le_bytes()),
                field("chunk_pos", &pos.to_le_bytes()),
                field(
                    "start_time",
                    &ros_time(group.iter().map(|m| m.1).min().unwrap()),
                ),
                field(
                    "end_time",
                    &ros_time(group.iter().map(|m| m.1).max().unwrap()),
                ),
                field("count", &(counts.len() as u32).to_le_bytes()),
            ],
            &data,
        ));
    }
    let index_pos = (header_len + body.len()) as u64;
    let chunk_count = infos.len() as u32;
    if indexed {
        body.extend(conns.concat());
        body.extend(infos.concat());
    }
    let mut out = b"#ROSBAG V2.0\n".to_vec();
    out.extend(bag_header(
        if indexed { index_pos } else { 0 },
        if indexed { chunk_count } else { 0 },
    ));
    assert_eq!(out.len(), header_len);
    out.extend(body);
    out
}

#[test]
fn ros1_bags_read_completely() {
    let dir = common::tempdir();
    let want = messages();
    for compression in ["none", "bz2", "lz4"] {
        for indexed in [true, false] {
            let name = format!("{compression}-{indexed}.bag");
            let p = save(dir.path(), &name, &write_bag(compression, indexed));
            let rec = ingest::open(std::slice::from_ref(&p)).unwrap();
            assert_eq!(rec.format, Format::Ros1Bag);
            assert_eq!(rec.message_count(), want.len() as u64, "{name}");
            assert!(
                rec.compression.contains(compression),
                "{name}: {:?}",
                rec.compression
            );
            let (got, report) = read_all(&p, &TopicFilter::All).unwrap();
            assert!(!report.data_loss, "{name}: {:?}", report.warnings);
            assert_eq!(got, want, "{name}");
            let c = rec.connections_of("/imu").next().unwrap();
            assert_eq!(
                (c.msgtype.as_str(), c.message_encoding.as_str()),
                ("sensor_msgs/Imu", "ros1")
            );
            assert_eq!(c.definition, "float64 x\n");
        }
    }
}

#[test]
fn truncated_ros1_bags_keep_intact_messages() {
    let dir = common::tempdir();
    let want = messages();
    for compression in ["none", "bz2", "lz4"] {
        let bytes = write_bag(compression, true);
        let cut = bytes.len() / 2;
        let p = save(dir.path(), "cut.bag", &bytes[..cut]);
        let (got, report) = read_all(&p, &TopicFilter::All).unwrap();
        assert!(report.data_loss, "{compression}");
        assert!(
            !got.is_empty() && got.len() < want.len(),
            "{compression}: {}",
            got.len()
        );
        assert_eq!(&want[..got.len()], &got[..], "{compression}");
    }
}

#[test]
#[cfg_attr(
    not(target_os = "linux"),
    ignore = "the allocation check reads VmPeak from /proc/self/status (Linux only)"
)]
fn ros1_absurd_chunk_size_is_refused_without_allocating() {
    let dir = common::tempdir();
    let mut bytes = write_bag("bz2", false);
    // Declare a 4 GiB uncompressed size for the first chunk.
    let at = bytes.windows(5).position(|w| w == b"size=").unwrap() + 5;
    bytes[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
    let p = save(dir.path(), "absurd.bag", &bytes);
    let before = common::vm_peak_mb();
    let (got, report) = read_all(&p, &TopicFilter::All).unwrap();
    // Peak virtual memory of the process (other tests run in parallel threads but allocate
    // a few MB): a buffer sized from the 4 GiB declaration would show.
    let grown = common::vm_peak_mb() - before;
    assert!(grown < 1000.0, "peak virtual memory grew by {grown:.0} MB");
    assert!(report.data_loss);
    assert!(got.len() < messages().len());
}

/// Random truncations and byte flips of every kind of file: reading never panics.
#[test]
fn damaged_files_never_panic() {
    let dir = common::tempdir();
    let mut seeds: Vec<(String, Vec<u8>)> = mcap_variants()
        .into_iter()
        .map(|(n, o)| (format!("{n}.mcap"), write_mcap(o)))
        .collect();
    for c in ["none", "bz2", "lz4"] {
        seeds.push((format!("{c}.bag"), write_bag(c, true)));
        seeds.push((format!("{c}-unindexed.bag"), write_bag(c, false)));
    }
    seeds.push((
        "jackal.bag".into(),
        std::fs::read(common::third_party("jackal_odom_imu.bag")).unwrap(),
    ));
    let mut rng = 0x9e3779b97f4a7c15u64;
    let mut next = move || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng
    };
    for (name, bytes) in &seeds {
        for round in 0..12 {
            let mut b = bytes.clone();
            if round % 2 == 0 {
                b.truncate((next() % b.len() as u64) as usize);
            } else {
                for _ in 0..1 + next() % 8 {
                    let i = (next() % b.len() as u64) as usize;
                    b[i] ^= 1 << (next() % 8);
                }
            }
            let p = save(dir.path(), name, &b);
            let res = catch_unwind(AssertUnwindSafe(|| {
                let _ = read_all(&p, &TopicFilter::All);
                let _ = read_all(&p, &TopicFilter::topics(["/imu", "/imu/data"]));
            }));
            assert!(res.is_ok(), "{name} round {round}: panicked");
        }
    }
}

/// Messages written out of log-time order: `/joints` lags `/imu` by 0.6 s in the file (a
/// recorder buffering one topic), so consecutive chunks overlap in time and the reader must
/// merge them.
fn lagged_messages() -> Expected {
    let mut imu = Vec::new();
    let mut joints = Vec::new();
    for (topic, t, data) in messages() {
        if topic == "/imu" {
            imu.push((topic, t, data));
        } else {
            joints.push((topic, t, data));
        }
    }
    let lag = 60; // /imu messages (10 ms apart) written before the /joints message of a time
    let mut out = Vec::new();
    let mut j = joints.into_iter().peekable();
    for (k, m) in imu.into_iter().enumerate() {
        out.push(m);
        if k >= lag {
            let t = out[out.len() - 1 - lag].1;
            while j.peek().is_some_and(|x| x.1 <= t + 1) {
                out.push(j.next().unwrap());
            }
        }
    }
    out.extend(j);
    out
}

/// Reads `path` with `threads` decompression threads.
fn read_threads(path: &Path, threads: usize, filter: &TopicFilter) -> (Expected, ReadReport) {
    let mut rec = ingest::open(&[path.to_path_buf()]).unwrap();
    rec.set_threads(threads);
    let mut got = Vec::new();
    let report = rec
        .read(filter, |m| {
            got.push((m.connection.topic.clone(), m.log_time_ns, m.data.to_vec()));
            ControlFlow::Continue(())
        })
        .unwrap();
    (got, report)
}

/// Whether some two chunks of the listed (start, end) ranges overlap in time.
fn some_overlap(mut ranges: Vec<(u64, u64)>) -> bool {
    ranges.sort();
    ranges.windows(2).any(|w| w[1].0 <= w[0].1)
}

#[test]
fn parallel_decompression_delivers_exactly_the_sequential_sequence() {
    let dir = common::tempdir();
    let msgs = lagged_messages();
    let mut sorted = msgs.clone();
    sorted.sort_by_key(|m| m.1); // stable: ties keep file order
    let mut files = Vec::new();
    for c in [mcap::Compression::Zstd, mcap::Compression::Lz4] {
        let opts = mcap::WriteOptions::new()
            .profile("ros2")
            .chunk_size(Some(2048))
            .compression(Some(c));
        let bytes = write_mcap_msgs(opts, &msgs);
        let s = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert!(s.chunk_indexes.len() >= 10, "{}", s.chunk_indexes.len());
        let ranges = s
            .chunk_indexes
            .iter()
            .map(|c| (c.message_start_time, c.message_end_time))
            .collect();
        assert!(some_overlap(ranges), "the MCAP chunks do not overlap");
        files.push(save(dir.path(), &format!("lagged-{c:?}.mcap"), &bytes));
    }
    for compression in ["bz2", "lz4", "none"] {
        let bytes = write_bag_msgs(compression, true, &msgs, 25);
        files.push(save(
            dir.path(),
            &format!("lagged-{compression}.bag"),
            &bytes,
        ));
    }
    // Real recordings too: the simulated session and the bags of the fixtures.
    files.push(common::fixture("demo/session.mcap"));
    files.push(common::fixture("ingest/recordings/ros1_bz2.bag"));
    files.push(common::fixture("ingest/recordings/ros1_lz4.bag"));
    files.push(common::third_party("jackal_odom_imu.bag"));
    for p in &files {
        let name = p.display();
        let (one, r1) = read_threads(p, 1, &TopicFilter::All);
        assert!(!r1.data_loss, "{name}: {:?}", r1.warnings);
        assert!(!one.is_empty(), "{name}");
        assert!(
            one.windows(2).all(|w| w[0].1 <= w[1].1),
            "{name}: not in log-time order"
        );
        if p.starts_with(dir.path()) {
            assert_eq!(one, sorted, "{name}: not the messages merged by log time");
        }
        for threads in [2, 3, 8] {
            let (many, r) = read_threads(p, threads, &TopicFilter::All);
            assert_eq!(many, one, "{name}: {threads} threads");
            assert_eq!(r.warnings, r1.warnings, "{name}: {threads} threads");
        }
        // A topic filter and an early stop behave the same on many threads.
        let (imu1, _) = read_threads(p, 1, &TopicFilter::topics(["/imu", "/imu/data"]));
        let (imu4, _) = read_threads(p, 4, &TopicFilter::topics(["/imu", "/imu/data"]));
        assert_eq!(imu1, imu4, "{name}: filtered");
        let mut rec = ingest::open(std::slice::from_ref(p)).unwrap();
        rec.set_threads(4);
        let mut n = 0;
        let report = rec
            .read(&TopicFilter::All, |_| {
                n += 1;
                if n == 7 {
                    ControlFlow::Break(())
                } else {
                    ControlFlow::Continue(())
                }
            })
            .unwrap();
        assert!(report.stopped && n == 7, "{name}");
    }
}

/// Damage is reported the same way whatever the thread count: a chunk with a bad CRC in the
/// middle of a many-chunk file loses that chunk only, with the same warning and lost range.
#[test]
fn parallel_decompression_reports_damage_like_the_sequential_read() {
    let dir = common::tempdir();
    let mut bytes = write_mcap(
        mcap::WriteOptions::new()
            .compression(None)
            .chunk_size(Some(2048)),
    );
    let s = mcap::Summary::read(&bytes).unwrap().unwrap();
    let mid = &s.chunk_indexes[s.chunk_indexes.len() / 2];
    let at = (mid.chunk_start_offset + mid.chunk_length / 2) as usize;
    bytes[at] ^= 0x55;
    let p = save(dir.path(), "mid-crc.mcap", &bytes);
    let (one, r1) = read_threads(&p, 1, &TopicFilter::All);
    assert!(r1.data_loss && r1.lost.len() == 1, "{:?}", r1.warnings);
    assert_eq!(r1.warnings[0].kind, ingest::WarningKind::ChunkLost);
    for threads in [2, 4] {
        let (many, r) = read_threads(&p, threads, &TopicFilter::All);
        assert_eq!(many, one);
        assert_eq!(r.warnings, r1.warnings);
        assert_eq!(r.lost, r1.lost);
    }
}
