//! The robustness matrix of run recognition and calibration (issue 8): every field variant
//! of `study::VARIANTS` (tests/support/study.rs) × N seeds of the paper's full protocol, calibrated with the
//! default settings and scored against the simulator's script.
//!
//! ```sh
//! cargo run --release --no-default-features --example robustness -- [SEEDS] [--short] [--only NAME] [--verbose]
//! ```
//!
//! Prints per variant: scripted runs found with the right kind, false runs, worst |ΔE_b| and
//! |ΔE_d| (heading method), the median (k_r + k_l) ratio to truth, and the 95 % interval
//! coverage of E_b, E_d, k_r + k_l and E_s with its Clopper–Pearson 95 % range.

#[path = "../tests/support/study.rs"]
mod study;
use rayon::prelude::*;
use study::{base_spec, calibrate_spec, score, Outcome, VARIANTS};

fn clopper_pearson(k: usize, n: usize) -> (f64, f64) {
    odocal::stats::clopper_pearson(k, n, 0.95)
}

fn cover(v: &[Outcome], f: impl Fn(&Outcome) -> Option<bool>) -> String {
    let xs: Vec<bool> = v.iter().filter_map(f).collect();
    let k = xs.iter().filter(|b| **b).count();
    let (lo, hi) = clopper_pearson(k, xs.len());
    if xs.is_empty() {
        return "-".into();
    }
    format!("{k}/{} [{:.2},{:.2}]", xs.len(), lo, hi)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let seeds: u64 = args.iter().find_map(|a| a.parse().ok()).unwrap_or(10);
    let full = !args.iter().any(|a| a == "--short");
    let verbose = args.iter().any(|a| a == "--verbose");
    let only = args
        .iter()
        .position(|a| a == "--only")
        .and_then(|i| args.get(i + 1).cloned());
    let variants: Vec<_> = VARIANTS
        .iter()
        .filter(|v| only.as_deref().is_none_or(|o| v.name.contains(o)))
        .collect();
    let jobs: Vec<(usize, u64)> = (0..variants.len())
        .flat_map(|v| (0..seeds).map(move |s| (v, s)))
        .collect();
    let t0 = std::time::Instant::now();
    let results: Vec<(usize, Outcome)> = jobs
        .par_iter()
        .map(|&(v, seed)| {
            let mut spec = base_spec(1000 + seed, full);
            (variants[v].apply)(&mut spec);
            let (sess, c) = calibrate_spec(&spec);
            let o = score(&sess, &c);
            if verbose {
                eprintln!(
                    "{} seed {seed}: E_b {:.4} E_d {:.4} dE_b {:?} dE_d {:?} k_s {:?} E_s err {:?}",
                    variants[v].name,
                    spec.factors.e_b,
                    spec.factors.e_d,
                    o.d_e_b,
                    o.d_e_d,
                    o.k_s_ratio,
                    o.e_s_err
                );
            }
            (v, o)
        })
        .collect();
    println!(
        "robustness matrix: {} variants × {seeds} seeds, {} protocol ({:.0} s)\n",
        variants.len(),
        if full { "full paper" } else { "short" },
        t0.elapsed().as_secs_f64()
    );
    println!(
        "| variant | runs found/scripted | false runs | max abs dE_b | max abs dE_d | k_s ratio (median) | E_b cover | E_d cover | k_s cover | E_s cover |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let mut failures = Vec::new();
    for (vi, v) in variants.iter().enumerate() {
        let rs: Vec<Outcome> = results
            .iter()
            .filter(|(i, _)| *i == vi)
            .map(|(_, o)| o.clone())
            .collect();
        let scripted: usize = rs.iter().map(|o| o.scripted).sum();
        let right: usize = rs.iter().map(|o| o.found_right).sum();
        let false_runs: usize = rs.iter().map(|o| o.false_runs).sum();
        let max_abs = |f: &dyn Fn(&Outcome) -> Option<f64>| -> String {
            let xs: Vec<f64> = rs.iter().filter_map(f).map(f64::abs).collect();
            if xs.len() < rs.len() {
                format!("{} missing", rs.len() - xs.len())
            } else {
                format!("{:.5}", xs.iter().cloned().fold(0.0, f64::max))
            }
        };
        let mut ratios: Vec<f64> = rs.iter().filter_map(|o| o.k_s_ratio).collect();
        ratios.sort_by(f64::total_cmp);
        let med = ratios.get(ratios.len() / 2).map_or("-".into(), |r| {
            format!("{r:.3} ({}/{})", ratios.len(), rs.len())
        });
        println!(
            "| {} | {right}/{scripted} | {false_runs} | {} | {} | {med} | {} | {} | {} | {} |",
            v.name,
            max_abs(&|o| o.d_e_b),
            max_abs(&|o| o.d_e_d),
            cover(&rs, |o| o.e_b_covered),
            cover(&rs, |o| o.e_d_covered),
            cover(&rs, |o| o.k_s_covered),
            cover(&rs, |o| o.e_s_covered),
        );
        for o in &rs {
            for e in &o.kind_errors {
                failures.push(format!("{}: {e}", v.name));
            }
        }
    }
    if !failures.is_empty() {
        println!("\nrecognition errors:");
        for f in failures.iter().take(60) {
            println!("  {f}");
        }
    }
}
