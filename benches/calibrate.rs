//! End-to-end calibration benchmark (issue 4): a simulated session of about an hour
//! (encoders 50 Hz, IMU 100 Hz, ground truth 10 Hz; the paper's protocol) is written as a
//! zstd MCAP, then opened, extracted and calibrated. Prints wall times, messages/s and peak
//! memory (VmHWM). Baseline in the same run: reading every message of the file with the
//! `mcap` crate alone (memory map + `MessageStream`), which any calibration must at least do.
//!
//! Targets (checked; exit status 1 on a miss): best of 3 end-to-end times below
//! [`TOTAL_TARGET_S`], and at most [`RATIO_TARGET`] × the baseline read.
//!
//! ```sh
//! cargo bench --no-default-features --bench calibrate
//! ```

use odocal::calibrate::config::Config;
use odocal::calibrate::session::{load_one, run};
use odocal::sim::{mcap_out::write_mcap_file, simulate, SessionSpec};
use std::time::Instant;

/// End to end (open, extract, calibrate), seconds, release build.
const TOTAL_TARGET_S: f64 = 1.0;
/// End to end / raw mcap read of the same file, at most.
const RATIO_TARGET: f64 = 10.0;

/// Baseline: every message of the file read by the `mcap` crate alone.
fn raw_read_s(path: &std::path::Path) -> f64 {
    let t = Instant::now();
    let file = std::fs::File::open(path).unwrap();
    let map = unsafe { memmap2::Mmap::map(&file) }.unwrap();
    let mut n = 0u64;
    for m in mcap::MessageStream::new(&map).unwrap() {
        n += m.unwrap().data.len() as u64;
    }
    std::hint::black_box(n);
    t.elapsed().as_secs_f64()
}

fn vm_hwm_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with("VmHWM:")).and_then(|l| {
                l.split_whitespace()
                    .nth(1)
                    .and_then(|v| v.parse::<f64>().ok())
            })
        })
        .map(|kb| kb / 1024.0)
        .unwrap_or(f64::NAN)
}

fn main() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("hour.mcap");
    let mut spec = SessionSpec::paper();
    spec.encoder.rate_hz = 50.0;
    spec.gyro.rate_hz = 100.0;
    spec.ground_truth.rate_hz = 10.0;
    let t = Instant::now();
    let sess = simulate(&spec);
    write_mcap_file(&sess, &path, true).unwrap();
    drop(sess);
    let size = std::fs::metadata(&path).unwrap().len() as f64 / 1e6;
    println!(
        "simulated {:.0} s session, {size:.1} MB MCAP in {:.2} s",
        spec_duration(&path),
        t.elapsed().as_secs_f64()
    );
    let before = vm_hwm_mb();
    let cfg = Config::default();
    let base = (0..3)
        .map(|_| raw_read_s(&path))
        .fold(f64::INFINITY, f64::min);
    println!("baseline: raw mcap read of every message {base:.3} s (best of 3)");
    let mut best = f64::INFINITY;
    for rep in 0..3 {
        let t = Instant::now();
        let l = load_one(&path, &cfg, true).unwrap();
        let t_load = t.elapsed().as_secs_f64();
        let c = run(&l, &cfg, 1);
        let total = t.elapsed().as_secs_f64();
        best = best.min(total);
        let msgs = l.signals.wheels.len()
            + l.signals.gyro.as_ref().map_or(0, |g| g.t_ns.len())
            + l.signals.truth.as_ref().map_or(0, |g| g.t_ns.len());
        println!(
            "rep {rep}: read+extract {t_load:.3} s ({:.2} M msg/s), calibrate {:.3} s, total {total:.3} s; {} runs, heading E_b {:.5} E_d {:.5}",
            msgs as f64 / t_load / 1e6,
            total - t_load,
            c.segmentation.runs.len(),
            c.heading.as_ref().map_or(f64::NAN, |h| h.e_b),
            c.heading.as_ref().map_or(f64::NAN, |h| h.e_d),
        );
    }
    println!(
        "peak memory (VmHWM): {:.0} MB (after simulation: {before:.0} MB)",
        vm_hwm_mb()
    );
    let ratio = best / base;
    let ok_total = best < TOTAL_TARGET_S;
    let ok_ratio = ratio <= RATIO_TARGET;
    println!("\ntarget checks:");
    println!(
        "  end to end (best of 3)     {best:>8.3} s   target < {TOTAL_TARGET_S} s   {}",
        if ok_total { "ok" } else { "MISSED" }
    );
    println!(
        "  end to end / raw read      {ratio:>8.2} ×   target ≤ {RATIO_TARGET} ×   {}",
        if ok_ratio { "ok" } else { "MISSED" }
    );
    if !(ok_total && ok_ratio) {
        eprintln!("target(s) missed");
        std::process::exit(1);
    }
}

fn spec_duration(path: &std::path::Path) -> f64 {
    let rec = odocal::ingest::open(&[path.to_path_buf()]).unwrap();
    rec.duration_ns() as f64 * 1e-9
}
