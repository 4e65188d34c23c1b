//! Issue 17 items 1, 2 and 7 (frames): the gyro's mounting and the ground-truth sensor's
//! lever arm, declared in `/tf_static` or not, on simulated recordings written to MCAP and
//! read back the way users' recordings are. The full matrices (≥ 20 seeds per cell) are
//! `examples/frames.rs` (docs/frames.md); this is a reduced but real version of them.

mod common;

use odocal::calibrate::config::Config;
use odocal::calibrate::frames::FrameSource;
use odocal::calibrate::pipeline::Calibration;
use odocal::calibrate::session::{self, Loaded};
use odocal::diagnosis::{Code, Diagnoses, Diagnosis};
use odocal::model::ErrorFactors;
use odocal::sim::mcap_out::write_mcap_file;
use odocal::sim::{simulate, MountingSpec, SessionSpec};

/// 2+2 squares, 3 turn-around runs on a 5 m line and the verification triangle, at light
/// sensor rates.
fn spec(seed: u64) -> SessionSpec {
    let mut s = SessionSpec::paper();
    s.seed = seed;
    s.factors = ErrorFactors {
        e_b: 0.985,
        e_d: 0.993,
    };
    s.protocols.back_and_forth = 3;
    s.protocols.line_m = 5.0;
    s.protocols.squares = 2;
    s.encoder.rate_hz = 25.0;
    s.gyro.rate_hz = 25.0;
    s.ground_truth.rate_hz = 10.0;
    s
}

fn calibrate_file(s: &SessionSpec, cfg: &Config) -> (Loaded, Calibration, Vec<Diagnosis>) {
    let sess = simulate(s);
    let dir = common::tempdir();
    let path = dir.path().join("s.mcap");
    write_mcap_file(&sess, &path, false).unwrap();
    let l = session::load_one(&path, cfg, true).unwrap();
    let c = session::run(&l, cfg, s.seed);
    let all: Vec<Diagnosis> = l.warnings.iter().chain(&c.warnings).cloned().collect();
    (l, c, all)
}

fn mounted(seed: u64, rpy: [f64; 3], declared: bool) -> SessionSpec {
    let mut s = spec(seed);
    s.mounting = MountingSpec {
        imu_rpy_deg: Some(rpy),
        declare_imu: declared,
        ..Default::default()
    };
    s
}

const MOUNTINGS: [(&str, [f64; 3], &str); 6] = [
    ("z up", [0.0, 0.0, 0.0], "+z"),
    ("z down", [180.0, 0.0, 0.0], "-z"),
    ("y up", [90.0, 0.0, 0.0], "+y"),
    ("x up", [0.0, -90.0, 0.0], "+x"),
    ("yawed 90°", [0.0, 0.0, 90.0], "+z"),
    ("tilted 5°", [5.0, 0.0, 0.0], "+z"),
];

#[test]
fn every_imu_mounting_gives_the_right_axis_and_the_z_up_estimate() {
    let cfg = Config::default();
    let (_, zup, _) = calibrate_file(&mounted(21, [0.0; 3], true), &cfg);
    let zup_gyro = zup.gyro.clone().expect("gyro method on the z-up IMU");
    let zup = zup.heading.expect("heading on the z-up IMU");
    let half = |ci: [f64; 2]| 0.5 * (ci[1] - ci[0]);
    for (name, rpy, axis) in MOUNTINGS {
        for declared in [true, false] {
            let (l, c, diags) = calibrate_file(&mounted(21, rpy, declared), &cfg);
            let what = format!(
                "{name}, {}",
                if declared {
                    "in /tf_static"
                } else {
                    "undeclared"
                }
            );
            let g = l.frames[0].1.gyro.clone().expect("gyro frame");
            assert_eq!(g.axis.as_deref(), Some(axis), "{what}: {g:?}");
            assert_eq!(g.data_axis.as_deref(), Some(axis), "{what}: {g:?}");
            let want = if declared {
                FrameSource::TfStatic
            } else {
                FrameSource::Detected
            };
            assert_eq!(g.source, want, "{what}");
            assert_eq!(
                diags.has(Code::GyroAxisDetected),
                !declared,
                "{what}: {diags:#?}"
            );
            for bad in [
                Code::GyroAxisUnclear,
                Code::GyroFrameMismatch,
                Code::GyroScaleCorrected,
                Code::WheelsSwapped,
                Code::GeometryMismatch,
            ] {
                assert!(!diags.has(bad), "{what}: {bad} in {diags:#?}");
            }
            // The whole rotation is used, tilt included: the yaw rate is the z-up IMU's, for
            // the heading method and the gyro method (all driving, between standstills) alike.
            let gm = c.gyro.clone().expect("gyro method estimate");
            assert!(
                (gm.e_b - zup_gyro.e_b).abs() < 1e-3 * half(zup_gyro.e_b_ci95)
                    && (gm.e_d - zup_gyro.e_d).abs() < 1e-3 * half(zup_gyro.e_d_ci95),
                "{what}: gyro method E_b {} E_d {} vs z up {} {}",
                gm.e_b,
                gm.e_d,
                zup_gyro.e_b,
                zup_gyro.e_d
            );
            let h = c.heading.expect("heading estimate");
            let (d_b, d_d) = ((h.e_b - zup.e_b).abs(), (h.e_d - zup.e_d).abs());
            eprintln!(
                "{what}: axis {axis}, rpy {:?}, ΔE_b {d_b:.1e}, ΔE_d {d_d:.1e}",
                g.rotation_rpy_deg
            );
            assert!(
                d_b < 1e-3 * half(zup.e_b_ci95) && d_d < 1e-3 * half(zup.e_d_ci95),
                "{what}"
            );
        }
    }
}

#[test]
fn issue_17_an_upside_down_imu_declared_in_tf_static_is_not_blamed_on_the_wheels() {
    // Before: odocal read angular_velocity.z as it stands, "corrected" the gyro's scale by
    // −65 % and reported every square's wheels as swapped.
    let s = mounted(22, [180.0, 0.0, 0.0], true);
    let (l, c, diags) = calibrate_file(&s, &Config::default());
    assert_eq!(
        l.frames[0].1.gyro.as_ref().unwrap().axis.as_deref(),
        Some("-z")
    );
    assert!(
        !diags.has(Code::GyroScaleCorrected) && !diags.has(Code::WheelsSwapped),
        "{diags:#?}"
    );
    let h = c.heading.expect("heading");
    let t = s.factors;
    assert!(
        h.e_b_ci95[0] <= t.e_b && t.e_b <= h.e_b_ci95[1],
        "{:?}",
        h.e_b_ci95
    );
    // Read as it stands (the old behaviour, now only by asking for it), the gyro turns the
    // wrong way: the configured rate contradicts /tf_static, and since the ground truth agrees
    // with the wheels the gyro is blamed (issue 23), not the wheels nor its scale; the heading
    // method takes the ground truth's headings.
    let cfg = Config::parse("[gyro]\nrate = \"angular_velocity.z\"\n").unwrap();
    let (_, c, diags) = calibrate_file(&s, &cfg);
    assert!(
        diags.has(Code::GyroRateContradictsTf) && diags.has(Code::GyroContradictsGroundTruth),
        "{diags:#?}"
    );
    assert!(
        !diags.has(Code::WheelsSwapped) && !diags.has(Code::GyroScaleCorrected),
        "{diags:#?}"
    );
    let h = c.heading.expect("heading from the ground truth's headings");
    assert!(
        h.e_b_ci95[0] <= t.e_b && t.e_b <= h.e_b_ci95[1],
        "{:?}",
        h.e_b_ci95
    );
}

#[test]
fn declared_and_detected_mountings_that_disagree_are_diagnosed_and_the_choice_is_the_users() {
    // The IMU is upside down but /tf_static says z up.
    let mut s = mounted(23, [180.0, 0.0, 0.0], true);
    s.mounting.imu_declared_rpy_deg = Some([0.0; 3]);
    let (l, _, diags) = calibrate_file(&s, &Config::default());
    let g = l.frames[0].1.gyro.clone().unwrap();
    assert!(diags.has(Code::GyroFrameMismatch), "{diags:#?}");
    assert_eq!(
        (g.axis.as_deref(), g.source),
        (Some("+z"), FrameSource::TfStatic)
    );
    let cfg = Config::parse("[gyro]\nprefer = \"data\"\n").unwrap();
    let (l, c, diags) = calibrate_file(&s, &cfg);
    let g = l.frames[0].1.gyro.clone().unwrap();
    assert!(diags.has(Code::GyroFrameMismatch));
    assert_eq!(
        (g.axis.as_deref(), g.source),
        (Some("-z"), FrameSource::Detected)
    );
    assert!(!diags.has(Code::WheelsSwapped) && c.heading.is_some());
    // The config's axis overrides tf.
    let cfg = Config::parse("[gyro]\naxis = \"-z\"\n").unwrap();
    let (l, _, diags) = calibrate_file(&s, &cfg);
    let g = l.frames[0].1.gyro.clone().unwrap();
    assert_eq!(
        (g.axis.as_deref(), g.source),
        (Some("-z"), FrameSource::Config)
    );
    assert!(!diags.has(Code::GyroFrameMismatch), "{diags:#?}");
}

#[test]
fn a_gyro_that_matches_no_axis_is_refused_with_the_correlations() {
    // Halfway between y and z, undeclared: no axis is clear.
    let (l, c, diags) = calibrate_file(&mounted(24, [45.0, 0.0, 0.0], false), &Config::default());
    let g = l.frames[0].1.gyro.clone().unwrap();
    assert!(
        !g.used && g.axis.is_none() && g.source == FrameSource::None,
        "{g:?}"
    );
    let d = diags
        .iter()
        .find(|d| d.code == Code::GyroAxisUnclear)
        .unwrap_or_else(|| panic!("{diags:#?}"));
    assert_eq!(d.severity, odocal::diagnosis::Severity::Error);
    assert!(
        d.message.contains("y +") && d.message.contains("z +") && d.message.contains("[gyro] axis"),
        "{}",
        d.message
    );
    // Without the gyro the heading method falls back to the ground truth's heading.
    assert!(l.signals.gyro.is_none() && diags.has(Code::NoGyro) && c.heading.is_some());
    // Declared, the same IMU is fine.
    let (l, _, diags) = calibrate_file(&mounted(24, [45.0, 0.0, 0.0], true), &Config::default());
    assert!(l.frames[0].1.gyro.as_ref().unwrap().used && !diags.has(Code::GyroAxisUnclear));
}

fn lever(seed: u64, l: [f64; 2], declared: bool) -> SessionSpec {
    let mut s = spec(seed);
    s.mounting = MountingSpec {
        gt_lever_arm_m: Some(l),
        declare_ground_truth: declared,
        ..Default::default()
    };
    s
}

/// Whether one session's heading and E_s intervals cover the truth, and its E_s error.
#[derive(Clone, Copy, Debug)]
struct Trial {
    e_s: bool,
    e_b: bool,
    e_d: bool,
    e_s_err: f64,
}

impl Trial {
    fn of(s: &SessionSpec, c: &Calibration) -> Trial {
        let inside = |ci: [f64; 2], v: f64| ci[0] <= v && v <= ci[1];
        let h = c.heading.as_ref().expect("heading");
        let e = c.scale.as_ref().expect("E_s");
        Trial {
            e_s: inside(e.e_s_ci95, s.e_s),
            e_b: inside(h.e_b_ci95, s.factors.e_b),
            e_d: inside(h.e_d_ci95, s.factors.e_d),
            e_s_err: e.e_s - s.e_s,
        }
    }
}

/// Hits out of `n` per interval.
struct Tally {
    n: u64,
    e_s: u64,
    e_b: u64,
    e_d: u64,
    mean_e_s_err: f64,
}

impl Tally {
    fn of(t: &[Trial]) -> Tally {
        let count = |f: fn(&Trial) -> bool| t.iter().filter(|t| f(t)).count() as u64;
        Tally {
            n: t.len() as u64,
            e_s: count(|t| t.e_s),
            e_b: count(|t| t.e_b),
            e_d: count(|t| t.e_d),
            mean_e_s_err: t.iter().map(|t| t.e_s_err).sum::<f64>() / t.len() as f64,
        }
    }
}

/// `f` over `seeds` on two threads (the simulations dominate), in seed order.
fn on_two_threads<T: Send>(seeds: std::ops::Range<u64>, f: impl Fn(u64) -> T + Sync) -> Vec<T> {
    let seeds: Vec<u64> = seeds.collect();
    let (a, b) = seeds.split_at(seeds.len() / 2);
    let go = |s: &[u64]| s.iter().map(|&x| f(x)).collect::<Vec<T>>();
    std::thread::scope(|sc| {
        let h = sc.spawn(|| go(b));
        let mut out = go(a);
        out.extend(h.join().unwrap());
        out
    })
}

#[test]
fn lever_arms_declared_or_estimated_keep_e_s_and_the_heading_method_covering() {
    // 28 cm off the axle, diagonally: 200 seeds declared and undeclared (estimated), so that
    // each coverage check has the power tests/common asks for (181..=197 of 200 accepted for
    // 95 %; 85 % passes with probability 0.015); and on 20 of them the old behaviour (taken
    // as the axle midpoint's pose) as the control that must fail.
    let l = [-0.2, 0.2];
    let zero =
        Config::parse("[ground_truth]\ntopic = \"/stargazer/pose\"\nlever_arm_m = [0.0, 0.0]\n")
            .unwrap();
    let trials = on_two_threads(300..500, |seed| {
        let s = lever(seed, l, true);
        let (fr, c, diags) = calibrate_file(&s, &Config::default());
        let f = fr.frames[0].1.ground_truth.clone().unwrap();
        assert_eq!((f.source, f.lever_arm_m), (FrameSource::TfStatic, l));
        assert_eq!(f.frame.as_deref(), Some("stargazer_link"));
        assert!(!diags.has(Code::LeverArmMismatch), "{diags:#?}");
        let declared = Trial::of(&s, &c);
        let s = lever(seed, l, false);
        let (fr, c, diags) = calibrate_file(&s, &Config::default());
        let f = fr.frames[0].1.ground_truth.clone().unwrap();
        assert_eq!(f.source, FrameSource::Estimated);
        assert!(diags.has(Code::LeverArmEstimated));
        for (est, truth) in f.lever_arm_m.iter().zip(l) {
            assert!((est - truth).abs() < 0.003, "seed {seed}: {f:?}");
        }
        let estimated = Trial::of(&s, &c);
        let ignored = (seed < 320).then(|| {
            let (_, c, diags) = calibrate_file(&s, &zero);
            assert!(diags.has(Code::LeverArmMismatch));
            Trial::of(&s, &c)
        });
        (declared, estimated, ignored)
    });
    let declared = Tally::of(&trials.iter().map(|t| t.0).collect::<Vec<_>>());
    let estimated = Tally::of(&trials.iter().map(|t| t.1).collect::<Vec<_>>());
    let ignored = Tally::of(&trials.iter().filter_map(|t| t.2).collect::<Vec<_>>());
    for (name, t) in [("declared", &declared), ("estimated", &estimated)] {
        eprintln!("{name}: mean E_s error {:+.2e}", t.mean_e_s_err);
        common::assert_coverage(&format!("{name} E_s"), t.e_s, t.n, 0.95);
        common::assert_coverage(&format!("{name} heading E_b"), t.e_b, t.n, 0.95);
        common::assert_coverage(&format!("{name} heading E_d"), t.e_d, t.n, 0.95);
    }
    // The control: the same check fails without the lever arm (20 sessions are plenty to
    // show it: the acceptance range's lower end for 20 at 95 % is 16).
    let (lo, _) = common::binomial_range(ignored.n, 0.95, common::COVERAGE_ALPHA);
    eprintln!(
        "ignored: E_s coverage {}/{}, mean error {:+.2e}",
        ignored.e_s, ignored.n, ignored.mean_e_s_err
    );
    assert!(
        ignored.e_s < lo,
        "the lever arm does not matter here: the test cannot fail"
    );
}

#[test]
fn the_lever_arm_is_estimated_within_5_mm_at_1_cm_ground_truth_noise() {
    for (i, l) in [[0.3, 0.0], [0.0, -0.3], [0.1, 0.15]]
        .into_iter()
        .enumerate()
    {
        let mut s = lever(400 + i as u64, l, false);
        s.ground_truth.position_sd_m = 0.01;
        let (fr, _, _) = calibrate_file(&s, &Config::default());
        let f = fr.frames[0].1.ground_truth.clone().unwrap();
        let ci = f.lever_arm_ci95.unwrap();
        eprintln!("{l:?}: estimated {:?}, 95 % {ci:?}", f.lever_arm_m);
        assert_eq!(f.source, FrameSource::Estimated);
        for (k, ci) in ci.iter().enumerate() {
            assert!((f.lever_arm_m[k] - l[k]).abs() < 0.005, "{l:?}: {f:?}");
            assert!(ci[1] - ci[0] < 0.01, "{l:?}: {f:?}");
        }
    }
    // A declared lever arm that the data contradict is diagnosed; the declared one is used.
    let mut s = lever(410, [0.2, 0.0], true);
    s.mounting.gt_declared_lever_arm_m = Some([0.0, 0.2]);
    let (fr, _, diags) = calibrate_file(&s, &Config::default());
    assert!(diags.has(Code::LeverArmMismatch), "{diags:#?}");
    assert_eq!(
        fr.frames[0].1.ground_truth.as_ref().unwrap().lever_arm_m,
        [0.0, 0.2]
    );
}

/// Spot turns of ±90° (half CCW, half CW) at 10 Hz, 2 s still on each side, about centres that
/// wander from turn to turn, the sensor at `l`; pose noise of sd `sd` that is AR(1) with
/// coefficient `rho` within a turn (a tracker's noise is correlated from sample to sample).
fn noisy_turns(
    l: [f64; 2],
    sd: f64,
    rho: f64,
    n: usize,
    rng: &mut rand_pcg::Pcg64Mcg,
) -> (
    odocal::signals::PoseTrack,
    Vec<odocal::frames::lever::TurnWindow>,
) {
    use rand_distr::{Distribution, Normal};
    let innov = Normal::new(0.0, sd * (1.0 - rho * rho).sqrt()).unwrap();
    let first = Normal::new(0.0, sd).unwrap();
    let mut track = odocal::signals::PoseTrack::default();
    let mut windows = Vec::new();
    let mut th0: f64 = 0.3;
    for j in 0..n {
        let t0 = j as i64 * 20_000_000_000;
        let c = [j as f64 * 0.5, (j % 3) as f64];
        let dir = if j % 2 == 0 { 1.0 } else { -1.0 };
        let (mut ex, mut ey) = (first.sample(rng), first.sample(rng));
        for k in 0..72 {
            let t = k as f64 * 0.1;
            let th = th0 + dir * 0.5 * (t - 2.0).clamp(0.0, std::f64::consts::PI);
            let (s, co) = th.sin_cos();
            if k > 0 {
                ex = rho * ex + innov.sample(rng);
                ey = rho * ey + innov.sample(rng);
            }
            track.t_ns.push(t0 + (t * 1e9) as i64);
            track.x.push(c[0] + co * l[0] - s * l[1] + ex);
            track.y.push(c[1] + s * l[0] + co * l[1] + ey);
            track.yaw.push(odocal::model::odometry::wrap_angle(th));
        }
        th0 += dir * std::f64::consts::FRAC_PI_2;
        windows.push(odocal::frames::lever::TurnWindow {
            start_ns: t0,
            end_ns: t0 + 7_200_000_000,
            axle: vec![(t0, 0.0, 0.0, 0.0), (t0 + 7_200_000_000, 0.0, 0.0, 0.0)],
        });
    }
    (track, windows)
}

/// The lever arm's own interval (`frames.*.lever_arm_ci95`) covers at its level over what
/// users meet: 3–40 spot turns, pose noise 2 mm–2 cm, correlated within a turn (AR(1) up to
/// 0.9), sensors up to 0.3 m off the axle; 200 sessions, x and y each at the two-sided
/// binomial range, widths within the power rule's bounds. The E_d allowance of the y interval
/// is a systematic bound, not a statistical error: it is off here (wheelbase 0), as these
/// turns have no E_d. And "clearly non-zero" (beyond the 99.9 % region) is wrongly claimed for
/// a sensor at the axle at most at the binomial range of 0.1 %.
#[test]
fn the_lever_arm_interval_covers_over_turn_counts_noise_and_correlation() {
    use odocal::frames::lever::estimate;
    use rand::{Rng, SeedableRng};
    let n = 200u64;
    let (mut hits, mut widths, mut errors) = (
        [0u64; 2],
        [Vec::new(), Vec::new()],
        [Vec::new(), Vec::new()],
    );
    let (mut false_nonzero, mut chi2_nonzero) = (0u64, 0u64);
    for seed in 0..n {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(0x1e7e_0000 + seed);
        let turns = [3, 4, 5, 6, 8, 10, 20, 40][seed as usize % 8];
        let sd = rng.random_range(0.002..0.02);
        let rho = rng.random_range(0.0..0.9);
        let l = [rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3)];
        let (track, w) = noisy_turns(l, sd, rho, turns, &mut rng);
        let e = estimate(&track, &w, 0.0, 0.95).expect("enough turns");
        for c in 0..2 {
            hits[c] += (e.ci[c][0] <= l[c] && l[c] <= e.ci[c][1]) as u64;
            widths[c].push((e.ci[c][1] - e.ci[c][0]) / 2.0);
            errors[c].push(e.lever_arm_m[c] - l[c]);
        }
        let (track0, w0) = noisy_turns([0.0, 0.0], sd, rho, turns, &mut rng);
        let e0 = estimate(&track0, &w0, 0.0, 0.95).expect("enough turns");
        false_nonzero += e0.outside_region([0.0; 2], 0.999) as u64;
        chi2_nonzero += (e0.distance_from_zero > 13.816) as u64;
    }
    for (c, name) in ["lever arm x", "lever arm y"].iter().enumerate() {
        common::assert_coverage(name, hits[c], n, 0.95);
        // Width: the errors in units of their half-widths have an rms of 1/1.96 ≈ 0.51 for
        // honest intervals (a little more where Student's t is wide); ±25 % of that.
        let rms = (errors[c]
            .iter()
            .zip(&widths[c])
            .map(|(e, h)| (e / h).powi(2))
            .sum::<f64>()
            / n as f64)
            .sqrt();
        eprintln!("{name}: rms error / half-width {rms:.3}");
        assert!(
            (0.38..=0.64).contains(&rms),
            "{name}: rms error / half-width {rms:.3}"
        );
    }
    eprintln!("sensors at the axle called non-zero: {false_nonzero}/{n} (by χ²₂'s 13.8: {chi2_nonzero}/{n})");
    let (_, hi) = common::binomial_range(n, 0.001, common::COVERAGE_ALPHA);
    assert!(
        false_nonzero <= hi,
        "{false_nonzero}/{n} sensors at the axle called non-zero"
    );
}
