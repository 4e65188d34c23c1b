//! The calibrate report: JSON (machine-readable) and the human text on stdout, plus the
//! ros2_control parameter file.

use super::choice::{choose, Choice, Selection};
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
    /// Chosen by the rule (`automatic`) or by `--method` (`forced`).
    pub selection: Selection,
    /// Which method and why ([`super::choice`]).
    pub why: String,
    pub wheel_separation: f64,
    pub wheel_radius: f64,
    pub wheel_separation_multiplier: f64,
    pub left_wheel_radius_multiplier: f64,
    pub right_wheel_radius_multiplier: f64,
    /// diff_drive_controller's covariance diagonals from k_r, k_l (None without k or
    /// without driving to take the typical speed from).
    pub covariance: Option<ControllerCovariance>,
}

/// `pose_covariance_diagonal` and `twist_covariance_diagonal` for diff_drive_controller from
/// the floor noise k_r, k_l (paper eq. 10) at the robot's typical speed and turn rate.
#[derive(Clone, Debug, Serialize)]
pub struct ControllerCovariance {
    /// x, y, z, roll, pitch, yaw: the pose's growth over `horizon_s` of driving.
    pub pose_covariance_diagonal: [f64; 6],
    /// vx, vy, vz, wx, wy, wz: velocities from one `publish_period_s` of wheel increments.
    pub twist_covariance_diagonal: [f64; 6],
    pub k_r: f64,
    pub k_l: f64,
    /// Where k came from: "straight_legs", "back_and_forth_runs" or "gyro_residuals".
    pub k_source: &'static str,
    /// Typical (median) speed and turn rate while driving, from the recording.
    pub speed_mps: f64,
    pub turn_rate_radps: f64,
    pub wheelbase_m: f64,
    pub publish_period_s: f64,
    pub horizon_s: f64,
    pub assumptions: String,
}

/// The controller's default publish rate (ROS 1 diff_drive_controller `publish_rate`), Hz.
pub const PUBLISH_RATE_HZ: f64 = 50.0;
/// Horizon of the pose covariance, s.
pub const POSE_HORIZON_S: f64 = 1.0;
/// Variance given to what wheel odometry does not measure (z, roll, pitch and their rates),
/// as robot vendors' controller configs do.
pub const UNMEASURED_VARIANCE: f64 = 1e6;

/// The covariances from k_r, k_l at speed v and turn rate ω over the wheelbase b: the wheels
/// travel |v ± ωb/2| per second with variance k per metre (eq. 10). Over one publish period
/// dt the velocity estimates have var(vx) = (k_r|v_R| + k_l|v_L|)/(4 dt) and
/// var(wz) = (k_r|v_R| + k_l|v_L|)/(b² dt); over the horizon H the pose has the straight-line
/// closed forms (math.md §4.2) var(x) = K H/4, var(yaw) = K H/b², var(y) = K H·(vH)²/(3b²)
/// with K = k_r|v_R| + k_l|v_L|.
pub fn controller_covariance(
    k_r: f64,
    k_l: f64,
    k_source: &'static str,
    speed_mps: f64,
    turn_rate_radps: f64,
    wheelbase_m: f64,
) -> Option<ControllerCovariance> {
    let ok = |v: f64| v.is_finite() && v >= 0.0;
    if !(ok(k_r) && ok(k_l) && ok(speed_mps) && ok(turn_rate_radps) && wheelbase_m > 0.0) {
        return None;
    }
    let (dt, h, b) = (1.0 / PUBLISH_RATE_HZ, POSE_HORIZON_S, wheelbase_m);
    let v_r = (speed_mps + 0.5 * turn_rate_radps * b).abs();
    let v_l = (speed_mps - 0.5 * turn_rate_radps * b).abs();
    let rate = k_r * v_r + k_l * v_l;
    let vx = rate / (4.0 * dt);
    let wz = rate / (b * b * dt);
    let x = rate * h / 4.0;
    let yaw = rate * h / (b * b);
    let y = rate * h * (speed_mps * h).powi(2) / (3.0 * b * b);
    let u = UNMEASURED_VARIANCE;
    Some(ControllerCovariance {
        pose_covariance_diagonal: [x, y, u, u, u, yaw],
        twist_covariance_diagonal: [vx, vx, u, u, u, wz],
        k_r,
        k_l,
        k_source,
        speed_mps,
        turn_rate_radps,
        wheelbase_m,
        publish_period_s: dt,
        horizon_s: h,
        assumptions: format!(
            "floor noise only (eq. 10: wheel travel variance k per metre, k_r = {k_r:.2e}, k_l = {k_l:.2e} m from {k_source}); typical driving {speed_mps:.2} m/s and {turn_rate_radps:.2} rad/s (medians of the recording); twist from one publish period of {dt} s of wheel increments ({PUBLISH_RATE_HZ} Hz, the controller's default publish_rate; scale by 50/your rate); pose: growth over {h} s of such driving (the odometry's covariance grows without bound, so a constant can only describe a horizon: robot_localization in differential mode uses it over its own update period); vy given the vx variance (the no-sideslip constraint makes it 0, but slip is not); z, roll, pitch and their rates are not measured by wheel odometry ({u:e}); systematic errors (E_b, E_d, E_s) are assumed calibrated away"
        ),
    })
}

/// The parameters and the choice behind them: the method `forced` (by `--method`) or the
/// one the rule of [`super::choice`] picks, with the recording's diagnoses `extra`.
#[derive(Clone, Debug)]
pub struct Parameters {
    pub choice: Choice,
    /// None when the chosen method gave no estimate or no method is usable.
    pub controller: Option<ControllerParams>,
}

/// [`Parameters`] of an analysis: the choice, then that method's controller parameters.
pub fn parameters(
    c: &Calibration,
    extra: &[Diagnosis],
    forced: Option<Method>,
    g: &Geometry,
) -> Parameters {
    let choice = choose(c, extra, forced);
    let controller = choice
        .method
        .and_then(|m| controller_params(c, m, g))
        .map(|mut p| {
            p.selection = choice.selection;
            p.why = choice.why.clone();
            p
        });
    Parameters { choice, controller }
}

/// The controller parameters from `method`'s estimate (None when it has none), as if forced.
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
        Method::Gyro => {
            let gy = c.gyro.as_ref()?;
            (gy.params, gy.e_s_assumed)
        }
    };
    let covariance = c.gyro.as_ref().and_then(|gy| {
        let (k_r, k_l, src) = match &c.nonsystematic {
            Some(n) => (n.k_r, n.k_l, n.source),
            None => {
                let k = gy.residual_check.k_equal_m;
                (k, k, "gyro_residuals")
            }
        };
        controller_covariance(
            k_r,
            k_l,
            src,
            gy.driving.speed_mps,
            gy.driving.turn_rate_radps,
            params.wheelbase * e_s,
        )
    });
    let (ws, l, r) = params.multipliers(g);
    // The distance scale E_s (straight legs against ground truth) corrects the radius; the
    // wheelbase scales with it, since E_b is measured from headings at the radius used.
    Some(ControllerParams {
        method,
        selection: Selection::Forced,
        why: format!("the {} method, forced", method.name()),
        wheel_separation: g.wheelbase_m * e_s,
        wheel_radius: g.wheel_diameter_m / 2.0 * e_s,
        wheel_separation_multiplier: ws,
        left_wheel_radius_multiplier: l,
        right_wheel_radius_multiplier: r,
        covariance,
    })
}

/// The parameter file's header: which method and why, and what the radius and separation
/// carry.
fn ros2_control_header(s: &mut String, method: Method, why: &str) {
    let _ = writeln!(
        s,
        "# odocal calibration ({} method). Multipliers are relative to the nominal",
        match method {
            Method::Heading => "heading",
            Method::Umbmark => "UMBmark",
            Method::Trajectory => "trajectory",
            Method::Gyro => "gyro",
        }
    );
    let _ = writeln!(s, "# (parameters from {why})");
    if method == Method::Trajectory {
        let _ = writeln!(s, "# wheel_separation and wheel_radius below; absolute radii and wheelbase from driving against a pose reference.");
    } else if method == Method::Gyro {
        let _ = writeln!(s, "# wheel_separation and wheel_radius below, from the gyro against the wheels over ordinary driving.");
        let _ = writeln!(s, "# The gyro sees E_b/E_s: wheel_radius and wheel_separation carry E_s from straight legs against");
        let _ = writeln!(s, "# ground truth when measured (else 1), and a gyro scale-factor error enters the separation one to one.");
    } else {
        let _ = writeln!(
            s,
            "# wheel_separation and wheel_radius below. wheel_radius and wheel_separation carry the"
        );
        let _ = writeln!(s, "# distance scale E_s measured on straight legs against ground truth (1 when not measured).");
    }
}

/// The controller's keys at `indent`: separation, radius, the multipliers and, when known,
/// the covariance diagonals.
fn ros2_control_keys(s: &mut String, p: &ControllerParams, indent: &str) {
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
    if let Some(c) = &p.covariance {
        let list = |v: &[f64; 6]| {
            v.iter()
                .map(|x| format!("{x:e}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let _ = writeln!(
            s,
            "{indent}pose_covariance_diagonal: [{}]",
            list(&c.pose_covariance_diagonal)
        );
        let _ = writeln!(
            s,
            "{indent}twist_covariance_diagonal: [{}]",
            list(&c.twist_covariance_diagonal)
        );
    }
}

/// YAML for diff_drive_controller (ROS 2; with `ros1`, the ROS 1 keys as a second document).
pub fn ros2_control_yaml(p: &ControllerParams, controller: &str, ros1: bool) -> String {
    let mut s = String::new();
    ros2_control_header(&mut s, p.method, &p.why);
    if let Some(c) = &p.covariance {
        let _ = writeln!(
            s,
            "# pose_covariance_diagonal / twist_covariance_diagonal: {}",
            c.assumptions
        );
    }
    let _ = writeln!(s, "{controller}:\n  ros__parameters:");
    ros2_control_keys(&mut s, p, "    ");
    if ros1 {
        let _ = writeln!(
            s,
            "---\n# ROS 1 diff_drive_controller (ros_controllers)\n{controller}:"
        );
        ros2_control_keys(&mut s, p, "  ");
    }
    s
}

/// The JSON report.
pub fn json_report(
    c: &Calibration,
    recordings: &[String],
    notes: &[String],
    extra_warnings: &[Diagnosis],
    params: Option<&Parameters>,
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
        "gps_scale": c.gps_scale,
        "methods": {
            "umbmark": method_json(&c.umbmark),
            "heading": method_json(&c.heading),
            "trajectory": serde_json::to_value(&c.trajectory).unwrap_or(Value::Null),
            "gyro": serde_json::to_value(&c.gyro).unwrap_or(Value::Null),
        },
        "slip": c.gyro.as_ref().and_then(|g| g.slip.as_ref()),
        "agreement": c.agreement,
        "verification": c.verification,
        "verification_wheels": c.verification_wheels,
        "comparisons": c.comparisons,
        "track": c.track,
        "parameters": params.and_then(|p| p.controller.as_ref()),
        "parameter_choice": params.map(|p| &p.choice),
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
    params: Option<&Parameters>,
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
    gyro_method_text(&mut s, c);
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
            if g.applied {
                "corrected"
            } else if g.scale_error.abs() > super::measurements::MAX_GYRO_SCALE_ERROR {
                "beyond ±5 %: not corrected, the gyro is at fault"
            } else {
                "not significant, not corrected"
            }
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
    if let Some(g) = &c.gyro {
        let _ = writeln!(
            s,
            "  {:<8} {:>9.5} {:>22} {:>9.5} {:>22} {:>5}  (E_b/E_s; intervals of driving, not runs)",
            "gyro",
            g.e_b,
            fmt_ci(g.e_b_ci95, 5),
            g.e_d,
            fmt_ci(g.e_d_ci95, 5),
            g.intervals_used
        );
    }
    scale_text(s, c);
    for (name, m) in [("UMBmark", &c.umbmark), ("heading", &c.heading)] {
        if let Some(m) = m {
            let _ = writeln!(s, "  {name} intervals: {}", m.uncertainty);
        }
    }
}

/// The distance scale's line in the systematic table (and its interval), or why none.
fn scale_text(s: &mut String, c: &Calibration) {
    match &c.scale {
        Some(sc) => {
            let from = match &sc.gps {
                Some(g) => format!(
                    "GPS {}: {} fixes over {:.0} s, {:.0} m of driving",
                    g.topic, g.fixes_used, g.span_s, g.travel_m
                ),
                None => format!("{} straight legs", sc.legs_used),
            };
            let _ = writeln!(
                s,
                "  {:<8} {:>9.5} {:>22}  (distance scale E_s = true mean wheel radius / used; {from})",
                "E_s",
                sc.e_s,
                fmt_ci(sc.e_s_ci95, 5),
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

/// Which method the parameters come from and why, then the diff_drive_controller
/// multipliers written (or why there are none).
fn params_text(s: &mut String, params: Option<&Parameters>) {
    let Some(pp) = params else {
        return;
    };
    let _ = writeln!(s, "\nParameters: {}", pp.choice.why);
    if let Some(p) = &pp.controller {
        let _ = writeln!(
            s,
            "diff_drive_controller ({} method): wheel_separation_multiplier {:.6}, left_wheel_radius_multiplier {:.6}, right_wheel_radius_multiplier {:.6}",
            p.method.name(), p.wheel_separation_multiplier, p.left_wheel_radius_multiplier, p.right_wheel_radius_multiplier
        );
        if let Some(cv) = &p.covariance {
            let list = |v: &[f64; 6]| {
                v.iter()
                    .map(|x| format!("{x:.2e}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            let _ = writeln!(
                s,
                "  pose_covariance_diagonal [{}]\n  twist_covariance_diagonal [{}]\n  ({})",
                list(&cv.pose_covariance_diagonal),
                list(&cv.twist_covariance_diagonal),
                cv.assumptions
            );
        }
    } else {
        let _ = writeln!(s, "  no diff_drive_controller parameters");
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
    } else if v[0].is_finite() && v[1] == f64::INFINITY {
        format!("[{:.3e}, unbounded]", v[0])
    } else {
        "(n/a)".into()
    }
}

/// The gyro method's section: estimate, residual check and, when it applies, the effective
/// wheelbase by turn rate.
fn gyro_method_text(s: &mut String, c: &Calibration) {
    let Some(g) = &c.gyro else {
        return;
    };
    let _ = writeln!(
        s,
        "\nGyro method (wheels against the gyro over {} intervals of driving, {} left out; no runs or ground truth needed)",
        g.intervals_used, g.intervals_rejected
    );
    if g.handling_excluded > 0 {
        let _ = writeln!(
            s,
            "  handled: {} stretch(es), {:.1} s in all, where the robot was turned, lifted or carried by hand (the gyro turning faster than the wheels allow) left out of the intervals",
            g.handling_excluded, g.handling_excluded_s
        );
    }
    let _ = writeln!(
        s,
        "  E_b {:.5} {}   E_d {:.5} {}   (E_b at E_s = {:.5})",
        g.e_b,
        fmt_ci(g.e_b_ci95, 5),
        g.e_d,
        fmt_ci(g.e_d_ci95, 5),
        g.e_s_assumed
    );
    let _ = writeln!(s, "  intervals: {}", g.uncertainty);
    let r = &g.residual_check;
    let _ = writeln!(
        s,
        "  residuals: {:.1} % beyond 1.96 sd (5 % expected), mean z² {:.2} (gyro-dominated) / {:.2} (floor-dominated); k = {:.2e} m (k_r = k_l) from the floor part; correlation gyro vs wheels {:.4}",
        100.0 * r.beyond_1_96,
        r.z2_gyro_dominated,
        r.z2_travel_dominated,
        r.k_equal_m,
        r.correlation
    );
    if let Some(sl) = &g.slip {
        let _ = writeln!(
            s,
            "  effective wheelbase by turn rate (the multiplier absorbs slip: {}):",
            sl.reasons.join(", ")
        );
        let _ = writeln!(
            s,
            "    {:>12} {:>12} {:>22} {:>9}",
            "rate rad/s", "wheelbase m", "95 % CI", "intervals"
        );
        for p in &sl.effective_wheelbase_by_turn_rate {
            let _ = writeln!(
                s,
                "    {:>12.3} {:>12.4} {:>22} {:>9}",
                p.turn_rate_radps,
                p.wheelbase_m,
                fmt_ci(p.ci95, 4),
                p.intervals
            );
        }
        let _ = writeln!(
            s,
            "    slope {:+.4} m per rad/s {}, p = {:.1e}; best single wheel_separation_multiplier {:.5}",
            sl.slope_m_per_radps,
            fmt_ci(sl.slope_ci95, 4),
            sl.p_value,
            sl.best_multiplier
        );
    }
}

#[cfg(test)]
mod tests {
    use super::fmt_ci_e;

    #[test]
    fn an_interval_the_data_do_not_bound_reads_unbounded() {
        assert_eq!(fmt_ci_e([1.5e-6, 4.25e-6]), "[1.500e-6, 4.250e-6]");
        assert_eq!(fmt_ci_e([0.0, f64::INFINITY]), "[0.000e0, unbounded]");
        assert_eq!(fmt_ci_e([f64::NAN, 1.0]), "(n/a)");
    }
}
