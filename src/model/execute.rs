//! Execution of a commanded path: the robot commands wheel rotations from its belief, the
//! floor moves it with the true geometry plus non-systematic noise of variance k|Δs| per wheel
//! increment (paper eq. 10, math.md §1.4). Truth is integrated with exact arcs.

use super::path::{wheel_rotations, Segment};
use super::{odometry::exact_arc_step, Pose2, WheelParams};
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// How fast the robot drives and how often its controller samples the encoders.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Motion {
    /// Straight-leg speed in m/s (paper: about 0.2 m/s).
    pub speed_mps: f64,
    /// Spot-turn yaw rate in rad/s.
    pub turn_rate_radps: f64,
    /// Encoder increments per second.
    pub rate_hz: f64,
}

impl Default for Motion {
    fn default() -> Self {
        Motion {
            speed_mps: 0.2,
            turn_rate_radps: 0.5,
            rate_hz: 50.0,
        }
    }
}

impl Motion {
    /// Duration in seconds of a segment at the nominal speeds.
    pub fn duration_s(&self, seg: &Segment) -> f64 {
        match *seg {
            Segment::Straight { length_m } => length_m.abs() / self.speed_mps,
            Segment::SpotTurn { angle_rad } => angle_rad.abs() / self.turn_rate_radps,
            Segment::Arc {
                length_m,
                angle_rad,
            } => (length_m.abs() / self.speed_mps).max(angle_rad.abs() / self.turn_rate_radps),
            // A person lifts or pushes the robot at about walking pace, turning it at 1 rad/s.
            Segment::Hand {
                dx_m,
                dy_m,
                dtheta_rad,
            } => (dx_m.hypot(dy_m) / 0.5).max(dtheta_rad.abs()).max(0.5),
        }
    }

    /// Number of equal encoder increments a segment is split into (at least 1).
    pub fn steps(&self, seg: &Segment) -> usize {
        ((self.duration_s(seg) * self.rate_hz).ceil() as usize).max(1)
    }
}

/// Non-systematic error constants (paper eq. 10): variance k·|Δs| in m² per wheel increment.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct NoiseConstants {
    pub k_r: f64,
    pub k_l: f64,
}

impl NoiseConstants {
    pub const ZERO: NoiseConstants = NoiseConstants { k_r: 0.0, k_l: 0.0 };
    pub fn equal(k: f64) -> Self {
        NoiseConstants { k_r: k, k_l: k }
    }
}

/// One encoder increment as the simulator produced it.
#[derive(Clone, Copy, Debug)]
pub struct Increment {
    /// Commanded wheel rotations of this increment (what the encoders count), rad.
    pub dphi_r: f64,
    pub dphi_l: f64,
    /// True ground displacement of each wheel, m (with noise).
    pub ds_r: f64,
    pub ds_l: f64,
    /// True pose after the increment.
    pub pose: Pose2,
    /// Duration of the increment in seconds.
    pub dt: f64,
}

/// A robot on the floor: what it believes about itself (used to command and to integrate),
/// what it really is, how noisy the floor is, and how it drives.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Robot {
    pub belief: WheelParams,
    pub truth: WheelParams,
    pub noise: NoiseConstants,
    pub motion: Motion,
}

impl Robot {
    /// Drives `path` from `start`. The encoders count exactly the commanded rotations; the
    /// truth moves by the true radii with noise. Calls `on_step` after each increment and
    /// returns the final true pose. With zero noise no random numbers are drawn.
    pub fn drive<R: Rng + ?Sized>(
        &self,
        path: &[Segment],
        start: Pose2,
        rng: &mut R,
        mut on_step: impl FnMut(&Increment),
    ) -> Pose2 {
        let (belief, truth, noise, motion) = (&self.belief, &self.truth, self.noise, &self.motion);
        let mut pose = start;
        let noisy = noise.k_r > 0.0 || noise.k_l > 0.0;
        for seg in path {
            let n = motion.steps(seg);
            if let Segment::Hand {
                dx_m,
                dy_m,
                dtheta_rad,
            } = *seg
            {
                // Wheels still; the pose follows a straight, evenly turning carry.
                let from = pose;
                let dt = motion.duration_s(seg) / n as f64;
                for k in 1..=n {
                    let f = k as f64 / n as f64;
                    pose = from.compose(&Pose2::new(f * dx_m, f * dy_m, f * dtheta_rad));
                    on_step(&Increment {
                        dphi_r: 0.0,
                        dphi_l: 0.0,
                        ds_r: 0.0,
                        ds_l: 0.0,
                        pose,
                        dt,
                    });
                }
                continue;
            }
            let (phi_r, phi_l) = wheel_rotations(seg, belief);
            let dphi_r = phi_r / n as f64;
            let dphi_l = phi_l / n as f64;
            let dt = motion.duration_s(seg) / n as f64;
            let ds_r0 = truth.r_right * dphi_r;
            let ds_l0 = truth.r_left * dphi_l;
            let sd_r = (noise.k_r * ds_r0.abs()).sqrt();
            let sd_l = (noise.k_l * ds_l0.abs()).sqrt();
            for _ in 0..n {
                let (ds_r, ds_l) = if noisy {
                    let zr: f64 = rng.sample(StandardNormal);
                    let zl: f64 = rng.sample(StandardNormal);
                    (ds_r0 + sd_r * zr, ds_l0 + sd_l * zl)
                } else {
                    (ds_r0, ds_l0)
                };
                pose = exact_arc_step(pose, ds_r, ds_l, truth.wheelbase);
                on_step(&Increment {
                    dphi_r,
                    dphi_l,
                    ds_r,
                    ds_l,
                    pose,
                    dt,
                });
            }
        }
        pose
    }

    /// Noise-free final true pose of a path from the origin (noise is ignored).
    pub fn drive_noise_free(&self, path: &[Segment]) -> Pose2 {
        let quiet = Robot {
            noise: NoiseConstants::ZERO,
            ..*self
        };
        quiet.drive(
            path,
            Pose2::ORIGIN,
            &mut <rand_pcg::Pcg64Mcg as rand::SeedableRng>::seed_from_u64(0),
            |_| {},
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::path::{commanded_end, polygon};
    use crate::model::{Direction, ErrorFactors, Geometry};

    /// golden.json: noise-free final errors of CW/CCW 4 m and 1 m squares.
    #[test]
    fn noise_free_squares_match_golden() {
        let g = Geometry::PAPER;
        let cases = [
            (
                0.99,
                0.995,
                1.0,
                [
                    0.0600256305943564,
                    0.05423997397876977,
                    -0.11607080872602626,
                ],
                [
                    0.005404878739270386,
                    -0.005437237076884689,
                    0.010862227782655332,
                ],
            ),
            (
                0.975,
                0.992,
                4.0,
                [1.1296193242458483, 0.6981801923233213, -0.5034691037136376],
                [
                    -0.3270351157403927,
                    0.40904230931290647,
                    -0.18125447257622085,
                ],
            ),
            (
                1.02,
                1.005,
                4.0,
                [-0.57066554746692, -0.7705128017143995, 0.3264095381166241],
                [
                    0.16695010692593146,
                    -0.14936792661502152,
                    0.0800101143056624,
                ],
            ),
        ];
        for (e_b, e_d, l, cw, ccw) in cases {
            let truth = WheelParams::from_factors(&g, ErrorFactors { e_b, e_d });
            let belief = WheelParams::nominal(&g);
            for (dir, want) in [(Direction::Cw, cw), (Direction::Ccw, ccw)] {
                let path = polygon(4, l, dir, true);
                let robot = Robot {
                    belief,
                    truth,
                    noise: NoiseConstants::ZERO,
                    motion: Motion::default(),
                };
                let end = robot.drive_noise_free(&path);
                let cmd = commanded_end(&path);
                let err = [end.x - cmd.x, end.y - cmd.y, end.theta - cmd.theta];
                for k in 0..3 {
                    assert!(
                        (err[k] - want[k]).abs() < 1e-9,
                        "E_b {e_b} E_d {e_d} L {l} {dir:?} comp {k}: {} vs {}",
                        err[k],
                        want[k]
                    );
                }
            }
        }
    }

    #[test]
    fn encoder_totals_close_the_commanded_path() {
        let g = Geometry::PAPER;
        let truth = WheelParams::from_factors(
            &g,
            ErrorFactors {
                e_b: 0.98,
                e_d: 0.992,
            },
        );
        let belief = WheelParams::nominal(&g);
        let path = polygon(4, 4.0, Direction::Ccw, true);
        let mut odo = Pose2::ORIGIN;
        let robot = Robot {
            belief,
            truth,
            noise: NoiseConstants::equal(1e-6),
            motion: Motion::default(),
        };
        robot.drive(&path, Pose2::ORIGIN, &mut rand::rng(), |inc| {
            odo = crate::model::odometry::odometry_step(
                odo,
                belief.r_right * inc.dphi_r,
                belief.r_left * inc.dphi_l,
                belief.wheelbase,
            );
        });
        assert!(odo.x.abs() < 1e-9 && odo.y.abs() < 1e-9);
        assert!((odo.theta - std::f64::consts::TAU).abs() < 1e-9);
    }
}
