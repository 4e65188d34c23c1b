//! The bodies of the fuzz targets, as plain functions: the cargo-fuzz binaries call them,
//! and so does the stable mutation smoke of the CI (`tests/fuzz_smoke.rs`, which includes
//! this file), so both drive exactly the same entry points.

#![allow(dead_code)]

use std::ops::ControlFlow;

use odocal::msg::{
    resolve_definitions, Decoder, Dialect, Extractor, FieldPath, Leaves, MsgDefs, Scalar, Wire,
};

/// Writes the input to a temporary file named `name` and reads it completely as a
/// recording (all topics, then one topic).
pub fn read_container(name: &str, data: &[u8]) {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join(name);
    std::fs::write(&p, data).unwrap();
    if let Ok(rec) = odocal::ingest::open(&[p]) {
        let _ = rec.read(&odocal::ingest::TopicFilter::All, |m| {
            std::hint::black_box(m.data);
            ControlFlow::Continue(())
        });
        let _ = rec.read(&odocal::ingest::TopicFilter::topics(["/imu"]), |m| {
            std::hint::black_box(m.data);
            ControlFlow::Continue(())
        });
    }
}

/// Target `mcap`.
pub fn mcap(data: &[u8]) {
    read_container("x.mcap", data)
}

/// Target `ros1_bag`.
pub fn ros1_bag(data: &[u8]) {
    read_container("x.bag", data)
}

/// Target `rosbag2_sqlite`.
pub fn rosbag2_sqlite(data: &[u8]) {
    read_container("x.db3", data)
}

/// Full decode and field extraction of a few standard types; how many of them decoded
/// (for the smoke's check that valid seeds do decode).
fn decode(data: &[u8], dialect: Dialect, wire: Wire) -> usize {
    let mut decoded = 0;
    let types = match dialect {
        Dialect::Ros1 => [
            "sensor_msgs/Imu",
            "sensor_msgs/JointState",
            "nav_msgs/Odometry",
        ],
        _ => [
            "sensor_msgs/msg/Imu",
            "sensor_msgs/msg/JointState",
            "nav_msgs/msg/Odometry",
        ],
    };
    for ty in types {
        let defs = MsgDefs::builtin(ty, dialect).expect("built-in definition");
        let dec = Decoder::new(&defs, wire).expect("decoder of a built-in definition");
        decoded += usize::from(std::hint::black_box(dec.decode(data)).is_ok());
        let paths = [
            FieldPath::parse("header.stamp").unwrap(),
            FieldPath::parse("header.frame_id").unwrap(),
        ];
        let ex = Extractor::compile(&defs, wire, &paths).expect("extractor of header fields");
        let mut out = [Scalar::Missing; 2];
        let _ = std::hint::black_box(ex.extract(data, &mut out));
    }
    decoded
}

/// Target `cdr_decode`.
pub fn cdr_decode(data: &[u8]) -> usize {
    decode(data, Dialect::Ros2, Wire::Cdr)
}

/// Target `ros1_decode`.
pub fn ros1_decode(data: &[u8]) -> usize {
    decode(data, Dialect::Ros1, Wire::Ros1)
}

/// Target `msg_definition`: a hostile embedded definition, as a recording's schema or
/// connection header carries it. Input: `type\nencoding\n` + definition text, a NUL, then a
/// payload. The text is parsed as ingest parses it; when it parses, the decoder, the field
/// extractor and the leaf walk are built from it and run on the payload. Returns whether the
/// definition parsed (for the smoke's check that valid seeds do).
pub fn msg_definition(data: &[u8]) -> bool {
    let split = data.iter().position(|&b| b == 0).unwrap_or(data.len());
    let (text, payload) = (&data[..split], data.get(split + 1..).unwrap_or(&[]));
    let Ok(text) = std::str::from_utf8(text) else {
        return false;
    };
    let mut lines = text.splitn(3, '\n');
    let (Some(msgtype), Some(encoding)) = (lines.next(), lines.next()) else {
        return false;
    };
    let definition = lines.next().unwrap_or("");
    let message_encoding = if encoding == "ros1msg" { "ros1" } else { "cdr" };
    let Ok((defs, _)) = resolve_definitions(msgtype, definition, encoding, message_encoding) else {
        return false;
    };
    let wire = match defs.dialect() {
        Dialect::Ros1 => Wire::Ros1,
        _ => Wire::Cdr,
    };
    if let Ok(dec) = Decoder::new(&defs, wire) {
        let _ = std::hint::black_box(dec.decode(payload));
        let mut leaves = Leaves {
            values: Vec::new(),
            shape: Vec::new(),
        };
        let _ = std::hint::black_box(dec.leaves(payload, &mut leaves));
    }
    let paths = [
        FieldPath::parse("header.stamp").unwrap(),
        FieldPath::parse("data").unwrap(),
    ];
    if let Ok(ex) = Extractor::compile(&defs, wire, &paths) {
        let mut out = [Scalar::Missing; 2];
        let _ = std::hint::black_box(ex.extract(payload, &mut out));
    }
    true
}
