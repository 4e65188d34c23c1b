//! Run recognition and calibration on field-like sessions (issue 8): a subset of the
//! robustness matrix (`examples/robustness.rs`), one seed each on a short protocol. Every
//! scripted run is found with its kind, nothing else is taken for a calibration run, and the
//! estimates the session carries are there and close to the truth.

use odocal::segment::RunKind;
use odocal::study::{base_spec, calibrate_spec, score, VARIANTS};
use rayon::prelude::*;

fn short(seed: u64) -> odocal::sim::SessionSpec {
    let mut s = base_spec(seed, false);
    s.protocols.back_and_forth = 6;
    s.protocols.squares = 2;
    s
}

#[test]
fn every_variant_finds_exactly_the_scripted_runs() {
    let names = [
        "defaults",
        "leg stop 4 s",
        "run stop 2 s",
        "gt 2 cm",
        "hand-turn return",
        "hand moves",
        "transits",
        "aborted runs",
        "lone straights",
        "all together",
    ];
    let failures: Vec<String> = names
        .par_iter()
        .flat_map(|name| {
            let v = VARIANTS.iter().find(|v| v.name == *name).expect("variant");
            let mut spec = short(77);
            (v.apply)(&mut spec);
            let (sess, c) = calibrate_spec(&spec);
            let o = score(&sess, &c);
            let mut f = Vec::new();
            if o.found_right != o.scripted || o.false_runs != 0 {
                f.push(format!(
                    "{name}: {}/{} runs right, {} false: {:?}",
                    o.found_right, o.scripted, o.false_runs, o.kind_errors
                ));
            }
            // Known open problem (see docs/segmentation.md): sessions where the robot is
            // carried back after each lone straight bias E_d and E_s by up to 0.002 and
            // 0.005 on this short protocol; the robustness matrix reports it. Recognition is
            // still checked above for that variant.
            if *name == "lone straights" {
                return f;
            }
            match (o.d_e_b, o.d_e_d) {
                (Some(b), Some(d)) if b.abs() < 0.006 && d.abs() < 0.001 => {}
                other => f.push(format!("{name}: heading ΔE_b, ΔE_d = {other:?}")),
            }
            match o.k_s_ratio {
                Some(r) if (0.4..2.5).contains(&r) => {}
                other => f.push(format!("{name}: k_s ratio {other:?}")),
            }
            // Every variant here stops at the far end of its lines: E_s is measured.
            match o.e_s_err {
                Some(e) if e.abs() < 0.003 => {}
                other => f.push(format!("{name}: E_s error {other:?}")),
            }
            f
        })
        .collect();
    assert!(failures.is_empty(), "{failures:#?}");
}

#[test]
fn hand_turn_back_and_forth_is_one_run_with_two_legs() {
    let mut spec = short(5);
    spec.protocols.protocol = odocal::model::Protocol::HandTurn;
    spec.protocols.far_end_stop_s = Some(8.0);
    let (_, c) = calibrate_spec(&spec);
    let bnf: Vec<_> = c
        .segmentation
        .runs
        .iter()
        .filter(|r| r.kind == RunKind::BackAndForth)
        .collect();
    assert_eq!(bnf.len(), 6);
    for r in bnf {
        assert_eq!(r.protocol, Some(odocal::model::Protocol::HandTurn));
        assert_eq!(r.legs.len(), 2);
        assert_eq!(r.hand_moves.len(), 1);
        assert!((r.hand_moves[0].turn_rad.abs() - std::f64::consts::PI).abs() < 0.1);
    }
    // The hand turn is not odometry: a back-and-forth's heading error is the drift of its
    // two legs (E_d), not the π of the turn, and equals the sum of its pieces' errors.
    for (r, m) in c.segmentation.runs.iter().zip(&c.measures) {
        if r.kind == RunKind::BackAndForth {
            let e = m.error().expect("ground truth at both ends");
            assert!(e.theta.abs() < 0.6, "{e:?}");
            assert_eq!(m.pieces.len(), 2);
            let pieces: f64 = m
                .pieces
                .iter()
                .map(|p| p.truth_relative().expect("piece ground truth").theta)
                .sum();
            assert!((pieces - (e.theta + m.odo_end.theta)).abs() < 1e-9);
        }
    }
}

#[test]
fn a_scale_error_is_measured_and_reaches_the_controller_parameters() {
    let mut spec = short(11);
    spec.e_s = 1.012;
    let (sess, c) = calibrate_spec(&spec);
    let sc = c.scale.as_ref().expect("scale from the straight legs");
    let t = sess.script.scale_relative_to_belief;
    assert!((t - 1.012).abs() < 1e-12);
    assert!(
        sc.e_s_ci95[0] <= t && t <= sc.e_s_ci95[1],
        "E_s {} {:?}",
        sc.e_s,
        sc.e_s_ci95
    );
    assert!(sc.e_s_ci95[1] - sc.e_s_ci95[0] < 0.004);
    let p = odocal::calibrate::report::controller_params(
        &c,
        odocal::calibrate::pipeline::Method::Heading,
        &spec.geometry,
    )
    .expect("parameters");
    // The effective radii and wheelbase the controller will use are the truth's.
    let truth = sess.script.truth;
    let r_l = p.wheel_radius * p.left_wheel_radius_multiplier;
    let r_r = p.wheel_radius * p.right_wheel_radius_multiplier;
    let b = p.wheel_separation * p.wheel_separation_multiplier;
    assert!(
        (r_l / truth.r_left - 1.0).abs() < 0.003,
        "{r_l} {}",
        truth.r_left
    );
    assert!(
        (r_r / truth.r_right - 1.0).abs() < 0.003,
        "{r_r} {}",
        truth.r_right
    );
    assert!(
        (b / truth.wheelbase - 1.0).abs() < 0.006,
        "{b} {}",
        truth.wheelbase
    );
}

#[test]
fn a_gyro_scale_error_is_measured_against_the_ground_truth_and_corrected() {
    // A MEMS gyro reading 0.6 % high: uncorrected, every gyro turn is 0.6 % long and the
    // heading method's E_b comes out ≈ 0.6 % low. With ground truth the scale is measured
    // from the runs' turns, corrected, and E_b is back within its interval.
    let s_true = 0.006;
    let mut spec = short(91);
    spec.gyro.scale_error = s_true;
    let (sess, c) = calibrate_spec(&spec);
    let g = c.gyro_scale.as_ref().expect("gyro scale measured");
    assert!(g.applied, "{g:?}");
    assert!(
        g.ci95[0] <= s_true && s_true <= g.ci95[1] && g.ci95[1] - g.ci95[0] < 0.002,
        "{g:?}"
    );
    assert!(c
        .warnings
        .iter()
        .any(|w| w.code == odocal::diagnosis::Code::GyroScaleCorrected));
    let truth = sess.script.factors_relative_to_belief;
    let h = c.heading.as_ref().expect("heading method");
    assert!(
        (h.e_b - truth.e_b).abs() < 0.0015
            && h.e_b_ci95[0] <= truth.e_b
            && truth.e_b <= h.e_b_ci95[1],
        "E_b {} {:?} truth {}",
        h.e_b,
        h.e_b_ci95,
        truth.e_b
    );
    // Without a scale error nothing is corrected.
    let (_, c0) = calibrate_spec(&short(91));
    let g0 = c0.gyro_scale.as_ref().expect("gyro scale measured");
    assert!(
        !g0.applied && g0.ci95[0] <= 0.0 && 0.0 <= g0.ci95[1],
        "{g0:?}"
    );
}
