//! Where the sensors sit on the robot: the static transforms a recording declares
//! (`/tf_static`, and `/tf` transforms that never change) as a small frame tree, looked up
//! between any two frames; the gyro's mounting ([`gyro`]: which way its axes point, from tf,
//! the config or the data) and the pose sensor's lever arm ([`lever`]: where it sits off the
//! axle midpoint, from tf, the config or the spot turns). Pure: no I/O, no recording.
//!
//! Conventions are tf's: a transform `parent → child` is the pose of the child frame in the
//! parent, `p_parent = R · p_child + t`; roll, pitch, yaw are fixed-axis rotations applied
//! in that order (`R = Rz(yaw) · Ry(pitch) · Rx(roll)`, tf's `setRPY`, nalgebra's
//! `from_euler_angles`). Frame names are compared without a leading `/` (ROS 1 style).

pub mod gyro;
pub mod lever;

use nalgebra::{UnitQuaternion, Vector3};
use std::collections::BTreeMap;

/// A rigid transform: the pose of a child frame in its parent.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transform {
    pub translation: Vector3<f64>,
    pub rotation: UnitQuaternion<f64>,
}

impl Transform {
    pub fn identity() -> Transform {
        Transform {
            translation: Vector3::zeros(),
            rotation: UnitQuaternion::identity(),
        }
    }

    /// From a tf message's translation and (not necessarily normalised) quaternion
    /// `x, y, z, w`; `None` when a value is not finite or the quaternion is zero.
    pub fn from_tf(t: [f64; 3], q: [f64; 4]) -> Option<Transform> {
        if !t.iter().chain(&q).all(|v| v.is_finite()) {
            return None;
        }
        let quat = nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]);
        if quat.norm() < 1e-9 {
            return None;
        }
        Some(Transform {
            translation: Vector3::new(t[0], t[1], t[2]),
            rotation: UnitQuaternion::from_quaternion(quat),
        })
    }

    /// `self ∘ other`: with `self` = a_from_b and `other` = b_from_c, a_from_c.
    pub fn then(&self, other: &Transform) -> Transform {
        Transform {
            translation: self.translation + self.rotation * other.translation,
            rotation: self.rotation * other.rotation,
        }
    }

    pub fn inverse(&self) -> Transform {
        let r = self.rotation.inverse();
        Transform {
            translation: -(r * self.translation),
            rotation: r,
        }
    }

    /// Whether two transforms are the same to within `tol_m` and `tol_rad`.
    pub fn close_to(&self, other: &Transform, tol_m: f64, tol_rad: f64) -> bool {
        (self.translation - other.translation).norm() <= tol_m
            && self.rotation.angle_to(&other.rotation) <= tol_rad
    }
}

/// A rotation from roll, pitch, yaw in degrees (tf's fixed-axis convention).
pub fn rotation_from_rpy_deg(rpy: [f64; 3]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(
        rpy[0].to_radians(),
        rpy[1].to_radians(),
        rpy[2].to_radians(),
    )
}

/// Roll, pitch, yaw in degrees of a rotation (tf's fixed-axis convention), rounded to 1e-9°
/// so that exact quarter turns print as such.
pub fn rpy_deg(r: &UnitQuaternion<f64>) -> [f64; 3] {
    let (a, b, c) = r.euler_angles();
    [a, b, c].map(|v| {
        let d = v.to_degrees();
        let rounded = (d * 1e9).round() / 1e9;
        if rounded == 0.0 {
            0.0
        } else {
            rounded
        }
    })
}

/// Frame name as tf compares it: without a leading `/`.
pub fn frame_name(s: &str) -> &str {
    s.trim_start_matches('/')
}

/// Where a transform of the tree came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TfSource {
    /// `/tf_static` (the last value published for the child frame).
    TfStatic,
    /// `/tf`, and it never changed over the recording.
    Tf,
}

impl TfSource {
    pub fn topic(self) -> &'static str {
        match self {
            TfSource::TfStatic => "/tf_static",
            TfSource::Tf => "/tf",
        }
    }
}

/// A transform `/tf` changing by less than this over the recording counts as static.
const STATIC_TOL_M: f64 = 1e-6;
const STATIC_TOL_RAD: f64 = 1e-6;

#[derive(Clone, Debug)]
struct Edge {
    parent: String,
    transform: Transform,
    source: TfSource,
    /// `/tf` only: the transform (or its parent) changed; the edge is not static.
    changed: bool,
}

/// Collects the transforms of tf messages in the order they were recorded and keeps the
/// static ones: every `/tf_static` transform (the last one per child frame, as tf2 does)
/// and the `/tf` transforms that never change. A child frame has one parent.
#[derive(Clone, Debug, Default)]
pub struct FrameTreeBuilder {
    edges: BTreeMap<String, Edge>,
    /// Transforms with a non-finite value or a zero quaternion, left out.
    pub invalid: u64,
}

impl FrameTreeBuilder {
    /// Adds one transform `parent → child` from `/tf_static` (`from_static`) or `/tf`.
    pub fn add(&mut self, parent: &str, child: &str, t: Option<Transform>, from_static: bool) {
        let (parent, child) = (frame_name(parent), frame_name(child));
        let Some(t) = t else {
            self.invalid += 1;
            return;
        };
        if child.is_empty() || parent == child {
            self.invalid += 1;
            return;
        }
        let source = if from_static {
            TfSource::TfStatic
        } else {
            TfSource::Tf
        };
        match self.edges.get_mut(child) {
            // A /tf_static transform replaces whatever was known of the child.
            _ if from_static => {
                self.edges.insert(
                    child.to_string(),
                    Edge {
                        parent: parent.to_string(),
                        transform: t,
                        source,
                        changed: false,
                    },
                );
            }
            // /tf never overrides /tf_static.
            Some(e) if e.source == TfSource::TfStatic => {}
            Some(e) => {
                if e.parent != parent || !e.transform.close_to(&t, STATIC_TOL_M, STATIC_TOL_RAD) {
                    e.changed = true;
                }
            }
            None => {
                self.edges.insert(
                    child.to_string(),
                    Edge {
                        parent: parent.to_string(),
                        transform: t,
                        source,
                        changed: false,
                    },
                );
            }
        }
    }

    pub fn build(self) -> FrameTree {
        let mut dynamic = Vec::new();
        let mut edges = BTreeMap::new();
        for (child, e) in self.edges {
            if e.changed {
                dynamic.push(child);
            } else {
                edges.insert(child, e);
            }
        }
        FrameTree { edges, dynamic }
    }
}

/// The static part of a recording's tf tree.
#[derive(Clone, Debug, Default)]
pub struct FrameTree {
    edges: BTreeMap<String, Edge>,
    /// Child frames whose `/tf` transform changes (odom → base_link, wheels): not used.
    pub dynamic: Vec<String>,
}

/// A looked-up transform and how it was found.
#[derive(Clone, Debug, PartialEq)]
pub struct Lookup {
    /// target_from_source.
    pub transform: Transform,
    /// `/tf` if any edge on the way came from `/tf`, else `/tf_static`.
    pub source: TfSource,
    /// The frames passed through, from the target to the source.
    pub path: Vec<String>,
}

impl FrameTree {
    pub fn is_empty(&self) -> bool {
        self.edges.is_empty()
    }

    /// Every frame named in the static tree (children and parents), sorted.
    pub fn frames(&self) -> Vec<&str> {
        let mut v: Vec<&str> = self
            .edges
            .iter()
            .flat_map(|(c, e)| [c.as_str(), e.parent.as_str()])
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    }

    pub fn contains(&self, frame: &str) -> bool {
        let f = frame_name(frame);
        self.edges.contains_key(f) || self.edges.values().any(|e| e.parent == f)
    }

    /// The chain from `frame` up to its root: (frame, root_from_frame, sources used).
    fn to_root(&self, frame: &str) -> Vec<(String, Transform, bool)> {
        let mut out = vec![(frame.to_string(), Transform::identity(), false)];
        let mut cur = frame.to_string();
        let mut acc = Transform::identity();
        let mut from_tf = false;
        // A cycle cannot have more steps than edges.
        for _ in 0..=self.edges.len() {
            let Some(e) = self.edges.get(&cur) else {
                break;
            };
            // parent_from_frame = parent_from_cur ∘ cur_from_frame.
            acc = e.transform.then(&acc);
            from_tf |= e.source == TfSource::Tf;
            cur = e.parent.clone();
            if out.iter().any(|(f, _, _)| *f == cur) {
                break;
            }
            out.push((cur.clone(), acc, from_tf));
        }
        out
    }

    /// target_from_source through the static tree, `None` when the two frames are not
    /// connected by static transforms (or are unknown, unless they are the same frame).
    pub fn lookup(&self, target: &str, source: &str) -> Option<Lookup> {
        let (target, source) = (frame_name(target), frame_name(source));
        let up_s = self.to_root(source);
        let up_t = self.to_root(target);
        // The lowest common ancestor: the first frame above the source that is above the
        // target too.
        for (i, (f, root_from_s, tf_s)) in up_s.iter().enumerate() {
            if let Some(j) = up_t.iter().position(|(g, _, _)| g == f) {
                let (_, root_from_t, tf_t) = &up_t[j];
                let mut path: Vec<String> = up_t[..=j].iter().map(|x| x.0.clone()).collect();
                path.extend(up_s[..i].iter().rev().map(|x| x.0.clone()));
                return Some(Lookup {
                    transform: root_from_t.inverse().then(root_from_s),
                    source: if *tf_s || *tf_t {
                        TfSource::Tf
                    } else {
                        TfSource::TfStatic
                    },
                    path,
                });
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn tf(t: [f64; 3], rpy: [f64; 3]) -> Option<Transform> {
        Some(Transform {
            translation: Vector3::from(t),
            rotation: rotation_from_rpy_deg(rpy),
        })
    }

    #[test]
    fn rpy_is_tf_fixed_axis_convention() {
        // Roll 90°: the child's y axis points along the parent's z.
        let r = rotation_from_rpy_deg([90.0, 0.0, 0.0]);
        assert_relative_eq!(r * Vector3::y(), Vector3::z(), epsilon = 1e-12);
        // Yaw 90° after pitch 90°: child x → parent −z (pitch) stays −z under yaw.
        let r = rotation_from_rpy_deg([0.0, 90.0, 90.0]);
        assert_relative_eq!(r * Vector3::x(), -Vector3::z(), epsilon = 1e-12);
        assert_relative_eq!(r * Vector3::y(), -Vector3::x(), epsilon = 1e-12);
        assert_eq!(
            rpy_deg(&rotation_from_rpy_deg([10.0, -20.0, 30.0])),
            [10.0, -20.0, 30.0]
        );
    }

    #[test]
    fn lookup_through_a_common_ancestor_and_not_through_moving_frames() {
        let mut b = FrameTreeBuilder::default();
        // base_footprint → base_link (up 0.1) → imu_link (rolled 180°, 0.2 forward);
        // base_footprint → stargazer_link (0.15 left).
        b.add(
            "base_footprint",
            "base_link",
            tf([0.0, 0.0, 0.1], [0.0; 3]),
            true,
        );
        b.add(
            "/base_link",
            "imu_link",
            tf([0.2, 0.0, 0.0], [180.0, 0.0, 0.0]),
            true,
        );
        b.add(
            "base_footprint",
            "stargazer_link",
            tf([0.0, 0.15, 0.3], [0.0; 3]),
            false,
        );
        b.add(
            "base_footprint",
            "stargazer_link",
            tf([0.0, 0.15, 0.3], [0.0; 3]),
            false,
        );
        // odom → base_footprint moves: left out.
        b.add("odom", "base_footprint", tf([0.0; 3], [0.0; 3]), false);
        b.add(
            "odom",
            "base_footprint",
            tf([0.1, 0.0, 0.0], [0.0; 3]),
            false,
        );
        b.add("a", "b", None, true);
        assert_eq!(b.invalid, 1);
        let tree = b.build();
        assert_eq!(tree.dynamic, vec!["base_footprint".to_string()]);
        let l = tree.lookup("base_link", "stargazer_link").unwrap();
        assert_relative_eq!(
            l.transform.translation,
            Vector3::new(0.0, 0.15, 0.2),
            epsilon = 1e-12
        );
        assert_eq!(l.source, TfSource::Tf);
        assert_eq!(l.path, ["base_link", "base_footprint", "stargazer_link"]);
        let l = tree.lookup("base_link", "imu_link").unwrap();
        assert_eq!(l.source, TfSource::TfStatic);
        assert_relative_eq!(
            l.transform.rotation * Vector3::z(),
            -Vector3::z(),
            epsilon = 1e-12
        );
        // The inverse lookup composes to the identity.
        let back = tree.lookup("imu_link", "base_link").unwrap();
        assert!(back
            .transform
            .then(&l.transform)
            .close_to(&Transform::identity(), 1e-12, 1e-12));
        assert!(tree.lookup("base_link", "odom").is_none());
        assert!(tree.lookup("base_link", "nowhere").is_none());
        assert!(tree.lookup("nowhere", "nowhere").is_some());
    }

    #[test]
    fn tf_static_wins_over_tf_and_the_last_static_value_counts() {
        let mut b = FrameTreeBuilder::default();
        b.add("base_link", "imu", tf([0.0; 3], [0.0; 3]), false);
        b.add("base_link", "imu", tf([0.0; 3], [0.0, 0.0, 90.0]), true);
        b.add("base_link", "imu", tf([0.0; 3], [0.0, 0.0, 45.0]), false);
        b.add("base_link", "gt", tf([1.0, 0.0, 0.0], [0.0; 3]), true);
        b.add("base_link", "gt", tf([2.0, 0.0, 0.0], [0.0; 3]), true);
        let tree = b.build();
        let yaw = rpy_deg(&tree.lookup("base_link", "imu").unwrap().transform.rotation)[2];
        assert_relative_eq!(yaw, 90.0, epsilon = 1e-9);
        let x = tree
            .lookup("base_link", "gt")
            .unwrap()
            .transform
            .translation
            .x;
        assert_eq!(x, 2.0);
    }
}
