//! Covariance propagation of odometry (paper eqs. 9–10) and the closed forms of math.md §4.2.
//!
//! With P₀ = 0, eq. 9 is linear in (k_r, k_l): P = k_r·A_r + k_l·A_l, where A_r and A_l are
//! the propagations with unit constants. [`sensitivity`] returns (A_r, A_l) along a path.

use super::execute::Motion;
use super::odometry::odometry_step;
use super::path::{wheel_rotations, Segment};
use super::{Pose2, WheelParams};
use nalgebra::{Matrix2, Matrix3, Matrix3x2};

pub type Cov3 = Matrix3<f64>;

/// Jacobians F_t (w.r.t. the pose) and G_t (w.r.t. the wheel displacements) of eq. 8.
pub fn jacobians(p: &Pose2, ds_r: f64, ds_l: f64, b: f64) -> (Matrix3<f64>, Matrix3x2<f64>) {
    let ds = 0.5 * (ds_r + ds_l);
    let dth = (ds_r - ds_l) / b;
    let (s, c) = (p.theta + 0.5 * dth).sin_cos();
    let f = Matrix3::new(1.0, 0.0, -ds * s, 0.0, 1.0, ds * c, 0.0, 0.0, 1.0);
    let h = ds / (2.0 * b);
    let g = Matrix3x2::new(
        0.5 * c - h * s,
        0.5 * c + h * s,
        0.5 * s + h * c,
        0.5 * s - h * c,
        1.0 / b,
        -1.0 / b,
    );
    (f, g)
}

/// One step of eq. 9: P' = F P Fᵀ + G Σ_u Gᵀ with Σ_u = diag(k_r|Δs_r|, k_l|Δs_l|).
pub fn propagate_step(
    p: &Cov3,
    pose: &Pose2,
    ds_r: f64,
    ds_l: f64,
    b: f64,
    k_r: f64,
    k_l: f64,
) -> Cov3 {
    let (f, g) = jacobians(pose, ds_r, ds_l, b);
    let su = Matrix2::new(k_r * ds_r.abs(), 0.0, 0.0, k_l * ds_l.abs());
    f * p * f.transpose() + g * su * g.transpose()
}

/// Propagates eq. 9 along a commanded path as the robot's odometry sees it (belief), from
/// covariance `p0` at `start`. Returns the final covariance and odometry pose.
pub fn propagate_path(
    path: &[Segment],
    belief: &WheelParams,
    motion: &Motion,
    k_r: f64,
    k_l: f64,
    start: Pose2,
    p0: Cov3,
) -> (Cov3, Pose2) {
    let mut p = p0;
    let mut pose = start;
    for seg in path {
        let n = motion.steps(seg);
        let (phi_r, phi_l) = wheel_rotations(seg, belief);
        let ds_r = belief.r_right * phi_r / n as f64;
        let ds_l = belief.r_left * phi_l / n as f64;
        for _ in 0..n {
            p = propagate_step(&p, &pose, ds_r, ds_l, belief.wheelbase, k_r, k_l);
            pose = odometry_step(pose, ds_r, ds_l, belief.wheelbase);
        }
    }
    (p, pose)
}

/// (A_r, A_l): the final covariance along `path` from the origin for unit k_r and unit k_l.
pub fn sensitivity(path: &[Segment], belief: &WheelParams, motion: &Motion) -> (Cov3, Cov3) {
    let z = Cov3::zeros();
    let (a_r, _) = propagate_path(path, belief, motion, 1.0, 0.0, Pose2::ORIGIN, z);
    let (a_l, _) = propagate_path(path, belief, motion, 0.0, 1.0, Pose2::ORIGIN, z);
    (a_r, a_l)
}

/// Closed form for a straight line of length `l` from heading 0 (math.md §4.2); `l < 0`
/// means driving backwards.
pub fn closed_form_line(l: f64, k_r: f64, k_l: f64, b: f64) -> Cov3 {
    let ks = k_r + k_l;
    let kd = k_r - k_l;
    let d = l.signum();
    let a = l.abs();
    let xx = ks * a / 4.0;
    let xy = d * kd * a * a / (4.0 * b);
    let xt = kd * a / (2.0 * b);
    let yy = ks * a.powi(3) / (3.0 * b * b);
    let yt = d * ks * a * a / (2.0 * b * b);
    let tt = ks * a / (b * b);
    Cov3::new(xx, xy, xt, xy, yy, yt, xt, yt, tt)
}

/// Closed form for a spot turn by `phi` from heading `theta0` (math.md §4.2).
pub fn closed_form_spot_turn(theta0: f64, phi: f64, k_r: f64, k_l: f64, b: f64) -> Cov3 {
    let ks = k_r + k_l;
    let kd = k_r - k_l;
    let t1 = theta0 + phi;
    let w = b / 2.0 * phi.signum();
    let icc =
        w * ((t1 / 2.0 + (2.0 * t1).sin() / 4.0) - (theta0 / 2.0 + (2.0 * theta0).sin() / 4.0));
    let iss =
        w * ((t1 / 2.0 - (2.0 * t1).sin() / 4.0) - (theta0 / 2.0 - (2.0 * theta0).sin() / 4.0));
    let isc = w * (t1.sin().powi(2) / 2.0 - theta0.sin().powi(2) / 2.0);
    let ic = w * (t1.sin() - theta0.sin());
    let is = w * (-t1.cos() + theta0.cos());
    let xx = ks / 4.0 * icc;
    let yy = ks / 4.0 * iss;
    let xy = ks / 4.0 * isc;
    let xt = kd / (2.0 * b) * ic;
    let yt = kd / (2.0 * b) * is;
    let tt = ks * phi.abs() / (2.0 * b);
    Cov3::new(xx, xy, xt, xy, yy, yt, xt, yt, tt)
}

/// Closed form of a back-and-forth run on a line of length `l` (math.md §4.2).
pub fn closed_form_back_and_forth(
    l: f64,
    protocol: super::Protocol,
    k_r: f64,
    k_l: f64,
    b: f64,
) -> Cov3 {
    use std::f64::consts::PI;
    let ks = k_r + k_l;
    let kd = k_r - k_l;
    match protocol {
        super::Protocol::TurnAround => {
            let xx = ks * (8.0 * l + PI * b) / 16.0;
            let yy = ks
                * (2.0 * l.powi(3) / (3.0 * b * b) + PI * l * l / (2.0 * b) + PI * b / 16.0)
                - l * kd;
            let yt = -ks * l * (2.0 * l + PI * b) / (2.0 * b * b) + kd / 2.0;
            let tt = ks * (4.0 * l + PI * b) / (2.0 * b * b);
            Cov3::new(xx, 0.0, 0.0, 0.0, yy, yt, 0.0, yt, tt)
        }
        super::Protocol::Reverse => {
            let xx = ks * l / 2.0;
            let xy = -kd * l * l / (2.0 * b);
            let xt = kd * l / b;
            let yy = 2.0 * ks * l.powi(3) / (3.0 * b * b);
            let yt = -ks * l * l / (b * b);
            let tt = 2.0 * ks * l / (b * b);
            Cov3::new(xx, xy, xt, xy, yy, yt, xt, yt, tt)
        }
        super::Protocol::HandTurn => {
            // Line, an error-free turn of π, the line back (−l along x of the start frame).
            let q = closed_form_line(l, k_r, k_l, b);
            compose(&q, PI, -l, 0.0, &q)
        }
    }
}

/// Composes a segment's covariance onto the covariance accumulated so far (math.md §4.2):
/// P' = Φ P Φᵀ + R(θ₀) Q R(θ₀)ᵀ, with Φ the lever arm of the segment's displacement (Δx, Δy).
pub fn compose(p: &Cov3, theta0: f64, dx: f64, dy: f64, q_local: &Cov3) -> Cov3 {
    let phi = Matrix3::new(1.0, 0.0, -dy, 0.0, 1.0, dx, 0.0, 0.0, 1.0);
    let (s, c) = theta0.sin_cos();
    let r = Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
    phi * p * phi.transpose() + r * q_local * r.transpose()
}

/// 2-σ ellipse of the position block of `p`: (semi-major, semi-minor, angle of major axis).
pub fn position_ellipse(p: &Cov3, n_sigma: f64) -> (f64, f64, f64) {
    let a = p[(0, 0)];
    let b = p[(0, 1)];
    let c = p[(1, 1)];
    let tr = 0.5 * (a + c);
    let det = ((a - c) * 0.5).hypot(b);
    let l1 = (tr + det).max(0.0);
    let l2 = (tr - det).max(0.0);
    let angle = 0.5 * (2.0 * b).atan2(a - c);
    (n_sigma * l1.sqrt(), n_sigma * l2.sqrt(), angle)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::path::{back_and_forth, polygon};
    use crate::model::{Direction, Geometry, Protocol};
    use std::f64::consts::PI;

    const KR: f64 = 1.69e-6;
    const KL: f64 = 8.45e-7;

    fn rel_close(a: &Cov3, b: &Cov3, tol: f64) {
        let scale = b.abs().max();
        for i in 0..3 {
            for j in 0..3 {
                assert!(
                    (a[(i, j)] - b[(i, j)]).abs() <= tol * scale,
                    "({i},{j}): {} vs {}\n{a}\n{b}",
                    a[(i, j)],
                    b[(i, j)]
                );
            }
        }
    }

    fn golden(name: &str) -> Cov3 {
        let text = include_str!("../../docs/golden.json");
        let v: serde_json::Value = serde_json::from_str(text).unwrap();
        let m = &v["covariance_eq9"][name];
        let m = if m.get("P").is_some() { &m["P"] } else { m };
        Cov3::from_fn(|i, j| m[i][j].as_f64().unwrap())
    }

    fn belief() -> WheelParams {
        WheelParams::nominal(&Geometry::PAPER)
    }

    #[test]
    fn line_closed_form_matches_step_propagation_and_golden() {
        let b = belief();
        let m = Motion::default();
        let path = [Segment::Straight { length_m: 4.0 }];
        let (p, _) = propagate_path(&path, &b, &m, KR, KL, Pose2::ORIGIN, Cov3::zeros());
        let cf = closed_form_line(4.0, KR, KL, b.wheelbase);
        rel_close(&p, &cf, 1e-5);
        rel_close(&cf, &golden("line_4m_closed_form"), 1e-12);
        rel_close(&p, &golden("line_4m"), 1e-9);
        // Backwards: the signed terms flip.
        let (pb, _) = propagate_path(
            &[Segment::Straight { length_m: -4.0 }],
            &b,
            &m,
            KR,
            KL,
            Pose2::ORIGIN,
            Cov3::zeros(),
        );
        rel_close(&pb, &closed_form_line(-4.0, KR, KL, b.wheelbase), 1e-5);
    }

    #[test]
    fn spot_turn_closed_form_matches_step_propagation_and_golden() {
        let b = belief();
        let m = Motion::default();
        let path = [Segment::SpotTurn {
            angle_rad: PI / 2.0,
        }];
        let (p, _) = propagate_path(&path, &b, &m, KR, KL, Pose2::ORIGIN, Cov3::zeros());
        let cf = closed_form_spot_turn(0.0, PI / 2.0, KR, KL, b.wheelbase);
        rel_close(&p, &cf, 1e-4);
        rel_close(&cf, &golden("spot_turn_90deg_closed_form"), 1e-12);
        rel_close(&p, &golden("spot_turn_90deg"), 1e-4);
        // From another heading, clockwise.
        let start = Pose2::new(0.0, 0.0, 0.7);
        let (p, _) = propagate_path(
            &[Segment::SpotTurn { angle_rad: -2.0 }],
            &b,
            &m,
            KR,
            KL,
            start,
            Cov3::zeros(),
        );
        rel_close(
            &p,
            &closed_form_spot_turn(0.7, -2.0, KR, KL, b.wheelbase),
            1e-4,
        );
    }

    #[test]
    fn square_and_back_and_forth_match_golden_and_closed_forms() {
        let b = belief();
        let m = Motion::default();
        let (p, _) = propagate_path(
            &polygon(4, 4.0, Direction::Ccw, true),
            &b,
            &m,
            KR,
            KL,
            Pose2::ORIGIN,
            Cov3::zeros(),
        );
        rel_close(&p, &golden("square_4m_ccw"), 1e-4);
        for (proto, name) in [
            (Protocol::TurnAround, "back_and_forth_10m_turn"),
            (Protocol::Reverse, "back_and_forth_10m_reverse"),
        ] {
            let path = back_and_forth(10.0, proto);
            let (p, _) = propagate_path(&path, &b, &m, KR, KL, Pose2::ORIGIN, Cov3::zeros());
            rel_close(&p, &golden(name), 1e-4);
            let cf = closed_form_back_and_forth(10.0, proto, KR, KL, b.wheelbase);
            rel_close(&p, &cf, 1e-4);
        }
    }

    #[test]
    fn linear_in_k_and_composable() {
        let b = belief();
        let m = Motion::default();
        let path = polygon(4, 2.0, Direction::Cw, true);
        let (a_r, a_l) = sensitivity(&path, &b, &m);
        let (p, _) = propagate_path(&path, &b, &m, KR, KL, Pose2::ORIGIN, Cov3::zeros());
        rel_close(&(a_r * KR + a_l * KL), &p, 1e-12);
        // Compose closed forms: line 4 m then a 90° turn.
        let p1 = closed_form_line(4.0, KR, KL, b.wheelbase);
        let q = closed_form_spot_turn(0.0, PI / 2.0, KR, KL, b.wheelbase);
        let composed = compose(&p1, 0.0, 0.0, 0.0, &q);
        let (stepped, _) = propagate_path(
            &[
                Segment::Straight { length_m: 4.0 },
                Segment::SpotTurn {
                    angle_rad: PI / 2.0,
                },
            ],
            &b,
            &m,
            KR,
            KL,
            Pose2::ORIGIN,
            Cov3::zeros(),
        );
        rel_close(&composed, &stepped, 1e-4);
    }

    #[test]
    fn ellipse_of_diagonal() {
        let p = Cov3::new(4.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        let (a, b, ang) = position_ellipse(&p, 2.0);
        assert!((a - 4.0).abs() < 1e-12 && (b - 2.0).abs() < 1e-12 && ang.abs() < 1e-12);
    }
}
