//! Shared helpers for integration tests: the odocal binary, fixture paths, and the Python
//! oracle environment (rosbags, mcap, scipy, evo, polars, rerun-sdk) in `.venv`.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

pub fn fixture(rel: &str) -> PathBuf {
    root().join("fixtures").join(rel)
}

/// The third-party recordings in `fixtures/third_party` (origin and licence in
/// `fixtures/README.md`).
pub fn third_party(name: &str) -> PathBuf {
    root().join("fixtures").join("third_party").join(name)
}

/// Path of a Python interpreter that has the packages of `tests/requirements.txt`.
/// Creates `.venv` and installs them on first use (once per test binary), so `cargo test`
/// works on a fresh machine that has python3; `.ci/run` does the same up front.
pub fn python() -> PathBuf {
    static PY: OnceLock<PathBuf> = OnceLock::new();
    PY.get_or_init(|| {
        let root = root();
        let venv = root.join(".venv");
        let py = venv.join("bin").join("python");
        let req = root.join("tests").join("requirements.txt");
        let want = std::fs::read_to_string(&req).expect("tests/requirements.txt");
        let stamp = venv.join(".odocal-requirements");
        if std::fs::read_to_string(&stamp).ok().as_deref() == Some(want.as_str()) && py.exists() {
            return py;
        }
        if !py.exists() {
            run(Command::new("python3").args(["-m", "venv"]).arg(&venv));
        }
        run(Command::new(&py)
            .args(["-m", "pip", "install", "-q", "-r"])
            .arg(&req));
        std::fs::write(&stamp, want).unwrap();
        py
    })
    .clone()
}

/// Runs a Python script (inline source) with arguments; panics with its stderr on failure and
/// returns its stdout.
pub fn run_python(script: &str, args: &[&dyn AsRef<std::ffi::OsStr>]) -> String {
    let mut cmd = Command::new(python());
    cmd.arg("-c").arg(script);
    for a in args {
        cmd.arg(a.as_ref());
    }
    let out = cmd.output().expect("run python");
    assert!(
        out.status.success(),
        "python failed: {}\n{}",
        String::from_utf8_lossy(&out.stderr),
        String::from_utf8_lossy(&out.stdout)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn run(cmd: &mut Command) {
    let status = cmd
        .status()
        .unwrap_or_else(|e| panic!("cannot run {cmd:?}: {e}"));
    assert!(status.success(), "{cmd:?} failed");
}

/// The odocal binary built for these tests.
pub fn odocal() -> Command {
    Command::new(env!("CARGO_BIN_EXE_odocal"))
}

pub fn tempdir() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

pub fn exists(p: &Path) -> bool {
    p.exists()
}

/// Runs a command and asserts it succeeded, showing its stderr otherwise.
pub trait RunOk {
    fn run_ok(&mut self) -> std::process::Output;
}

impl RunOk for Command {
    fn run_ok(&mut self) -> std::process::Output {
        let out = self
            .output()
            .unwrap_or_else(|e| panic!("cannot run {self:?}: {e}"));
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        out
    }
}

/// Two-sided acceptance range for the number of hits among `n` independent trials that
/// each hit with probability `p`: the counts `lo..=hi` such that P(X < lo) ≤ α/2 and
/// P(X > hi) ≤ α/2 under Binomial(n, p). A coverage count outside it rejects "the intervals
/// have coverage p" at level α (both too few and too many hits).
pub fn binomial_range(n: u64, p: f64, alpha: f64) -> (u64, u64) {
    use statrs::distribution::{Binomial, DiscreteCDF};
    let b = Binomial::new(p, n).unwrap();
    // Largest lo with P(X ≤ lo − 1) ≤ α/2.
    let lo = (0..=n)
        .take_while(|&k| k == 0 || b.cdf(k - 1) <= alpha / 2.0)
        .last()
        .unwrap_or(0);
    // Smallest hi with P(X > hi) = 1 − cdf(hi) ≤ α/2.
    let hi = (0..=n)
        .find(|&k| 1.0 - b.cdf(k) <= alpha / 2.0)
        .unwrap_or(n);
    (lo, hi)
}

/// Significance level of the coverage checks in the tests: the seeds are fixed, so a check
/// either always passes or always fails; 1 % keeps honest intervals from failing by bad luck
/// of the chosen seeds while 85 %-coverage intervals over 40+ trials still fail.
pub const COVERAGE_ALPHA: f64 = 0.01;

/// Asserts that `hits` of `n` intervals at nominal `level` is within the two-sided binomial
/// acceptance range.
pub fn assert_coverage(name: &str, hits: u64, n: u64, level: f64) {
    let (lo, hi) = binomial_range(n, level, COVERAGE_ALPHA);
    eprintln!("{name}: coverage {hits}/{n} (accepted {lo}..={hi} for {level})");
    assert!(
        (lo..=hi).contains(&hits),
        "{name}: coverage {hits}/{n} outside the binomial acceptance range {lo}..={hi} for nominal {level}"
    );
}

/// Median interval width over repetitions divided by 2·z·rms of the estimation errors
/// (estimate − truth) over the same repetitions: ≈ 1 for honest normal intervals, whatever
/// the coverage count says. Printed.
pub fn width_ratio(name: &str, widths: &[f64], errors: &[f64], level: f64) -> f64 {
    use statrs::distribution::{ContinuousCDF, Normal};
    assert!(
        widths.len() >= 10 && widths.len() == errors.len(),
        "{name}: too few repetitions"
    );
    assert!(
        widths.iter().all(|w| w.is_finite() && *w > 0.0),
        "{name}: non-finite or empty interval"
    );
    let z = Normal::new(0.0, 1.0)
        .unwrap()
        .inverse_cdf(0.5 + level / 2.0);
    let n = errors.len() as f64;
    // RMS about zero (bias counts: an interval should cover the truth, not the mean).
    let rms = (errors.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
    let mut w = widths.to_vec();
    w.sort_by(f64::total_cmp);
    let median = w[w.len() / 2];
    let ratio = median / (2.0 * z * rms);
    eprintln!(
        "{name}: median width {median:.3e}, 2·z·rms error {:.3e} (rms {rms:.3e}), ratio {ratio:.2}",
        2.0 * z * rms
    );
    ratio
}

/// Asserts that intervals are as wide as the scatter of the estimates says they should be:
/// [`width_ratio`] within `range` (e.g. 0.5..=1.6: with 16–40 repetitions the rms itself is
/// uncertain by ±20–35 %). An interval [0, ∞) fails this, and so does one that covers only
/// because it is far too wide.
pub fn assert_width(name: &str, ratio: f64, range: std::ops::RangeInclusive<f64>) {
    assert!(
        range.contains(&ratio),
        "{name}: median interval width is {ratio:.2}× what the scatter of the estimates implies (accepted {range:?})"
    );
}

/// Peak virtual memory of this process in MB (VmPeak from /proc/self/status): catches a large
/// allocation even if its pages are never touched. Linux only; panics elsewhere or if the
/// field is missing, so that a check built on it cannot pass vacuously.
pub fn vm_peak_mb() -> f64 {
    let s = std::fs::read_to_string("/proc/self/status")
        .expect("/proc/self/status (the allocation checks need Linux)");
    let kb: f64 = s
        .lines()
        .find(|l| l.starts_with("VmPeak:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse().ok())
        .expect("VmPeak in /proc/self/status");
    kb / 1024.0
}
