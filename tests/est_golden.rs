//! Estimators against golden.json (independent implementation) and noise-free simulation.

use odocal::estimate::heading::{
    alpha_beta, from_encoder_sums, heading_uncertainty, least_squares, polygon_closed_form,
    EncoderRun, HeadingRun,
};
use odocal::estimate::umbmark::{
    canonical_error, exact_position_fit, umbmark, umbmark_bootstrap, Resampling,
};
use odocal::estimate::EstimateError;
use odocal::model::execute::{Motion, NoiseConstants, Robot};
use odocal::model::path::{commanded_end, commanded_totals, polygon, wheel_rotations};
use odocal::model::{Direction, ErrorFactors, Geometry, Pose2, WheelParams};
use serde_json::Value;
use std::f64::consts::TAU;

fn golden() -> Value {
    let p = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/golden.json");
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap()
}

fn robot(truth: ErrorFactors) -> Robot {
    let g = Geometry::PAPER;
    Robot {
        belief: WheelParams::nominal(&g),
        truth: WheelParams::from_factors(&g, truth),
        noise: NoiseConstants::ZERO,
        motion: Motion::default(),
    }
}

/// Noise-free final errors (true − commanded) of the CW and CCW squares.
fn square_errors(r: &Robot, side: f64) -> (Pose2, Pose2) {
    let mut out = [Pose2::ORIGIN; 2];
    for (i, d) in [Direction::Cw, Direction::Ccw].into_iter().enumerate() {
        let path = polygon(4, side, d, true);
        let end = r.drive_noise_free(&path);
        let cmd = commanded_end(&path);
        let (_, phi) = commanded_totals(&path);
        out[i] = Pose2::new(end.x - cmd.x, end.y - cmd.y, end.theta - phi);
    }
    (out[0], out[1])
}

#[test]
fn umbmark_matches_golden_all_six_cases() {
    let g = golden();
    for sq in g["squares"].as_array().unwrap() {
        let cw = [f(&sq["final_error_cw"]["x"]), f(&sq["final_error_cw"]["y"])];
        let ccw = [
            f(&sq["final_error_ccw"]["x"]),
            f(&sq["final_error_ccw"]["y"]),
        ];
        let u = umbmark(&[cw], &[ccw], f(&sq["L"]), f(&sq["b_nominal"])).unwrap();
        for (form, got) in [("umbmark_x", u.x), ("umbmark_y", u.y), ("umbmark_xy", u.xy)] {
            let w = &sq[form];
            for (k, v) in [
                ("alpha", got.alpha),
                ("beta", got.beta),
                ("E_b", got.e_b),
                ("E_d", got.e_d),
            ] {
                assert!((v - f(&w[k])).abs() < 1e-12, "{form}.{k}: {v} vs {}", w[k]);
            }
        }
        assert!((u.e_max_syst - f(&sq["umbmark_xy"]["E_max_syst"])).abs() < 1e-12);
    }
}

#[test]
fn heading_closed_form_matches_golden() {
    let g = golden();
    for sq in g["squares"].as_array().unwrap() {
        let (l, b) = (f(&sq["L"]), f(&sq["b_nominal"]));
        let est = polygon_closed_form(
            f(&sq["final_error_ccw"]["theta"]),
            f(&sq["final_error_cw"]["theta"]),
            4,
            l,
            TAU,
            b,
        )
        .unwrap();
        let h = &sq["heading"];
        assert!((est.e_b - f(&h["E_b"])).abs() < 1e-12);
        assert!((est.e_d - f(&h["E_d"])).abs() < 1e-12);
        let (alpha, beta) = alpha_beta(est, l, b, TAU / 4.0);
        assert!((alpha - f(&h["alpha"])).abs() < 1e-12);
        assert!((beta - f(&h["beta_leg"])).abs() < 1e-12);
        // And the truth.
        assert!((est.e_b - f(&sq["E_b"])).abs() < 1e-12 && (est.e_d - f(&sq["E_d"])).abs() < 1e-12);
    }
}

#[test]
fn heading_method_recovers_factors_from_noise_free_squares() {
    for (eb, ed) in [(0.975, 0.992), (0.99, 0.995), (1.02, 1.005), (1.0, 1.0)] {
        let truth = ErrorFactors { e_b: eb, e_d: ed };
        let r = robot(truth);
        for side in [0.5, 1.0, 2.0, 4.0, 8.0] {
            let (cw, ccw) = square_errors(&r, side);
            let est =
                polygon_closed_form(ccw.theta, cw.theta, 4, side, TAU, r.belief.wheelbase).unwrap();
            assert!(
                (est.e_b - eb).abs() < 1e-9 && (est.e_d - ed).abs() < 1e-9,
                "{side}: {est:?}"
            );
            // Least squares over the two runs gives the same.
            let runs: Vec<HeadingRun> = [(Direction::Cw, cw.theta), (Direction::Ccw, ccw.theta)]
                .iter()
                .map(|&(d, e)| HeadingRun::from_path(&polygon(4, side, d, true), &r.belief, e, 0.0))
                .collect();
            let ls = least_squares(&runs, r.belief.wheelbase, false).unwrap();
            assert!((ls.factors.e_b - eb).abs() < 1e-9 && (ls.factors.e_d - ed).abs() < 1e-9);
        }
    }
}

#[test]
fn heading_method_without_final_turn_and_from_a_non_nominal_belief() {
    let g = Geometry::PAPER;
    let truth = WheelParams::from_factors(
        &g,
        ErrorFactors {
            e_b: 0.97,
            e_d: 1.01,
        },
    );
    let belief = WheelParams::from_factors(
        &g,
        ErrorFactors {
            e_b: 1.01,
            e_d: 0.998,
        },
    );
    let r = Robot {
        belief,
        truth,
        noise: NoiseConstants::ZERO,
        motion: Motion::default(),
    };
    // Triangles without the final turn: Φ = 2·2π/3.
    let mut e = [0.0; 2];
    for (i, d) in [Direction::Ccw, Direction::Cw].into_iter().enumerate() {
        let path = polygon(3, 5.0, d, false);
        let (_, phi) = commanded_totals(&path);
        e[i] = r.drive_noise_free(&path).theta - phi;
    }
    let est = polygon_closed_form(e[0], e[1], 3, 5.0, 2.0 * TAU / 3.0, belief.wheelbase).unwrap();
    let want = truth.factors_relative_to(&belief);
    assert!((est.e_b - want.e_b).abs() < 1e-9 && (est.e_d - want.e_d).abs() < 1e-9);
    let c = belief.corrected(est);
    assert!(
        (c.r_right - truth.r_right).abs() < 1e-12 && (c.wheelbase - truth.wheelbase).abs() < 1e-10
    );
}

#[test]
fn least_squares_with_gyro_bias_and_encoder_sums() {
    let truth = ErrorFactors {
        e_b: 0.98,
        e_d: 0.992,
    };
    let r = robot(truth);
    let bias = 2e-4; // rad/s
    let mut runs = Vec::new();
    let mut enc = Vec::new();
    for (side, d) in [
        (4.0, Direction::Cw),
        (4.0, Direction::Ccw),
        (2.0, Direction::Cw),
        (1.0, Direction::Ccw),
    ] {
        let path = polygon(4, side, d, true);
        let dur: f64 = path.iter().map(|s| r.motion.duration_s(s)).sum();
        let (_, phi) = commanded_totals(&path);
        let th = r.drive_noise_free(&path).theta;
        runs.push(HeadingRun::from_path(
            &path,
            &r.belief,
            th - phi + bias * dur,
            dur,
        ));
        let (sr, sl) = path.iter().fold((0.0, 0.0), |(a, b), s| {
            let (x, y) = wheel_rotations(s, &r.belief);
            (a + x, b + y)
        });
        enc.push(EncoderRun {
            sum_dphi_r: sr,
            sum_dphi_l: sl,
            dtheta_true_rad: th + bias * dur,
            duration_s: dur,
        });
    }
    let ls = least_squares(&runs, r.belief.wheelbase, true).unwrap();
    assert!((ls.factors.e_b - 0.98).abs() < 1e-9 && (ls.factors.e_d - 0.992).abs() < 1e-9);
    assert!((ls.gyro_bias_radps.unwrap() - bias).abs() < 1e-12);
    let e = from_encoder_sums(&enc, &r.belief, true).unwrap();
    assert!((e.factors.e_b - 0.98).abs() < 1e-9 && (e.factors.e_d - 0.992).abs() < 1e-9);
    assert!((e.c_r - r.truth.r_right / r.truth.wheelbase).abs() < 1e-12);
    // Without the bias column the bias leaks into E_d but not E_b (math.md §3.5) for equal
    // CW/CCW durations.
    let ls0 = least_squares(&runs[..2], r.belief.wheelbase, false).unwrap();
    assert!((ls0.factors.e_b - 0.98).abs() < 1e-9);
    assert!((ls0.factors.e_d - 0.992).abs() > 1e-4);
}

#[test]
fn degenerate_heading_inputs_are_errors() {
    let b = 0.385;
    let one = HeadingRun {
        straight_m: 16.0,
        turning_rad: TAU,
        heading_error_rad: 0.01,
        duration_s: 1.0,
        travel_r_m: 17.0,
        travel_l_m: 17.0,
    };
    assert!(matches!(
        least_squares(&[one], b, false),
        Err(EstimateError::NotEnoughData(_))
    ));
    // Two CCW runs of the same shape cannot separate u and w.
    assert!(matches!(
        least_squares(&[one, one], b, false),
        Err(EstimateError::Degenerate(_))
    ));
    assert!(polygon_closed_form(f64::NAN, 0.0, 4, 4.0, TAU, b).is_err());
    assert!(polygon_closed_form(-20.0, 0.0, 4, 4.0, TAU, b).is_err());
    assert!(umbmark(&[], &[[0.0, 0.0]], 4.0, b).is_err());
    assert!(heading_uncertainty(&[one], b, None, 0.95).is_err());
}

#[test]
fn umbmark_shows_its_known_bias() {
    // math.md §2 table (E_b 0.975, E_d 0.992): E_b err (x, y, xy) and E_d err (xy).
    let table = [
        (0.5, -9.9e-4, 2.2e-3, 5.9e-4, 1.5e-4),
        (2.0, -2.2e-3, 4.9e-3, 1.35e-3, 2.2e-4),
        (4.0, -6.0e-3, 1.36e-2, 3.7e-3, 3.2e-4),
        (8.0, -2.1e-2, 4.9e-2, 1.3e-2, 7.1e-4),
    ];
    let r = robot(ErrorFactors {
        e_b: 0.975,
        e_d: 0.992,
    });
    for (side, ex, ey, exy, edxy) in table {
        let (cw, ccw) = square_errors(&r, side);
        let u = umbmark(&[[cw.x, cw.y]], &[[ccw.x, ccw.y]], side, 0.385).unwrap();
        let rel = |got: f64, want: f64| ((got - want) / want).abs();
        // The table has 2–3 significant digits.
        assert!(
            rel(u.x.e_b - 0.975, ex) < 0.06,
            "{side} x {}",
            u.x.e_b - 0.975
        );
        assert!(
            rel(u.y.e_b - 0.975, ey) < 0.06,
            "{side} y {}",
            u.y.e_b - 0.975
        );
        assert!(
            rel(u.xy.e_b - 0.975, exy) < 0.06,
            "{side} xy {}",
            u.xy.e_b - 0.975
        );
        assert!(
            rel(u.xy.e_d - 0.992, edxy) < 0.06,
            "{side} E_d xy {}",
            u.xy.e_d - 0.992
        );
    }
}

#[test]
fn exact_position_fit_recovers_factors() {
    for (eb, ed, side) in [(0.975, 0.992, 4.0), (1.02, 1.005, 1.0), (0.99, 0.995, 8.0)] {
        let r = robot(ErrorFactors { e_b: eb, e_d: ed });
        let (cw, ccw) = square_errors(&r, side);
        let fit = exact_position_fit(
            &[[cw.x, cw.y]],
            &[[ccw.x, ccw.y]],
            side,
            &r.belief,
            &r.motion,
        )
        .unwrap();
        assert!((fit.factors.e_b - eb).abs() < 1e-9, "{fit:?}");
        assert!((fit.factors.e_d - ed).abs() < 1e-9, "{fit:?}");
        assert!(fit.residual_rms_m < 1e-10);
    }
}

#[test]
fn canonical_error_rotates_and_mirrors() {
    // A CCW run recorded from a start pose (2, 1, 90°): the canonical error of the truth end
    // expressed in the start frame.
    let r = robot(ErrorFactors {
        e_b: 0.975,
        e_d: 0.992,
    });
    let path = polygon(4, 4.0, Direction::Ccw, true);
    let local = r.drive_noise_free(&path);
    let start = Pose2::new(2.0, 1.0, std::f64::consts::FRAC_PI_2);
    let end_true = start.compose(&local);
    let e = canonical_error(
        start,
        end_true,
        Pose2::new(-5.0, 3.0, 1.0),
        Pose2::new(-5.0, 3.0, 1.0),
        false,
    );
    assert!((e.x - local.x).abs() < 1e-12 && (e.y - local.y).abs() < 1e-12);
    assert!((e.theta - local.theta).abs() < 1e-12);
    // A left-handed recording frame: y and θ flipped.
    let mirror = |p: Pose2| Pose2::new(p.x, -p.y, -p.theta);
    let e2 = canonical_error(
        mirror(start),
        mirror(end_true),
        Pose2::ORIGIN,
        Pose2::ORIGIN,
        true,
    );
    assert!((e2.x - local.x).abs() < 1e-12 && (e2.y - local.y).abs() < 1e-12);
}

#[test]
fn analytic_heading_uncertainty_and_bootstrap() {
    // Known k: sd(1/E_b) = √(2σ²/n)/(2Φ) for n runs per direction (math.md §3.5).
    let (k, side, n, b) = (1e-6, 4.0, 5usize, 0.385);
    let mut runs = Vec::new();
    let belief = WheelParams::nominal(&Geometry::PAPER);
    for d in [Direction::Cw, Direction::Ccw] {
        for _ in 0..n {
            runs.push(HeadingRun::from_path(
                &polygon(4, side, d, true),
                &belief,
                d.sign() * 0.1,
                0.0,
            ));
        }
    }
    let u = heading_uncertainty(&runs, b, Some((k, k)), 0.95).unwrap();
    let sigma2 = 2.0 * k * (4.0 * side + TAU * b / 2.0) / (b * b);
    let sd_inv_eb = (2.0 * sigma2 / n as f64).sqrt() / (2.0 * TAU);
    let eb = u.e_b.estimate;
    assert!((u.e_b.sd - eb * eb * sd_inv_eb).abs() < 1e-12 * eb);
    assert!(u.corr.abs() < 1e-9);
    let sd_gamma = eb * b / (4.0 * 4.0 * side) * (2.0 * sigma2 / n as f64).sqrt();
    let gamma = ErrorFactors {
        e_b: eb,
        e_d: u.e_d.estimate,
    }
    .gamma();
    assert!((u.e_d.sd - 2.0 / (1.0 - gamma).powi(2) * sd_gamma).abs() < 1e-6 * u.e_d.sd);
    // Bootstrap over runs.
    let cw: Vec<[f64; 2]> = (0..5)
        .map(|i| [1.1 + 0.01 * i as f64, 0.7 - 0.01 * i as f64])
        .collect();
    let ccw: Vec<[f64; 2]> = (0..5).map(|i| [-0.33 + 0.005 * i as f64, 0.41]).collect();
    let draws = |reps| Resampling {
        reps,
        seed: 3,
        level: 0.95,
    };
    let (ieb, ied) = umbmark_bootstrap(&cw, &ccw, 4.0, b, &draws(500)).unwrap();
    assert!(ieb.sd > 0.0 && ieb.lo <= ieb.estimate && ieb.estimate <= ieb.hi);
    assert!(ied.sd > 0.0);
    assert!(umbmark_bootstrap(&cw[..1], &ccw, 4.0, b, &draws(10)).is_err());
}
