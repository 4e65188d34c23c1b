//! Sensor frames during extraction: the tf transforms read from the recording, then the
//! gyro's yaw rate through its mounting and the pose sensors moved to the axle midpoint, each
//! from what was declared (`/tf_static`, the config) or else from the data, with a diagnosis
//! where they disagree. What was used and why is carried in [`Frames`] (`frames` in the JSON
//! report, a line each in the text report's notes).

use super::config::{Config, Prefer};
use crate::diagnosis::{warn, Code, Diagnosis};
use crate::frames::gyro::{detect, AxisError, Correlations, DataAxis, Mounting};
use crate::frames::lever::{self, LeverEstimate, TurnWindow};
use crate::frames::{frame_name, FrameTree, FrameTreeBuilder, TfSource, Transform};
use crate::model::WheelParams;
use crate::msg::Value;
use crate::signals::{GyroTrack, PoseTrack, WheelTrack};
use serde::Serialize;

/// Where a mounting or lever arm came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FrameSource {
    /// `/tf_static`.
    TfStatic,
    /// `/tf` transforms that never changed.
    Tf,
    /// The message's own frame is base_link (Imu `header.frame_id`, Odometry
    /// `child_frame_id`): nothing to transform.
    FrameId,
    /// `[gyro]` / `[ground_truth]` / `[reference]` in the config.
    Config,
    /// The gyro's axis found from the data.
    Detected,
    /// The lever arm estimated from the spot turns.
    Estimated,
    /// Nothing declared and nothing found: the gyro is not used, the pose is the axle
    /// midpoint's.
    None,
}

impl From<TfSource> for FrameSource {
    fn from(s: TfSource) -> Self {
        match s {
            TfSource::TfStatic => FrameSource::TfStatic,
            TfSource::Tf => FrameSource::Tf,
        }
    }
}

/// The gyro's mounting as used.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GyroFrame {
    /// The IMU axis that points up (`+z`, `-y`, …); `null` when the gyro is not used.
    pub axis: Option<String>,
    /// The rotation base_link → IMU frame used, roll/pitch/yaw in degrees.
    pub rotation_rpy_deg: Option<[f64; 3]>,
    pub source: FrameSource,
    /// Whether the gyro's yaw rate reaches the analysis.
    pub used: bool,
    /// The Imu messages' `header.frame_id`.
    pub frame: Option<String>,
    /// Each IMU axis's correlation with the wheels' yaw rate (`null`: a scalar yaw-rate field
    /// was configured, or the gyro and wheels do not overlap).
    pub correlations: Option<Correlations>,
    /// The axis the data show (`null` when they show none).
    pub data_axis: Option<String>,
}

/// A pose sensor's position on the robot as used.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SensorFrame {
    /// The sensor's position in base_link (x forward, y left), m: what was subtracted.
    pub lever_arm_m: [f64; 2],
    /// 95 % intervals of x and y estimated from the spot turns (`null` without an estimate).
    pub lever_arm_ci95: Option<[[f64; 2]; 2]>,
    pub source: FrameSource,
    /// The sensor's tf frame and how it was named: `config`, `child_frame_id` (the message's)
    /// or `topic_name` (the one tf frame named like the topic).
    pub frame: Option<String>,
    pub frame_from: Option<&'static str>,
    /// The sensor frame's yaw on the robot (from tf), subtracted from its headings, degrees.
    pub yaw_offset_deg: f64,
    /// The spot turns' estimate, whether used or not (a witness for a declared lever arm).
    pub estimated_m: Option<[f64; 2]>,
    pub turns_used: Option<usize>,
}

/// The frames of one recording.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Frames {
    pub gyro: Option<GyroFrame>,
    pub ground_truth: Option<SensorFrame>,
    pub reference: Option<SensorFrame>,
}

/// What tf topics and frame names the read pass saw.
#[derive(Clone, Debug, Default)]
pub struct FramesSeen {
    pub tree: FrameTreeBuilder,
    /// `header.frame_id` of the first Imu message.
    pub imu_frame: Option<String>,
    /// The `child_frame_id` of the ground-truth / reference messages (Odometry,
    /// TransformStamped).
    pub truth_frame: Option<String>,
    pub reference_frame: Option<String>,
    /// `header.frame_id` of the first NavSatFix message.
    pub gps_frame: Option<String>,
    pub tf_messages: u64,
}

/// Whether a topic carries tf (`/tf`, `/tf_static`, also namespaced) and if so whether
/// static.
pub fn tf_topic(topic: &str, msgtype: &str) -> Option<bool> {
    let short = super::roles::short_type(msgtype);
    if short != "tf2_msgs/TFMessage" && short != "tf/tfMessage" {
        return None;
    }
    match topic.rsplit('/').next() {
        Some("tf_static") => Some(true),
        Some("tf") => Some(false),
        _ => None,
    }
}

impl FramesSeen {
    /// Adds the transforms of one decoded TFMessage.
    pub fn add_tf_message(&mut self, v: &Value, from_static: bool) {
        self.tf_messages += 1;
        let Some(Value::Array(list)) = v.get("transforms") else {
            return;
        };
        for t in list {
            let s = |v: Option<&Value>| match v {
                Some(Value::String(s)) => Some(s.clone()),
                _ => None,
            };
            let parent = s(t.get("header").and_then(|h| h.get("frame_id")));
            let child = s(t.get("child_frame_id"));
            let tr = t.get("transform");
            let num = |v: Option<&Value>, k: &str| {
                v.and_then(|v| v.get(k))
                    .and_then(Value::as_f64)
                    .unwrap_or(f64::NAN)
            };
            let xyz = tr.and_then(|t| t.get("translation"));
            let q = tr.and_then(|t| t.get("rotation"));
            let transform = Transform::from_tf(
                ["x", "y", "z"].map(|k| num(xyz, k)),
                ["x", "y", "z", "w"].map(|k| num(q, k)),
            );
            match (parent, child) {
                (Some(p), Some(c)) => self.tree.add(&p, &c, transform, from_static),
                _ => self.tree.add("", "", None, from_static),
            }
        }
    }
}

/// The robot's frame: the config's, else `base_link`, else `base_footprint` if the tree has
/// it.
pub fn base_frame(cfg: &Config, tree: &FrameTree) -> String {
    if let Some(b) = &cfg.robot.base_frame {
        return frame_name(b).to_string();
    }
    if !tree.contains("base_link") && tree.contains("base_footprint") {
        return "base_footprint".into();
    }
    "base_link".into()
}

/// The wheels' heading by the belief, rad.
fn wheel_heading(wheels: &WheelTrack, belief: &WheelParams) -> Vec<f64> {
    wheels
        .right_rad
        .iter()
        .zip(&wheels.left_rad)
        .map(|(r, l)| (belief.r_right * r - belief.r_left * l) / belief.wheelbase)
        .collect()
}

/// The wheels' turn capacity by the belief, rad: Σ (r_R·|Δφ_R| + r_L·|Δφ_L|)/b, the turn
/// they would make spinning on the spot (what the axis detection lets the gyro exceed only
/// when the robot is handled).
fn turn_capacity(wheels: &WheelTrack, belief: &WheelParams) -> Vec<f64> {
    let mut acc = 0.0;
    let mut out = Vec::with_capacity(wheels.len());
    for k in 0..wheels.len() {
        if k > 0 {
            acc += (belief.r_right * (wheels.right_rad[k] - wheels.right_rad[k - 1]).abs()
                + belief.r_left * (wheels.left_rad[k] - wheels.left_rad[k - 1]).abs())
                / belief.wheelbase;
        }
        out.push(acc);
    }
    out
}

/// A declared mounting: from the config, the Imu's own frame being base_link, or tf.
fn declared_mounting(
    cfg: &Config,
    tree: &FrameTree,
    base: &str,
    imu_frame: Option<&str>,
) -> Option<(Mounting, FrameSource, String)> {
    if let Some(m) = cfg.gyro.as_ref().and_then(|g| g.mounting()) {
        return Some((m, FrameSource::Config, "config [gyro]".into()));
    }
    let f = frame_name(imu_frame?);
    if f.is_empty() {
        return None;
    }
    if f == base {
        return Some((
            Mounting {
                base_from_imu: nalgebra::UnitQuaternion::identity(),
            },
            FrameSource::FrameId,
            format!("the Imu's header.frame_id is {base}"),
        ));
    }
    let l = tree.lookup(base, f)?;
    Some((
        Mounting {
            base_from_imu: l.transform.rotation,
        },
        l.source.into(),
        format!("{} {}", l.source.topic(), l.path.join(" → ")),
    ))
}

/// Declared and data mountings further apart than this disagree, degrees.
const MOUNT_MISMATCH_DEG: f64 = 5.0;

/// The IMU's samples as read: its topic, its frame (the messages' `header.frame_id`), and the
/// three rates `w` (IMU frame) at `t_ns` (time order).
pub struct ImuSamples<'a> {
    pub topic: &'a str,
    pub frame: Option<&'a str>,
    pub t_ns: Vec<i64>,
    pub w: &'a [[f64; 3]],
}

/// The gyro's yaw rate from the IMU's three rates: the mounting from the config, tf or the
/// data (see the module doc), the track, what was used, diagnoses and a note. `None` for the
/// track when no mounting can be trusted.
pub fn gyro_track(
    cfg: &Config,
    tree: &FrameTree,
    imu: ImuSamples<'_>,
    wheels: &WheelTrack,
    belief: &WheelParams,
) -> (Option<GyroTrack>, GyroFrame, Vec<Diagnosis>, String) {
    let (topic, imu_frame, t_ns, w) = (imu.topic, imu.frame, imu.t_ns, imu.w);
    let base = base_frame(cfg, tree);
    let heading = wheel_heading(wheels, belief);
    let capacity = turn_capacity(wheels, belief);
    let yaw = crate::frames::gyro::WheelYaw {
        t_ns: &wheels.t_ns,
        heading: &heading,
        capacity: &capacity,
    };
    let data = detect(&t_ns, w, yaw);
    let declared = declared_mounting(cfg, tree, &base, imu_frame);
    let mut diags = Vec::new();
    let correlations = match &data {
        Ok(d) => Some(d.correlations),
        Err(e) => e.correlations(),
    };
    // A refusal's text lists the correlations itself.
    let corr_text = match (&data, correlations) {
        (Ok(_), Some(c)) => format!("; correlations with the wheels' yaw rate {c}"),
        _ => String::new(),
    };
    let chosen: Option<(Mounting, FrameSource, String)> = match (declared, &data) {
        (Some(decl), Ok(d)) => Some(declared_or_data(
            topic, decl, d, cfg, &corr_text, &mut diags,
        )),
        (Some(decl), Err(_)) => Some(decl),
        (None, data) => undeclared_mounting(topic, imu_frame, data, &corr_text, &mut diags),
    };
    let data_axis = data.as_ref().ok().map(|d: &DataAxis| d.axis.to_string());
    let frame = imu_frame.map(str::to_string);
    let Some((m, source, how)) = chosen else {
        let note = format!(
            "gyro frame: {} not used: no mounting declared and {}",
            frame.as_deref().unwrap_or("unnamed"),
            data.as_ref().err().map_or(String::new(), |e| e.to_string())
        );
        return (
            None,
            GyroFrame {
                axis: None,
                rotation_rpy_deg: None,
                source: FrameSource::None,
                used: false,
                frame,
                correlations,
                data_axis,
            },
            diags,
            note,
        );
    };
    let rate = w.iter().map(|v| m.yaw_rate(*v)).collect();
    let note = mounting_note(frame.as_deref(), &m, source, &how, &data, &corr_text);
    (
        Some(GyroTrack { t_ns, rate }),
        GyroFrame {
            axis: Some(m.axis().to_string()),
            rotation_rpy_deg: Some(m.rpy_deg()),
            source,
            used: true,
            frame,
            correlations,
            data_axis,
        },
        diags,
        note,
    )
}

/// The mounting used when one is declared and the data show one: the declared one unless
/// they disagree and the data are preferred by `[gyro] prefer` (a warning when they disagree).
fn declared_or_data(
    topic: &str,
    (m, src, how): (Mounting, FrameSource, String),
    d: &DataAxis,
    cfg: &Config,
    corr_text: &str,
    diags: &mut Vec<Diagnosis>,
) -> (Mounting, FrameSource, String) {
    let apart = m.up_in_imu().angle(&d.mounting.up_in_imu()).to_degrees();
    if apart > MOUNT_MISMATCH_DEG {
        let prefer = cfg.gyro.as_ref().map_or(Prefer::Tf, |g| g.prefer);
        let use_data = prefer == Prefer::Data;
        diags.push(warn(
            Code::GyroFrameMismatch,
            format!(
                "{topic}: the declared mounting ({how}: yaw axis {}, rpy {:?}°) and the data (yaw axis {}{corr_text}) are {apart:.0}° apart; {}",
                m.axis(),
                m.rpy_deg(),
                d.axis,
                if use_data {
                    "the data's axis is used ([gyro] prefer = \"data\")"
                } else {
                    "the declared one is used (fix /tf_static, or set [gyro] prefer = \"data\" or [gyro] axis)"
                }
            ),
        ));
        if use_data {
            return (d.mounting, FrameSource::Detected, "the data".into());
        }
    }
    (m, src, how)
}

/// The mounting used when none is declared: the data's (with a warning), or `None` (with a
/// warning) when the data cannot tell.
fn undeclared_mounting(
    topic: &str,
    imu_frame: Option<&str>,
    data: &Result<DataAxis, AxisError>,
    corr_text: &str,
    diags: &mut Vec<Diagnosis>,
) -> Option<(Mounting, FrameSource, String)> {
    match data {
        Ok(d) => {
            diags.push(warn(
                Code::GyroAxisDetected,
                format!(
                    "{topic}: no mounting declared (frame {}); its yaw axis {} was found from the data{corr_text} (declare base_link → IMU in /tf_static or set [gyro] axis to make it explicit)",
                    imu_frame.unwrap_or("unnamed"),
                    d.axis
                ),
            ));
            Some((d.mounting, FrameSource::Detected, "the data".into()))
        }
        Err(e) => {
            diags.push(warn(
                Code::GyroAxisUnclear,
                format!(
                    "{topic}: no mounting declared (frame {}) and {e}; the gyro is not used. Declare base_link → {} in /tf_static or set [gyro] axis = \"+z\" (or rotation_rpy_deg = [roll, pitch, yaw])",
                    imu_frame.unwrap_or("unnamed"),
                    imu_frame.unwrap_or("the IMU's frame")
                ),
            ));
            None
        }
    }
}

/// The note saying how the gyro is mounted, from what, and whether the data agree.
fn mounting_note(
    frame: Option<&str>,
    m: &Mounting,
    source: FrameSource,
    how: &str,
    data: &Result<DataAxis, AxisError>,
    corr_text: &str,
) -> String {
    let tilt = m.tilt_deg();
    format!(
        "gyro frame: {}, yaw axis {}{} (rpy [{:.1}, {:.1}, {:.1}]°) from {how}{}{corr_text}",
        frame.unwrap_or("unnamed"),
        m.axis(),
        if tilt > 0.05 {
            format!(" tilted {tilt:.1}°")
        } else {
            String::new()
        },
        m.rpy_deg()[0],
        m.rpy_deg()[1],
        m.rpy_deg()[2],
        match (data, source) {
            (_, FrameSource::Detected) => String::new(),
            (Ok(d), _) if d.axis == m.axis() => "; the data agree".to_string(),
            (Ok(d), _) => format!("; the data say {}", d.axis),
            (Err(AxisError::NoOverlap { .. }), _) => "; no data to check it against".into(),
            (Err(e), _) => format!("; the data cannot tell: {e}"),
        }
    )
}

/// A configured scalar yaw-rate field (`[gyro] rate = "angular_velocity.A"`, used as it
/// stands: +A is taken as the yaw axis) checked against the IMU's mounting declared in tf (or
/// `[gyro] axis`/`rotation_rpy_deg`): a `gyro-rate-contradicts-tf` error naming both when the
/// declared yaw axis is more than 5° from +A (an upside-down IMU read through its z rate turns
/// the other way). None when they agree, nothing is declared or the field is no axis.
pub fn scalar_rate_check(
    cfg: &Config,
    tree: &FrameTree,
    topic: &str,
    rate_field: &str,
    imu_frame: Option<&str>,
) -> Option<Diagnosis> {
    let a = ["x", "y", "z"]
        .into_iter()
        .find(|a| rate_field == format!("angular_velocity.{a}"))?;
    let taken = crate::frames::gyro::SignedAxis::parse(&format!("+{a}")).ok()?;
    let taken = Mounting::from_axis(taken);
    let base = base_frame(cfg, tree);
    let (m, _, how) = declared_mounting(cfg, tree, &base, imu_frame)?;
    let apart = m.up_in_imu().angle(&taken.up_in_imu()).to_degrees();
    (apart > MOUNT_MISMATCH_DEG).then(|| {
        warn(
            Code::GyroRateContradictsTf,
            format!(
                "{topic}: [gyro] rate = \"{rate_field}\" is used as it stands (yaw axis +{a} of the IMU), but {how} declares the IMU's yaw axis {} (rpy {:?}°), {apart:.0}° apart; the gyro's turns are wrong by that mounting. Remove [gyro] rate to read the three rates through the declared mounting (or replace it by [gyro] axis = \"{}\"), or fix /tf_static",
                m.axis(),
                m.rpy_deg(),
                m.axis()
            ),
        )
    })
}

/// The gyro frame of a configured scalar yaw-rate field (`[gyro] rate`): used as it stands.
pub fn scalar_gyro_frame(rate_field: &str, imu_frame: Option<&str>) -> GyroFrame {
    let axis = ["x", "y", "z"]
        .iter()
        .find(|a| rate_field == format!("angular_velocity.{a}"))
        .map(|a| format!("+{a}"));
    GyroFrame {
        rotation_rpy_deg: axis.as_deref().and_then(|a| {
            crate::frames::gyro::SignedAxis::parse(a)
                .ok()
                .map(|a| Mounting::from_axis(a).rpy_deg())
        }),
        axis,
        source: FrameSource::Config,
        used: true,
        frame: imu_frame.map(str::to_string),
        correlations: None,
        data_axis: None,
    }
}

/// Which pose sensor, and what the config and its messages say about its frame.
pub struct SensorInput<'a> {
    /// "ground truth" or "reference", and the config section.
    pub role: &'a str,
    pub section: &'a str,
    pub topic: &'a str,
    pub frame_cfg: Option<&'a str>,
    pub lever_cfg: Option<[f64; 2]>,
    pub prefer: Prefer,
    /// The messages' `child_frame_id`.
    pub msg_frame: Option<&'a str>,
    /// Frames that are not this sensor's (the IMU's).
    pub other_frames: Vec<&'a str>,
    /// Whether an undeclared lever arm estimated from the spot turns is applied (the ground
    /// truth); a `[reference]`'s mounting is the trajectory method's to estimate, so there the
    /// estimate is only reported.
    pub apply_estimate: bool,
}

/// The frame of a pose sensor: named in the config, by its messages, or the one frame of the
/// static tree whose name (less `_link`/`_frame`) is a part of the topic's name.
fn sensor_frame_name(
    s: &SensorInput,
    tree: &FrameTree,
    base: &str,
) -> (Option<String>, Option<&'static str>, Option<String>) {
    if let Some(f) = s.frame_cfg {
        return (Some(frame_name(f).to_string()), Some("config"), None);
    }
    if let Some(f) = s.msg_frame.map(frame_name).filter(|f| !f.is_empty()) {
        return (Some(f.to_string()), Some("child_frame_id"), None);
    }
    let parts: Vec<String> = s
        .topic
        .split('/')
        .filter(|p| !p.is_empty())
        .map(|p| p.to_ascii_lowercase())
        .collect();
    let stem = |f: &str| -> String {
        let l = f.to_ascii_lowercase();
        ["_link", "_frame", "_sensor"]
            .iter()
            .find_map(|suf| l.strip_suffix(suf).map(str::to_string))
            .unwrap_or(l)
    };
    let cands: Vec<&str> = tree
        .frames()
        .into_iter()
        .filter(|f| *f != base && !s.other_frames.contains(f))
        .filter(|f| parts.contains(&stem(f)))
        .filter(|f| tree.lookup(base, f).is_some())
        .collect();
    match cands.as_slice() {
        [f] => (Some(f.to_string()), Some("topic_name"), None),
        [] => (None, None, None),
        many => (
            None,
            None,
            Some(format!(
                "frames {} are all named like {}; name one in [{}] frame",
                many.join(", "),
                s.topic,
                s.section
            )),
        ),
    }
}

/// A declared lever arm differs from the spot turns' estimate when it lies outside the
/// estimate's 95 % region and by more than this, m.
const LEVER_MISMATCH_M: f64 = 0.005;
/// Region levels (`frames::lever::region_bound`: Hotelling's T² over the turns): 95 % for a
/// disagreement, 99.9 % for an estimate clearly off zero.
const MISMATCH_LEVEL: f64 = 0.95;
const NONZERO_LEVEL: f64 = 0.999;
/// An undeclared lever arm smaller than this is not corrected (the spot-turn estimate
/// carries the turn centre's offset from E_d, about a millimetre), m.
const MIN_LEVER_M: f64 = 0.002;

/// The pose sensor's track moved to the axle midpoint by the declared or estimated lever arm
/// (see the module doc), what was used, diagnoses and a note.
pub fn sensor_track(
    s: &SensorInput,
    track: PoseTrack,
    cfg: &Config,
    belief: &WheelParams,
    tree: &FrameTree,
    windows: &[TurnWindow],
) -> (PoseTrack, SensorFrame, Vec<Diagnosis>, String) {
    let base = base_frame(cfg, tree);
    let (frame, frame_from, ambiguity) = sensor_frame_name(s, tree, &base);
    let mut diags = Vec::new();
    let declared = declared_lever(s, tree, &base, frame.as_deref());
    let yaw_offset = declared.as_ref().map_or(0.0, |d| d.1);
    let rotated = if yaw_offset != 0.0 {
        lever::to_axle(&track, [0.0, 0.0], yaw_offset)
    } else {
        track
    };
    let estimate: Result<LeverEstimate, lever::LeverError> =
        lever::estimate(&rotated, windows, belief.wheelbase, 0.95);
    let est = estimate.as_ref().ok();
    let ambiguity = ambiguity.as_deref();
    let (lever_arm, source, how) = match (&declared, est) {
        (Some((l, _, src, how)), Some(e)) => {
            declared_or_estimate(s, (*l, *src, how), e, &mut diags)
        }
        (Some((l, _, src, how)), None) => (*l, *src, how.clone()),
        (None, Some(_)) if !s.apply_estimate => (
            [0.0; 2],
            FrameSource::None,
            "none (its mounting is the trajectory method's to estimate)".to_string(),
        ),
        (None, Some(e)) => undeclared_estimate(s, e, ambiguity, &mut diags),
        (None, None) => unestimated(s, ambiguity, estimate.as_ref().err(), &mut diags),
    };
    let moved = if lever_arm != [0.0; 2] {
        lever::to_axle(&rotated, lever_arm, 0.0)
    } else {
        rotated
    };
    let used = (lever_arm, source, how);
    let note = lever_note(s, frame.as_deref(), yaw_offset, &used, est);
    (
        moved,
        SensorFrame {
            lever_arm_m: lever_arm,
            lever_arm_ci95: est.map(|e| e.ci),
            source,
            frame,
            frame_from,
            yaw_offset_deg: yaw_offset.to_degrees(),
            estimated_m: est.map(|e| e.lever_arm_m),
            turns_used: est.map(|e| e.turns_used),
        },
        diags,
        note,
    )
}

/// A lever arm as used: the arm, where it comes from and how that is said.
type UsedLever = ([f64; 2], FrameSource, String);

/// The declared lever arm, yaw, source and its wording: the config's lever arm, the sensor
/// frame being base_link, or tf (`None` when none is declared).
fn declared_lever(
    s: &SensorInput,
    tree: &FrameTree,
    base: &str,
    frame: Option<&str>,
) -> Option<([f64; 2], f64, FrameSource, String)> {
    if let Some(l) = s.lever_cfg {
        return Some((
            l,
            0.0,
            FrameSource::Config,
            format!("config [{}]", s.section),
        ));
    }
    if frame == Some(base) {
        return Some((
            [0.0; 2],
            0.0,
            FrameSource::FrameId,
            format!("its frame is {base}"),
        ));
    }
    let tf = frame
        .filter(|f| *f != base)
        .and_then(|f| tree.lookup(base, f));
    tf.as_ref().map(|l| {
        let t = l.transform.translation;
        let yaw = crate::frames::rpy_deg(&l.transform.rotation)[2].to_radians();
        (
            [t.x, t.y],
            yaw,
            l.source.into(),
            format!("{} {}", l.source.topic(), l.path.join(" → ")),
        )
    })
}

/// A lever arm as text, m.
fn fmt_l(l: [f64; 2]) -> String {
    format!("[{:+.3}, {:+.3}] m", l[0], l[1])
}

/// A spot-turn estimate with its 95 % half-widths as text. The x interval is APPROXIMATE:
/// over simulated sessions it covers about 92 % (925 of 1000, docs/coverage.md), y 95 %.
fn fmt_est(e: &LeverEstimate) -> String {
    format!(
        "{} ± [{:.1}, {:.1}] mm (95 %; x APPROXIMATE, about 92 %) from {} spot turns",
        fmt_l(e.lever_arm_m),
        500.0 * (e.ci[0][1] - e.ci[0][0]),
        500.0 * (e.ci[1][1] - e.ci[1][0]),
        e.turns_used
    )
}

/// The lever arm used when one is declared and the spot turns estimate one: the declared
/// one unless they disagree and the data are preferred (a warning when they disagree).
fn declared_or_estimate(
    s: &SensorInput,
    (l, src, how): ([f64; 2], FrameSource, &String),
    e: &LeverEstimate,
    diags: &mut Vec<Diagnosis>,
) -> UsedLever {
    let apart = ((l[0] - e.lever_arm_m[0]).powi(2) + (l[1] - e.lever_arm_m[1]).powi(2)).sqrt();
    if !(e.outside_region(l, MISMATCH_LEVEL) && apart > LEVER_MISMATCH_M) {
        return (l, src, how.clone());
    }
    let use_data = s.prefer == Prefer::Data;
    diags.push(warn(
        Code::LeverArmMismatch,
        format!(
            "{} {}: the declared lever arm {} ({how}) and the spot turns' {} are {:.1} cm apart; {}",
            s.role,
            s.topic,
            fmt_l(l),
            fmt_est(e),
            100.0 * apart,
            if use_data {
                format!("the estimate is used ([{}] prefer = \"data\")", s.section)
            } else {
                format!("the declared one is used (fix /tf_static, or set [{}] lever_arm_m or prefer = \"data\")", s.section)
            }
        ),
    ));
    if use_data {
        (
            e.lever_arm_m,
            FrameSource::Estimated,
            "the spot turns".to_string(),
        )
    } else {
        (l, src, how.clone())
    }
}

/// The lever arm used when none is declared and the estimate is to be applied: the estimate
/// when clearly off zero (with a warning), else none.
fn undeclared_estimate(
    s: &SensorInput,
    e: &LeverEstimate,
    ambiguity: Option<&str>,
    diags: &mut Vec<Diagnosis>,
) -> UsedLever {
    let size = e.lever_arm_m[0].hypot(e.lever_arm_m[1]);
    if !(e.outside_region([0.0; 2], NONZERO_LEVEL) && size > MIN_LEVER_M) {
        return (
            [0.0; 2],
            FrameSource::None,
            "none (the spot turns show none)".to_string(),
        );
    }
    diags.push(warn(
        Code::LeverArmEstimated,
        format!(
            "{} {}: no lever arm declared{}; the spot turns show the sensor at {}: its poses were moved to the axle midpoint (declare base_link → the sensor's frame in /tf_static or set [{}] lever_arm_m to make it explicit)",
            s.role,
            s.topic,
            ambiguity.map_or(String::new(), |a| format!(" ({a})")),
            fmt_est(e),
            s.section
        ),
    ));
    (
        e.lever_arm_m,
        FrameSource::Estimated,
        "the spot turns".to_string(),
    )
}

/// No lever arm declared or estimable: none, with a warning for the ground truth.
fn unestimated(
    s: &SensorInput,
    ambiguity: Option<&str>,
    err: Option<&lever::LeverError>,
    diags: &mut Vec<Diagnosis>,
) -> UsedLever {
    if s.section == "ground_truth" {
        diags.push(warn(
            Code::LeverArmUnestimated,
            format!(
                "{} {}: no lever arm declared{} and none estimable ({}); its poses are taken as the axle midpoint's",
                s.role,
                s.topic,
                ambiguity.map_or(String::new(), |a| format!(" ({a})")),
                err.map_or(String::new(), |e| e.to_string())
            ),
        ));
    }
    (
        [0.0; 2],
        FrameSource::None,
        "none declared or estimable".to_string(),
    )
}

/// The note saying where the sensor sits and what its poses were moved by.
fn lever_note(
    s: &SensorInput,
    frame: Option<&str>,
    yaw_offset: f64,
    (lever_arm, source, how): &UsedLever,
    est: Option<&LeverEstimate>,
) -> String {
    let sensor = format!(
        "{} sensor{}",
        s.role,
        frame.map_or(String::new(), |f| format!(" {f}"))
    );
    let yawed = if yaw_offset != 0.0 {
        format!(", yawed {:.1}° on the robot", yaw_offset.to_degrees())
    } else {
        String::new()
    };
    match (*source, est) {
        (FrameSource::Estimated, Some(e)) => format!(
            "{sensor}: lever arm {}; poses moved to the axle midpoint",
            fmt_est(e)
        ),
        (FrameSource::None, Some(e)) if !s.apply_estimate => format!(
            "{sensor}: no lever arm declared, its mounting is left to the trajectory method (the spot turns show {})",
            fmt_est(e)
        ),
        (FrameSource::None, Some(e)) => format!(
            "{sensor}: at the axle midpoint (no lever arm declared; the spot turns show {}, not clearly off it)",
            fmt_est(e)
        ),
        (FrameSource::None, None) => format!(
            "{sensor}: at the axle midpoint (no lever arm declared, no spot turns to estimate one)"
        ),
        (_, Some(e)) => format!(
            "{sensor}: lever arm {} from {how}{yawed}; the spot turns show {}",
            fmt_l(*lever_arm),
            fmt_est(e)
        ),
        (_, None) => format!("{sensor}: lever arm {} from {how}{yawed}", fmt_l(*lever_arm)),
    }
}

/// The spot turns of the wheels (segmented with the config's overrides; the gyro and the
/// sensor's track witness hand moves) as lever-arm windows.
pub fn turn_windows(
    wheels: &WheelTrack,
    gyro: Option<&GyroTrack>,
    truth: Option<&PoseTrack>,
    cfg: &Config,
    belief: &WheelParams,
) -> Vec<TurnWindow> {
    if wheels.len() < 10 {
        return Vec::new();
    }
    let seg_cfg = super::session::options(cfg).segment;
    let seg = crate::segment::segment_with(
        wheels,
        crate::segment::Witnesses { gyro, truth },
        belief,
        &seg_cfg,
    );
    lever::turn_windows(&seg, wheels, belief)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tf_topics_and_messages() {
        assert_eq!(tf_topic("/tf_static", "tf2_msgs/msg/TFMessage"), Some(true));
        assert_eq!(tf_topic("/robot/tf", "tf/tfMessage"), Some(false));
        assert_eq!(tf_topic("/tf", "std_msgs/String"), None);
        assert_eq!(tf_topic("/tf_other", "tf2_msgs/TFMessage"), None);
        let f = |v: f64| Value::F64(v);
        let st = |s: &str| Value::String(s.into());
        let strct = |v: Vec<(&str, Value)>| {
            Value::Struct(v.into_iter().map(|(k, v)| (k.into(), v)).collect())
        };
        let msg = strct(vec![(
            "transforms",
            Value::Array(vec![strct(vec![
                ("header", strct(vec![("frame_id", st("base_link"))])),
                ("child_frame_id", st("imu_link")),
                (
                    "transform",
                    strct(vec![
                        (
                            "translation",
                            strct(vec![("x", f(0.1)), ("y", f(0.0)), ("z", f(0.2))]),
                        ),
                        // Roll 180°.
                        (
                            "rotation",
                            strct(vec![
                                ("x", f(1.0)),
                                ("y", f(0.0)),
                                ("z", f(0.0)),
                                ("w", f(0.0)),
                            ]),
                        ),
                    ]),
                ),
            ])]),
        )]);
        let mut seen = FramesSeen::default();
        seen.add_tf_message(&msg, true);
        let tree = seen.tree.build();
        let l = tree.lookup("base_link", "imu_link").unwrap();
        let m = Mounting {
            base_from_imu: l.transform.rotation,
        };
        assert_eq!(m.axis().to_string(), "-z");
        assert_eq!(base_frame(&Config::default(), &tree), "base_link");
    }

    #[test]
    fn a_sensor_frame_is_found_by_the_topic_name() {
        let mut b = FrameTreeBuilder::default();
        let t = Transform::from_tf([0.1, 0.2, 0.0], [0.0, 0.0, 0.0, 1.0]);
        b.add("base_link", "stargazer_link", t, true);
        b.add("base_link", "imu_link", t, true);
        b.add("base_link", "laser", t, true);
        let tree = b.build();
        let input = |topic: &'static str| SensorInput {
            role: "ground truth",
            section: "ground_truth",
            topic,
            frame_cfg: None,
            lever_cfg: None,
            prefer: Prefer::Tf,
            msg_frame: None,
            other_frames: vec!["imu_link"],
            apply_estimate: true,
        };
        let (f, from, _) = sensor_frame_name(&input("/stargazer/pose"), &tree, "base_link");
        assert_eq!(
            (f.as_deref(), from),
            (Some("stargazer_link"), Some("topic_name"))
        );
        let (f, _, _) = sensor_frame_name(&input("/imu/pose"), &tree, "base_link");
        assert_eq!(f, None);
        let (f, from, _) = sensor_frame_name(
            &SensorInput {
                msg_frame: Some("/laser"),
                ..input("/x")
            },
            &tree,
            "base_link",
        );
        assert_eq!(
            (f.as_deref(), from),
            (Some("laser"), Some("child_frame_id"))
        );
    }
}
