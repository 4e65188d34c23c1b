//! Coverage study of every interval `calibrate` reports (issue 10): simulated sessions over a
//! spread of E_b, E_d, E_s, k_r, k_l and protocols, from the fewest runs that give an estimate
//! (one CW and one CCW square) up to the paper's full protocol, calibrated with the default
//! settings; for each reported 95 % interval (heading and UMBmark E_b, E_d; k_r, k_l; E_s)
//! the coverage with its Clopper–Pearson 95 % range, the median width, the bias and the
//! rms error, per protocol and interval basis.
//!
//! ```sh
//! cargo run --release --no-default-features --example coverage -- [SESSIONS_PER_PROTOCOL] [--markdown]
//! ```
//!
//! Default 60 sessions per protocol (4 protocols: 240 sessions). `--markdown` prints the table
//! as in docs/coverage.md. Uses rayon (set RAYON_NUM_THREADS on a shared machine).

use odocal::calibrate::pipeline::{calibrate, Calibration, IntervalBasis, Options};
use odocal::calibrate::session::from_simulation;
use odocal::model::{ErrorFactors, Protocol};
use odocal::sim::{simulate, Session, SessionSpec};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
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
        name: "2+2 squares, 3 turn-around",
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
        name: "paper: 5+5 squares, 30 turn-around",
        apply: |_| {},
    },
];

fn spec(design: &Design, seed: u64) -> SessionSpec {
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
    // k_r, k_l log-uniform over 0.5e-6 … 4e-6 m, independently.
    let mut k = || (rng.random_range(0.5e-6f64.ln()..4e-6f64.ln())).exp();
    s.noise.k_r = k();
    s.noise.k_l = k();
    (design.apply)(&mut s);
    s
}

/// One reported interval against its truth.
struct Obs {
    key: (String, &'static str, String),
    covered: bool,
    width: f64,
    error: f64,
}

fn basis(b: IntervalBasis) -> &'static str {
    match b {
        IntervalBasis::Residuals => "residuals",
        IntervalBasis::Bootstrap => "bootstrap",
        IntervalBasis::Model => "model",
        IntervalBasis::None => "none",
    }
}

fn observe(design: &str, sess: &Session, c: &Calibration) -> Vec<Obs> {
    let mut out = Vec::new();
    let mut add =
        |what: &'static str, how: String, ci: [f64; 2], est: f64, truth: f64, rel: bool| {
            if !(ci[0].is_finite() && ci[1].is_finite()) {
                return;
            }
            let scale = if rel { truth } else { 1.0 };
            out.push(Obs {
                key: (design.to_string(), what, how),
                covered: ci[0] <= truth && truth <= ci[1],
                width: (ci[1] - ci[0]) / scale,
                error: (est - truth) / scale,
            });
        };
    let t = sess.script.factors_relative_to_belief;
    if let Some(h) = &c.heading {
        let b = basis(h.interval_basis).to_string();
        add("heading E_b", b.clone(), h.e_b_ci95, h.e_b, t.e_b, false);
        add("heading E_d", b, h.e_d_ci95, h.e_d, t.e_d, false);
    }
    if let Some(u) = &c.umbmark {
        let b = basis(u.interval_basis).to_string();
        add("UMBmark E_b", b.clone(), u.e_b_ci95, u.e_b, t.e_b, false);
        add("UMBmark E_d", b, u.e_d_ci95, u.e_d, t.e_d, false);
    }
    if let Some(n) = &c.nonsystematic {
        let k = sess.script.spec.noise;
        let b = n.source.to_string();
        add("k_r (rel.)", b.clone(), n.k_r_ci95, n.k_r, k.k_r, true);
        add("k_l (rel.)", b, n.k_l_ci95, n.k_l, k.k_l, true);
    }
    if let Some(s) = &c.scale {
        let t = sess.script.scale_relative_to_belief;
        add("E_s", "straight legs".into(), s.e_s_ci95, s.e_s, t, false);
    }
    out
}

fn clopper_pearson(k: usize, n: usize) -> (f64, f64) {
    odocal::stats::clopper_pearson(k, n, 0.95)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let per: u64 = args.iter().find_map(|a| a.parse().ok()).unwrap_or(60);
    let markdown = args.iter().any(|a| a == "--markdown");
    let jobs: Vec<(usize, u64)> = (0..DESIGNS.len())
        .flat_map(|d| (0..per).map(move |i| (d, 1000 * d as u64 + i)))
        .collect();
    let t0 = std::time::Instant::now();
    let results: Vec<(usize, Vec<Obs>, usize)> = jobs
        .par_iter()
        .map(|&(d, seed)| {
            let sess = simulate(&spec(&DESIGNS[d], seed));
            let sig = from_simulation(&sess);
            let mut o = Options::new(sess.script.spec.geometry);
            o.belief = sess.script.belief;
            o.seed = seed;
            let c = calibrate(&sig, &o);
            let missing = c.heading.is_none() as usize + c.umbmark.is_none() as usize;
            (d, observe(DESIGNS[d].name, &sess, &c), missing)
        })
        .collect();
    let mut groups: BTreeMap<(usize, &'static str, String), Vec<&Obs>> = BTreeMap::new();
    let mut missing = vec![0usize; DESIGNS.len()];
    for (d, obs, m) in &results {
        missing[*d] += m;
        for o in obs {
            groups
                .entry((*d, o.key.1, o.key.2.clone()))
                .or_default()
                .push(o);
        }
    }
    let sessions = jobs.len();
    if markdown {
        println!("| protocol | interval | basis | n | coverage | 95 % range | ok | median width | bias | rms error |");
        println!("|---|---|---|---:|---:|---|:-:|---:|---:|---:|");
    } else {
        println!(
            "{:<36} {:<12} {:<14} {:>4} {:>7} {:>15} {:>3} {:>11} {:>11} {:>11}",
            "protocol",
            "interval",
            "basis",
            "n",
            "cover",
            "95 % range",
            "ok",
            "med width",
            "bias",
            "rms err"
        );
    }
    for ((d, what, how), v) in &groups {
        let n = v.len();
        let k = v.iter().filter(|o| o.covered).count();
        let (lo, hi) = clopper_pearson(k, n);
        let mut w: Vec<f64> = v.iter().map(|o| o.width).collect();
        w.sort_by(f64::total_cmp);
        let med = w[n / 2];
        let bias = v.iter().map(|o| o.error).sum::<f64>() / n as f64;
        let rms = (v.iter().map(|o| o.error * o.error).sum::<f64>() / n as f64).sqrt();
        let ok = if lo <= 0.95 && 0.95 <= hi {
            "yes"
        } else {
            "NO"
        };
        let name = DESIGNS[*d].name;
        if markdown {
            println!(
                "| {name} | {what} | {how} | {n} | {:.3} | [{lo:.3}, {hi:.3}] | {ok} | {med:.2e} | {bias:+.2e} | {rms:.2e} |",
                k as f64 / n as f64
            );
        } else {
            println!(
                "{name:<36} {what:<12} {how:<14} {n:>4} {:>7.3} {:>15} {ok:>3} {med:>11.3e} {bias:>+11.3e} {rms:>11.3e}",
                k as f64 / n as f64,
                format!("[{lo:.3}, {hi:.3}]")
            );
        }
    }
    eprintln!(
        "{sessions} sessions in {:.1} s; methods not estimated per protocol: {:?}",
        t0.elapsed().as_secs_f64(),
        DESIGNS
            .iter()
            .zip(&missing)
            .map(|(d, m)| format!("{}: {m}", d.name))
            .collect::<Vec<_>>()
    );
}
