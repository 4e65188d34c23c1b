//! End-to-end calibration benchmark (issue 4): a simulated session of about an hour
//! (encoders 50 Hz, IMU 100 Hz, ground truth 10 Hz; the paper's protocol) is written as a
//! zstd MCAP, then opened, extracted and calibrated. Prints wall times, messages/s and peak
//! memory (VmHWM). Target: < 1 s end to end in a release build.
//!
//! ```sh
//! cargo bench --no-default-features --bench calibrate
//! ```

use odocal::calibrate::config::Config;
use odocal::calibrate::session::{load_one, run};
use odocal::sim::{mcap_out::write_mcap_file, simulate, SessionSpec};
use std::time::Instant;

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
    for rep in 0..3 {
        let t = Instant::now();
        let l = load_one(&path, &cfg, true).unwrap();
        let t_load = t.elapsed().as_secs_f64();
        let c = run(&l, &cfg, 1);
        let total = t.elapsed().as_secs_f64();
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
}

fn spec_duration(path: &std::path::Path) -> f64 {
    let rec = odocal::ingest::open(&[path.to_path_buf()]).unwrap();
    rec.duration_ns() as f64 * 1e-9
}
