//! Coverage study of every interval `calibrate` reports, over the parameter space users meet:
//! simulated sessions on a grid of protocols × (√k_r, √k_l) cells, with E_b, E_d and E_s drawn
//! per session, calibrated with the default settings. For each reported 95 % interval
//! (heading and UMBmark E_b, E_d; k_r, k_l; E_s): the coverage, its Clopper–Pearson 95 %
//! range, whether the count lies in the central 99 % range of Binomial(n, 0.95) (the tests'
//! two-sided check), whether odocal marks the interval APPROXIMATE, the width ratio (1 / rms
//! of the errors over the sd each interval implies: 1 for honest widths; for k on the log
//! scale, as in the tests), the median width,
//! the bias and the rms error; per protocol, and for k_r, k_l also per (√k_r, √k_l) cell.
//!
//! ```sh
//! RAYON_NUM_THREADS=2 cargo run --no-default-features --example coverage -- [SESSIONS_PER_CELL] [--markdown]
//! ```
//!
//! Default 4 sessions per cell (6 protocols × 9 cells: 216 sessions). `--markdown` prints the
//! tables as in docs/coverage.md. Uses rayon (set RAYON_NUM_THREADS on a shared machine).

use odocal::calibrate::methods::IntervalBasis;
use odocal::calibrate::pipeline::{calibrate, Calibration, Options};
use odocal::estimate::nonsys::KEstimate;
use odocal::model::{ErrorFactors, Protocol};
use odocal::sim::{simulate, Session, SessionSpec};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use statrs::distribution::{Binomial, DiscreteCDF};
use std::collections::BTreeMap;

/// A protocol of the study: name and how it changes the paper's session.
struct Design {
    name: &'static str,
    apply: fn(&mut SessionSpec),
}

const DESIGNS: &[Design] = &[
    Design {
        name: "1+1 squares, triangle",
        apply: |s| {
            s.protocols.back_and_forth = 0;
            s.protocols.squares = 1;
        },
    },
    Design {
        name: "2+2 squares, 3 turn-around 5 m",
        apply: |s| {
            s.protocols.back_and_forth = 3;
            s.protocols.line_m = 5.0;
            s.protocols.squares = 2;
        },
    },
    Design {
        name: "3+3 squares, 10 reverse",
        apply: |s| {
            s.protocols.back_and_forth = 10;
            s.protocols.protocol = Protocol::Reverse;
            s.protocols.squares = 3;
        },
    },
    Design {
        name: "5+5 squares, 12 turn-around",
        apply: |s| {
            s.protocols.back_and_forth = 12;
        },
    },
    Design {
        name: "5+5 squares, 12 reverse",
        apply: |s| {
            s.protocols.back_and_forth = 12;
            s.protocols.protocol = Protocol::Reverse;
        },
    },
    Design {
        name: "paper: 5+5 squares, 30 turn-around",
        apply: |_| {},
    },
];

/// √k values of the grid, m^½ (each of k_r, k_l; 3 × 3 cells).
const SQRT_K: [f64; 3] = [0.6e-3, 1.2e-3, 1.8e-3];

fn spec(design: &Design, cell: usize, seed: u64) -> SessionSpec {
    let mut s = SessionSpec::paper();
    s.seed = seed;
    // Lighter sensor rates keep the study quick; the protocol is what varies.
    s.encoder.rate_hz = 25.0;
    s.gyro.rate_hz = 50.0;
    s.ground_truth.rate_hz = 10.0;
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed ^ 0x5eed_c0de);
    s.factors = ErrorFactors {
        e_b: rng.random_range(0.97..1.03),
        e_d: rng.random_range(0.99..1.01),
    };
    s.e_s = rng.random_range(0.99..1.01);
    s.noise.k_r = SQRT_K[cell / 3].powi(2);
    s.noise.k_l = SQRT_K[cell % 3].powi(2);
    (design.apply)(&mut s);
    s
}

/// One reported interval against its truth.
struct Obs {
    what: &'static str,
    basis: String,
    approximate: bool,
    covered: bool,
    width: f64,
    error: f64,
    /// Width and error on the scale of the width ratio: log k for k (a scale parameter whose
    /// relative errors are skewed), as reported otherwise.
    ratio_width: f64,
    ratio_error: f64,
}

fn basis(b: IntervalBasis) -> &'static str {
    match b {
        IntervalBasis::Residuals => "residuals",
        IntervalBasis::Bootstrap => "bootstrap",
        IntervalBasis::Model => "model",
        IntervalBasis::None => "none",
    }
}

fn observe(sess: &Session, c: &Calibration) -> Vec<Obs> {
    let mut out = Vec::new();
    let mut add = |what: &'static str,
                   basis: String,
                   text: &str,
                   ci: [f64; 2],
                   est: f64,
                   truth: f64,
                   rel: bool| {
        if !(ci[0].is_finite() && ci[1].is_finite()) {
            return;
        }
        let scale = if rel { truth } else { 1.0 };
        let (ratio_width, ratio_error) = if rel {
            ((ci[1] / ci[0]).ln(), (est / truth).ln())
        } else {
            (ci[1] - ci[0], est - truth)
        };
        out.push(Obs {
            what,
            basis,
            approximate: text.contains("APPROXIMATE"),
            covered: ci[0] <= truth && truth <= ci[1],
            width: (ci[1] - ci[0]) / scale,
            error: (est - truth) / scale,
            ratio_width,
            ratio_error,
        });
    };
    let t = sess.script.factors_relative_to_belief;
    if let Some(h) = &c.heading {
        let b = basis(h.interval_basis).to_string();
        let u = &h.uncertainty;
        add("heading E_b", b.clone(), u, h.e_b_ci95, h.e_b, t.e_b, false);
        add("heading E_d", b, u, h.e_d_ci95, h.e_d, t.e_d, false);
    }
    if let Some(m) = &c.umbmark {
        let b = basis(m.interval_basis).to_string();
        let u = &m.uncertainty;
        add("UMBmark E_b", b.clone(), u, m.e_b_ci95, m.e_b, t.e_b, false);
        add("UMBmark E_d", b, u, m.e_d_ci95, m.e_d, t.e_d, false);
    }
    if let Some(n) = &c.nonsystematic {
        let k = sess.script.spec.noise;
        let (b, text) = match &n.detail {
            KEstimate::Separate { method, .. } => (n.source.to_string(), method.as_str()),
            KEstimate::NotSeparatelyIdentifiable { reason, .. } => {
                (format!("{}, not separable", n.source), reason.as_str())
            }
        };
        add(
            "k_r (rel.)",
            b.clone(),
            text,
            n.k_r_ci95,
            n.k_r,
            k.k_r,
            true,
        );
        add("k_l (rel.)", b, text, n.k_l_ci95, n.k_l, k.k_l, true);
    }
    if let Some(s) = &c.scale {
        let t = sess.script.scale_relative_to_belief;
        let u = &s.uncertainty;
        add(
            "E_s",
            "straight legs".into(),
            u,
            s.e_s_ci95,
            s.e_s,
            t,
            false,
        );
    }
    out
}

/// Central 1 − α range of Binomial(n, p) (as tests/common `binomial_range`).
fn binomial_range(n: u64, p: f64, alpha: f64) -> (u64, u64) {
    let b = Binomial::new(p, n).unwrap();
    let lo = (0..=n)
        .take_while(|&k| k == 0 || b.cdf(k - 1) <= alpha / 2.0)
        .last()
        .unwrap_or(0);
    let hi = (0..=n)
        .find(|&k| 1.0 - b.cdf(k) <= alpha / 2.0)
        .unwrap_or(n);
    (lo, hi)
}

/// Summary of one group of intervals.
struct Row {
    n: usize,
    hits: usize,
    cp: (f64, f64),
    ok: bool,
    approximate: bool,
    width_ratio: f64,
    median_width: f64,
    bias: f64,
    rms: f64,
}

fn summarise(v: &[&Obs]) -> Row {
    let n = v.len();
    let hits = v.iter().filter(|o| o.covered).count();
    let (lo, hi) = binomial_range(n as u64, 0.95, 0.01);
    let mut w: Vec<f64> = v.iter().map(|o| o.width).collect();
    w.sort_by(f64::total_cmp);
    let z = 1.959_963_984_540_054;
    let ms = v
        .iter()
        .map(|o| (o.ratio_error * 2.0 * z / o.ratio_width).powi(2))
        .sum::<f64>()
        / n as f64;
    Row {
        n,
        hits,
        cp: odocal::stats::clopper_pearson(hits, n, 0.95),
        ok: (lo as usize..=hi as usize).contains(&hits),
        approximate: v.iter().any(|o| o.approximate),
        width_ratio: 1.0 / ms.sqrt(),
        median_width: w[n / 2],
        bias: v.iter().map(|o| o.error).sum::<f64>() / n as f64,
        rms: (v.iter().map(|o| o.error * o.error).sum::<f64>() / n as f64).sqrt(),
    }
}

fn print_row(markdown: bool, label: &[&str], r: &Row) {
    let cov = r.hits as f64 / r.n as f64;
    let ok = if r.ok { "yes" } else { "NO" };
    let apx = if r.approximate { "APPROXIMATE" } else { "" };
    let cp = format!("[{:.3}, {:.3}]", r.cp.0, r.cp.1);
    if markdown {
        println!(
            "| {} | {} | {cov:.3} | {cp} | {ok} | {apx} | {:.2} | {:.2e} | {:+.2e} | {:.2e} |",
            label.join(" | "),
            r.n,
            r.width_ratio,
            r.median_width,
            r.bias,
            r.rms
        );
    } else {
        println!(
            "{:<70} {:>5} {cov:>6.3} {cp:>15} {ok:>3} {apx:>11} {:>5.2} {:>10.2e} {:>+10.2e} {:>10.2e}",
            label.join(" / "),
            r.n,
            r.width_ratio,
            r.median_width,
            r.bias,
            r.rms
        );
    }
}

fn header(markdown: bool, cols: &[&str]) {
    if markdown {
        println!(
            "| {} | n | coverage | CP 95 % range | in 99 % range | marked | width ratio | median width | bias | rms error |",
            cols.join(" | ")
        );
        println!(
            "|{}---:|---:|---|:-:|:-:|---:|---:|---:|---:|",
            "---|".repeat(cols.len())
        );
    } else {
        println!(
            "{:<70} {:>5} {:>6} {:>15} {:>3} {:>11} {:>5} {:>10} {:>10} {:>10}",
            cols.join(" / "),
            "n",
            "cover",
            "CP 95 %",
            "ok",
            "marked",
            "w/sd",
            "med width",
            "bias",
            "rms err"
        );
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let per: u64 = args.iter().find_map(|a| a.parse().ok()).unwrap_or(4);
    let markdown = args.iter().any(|a| a == "--markdown");
    let cells = SQRT_K.len() * SQRT_K.len();
    let jobs: Vec<(usize, usize, u64)> = (0..DESIGNS.len())
        .flat_map(|d| {
            (0..cells).flat_map(move |c| {
                (0..per).map(move |i| (d, c, 100_000 * d as u64 + 1000 * c as u64 + i))
            })
        })
        .collect();
    let t0 = std::time::Instant::now();
    let results: Vec<(usize, usize, Vec<Obs>)> = jobs
        .par_iter()
        .map(|&(d, cell, seed)| {
            let sess = simulate(&spec(&DESIGNS[d], cell, seed));
            let sig = sess.signals();
            let mut o = Options::new(sess.script.spec.geometry);
            o.belief = sess.script.belief;
            o.seed = seed;
            let c = calibrate(&sig, &o);
            (d, cell, observe(&sess, &c))
        })
        .collect();
    let secs = t0.elapsed().as_secs_f64();
    let mut by_design: BTreeMap<(usize, &'static str, String), Vec<&Obs>> = BTreeMap::new();
    let mut by_cell: BTreeMap<(usize, &'static str, usize), Vec<&Obs>> = BTreeMap::new();
    for (d, cell, obs) in &results {
        for o in obs {
            by_design
                .entry((*d, o.what, o.basis.clone()))
                .or_default()
                .push(o);
            if o.what.starts_with("k_") {
                by_cell.entry((*d, o.what, *cell)).or_default().push(o);
            }
        }
    }
    println!("Per protocol (all cells pooled):\n");
    header(markdown, &["protocol", "interval", "basis"]);
    for ((d, what, how), v) in &by_design {
        print_row(markdown, &[DESIGNS[*d].name, what, how], &summarise(v));
    }
    println!("\nk_r, k_l per (√k_r, √k_l) cell (√k in 10⁻³ m^½):\n");
    header(markdown, &["protocol", "interval", "√k_r, √k_l ·10³"]);
    for ((d, what, cell), v) in &by_cell {
        let c = format!(
            "{:.1}, {:.1}",
            SQRT_K[cell / 3] * 1e3,
            SQRT_K[cell % 3] * 1e3
        );
        print_row(markdown, &[DESIGNS[*d].name, what, &c], &summarise(v));
    }
    println!(
        "\n{} sessions ({per} per cell, {cells} cells, {} protocols) in {secs:.0} s on {} threads.",
        jobs.len(),
        DESIGNS.len(),
        rayon::current_num_threads()
    );
}
