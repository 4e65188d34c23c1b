//! Planar pose and one-step integration: the robot's odometry (paper eq. 8) and the exact
//! circular arc used for simulated truth (math.md §1.2).

use serde::{Deserialize, Serialize};

/// A planar pose (x, y, θ) in metres and radians; θ is not wrapped.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose2 {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

impl Pose2 {
    pub const ORIGIN: Pose2 = Pose2 {
        x: 0.0,
        y: 0.0,
        theta: 0.0,
    };

    pub fn new(x: f64, y: f64, theta: f64) -> Self {
        Pose2 { x, y, theta }
    }

    /// Expresses `self` (a pose in the world frame) in the frame of `origin`.
    pub fn relative_to(&self, origin: &Pose2) -> Pose2 {
        let (s, c) = origin.theta.sin_cos();
        let dx = self.x - origin.x;
        let dy = self.y - origin.y;
        Pose2 {
            x: c * dx + s * dy,
            y: -s * dx + c * dy,
            theta: self.theta - origin.theta,
        }
    }

    /// Composes a pose given in the frame of `self` into the world frame.
    pub fn compose(&self, local: &Pose2) -> Pose2 {
        let (s, c) = self.theta.sin_cos();
        Pose2 {
            x: self.x + c * local.x - s * local.y,
            y: self.y + s * local.x + c * local.y,
            theta: self.theta + local.theta,
        }
    }
}

/// Wraps an angle into (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut r = a % two_pi;
    if r <= -std::f64::consts::PI {
        r += two_pi;
    } else if r > std::f64::consts::PI {
        r -= two_pi;
    }
    r
}

/// One odometry step, paper eq. 8: midpoint heading, Δs = (Δs_r+Δs_l)/2, Δθ = (Δs_r−Δs_l)/b.
#[inline]
pub fn odometry_step(p: Pose2, ds_r: f64, ds_l: f64, b: f64) -> Pose2 {
    let ds = 0.5 * (ds_r + ds_l);
    let dth = (ds_r - ds_l) / b;
    let (s, c) = (p.theta + 0.5 * dth).sin_cos();
    Pose2 {
        x: p.x + ds * c,
        y: p.y + ds * s,
        theta: p.theta + dth,
    }
}

/// First-order change of the pose after [`odometry_step`], `d = (δx, δy, δθ)`, when the pose
/// before it changed by `d` and the step's own Δs, Δθ by `d_ds`, `d_dth` (its tangent map):
/// δθ' = δθ + δΔθ, δp' = δp + δΔs·u(φ) + Δs·u(φ)^⊥·(δθ + δΔθ/2) with φ = θ + Δθ/2 the
/// midpoint heading and u(φ) = (cos φ, sin φ).
#[inline]
pub fn odometry_step_tangent(
    p: Pose2,
    ds: f64,
    dth: f64,
    d: [f64; 3],
    d_ds: f64,
    d_dth: f64,
) -> [f64; 3] {
    let (s, c) = (p.theta + 0.5 * dth).sin_cos();
    let turn = ds * (d[2] + 0.5 * d_dth);
    [
        d[0] + d_ds * c - turn * s,
        d[1] + d_ds * s + turn * c,
        d[2] + d_dth,
    ]
}

/// sin(u)/u, accurate near 0.
#[inline]
pub fn sinc(u: f64) -> f64 {
    if u.abs() < 1e-4 {
        let u2 = u * u;
        1.0 - u2 / 6.0 + u2 * u2 / 120.0
    } else {
        u.sin() / u
    }
}

/// One exact-arc step: exact when both wheel speeds are constant over the increment.
#[inline]
pub fn exact_arc_step(p: Pose2, ds_r: f64, ds_l: f64, b: f64) -> Pose2 {
    exact_arc_step_c(p, 0.5 * (ds_r + ds_l), (ds_r - ds_l) / b)
}

/// An exact arc of centre travel `ds` and heading change `dth` from `p`.
#[inline]
pub fn exact_arc_step_c(p: Pose2, ds: f64, dth: f64) -> Pose2 {
    let chord = ds * sinc(0.5 * dth);
    let (s, c) = (p.theta + 0.5 * dth).sin_cos();
    Pose2 {
        x: p.x + chord * c,
        y: p.y + chord * s,
        theta: p.theta + dth,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn straight_and_turn_steps_by_hand() {
        let p = odometry_step(Pose2::ORIGIN, 1.0, 1.0, 0.5);
        assert_eq!(p, Pose2::new(1.0, 0.0, 0.0));
        // Spot turn: right wheel +0.25, left −0.25, b = 0.5 → Δθ = 1 rad, Δs = 0.
        let p = odometry_step(Pose2::ORIGIN, 0.25, -0.25, 0.5);
        assert_eq!((p.x, p.y), (0.0, 0.0));
        assert!((p.theta - 1.0).abs() < 1e-15);
    }

    #[test]
    fn exact_arc_closes_a_full_circle() {
        // Quarter circle of radius R: arc length πR/2, Δθ = π/2 → end (R, R).
        let b = 0.4;
        let r = 2.0;
        let dth = PI / 2.0;
        let ds_r = (r + b / 2.0) * dth;
        let ds_l = (r - b / 2.0) * dth;
        let p = exact_arc_step(Pose2::ORIGIN, ds_r, ds_l, b);
        assert!((p.x - r).abs() < 1e-14 && (p.y - r).abs() < 1e-14);
        // eq. 8 in one step puts it on the chord direction with length = arc: longer.
        let q = odometry_step(Pose2::ORIGIN, ds_r, ds_l, b);
        assert!(q.x > p.x);
        // Many small eq. 8 steps converge to the arc: error O(ds·dθ²/24) per step.
        let n = 1000;
        let mut s = Pose2::ORIGIN;
        for _ in 0..n {
            s = odometry_step(s, ds_r / n as f64, ds_l / n as f64, b);
        }
        assert!((s.x - r).abs() < 1e-6 && (s.y - r).abs() < 1e-6);
    }

    #[test]
    fn relative_and_compose_are_inverse() {
        let o = Pose2::new(1.0, -2.0, 0.7);
        let p = Pose2::new(3.0, 0.5, -0.2);
        let l = p.relative_to(&o);
        let back = o.compose(&l);
        assert!((back.x - p.x).abs() < 1e-14 && (back.y - p.y).abs() < 1e-14);
        assert!((back.theta - p.theta).abs() < 1e-14);
    }

    #[test]
    fn wrap() {
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.1) - 0.1).abs() < 1e-15);
    }
}
