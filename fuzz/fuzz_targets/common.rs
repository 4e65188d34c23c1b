//! Writes the input to a temporary file and reads it completely as a recording.

use std::ops::ControlFlow;

pub fn read_container(name: &str, data: &[u8]) {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join(name);
    std::fs::write(&p, data).unwrap();
    if let Ok(rec) = odocal::ingest::open(&[p]) {
        let _ = rec.read(&odocal::ingest::TopicFilter::All, |m| {
            std::hint::black_box(m.data);
            ControlFlow::Continue(())
        });
    }
}
