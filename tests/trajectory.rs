//! The trajectory method on simulated free driving: interval coverage over many seeds
//! (two-sided binomial bounds, χ² bounds on Σz², width limits), accuracy at the default
//! noise, and the tuple path against the recording path.

mod common;
#[path = "support/study.rs"]
#[allow(dead_code)] // only base_spec is used here
mod study;

use odocal::calibrate::config::Config;
use odocal::calibrate::pipeline::{self, TrajectoryReference};
use odocal::calibrate::session;
use odocal::calibrate::tuples;
use odocal::estimate::trajectory::{calibrate, Options, PARAM_NAMES};
use odocal::model::{ErrorFactors, Pose2};
use odocal::signals::intervals::IntervalOptions;
use odocal::sim::free_drive::{simulate_free_drive, FreeDriveSpec, REFERENCE_TOPIC};
use rand::{Rng, SeedableRng};
use statrs::distribution::{Binomial, ChiSquared, ContinuousCDF, DiscreteCDF};

/// A random mounting with |x|, |y| ≤ 0.3 m and |θ| ≤ 30°.
fn spec(seed: u64, duration_s: f64) -> FreeDriveSpec {
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed * 7919);
    FreeDriveSpec {
        sensor: Pose2::new(
            rng.random_range(-0.3..0.3),
            rng.random_range(-0.3..0.3),
            rng.random_range(-30f64..30.0).to_radians(),
        ),
        duration_s,
        seed,
        ..FreeDriveSpec::default()
    }
}

/// Smallest k with P(X ≤ k) ≥ q.
fn binom_quantile(n: u64, p: f64, q: f64) -> u64 {
    let b = Binomial::new(p, n).unwrap();
    (0..=n).find(|&k| b.cdf(k) >= q).unwrap()
}

#[test]
fn intervals_cover_the_truth_at_the_nominal_rate() {
    let n = 200u64;
    let mut cover = [0u64; 6];
    let mut z2 = [0.0f64; 6];
    let mut half = [0.0f64; 6];
    for seed in 1..=n {
        let s = spec(seed, 300.0);
        let d = simulate_free_drive(&s);
        let set = d.intervals(&IntervalOptions::default());
        let fit = calibrate(&set.intervals, &Options::default())
            .unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        let t = s.truth().to_array();
        let e = fit.params.to_array();
        let sd = fit.sd();
        for k in 0..6 {
            cover[k] += (fit.ci[k][0] <= t[k] && t[k] <= fit.ci[k][1]) as u64;
            z2[k] += ((e[k] - t[k]) / sd[k]).powi(2);
            half[k] += 0.5 * (fit.ci[k][1] - fit.ci[k][0]) / n as f64;
        }
    }
    // Two-sided 99.8 % binomial range per parameter (six parameters: ~1 % family-wise).
    let (lo, hi) = (
        binom_quantile(n, 0.95, 0.001),
        binom_quantile(n, 0.95, 0.999),
    );
    // Σz² ~ χ²_n under correct intervals (two-sided 99.8 %).
    let chi = ChiSquared::new(n as f64).unwrap();
    let (zlo, zhi) = (chi.inverse_cdf(0.001), chi.inverse_cdf(0.999));
    // Width limits: useful (upper) and not degenerate (lower), per parameter.
    let max_half = [1.5e-4, 1.5e-4, 1.0e-3, 1.0e-3, 1.0e-3, 2.5e-3];
    for k in 0..6 {
        eprintln!(
            "{}: coverage {}/{n} (range {lo}..={hi}), Σz² {:.1} (range {zlo:.1}..{zhi:.1}), mean half-width {:.3e}",
            PARAM_NAMES[k], cover[k], z2[k], half[k]
        );
    }
    for k in 0..6 {
        assert!(
            (lo..=hi).contains(&cover[k]),
            "{}: coverage {}/{n} outside {lo}..={hi}",
            PARAM_NAMES[k],
            cover[k]
        );
        assert!(
            z2[k] >= zlo && z2[k] <= zhi,
            "{}: Σz² {} outside {zlo}..{zhi}",
            PARAM_NAMES[k],
            z2[k]
        );
        assert!(
            half[k] < max_half[k] && half[k] > 1e-3 * max_half[k],
            "{}: mean half-width {}",
            PARAM_NAMES[k],
            half[k]
        );
    }
}

#[test]
fn wheels_within_a_tenth_of_a_percent_at_default_noise() {
    for seed in 1..=20 {
        let s = spec(1000 + seed, FreeDriveSpec::default().duration_s);
        let d = simulate_free_drive(&s);
        let fit = calibrate(
            &d.intervals(&IntervalOptions::default()).intervals,
            &Options::default(),
        )
        .unwrap();
        let t = s.truth().to_array();
        let e = fit.params.to_array();
        for k in 0..3 {
            let rel = ((e[k] - t[k]) / t[k]).abs();
            assert!(
                rel < 1e-3,
                "seed {seed} {}: {:.4} %",
                PARAM_NAMES[k],
                100.0 * rel
            );
        }
    }
}

#[test]
fn tuple_path_and_recording_path_agree_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let s = FreeDriveSpec {
        duration_s: 240.0,
        hand_moves: 2,
        sensor_latency_s: 0.02,
        ..spec(77, 240.0)
    };
    let d = simulate_free_drive(&s);
    let mcap = dir.path().join("fd.mcap");
    d.write_mcap_file(&mcap, false).unwrap();
    let io = IntervalOptions {
        latency_s: s.sensor_latency_s,
        ..IntervalOptions::default()
    };
    let set = d.intervals(&io);
    assert!(set.hand_moves >= 2, "{}", set.hand_moves);
    let tfile = dir.path().join("fd.tuple");
    odocal::output::atomic::write_atomic(&tfile, false, |w| tuples::write(w, &set.intervals))
        .unwrap();
    let from_file = tuples::read(&tfile).unwrap();
    assert_eq!(from_file, set.intervals);
    let g = odocal::model::Geometry::PAPER;
    let a = odocal::calibrate::methods::trajectory::estimate(&from_file, &g, "tuples").unwrap();

    let cfg = Config::parse(&format!(
        "[reference]\ntopic = \"{REFERENCE_TOPIC}\"\nlatency_s = 0.02\n"
    ))
    .unwrap();
    let l = session::load_one(&mcap, &cfg, true).unwrap();
    let c = session::run(&l, &cfg, 1);
    let b = c
        .trajectory
        .expect("trajectory estimate from the recording");
    assert_eq!(a.intervals_used, b.intervals_used);
    assert_eq!(a.intervals_rejected, b.intervals_rejected);
    for (x, y) in a.fit.params.to_array().iter().zip(b.fit.params.to_array()) {
        assert!((x - y).abs() <= 1e-12 * (1.0 + x.abs()), "{x} vs {y}");
    }
    // And the estimate is near the truth (4 sd).
    let t = s.truth().to_array();
    let e = b.fit.params.to_array();
    let sd = b.fit.sd();
    for k in 0..6 {
        assert!((e[k] - t[k]).abs() < 4.0 * sd[k], "{}", PARAM_NAMES[k]);
    }
}

#[test]
fn the_scene_replays_every_run_with_the_trajectory_parameters() {
    let mut spec = study::base_spec(3, false);
    spec.protocols.back_and_forth = 4;
    spec.protocols.squares = 2;
    let sess = odocal::sim::simulate(&spec);
    let sig = sess.signals();
    let mut o = odocal::calibrate::pipeline::Options::new(spec.geometry);
    o.belief = sess.script.belief;
    // Without [reference], the ground truth is the moving reference (as `calibrate` does).
    o.trajectory = Some(odocal::calibrate::pipeline::TrajectoryReference::GroundTruth);
    let c = odocal::calibrate::pipeline::calibrate(&sig, &o);
    let t = c
        .trajectory
        .as_ref()
        .unwrap_or_else(|| panic!("no trajectory method: {:?}", c.warnings));
    let scene = odocal::calibrate::scene::build(&c, &sig, &sess.script.belief, "sim");
    let traj = scene
        .trajectories
        .iter()
        .find(|t| t.method == "trajectory")
        .expect("a trajectory-method track");
    assert!(!traj.t_ns.is_empty());
    for r in &scene.runs {
        let e = r.ends.iter().find(|e| e.method == "trajectory");
        assert!(e.is_some(), "run {} has no trajectory-method end", r.id);
    }
    // The reference is the ground truth here, so no separate reference track is drawn.
    assert!(!scene.trajectories.iter().any(|t| t.method == "reference"));
    assert!(t.wheelbase_m > 0.3);
}

/// RMS distance (m) between a trajectory and a reference track at the trajectory's stamps
/// (nearest reference sample at or after each stamp), over finite poses.
fn rms_to(t: &odocal::output::Trajectory, r: &odocal::signals::PoseTrack) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for i in 0..t.t_ns.len() {
        if !t.x[i].is_finite() {
            continue;
        }
        let k = r.t_ns.partition_point(|&x| x < t.t_ns[i]).min(r.len() - 1);
        s += (t.x[i] - r.x[k]).powi(2) + (t.y[i] - r.y[k]).powi(2);
        n += 1;
    }
    (s / n as f64).sqrt()
}

#[test]
fn scene_and_plots_show_reference_odometry_and_residuals() {
    let dir = tempfile::tempdir().unwrap();
    let s = FreeDriveSpec {
        hand_moves: 3,
        // The true wheels are off by more than the noise shows over a chain.
        factors: odocal::model::ErrorFactors {
            e_b: 0.96,
            e_d: 0.985,
        },
        ..spec(5, 150.0)
    };
    let d = simulate_free_drive(&s);
    let mcap = dir.path().join("fd.mcap");
    d.write_mcap_file(&mcap, false).unwrap();
    let cfg = Config::parse(&format!("[reference]\ntopic = \"{REFERENCE_TOPIC}\"\n")).unwrap();
    let l = session::load_one(&mcap, &cfg, true).unwrap();
    let c = session::run(&l, &cfg, 1);
    let t = c.trajectory.as_ref().expect("trajectory estimate");
    let belief = session::options(&cfg).belief;
    let scene = odocal::calibrate::scene::build(&c, &l.signals, &belief, "fd.mcap");

    // Residuals: one per interval, the rejected ones flagged as the fit says.
    let r = scene.trajectory_residuals.as_ref().expect("residuals");
    assert_eq!(r.len(), t.intervals_used + t.intervals_rejected);
    assert_eq!(r.rejected(), t.intervals_rejected);
    assert!(r.t_ns.windows(2).all(|w| w[0] < w[1]), "time order");
    let sd_x = (t.fit.noise_covariance[0][0]).sqrt();
    let used_x: Vec<f64> = (0..r.len())
        .filter(|&k| r.inlier[k])
        .map(|k| r.x_m[k])
        .collect();
    let rms = (used_x.iter().map(|v| v * v).sum::<f64>() / used_x.len() as f64).sqrt();
    assert!(
        (rms / sd_x - 1.0).abs() < 0.2,
        "inlier x residuals rms {rms} vs the fit's noise sd {sd_x}"
    );

    // The reference path and the odometry before and after calibration, which restart on
    // the reference after each hand move (chains separated by a NaN pose).
    let reference = l.signals.reference.as_ref().unwrap();
    let get = |m: &str| {
        scene
            .trajectories
            .iter()
            .find(|t| t.method == m)
            .unwrap_or_else(|| panic!("no {m} trajectory"))
    };
    assert_eq!(get("reference").t_ns, reference.t_ns);
    let (before, after) = (get("odometry_before"), get("odometry_after"));
    let breaks = after.x.iter().filter(|x| x.is_nan()).count();
    let scripted = d.hand_moves_s.len();
    assert!(scripted >= 1);
    assert!(
        breaks >= scripted,
        "{breaks} chain breaks for {scripted} hand moves"
    );
    assert_eq!(t.chain_starts_ns.len(), breaks + 1);
    let (e_before, e_after) = (rms_to(before, reference), rms_to(after, reference));
    assert!(
        e_after < 0.5 * e_before,
        "after calibration the odometry should follow the reference: rms {e_after} m vs {e_before} m before"
    );

    // The figures: the whole-recording view and the residuals, with one dot per used
    // interval in each of the three panels and the counts in the legend.
    let files = odocal::output::write_plots(&scene, dir.path(), false).unwrap();
    let names: Vec<String> = files
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert!(
        names.contains(&"trajectory_method.svg".to_string()),
        "{names:?}"
    );
    let svg = std::fs::read_to_string(dir.path().join("trajectory_residuals.svg")).unwrap();
    let used = t.intervals_used;
    assert_eq!(
        svg.matches("<circle").count(),
        3 * used + 1,
        "dots: 3 panels + legend"
    );
    assert!(svg.contains(&format!("used ({used})")), "legend count");
    assert!(svg.contains(&format!("rejected ({})", t.intervals_rejected)));
    for label in ["x residual [mm]", "y residual [mm]", "θ residual [deg]"] {
        assert!(svg.contains(label), "{label}");
    }
    let map = std::fs::read_to_string(dir.path().join("trajectory_method.svg")).unwrap();
    for label in [
        "odometry before (nominal)",
        "odometry after (fitted)",
        "reference (pose reference)",
    ] {
        assert!(map.contains(label), "{label}");
    }
}

/// Issue 11: on a reference with a few cm of noise every stop used to count as a hand move.
/// At 2 cm / 1° (sd) over several seeds, the still stretches classified as hand moves are
/// exactly the scripted ones: each scripted move overlaps one detected span, none is missed,
/// none is detected where there was none.
#[test]
fn hand_moves_on_a_noisy_reference_are_counted_exactly() {
    let (mut scripted_total, mut stops_total) = (0, 0);
    for seed in 1..=5u64 {
        let s = FreeDriveSpec {
            hand_moves: 3,
            sensor_pos_sd_m: 0.02,
            sensor_heading_sd_rad: 1f64.to_radians(),
            stop_prob: 0.2,
            ..spec(seed, 300.0)
        };
        let d = simulate_free_drive(&s);
        let set = d.intervals(&IntervalOptions::default());
        let t0 = s.start_time_ns as i64;
        let scripted: Vec<(i64, i64)> = d
            .hand_moves_s
            .iter()
            .map(|&(a, b)| (t0 + (a * 1e9) as i64, t0 + (b * 1e9) as i64))
            .collect();
        let found = set.hand_move_spans_ns();
        assert_eq!(
            found.len(),
            scripted.len(),
            "seed {seed}: {} hand moves found for {} scripted ({} stops): {found:?} vs {scripted:?}",
            found.len(),
            scripted.len(),
            set.stops
        );
        // One to one: every scripted move overlaps exactly one detected span (the wheels
        // may still creep at the start of the stop, so a span can start inside the move).
        for (a, b) in &scripted {
            let n = found.iter().filter(|(fa, fb)| fa < b && a < fb).count();
            assert_eq!(
                n, 1,
                "seed {seed}: scripted move {a}–{b} vs detected {found:?}"
            );
        }
        scripted_total += scripted.len();
        stops_total += set.stops;
    }
    // The test means something only if there were many stops to mistake for hand moves.
    assert_eq!(scripted_total, 15);
    assert!(stops_total >= 20, "{stops_total} stops");
}

/// A free drive as `simulate --free-drive --imu` writes it (an IMU, a controller deadband,
/// the reference on `/reference/pose`), E_b ±3 % and E_d ±1 % drawn, indoor or outdoor
/// (0.45–1.5 m/s, turns ≤ 0.1 rad/s, targets every 15 s, few stops).
fn factors_spec(seed: u64, duration_s: f64, outdoor: bool) -> FreeDriveSpec {
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed ^ 0x7a5e_c0de);
    let mut s = FreeDriveSpec {
        factors: ErrorFactors {
            e_b: rng.random_range(0.97..1.03),
            e_d: rng.random_range(0.99..1.01),
        },
        duration_s,
        seed,
        gyro: Some(odocal::sim::spec::GyroSpec {
            rate_hz: 100.0,
            noise_density: 3e-4,
            bias_radps: 1e-4,
            scale_error: 0.0,
            time_offset_s: 0.0,
        }),
        deadband: true,
        ..FreeDriveSpec::default()
    };
    if outdoor {
        s = s.outdoor();
    }
    s
}

/// The pipeline's trajectory E_b, E_d intervals (delta method from the sandwich covariance)
/// cover at the nominal rate over 100 indoor and 100 outdoor free drives of 5 min, and every
/// outdoor drive gives an estimate (gentle outdoor turns put the step-1 condition number just
/// above 10⁴, which the former limit of 10⁴ refused in 45 of 200 fifteen-minute drives; the
/// covariance says how well they determine the wheels).
#[test]
fn trajectory_factor_intervals_cover_indoors_and_outdoors() {
    let trials: Vec<(ErrorFactors, [f64; 2], [[f64; 2]; 2])> = std::thread::scope(|sc| {
        let half = |outdoor: bool| {
            (1..=100u64)
                .map(|seed| {
                    let s = factors_spec(seed, 300.0, outdoor);
                    let d = simulate_free_drive(&s);
                    let mut o = pipeline::Options::new(s.geometry);
                    o.trajectory = Some(TrajectoryReference::Reference(Default::default()));
                    let c = pipeline::calibrate(&d.signals(), &o);
                    let t = c.trajectory.as_ref().unwrap_or_else(|| {
                        panic!(
                            "outdoor {outdoor} seed {seed}: no estimate: {:?}",
                            c.warnings
                        )
                    });
                    (s.factors, [t.e_b, t.e_d], [t.e_b_ci95, t.e_d_ci95])
                })
                .collect::<Vec<_>>()
        };
        let indoor = sc.spawn(move || half(false));
        let mut all = half(true);
        all.extend(indoor.join().unwrap());
        all
    });
    for (k, name) in ["trajectory E_b", "trajectory E_d"].iter().enumerate() {
        let truth = |f: &ErrorFactors| if k == 0 { f.e_b } else { f.e_d };
        let hits = trials
            .iter()
            .filter(|(f, _, ci)| ci[k][0] <= truth(f) && truth(f) <= ci[k][1])
            .count() as u64;
        common::assert_coverage(name, hits, trials.len() as u64, 0.95);
        let widths: Vec<f64> = trials
            .iter()
            .map(|(_, _, ci)| ci[k][1] - ci[k][0])
            .collect();
        let errors: Vec<f64> = trials.iter().map(|(f, e, _)| e[k] - truth(f)).collect();
        let r = common::width_ratio(name, &widths, &errors, 0.95);
        common::assert_width(name, r, common::WIDTH_RANGE);
    }
}
