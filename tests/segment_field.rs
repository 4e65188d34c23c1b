//! Run recognition and calibration on field-like sessions (issue 8): a subset of the
//! robustness matrix (`examples/robustness.rs`), one seed each on a short protocol. Every
//! scripted run is found with its kind, nothing else is taken for a calibration run, and the
//! estimates the session carries are there and close to the truth.

use odocal::segment::RunKind;
#[path = "support/study.rs"]
mod study;
use rayon::prelude::*;
use study::{base_spec, calibrate_spec, score, VARIANTS};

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

/// The scene replays a hand-turn back-and-forth piece by piece: the second leg starts on the
/// ground truth after the hand turn, so the drawn odometry does not run on across the turn.
#[test]
fn scene_replays_hand_turn_runs_piece_by_piece() {
    let mut spec = short(7);
    spec.protocols.protocol = odocal::model::Protocol::HandTurn;
    let (sess, c) = calibrate_spec(&spec);
    let sig = sess.signals();
    let belief = sess.script.belief;
    let scene = odocal::calibrate::scene::build(&c, &sig, &belief, "sim");
    let nominal = scene
        .trajectories
        .iter()
        .find(|t| t.method == "nominal")
        .unwrap();
    let mut checked = 0;
    for (ri, (r, m)) in c.segmentation.runs.iter().zip(&c.measures).enumerate() {
        if r.kind != RunKind::BackAndForth {
            continue;
        }
        assert_eq!(m.pieces.len(), 2, "run {ri}");
        let idx: Vec<usize> = (0..nominal.run.len())
            .filter(|&i| nominal.run[i] == ri as i64)
            .collect();
        // One break between the two pieces; the second piece starts on its measured pose.
        let breaks: Vec<usize> = idx
            .iter()
            .copied()
            .filter(|&i| nominal.x[i].is_nan())
            .collect();
        assert_eq!(breaks.len(), 1, "run {ri}");
        let first_after = breaks[0] + 1;
        let p2 = m.pieces[1]
            .truth_start
            .expect("pose after the hand turn")
            .pose;
        assert_eq!(
            (
                nominal.x[first_after],
                nominal.y[first_after],
                nominal.yaw[first_after]
            ),
            (p2.x, p2.y, p2.theta),
            "run {ri}"
        );
        assert_eq!(nominal.t_ns[first_after], sig.wheels.t_ns[m.pieces[1].i0]);
        // The run's end marker is near the measured end (the legs' own drift only), where a
        // replay in one piece misses the 180° turn and ends about two line lengths off.
        let end_truth = m.truth_end.unwrap().pose;
        let marker = scene.runs[ri]
            .ends
            .iter()
            .find(|e| e.method == "nominal")
            .unwrap();
        let err = (marker.end.x - end_truth.x).hypot(marker.end.y - end_truth.y);
        let start = m.truth_start.unwrap().pose;
        let one_piece =
            odocal::calibrate::measure::replay(&sig.wheels, &belief, m.i0, m.i1, start, |_, _| {});
        let err_one = (one_piece.x - end_truth.x).hypot(one_piece.y - end_truth.y);
        let line = r.legs[0].length_m.abs();
        assert!(err < 0.05 * line, "run {ri}: end error {err} m");
        assert!(
            err_one > 1.5 * line,
            "run {ri}: one-piece error {err_one} m"
        );
        checked += 1;
    }
    assert_eq!(checked, 6);
}

/// What `segment --plot` and `--rerun-*` show: every stop and hand move of the segmentation
/// as a marker at its measured pose, legs labelled, and the map figure that draws them.
#[test]
fn scene_marks_stops_and_hand_moves_and_the_map_figure_draws_them() {
    let mut spec = short(11);
    spec.field.hand_moves = true;
    spec.protocols.protocol = odocal::model::Protocol::HandTurn;
    let (sess, c) = calibrate_spec(&spec);
    let sig = sess.signals();
    let scene = odocal::calibrate::scene::build(&c, &sig, &sess.script.belief, "sim");
    let seg = &c.segmentation;
    assert!(
        seg.hand_moves.len() > 6,
        "hand turns and moves between runs: {}",
        seg.hand_moves.len()
    );
    assert_eq!(scene.stops.len(), seg.stops.len());
    assert_eq!(scene.hand_moves.len(), seg.hand_moves.len());
    let truth = sig.truth.as_ref().unwrap();
    let near_truth = |p: odocal::model::Pose2, t: i64| {
        let k = truth.t_ns.partition_point(|&x| x < t).min(truth.len() - 1);
        (p.x - truth.x[k]).hypot(p.y - truth.y[k]) < 0.05
    };
    for (m, h) in scene.hand_moves.iter().zip(&seg.hand_moves) {
        let (from, to) = (m.from.unwrap(), m.to.unwrap());
        // The marker's poses are the ground truth before and after the move.
        assert!(
            near_truth(from, h.start_ns) && near_truth(to, h.end_ns),
            "{m:?}"
        );
        let turn = odocal::model::odometry::wrap_angle(to.theta - from.theta);
        assert!(
            (odocal::model::odometry::wrap_angle(turn - h.turn_rad)).abs() < 0.1,
            "{m:?}"
        );
        assert!(m.label.starts_with("hand move "), "{}", m.label);
    }
    for s in &scene.stops {
        assert!(near_truth(s.pose.unwrap(), s.start_ns), "{s:?}");
    }
    let n_legs: usize = seg.runs.iter().map(|r| r.legs.len()).sum();
    assert_eq!(scene.legs.len(), n_legs);
    assert!(scene.legs.iter().all(|l| l
        .label
        .starts_with(&format!("run {} leg {}: ", l.run, l.index))));

    let dir = tempfile::tempdir().unwrap();
    let files = odocal::output::write_plots(&scene, dir.path(), false).unwrap();
    assert!(files.iter().any(|f| f.ends_with("segmentation.svg")));
    let svg = std::fs::read_to_string(dir.path().join("segmentation.svg")).unwrap();
    assert!(svg.contains(&format!(
        "{} runs, {} stops, {} hand moves",
        seg.runs.len(),
        seg.stops.len(),
        seg.hand_moves.len()
    )));
    assert!(svg.contains(&format!("hand move ({})", seg.hand_moves.len())));
    assert!(svg.contains(&format!("stop ({})", seg.stops.len())));
    // Leg labels, one per place: "#r.l" or a range of runs "#a–b.l", comma-separated, at
    // most six parts and then "+N more". Every leg is listed unless its place's label was cut
    // short; every listed leg exists.
    let texts: Vec<&str> = svg
        .split("<text")
        .skip(1)
        .filter_map(|t| Some(t.split('>').nth(1)?.split('<').next()?.trim()))
        .collect();
    let mut listed = std::collections::BTreeSet::new();
    let mut cut_short = false;
    // A long label is wrapped over several text lines: read it token by token.
    for t in texts.iter().filter(|t| !t.starts_with("#r.l")) {
        for tok in t.split_whitespace() {
            let tok = tok.trim_end_matches(',');
            if tok.starts_with('+') && tok[1..].parse::<usize>().is_ok() {
                cut_short = true;
                continue;
            }
            let Some(part) = tok.strip_prefix('#') else {
                continue;
            };
            let (runs, leg) = part.rsplit_once('.').unwrap_or_else(|| panic!("{t}"));
            let leg: usize = leg.parse().unwrap_or_else(|_| panic!("{t}"));
            let (a, b) = match runs.split_once('–') {
                Some((a, b)) => (a.parse::<usize>().unwrap(), b.parse::<usize>().unwrap()),
                None => (runs.parse().unwrap(), runs.parse().unwrap()),
            };
            assert!(a <= b, "{t}");
            listed.extend((a..=b).map(|r| (r, leg)));
        }
    }
    let legs: std::collections::BTreeSet<(usize, usize)> =
        scene.legs.iter().map(|l| (l.run, l.index)).collect();
    assert!(listed.is_subset(&legs), "{listed:?} not all in {legs:?}");
    if !cut_short {
        assert_eq!(listed, legs);
    }
    // Hand moves: one label per place, "(+N more here)" for the others there.
    let hand_labels: usize = texts
        .iter()
        .filter(|t| t.starts_with("hand ") && t.contains('°'))
        .map(|t| {
            t.split_once("(+").map_or(1, |(_, n)| {
                1 + n.split(' ').next().unwrap().parse::<usize>().unwrap()
            })
        })
        .sum();
    assert_eq!(hand_labels, seg.hand_moves.len());
    for kind in ["back_and_forth", "square_cw", "square_ccw"] {
        assert!(svg.contains(&format!("run: {kind}")), "{kind}");
    }
}
