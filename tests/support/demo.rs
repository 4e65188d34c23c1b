//! A synthetic [`Scene`] for tests, benchmarks and demos of the sinks: alternating CCW/CW
//! 4 m squares driven with ground truth and three odometry variants (nominal, UMBmark,
//! heading) that carry different systematic errors, legs, wheel/gyro/heading-error series,
//! back-and-forth end errors and a few warnings. Deterministic for a given size. Test and
//! bench support (`tests/output_*.rs` and `benches/outputs.rs` include this file), not part
//! of the library.

use odocal::model::Pose2;
use odocal::output::{LegSpan, MethodEnd, RunMarker, Scene, Series, Trajectory};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

/// Square side, m.
const SIDE_M: f64 = 4.0;
/// Sample period, ns (100 Hz).
const DT_NS: i64 = 10_000_000;
/// Recording start: 2023-11-14T22:13:20Z.
const T0_NS: i64 = 1_700_000_000_000_000_000;
/// Stationary samples between runs.
pub const STOP_SAMPLES: usize = 20;

/// Systematic error of one odometry variant: distance scale, turn scale, heading drift per m.
#[derive(Clone, Copy)]
struct Bias {
    ds: f64,
    turn: f64,
    drift: f64,
}

const METHODS: [(&str, Bias); 3] = [
    (
        "nominal",
        Bias {
            ds: 1.004,
            turn: 0.985,
            drift: 0.004,
        },
    ),
    (
        "umbmark",
        Bias {
            ds: 1.0005,
            turn: 0.998,
            drift: 0.0004,
        },
    ),
    (
        "heading",
        Bias {
            ds: 1.001,
            turn: 0.999,
            drift: 0.0008,
        },
    ),
];

/// One commanded step: forward distance and heading change.
#[derive(Clone, Copy)]
struct Step {
    ds: f64,
    dtheta: f64,
}

fn advance(p: Pose2, s: Step) -> Pose2 {
    let mid = p.theta + 0.5 * s.dtheta;
    Pose2::new(
        p.x + s.ds * mid.cos(),
        p.y + s.ds * mid.sin(),
        p.theta + s.dtheta,
    )
}

fn biased(s: Step, b: Bias) -> Step {
    Step {
        ds: s.ds * b.ds,
        dtheta: s.dtheta * b.turn + s.ds * b.drift,
    }
}

fn push(t: &mut Trajectory, t_ns: i64, p: Pose2, run: i64, leg: i64) {
    t.t_ns.push(t_ns);
    t.x.push(p.x);
    t.y.push(p.y);
    t.yaw.push(p.theta);
    t.run.push(run);
    t.leg.push(leg);
}

fn series(name: &str) -> Series {
    Series {
        name: name.into(),
        ..Series::default()
    }
}

/// A scene of `runs` squares (alternating CCW, CW) with `samples_per_leg` poses per leg
/// (8 legs per run: 4 straights, 4 spot turns), plus short stops between runs. Each method
/// trajectory therefore has `runs · (8 · samples_per_leg + 20)` poses.
pub fn synthetic_scene(runs: usize, samples_per_leg: usize) -> Scene {
    let n = samples_per_leg.max(2);
    let mut scene = Scene {
        recording: "synthetic.mcap".into(),
        ..Scene::default()
    };
    let mut truth = Trajectory {
        method: "ground_truth".into(),
        ..Trajectory::default()
    };
    let mut odo: Vec<Trajectory> = METHODS
        .iter()
        .map(|(m, _)| Trajectory {
            method: (*m).into(),
            ..Trajectory::default()
        })
        .collect();
    let names = [
        "wheels/left_speed_mps",
        "wheels/right_speed_mps",
        "gyro/rate_radps",
        "heading_error/nominal_deg",
    ];
    let mut sig: Vec<Series> = names.iter().map(|n| series(n)).collect();
    let mut t = T0_NS;
    let mut p = Pose2::ORIGIN;
    for r in 0..runs {
        let ccw = r % 2 == 0;
        let sign = if ccw { 1.0 } else { -1.0 };
        // Stop before the run: every trajectory sits at the true pose.
        for _ in 0..STOP_SAMPLES {
            push(&mut truth, t, p, -1, -1);
            odo.iter_mut().for_each(|o| push(o, t, p, -1, -1));
            for s in &mut sig {
                s.t_ns.push(t);
                s.v.push(0.0);
            }
            t += DT_NS;
        }
        let start = p;
        let start_ns = t;
        // Every variant starts the run at the true pose (per-run reconstruction).
        let mut est: Vec<Pose2> = vec![start; METHODS.len()];
        for leg in 0..8 {
            let straight = leg % 2 == 0;
            let leg_start = t;
            let step = if straight {
                Step {
                    ds: SIDE_M / n as f64,
                    dtheta: 0.0,
                }
            } else {
                Step {
                    ds: 0.0,
                    dtheta: sign * std::f64::consts::FRAC_PI_2 / n as f64,
                }
            };
            for _ in 0..n {
                p = advance(p, step);
                push(&mut truth, t, p, r as i64, leg);
                for (k, (_, b)) in METHODS.iter().enumerate() {
                    est[k] = advance(est[k], biased(step, *b));
                    push(&mut odo[k], t, est[k], r as i64, leg);
                }
                let (v, w) = (
                    step.ds * 1e9 / DT_NS as f64,
                    step.dtheta * 1e9 / DT_NS as f64,
                );
                let half_track = 0.2;
                let vals = [
                    v - w * half_track,
                    v + w * half_track,
                    w,
                    (est[0].theta - p.theta).to_degrees(),
                ];
                for (s, val) in sig.iter_mut().zip(vals) {
                    s.t_ns.push(t);
                    s.v.push(val);
                }
                t += DT_NS;
            }
            scene.legs.push(LegSpan {
                run: r,
                index: leg as usize,
                kind: if straight { "straight" } else { "spot_turn" }.into(),
                start_ns: leg_start,
                end_ns: t - DT_NS,
                label: format!(
                    "run {r} leg {leg}: {}",
                    if straight { "straight" } else { "spot turn" }
                ),
            });
        }
        let ends = METHODS
            .iter()
            .zip(&est)
            .map(|((m, _), e)| MethodEnd {
                method: (*m).into(),
                end: *e,
                error_m: Some((e.x - p.x).hypot(e.y - p.y)),
            })
            .collect();
        let k = (r + 1) as f64;
        scene.runs.push(RunMarker {
            id: r,
            kind: if ccw { "square_ccw" } else { "square_cw" }.into(),
            label: format!(
                "{} #{}, {SIDE_M:.2} m",
                if ccw { "CCW" } else { "CW" },
                r / 2 + 1
            ),
            start_ns,
            end_ns: t - DT_NS,
            start,
            end_truth: Some(p),
            ends,
            covariance_xy: Some([[4e-4 * k.sqrt(), 1e-4], [1e-4, 2e-4 * k.sqrt()]]),
        });
    }
    scene.trajectories.push(truth);
    scene.trajectories.extend(odo);
    scene.series = sig;
    scene.back_and_forth_errors = back_and_forth(20);
    scene.warnings = vec![
        (
            T0_NS + 5 * DT_NS,
            "gyro: 3 samples out of order, dropped".into(),
        ),
        (
            t - DT_NS,
            "ground truth: 1 gap of 0.12 s interpolated".into(),
        ),
    ];
    scene
}

/// `n` end errors with a small systematic offset and Gaussian spread (deterministic).
fn back_and_forth(n: usize) -> Vec<Pose2> {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
    let nx = Normal::new(0.002, 0.005).expect("valid normal");
    let ny = Normal::new(-0.001, 0.008).expect("valid normal");
    let nt = Normal::new(0.1_f64.to_radians(), 0.3_f64.to_radians()).expect("valid normal");
    (0..n)
        .map(|_| {
            Pose2::new(
                nx.sample(&mut rng),
                ny.sample(&mut rng),
                nt.sample(&mut rng),
            )
        })
        .collect()
}
