//! The SIGBUS handler, with the test-only hook that truncates a recording right after it is
//! mapped (cargo feature `test-hooks`, which this test requires and no shipped build has).

mod common;

/// A recording truncated by another process while odocal has it mapped: the access past the
/// new end raises SIGBUS, which must end in a message and exit 1, not "Bus error". The
/// test hook (feature `test-hooks`) truncates the copy right after it is mapped.
#[cfg(unix)]
#[test]
fn truncated_while_mapped_says_so() {
    let dir = common::tempdir();
    let copy = dir.path().join("growing.mcap");
    std::fs::copy(common::fixture("demo/session.mcap"), &copy).unwrap();
    let out = common::odocal()
        .arg("inspect")
        .arg(&copy)
        .env("ODOCAL_TEST_TRUNCATE_AFTER_MAP", "1")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("truncated by another process"), "{err}");
    assert_eq!(
        std::fs::metadata(&copy).unwrap().len(),
        0,
        "the hook did not run"
    );
}
