//! The msg engineer's fixture recordings (`fixtures/ingest/recordings`, written by
//! `fixtures/make_fixtures.py` with rosbags and the Python mcap package): every container reads
//! exactly the messages of the JSON listing (topic, type, log time, raw bytes), in log-time
//! order, and every payload decodes with the definition the recording carries (or the
//! built-in one).

mod common;

use std::ops::ControlFlow;
use std::path::PathBuf;

use odocal::ingest::{self, TopicFilter};
use odocal::msg::{normalize_type_name, Decoder, Wire};

fn listings() -> Vec<PathBuf> {
    let dir = common::fixture("ingest/recordings");
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map(|rd| rd.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    v.retain(|p| p.extension().is_some_and(|e| e == "json"));
    v.sort();
    v
}

#[test]
fn every_fixture_recording_matches_its_listing() {
    let files = listings();
    assert!(!files.is_empty(), "no fixture listings found");
    for listing in files {
        let doc: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&listing).unwrap()).unwrap();
        let rec_path = common::fixture("ingest").join(doc["recording"].as_str().unwrap());
        let rec = ingest::open(std::slice::from_ref(&rec_path)).unwrap_or_else(|e| panic!("{e}"));
        let mut want: Vec<(String, String, u64, String)> = doc["messages"]
            .as_array()
            .unwrap()
            .iter()
            .map(|m| {
                (
                    m["topic"].as_str().unwrap().to_string(),
                    normalize_type_name(m["msgtype"].as_str().unwrap()),
                    m["log_time_ns"].as_u64().unwrap(),
                    m["hex"].as_str().unwrap().to_string(),
                )
            })
            .collect();
        assert_eq!(
            rec.message_count(),
            want.len() as u64,
            "{}",
            rec_path.display()
        );
        let decoders: Vec<Option<Decoder>> = rec
            .connections()
            .iter()
            .map(|c| {
                let wire = Wire::from_message_encoding(&c.message_encoding).ok()?;
                let (defs, _) = c.definitions().ok()?;
                Decoder::new(&defs, wire).ok()
            })
            .collect();
        let mut got = Vec::new();
        let report = rec
            .read(&TopicFilter::All, |m| {
                let c = m.connection;
                match decoders[c.id as usize].as_ref() {
                    Some(dec) => {
                        dec.decode(m.data).unwrap_or_else(|e| {
                            panic!(
                                "{}: {} at {}: {e}",
                                rec_path.display(),
                                c.topic,
                                m.log_time_ns
                            )
                        });
                    }
                    // A custom type in a bag without definitions: inspect lists it as missing.
                    None => assert!(
                        c.definition.is_empty(),
                        "{}: no decoder for {}",
                        rec_path.display(),
                        c.msgtype
                    ),
                }
                let hex: String = m.data.iter().map(|b| format!("{b:02x}")).collect();
                got.push((
                    c.topic.clone(),
                    normalize_type_name(&c.msgtype),
                    m.log_time_ns,
                    hex,
                ));
                ControlFlow::Continue(())
            })
            .unwrap();
        assert!(
            !report.data_loss,
            "{}: {:?}",
            rec_path.display(),
            report.warnings
        );
        assert!(
            got.windows(2).all(|w| w[0].2 <= w[1].2),
            "{}: not in log-time order",
            rec_path.display()
        );
        got.sort_by(|a, b| (a.2, &a.0, &a.3).cmp(&(b.2, &b.0, &b.3)));
        want.sort_by(|a, b| (a.2, &a.0, &a.3).cmp(&(b.2, &b.0, &b.3)));
        assert_eq!(got, want, "{}", rec_path.display());
    }
}
