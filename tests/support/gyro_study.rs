//! Coverage study of the gyro method on simulated ordinary driving (wheels and an IMU only,
//! no runs, no ground truth): per seed a robot and a gyro drawn from the range users meet, a
//! free-driving session, the full pipeline, and the estimate scored against the truth. Used
//! by `examples/gyro_coverage.rs` (the matrix) and by a reduced set in `tests/gyro_method.rs`.

// Each including binary uses part of it.
#![allow(dead_code)]

use odocal::calibrate::pipeline::{calibrate, Calibration, Options};
use odocal::model::execute::NoiseConstants;
use odocal::model::ErrorFactors;
use odocal::sim::free_drive::{simulate_free_drive, FreeDriveSpec, SkidSlip};
use odocal::sim::spec::GyroSpec;
use rand::{Rng, SeedableRng};

/// The default gyro of the simulator (a calibration-grade MEMS gyro, math.md §10).
pub const DEFAULT_GYRO: GyroSpec = GyroSpec {
    rate_hz: 100.0,
    noise_density: 3e-4,
    bias_radps: 1e-4,
    scale_error: 0.0,
    time_offset_s: 0.0,
};

/// Ordinary driving with wheels and an IMU at the default noise (E_b 0.98, E_d 0.992,
/// √k 0.0013 m^½), `duration_s` long.
pub fn default_spec(seed: u64, duration_s: f64) -> FreeDriveSpec {
    FreeDriveSpec {
        duration_s,
        seed,
        gyro: Some(DEFAULT_GYRO),
        reference: false,
        deadband: true,
        initial_standstill_s: 5.0,
        ..FreeDriveSpec::default()
    }
}

/// Ordinary driving with the robot and gyro drawn from the range users meet: E_b in
/// [0.96, 1.04], E_d in [0.99, 1.01], k log-uniform over ¼–4× the paper's robot, gyro noise
/// log-uniform 1e-4–1e-3 rad/s/√Hz, bias ±3e-3 rad/s, IMU rate 50–200 Hz, stops 5–20 % of
/// the segments; and handled as robots are: 0–6 hand moves in stops (pushed 0.2–0.5 m,
/// turned up to ±1 rad) and 0–2 carried stretches (2–6 m, turned up to ±180°, the wheels
/// spinning down when lifted while driving), each count uniform.
pub fn random_spec(seed: u64, duration_s: f64) -> FreeDriveSpec {
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed.wrapping_mul(0x9E37_79B9) ^ 0x6A7E);
    let log_u = |rng: &mut rand_pcg::Pcg64Mcg, lo: f64, hi: f64| -> f64 {
        (rng.random_range(lo.ln()..hi.ln())).exp()
    };
    let k = 1.69e-6 * log_u(&mut rng, 0.25, 4.0);
    FreeDriveSpec {
        factors: ErrorFactors {
            e_b: rng.random_range(0.96..1.04),
            e_d: rng.random_range(0.99..1.01),
        },
        noise: NoiseConstants::equal(k),
        gyro: Some(GyroSpec {
            rate_hz: [50.0, 100.0, 200.0][rng.random_range(0..3)],
            noise_density: log_u(&mut rng, 1e-4, 1e-3),
            bias_radps: rng.random_range(-3e-3..3e-3),
            scale_error: 0.0,
            time_offset_s: 0.0,
        }),
        stop_prob: rng.random_range(0.05..0.2),
        hand_moves: rng.random_range(0..=6),
        carries: rng.random_range(0..=2),
        ..default_spec(seed, duration_s)
    }
}

/// A skid-steer robot in ordinary driving: effective wheelbase b·(1.3 + 0.4·|ω|).
pub fn skid_spec(seed: u64, duration_s: f64) -> FreeDriveSpec {
    FreeDriveSpec {
        skid: Some(SkidSlip {
            base: 1.3,
            per_radps: 0.4,
        }),
        ..default_spec(seed, duration_s)
    }
}

/// Outdoor driving as `simulate --free-drive --outdoor` drives (forward at 0.45–1.5 m/s,
/// turns and spot turns ≤ 0.1 rad/s, targets every 15 s, few stops), with the robot, its
/// distance scale and the gyro drawn per seed (no hand moves or carrying): E_b in [0.96, 1.04], E_d in [0.99, 1.01], E_s
/// in [0.98, 1.02], k log-uniform over ¼–4× the paper's robot, gyro noise log-uniform
/// 1e-4–1e-3 rad/s/√Hz, bias ±3e-3 rad/s, IMU rate 50–200 Hz. No GPS: the gyro method's E_b
/// is then E_b/E_s ([`Trial::truth`] says so).
pub fn outdoor_spec(seed: u64, duration_s: f64) -> FreeDriveSpec {
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed.wrapping_mul(0x2545_F491) ^ 0x0D0C);
    let e_s = rng.random_range(0.98..1.02);
    FreeDriveSpec {
        e_s,
        hand_moves: 0,
        carries: 0,
        ..random_spec(seed ^ 0x0D0C_0000, duration_s)
    }
    .outdoor()
}

/// `simulate --free-drive --imu --no-reference --outdoor --seed SEED --duration-s D --e-s E_S`
/// as the command line makes it (the default robot and gyro, the IMU declared, 1 s standstill
/// at the start).
pub fn outdoor_cli_spec(seed: u64, duration_s: f64, e_s: f64) -> FreeDriveSpec {
    FreeDriveSpec {
        e_s,
        declare_imu: true,
        declare_gps: true,
        initial_standstill_s: 1.0,
        ..default_spec(seed, duration_s)
    }
    .outdoor()
}

/// The factors the gyro method estimates at its assumed distance scale `e_s_assumed`: it sees
/// r/b, so its E_b is the true E_b × e_s_assumed / E_s.
pub fn seen_by_gyro(spec: &FreeDriveSpec, e_s_assumed: f64) -> ErrorFactors {
    ErrorFactors {
        e_b: spec.factors.e_b * e_s_assumed / spec.e_s,
        e_d: spec.factors.e_d,
    }
}

/// One trial: the estimate against the truth.
#[derive(Clone, Copy, Debug)]
pub struct Trial {
    /// What the gyro method estimates ([`seen_by_gyro`]).
    pub truth: ErrorFactors,
    pub e_b: f64,
    pub e_d: f64,
    pub e_b_ci95: [f64; 2],
    pub e_d_ci95: [f64; 2],
    pub intervals_used: usize,
    pub intervals_rejected: usize,
    /// A slip report (`multiplier-absorbs-slip`) was given.
    pub slip: bool,
    /// Hand moves and carried stretches simulated, and handled stretches the method left out.
    pub handled_simulated: usize,
    pub handling_excluded: usize,
}

impl Trial {
    pub fn covers_e_b(&self) -> bool {
        self.e_b_ci95[0] <= self.truth.e_b && self.truth.e_b <= self.e_b_ci95[1]
    }
    pub fn covers_e_d(&self) -> bool {
        self.e_d_ci95[0] <= self.truth.e_d && self.truth.e_d <= self.e_d_ci95[1]
    }
}

/// The gyro method's estimate against what it estimates.
fn trial_of(spec: &FreeDriveSpec, g: &odocal::calibrate::gyro_method::GyroEstimate) -> Trial {
    Trial {
        truth: seen_by_gyro(spec, g.e_s_assumed),
        e_b: g.e_b,
        e_d: g.e_d,
        e_b_ci95: g.e_b_ci95,
        e_d_ci95: g.e_d_ci95,
        intervals_used: g.intervals_used,
        intervals_rejected: g.intervals_rejected,
        slip: g.slip.is_some(),
        handled_simulated: spec.hand_moves + spec.carries,
        handling_excluded: g.handling_excluded,
    }
}

/// Simulates and calibrates one session (in memory, as a recording's extraction gives it:
/// with the IMU's clock against the encoders' decided, `calibrate::gyro_clock`).
pub fn run(spec: &FreeDriveSpec) -> (Calibration, Option<Trial>) {
    let d = simulate_free_drive(spec);
    let mut signals = d.signals();
    let opt = Options::new(spec.geometry);
    if let Some(g) = signals.gyro.as_mut() {
        let mut notes = Vec::new();
        odocal::calibrate::gyro_clock::decide(
            String::new(),
            &signals.wheels,
            g,
            &opt.belief,
            &mut notes,
        );
    }
    let c = calibrate(&signals, &opt);
    let trial = c.gyro.as_ref().map(|g| trial_of(spec, g));
    (c, trial)
}

/// Simulates one session, writes it as a recording (MCAP in `dir`) and calibrates that file
/// as a user's file is (`odocal::api::calibrate`: extraction, the IMU's axis from the data,
/// the whole pipeline); the file is removed afterwards. The trial, and the report's
/// diagnosis codes.
pub fn run_recording(spec: &FreeDriveSpec, dir: &std::path::Path) -> (Option<Trial>, Vec<String>) {
    let d = simulate_free_drive(spec);
    let path = dir.join(format!(
        "gyro-study-{}-{}.mcap",
        spec.seed,
        std::process::id()
    ));
    d.write_mcap_file(&path, true).expect("write the recording");
    let o = odocal::api::CalibrateOptions::default();
    let out = odocal::api::calibrate(std::slice::from_ref(&path), &o);
    let _ = std::fs::remove_file(&path);
    let out = out.expect("calibrate the recording");
    let c = &out.analyses[0].calibration;
    let codes = c
        .warnings
        .iter()
        .map(|w| w.code.as_str().to_string())
        .collect();
    let trial = c.gyro.as_ref().map(|g| trial_of(spec, g));
    (trial, codes)
}
