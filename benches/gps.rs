//! GPS-scale benchmark (issue 23): E_s from GPS (`estimate::gps::fit`: the heading
//! correction's knots, the start, GLS under the white + Gauss–Markov error, its parameters by
//! REML over the grid) on outdoor sessions of 0.5, 1, 2, 4 and 8 h, timed and with the peak
//! resident memory of each, as ratios against the 0.5 h run (the baseline, measured in the
//! same run).
//!
//! The sessions are simulated in the bench's own process (an 8 h recording through
//! `odocal simulate` and `calibrate` would spend minutes writing and reading the IMU and wheel
//! messages, which is not what is measured here): wheels at 50 Hz dead-reckoned with a gyro's
//! heading (bias 10⁻⁴ rad/s, random walk 3·10⁻⁴ rad/√s), outdoor driving at 0.45–1.5 m/s with
//! gentle turns and a few stops, kept within 400 m of the start; a GPS at 10 Hz with 0.7 m
//! white + 0.7 m Gauss–Markov (60 s) error per axis and 1 % dropouts; the pipeline's options
//! (knots every 60 s, the gyro's random-walk prior). Each length runs in a child process
//! (this executable again) so that its VmHWM is its own; "input MB" is the VmHWM once the
//! session is in memory, before the fit.
//!
//! Targets (the process exits with status 1 when one is missed):
//! - the 8 h fit in under [`TIME_TARGET_S`] s with a peak RSS under [`RSS_TARGET_MB`] MB;
//! - linear time: the time per fix at 8 h at most [`LINEAR_TARGET`]× that at 0.5 h.
//!
//! The times checked are the fit's CPU time (user + system, best of [`RUNS`]): the machines
//! this runs on are shared, and the wall time (printed beside it) then counts the waits for a
//! core. The fit is single-threaded, so on an idle core the two agree.
//!
//! ```sh
//! cargo bench --no-default-features --bench gps
//! ```

#[path = "doc_section.rs"]
#[macro_use]
mod doc_section;

use odocal::estimate::gps::{fit, DeadReckoning, Fix, GpsFit, Options};
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use std::process::Command;
use std::time::Instant;

/// The 8 h fit, s.
const TIME_TARGET_S: f64 = 10.0;
/// Peak resident memory of the 8 h run (session and fit), MB.
const RSS_TARGET_MB: f64 = 150.0;
/// Time per fix at 8 h over time per fix at 0.5 h, at most.
const LINEAR_TARGET: f64 = 1.5;
/// Recording lengths, h.
const HOURS: [f64; 5] = [0.5, 1.0, 2.0, 4.0, 8.0];
/// Timed fits per length (the best counts).
const RUNS: usize = 2;
const CHILD_ENV: &str = "ODOCAL_BENCH_GPS_HOURS";

/// The peak resident memory of this process so far, MB.
fn vm_hwm_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// CPU time (user + system) of this process so far, s (Linux clock ticks of 10 ms).
fn cpu_s() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after_comm = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<f64> = after_comm
        .split_whitespace()
        .map(|x| x.parse().unwrap_or(f64::NAN))
        .collect();
    // Fields 14 and 15 of the line (utime, stime) are the 12th and 13th after the name.
    f.get(11)
        .zip(f.get(12))
        .map_or(f64::NAN, |(u, s)| (u + s) / 100.0)
}

/// An outdoor session of `hours` (see the module docs), true E_s 1.004.
fn session(hours: f64, seed: u64) -> (DeadReckoning, Vec<Fix>) {
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
    let (dt, every) = (0.02, 5);
    let n = (hours * 3600.0 / dt) as usize;
    let mut dr = DeadReckoning {
        t_s: Vec::with_capacity(n),
        ds_m: Vec::with_capacity(n),
        heading_rad: Vec::with_capacity(n),
    };
    let mut fixes = Vec::with_capacity(n / every);
    let (mut x, mut y, mut th, mut err) = (0.0f64, 0.0f64, 0.3f64, 0.0f64);
    let (mut v, mut w) = (1.0, 0.0);
    let mut g = [0.0f64; 2];
    let phi = (-(every as f64 * dt) / 60.0f64).exp();
    let normal = |rng: &mut rand_pcg::Pcg64Mcg| rng.sample::<f64, _>(StandardNormal);
    for k in 0..n {
        let t = k as f64 * dt;
        if k % 750 == 0 {
            let stop = rng.random_range(0.0..1.0) < 0.05;
            v = if stop {
                0.0
            } else {
                rng.random_range(0.45..1.5)
            };
            w = rng.random_range(-0.1..0.1);
            if x.hypot(y) > 400.0 {
                // Head back towards the start.
                let back = (-y).atan2(-x) - th;
                w = 0.1 * back.sin().signum();
            }
        }
        let ds = if k > 0 { v * dt } else { 0.0 };
        th += w * dt;
        x += 1.004 * ds * (th - 0.5 * w * dt).cos();
        y += 1.004 * ds * (th - 0.5 * w * dt).sin();
        err += 1e-4 * dt + 3e-4 * dt.sqrt() * normal(&mut rng);
        dr.t_s.push(t);
        dr.ds_m.push(ds);
        dr.heading_rad.push(th - 0.3 + err);
        if k % every == 0 {
            for gi in &mut g {
                *gi = phi * *gi + (1.0 - phi * phi).sqrt() * 0.7 * normal(&mut rng);
            }
            if rng.random_range(0.0..1.0) < 0.01 {
                continue;
            }
            fixes.push(Fix {
                t_s: t,
                east_m: x + g[0] + 0.7 * normal(&mut rng),
                north_m: y + g[1] + 0.7 * normal(&mut rng),
                rel_var_east: 1.0,
                rel_var_north: 1.0,
            });
        }
    }
    (dr, fixes)
}

fn options() -> Options {
    Options {
        knot_s: 60.0,
        heading_rw_density: Some(1.5 * 3e-4),
        ..Options::default()
    }
}

/// The child: one length, timed; prints one `RESULT` line.
fn child(hours: f64) {
    let (dr, fixes) = session(hours, 23);
    let input_mb = vm_hwm_mb();
    let (mut best, mut best_cpu) = (f64::INFINITY, f64::INFINITY);
    let mut last: Option<GpsFit> = None;
    for _ in 0..RUNS {
        let (t, c) = (Instant::now(), cpu_s());
        let f = fit(&dr, &fixes, &options()).expect("the simulated session fits");
        best = best.min(t.elapsed().as_secs_f64());
        best_cpu = best_cpu.min(cpu_s() - c);
        last = Some(f);
    }
    let f = last.expect("ran");
    println!(
        "RESULT {hours} {} {} {best} {best_cpu} {input_mb} {} {} {} {}",
        f.fixes_used,
        f.knots_rad.len(),
        vm_hwm_mb(),
        f.e_s.estimate,
        f.e_s.sd,
        f.noise.correlation_time_s
    );
}

/// One length's measurement.
struct Run {
    hours: f64,
    fixes: f64,
    knots: f64,
    time_s: f64,
    cpu_s: f64,
    input_mb: f64,
    peak_mb: f64,
    e_s: f64,
    sd: f64,
    tau: f64,
}

fn measure(hours: f64) -> Run {
    let out = Command::new(std::env::current_exe().expect("own path"))
        .env(CHILD_ENV, hours.to_string())
        .output()
        .expect("the child runs");
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .find_map(|l| l.strip_prefix("RESULT "))
        .unwrap_or_else(|| {
            panic!(
                "{hours} h: no result ({}): {}",
                out.status,
                String::from_utf8_lossy(&out.stderr)
            )
        });
    let v: Vec<f64> = line.split(' ').map(|x| x.parse().unwrap()).collect();
    Run {
        hours: v[0],
        fixes: v[1],
        knots: v[2],
        time_s: v[3],
        cpu_s: v[4],
        input_mb: v[5],
        peak_mb: v[6],
        e_s: v[7],
        sd: v[8],
        tau: v[9],
    }
}

fn main() {
    if let Ok(h) = std::env::var(CHILD_ENV) {
        child(h.parse().expect("hours"));
        return;
    }
    let load = |when: &str| {
        let l = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
        let l: Vec<&str> = l.split_whitespace().take(3).collect();
        format!("load average {} {when}", l.join(" "))
    };
    let before = load("before");
    let runs: Vec<Run> = HOURS.iter().map(|&h| measure(h)).collect();
    let base = &runs[0];
    out!("E_s from GPS (10 Hz fixes, 50 Hz wheels, knots every 60 s), by recording length (true E_s 1.004); ratios against the 0.5 h run ({before}, {}):", load("after"));
    out!();
    out!("| hours | fixes | knots | fit CPU s | ×0.5 h | per fix ×0.5 h | wall s | input MB | peak RSS MB | fit's own MB | ×0.5 h | E_s ± sd | τ s |");
    out!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for r in &runs {
        let own = r.peak_mb - r.input_mb;
        out!(
            "| {} | {:.0} | {:.0} | {:.2} | {:.1} | {:.2} | {:.2} | {:.0} | {:.0} | {:.1} | {:.1} | {:.4} ± {:.4} | {:.0} |",
            r.hours,
            r.fixes,
            r.knots,
            r.cpu_s,
            r.cpu_s / base.cpu_s,
            (r.cpu_s / r.fixes) / (base.cpu_s / base.fixes),
            r.time_s,
            r.input_mb,
            r.peak_mb,
            own,
            own / (base.peak_mb - base.input_mb),
            r.e_s,
            r.sd,
            r.tau
        );
    }
    let last = runs.last().expect("lengths");
    let linear = (last.cpu_s / last.fixes) / (base.cpu_s / base.fixes);
    let mut missed = Vec::new();
    if last.cpu_s >= TIME_TARGET_S {
        missed.push(format!(
            "{} h fit {:.2} s of CPU, target < {TIME_TARGET_S} s",
            last.hours, last.cpu_s
        ));
    }
    if last.peak_mb >= RSS_TARGET_MB {
        missed.push(format!(
            "{} h peak RSS {:.0} MB, target < {RSS_TARGET_MB} MB",
            last.hours, last.peak_mb
        ));
    }
    if linear > LINEAR_TARGET {
        missed.push(format!(
            "CPU time per fix at {} h is {linear:.2}× that at 0.5 h, target ≤ {LINEAR_TARGET}",
            last.hours
        ));
    }
    if missed.is_empty() {
        out!("\nall targets met (8 h < {TIME_TARGET_S} s and < {RSS_TARGET_MB} MB; time per fix ×{linear:.2} ≤ {LINEAR_TARGET})");
    } else {
        out!("\nMISSED:");
        for m in &missed {
            out!("  {m}");
        }
    }
    doc_section::write_section("gps", "cargo bench --no-default-features --bench gps");
    if !missed.is_empty() {
        std::process::exit(1);
    }
}
