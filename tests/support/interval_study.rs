//! Coverage studies of two intervals the report gives beside the methods' (issue 25): the
//! gyro's scale-factor error against the ground truth's turns (`gyro_scale.ci95`,
//! `estimate::heading::gyro_scale_error` as `calibrate::measurements` feeds it) and the
//! ground-truth sensor's lever arm (`frames.ground_truth.lever_arm_ci95`,
//! `frames::lever::estimate` on the spot turns as extraction finds them). Per seed a session
//! drawn from the range users meet, simulated; in memory through `Session::signals` (the
//! recording adds nothing to either: checked on rows through the recording, `*_recorded`).
//! Used by `examples/interval_coverage.rs` (the tables of docs/coverage.md) and by
//! `tests/interval_coverage.rs` (the power-rule checks).

// Each including binary uses part of it.
#![allow(dead_code)]

use odocal::calibrate::config::Config;
use odocal::calibrate::measurements::measure;
use odocal::calibrate::pipeline::Options;
use odocal::calibrate::session;
use odocal::frames::lever;
use odocal::model::ErrorFactors;
use odocal::sim::mcap_out::write_mcap_file;
use odocal::sim::{simulate, MountingSpec, Session, SessionSpec};
use rand::{Rng, SeedableRng};

/// A session of the sweep: light sensor rates (encoders 25 Hz, IMU 50 Hz, ground truth
/// 10 Hz), E_b ±3 %, E_d ±1 %, `squares` + `squares` squares of `side_m` and `runs`
/// turn-around runs on a 3 m line, a short verification triangle.
fn base(seed: u64, rng: &mut rand_pcg::Pcg64Mcg, squares: usize, runs: usize) -> SessionSpec {
    let mut s = SessionSpec::paper();
    s.seed = seed;
    s.factors = ErrorFactors {
        e_b: rng.random_range(0.97..1.03),
        e_d: rng.random_range(0.99..1.01),
    };
    s.encoder.rate_hz = 25.0;
    s.gyro.rate_hz = 50.0;
    s.ground_truth.rate_hz = 10.0;
    s.protocols.standstill_s = 10.0;
    s.protocols.squares = squares;
    s.protocols.side_m = rng.random_range(1.5..4.0);
    s.protocols.back_and_forth = runs;
    s.protocols.line_m = 3.0;
    s.protocols.verification_side_m = 2.0;
    s
}

/// The gyro-scale sweep's cells: (squares per direction, turn-around runs). No squares and 2
/// runs is the fewest spot turns (4 and the verification triangle's).
pub const SCALE_CELLS: [(usize, usize); 5] = [(0, 2), (1, 0), (2, 0), (1, 4), (5, 4)];

/// A session of the gyro-scale sweep: cell `seed % 5` of [`SCALE_CELLS`], the gyro's scale
/// error U(−5, +5) %, its noise density log-uniform 1·10⁻⁴–3·10⁻³ rad/s/√Hz (a
/// calibration-grade to a poor MEMS gyro), bias ±2·10⁻³ rad/s, the ground truth's heading
/// noise 0.1–0.5° and position noise 2–10 mm per sample.
pub fn scale_spec(seed: u64) -> SessionSpec {
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed ^ 0x5ca1_e000);
    let (squares, runs) = SCALE_CELLS[seed as usize % SCALE_CELLS.len()];
    let mut s = base(seed, &mut rng, squares, runs);
    s.gyro.scale_error = rng.random_range(-0.05..0.05);
    s.gyro.noise_density = 10f64.powf(rng.random_range(-4.0..-2.5229));
    s.gyro.bias_radps = rng.random_range(-2e-3..2e-3);
    s.ground_truth.heading_sd_rad = rng.random_range(0.1f64..0.5).to_radians();
    s.ground_truth.position_sd_m = rng.random_range(0.002..0.01);
    s
}

/// One interval against its truth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scored {
    pub truth: f64,
    pub estimate: f64,
    pub ci: [f64; 2],
}

impl Scored {
    pub fn covers(&self) -> bool {
        self.ci[0] <= self.truth && self.truth <= self.ci[1]
    }
    pub fn width(&self) -> f64 {
        self.ci[1] - self.ci[0]
    }
    pub fn error(&self) -> f64 {
        self.estimate - self.truth
    }
}

/// The gyro scale of one session, with the number of turns (or runs) it was measured on.
#[derive(Clone, Copy, Debug)]
pub struct ScaleTrial {
    pub seed: u64,
    pub cell: usize,
    pub noise_density: f64,
    pub scale: Scored,
    pub turns_used: usize,
}

fn scale_trial_of(
    s: &SessionSpec,
    g: Option<&odocal::calibrate::measurements::GyroScale>,
) -> Option<ScaleTrial> {
    let g = g?;
    Some(ScaleTrial {
        seed: s.seed,
        cell: s.seed as usize % SCALE_CELLS.len(),
        noise_density: s.gyro.noise_density,
        scale: Scored {
            truth: s.gyro.scale_error,
            estimate: g.scale_error,
            ci: g.ci95,
        },
        turns_used: g.turns_used,
    })
}

fn options(sess: &Session) -> Options {
    let mut o = Options::new(sess.script.spec.geometry);
    o.belief = sess.script.belief;
    o.seed = sess.script.spec.seed;
    o
}

/// The gyro scale of `s` measured in memory (the measure step on `Session::signals`).
pub fn scale_trial(s: &SessionSpec) -> Option<ScaleTrial> {
    let sess = simulate(s);
    let sig = sess.signals();
    let m = measure(&sig, &options(&sess));
    scale_trial_of(s, m.gyro_scale.as_ref())
}

/// The same through the recording: written as MCAP, read back and calibrated as a user's
/// file is.
pub fn scale_trial_recorded(s: &SessionSpec) -> Option<ScaleTrial> {
    let (_, c) = through_recording(s);
    scale_trial_of(s, c.gyro_scale.as_ref())
}

fn through_recording(
    s: &SessionSpec,
) -> (session::Loaded, odocal::calibrate::pipeline::Calibration) {
    let sess = simulate(s);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.mcap");
    write_mcap_file(&sess, &path, false).unwrap();
    let cfg = Config::default();
    let l = session::load_one(&path, &cfg, true).unwrap();
    let c = session::run(&l, &cfg, s.seed);
    (l, c)
}

/// The lever-arm sweep's cells: (squares per direction, turn-around runs): 4, 8, 16 and 44
/// spot turns (a turn-around run turns twice).
pub const LEVER_CELLS: [(usize, usize); 4] = [(0, 2), (1, 0), (1, 4), (5, 2)];

/// A session of the lever-arm sweep: cell `seed % 4` of [`LEVER_CELLS`], the sensor
/// 0–0.3 m off the axle midpoint in any direction (every fifth at the midpoint), the ground
/// truth's position noise log-uniform 1 mm–2 cm per sample, heading noise 0.1–0.5°, E_d
/// within ±2 % (the y interval allows for the turn centre's offset up to that, a systematic
/// bound: over E_d ±1 % it over-covers, docs/coverage.md).
pub fn lever_spec(seed: u64) -> SessionSpec {
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed ^ 0x1e7e_a000);
    let (squares, runs) = LEVER_CELLS[seed as usize % LEVER_CELLS.len()];
    let mut s = base(seed, &mut rng, squares, runs);
    let r = if seed % 5 == 4 {
        0.0
    } else {
        rng.random_range(0.0..0.3)
    };
    let a = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
    s.mounting = MountingSpec {
        gt_lever_arm_m: Some([r * a.cos(), r * a.sin()]),
        declare_ground_truth: false,
        ..Default::default()
    };
    s.ground_truth.position_sd_m = 10f64.powf(rng.random_range(-3.0..-1.699));
    s.ground_truth.heading_sd_rad = rng.random_range(0.1f64..0.5).to_radians();
    // E_d over the range the y interval's allowance is for (|E_d − 1| ≤ 2 %, lever.rs).
    s.factors.e_d = rng.random_range(0.98..1.02);
    s
}

/// The lever arm of one session: x and y against the truth.
#[derive(Clone, Copy, Debug)]
pub struct LeverTrial {
    pub seed: u64,
    pub cell: usize,
    pub position_sd_m: f64,
    pub xy: [Scored; 2],
    pub turns_used: usize,
    /// Whether the sensor is declared clearly off the axle (the 99.9 % region excludes zero).
    pub off_zero: bool,
}

fn lever_trial_of(
    s: &SessionSpec,
    lever: [f64; 2],
    ci: [[f64; 2]; 2],
    turns_used: usize,
    off_zero: bool,
) -> LeverTrial {
    let l = s.mounting.gt_lever_arm_m.unwrap_or([0.0; 2]);
    LeverTrial {
        seed: s.seed,
        cell: s.seed as usize % LEVER_CELLS.len(),
        position_sd_m: s.ground_truth.position_sd_m,
        xy: [0, 1].map(|k| Scored {
            truth: l[k],
            estimate: lever[k],
            ci: ci[k],
        }),
        turns_used,
        off_zero,
    }
}

/// The lever arm of `s` estimated in memory as extraction does: the spot turns the
/// segmentation finds (gyro and ground truth as witnesses), `frames::lever::estimate`.
pub fn lever_trial(s: &SessionSpec) -> Option<LeverTrial> {
    lever_trial_with(s, true)
}

/// [`lever_trial`] with the y interval's allowance for E_d's turn-centre offset on or off
/// (off: the interval's statistical part alone).
pub fn lever_trial_with(s: &SessionSpec, allowance: bool) -> Option<LeverTrial> {
    let sess = simulate(s);
    let sig = sess.signals();
    let belief = sess.script.belief;
    let truth = sig.truth.as_ref()?;
    let windows = odocal::calibrate::frames::turn_windows(
        &sig.wheels,
        sig.gyro.as_ref(),
        Some(truth),
        &Config::default(),
        &belief,
    );
    let b = if allowance { belief.wheelbase } else { 0.0 };
    let e = lever::estimate(truth, &windows, b, 0.95).ok()?;
    Some(lever_trial_of(
        s,
        e.lever_arm_m,
        e.ci,
        e.turns_used,
        e.outside_region([0.0; 2], 0.999),
    ))
}

/// The same through the recording (`frames.ground_truth` of the load).
pub fn lever_trial_recorded(s: &SessionSpec) -> Option<LeverTrial> {
    let (l, _) = through_recording(s);
    let f = l.frames[0].1.ground_truth.clone()?;
    Some(lever_trial_of(
        s,
        f.estimated_m?,
        f.lever_arm_ci95?,
        f.turns_used?,
        f.source == odocal::calibrate::frames::FrameSource::Estimated,
    ))
}

/// `f` over `seeds` on `threads` threads, in seed order.
pub fn par_map<T: Send>(seeds: &[u64], threads: usize, f: impl Fn(u64) -> T + Sync) -> Vec<T> {
    let chunk = seeds.len().div_ceil(threads.max(1)).max(1);
    std::thread::scope(|sc| {
        let hs: Vec<_> = seeds
            .chunks(chunk)
            .map(|c| sc.spawn(|| c.iter().map(|&s| f(s)).collect::<Vec<T>>()))
            .collect();
        hs.into_iter().flat_map(|h| h.join().unwrap()).collect()
    })
}
