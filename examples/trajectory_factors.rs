//! Coverage of the trajectory method's E_b and E_d intervals in the pipeline (issue 25
//! item 4): free drives as `simulate --free-drive --imu` writes them (an IMU, a controller
//! deadband, the pose reference on `/reference/pose` at 20 Hz, 0.5 mm / 0.05°), indoor or
//! outdoor (`--outdoor`: 0.45–1.5 m/s, turns ≤ 0.1 rad/s), E_b ∈ U(0.97, 1.03), E_d ∈
//! U(0.99, 1.01) drawn per seed, calibrated with the reference as the trajectory method's
//! (in memory as a recording's extraction gives it, or `--recording`: written as MCAP and
//! read back with `[reference] topic = "/reference/pose"`).
//!
//! ```sh
//! RAYON_NUM_THREADS=2 cargo run --release --no-default-features --example trajectory_factors -- \
//!     [SEEDS] [DURATION_S] [--outdoor] [--recording]
//! ```

use odocal::calibrate::config::Config;
use odocal::calibrate::pipeline::{calibrate, Calibration, Options, TrajectoryReference};
use odocal::calibrate::session;
use odocal::model::ErrorFactors;
use odocal::sim::free_drive::{simulate_free_drive, FreeDriveSpec};
use odocal::sim::spec::GyroSpec;
use rand::{Rng, SeedableRng};
use rayon::prelude::*;

fn spec(seed: u64, duration_s: f64, outdoor: bool) -> FreeDriveSpec {
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed ^ 0x7a5e_c0de);
    let mut s = FreeDriveSpec {
        factors: ErrorFactors {
            e_b: rng.random_range(0.97..1.03),
            e_d: rng.random_range(0.99..1.01),
        },
        duration_s,
        seed,
        gyro: Some(GyroSpec {
            rate_hz: 100.0,
            noise_density: 3e-4,
            bias_radps: 1e-4,
            scale_error: 0.0,
            time_offset_s: 0.0,
        }),
        deadband: true,
        ..FreeDriveSpec::default()
    };
    if outdoor {
        s = s.outdoor();
    }
    s
}

fn run(s: &FreeDriveSpec, recording: bool) -> Calibration {
    let d = simulate_free_drive(s);
    if !recording {
        let mut o = Options::new(s.geometry);
        o.trajectory = Some(TrajectoryReference::Reference(Default::default()));
        o.seed = s.seed;
        return calibrate(&d.signals(), &o);
    }
    let dir = tempfile::tempdir().expect("a temporary directory");
    let path = dir.path().join("free.mcap");
    d.write_mcap_file(&path, false)
        .expect("write the recording");
    let cfg = Config::parse("[reference]\ntopic = \"/reference/pose\"\n").expect("config");
    let l = session::load_one(&path, &cfg, true).expect("read the recording");
    session::run(&l, &cfg, s.seed)
}

struct Trial {
    truth: ErrorFactors,
    est: [f64; 2],
    ci: [[f64; 2]; 2],
    used: usize,
    rejected: usize,
    /// Condition number of the method's step-1 normal matrix.
    condition: f64,
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let nums: Vec<f64> = args.iter().filter_map(|a| a.parse().ok()).collect();
    let seeds = nums.first().copied().unwrap_or(20.0) as u64;
    let duration = nums.get(1).copied().unwrap_or(900.0);
    let outdoor = args.iter().any(|a| a == "--outdoor");
    let recording = args.iter().any(|a| a == "--recording");
    let t0 = std::time::Instant::now();
    let out: Vec<(u64, Result<Trial, String>)> = (1..=seeds)
        .into_par_iter()
        .map(|seed| {
            let s = spec(seed, duration, outdoor);
            let c = run(&s, recording);
            let r = match &c.trajectory {
                Some(t) => Ok(Trial {
                    truth: s.factors,
                    est: [t.e_b, t.e_d],
                    ci: [t.e_b_ci95, t.e_d_ci95],
                    used: t.intervals_used,
                    rejected: t.intervals_rejected,
                    condition: t.fit.condition,
                }),
                None => Err(c
                    .warnings
                    .iter()
                    .filter(|w| w.code.as_str().starts_with("trajectory"))
                    .map(|w| w.message.clone())
                    .collect::<Vec<_>>()
                    .join("; ")),
            };
            (seed, r)
        })
        .collect();
    for (seed, r) in &out {
        if let Err(e) = r {
            println!("seed {seed}: no trajectory estimate: {e}");
        }
    }
    let all: Vec<&Trial> = out.iter().filter_map(|(_, r)| r.as_ref().ok()).collect();
    let high: Vec<&Trial> = all.iter().copied().filter(|t| t.condition > 1e4).collect();
    summary("all estimates", &all);
    if !high.is_empty() {
        summary("step-1 condition number > 10⁴", &high);
    }
    let n = all.len();
    let used = all.iter().map(|t| t.used).sum::<usize>() as f64 / n as f64;
    let rej = all.iter().map(|t| t.rejected).sum::<usize>() as f64 / n as f64;
    println!(
        "{seeds} seeds × {duration} s ({}, {}): {n} estimates, mean intervals used {used:.0}, rejected {rej:.1}; {:.0} s",
        if outdoor { "outdoor" } else { "indoor" },
        if recording { "through the recording" } else { "in memory" },
        t0.elapsed().as_secs_f64()
    );
}

fn summary(label: &str, ok: &[&Trial]) {
    let n = ok.len();
    println!("{label}:");
    let z = 1.959_963_984_540_054;
    for (k, name) in ["E_b", "E_d"].iter().enumerate() {
        let t = |tr: &Trial| if k == 0 { tr.truth.e_b } else { tr.truth.e_d };
        let hits = ok
            .iter()
            .filter(|tr| tr.ci[k][0] <= t(tr) && t(tr) <= tr.ci[k][1])
            .count();
        let zs: Vec<f64> = ok
            .iter()
            .map(|tr| (tr.est[k] - t(tr)) * 2.0 * z / (tr.ci[k][1] - tr.ci[k][0]))
            .collect();
        let ms = zs.iter().map(|v| v * v).sum::<f64>() / n as f64;
        let mean = zs.iter().sum::<f64>() / n as f64;
        let cp = odocal::stats::clopper_pearson(hits, n, 0.95);
        let mut half: Vec<f64> = ok
            .iter()
            .map(|tr| 0.5 * (tr.ci[k][1] - tr.ci[k][0]))
            .collect();
        half.sort_by(f64::total_cmp);
        println!(
            "  {name}: covered {hits}/{n} = {:.3} CP [{:.3}, {:.3}]; width ratio {:.2}; mean z {mean:+.2}; median half-width {:.2e}",
            hits as f64 / n as f64,
            cp.0,
            cp.1,
            1.0 / ms.sqrt(),
            half[n / 2]
        );
    }
}
