//! Inputs found by `cargo fuzz` (fuzz/README.md), kept as regression tests. This binary holds
//! only these tests so that the peak-memory check sees them alone.

mod common;

/// A 19 KB MCAP with a record field declaring ~1 GB (found by the `mcap` target: libFuzzer
/// out-of-memory on malloc(1094929801)). The reader must not allocate from the declaration:
/// it fails or recovers with memory bounded by the real data.
#[test]
#[cfg_attr(
    not(target_os = "linux"),
    ignore = "the allocation check reads VmPeak from /proc/self/status (Linux only)"
)]
fn record_field_declaring_a_gigabyte_does_not_allocate_it() {
    assert_bounded("ingest/fuzz/mcap-oom-declared-1gb.mcap");
}

/// A 17 KB MCAP whose summary section has a record field declaring ~1.9 GB: found by the
/// `mcap` target after the first fix; `mcap::Summary::read` allocated it.
#[test]
#[cfg_attr(
    not(target_os = "linux"),
    ignore = "the allocation check reads VmPeak from /proc/self/status (Linux only)"
)]
fn summary_record_declaring_two_gigabytes_does_not_allocate_it() {
    assert_bounded("ingest/fuzz/mcap-oom-declared-2gb.mcap");
}

/// A 17 KB MCAP whose channel record has a metadata string declaring ~1.3 GB inside a map
/// whose own length is fine: found by the `mcap` target after the second fix.
#[test]
#[cfg_attr(
    not(target_os = "linux"),
    ignore = "the allocation check reads VmPeak from /proc/self/status (Linux only)"
)]
fn channel_metadata_string_declaring_a_gigabyte_does_not_allocate_it() {
    assert_bounded("ingest/fuzz/mcap-oom-channel-metadata.mcap");
}

fn assert_bounded(fixture: &str) {
    let path = common::fixture(fixture);
    let before = common::vm_peak_mb();
    let result = std::panic::catch_unwind(|| {
        if let Ok(rec) = odocal::ingest::open(std::slice::from_ref(&path)) {
            let _ = rec.read(&odocal::ingest::TopicFilter::All, |_| {
                std::ops::ControlFlow::Continue(())
            });
        }
    });
    assert!(result.is_ok(), "reader panicked");
    let grown = common::vm_peak_mb() - before;
    assert!(
        grown < 300.0,
        "peak virtual memory grew by {grown:.0} MB for a 19 KB file"
    );
}
