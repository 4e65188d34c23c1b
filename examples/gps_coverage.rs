//! Coverage study of E_s from GPS on simulated outdoor driving (wheels, IMU, GPS; no ground
//! truth): the matrix of docs/gps.md.
//!
//! `cargo run --release --no-default-features --example gps_coverage -- [SEEDS] [DURATION_S] [CELLS] [recording]`
//!
//! `recording`: every session goes through the recording as a user's file does (written as
//! MCAP, read back, the antenna's lever arm in the config's `[gps]`), not in memory.
//! CELLS: `matrix` (default: each factor varied around the acceptance case), `accept` (the
//! acceptance case only), `one:WHITE,MARKOV,TAU,RATE,E_S,ANTENNA`, or `sweep`: SEEDS sessions
//! on two threads, each with every factor drawn over the grid (white 0.3–2 m, Gauss–Markov
//! 0–1.2 m, τ 20–120 s, 1, 2.5, 5 or 10 Hz, E_s 0.98–1.02, antenna 0–0.3 m forward, dropouts
//! 0–10 %, DURATION_S × 0.5–1.5), one pooled coverage count at the power rule's n
//! (`GPS_SWEEP_SEEDS=3,17` runs only those seeds); or `receiver`: the acceptance cell with
//! receivers that filter and delay their fixes (latency 0–1.5 s, a fading-memory filter of
//! 0–3 s), the same seeds per receiver, E_s's coverage and its shift from the unfiltered
//! receiver's. Prints per cell the
//! 95 % interval coverage of E_s with the two-sided 99 % binomial acceptance range, the
//! median and largest |E_s error|, the median interval width over 2·1.96·rms error (≈ 1 when
//! honest), sessions without a GPS E_s, and the median time per session.

#[path = "../tests/support/gps_study.rs"]
mod gps_study;
#[path = "../tests/support/gyro_study.rs"]
mod gyro_study;
use gps_study::{outdoor_spec, run, run_recorded, run_with_receiver, Cell, Trial};
use odocal::sim::gps_receiver::ReceiverFilter;
use statrs::distribution::{Binomial, DiscreteCDF};

fn binomial_range(n: u64, p: f64, alpha: f64) -> (u64, u64) {
    let b = Binomial::new(p, n).expect("binomial");
    let lo = (0..=n)
        .take_while(|&k| k == 0 || b.cdf(k - 1) <= alpha / 2.0)
        .last()
        .unwrap_or(0);
    let hi = (0..=n)
        .find(|&k| 1.0 - b.cdf(k) <= alpha / 2.0)
        .unwrap_or(n);
    (lo, hi)
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn cells(which: &str) -> Vec<Cell> {
    let base = Cell::default();
    if which == "accept" {
        return vec![base];
    }
    if let Some(list) = which.strip_prefix("one:") {
        let v: Vec<f64> = list.split(',').filter_map(|x| x.parse().ok()).collect();
        assert_eq!(v.len(), 6, "one:WHITE,MARKOV,TAU,RATE,E_S,ANTENNA");
        return vec![Cell {
            white_sd_m: v[0],
            markov_sd_m: v[1],
            markov_tau_s: v[2],
            rate_hz: v[3],
            e_s: v[4],
            antenna_x_m: v[5],
            ..base
        }];
    }
    let mut out = vec![base];
    for w in [0.5, 1.0, 2.0] {
        out.push(Cell {
            white_sd_m: w,
            ..base
        });
    }
    out.push(Cell {
        markov_sd_m: 0.0,
        ..base
    });
    for r in [1.0, 10.0] {
        out.push(Cell { rate_hz: r, ..base });
    }
    for e in [0.98, 1.02] {
        out.push(Cell { e_s: e, ..base });
    }
    out.push(Cell {
        antenna_x_m: 0.3,
        ..base
    });
    out.push(Cell {
        white_sd_m: 2.0,
        rate_hz: 1.0,
        e_s: 0.98,
        antenna_x_m: 0.3,
        ..base
    });
    out
}

/// One session of the sweep: its cell and duration drawn from the seed.
fn drawn(seed: u64, duration: f64) -> (Cell, f64) {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed ^ 0x6a5_5eed);
    let cell = Cell {
        white_sd_m: rng.random_range(0.3..2.0),
        markov_sd_m: rng.random_range(0.0..1.2),
        markov_tau_s: rng.random_range(20.0..120.0),
        rate_hz: [1.0, 2.5, 5.0, 10.0][rng.random_range(0..4)],
        e_s: rng.random_range(0.98..1.02),
        antenna_x_m: rng.random_range(0.0..0.3),
        dropout_prob: rng.random_range(0.0..0.1),
    };
    (cell, duration * rng.random_range(0.5..1.5))
}

/// The pooled sweep (`sweep`): coverage over SEEDS sessions with every factor drawn.
fn sweep(seeds: u64, duration: f64, recorded: bool) {
    use rayon::prelude::*;
    let t0 = std::time::Instant::now();
    let only: Vec<u64> = std::env::var("GPS_SWEEP_SEEDS")
        .map(|v| v.split(',').filter_map(|x| x.parse().ok()).collect())
        .unwrap_or_default();
    let list: Vec<u64> = if only.is_empty() {
        (1..=seeds).collect()
    } else {
        only
    };
    let out: Vec<(Cell, f64, Option<Trial>)> = list
        .into_par_iter()
        .map(|seed| {
            let (cell, d) = drawn(seed, duration);
            let spec = outdoor_spec(seed, d, &cell);
            let (c, t) = if recorded {
                run_recorded(&spec)
            } else {
                run(&spec)
            };
            if t.is_none() {
                let why: Vec<String> = c
                    .warnings
                    .iter()
                    .filter(|w| w.code.as_str().starts_with("gps"))
                    .map(|w| format!("{}: {}", w.code.as_str(), w.message))
                    .collect();
                println!("seed {seed}: no GPS E_s: {}", why.join("; "));
            }
            (cell, d, t)
        })
        .collect();
    let trials: Vec<&(Cell, f64, Option<Trial>)> = out.iter().filter(|o| o.2.is_some()).collect();
    let n = trials.len() as u64;
    let (lo, hi) = binomial_range(n, 0.95, 0.01);
    let row = |label: &str, v: &[&(Cell, f64, Option<Trial>)]| {
        let t: Vec<Trial> = v.iter().filter_map(|o| o.2).collect();
        let hits = t.iter().filter(|t| t.covers()).count();
        let z = 1.959_963_984_540_054;
        let ms = t
            .iter()
            .map(|t| (t.error() * 2.0 * z / (t.ci95[1] - t.ci95[0])).powi(2))
            .sum::<f64>()
            / t.len().max(1) as f64;
        let errs: Vec<f64> = t.iter().map(|t| t.error().abs()).collect();
        println!(
            "| {label} | {} | {hits}/{} | {:.2} | {:.1e} | {:.1e} |",
            t.len(),
            t.len(),
            1.0 / ms.sqrt(),
            median(errs.clone()),
            errs.iter().copied().fold(0.0, f64::max)
        );
    };
    println!("| sessions | n | covered | width ratio | median \\|ΔE_s\\| | max \\|ΔE_s\\| |");
    println!("|---|---:|---:|---:|---:|---:|");
    row("all", &trials);
    let part = |f: &dyn Fn(&Cell, f64) -> bool| -> Vec<&(Cell, f64, Option<Trial>)> {
        trials.iter().copied().filter(|o| f(&o.0, o.1)).collect()
    };
    for r in [1.0, 2.5, 5.0, 10.0] {
        row(&format!("{r} Hz"), &part(&|c, _| c.rate_hz == r));
    }
    row("Gauss–Markov < 0.4 m", &part(&|c, _| c.markov_sd_m < 0.4));
    row("Gauss–Markov ≥ 0.4 m", &part(&|c, _| c.markov_sd_m >= 0.4));
    row("τ < 60 s", &part(&|c, _| c.markov_tau_s < 60.0));
    row("τ ≥ 60 s", &part(&|c, _| c.markov_tau_s >= 60.0));
    row("shorter than DURATION", &part(&|_, d| d < duration));
    row("longer than DURATION", &part(&|_, d| d >= duration));
    println!(
        "\n{n} of {seeds} sessions gave a GPS E_s; accepted {lo}..{hi} (99 %) for 95 %; {:.0} s on {} threads{}",
        t0.elapsed().as_secs_f64(),
        rayon::current_num_threads(),
        if recorded { ", through the recording" } else { "" }
    );
    for (c, d, t) in &out {
        if t.is_none() {
            println!("no GPS E_s: {c:?}, {d:.0} s");
        }
    }
}

/// The `receiver` study: E_s against receivers that filter and delay their fixes.
fn receivers(seeds: u64, duration: f64) {
    use rayon::prelude::*;
    let settings = [
        (0.0, 0.0),
        (0.5, 0.0),
        (1.0, 0.0),
        (1.5, 0.0),
        (0.0, 0.5),
        (0.0, 1.0),
        (0.0, 2.0),
        (0.0, 3.0),
        (0.5, 1.0),
        (1.0, 2.0),
    ];
    let cell = Cell::default();
    let rows: Vec<Vec<Option<Trial>>> = settings
        .iter()
        .map(|&(latency_s, smoothing_s)| {
            let f = ReceiverFilter {
                latency_s,
                smoothing_s,
            };
            (1..=seeds)
                .into_par_iter()
                .map(|seed| run_with_receiver(&outdoor_spec(seed, duration, &cell), &f).1)
                .collect()
        })
        .collect();
    println!("| latency s | filter τ s | n | covered | mean ΔE_s | mean shift from unfiltered | rms shift | width ratio |");
    println!("|---:|---:|---:|---:|---:|---:|---:|---:|");
    let z = 1.959_963_984_540_054;
    for (&(lat, tau), row) in settings.iter().zip(&rows) {
        let t: Vec<Trial> = row.iter().flatten().copied().collect();
        let hits = t.iter().filter(|t| t.covers()).count();
        let mean = t.iter().map(|t| t.error()).sum::<f64>() / t.len().max(1) as f64;
        let shifts: Vec<f64> = row
            .iter()
            .zip(&rows[0])
            .filter_map(|(a, b)| Some(a.as_ref()?.e_s - b.as_ref()?.e_s))
            .collect();
        let ms = shifts.iter().sum::<f64>() / shifts.len().max(1) as f64;
        let rms = (shifts.iter().map(|s| s * s).sum::<f64>() / shifts.len().max(1) as f64).sqrt();
        let wr = t
            .iter()
            .map(|t| (t.error() * 2.0 * z / (t.ci95[1] - t.ci95[0])).powi(2))
            .sum::<f64>()
            / t.len().max(1) as f64;
        println!(
            "| {lat} | {tau} | {} | {hits}/{} | {mean:+.1e} | {ms:+.1e} | {rms:.1e} | {:.2} |",
            t.len(),
            t.len(),
            1.0 / wr.sqrt()
        );
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let seeds: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(20);
    let duration: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1500.0);
    let which = args.get(3).map(String::as_str).unwrap_or("matrix");
    let recorded = args.get(4).is_some_and(|a| a == "recording");
    if which == "receiver" {
        receivers(seeds, duration);
        return;
    }
    if which == "sweep" {
        sweep(seeds, duration, recorded);
        return;
    }
    println!(
        "E_s from GPS, outdoor driving {:.0} min, {seeds} seeds per cell{}",
        duration / 60.0,
        if recorded {
            ", through the recording"
        } else {
            ""
        }
    );
    println!("| white m | GM m | τ s | Hz | E_s | antenna m | n | none | cov | accepted (99 %) | median \\|ΔE_s\\| | max \\|ΔE_s\\| | w/rms | s/session |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for cell in cells(which) {
        let mut trials: Vec<Trial> = Vec::new();
        let mut none = 0;
        let mut times = Vec::new();
        for seed in 1..=seeds {
            let spec = outdoor_spec(seed, duration, &cell);
            let t = std::time::Instant::now();
            let (c, trial) = if recorded {
                run_recorded(&spec)
            } else {
                run(&spec)
            };
            times.push(t.elapsed().as_secs_f64());
            match trial {
                Some(t) => trials.push(t),
                None => {
                    none += 1;
                    let codes: Vec<&str> = c.warnings.iter().map(|w| w.code.as_str()).collect();
                    eprintln!("seed {seed}: no GPS E_s ({codes:?})");
                }
            }
        }
        let n = trials.len() as u64;
        let hits = trials.iter().filter(|t| t.covers()).count();
        let (lo, hi) = if n > 0 {
            binomial_range(n, 0.95, 0.01)
        } else {
            (0, 0)
        };
        let errs: Vec<f64> = trials.iter().map(|t| t.error().abs()).collect();
        let rms = (trials.iter().map(|t| t.error().powi(2)).sum::<f64>() / n.max(1) as f64).sqrt();
        let width = median(trials.iter().map(|t| t.ci95[1] - t.ci95[0]).collect());
        println!(
            "| {} | {} | {} | {} | {} | {} | {n} | {none} | {hits}/{n} | {lo}..{hi} | {:.1e} | {:.1e} | {:.2} | {:.1} |",
            cell.white_sd_m,
            cell.markov_sd_m,
            cell.markov_tau_s,
            cell.rate_hz,
            cell.e_s,
            cell.antenna_x_m,
            median(errs.clone()),
            errs.iter().copied().fold(0.0, f64::max),
            width / (2.0 * 1.96 * rms),
            median(times)
        );
    }
}
