//! Coverage study of the trajectory method on simulated free driving (docs/trajectory.md).
//!
//! `cargo run --release --no-default-features --example trajectory_coverage -- [SEEDS] [DURATION_S]`
//!
//! Per seed: a random sensor mounting (|x|, |y| ≤ 0.3 m, |θ| ≤ 30°), a free-driving session at
//! the default noise, intervals built as from a recording, the full method. Prints per
//! parameter the 95 % interval coverage, the mean interval half-width, and the largest
//! relative error of r_L, r_R, b.

use odocal::estimate::trajectory::{calibrate, Options, PARAM_NAMES};
use odocal::model::Pose2;
use odocal::signals::intervals::IntervalOptions;
use odocal::sim::free_drive::{simulate_free_drive, FreeDriveSpec};
use rand::{Rng, SeedableRng};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let seeds: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(200);
    let duration: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(900.0);
    let base = FreeDriveSpec::default();
    let pos_sd: f64 = args
        .get(3)
        .and_then(|s| s.parse().ok())
        .unwrap_or(base.sensor_pos_sd_m);
    let head_sd: f64 = args
        .get(4)
        .and_then(|s| s.parse::<f64>().ok())
        .map(f64::to_radians)
        .unwrap_or(base.sensor_heading_sd_rad);
    let opts = Options {
        robust_covariance: args.get(6).map(|s| s != "fisher").unwrap_or(true),
        ..Options::default()
    };
    let io = IntervalOptions {
        length_s: args.get(5).and_then(|s| s.parse().ok()).unwrap_or(0.5),
        ..IntervalOptions::default()
    };
    let mut cover = [0usize; 6];
    let mut half = [0.0f64; 6];
    let mut worst = [0.0f64; 3];
    let mut z2 = [0.0f64; 6];
    let mut zsum = [0.0f64; 6];
    let mut n = 0usize;
    let (mut used, mut rej) = (0usize, 0usize);
    for seed in 1..=seeds {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed * 7919);
        let spec = FreeDriveSpec {
            sensor: Pose2::new(
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.3..0.3),
                rng.random_range(-30f64..30.0).to_radians(),
            ),
            duration_s: duration,
            sensor_pos_sd_m: pos_sd,
            sensor_heading_sd_rad: head_sd,
            seed,
            ..FreeDriveSpec::default()
        };
        let d = simulate_free_drive(&spec);
        let set = d.intervals(&io);
        let fit = match calibrate(&set.intervals, &opts) {
            Ok(f) => f,
            Err(e) => {
                println!("seed {seed}: {e}");
                continue;
            }
        };
        n += 1;
        used += fit.intervals_used;
        rej += fit.intervals_rejected;
        let t = spec.truth().to_array();
        let e = fit.params.to_array();
        let sd = fit.sd();
        for k in 0..6 {
            if fit.ci[k][0] <= t[k] && t[k] <= fit.ci[k][1] {
                cover[k] += 1;
            }
            half[k] += 0.5 * (fit.ci[k][1] - fit.ci[k][0]);
            z2[k] += ((e[k] - t[k]) / sd[k]).powi(2);
            zsum[k] += (e[k] - t[k]) / sd[k];
        }
        for k in 0..3 {
            worst[k] = worst[k].max(((e[k] - t[k]) / t[k]).abs());
        }
    }
    println!(
        "{n} seeds, {duration} s each, sensor sd {pos_sd} m / {head_sd} rad, intervals {} s; mean intervals used {:.0}, rejected {:.1}",
        io.length_s,
        used as f64 / n as f64,
        rej as f64 / n as f64
    );
    println!("| parameter | coverage | mean half-width | mean z² | mean z |");
    println!("|---|---|---|---|---|");
    for k in 0..6 {
        println!(
            "| {} | {}/{} = {:.3} | {:.3e} | {:.2} | {:+.2} |",
            PARAM_NAMES[k],
            cover[k],
            n,
            cover[k] as f64 / n as f64,
            half[k] / n as f64,
            z2[k] / n as f64,
            zsum[k] / n as f64
        );
    }
    println!(
        "largest relative error: r_left {:.4} %, r_right {:.4} %, wheelbase {:.4} %",
        100.0 * worst[0],
        100.0 * worst[1],
        100.0 * worst[2]
    );
}
