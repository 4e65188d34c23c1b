//! Acceptance matrices of the sensor frames (issue 17 items 1, 2, 7): simulated sessions
//! written to MCAP and calibrated from the file, as a user's recording would be.
//!
//! - **IMU**: six mountings (z up, z down, y up, x up, yawed 90°, tilted 5°) and one between
//!   two axes (45°), each declared in `/tf_static` or not: the axis and sign found, where
//!   from, and the heading method's E_b, E_d against the same seed's z-up IMU and against
//!   the truth (coverage).
//! - **Lever arm**: ground-truth sensors up to 0.3 m off the axle midpoint, declared or not,
//!   on three protocols: coverage and bias of E_s, k_r, k_l, the heading method and UMBmark
//!   (UMBmark's intervals are APPROXIMATE by design, docs/coverage.md: its rows are compared
//!   with the same seed's sensor at the axle midpoint instead), and the estimated lever arm.
//! - **Accuracy**: the lever arm estimated at 1 cm ground-truth noise.
//!
//! ```sh
//! RAYON_NUM_THREADS=2 cargo run --release --no-default-features --example frames -- [SEEDS] [imu|lever|accuracy]
//! ```
//!
//! Default 20 seeds per cell. The truth is drawn per seed as in `examples/coverage.rs`
//! (E_b ∈ U(0.97, 1.03), E_d ∈ U(0.99, 1.01), E_s ∈ U(0.99, 1.01), k_r, k_l log-uniform in
//! [0.5, 4]·10⁻⁶ m); the same seed drives the same motion and noise in every cell, so cells
//! differ only by the mounting. Coverage is judged with the two-sided binomial acceptance
//! range at α = 0.01 (as the tests do).

use odocal::calibrate::config::Config;
use odocal::calibrate::frames::{FrameSource, Frames};
use odocal::calibrate::pipeline::Calibration;
use odocal::calibrate::session;
use odocal::diagnosis::{Code, Diagnoses, Diagnosis};
use odocal::model::{ErrorFactors, Protocol};
use odocal::sim::mcap_out::write_mcap_file;
use odocal::sim::{simulate, MountingSpec, SessionSpec};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;

struct Design {
    name: &'static str,
    apply: fn(&mut SessionSpec),
}

const PAPER: Design = Design {
    name: "paper: 5+5 squares, 30 turn-around",
    apply: |_| {},
};
const TURN_AROUND: Design = Design {
    name: "2+2 squares, 3 turn-around",
    apply: |s| {
        s.protocols.back_and_forth = 3;
        s.protocols.line_m = 5.0;
        s.protocols.squares = 2;
    },
};
const REVERSE: Design = Design {
    name: "3+3 squares, 10 reverse",
    apply: |s| {
        s.protocols.back_and_forth = 10;
        s.protocols.protocol = Protocol::Reverse;
        s.protocols.squares = 3;
    },
};

fn spec(design: &Design, seed: u64) -> SessionSpec {
    let mut s = SessionSpec::paper();
    s.seed = seed;
    s.encoder.rate_hz = 25.0;
    s.gyro.rate_hz = 50.0;
    s.ground_truth.rate_hz = 10.0;
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed ^ 0x5eed_c0de);
    s.factors = ErrorFactors {
        e_b: rng.random_range(0.97..1.03),
        e_d: rng.random_range(0.99..1.01),
    };
    s.e_s = rng.random_range(0.99..1.01);
    let mut k = || (rng.random_range(0.5e-6f64.ln()..4e-6f64.ln())).exp();
    s.noise.k_r = k();
    s.noise.k_l = k();
    (design.apply)(&mut s);
    s
}

/// Simulates, writes the MCAP, loads it back and calibrates.
fn run(s: &SessionSpec, cfg: &Config) -> (Frames, Calibration, Vec<Diagnosis>) {
    let sess = simulate(s);
    let dir = tempfile::tempdir().expect("temporary directory");
    let path = dir.path().join("s.mcap");
    write_mcap_file(&sess, &path, false).expect("writing the session");
    let l = session::load_one(&path, cfg, true).expect("loading the session");
    let c = session::run(&l, cfg, s.seed);
    let diags = l.warnings.iter().chain(&c.warnings).cloned().collect();
    let frames = l.frames.first().map(|f| f.1.clone()).unwrap_or_default();
    (frames, c, diags)
}

/// Two-sided binomial acceptance range at α for n trials of probability p.
fn binomial_range(n: u64, p: f64, alpha: f64) -> (u64, u64) {
    use statrs::distribution::{Binomial, DiscreteCDF};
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

fn coverage(hits: u64, n: u64) -> String {
    if n == 0 {
        return "–".into();
    }
    let (lo, hi) = binomial_range(n, 0.95, 0.01);
    let ok = if (lo..=hi).contains(&hits) {
        ""
    } else {
        " **NO**"
    };
    format!("{hits}/{n}{ok}")
}

fn inside(ci: [f64; 2], v: f64) -> u64 {
    (ci[0] <= v && v <= ci[1]) as u64
}

fn imu_matrix(seeds: u64) {
    let mounts: [(&str, [f64; 3], Option<&str>); 7] = [
        ("z up", [0.0, 0.0, 0.0], Some("+z")),
        ("z down", [180.0, 0.0, 0.0], Some("-z")),
        ("y up", [90.0, 0.0, 0.0], Some("+y")),
        ("x up", [0.0, -90.0, 0.0], Some("+x")),
        ("yawed 90°", [0.0, 0.0, 90.0], Some("+z")),
        ("tilted 5°", [5.0, 0.0, 0.0], Some("+z")),
        ("between y and z (45°)", [45.0, 0.0, 0.0], None),
    ];
    let jobs: Vec<(usize, bool, u64)> = (0..mounts.len())
        .flat_map(|m| {
            [true, false]
                .into_iter()
                .flat_map(move |d| (0..seeds).map(move |i| (m, d, 5000 + i)))
        })
        .collect();
    let cfg = Config::default();
    // The reference: the same seeds with a declared z-up IMU.
    let reference: Vec<Calibration> = (0..seeds)
        .into_par_iter()
        .map(|i| {
            let mut s = spec(&PAPER, 5000 + i);
            s.mounting = MountingSpec {
                imu_rpy_deg: Some([0.0; 3]),
                declare_imu: true,
                ..Default::default()
            };
            run(&s, &cfg).1
        })
        .collect();
    let results: Vec<_> = jobs
        .par_iter()
        .map(|&(m, declared, seed)| {
            let mut s = spec(&PAPER, seed);
            s.mounting = MountingSpec {
                imu_rpy_deg: Some(mounts[m].1),
                declare_imu: declared,
                ..Default::default()
            };
            let (f, c, d) = run(&s, &cfg);
            (m, declared, seed, s, f, c, d)
        })
        .collect();
    println!(
        "\n### IMU mountings ({}; {seeds} seeds per cell)\n",
        PAPER.name
    );
    println!("| mounting | /tf_static | axis right | source | diagnoses | max \\|ΔE_b\\| / half-width | max \\|ΔE_d\\| / half-width | E_b coverage | E_d coverage |");
    println!("|---|---|---:|---|---|---:|---:|---:|---:|");
    for (m, (name, _, want)) in mounts.iter().enumerate() {
        for declared in [true, false] {
            let cell: Vec<_> = results
                .iter()
                .filter(|r| r.0 == m && r.1 == declared)
                .collect();
            let n = cell.len() as u64;
            let right = cell
                .iter()
                .filter(|r| r.4.gyro.as_ref().and_then(|g| g.axis.as_deref()) == *want)
                .count();
            let mut sources: Vec<String> = cell
                .iter()
                .map(|r| {
                    r.4.gyro
                        .as_ref()
                        .map_or("none".to_string(), |g| format!("{:?}", g.source))
                })
                .collect();
            sources.sort();
            sources.dedup();
            let mut codes: Vec<&str> = cell
                .iter()
                .flat_map(|r| {
                    r.6.iter()
                        .filter(|d| {
                            matches!(
                                d.code,
                                Code::GyroAxisDetected
                                    | Code::GyroAxisUnclear
                                    | Code::GyroFrameMismatch
                                    | Code::GyroScaleCorrected
                                    | Code::WheelsSwapped
                            )
                        })
                        .map(|d| d.code.as_str())
                })
                .collect();
            codes.sort();
            codes.dedup();
            let (mut db, mut dd, mut cb, mut cd, mut nh) = (0.0f64, 0.0f64, 0, 0, 0);
            for r in &cell {
                let (Some(h), Some(z)) = (&r.5.heading, &reference[(r.2 - 5000) as usize].heading)
                else {
                    continue;
                };
                if r.6.has(Code::GyroAxisUnclear) {
                    continue;
                }
                nh += 1;
                db = db.max((h.e_b - z.e_b).abs() / (0.5 * (z.e_b_ci95[1] - z.e_b_ci95[0])));
                dd = dd.max((h.e_d - z.e_d).abs() / (0.5 * (z.e_d_ci95[1] - z.e_d_ci95[0])));
                let rel = r.3.truth().factors_relative_to(&r.3.belief);
                cb += inside(h.e_b_ci95, rel.e_b);
                cd += inside(h.e_d_ci95, rel.e_d);
            }
            let want_text = want.map_or("refused".to_string(), str::to_string);
            let right_text = if want.is_some() {
                format!("{right}/{n} ({want_text})")
            } else if declared {
                let used = cell
                    .iter()
                    .filter(|r| r.4.gyro.as_ref().is_some_and(|g| g.used))
                    .count();
                format!("{used}/{n} used as declared")
            } else {
                let refused = cell
                    .iter()
                    .filter(|r| r.6.has(Code::GyroAxisUnclear))
                    .count();
                format!("{refused}/{n} refused")
            };
            let (dbt, ddt) = if nh > 0 {
                (format!("{db:.1e}"), format!("{dd:.1e}"))
            } else {
                ("–".into(), "–".into())
            };
            println!(
                "| {name} | {} | {right_text} | {} | {} | {dbt} | {ddt} | {} | {} |",
                if declared { "yes" } else { "no" },
                sources.join(", "),
                if codes.is_empty() {
                    "–".to_string()
                } else {
                    codes.join(", ")
                },
                coverage(cb, nh),
                coverage(cd, nh),
            );
        }
    }
}

/// One cell of the lever-arm matrix. Quantities: 0 E_s, 1 k_r, 2 k_l, 3 k_r + k_l,
/// 4 heading E_b, 5 heading E_d.
#[derive(Default)]
struct Cell {
    n: u64,
    covered: [u64; 6],
    counted: [u64; 6],
    err: [Vec<f64>; 6],
    /// Against the same seed's sensor at the axle midpoint: UMBmark E_b, E_d.
    paired: [Vec<f64>; 2],
    lever_err: Vec<f64>,
    sources: Vec<String>,
}

fn lever_matrix(seeds: u64) {
    let levers: [[f64; 2]; 5] = [
        [0.0, 0.0],
        [0.15, 0.0],
        [0.0, 0.15],
        [0.3, 0.0],
        [-0.2, 0.2],
    ];
    let designs = [&PAPER, &TURN_AROUND, &REVERSE];
    let cfg = Config::default();
    let jobs: Vec<(usize, usize, bool, u64)> = (0..designs.len())
        .flat_map(|d| {
            (0..levers.len()).flat_map(move |l| {
                [true, false].into_iter().flat_map(move |decl| {
                    (0..seeds).map(move |i| (d, l, decl, 7000 + 100 * d as u64 + i))
                })
            })
        })
        .collect();
    let mk = |d: usize, l: [f64; 2], decl: bool, seed: u64| {
        let mut s = spec(designs[d], seed);
        s.mounting = MountingSpec {
            gt_lever_arm_m: Some(l),
            declare_ground_truth: decl,
            ..Default::default()
        };
        s
    };
    // The same seeds with the sensor at the axle midpoint, no declaration (the old case).
    let reference: Vec<(usize, u64, Calibration)> = (0..designs.len())
        .flat_map(|d| (0..seeds).map(move |i| (d, 7000 + 100 * d as u64 + i)))
        .collect::<Vec<_>>()
        .into_par_iter()
        .map(|(d, seed)| {
            let mut s = spec(designs[d], seed);
            s.mounting = MountingSpec::default();
            (d, seed, run(&s, &cfg).1)
        })
        .collect();
    let results: Vec<_> = jobs
        .par_iter()
        .map(|&(d, l, decl, seed)| {
            let s = mk(d, levers[l], decl, seed);
            let (f, c, _) = run(&s, &cfg);
            (d, l, decl, seed, s, f, c)
        })
        .collect();
    println!("\n### Ground-truth lever arm ({seeds} seeds per cell)\n");
    println!("Coverage of the 95 % intervals (two-sided binomial range at α = 0.01; **NO** outside it) and bias (mean of estimate − truth; k relative). UMBmark: the mean and max |difference| from the same seed with the sensor at the axle midpoint.\n");
    println!("| protocol | lever arm m | /tf_static | source | E_s | bias | k_r | k_l | k_r+k_l bias | heading E_b | bias | heading E_d | bias | UMBmark ΔE_b mean / max | lever arm max \\|error\\| mm |");
    println!("|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for (d, design) in designs.iter().enumerate() {
        for (li, l) in levers.iter().enumerate() {
            for decl in [true, false] {
                let mut cell = Cell::default();
                for r in results
                    .iter()
                    .filter(|r| r.0 == d && r.1 == li && r.2 == decl)
                {
                    let (s, f, c) = (&r.4, &r.5, &r.6);
                    cell.n += 1;
                    let truth = s.truth();
                    let rel = truth.factors_relative_to(&s.belief);
                    let scale = truth.mean_radius() / s.belief.mean_radius();
                    let mut add = |q: usize, ci: [f64; 2], est: f64, t: f64, relative: bool| {
                        let k = if relative { t } else { 1.0 };
                        cell.counted[q] += 1;
                        cell.covered[q] += inside(ci, t);
                        cell.err[q].push((est - t) / k);
                    };
                    if let Some(e) = &c.scale {
                        add(0, e.e_s_ci95, e.e_s, scale, false);
                    }
                    if let Some(n) = &c.nonsystematic {
                        add(1, n.k_r_ci95, n.k_r, s.noise.k_r, true);
                        add(2, n.k_l_ci95, n.k_l, s.noise.k_l, true);
                        // The sum has no interval of its own: its bias only.
                        let sum = s.noise.k_r + s.noise.k_l;
                        add(
                            3,
                            [f64::NEG_INFINITY, f64::INFINITY],
                            n.k_r + n.k_l,
                            sum,
                            true,
                        );
                    }
                    if let Some(h) = &c.heading {
                        add(4, h.e_b_ci95, h.e_b, rel.e_b, false);
                        add(5, h.e_d_ci95, h.e_d, rel.e_d, false);
                    }
                    let base = reference
                        .iter()
                        .find(|x| x.0 == d && x.1 == r.3)
                        .map(|x| &x.2);
                    if let (Some(u), Some(b)) = (&c.umbmark, base.and_then(|b| b.umbmark.as_ref()))
                    {
                        cell.paired[0].push(u.e_b - b.e_b);
                        cell.paired[1].push(u.e_d - b.e_d);
                    }
                    if let Some(g) = &f.ground_truth {
                        cell.sources.push(format!("{:?}", g.source));
                        if g.source == FrameSource::Estimated || g.source == FrameSource::None {
                            let e = g.lever_arm_m;
                            cell.lever_err.push((e[0] - l[0]).hypot(e[1] - l[1]));
                        }
                    }
                }
                let mean = |v: &[f64]| {
                    if v.is_empty() {
                        f64::NAN
                    } else {
                        v.iter().sum::<f64>() / v.len() as f64
                    }
                };
                let maxabs = |v: &[f64]| v.iter().fold(0.0f64, |a, b| a.max(b.abs()));
                cell.sources.sort();
                cell.sources.dedup();
                println!(
                    "| {} | [{:.2}, {:.2}] | {} | {} | {} | {:+.1e} | {} | {} | {:+.1e} | {} | {:+.1e} | {} | {:+.1e} | {:+.1e} / {:.1e} | {} |",
                    design.name,
                    l[0],
                    l[1],
                    if decl { "yes" } else { "no" },
                    cell.sources.join(", "),
                    coverage(cell.covered[0], cell.counted[0]),
                    mean(&cell.err[0]),
                    coverage(cell.covered[1], cell.counted[1]),
                    coverage(cell.covered[2], cell.counted[2]),
                    mean(&cell.err[3]),
                    coverage(cell.covered[4], cell.counted[4]),
                    mean(&cell.err[4]),
                    coverage(cell.covered[5], cell.counted[5]),
                    mean(&cell.err[5]),
                    mean(&cell.paired[0]),
                    maxabs(&cell.paired[0]),
                    if cell.lever_err.is_empty() {
                        "–".to_string()
                    } else {
                        format!("{:.1}", 1e3 * cell.lever_err.iter().fold(0.0f64, |a, b| a.max(*b)))
                    },
                );
            }
        }
    }
}

fn accuracy_matrix(seeds: u64) {
    let levers: [[f64; 2]; 4] = [[0.3, 0.0], [0.0, -0.3], [0.1, 0.15], [-0.2, -0.2]];
    let designs = [&PAPER, &TURN_AROUND, &REVERSE];
    let cfg = Config::default();
    let jobs: Vec<(usize, usize, u64)> = (0..designs.len())
        .flat_map(|d| {
            (0..levers.len())
                .flat_map(move |l| (0..seeds).map(move |i| (d, l, 9000 + 100 * l as u64 + i)))
        })
        .collect();
    let results: Vec<_> = jobs
        .par_iter()
        .map(|&(d, l, seed)| {
            let mut s = spec(designs[d], seed);
            s.ground_truth.position_sd_m = 0.01;
            s.mounting = MountingSpec {
                gt_lever_arm_m: Some(levers[l]),
                ..Default::default()
            };
            let (f, _, _) = run(&s, &cfg);
            (d, l, f)
        })
        .collect();
    println!("\n### Estimated lever arm at 1 cm ground-truth noise (undeclared, {seeds} seeds per cell)\n");
    println!("| protocol | lever arm m | estimated | max \\|error\\| mm | rms error mm | x coverage | y coverage | median 95 % half-width x / y mm |");
    println!("|---|---|---:|---:|---:|---:|---:|---:|");
    for (d, design) in designs.iter().enumerate() {
        for (li, l) in levers.iter().enumerate() {
            let cell: Vec<_> = results.iter().filter(|r| r.0 == d && r.1 == li).collect();
            let n = cell.len() as u64;
            let (mut errs, mut cx, mut cy, mut hx, mut hy, mut est) =
                (vec![], 0, 0, vec![], vec![], 0);
            for r in &cell {
                let Some(g) = &r.2.ground_truth else { continue };
                est += (g.source == FrameSource::Estimated) as u64;
                let Some(e) = g.estimated_m else { continue };
                errs.push((e[0] - l[0]).hypot(e[1] - l[1]));
                if let Some(ci) = g.lever_arm_ci95 {
                    cx += inside(ci[0], l[0]);
                    cy += inside(ci[1], l[1]);
                    hx.push(0.5 * (ci[0][1] - ci[0][0]));
                    hy.push(0.5 * (ci[1][1] - ci[1][0]));
                }
            }
            let med = |v: &mut Vec<f64>| {
                v.sort_by(f64::total_cmp);
                v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
            };
            let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len().max(1) as f64).sqrt();
            println!(
                "| {} | [{:.2}, {:.2}] | {est}/{n} | {:.1} | {:.1} | {} | {} | {:.1} / {:.1} |",
                design.name,
                l[0],
                l[1],
                1e3 * errs.iter().fold(0.0f64, |a, b| a.max(*b)),
                1e3 * rms,
                coverage(cx, hx.len() as u64),
                coverage(cy, hy.len() as u64),
                1e3 * med(&mut hx),
                1e3 * med(&mut hy),
            );
        }
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let seeds: u64 = args.iter().find_map(|a| a.parse().ok()).unwrap_or(20);
    let only = |what: &str| {
        let named: Vec<&String> = args
            .iter()
            .filter(|a| ["imu", "lever", "accuracy"].contains(&a.as_str()))
            .collect();
        named.is_empty() || named.iter().any(|a| *a == what)
    };
    let t0 = std::time::Instant::now();
    if only("imu") {
        imu_matrix(seeds);
    }
    if only("lever") {
        lever_matrix(seeds);
    }
    if only("accuracy") {
        accuracy_matrix(seeds);
    }
    eprintln!("done in {:.0} s", t0.elapsed().as_secs_f64());
}
