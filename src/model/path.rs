//! Commanded test paths: straight legs (signed) and spot turns, regular polygons and
//! back-and-forth runs, and the wheel rotations a belief commands for them (math.md §1.4).

use super::WheelParams;
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

/// One commanded segment.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Segment {
    /// Straight leg of signed length in metres (negative = reverse driving).
    Straight { length_m: f64 },
    /// Spot turn of signed angle in radians (CCW positive).
    SpotTurn { angle_rad: f64 },
    /// Driven arc: signed travel of the axle centre (m) while the heading changes by
    /// `angle_rad` (joystick transits, free driving).
    Arc { length_m: f64, angle_rad: f64 },
    /// Moved by hand with the wheels still (lifted, pushed or turned): a displacement in the
    /// robot's frame at the start of the move. Encoders count nothing; gyro and ground truth
    /// see the motion. Noise-free.
    Hand {
        dx_m: f64,
        dy_m: f64,
        dtheta_rad: f64,
    },
}

/// Turning direction of a closed polygon run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Direction {
    Cw,
    Ccw,
}

impl Direction {
    /// +1 for CCW, −1 for CW.
    pub fn sign(self) -> f64 {
        match self {
            Direction::Ccw => 1.0,
            Direction::Cw => -1.0,
        }
    }
}

/// How a back-and-forth run returns.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Protocol {
    /// Forward L, spot turn +π, forward L back.
    TurnAround,
    /// Forward L, then backward L.
    Reverse,
    /// Forward L, turned by π by hand (wheels still), forward L back.
    HandTurn,
}

/// What kind of run a run is: what the simulator's script says it drove and what the
/// segmentation recognised (one type for both, so a script and a segmentation compare
/// directly).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RunKind {
    /// The standstill at the start of a simulated session (a script entry only; the
    /// segmentation keeps stops apart from runs).
    Standstill,
    SquareCw,
    SquareCcw,
    PolygonCw,
    PolygonCcw,
    BackAndForth,
    /// A lone straight line (forth only; the robot is carried back).
    Straight,
    /// An aborted or partial run (a square stopped after 2 sides, a line cut short); left
    /// out of the estimates.
    Partial,
    /// Other motion, not a calibration run (joystick transits; `transit` in older scripts).
    #[serde(alias = "transit")]
    Other,
}

impl RunKind {
    pub fn is_closed_polygon(self) -> bool {
        matches!(
            self,
            RunKind::SquareCw | RunKind::SquareCcw | RunKind::PolygonCw | RunKind::PolygonCcw
        )
    }
    pub fn is_ccw(self) -> bool {
        matches!(self, RunKind::SquareCcw | RunKind::PolygonCcw)
    }
    pub fn label(self) -> &'static str {
        match self {
            RunKind::Standstill => "standstill",
            RunKind::SquareCw => "square_cw",
            RunKind::SquareCcw => "square_ccw",
            RunKind::PolygonCw => "polygon_cw",
            RunKind::PolygonCcw => "polygon_ccw",
            RunKind::BackAndForth => "back_and_forth",
            RunKind::Straight => "straight",
            RunKind::Partial => "partial",
            RunKind::Other => "other",
        }
    }
}

/// A regular polygon of `sides` sides of length `side_m`, driven CW or CCW, starting along +x.
/// Each side is followed by a spot turn of 2π/N; with `final_turn` the robot ends facing its
/// start direction (the UMBmark protocol has 4 legs and 4 turns).
pub fn polygon(sides: usize, side_m: f64, dir: Direction, final_turn: bool) -> Vec<Segment> {
    let turn = dir.sign() * TAU / sides as f64;
    let mut out = Vec::with_capacity(2 * sides);
    for i in 0..sides {
        out.push(Segment::Straight { length_m: side_m });
        if final_turn || i + 1 < sides {
            out.push(Segment::SpotTurn { angle_rad: turn });
        }
    }
    out
}

/// A straight back-and-forth run on a line of length `length_m`.
pub fn back_and_forth(length_m: f64, protocol: Protocol) -> Vec<Segment> {
    match protocol {
        Protocol::TurnAround => vec![
            Segment::Straight { length_m },
            Segment::SpotTurn { angle_rad: PI },
            Segment::Straight { length_m },
        ],
        Protocol::Reverse => vec![
            Segment::Straight { length_m },
            Segment::Straight {
                length_m: -length_m,
            },
        ],
        Protocol::HandTurn => vec![
            Segment::Straight { length_m },
            Segment::Hand {
                dx_m: 0.0,
                dy_m: 0.0,
                dtheta_rad: PI,
            },
            Segment::Straight { length_m },
        ],
    }
}

/// Signed total straight length S and signed total commanded turning Φ of a path.
pub fn commanded_totals(path: &[Segment]) -> (f64, f64) {
    path.iter().fold((0.0, 0.0), |(s, p), seg| match *seg {
        Segment::Straight { length_m } => (s + length_m, p),
        Segment::SpotTurn { angle_rad } => (s, p + angle_rad),
        Segment::Arc {
            length_m,
            angle_rad,
        } => (s + length_m, p + angle_rad),
        Segment::Hand { .. } => (s, p),
    })
}

/// Wheel rotations (Δφ_R, Δφ_L) in radians that the belief commands for a segment.
pub fn wheel_rotations(seg: &Segment, belief: &WheelParams) -> (f64, f64) {
    match *seg {
        Segment::Straight { length_m } => (length_m / belief.r_right, length_m / belief.r_left),
        Segment::SpotTurn { angle_rad } => (
            angle_rad * belief.wheelbase / (2.0 * belief.r_right),
            -angle_rad * belief.wheelbase / (2.0 * belief.r_left),
        ),
        Segment::Arc {
            length_m,
            angle_rad,
        } => (
            (length_m + angle_rad * belief.wheelbase / 2.0) / belief.r_right,
            (length_m - angle_rad * belief.wheelbase / 2.0) / belief.r_left,
        ),
        Segment::Hand { .. } => (0.0, 0.0),
    }
}

/// The commanded (ideal) end pose of a path from the origin.
pub fn commanded_end(path: &[Segment]) -> super::Pose2 {
    let mut p = super::Pose2::ORIGIN;
    for seg in path {
        match *seg {
            Segment::Straight { length_m } => {
                p.x += length_m * p.theta.cos();
                p.y += length_m * p.theta.sin();
            }
            Segment::SpotTurn { angle_rad } => p.theta += angle_rad,
            Segment::Arc {
                length_m,
                angle_rad,
            } => p = super::odometry::exact_arc_step_c(p, length_m, angle_rad),
            Segment::Hand {
                dx_m,
                dy_m,
                dtheta_rad,
            } => p = p.compose(&super::Pose2::new(dx_m, dy_m, dtheta_rad)),
        }
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn square_totals_and_closure() {
        let sq = polygon(4, 4.0, Direction::Cw, true);
        assert_eq!(sq.len(), 8);
        let (s, phi) = commanded_totals(&sq);
        assert!((s - 16.0).abs() < 1e-15 && (phi + TAU).abs() < 1e-12);
        let end = commanded_end(&sq);
        assert!(end.x.abs() < 1e-12 && end.y.abs() < 1e-12);
        // CW square lies in y <= 0.
        let after_first_turn = commanded_end(&sq[..3]);
        assert!(after_first_turn.y < -3.9);
        let tri = polygon(3, 5.0, Direction::Ccw, false);
        assert_eq!(tri.len(), 5);
        let (_, phi) = commanded_totals(&tri);
        assert!((phi - 2.0 * TAU / 3.0).abs() < 1e-12);
    }

    #[test]
    fn back_and_forth_returns() {
        for p in [Protocol::TurnAround, Protocol::Reverse] {
            let e = commanded_end(&back_and_forth(10.0, p));
            assert!(e.x.abs() < 1e-12 && e.y.abs() < 1e-12);
        }
        assert_eq!(
            commanded_totals(&back_and_forth(10.0, Protocol::Reverse)).0,
            0.0
        );
    }

    #[test]
    fn wheel_rotations_by_hand() {
        let b = WheelParams {
            r_right: 0.075,
            r_left: 0.075,
            wheelbase: 0.385,
        };
        let (r, l) = wheel_rotations(&Segment::Straight { length_m: 0.75 }, &b);
        assert!((r - 10.0).abs() < 1e-12 && (l - 10.0).abs() < 1e-12);
        let (r, l) = wheel_rotations(&Segment::SpotTurn { angle_rad: PI }, &b);
        assert!((r - PI * 0.385 / 0.15).abs() < 1e-12 && (l + r).abs() < 1e-12);
    }
}
