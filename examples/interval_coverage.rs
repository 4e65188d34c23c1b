//! Coverage of the gyro scale's interval (`gyro_scale.ci95`) and of the ground-truth sensor's
//! lever arm (`frames.ground_truth.lever_arm_ci95`) over the swept spaces of
//! `tests/support/interval_study.rs` (docs/coverage.md):
//!
//! ```sh
//! cargo run --example interval_coverage -- [N] [scale|lever|lever-ed1|lever-1pct] [--recording K]
//! ```
//!
//! N sessions per study (default 400, seeds from `--from K`, default 0), in memory; `lever` draws E_d over ±2 % (the range the
//! y interval's allowance is for), `lever-ed1` sets E_d = 1 and the allowance off (the
//! interval's statistical part), `lever-1pct` draws E_d over ±1 %. `--recording K` also runs the first K
//! seeds through the recording (MCAP written, read back, calibrated) and says whether each
//! interval equals the in-memory one.

#[path = "../tests/support/interval_study.rs"]
mod study;

use statrs::distribution::{Binomial, DiscreteCDF};
use study::*;

fn range99(n: u64) -> (u64, u64) {
    let b = Binomial::new(0.95, n).unwrap();
    let lo = (0..=n)
        .take_while(|&k| k == 0 || b.cdf(k - 1) <= 0.005)
        .last()
        .unwrap_or(0);
    let hi = (0..=n).find(|&k| 1.0 - b.cdf(k) <= 0.005).unwrap_or(n);
    (lo, hi)
}

/// One table row: coverage, its range, misses by side, width ratio (1 / rms of the errors
/// in units of the sd each interval implies), median half-width, mean error.
fn row(label: &str, v: &[Scored], scale: f64, unit: &str) {
    let n = v.len() as u64;
    if n == 0 {
        println!("| {label} | 0 | | | | | | | |");
        return;
    }
    let hits = v.iter().filter(|s| s.covers()).count() as u64;
    let below = v.iter().filter(|s| s.truth < s.ci[0]).count();
    let above = v.iter().filter(|s| s.truth > s.ci[1]).count();
    let (lo, hi) = range99(n);
    let ok = if (lo..=hi).contains(&hits) {
        "yes"
    } else {
        "**NO**"
    };
    let z = 1.959_963_984_540_054;
    let ms = v
        .iter()
        .map(|s| (s.error() * 2.0 * z / s.width()).powi(2))
        .sum::<f64>()
        / n as f64;
    let mut hw: Vec<f64> = v.iter().map(|s| s.width() / 2.0).collect();
    hw.sort_by(f64::total_cmp);
    let bias = v.iter().map(|s| s.error()).sum::<f64>() / n as f64;
    println!(
        "| {label} | {n} | {hits} ({:.3}) | {lo}–{hi} | {ok} | {below} / {above} | {:.2} | {:.3} {unit} | {:+.3} {unit} |",
        hits as f64 / n as f64,
        1.0 / ms.sqrt(),
        hw[hw.len() / 2] * scale,
        bias * scale
    );
}

const HEADER: &str = "| cell | n | covered | 99 % range | in range | truth below / above | width ratio | median half-width | mean error |\n|---|---:|---:|---|:-:|---:|---:|---:|---:|";

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let n: u64 = args.first().and_then(|a| a.parse().ok()).unwrap_or(400);
    let which = args
        .iter()
        .find(|a| ["scale", "lever", "lever-ed1", "lever-1pct"].contains(&a.as_str()));
    let recorded: u64 = args
        .iter()
        .position(|a| a == "--recording")
        .and_then(|i| args.get(i + 1)?.parse().ok())
        .unwrap_or(0);
    let threads = std::thread::available_parallelism().map_or(2, |p| p.get());
    let from: u64 = args
        .iter()
        .position(|a| a == "--from")
        .and_then(|i| args.get(i + 1)?.parse().ok())
        .unwrap_or(0);
    let seeds: Vec<u64> = (from..from + n).collect();
    let t0 = std::time::Instant::now();
    if which.is_none_or(|w| w == "scale") {
        let all = par_map(&seeds, threads, |s| scale_trial(&scale_spec(s)));
        let missing = all.iter().filter(|t| t.is_none()).count();
        let t: Vec<ScaleTrial> = all.into_iter().flatten().collect();
        println!(
            "\n### gyro_scale.ci95 ({n} sessions, {missing} without a scale; {:.0} s)\n",
            t0.elapsed().as_secs_f64()
        );
        println!("{HEADER}");
        for (c, (sq, runs)) in SCALE_CELLS.iter().enumerate() {
            let v: Vec<Scored> = t.iter().filter(|t| t.cell == c).map(|t| t.scale).collect();
            let turns: Vec<usize> = t
                .iter()
                .filter(|t| t.cell == c)
                .map(|t| t.turns_used)
                .collect();
            let label = format!(
                "{sq}+{sq} squares, {runs} turn-around ({}–{} turns)",
                turns.iter().min().unwrap_or(&0),
                turns.iter().max().unwrap_or(&0)
            );
            row(&label, &v, 100.0, "%");
        }
        for (name, lo, hi) in [
            ("gyro noise 1e-4–3e-4", 0.0, 3e-4),
            ("gyro noise 3e-4–1e-3", 3e-4, 1e-3),
            ("gyro noise 1e-3–3e-3", 1e-3, 1.0),
        ] {
            let v: Vec<Scored> = t
                .iter()
                .filter(|t| (lo..hi).contains(&t.noise_density))
                .map(|t| t.scale)
                .collect();
            row(name, &v, 100.0, "%");
        }
        for (name, lo, hi) in [
            ("s < −2 %", -1.0, -0.02),
            ("|s| ≤ 2 %", -0.02, 0.02),
            ("s > +2 %", 0.02, 1.0),
        ] {
            let v: Vec<Scored> = t
                .iter()
                .filter(|t| (lo..hi).contains(&t.scale.truth))
                .map(|t| t.scale)
                .collect();
            row(name, &v, 100.0, "%");
        }
        let v: Vec<Scored> = t.iter().map(|t| t.scale).collect();
        row("all", &v, 100.0, "%");
        if recorded > 0 {
            let r: Vec<u64> = seeds.iter().copied().take(recorded as usize).collect();
            let rec = par_map(&r, threads, |s| {
                let sp = scale_spec(s);
                (scale_trial(&sp), scale_trial_recorded(&sp))
            });
            let equal = rec
                .iter()
                .filter(|(a, b)| match (a, b) {
                    (Some(a), Some(b)) => {
                        (a.scale.estimate - b.scale.estimate).abs() < 1e-4
                            && (a.scale.width() - b.scale.width()).abs() < 0.05 * a.scale.width()
                    }
                    (None, None) => true,
                    _ => false,
                })
                .count();
            let v: Vec<Scored> = rec.iter().filter_map(|x| x.1.map(|t| t.scale)).collect();
            row("through the recording", &v, 100.0, "%");
            println!("\nthrough the recording: {equal}/{} within 1e-4 (estimate) and 5 % (width) of in memory", rec.len());
        }
    }
    let t1 = std::time::Instant::now();
    if which.is_none_or(|w| w.starts_with("lever")) {
        // `lever`: E_d over ±2 % (the allowance's range); `lever-ed1`: E_d = 1 and the
        // allowance off (the statistical part alone); `lever-1pct`: E_d over ±1 %.
        let variant = which.map_or("lever", |w| w.as_str());
        let all = par_map(&seeds, threads, |s| {
            let mut sp = lever_spec(s);
            match variant {
                "lever-ed1" => {
                    sp.factors.e_d = 1.0;
                    lever_trial_with(&sp, false)
                }
                "lever-1pct" => {
                    sp.factors.e_d = 1.0 + (sp.factors.e_d - 1.0) / 2.0;
                    lever_trial(&sp)
                }
                _ => lever_trial(&sp),
            }
        });
        let missing = all.iter().filter(|t| t.is_none()).count();
        let t: Vec<LeverTrial> = all.into_iter().flatten().collect();
        println!(
            "\n### frames.ground_truth.lever_arm_ci95, {variant} ({n} sessions, {missing} without an estimate; {:.0} s)\n",
            t1.elapsed().as_secs_f64()
        );
        println!("{HEADER}");
        for k in 0..2 {
            let axis = ["x", "y"][k];
            for (c, (sq, runs)) in LEVER_CELLS.iter().enumerate() {
                let sel: Vec<&LeverTrial> = t.iter().filter(|t| t.cell == c).collect();
                let label = format!(
                    "{axis}: {sq}+{sq} squares, {runs} turn-around ({}–{} turns)",
                    sel.iter().map(|t| t.turns_used).min().unwrap_or(0),
                    sel.iter().map(|t| t.turns_used).max().unwrap_or(0)
                );
                row(
                    &label,
                    &sel.iter().map(|t| t.xy[k]).collect::<Vec<_>>(),
                    1000.0,
                    "mm",
                );
            }
            for (name, lo, hi) in [
                ("GT noise 1–3 mm", 0.0, 0.003),
                ("GT noise 3–8 mm", 0.003, 0.008),
                ("GT noise 8–20 mm", 0.008, 1.0),
            ] {
                let v: Vec<Scored> = t
                    .iter()
                    .filter(|t| (lo..hi).contains(&t.position_sd_m))
                    .map(|t| t.xy[k])
                    .collect();
                row(&format!("{axis}: {name}"), &v, 1000.0, "mm");
            }
            for (name, lo, hi) in [("|l| < 5 cm", 0.0, 0.05), ("|l| 5–30 cm", 0.05, 1.0)] {
                let v: Vec<Scored> = t
                    .iter()
                    .filter(|t| (lo..hi).contains(&t.xy[0].truth.hypot(t.xy[1].truth)))
                    .map(|t| t.xy[k])
                    .collect();
                row(&format!("{axis}: {name}"), &v, 1000.0, "mm");
            }
            row(
                &format!("{axis}: all"),
                &t.iter().map(|t| t.xy[k]).collect::<Vec<_>>(),
                1000.0,
                "mm",
            );
        }
        if args.iter().any(|a| a == "--misses") {
            for tr in &t {
                for k in 0..2 {
                    let x = tr.xy[k];
                    if !x.covers() {
                        println!(
                            "miss seed {} {} cell {} turns {} noise {:.4}: truth {:+.5} estimate {:+.5} ci [{:+.5}, {:+.5}] ({:.1} half-widths)",
                            tr.seed,
                            ["x", "y"][k],
                            tr.cell,
                            tr.turns_used,
                            tr.position_sd_m,
                            x.truth,
                            x.estimate,
                            x.ci[0],
                            x.ci[1],
                            x.error() / (x.width() / 2.0)
                        );
                    }
                }
            }
        }
        let at_zero: Vec<&LeverTrial> = t
            .iter()
            .filter(|t| t.xy[0].truth == 0.0 && t.xy[1].truth == 0.0)
            .collect();
        println!(
            "\nsensor at the axle midpoint: {} of {} declared off it at the 99.9 % region",
            at_zero.iter().filter(|t| t.off_zero).count(),
            at_zero.len()
        );
        if recorded > 0 {
            let r: Vec<u64> = seeds.iter().copied().take(recorded as usize).collect();
            let rec = par_map(&r, threads, |s| {
                let sp = lever_spec(s);
                (lever_trial(&sp), lever_trial_recorded(&sp))
            });
            let equal = rec
                .iter()
                .filter(|(a, b)| match (a, b) {
                    (Some(a), Some(b)) => (0..2).all(|k| {
                        (a.xy[k].estimate - b.xy[k].estimate).abs() < 2e-4
                            && (a.xy[k].width() - b.xy[k].width()).abs() < 0.1 * a.xy[k].width()
                    }),
                    (None, None) => true,
                    _ => false,
                })
                .count();
            for k in 0..2 {
                let v: Vec<Scored> = rec.iter().filter_map(|x| x.1.map(|t| t.xy[k])).collect();
                row(
                    &format!("{}: through the recording", ["x", "y"][k]),
                    &v,
                    1000.0,
                    "mm",
                );
            }
            println!("\nthrough the recording: {equal}/{} within 0.2 mm (estimate) and 10 % (width) of in memory", rec.len());
        }
    }
}
