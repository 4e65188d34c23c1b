//! The calibrate report: JSON (machine-readable) and the human text on stdout, plus the
//! ros2_control parameter file.

use super::methods::MethodEstimate;
use super::pipeline::{Calibration, Method};
use crate::diagnosis::Diagnosis;
use crate::model::{Geometry, WheelParams};
use serde::Serialize;
use serde_json::{json, Value};
use std::fmt::Write as _;

/// Run rows for the report.
fn runs_json(c: &Calibration) -> Vec<Value> {
    c.segmentation
        .runs
        .iter()
        .zip(&c.measures)
        .enumerate()
        .map(|(i, (r, m))| {
            json!({
                "index": i,
                "kind": r.kind.label(),
                "sides": r.sides,
                "side_m": r.side_m,
                "protocol": r.protocol,
                "start_ns": r.start_ns,
                "end_ns": r.end_ns,
                "legs": r.legs,
                "hand_moves": r.hand_moves,
                "missing": r.missing,
                "reason": r.reason,
                "stop_poses": m.pieces.iter().map(|p| {
                    let f = |q: Option<crate::signals::truth::StopPose>| q.map(|q| json!({"x_m": q.pose.x, "y_m": q.pose.y, "theta_rad": q.pose.theta, "samples": q.samples}));
                    json!({"start": f(p.truth_start), "end": f(p.truth_end)})
                }).collect::<Vec<_>>(),
                "final_error": m.error().map(|e| json!({"x_m": e.x, "y_m": e.y, "theta_rad": e.theta})),
                "gyro_heading_error_rad": m.gyro_heading_error(),
                "duration_s": m.duration_s,
            })
        })
        .collect()
}

fn method_json(m: &Option<MethodEstimate>) -> Value {
    serde_json::to_value(m).unwrap_or(Value::Null)
}

/// Parameters for ros2_control's diff_drive_controller from the chosen estimate.
#[derive(Clone, Debug, Serialize)]
pub struct ControllerParams {
    pub method: Method,
    pub wheel_separation: f64,
    pub wheel_radius: f64,
    pub wheel_separation_multiplier: f64,
    pub left_wheel_radius_multiplier: f64,
    pub right_wheel_radius_multiplier: f64,
}

pub fn controller_params(
    c: &Calibration,
    method: Method,
    g: &Geometry,
) -> Option<ControllerParams> {
    let (params, e_s) = match method {
        Method::Heading => (
            c.heading.as_ref()?.params,
            c.scale.as_ref().map_or(1.0, |s| s.e_s),
        ),
        Method::Umbmark => (
            c.umbmark.as_ref()?.params,
            c.scale.as_ref().map_or(1.0, |s| s.e_s),
        ),
        // Absolute radii and wheelbase: no separate distance scale.
        Method::Trajectory => (c.trajectory.as_ref()?.wheels(), 1.0),
    };
    let (ws, l, r) = params.multipliers(g);
    // The distance scale E_s (straight legs against ground truth) corrects the radius; the
    // wheelbase scales with it, since E_b is measured from headings at the radius used.
    Some(ControllerParams {
        method,
        wheel_separation: g.wheelbase_m * e_s,
        wheel_radius: g.wheel_diameter_m / 2.0 * e_s,
        wheel_separation_multiplier: ws,
        left_wheel_radius_multiplier: l,
        right_wheel_radius_multiplier: r,
    })
}

/// YAML for diff_drive_controller (ROS 2; with `ros1`, the ROS 1 keys as a second document).
pub fn ros2_control_yaml(p: &ControllerParams, controller: &str, ros1: bool) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# odocal calibration ({} method). Multipliers are relative to the nominal",
        match p.method {
            Method::Heading => "heading",
            Method::Umbmark => "UMBmark",
            Method::Trajectory => "trajectory",
        }
    );
    if p.method == Method::Trajectory {
        let _ = writeln!(s, "# wheel_separation and wheel_radius below; absolute radii and wheelbase from driving against a pose reference.");
    } else {
        let _ = writeln!(
            s,
            "# wheel_separation and wheel_radius below. wheel_radius and wheel_separation carry the"
        );
        let _ = writeln!(s, "# distance scale E_s measured on straight legs against ground truth (1 when not measured).");
    }
    let keys = |s: &mut String, indent: &str| {
        let _ = writeln!(s, "{indent}wheel_separation: {}", p.wheel_separation);
        let _ = writeln!(s, "{indent}wheel_radius: {}", p.wheel_radius);
        for (k, v) in [
            ("wheel_separation_multiplier", p.wheel_separation_multiplier),
            (
                "left_wheel_radius_multiplier",
                p.left_wheel_radius_multiplier,
            ),
            (
                "right_wheel_radius_multiplier",
                p.right_wheel_radius_multiplier,
            ),
        ] {
            let _ = writeln!(s, "{indent}{k}: {v:.6}");
        }
    };
    let _ = writeln!(s, "{controller}:\n  ros__parameters:");
    keys(&mut s, "    ");
    if ros1 {
        let _ = writeln!(
            s,
            "---\n# ROS 1 diff_drive_controller (ros_controllers)\n{controller}:"
        );
        keys(&mut s, "  ");
    }
    s
}

/// The JSON report.
pub fn json_report(
    c: &Calibration,
    recordings: &[String],
    notes: &[String],
    extra_warnings: &[Diagnosis],
    params: Option<&ControllerParams>,
    belief: &WheelParams,
) -> Value {
    let warnings: Vec<&Diagnosis> = extra_warnings.iter().chain(&c.warnings).collect();
    json!({
        "recordings": recordings,
        "belief": belief,
        "notes": notes,
        "runs": runs_json(c),
        "gyro_bias": c.gyro_bias,
        "gyro_scale": c.gyro_scale,
        "nonsystematic": c.nonsystematic,
        "scale": c.scale,
        "methods": {
            "umbmark": method_json(&c.umbmark),
            "heading": method_json(&c.heading),
            "trajectory": serde_json::to_value(&c.trajectory).unwrap_or(Value::Null),
        },
        "agreement": c.agreement,
        "verification": c.verification,
        "verification_wheels": c.verification_wheels,
        "comparisons": c.comparisons,
        "track": c.track,
        "parameters": params,
        "warnings": warnings,
    })
}

fn fmt_ci(v: [f64; 2], digits: usize) -> String {
    if v[0].is_finite() && v[1].is_finite() {
        format!("[{:.*}, {:.*}]", digits, v[0], digits, v[1])
    } else {
        "(n/a)".into()
    }
}

/// The human report.
pub fn text_report(
    c: &Calibration,
    recordings: &[String],
    notes: &[String],
    extra_warnings: &[Diagnosis],
    params: Option<&ControllerParams>,
) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "odocal calibrate: {}", recordings.join(", "));
    for n in notes {
        let _ = writeln!(s, "  {n}");
    }
    runs_text(&mut s, c);
    gyro_text(&mut s, c);
    nonsystematic_text(&mut s, c);
    systematic_text(&mut s, c);
    trajectory_text(&mut s, c);
    verification_text(&mut s, c);
    track_text(&mut s, c);
    params_text(&mut s, params);
    warnings_text(&mut s, extra_warnings.iter().chain(&c.warnings).collect());
    s
}

/// The runs found and their final errors.
fn runs_text(s: &mut String, c: &Calibration) {
    let seg = &c.segmentation;
    let count = |k: &str| seg.runs.iter().filter(|r| r.kind.label() == k).count();
    let _ = writeln!(
        s,
        "\nRuns found: {} ({} back-and-forth, {} straight, {} CW squares, {} CCW squares, {} other polygons, {} partial, {} other)",
        seg.runs.len(),
        count("back_and_forth"),
        count("straight"),
        count("square_cw"),
        count("square_ccw"),
        count("polygon_cw") + count("polygon_ccw"),
        count("partial"),
        count("other")
    );
    let _ = writeln!(
        s,
        "  {:>3}  {:<15} {:>7} {:>9} {:>9} {:>9} {:>10}",
        "#", "kind", "size m", "start s", "err x m", "err y m", "err θ °"
    );
    let t0 = seg.runs.first().map(|r| r.start_ns).unwrap_or(0);
    for (i, (r, m)) in seg.runs.iter().zip(&c.measures).enumerate() {
        let e = m.error();
        let _ = writeln!(
            s,
            "  {:>3}  {:<15} {:>7} {:>9.1} {:>9} {:>9} {:>10}",
            i,
            r.kind.label(),
            r.side_m.map(|v| format!("{v:.3}")).unwrap_or_default(),
            (r.start_ns - t0) as f64 * 1e-9,
            e.map(|e| format!("{:.4}", e.x))
                .unwrap_or_else(|| "-".into()),
            e.map(|e| format!("{:.4}", e.y))
                .unwrap_or_else(|| "-".into()),
            e.map(|e| format!("{:.3}", e.theta.to_degrees()))
                .unwrap_or_else(|| "-".into()),
        );
    }
}

/// The gyro's bias and scale error.
fn gyro_text(s: &mut String, c: &Calibration) {
    if let Some(b) = &c.gyro_bias {
        let _ = writeln!(
            s,
            "\nGyro bias: {:.3e} rad/s ± {:.1e} (pooled over {} standstill windows, {} samples; removed)",
            b.bias, b.std_error, b.windows_used, b.samples
        );
    }
    if let Some(g) = &c.gyro_scale {
        let _ = writeln!(
            s,
            "Gyro scale error: {:+.3} % (95 % CI [{:+.3}, {:+.3}] %, {} turns against the ground truth; {})",
            100.0 * g.scale_error,
            100.0 * g.ci95[0],
            100.0 * g.ci95[1],
            g.turns_used,
            if g.applied { "corrected" } else { "not significant, not corrected" }
        );
    }
}

/// k_r, k_l with their intervals and identifiability.
fn nonsystematic_text(s: &mut String, c: &Calibration) {
    let _ = writeln!(
        s,
        "\nNon-systematic constants (k in m: variance m² per m of wheel travel)"
    );
    match &c.nonsystematic {
        Some(n) => {
            if n.source == "straight_legs" {
                let _ = writeln!(
                    s,
                    "  from {} straight legs with ground truth at both ends ({} runs, mean {:.2} m)",
                    n.legs_used, n.runs_used, n.line_m
                );
            } else {
                let _ = writeln!(
                    s,
                    "  from {} back-and-forth runs ({:?}, {:.2} m line)",
                    n.runs_used,
                    n.protocol.expect("runs have a protocol"),
                    n.line_m
                );
            }
            let _ = writeln!(
                s,
                "  k_r = {:.3e}  95 % CI {}   (√k_r = {:.5} m^½)",
                n.k_r,
                fmt_ci_e(n.k_r_ci95),
                n.k_r.max(0.0).sqrt()
            );
            let _ = writeln!(
                s,
                "  k_l = {:.3e}  95 % CI {}   (√k_l = {:.5} m^½)",
                n.k_l,
                fmt_ci_e(n.k_l_ci95),
                n.k_l.max(0.0).sqrt()
            );
            let how = match &n.detail {
                crate::estimate::nonsys::KEstimate::Separate { method, .. } => method,
                crate::estimate::nonsys::KEstimate::NotSeparatelyIdentifiable {
                    reason, ..
                } => reason,
            };
            if let Some(i) = how.find("APPROXIMATE") {
                let end = how[i..].find(". ").map_or(how.len(), |e| i + e);
                let _ = writeln!(s, "  k intervals {}", &how[i..end]);
            }
            if !n.separately_identifiable {
                let _ = writeln!(s, "  k_r and k_l are not separately identifiable from these data: k_r = k_l assumed for the estimates, each interval is the profile likelihood's over every split (stop at the far end of each line, or drive back in reverse, to separate them)");
            }
            if let Some(id) = &n.identifiability {
                let _ = writeln!(
                    s,
                    "  identifiability of k_r − k_l: sd(k_r)/k_r {:.2}, sd(k_l)/k_l {:.2}, corr(k̂_r, k̂_l) {:.3}",
                    id.rel_sd_k_r, id.rel_sd_k_l, id.corr
                );
            }
        }
        None => {
            let _ = writeln!(s, "  not estimated (see warnings)");
        }
    }
}

/// E_b, E_d of UMBmark and the heading method, and E_s.
fn systematic_text(s: &mut String, c: &Calibration) {
    let _ = writeln!(
        s,
        "\nSystematic errors (relative to the geometry used while recording)"
    );
    let _ = writeln!(
        s,
        "  {:<8} {:>9} {:>22} {:>9} {:>22} {:>5}",
        "method", "E_b", "95 % CI", "E_d", "95 % CI", "runs"
    );
    for (name, m) in [("UMBmark", &c.umbmark), ("heading", &c.heading)] {
        match m {
            Some(m) => {
                let _ = writeln!(
                    s,
                    "  {:<8} {:>9.5} {:>22} {:>9.5} {:>22} {:>5}",
                    name,
                    m.e_b,
                    fmt_ci(m.e_b_ci95, 5),
                    m.e_d,
                    fmt_ci(m.e_d_ci95, 5),
                    m.runs_used
                );
            }
            None => {
                let _ = writeln!(s, "  {name:<8} not estimated (see warnings)");
            }
        }
    }
    match &c.scale {
        Some(sc) => {
            let _ = writeln!(
                s,
                "  {:<8} {:>9.5} {:>22}  (distance scale E_s = true mean wheel radius / used; {} straight legs)",
                "E_s",
                sc.e_s,
                fmt_ci(sc.e_s_ci95, 5),
                sc.legs_used
            );
            let _ = writeln!(s, "  E_s interval: {}", sc.uncertainty);
        }
        None => {
            let _ = writeln!(
                s,
                "  E_s      not estimated (needs straight legs with ground truth at both ends)"
            );
        }
    }
    for (name, m) in [("UMBmark", &c.umbmark), ("heading", &c.heading)] {
        if let Some(m) = m {
            let _ = writeln!(s, "  {name} intervals: {}", m.uncertainty);
        }
    }
}

/// The replays and the t-tests between methods.
fn verification_text(s: &mut String, c: &Calibration) {
    if !c.verification.is_empty() {
        let _ = writeln!(s, "\nVerification: final position error per run when replayed with each parameter set [m]");
        if let Some(w) = &c.verification_wheels {
            let _ = writeln!(
                s,
                "  (nominal: the belief; UMBmark, heading: the corrected wheels times E_s = {:.6}, as diff_drive_controller drives the --ros2-control file)",
                w.e_s_applied
            );
        }
        let _ = writeln!(
            s,
            "  {:<26} {:>9} {:>9} {:>9} {:>10}",
            "run", "nominal", "UMBmark", "heading", "in-sample"
        );
        let f = |v: Option<f64>| v.map(|v| format!("{v:.4}")).unwrap_or_else(|| "-".into());
        for r in &c.verification {
            let _ = writeln!(
                s,
                "  {:<26} {:>9.4} {:>9} {:>9} {:>10}",
                r.label,
                r.nominal_m,
                f(r.umbmark_m),
                f(r.heading_m),
                if r.used_for_calibration { "yes" } else { "no" }
            );
        }
        for cmp in &c.comparisons {
            let row = cmp.test.reported_row();
            let _ = writeln!(
                s,
                "  t-test {} vs {} ({} runs{}): means {:.4} vs {:.4} m, t = {:.3}, df = {:.1}, p = {:.3e}",
                cmp.a,
                cmp.b,
                cmp.runs,
                if cmp.in_sample { ", in-sample" } else { "" },
                cmp.mean_a_m,
                cmp.mean_b_m,
                row.t,
                row.df,
                row.p
            );
        }
    }
}

/// Track advice.
fn track_text(s: &mut String, c: &Calibration) {
    if let Some(t) = &c.track {
        let _ = writeln!(
            s,
            "\nTrack design from these constants (per straight leg, paper §3.4)"
        );
        let _ = writeln!(
            s,
            "  {:>7} {:>10} {:>10} {:>9}",
            "side m", "sys °", "1σ °", "ratio"
        );
        for l in &t.legs {
            let _ = writeln!(
                s,
                "  {:>7.1} {:>10.3} {:>10.3} {:>9.3}",
                l.side_m, l.systematic_deg, l.nonsystematic_sd_deg, l.relative_size
            );
        }
        if let Some(l) = t.side_for_90_percent_m {
            let _ = writeln!(s, "  relative size ≥ 0.9 from a side of {l:.2} m (run `odocal design` for the Monte Carlo)");
        }
    }
}

/// The diff_drive_controller multipliers written.
fn params_text(s: &mut String, params: Option<&ControllerParams>) {
    if let Some(p) = params {
        let _ = writeln!(
            s,
            "\ndiff_drive_controller ({:?}): wheel_separation_multiplier {:.6}, left_wheel_radius_multiplier {:.6}, right_wheel_radius_multiplier {:.6}",
            p.method, p.wheel_separation_multiplier, p.left_wheel_radius_multiplier, p.right_wheel_radius_multiplier
        );
    }
}

/// The diagnoses, the recording's first.
fn warnings_text(s: &mut String, warnings: Vec<&Diagnosis>) {
    if !warnings.is_empty() {
        let _ = writeln!(s, "\nWarnings (code: docs/diagnoses.md)");
        for w in warnings {
            let _ = writeln!(
                s,
                "  - {:<7} {}: {}",
                w.severity.as_str(),
                w.code,
                w.message
            );
        }
    }
}

/// The trajectory method's section and the agreement statement.
fn trajectory_text(s: &mut String, c: &Calibration) {
    let Some(t) = &c.trajectory else {
        return;
    };
    let _ = writeln!(
        s,
        "\nTrajectory method (odometry and sensor pose against a moving reference; {})",
        t.source
    );
    let _ = writeln!(
        s,
        "  intervals used {}, rejected as outliers {}",
        t.intervals_used, t.intervals_rejected
    );
    let rows = [
        ("r_left", t.r_left_m, t.ci95.r_left_m, "m", 1.0, 6),
        ("r_right", t.r_right_m, t.ci95.r_right_m, "m", 1.0, 6),
        ("wheelbase", t.wheelbase_m, t.ci95.wheelbase_m, "m", 1.0, 5),
        ("sensor x", t.sensor_x_m, t.ci95.sensor_x_m, "m", 1.0, 4),
        ("sensor y", t.sensor_y_m, t.ci95.sensor_y_m, "m", 1.0, 4),
        (
            "sensor θ",
            t.sensor_theta_rad,
            t.ci95.sensor_theta_rad,
            "°",
            180.0 / std::f64::consts::PI,
            3,
        ),
    ];
    for (name, v, ci, unit, k, d) in rows {
        let _ = writeln!(
            s,
            "  {:<10} {:>10.*} {unit:<2} 95 % CI {}",
            name,
            d,
            v * k,
            fmt_ci([ci[0] * k, ci[1] * k], d)
        );
    }
    let _ = writeln!(
        s,
        "  relative to the nominal geometry: E_b {:.5} {}, E_d {:.5} {}",
        t.e_b,
        fmt_ci(t.e_b_ci95, 5),
        t.e_d,
        fmt_ci(t.e_d_ci95, 5)
    );
    if !c.agreement.is_empty() {
        let all = c.agreement.iter().all(|a| a.agree);
        let _ = writeln!(
            s,
            "  agreement of the methods (difference within its 95 % limit): {}",
            if all { "all agree" } else { "DISAGREE" }
        );
        for a in &c.agreement {
            let _ = writeln!(
                s,
                "    {} vs {} {}: difference {:+.5}, limit ±{:.5}: {}",
                a.a,
                a.b,
                a.quantity,
                a.difference,
                a.limit,
                if a.agree { "agree" } else { "disagree" }
            );
        }
    }
}

fn fmt_ci_e(v: [f64; 2]) -> String {
    if v[0].is_finite() && v[1].is_finite() {
        format!("[{:.3e}, {:.3e}]", v[0], v[1])
    } else {
        "(n/a)".into()
    }
}
