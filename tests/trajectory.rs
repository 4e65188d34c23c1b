//! The trajectory method on simulated free driving: interval coverage over many seeds
//! (two-sided binomial bounds, χ² bounds on Σz², width limits), accuracy at the default
//! noise, and the tuple path against the recording path.

use odocal::calibrate::config::Config;
use odocal::calibrate::session;
use odocal::calibrate::tuples;
use odocal::estimate::trajectory::{calibrate, Options, PARAM_NAMES};
use odocal::model::Pose2;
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
    let a = odocal::calibrate::trajectory::estimate(&from_file, &g, "tuples").unwrap();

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
    let mut spec = odocal::study::base_spec(3, false);
    spec.protocols.back_and_forth = 4;
    spec.protocols.squares = 2;
    let sess = odocal::sim::simulate(&spec);
    let sig = odocal::calibrate::session::from_simulation(&sess);
    let mut o = odocal::calibrate::pipeline::Options::new(spec.geometry);
    o.belief = sess.script.belief;
    let mut c = odocal::calibrate::pipeline::calibrate(&sig, &o);
    // Without [reference], the ground truth is the moving reference (as `calibrate` does).
    odocal::calibrate::session::run_trajectory(&mut c, &sig, &Default::default());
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
