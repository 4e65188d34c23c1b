//! Coverage study of the gyro method on simulated ordinary driving with wheels and an IMU
//! only (no runs, no ground truth).
//!
//! `cargo run --no-default-features --example gyro_coverage -- [SEEDS] [DURATIONS_S] [random|hands|carries|default|skid|outdoor]`
//!
//! DURATIONS_S is a comma list (default 600,1200,1800). `random` (default) draws the robot
//! and the gyro per seed from the range users meet (`tests/support/gyro_study.rs`);
//! `default` uses the simulator's default noise; `outdoor` drives outdoors (0.45-1.5 m/s,
//! turns <= 0.1 rad/s) with E_s drawn too, each session written as an MCAP file and
//! calibrated from it as a user's file is (E_b scored against E_b/E_s). Prints per duration the 95 % interval
//! coverage of E_b and E_d with the two-sided 99 % binomial acceptance range, the median and
//! largest |error|, the median interval width over 2·1.96·rms error (≈ 1 when honest), and
//! how many sessions got a slip report (`multiplier-absorbs-slip`: false alarms here, since
//! these robots do not slip; `skid` mode drives a skid-steer robot instead), and "handled":
//! the handled stretches the gyro method left out over the hand moves and carries simulated
//! (`random` draws 0-6 hand moves and 0-2 carries per drive; a hand move that barely turned
//! the robot is not seen, and need not be); `hands` and `carries` are the `random` drives with
//! only their hand moves or only their carries.

#[path = "../tests/support/gyro_study.rs"]
mod gyro_study;
use gyro_study::{default_spec, outdoor_spec, random_spec, run, run_recording, Trial};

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
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let seeds: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(40);
    let durations: Vec<f64> = args
        .get(2)
        .map(|s| s.split(',').filter_map(|x| x.parse().ok()).collect())
        .unwrap_or_else(|| vec![600.0, 1200.0, 1800.0]);
    let mode = args.get(3).map(String::as_str).unwrap_or("random");
    println!("gyro method, {mode} robots and gyros, {seeds} seeds per duration");
    println!(
        "{:>7} {:>4} {:>5} {:>9} {:>9} {:>9} {:>10} {:>10} {:>10} {:>8} {:>8} {:>5} {:>11}",
        "min",
        "n",
        "none",
        "cov E_b",
        "cov E_d",
        "accept",
        "med|dE_b|",
        "med|dE_d|",
        "max|dE_d|",
        "w/rms b",
        "w/rms d",
        "slip",
        "handled"
    );
    for &dur in &durations {
        let mut trials: Vec<Trial> = Vec::new();
        let mut none = 0;
        let dir = std::env::temp_dir();
        for seed in 1..=seeds {
            let spec = match mode {
                "default" => default_spec(seed, dur),
                "skid" => gyro_study::skid_spec(seed, dur),
                "outdoor" => outdoor_spec(seed, dur),
                // The random drives with only their hand moves, or only their carries.
                "hands" => odocal::sim::free_drive::FreeDriveSpec {
                    carries: 0,
                    ..random_spec(seed, dur)
                },
                "carries" => odocal::sim::free_drive::FreeDriveSpec {
                    hand_moves: 0,
                    ..random_spec(seed, dur)
                },
                _ => random_spec(seed, dur),
            };
            let trial = if mode == "outdoor" {
                run_recording(&spec, &dir).0
            } else {
                run(&spec).1
            };
            match trial {
                Some(t) => trials.push(t),
                None => none += 1,
            }
        }
        let n = trials.len() as u64;
        let cb = trials.iter().filter(|t| t.covers_e_b()).count();
        let cd = trials.iter().filter(|t| t.covers_e_d()).count();
        let (lo, hi) = binomial_range(n.max(1), 0.95, 0.01);
        let db: Vec<f64> = trials.iter().map(|t| t.e_b - t.truth.e_b).collect();
        let dd: Vec<f64> = trials.iter().map(|t| t.e_d - t.truth.e_d).collect();
        let ratio = |d: &[f64], w: Vec<f64>| {
            let rms = (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt();
            median(w) / (2.0 * 1.96 * rms)
        };
        let wb: Vec<f64> = trials
            .iter()
            .map(|t| t.e_b_ci95[1] - t.e_b_ci95[0])
            .collect();
        let wd: Vec<f64> = trials
            .iter()
            .map(|t| t.e_d_ci95[1] - t.e_d_ci95[0])
            .collect();
        let sim: usize = trials.iter().map(|t| t.handled_simulated).sum();
        let left_out: usize = trials.iter().map(|t| t.handling_excluded).sum();
        println!(
            "{:>7.0} {:>4} {:>5} {:>9} {:>9} {:>9} {:>10.1e} {:>10.1e} {:>10.1e} {:>8.2} {:>8.2} {:>5} {:>11}",
            dur / 60.0,
            n,
            none,
            format!("{cb}/{n}"),
            format!("{cd}/{n}"),
            format!("{lo}..{hi}"),
            median(db.iter().map(|x| x.abs()).collect()),
            median(dd.iter().map(|x| x.abs()).collect()),
            dd.iter().fold(0.0f64, |m, x| m.max(x.abs())),
            ratio(&db, wb),
            ratio(&dd, wd),
            trials.iter().filter(|t| t.slip).count(),
            format!("{left_out}/{sim}"),
        );
    }
}
