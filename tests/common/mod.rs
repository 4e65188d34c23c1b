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

/// P(lo ≤ X ≤ hi) for X ~ Binomial(n, p): how often a check with acceptance range
/// `lo..=hi` passes intervals whose true coverage is `p`.
pub fn pass_probability(n: u64, (lo, hi): (u64, u64), p: f64) -> f64 {
    use statrs::distribution::{Binomial, DiscreteCDF};
    let b = Binomial::new(p, n).unwrap();
    let below = if lo == 0 { 0.0 } else { b.cdf(lo - 1) };
    (b.cdf(hi) - below).clamp(0.0, 1.0)
}

/// Significance level of the coverage checks: the central 99 % range of Binomial(n, level).
/// The seeds are fixed, so a check either always passes or always fails; 1 % keeps honest
/// intervals from failing by bad luck of the chosen seeds.
pub const COVERAGE_ALPHA: f64 = 0.01;

/// Power every coverage check must have: intervals whose coverage is [`POWER_GAP`] below the
/// nominal level (85 % for a 95 % interval) pass with probability at most
/// [`MAX_PASS_BELOW`]. At α = 0.01 this needs n ≥ 150 intervals; the tests use n = 200,
/// where the range for 0.95 is 181..=197 and P(pass | 0.85) = 0.015 (power 98.5 %),
/// P(pass | 0.90) = 0.47, P(pass | 0.99) = 0.32 (`coverage_checks_have_power` in
/// tests/est_nonsys.rs checks these numbers).
pub const POWER_GAP: f64 = 0.10;
pub const MAX_PASS_BELOW: f64 = 0.05;

/// Asserts that `hits` of `n` intervals at nominal `level` is within the two-sided binomial
/// acceptance range, and that `n` is large enough for the check to fail an interval
/// [`POWER_GAP`] below nominal (panics otherwise, whatever the hits).
pub fn assert_coverage(name: &str, hits: u64, n: u64, level: f64) {
    let range = binomial_range(n, level, COVERAGE_ALPHA);
    let weak = pass_probability(n, range, level - POWER_GAP);
    assert!(
        weak <= MAX_PASS_BELOW,
        "{name}: {n} intervals are too few for a coverage check: one with coverage {:.2} would pass with probability {weak:.2}",
        level - POWER_GAP
    );
    let (lo, hi) = range;
    eprintln!(
        "{name}: coverage {hits}/{n} = {:.3} (accepted {lo}..={hi} for {level}; P(pass | {:.2}) = {weak:.3})",
        hits as f64 / n as f64,
        level - POWER_GAP
    );
    assert!(
        (lo..=hi).contains(&hits),
        "{name}: coverage {hits}/{n} outside the binomial acceptance range {lo}..={hi} for nominal {level}"
    );
}

/// Asserts a coverage *claim* for an interval marked APPROXIMATE whose documented coverage is
/// the range `claim` (e.g. 0.52..0.77): the hits must lie between the lower end of the
/// acceptance range of `claim.0` and the upper end of that of `claim.1` (two-sided: an
/// interval better than claimed fails too, so the documented figure stays true).
pub fn assert_claimed_coverage(name: &str, hits: u64, n: u64, claim: (f64, f64)) {
    let lo = binomial_range(n, claim.0, COVERAGE_ALPHA).0;
    let hi = binomial_range(n, claim.1, COVERAGE_ALPHA).1;
    eprintln!(
        "{name}: coverage {hits}/{n} = {:.3} (claimed {:.2}-{:.2}: accepted {lo}..={hi})",
        hits as f64 / n as f64,
        claim.0,
        claim.1
    );
    assert!(
        (lo..=hi).contains(&hits),
        "{name}: coverage {hits}/{n} contradicts the documented {:.2}-{:.2} (accepted {lo}..={hi})",
        claim.0,
        claim.1
    );
}

/// How wide intervals are against the scatter of their estimates: 1 / rms of the errors
/// (estimate − truth) each divided by the standard deviation its interval implies,
/// width/(2·z). About 1 for honest intervals (for repetitions of one setting it is the
/// interval width over 2·z·rms error); above 1 for intervals too wide, below for too narrow.
/// Works across a swept grid, where widths differ from session to session. An infinite width
/// (a k interval from 0) counts as an error of 0 standard deviations. Printed.
pub fn width_ratio(name: &str, widths: &[f64], errors: &[f64], level: f64) -> f64 {
    use statrs::distribution::{ContinuousCDF, Normal};
    assert!(
        widths.len() >= 10 && widths.len() == errors.len(),
        "{name}: too few repetitions"
    );
    assert!(
        widths.iter().all(|w| *w > 0.0) && errors.iter().all(|e| e.is_finite()),
        "{name}: empty interval or non-finite error"
    );
    let z = Normal::new(0.0, 1.0)
        .unwrap()
        .inverse_cdf(0.5 + level / 2.0);
    let n = errors.len() as f64;
    // RMS about zero (bias counts: an interval should cover the truth, not the mean).
    let ms = widths
        .iter()
        .zip(errors)
        .map(|(w, e)| (e * 2.0 * z / w).powi(2))
        .sum::<f64>()
        / n;
    let ratio = 1.0 / ms.sqrt();
    let mut w = widths.to_vec();
    w.sort_by(f64::total_cmp);
    eprintln!(
        "{name}: median width {:.3e}, rms error / implied sd {:.3}: width ratio {ratio:.3}",
        w[w.len() / 2],
        ms.sqrt()
    );
    ratio
}

/// Width bound of the coverage tests: [`width_ratio`] within ±25 % of 1 (at n = 200 the rms of
/// standard normal errors is itself uncertain by about ±10 %, 95 %).
pub const WIDTH_RANGE: std::ops::RangeInclusive<f64> = 0.75..=1.3;

/// Asserts that intervals are as wide as the scatter of the estimates says they should be:
/// [`width_ratio`] within `range` ([`WIDTH_RANGE`]). An interval [0, ∞) fails this, and so
/// does one that covers only because it is far too wide.
pub fn assert_width(name: &str, ratio: f64, range: std::ops::RangeInclusive<f64>) {
    assert!(
        range.contains(&ratio),
        "{name}: intervals are {ratio:.2}× as wide as the scatter of the estimates implies (accepted {range:?})"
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

/// The diagnosis codes of a `calibrate --json` document's `warnings`, in order.
pub fn codes(doc: &serde_json::Value) -> Vec<String> {
    doc["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w["code"].as_str().unwrap().to_string())
        .collect()
}

/// Runs an odocal command that prints a JSON document (`--json`), asserting it ended with
/// the exit code of a result (0, or 2 for a result with warnings), and returns the document.
pub fn json_of(cmd: &mut Command) -> serde_json::Value {
    let o = cmd
        .output()
        .unwrap_or_else(|e| panic!("cannot run {cmd:?}: {e}"));
    assert!(
        o.status.code().is_some_and(|c| c == 0 || c == 2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).unwrap()
}
