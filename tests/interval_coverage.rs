//! Issue 25: the gyro scale's interval (`gyro_scale.ci95`) and the ground-truth sensor's lever
//! arm (`frames.ground_truth.lever_arm_ci95`) held to the power rule of tests/common over
//! simulated sessions of the range users meet (tests/support/interval_study.rs: scale errors
//! ±5 %, gyro noise 1e-4–3e-3 rad/s/√Hz, 3 runs to 47 spot turns; lever arms 0–0.3 m in any
//! direction, ground-truth noise 1 mm–2 cm, 5–45 spot turns, E_d ±2 %), in memory, and one row of each
//! through the recording equal to the in-memory one. The tables are docs/coverage.md's
//! (`examples/interval_coverage.rs`).

mod common;
#[path = "support/interval_study.rs"]
mod study;

use study::*;

/// Sessions per study: 200 intervals, where the power rule holds (tests/common).
const N: u64 = 200;

fn width_ratio(name: &str, v: &[Scored]) -> f64 {
    let widths: Vec<f64> = v.iter().map(|s| s.width()).collect();
    let errors: Vec<f64> = v.iter().map(|s| s.error()).collect();
    common::width_ratio(name, &widths, &errors, 0.95)
}

#[test]
fn the_gyro_scale_interval_covers_over_scale_noise_and_turns() {
    let seeds: Vec<u64> = (0..N).collect();
    let t: Vec<ScaleTrial> = par_map(&seeds, 2, |s| {
        scale_trial(&scale_spec(s)).unwrap_or_else(|| panic!("seed {s}: no gyro scale"))
    });
    let v: Vec<Scored> = t.iter().map(|t| t.scale).collect();
    let hits = v.iter().filter(|s| s.covers()).count() as u64;
    common::assert_coverage("gyro scale", hits, N, 0.95);
    let r = width_ratio("gyro scale", &v);
    common::assert_width("gyro scale", r, common::WIDTH_RANGE);
    // The sweep reaches what it says: both ends of the scale range and of the turn counts.
    assert!(t.iter().any(|t| t.scale.truth < -0.045) && t.iter().any(|t| t.scale.truth > 0.045));
    let turns = |f: fn(&&ScaleTrial) -> bool| t.iter().filter(f).map(|t| t.turns_used);
    assert!(turns(|_| true).min() <= Some(3) && turns(|_| true).max() >= Some(40));
    // One row through the recording: the same estimate and interval as in memory.
    for seed in [5, 6] {
        let s = scale_spec(seed);
        let (a, b) = (scale_trial(&s).unwrap(), scale_trial_recorded(&s).unwrap());
        assert_eq!(a.turns_used, b.turns_used, "seed {seed}");
        assert!(
            (a.scale.estimate - b.scale.estimate).abs() < 1e-4
                && (a.scale.width() - b.scale.width()).abs() < 0.05 * a.scale.width(),
            "seed {seed}: in memory {a:?}, recorded {b:?}"
        );
    }
}

#[test]
fn the_lever_arm_interval_covers_over_arms_noise_and_turns() {
    let seeds: Vec<u64> = (0..N).collect();
    let t: Vec<LeverTrial> = par_map(&seeds, 2, |s| {
        lever_trial(&lever_spec(s)).unwrap_or_else(|| panic!("seed {s}: no lever arm"))
    });
    // x is APPROXIMATE in the report ("about 92 %"): over seeds 0–999 it covers 925/1000,
    // below the 99 % range for 95 % (931–967), blocks of 200 from 169 to 194; its claim is
    // checked two-sided (0.90–0.95), y at the power rule.
    for (k, name) in ["lever arm x", "lever arm y"].iter().enumerate() {
        let v: Vec<Scored> = t.iter().map(|t| t.xy[k]).collect();
        let hits = v.iter().filter(|s| s.covers()).count() as u64;
        if k == 0 {
            common::assert_claimed_coverage(name, hits, N, (0.90, 0.95));
        } else {
            common::assert_coverage(name, hits, N, 0.95);
        }
        let r = width_ratio(name, &v);
        common::assert_width(name, r, common::WIDTH_RANGE);
    }
    // The y interval's statistical part alone: E_d = 1 (no turn-centre offset), its
    // allowance for one off.
    let t0: Vec<LeverTrial> = par_map(&seeds, 2, |s| {
        let mut sp = lever_spec(s);
        sp.factors.e_d = 1.0;
        lever_trial_with(&sp, false).unwrap_or_else(|| panic!("seed {s}: no lever arm"))
    });
    let v: Vec<Scored> = t0.iter().map(|t| t.xy[1]).collect();
    let hits = v.iter().filter(|s| s.covers()).count() as u64;
    common::assert_coverage(
        "lever arm y without the E_d allowance, E_d = 1",
        hits,
        N,
        0.95,
    );
    let r = width_ratio("lever arm y without the E_d allowance", &v);
    common::assert_width(
        "lever arm y without the E_d allowance",
        r,
        common::WIDTH_RANGE,
    );
    assert!(t.iter().map(|t| t.turns_used).min() <= Some(5));
    // A sensor at the axle midpoint is taken for one off it (the 99.9 % region excludes
    // zero) at most at the binomial range of 0.1 % over its 40 sessions: 0 or 1.
    let zero: Vec<&LeverTrial> = t.iter().filter(|t| t.xy[0].truth == 0.0).collect();
    assert_eq!(zero.len(), 40);
    let false_off = zero.iter().filter(|t| t.off_zero).count();
    assert!(
        false_off <= 1,
        "{false_off} of 40 at the midpoint declared off it"
    );
    // One row through the recording: the same estimate and interval as in memory.
    for seed in [1, 2] {
        let s = lever_spec(seed);
        let (a, b) = (lever_trial(&s).unwrap(), lever_trial_recorded(&s).unwrap());
        assert_eq!(a.turns_used, b.turns_used, "seed {seed}");
        for k in 0..2 {
            assert!(
                (a.xy[k].estimate - b.xy[k].estimate).abs() < 2e-4
                    && (a.xy[k].width() - b.xy[k].width()).abs() < 0.1 * a.xy[k].width(),
                "seed {seed}: in memory {a:?}, recorded {b:?}"
            );
        }
    }
}
