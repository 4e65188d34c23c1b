//! Robustness study of run recognition and calibration: simulated sessions varied the way
//! field sessions vary (pauses, noise, rates, protocols, hand moves, transits, aborted runs,
//! dropouts, scale), calibrated, and scored against the simulator's script. Used by
//! `examples/robustness.rs` (the full matrix) and by a small subset in `cargo test`
//! (`tests/segment_field.rs`), which include this file; it is test support, not part of the
//! library.

use odocal::calibrate::pipeline::{calibrate, Calibration, Options};
use odocal::model::Protocol;
use odocal::segment::RunKind;
use odocal::sim::{simulate, SessionSpec};

/// One field variant of the session.
#[derive(Clone, Copy, Debug)]
pub struct Variant {
    pub name: &'static str,
    pub apply: fn(&mut SessionSpec),
}

fn none(_: &mut SessionSpec) {}
fn leg_stop_4(s: &mut SessionSpec) {
    s.protocols.leg_stop_s = 4.0;
}
fn run_stop_2(s: &mut SessionSpec) {
    s.protocols.run_stop_s = 2.0;
}
fn short_pauses(s: &mut SessionSpec) {
    s.protocols.leg_stop_s = 0.5;
    s.protocols.run_stop_s = 0.8;
}
fn long_pauses(s: &mut SessionSpec) {
    s.protocols.far_end_stop_s = Some(60.0);
    s.protocols.corner_stop_s = Some(20.0);
    s.protocols.run_stop_s = 45.0;
}
fn continuous(s: &mut SessionSpec) {
    s.protocols.leg_stop_s = 0.0;
}
fn gt_noise(s: &mut SessionSpec) {
    s.ground_truth.position_sd_m = 0.02;
}
fn gt_noisy_outliers(s: &mut SessionSpec) {
    s.ground_truth.position_sd_m = 0.03;
    s.ground_truth.heading_sd_rad = 2f64.to_radians();
    s.ground_truth.outlier_prob = 0.02;
}
fn reverse(s: &mut SessionSpec) {
    s.protocols.protocol = Protocol::Reverse;
}
fn hand_turn(s: &mut SessionSpec) {
    s.protocols.protocol = Protocol::HandTurn;
}
fn hand_moves(s: &mut SessionSpec) {
    s.field.hand_moves = true;
}
fn carried(s: &mut SessionSpec) {
    s.field.carried_between_runs = true;
}
fn transits(s: &mut SessionSpec) {
    s.field.transits = true;
}
fn aborted(s: &mut SessionSpec) {
    s.field.aborted_runs = 3;
}
fn straight_runs(s: &mut SessionSpec) {
    s.protocols.straight_runs = 4;
}
fn slow_rates(s: &mut SessionSpec) {
    s.encoder.rate_hz = 20.0;
    s.gyro.rate_hz = 50.0;
    s.ground_truth.rate_hz = 5.0;
}
fn dropouts(s: &mut SessionSpec) {
    s.ground_truth.dropout_prob = 0.1;
    s.field.drop_prob = 0.02;
}
fn scale(s: &mut SessionSpec) {
    s.e_s = 1.012;
}
fn gyro_scale(s: &mut SessionSpec) {
    s.gyro.scale_error = 0.006;
}
fn all(s: &mut SessionSpec) {
    leg_stop_4(s);
    run_stop_2(s);
    s.protocols.far_end_stop_s = Some(20.0);
    gt_noisy_outliers(s);
    hand_turn(s);
    hand_moves(s);
    transits(s);
    aborted(s);
    straight_runs(s);
    dropouts(s);
    scale(s);
    gyro_scale(s);
}

/// The variants of the matrix: each field condition alone, then all together.
pub const VARIANTS: &[Variant] = &[
    Variant {
        name: "defaults",
        apply: none,
    },
    Variant {
        name: "leg stop 4 s",
        apply: leg_stop_4,
    },
    Variant {
        name: "run stop 2 s",
        apply: run_stop_2,
    },
    Variant {
        name: "pauses 0.5/0.8 s",
        apply: short_pauses,
    },
    Variant {
        name: "pauses 20-60 s",
        apply: long_pauses,
    },
    Variant {
        name: "continuous legs",
        apply: continuous,
    },
    Variant {
        name: "gt 2 cm",
        apply: gt_noise,
    },
    Variant {
        name: "gt 3 cm 2° 2 % out",
        apply: gt_noisy_outliers,
    },
    Variant {
        name: "reverse return",
        apply: reverse,
    },
    Variant {
        name: "hand-turn return",
        apply: hand_turn,
    },
    Variant {
        name: "hand moves",
        apply: hand_moves,
    },
    Variant {
        name: "carried home",
        apply: carried,
    },
    Variant {
        name: "transits",
        apply: transits,
    },
    Variant {
        name: "aborted runs",
        apply: aborted,
    },
    Variant {
        name: "lone straights",
        apply: straight_runs,
    },
    Variant {
        name: "rates 20/50/5 Hz",
        apply: slow_rates,
    },
    Variant {
        name: "dropouts",
        apply: dropouts,
    },
    Variant {
        name: "scale 1.012",
        apply: scale,
    },
    Variant {
        name: "gyro scale +0.6 %",
        apply: gyro_scale,
    },
    Variant {
        name: "all together",
        apply: all,
    },
];

/// The outcome of one simulated session.
#[derive(Clone, Debug, Default)]
pub struct Outcome {
    /// Scripted runs (standstill excluded) and how many were found with the right kind.
    pub scripted: usize,
    pub found_right: usize,
    /// Found runs that are not a scripted run of the same kind (transits found as `other`
    /// are right, not false).
    pub false_runs: usize,
    pub kind_errors: Vec<String>,
    pub d_e_b: Option<f64>,
    pub d_e_d: Option<f64>,
    pub e_b_covered: Option<bool>,
    pub e_d_covered: Option<bool>,
    /// (k_r + k_l) estimate / truth, and whether its interval covers the truth.
    pub k_s_ratio: Option<f64>,
    pub k_s_covered: Option<bool>,
    pub e_s_err: Option<f64>,
    pub e_s_covered: Option<bool>,
}

/// The kind the segmentation should find for a scripted run (None: not a run it reports).
fn expected(k: RunKind) -> Option<RunKind> {
    (!matches!(k, RunKind::Standstill | RunKind::Other)).then_some(k)
}

/// Calibrates a simulated session with the default settings.
pub fn calibrate_spec(spec: &SessionSpec) -> (odocal::sim::Session, Calibration) {
    let sess = simulate(spec);
    let sig = sess.signals();
    let mut o = Options::new(spec.geometry);
    o.belief = sess.script.belief;
    o.seed = spec.seed;
    let c = calibrate(&sig, &o);
    (sess, c)
}

/// Scores a calibration against its script.
pub fn score(sess: &odocal::sim::Session, c: &Calibration) -> Outcome {
    let script = &sess.script;
    let mut out = Outcome::default();
    let found = &c.segmentation.runs;
    let mut used = vec![false; found.len()];
    for r in &script.runs {
        let Some(want) = expected(r.kind) else {
            continue;
        };
        out.scripted += 1;
        let (a, b) = (r.start_ns as i64, r.end_ns as i64);
        let hit = found.iter().enumerate().position(|(i, f)| {
            let ov = (f.end_ns.min(b) - f.start_ns.max(a)) as f64;
            !used[i] && ov > 0.5 * (b - a) as f64
        });
        match hit {
            Some(i) if found[i].kind == want => {
                used[i] = true;
                out.found_right += 1;
            }
            Some(i) => {
                used[i] = true;
                out.kind_errors.push(format!(
                    "{:?} at {:.0} s found as {}",
                    r.kind,
                    (r.start_ns - script.start_ns) as f64 * 1e-9,
                    found[i].kind.label()
                ));
            }
            None => out.kind_errors.push(format!(
                "{:?} at {:.0} s not found",
                r.kind,
                (r.start_ns - script.start_ns) as f64 * 1e-9
            )),
        }
    }
    for (f, u) in found.iter().zip(&used) {
        if !*u && f.kind != RunKind::Other {
            out.false_runs += 1;
            out.kind_errors.push(format!(
                "false {} run at {:.0} s ({} legs)",
                f.kind.label(),
                (f.start_ns - script.start_ns as i64) as f64 * 1e-9,
                f.legs.len()
            ));
        }
    }
    let truth = script.factors_relative_to_belief;
    if let Some(h) = &c.heading {
        out.d_e_b = Some(h.e_b - truth.e_b);
        out.d_e_d = Some(h.e_d - truth.e_d);
        out.e_b_covered = Some(h.e_b_ci95[0] <= truth.e_b && truth.e_b <= h.e_b_ci95[1]);
        out.e_d_covered = Some(h.e_d_ci95[0] <= truth.e_d && truth.e_d <= h.e_d_ci95[1]);
    }
    if let Some(n) = &c.nonsystematic {
        let ks = script.spec.noise.k_r + script.spec.noise.k_l;
        let (est, lo, hi) = match &n.detail {
            odocal::estimate::nonsys::KEstimate::Separate { k_s, .. }
            | odocal::estimate::nonsys::KEstimate::NotSeparatelyIdentifiable { k_s, .. } => {
                (k_s.estimate, k_s.lo, k_s.hi)
            }
        };
        out.k_s_ratio = Some(est / ks);
        out.k_s_covered = Some(lo <= ks && ks <= hi);
    }
    if let Some(sc) = &c.scale {
        let t = script.scale_relative_to_belief;
        out.e_s_err = Some(sc.e_s - t);
        out.e_s_covered = Some(sc.e_s_ci95[0] <= t && t <= sc.e_s_ci95[1]);
    }
    out
}

/// The session of the matrix for a seed: the paper's protocol, lighter sensor rates.
pub fn base_spec(seed: u64, full: bool) -> SessionSpec {
    let mut s = SessionSpec::paper();
    s.seed = seed;
    s.encoder.rate_hz = 25.0;
    s.gyro.rate_hz = 50.0;
    if !full {
        s.protocols.back_and_forth = 8;
        s.protocols.squares = 3;
    }
    // Vary the truth around the paper's robot with the seed.
    let u = |k: u64| ((seed.wrapping_mul(2654435761).wrapping_add(k) % 1000) as f64) / 1000.0;
    s.factors.e_b = 0.97 + 0.04 * u(1);
    s.factors.e_d = 0.99 + 0.02 * u(2);
    s
}
