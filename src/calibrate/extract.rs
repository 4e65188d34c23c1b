//! From a recording to conditioned signals: role topics are read in one pass (only their
//! chunks), the wanted fields are extracted without decoding the rest, and each role's
//! samples are put in time order, unwrapped and converted to SI units.

use super::config::{AngleUnit, Config, EncoderUnit, TimeSource};
use super::frames::{GyroFrame, SensorFrame};
use super::measure::Signals;
use super::roles::{assign, short_type, EncoderRole, GpsRole, Roles, TopicInfo, TruthRole};
use crate::diagnosis::{warn, Code, Diagnosis};
use crate::frames::lever::TurnWindow;
use crate::frames::FrameTree;
use crate::ingest::{Connection, MessageRef, ReadReport, Recording, TopicFilter};
use crate::model::odometry::wrap_angle;
use crate::model::WheelParams;
use crate::msg::{header_stamp_path, Decoder, Extractor, FieldPath, MsgDefs, Scalar, Value, Wire};
use crate::signals::truth::{filter, reject_outliers, yaw_from_quaternion};
use crate::signals::wheels::{
    from_odometry, integrate_trapezoid, merge_sides, stamp_gaps, ticks_to_rad, unwrap_ticks,
};
use crate::signals::{sort_by_time, GyroTrack, PoseTrack, WheelTrack};
use anyhow::{anyhow, Context, Result};
use std::collections::{BTreeMap, HashMap};
use std::ops::ControlFlow;

/// Signals plus what was done to get them.
pub struct Extracted {
    pub signals: Signals,
    pub roles: Roles,
    pub notes: Vec<String>,
    pub warnings: Vec<Diagnosis>,
    /// Messages were lost while reading (exit code 3).
    pub data_loss: bool,
    /// Clock offsets: the ground truth's files from other machines, and the IMU's against the
    /// encoders' ([`super::gyro_clock`]).
    pub clock_offsets: Vec<ClockOffset>,
    /// How the gyro and the pose sensors sit on the robot, as used.
    pub frames: super::frames::Frames,
}

/// A role's track is mostly NaN or infinite: nothing to calibrate from.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("topic {topic}: {bad} of {total} {role} messages have a NaN or infinite {field}; the track is mostly not numbers (check the publisher, or name other fields in the config)")]
pub struct NonFiniteTrack {
    pub topic: String,
    pub field: String,
    pub role: &'static str,
    pub bad: u64,
    pub total: u64,
}

/// A sensor's clock against the robot's encoders: the ground truth's file recorded on
/// another machine, or the IMU's stamps.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ClockOffset {
    /// Whose clock: `ground_truth` or `gyro`.
    pub sensor: &'static str,
    /// The file (several joined with " + ").
    pub file: String,
    /// That sensor's clock minus the encoders', s.
    pub offset_s: f64,
    /// 95 % interval of the offset, s (`null` when not estimated, too few turns/stops, or
    /// the optimum at the edge of the search).
    pub ci95: Option<[f64; 2]>,
    /// `estimated` from the motion or given in the config (`[time] ground_truth_offset_s`).
    pub source: &'static str,
    /// Whether the sensor's times were corrected by it.
    pub applied: bool,
}

/// Smallest estimated offset that is corrected, s: below it the ground truth is used as
/// recorded (a few ms shift the stop averages by far less than their noise).
pub const MIN_OFFSET_CORRECTION_S: f64 = 0.003;

/// Topic list with JointState joint names (from the first message of each JointState topic).
pub fn topic_infos(rec: &Recording) -> Vec<TopicInfo> {
    let mut out: Vec<TopicInfo> = Vec::new();
    for c in rec.connections() {
        if let Some(t) = out.iter_mut().find(|t| t.name == c.topic) {
            t.count += c.message_count;
            continue;
        }
        let joint_names = (short_type(&c.msgtype) == "sensor_msgs/JointState")
            .then(|| first_joint_names(rec, &c.topic))
            .flatten();
        let fields = c
            .definitions()
            .map_or(Vec::new(), |(d, _)| numeric_fields(&d));
        out.push(TopicInfo {
            name: c.topic.clone(),
            msgtype: c.msgtype.clone(),
            count: c.message_count,
            joint_names,
            fields,
        });
    }
    out
}

/// The numeric scalar fields of a message outside its header, with their types, depth first
/// in definition order (at most 64, nested at most 4 deep): the candidates for a field path.
fn numeric_fields(defs: &MsgDefs) -> Vec<(String, &'static str)> {
    use crate::msg::{Card, TypeRef};
    fn walk(
        defs: &MsgDefs,
        def: &crate::msg::MsgDef,
        prefix: &str,
        depth: usize,
        out: &mut Vec<(String, &'static str)>,
    ) {
        for f in def.fields.iter().filter(|f| f.card == Card::Scalar) {
            if out.len() >= 64 {
                return;
            }
            let path = format!("{prefix}{}", f.name);
            match &f.ty {
                TypeRef::Prim(p) => out.push((path, p.name())),
                TypeRef::Msg(m) if depth < 4 && !m.ends_with("/Header") => {
                    if let Some(d) = defs.get(m) {
                        walk(defs, d, &format!("{path}."), depth + 1, out);
                    }
                }
                _ => {}
            }
        }
    }
    let mut out = Vec::new();
    walk(defs, defs.root_def(), "", 0, &mut out);
    out
}

/// The smallest and largest value of each numeric field of topic `t` (`t.fields`, in order;
/// None for a field without a finite value) over its first `limit` messages: the ranges
/// `odocal init` shows its candidates with.
pub fn field_ranges(rec: &Recording, t: &TopicInfo, limit: usize) -> Vec<Option<(f64, f64)>> {
    let mut out: Vec<Option<(f64, f64)>> = vec![None; t.fields.len()];
    let Ok(paths) = t
        .fields
        .iter()
        .map(|f| FieldPath::parse(&f.0))
        .collect::<std::result::Result<Vec<_>, _>>()
    else {
        return out;
    };
    let mut ex: Option<Extractor> = None;
    let mut seen = 0;
    let _ = rec.read(&TopicFilter::topics([t.name.as_str()]), |m| {
        if ex.is_none() {
            ex = m.connection.definitions().ok().and_then(|(defs, _)| {
                let wire = Wire::from_message_encoding(&m.connection.message_encoding).ok()?;
                Extractor::compile(&defs, wire, &paths).ok()
            });
        }
        let Some(e) = &ex else {
            return ControlFlow::Break(());
        };
        let mut vals = vec![Scalar::Missing; paths.len()];
        if e.extract(m.data, &mut vals).is_ok() {
            for (o, v) in out.iter_mut().zip(&vals) {
                if let Some(x) = as_f64(v).filter(|x| x.is_finite()) {
                    *o = Some(o.map_or((x, x), |(a, b)| (a.min(x), b.max(x))));
                }
            }
        }
        seen += 1;
        if seen >= limit {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    });
    out
}

/// The lengths of the `position` and `velocity` arrays of a JointState topic's first message.
pub fn first_joint_arrays(rec: &Recording, topic: &str) -> Option<(usize, usize)> {
    let mut out = None;
    let _ = rec.read(&TopicFilter::topics([topic]), |m| {
        let decoded = m.connection.definitions().ok().and_then(|(defs, _)| {
            let wire = Wire::from_message_encoding(&m.connection.message_encoding).ok()?;
            Decoder::new(&defs, wire).ok()?.decode(m.data).ok()
        });
        let len = |v: &Value, k: &str| match v.get(k) {
            Some(Value::Array(a)) => a.len(),
            _ => 0,
        };
        out = decoded.map(|v| (len(&v, "position"), len(&v, "velocity")));
        ControlFlow::Break(())
    });
    out
}

fn first_joint_names(rec: &Recording, topic: &str) -> Option<Vec<String>> {
    let mut names = None;
    let _ = rec.read(&TopicFilter::topics([topic]), |m| {
        let decoded = m.connection.definitions().ok().and_then(|(defs, _)| {
            let wire = Wire::from_message_encoding(&m.connection.message_encoding).ok()?;
            Decoder::new(&defs, wire).ok()?.decode(m.data).ok()
        });
        if let Some(Value::Struct(fields)) = decoded {
            if let Some((_, Value::Array(a))) = fields.iter().find(|(k, _)| &**k == "name") {
                names = Some(
                    a.iter()
                        .filter_map(|v| match v {
                            Value::String(s) => Some(s.clone()),
                            _ => None,
                        })
                        .collect(),
                );
            }
        }
        ControlFlow::Break(())
    });
    names
}

fn as_f64(s: &Scalar) -> Option<f64> {
    match *s {
        Scalar::F64(v) => Some(v),
        Scalar::I64(v) => Some(v as f64),
        Scalar::U64(v) => Some(v as f64),
        Scalar::Bool(b) => Some(b as u8 as f64),
        _ => None,
    }
}

fn as_i64(s: &Scalar) -> Option<i64> {
    match *s {
        Scalar::I64(v) => Some(v),
        Scalar::U64(v) => Some(v as i64),
        Scalar::F64(v) if v.fract() == 0.0 => Some(v as i64),
        _ => None,
    }
}

/// What one role reads from a connection: field paths after the stamp.
#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug)]
enum Role {
    Encoder,
    /// One wheel of encoders published each on its own topic.
    WheelLeft,
    WheelRight,
    Gyro,
    Truth,
    Reference,
    Gps,
}

/// The NavSatFix fields read (after the stamp).
const GPS_FIELDS: [&str; 7] = [
    "status.status",
    "latitude",
    "longitude",
    "altitude",
    "position_covariance[0]",
    "position_covariance[4]",
    "position_covariance_type",
];

impl Role {
    fn name(self) -> &'static str {
        match self {
            Role::Encoder => "encoder",
            Role::WheelLeft => "left wheel",
            Role::WheelRight => "right wheel",
            Role::Gyro => "gyro",
            Role::Truth => "ground truth",
            Role::Reference => "reference",
            Role::Gps => "GPS",
        }
    }
}

struct Plan {
    role: Role,
    extractor: Extractor,
    has_stamp: bool,
    quaternion: bool,
    fields: usize,
    /// The field paths after the stamp, in order (for messages about them).
    names: Vec<String>,
}

fn paths(list: &[String]) -> Result<Vec<FieldPath>> {
    list.iter()
        .map(|p| FieldPath::parse(p).map_err(|e| anyhow!("field path `{p}`: {e}")))
        .collect()
}

/// Compiles the extraction plan of a role for one connection.
fn plan_for(
    defs: &MsgDefs,
    wire: Wire,
    role: Role,
    fields: &[String],
    quaternion_field: Option<&str>,
    time: TimeSource,
) -> Result<Plan> {
    let stamp = match time {
        TimeSource::Header => header_stamp_path(defs),
        TimeSource::Log => None,
    };
    let mut list: Vec<FieldPath> = Vec::new();
    if let Some(s) = &stamp {
        list.push(s.clone());
    }
    list.extend(paths(fields)?);
    let mut quaternion = false;
    if let Some(q) = quaternion_field {
        let qp = paths(&[
            format!("{q}.x"),
            format!("{q}.y"),
            format!("{q}.z"),
            format!("{q}.w"),
        ])?;
        let mut with_q = list.clone();
        with_q.extend(qp);
        if let Ok(ex) = Extractor::compile(defs, wire, &with_q) {
            quaternion = true;
            let mut names = fields.to_vec();
            names.extend(["x", "y", "z", "w"].map(|c| format!("{q}.{c}")));
            return Ok(Plan {
                role,
                extractor: ex,
                has_stamp: stamp.is_some(),
                quaternion,
                fields: fields.len() + 4,
                names,
            });
        }
        list.extend(paths(&[q.to_string()])?);
    }
    let n = list.len() - stamp.is_some() as usize;
    let extractor = Extractor::compile(defs, wire, &list).map_err(|e| anyhow!("{e}"))?;
    let mut names = fields.to_vec();
    names.extend(quaternion_field.map(str::to_string));
    Ok(Plan {
        role,
        extractor,
        has_stamp: stamp.is_some(),
        quaternion,
        fields: n,
        names,
    })
}

/// Notes and warnings gathered on the way, each list in the order met.
#[derive(Default)]
struct Log {
    notes: Vec<String>,
    warnings: Vec<Diagnosis>,
}

/// Reads the role topics of `rec` and conditions them.
pub fn extract(
    rec: &Recording,
    cfg: &Config,
    belief: &WheelParams,
    quiet: bool,
) -> Result<Extracted> {
    let infos = topic_infos(rec);
    let roles = assign(&infos, cfg)?;
    let mut log = Log::default();
    let enc = role_notes(&roles, &infos, &mut log.notes)?;
    let plans = plans(rec, &roles, &enc, cfg.time.source, &mut log.notes)?;
    let (mut raw, report) = read_raw(rec, &plans, enc.unit, quiet)?;
    read_diagnoses(&report, &raw, &mut log.warnings)?;
    log_time_diagnosis(&plans, cfg.time.source, &mut log.warnings);
    let ctx = Ctx {
        rec,
        cfg,
        belief,
        roles: &roles,
        enc: &enc,
    };
    let wheels = ctx.wheels(&raw, &mut log)?;
    let tree = std::mem::take(&mut raw.seen.tree).build();
    let (mut gyro, gyro_frame) = ctx.gyro(&raw, &tree, &wheels, &mut log);
    let mut truth =
        (roles.ground_truth.as_ref()).and_then(|tr| truth_track(&raw.truth, tr, &mut log.notes));
    let reference = (roles.reference.as_ref())
        .and_then(|tr| reference_track(&raw.reference, tr, &mut log.warnings));
    let gps = (roles.gps.as_ref()).map(|g| gps_track(rec, &raw, g, (cfg, &tree), &mut log));
    let mut clock_offsets = ctx.clock_offsets(&wheels, truth.as_mut(), &mut log);
    // The IMU's clock against the encoders', once: everything after reads corrected rates.
    if let (Some(g), Some(role)) = (gyro.as_mut(), roles.gyro.as_ref()) {
        let file = files_label(rec, &role.topic);
        clock_offsets.extend(super::gyro_clock::decide(
            file,
            &wheels,
            g,
            belief,
            &mut log.notes,
        ));
    }
    side_diagnosis(
        &ctx,
        &wheels,
        (gyro.as_ref(), truth.as_ref()),
        &mut log.warnings,
    );
    // The pose sensors moved to the axle midpoint.
    let ([truth, reference], [truth_frame, reference_frame]) =
        if truth.is_some() || reference.is_some() {
            let windows = super::frames::turn_windows(
                &wheels,
                gyro.as_ref(),
                truth.as_ref().or(reference.as_ref()),
                cfg,
                belief,
            );
            ctx.pose_frames([truth, reference], &raw.seen, &tree, &windows, &mut log)
        } else {
            ([truth, reference], [None, None])
        };
    Ok(Extracted {
        signals: Signals {
            wheels,
            gyro,
            truth,
            reference,
            gps,
        },
        roles,
        notes: log.notes,
        warnings: log.warnings,
        data_loss: report.data_loss,
        clock_offsets,
        frames: super::frames::Frames {
            gyro: gyro_frame,
            ground_truth: truth_frame,
            reference: reference_frame,
        },
    })
}

/// The encoder role (an error listing the candidates when there is none), with a note per
/// role found pushed to `notes`.
fn role_notes(roles: &Roles, infos: &[TopicInfo], notes: &mut Vec<String>) -> Result<EncoderRole> {
    let enc = roles
        .encoder
        .clone()
        .ok_or_else(|| anyhow!("{}", super::roles::no_encoder_message(infos)))?;
    notes.push(format!(
        "wheel encoders: {} ({})",
        enc.describe(),
        enc.reason
    ));
    if let Some(g) = &roles.gyro {
        notes.push(format!("gyro: {} {} ({})", g.topic, g.rate, g.reason));
    }
    if let Some(t) = &roles.ground_truth {
        notes.push(format!("ground truth: {} ({})", t.topic, t.reason));
    }
    if let Some(t) = &roles.reference {
        notes.push(format!("moving reference: {} ({})", t.topic, t.reason));
    }
    if let Some(g) = &roles.gps {
        notes.push(format!("GPS: {} ({})", g.topic, g.reason));
    }
    Ok(enc)
}

/// How the connections are read: role plans, tf decoders and frame-name extractors by
/// connection id, and the topics to read.
#[derive(Default)]
struct Plans {
    roles: HashMap<u32, Plan>,
    tf: HashMap<u32, (Decoder, bool)>,
    frames: HashMap<u32, Extractor>,
    topics: Vec<String>,
    /// Encoder topics read without a header stamp (stamped by log time).
    log_time_encoders: Vec<String>,
    /// Other role topics read with header stamps.
    stamped_topics: Vec<String>,
}

/// The role a topic is read for, its field paths and its quaternion field (`None` when it
/// has no role).
fn role_fields(
    topic: &str,
    enc: &EncoderRole,
    roles: &Roles,
) -> Option<(Role, Vec<String>, Option<String>)> {
    if let Some(rt) = &enc.right_topic {
        // Each wheel on its own topic (both names equal are one topic: config check).
        if topic == enc.topic {
            return Some((Role::WheelLeft, vec![enc.left.clone()], None));
        }
        if topic == rt {
            return Some((Role::WheelRight, vec![enc.right.clone()], None));
        }
    }
    if topic == enc.topic {
        Some(match enc.unit {
            EncoderUnit::Odometry => (
                Role::Encoder,
                vec!["pose.pose.position.x".into(), "pose.pose.position.y".into()],
                Some("pose.pose.orientation".into()),
            ),
            _ => (
                Role::Encoder,
                vec![enc.left.clone(), enc.right.clone()],
                None,
            ),
        })
    } else if let Some(g) = roles.gyro.as_ref().filter(|g| g.topic == topic) {
        Some((Role::Gyro, g.fields(), None))
    } else if roles.gps.as_ref().is_some_and(|g| g.topic == topic) {
        Some((
            Role::Gps,
            GPS_FIELDS.iter().map(|s| s.to_string()).collect(),
            None,
        ))
    } else if let Some(t) = roles.reference.as_ref().filter(|t| t.topic == topic) {
        Some((
            Role::Reference,
            vec![t.x.clone(), t.y.clone()],
            Some(t.yaw.clone()),
        ))
    } else {
        roles
            .ground_truth
            .as_ref()
            .filter(|t| t.topic == topic)
            .map(|t| {
                (
                    Role::Truth,
                    vec![t.x.clone(), t.y.clone()],
                    Some(t.yaw.clone()),
                )
            })
    }
}

/// The decoder of a tf connection and whether it is static (`None` for other topics, and for
/// one that cannot be decoded: tf is optional).
fn tf_decoder(c: &Connection) -> Option<(Decoder, bool)> {
    let is_static = super::frames::tf_topic(&c.topic, &c.msgtype)?;
    let (defs, _) = c.definitions().ok()?;
    let wire = Wire::from_message_encoding(&c.message_encoding).ok()?;
    Some((Decoder::new(&defs, wire).ok()?, is_static))
}

/// The extractor of the sensor's frame name for a role's messages, if the role has one.
fn frame_extractor(defs: &MsgDefs, wire: Wire, role: Role) -> Option<Extractor> {
    // The sensor's frame: the Imu's and NavSatFix's header.frame_id, a pose's child_frame_id.
    let field = match role {
        Role::Gyro | Role::Gps => Some("header.frame_id"),
        Role::Truth | Role::Reference => Some("child_frame_id"),
        Role::Encoder | Role::WheelLeft | Role::WheelRight => None,
    };
    field
        .and_then(|f| FieldPath::parse(f).ok())
        .and_then(|f| Extractor::compile(defs, wire, &[f]).ok())
}

/// The reading plans of all connections of `rec`; notes the role topics without header stamps.
fn plans(
    rec: &Recording,
    roles: &Roles,
    enc: &EncoderRole,
    time: TimeSource,
    notes: &mut Vec<String>,
) -> Result<Plans> {
    let mut out = Plans::default();
    for c in rec.connections() {
        let Some((role, fields, q)) = role_fields(&c.topic, enc, roles) else {
            if let Some(d) = tf_decoder(c) {
                out.tf.insert(c.id, d);
                out.topics.push(c.topic.clone());
            }
            continue;
        };
        let (defs, _) = c
            .definitions()
            .map_err(|e| anyhow!("topic {} ({}): {e}", c.topic, c.msgtype))?;
        let wire = Wire::from_message_encoding(&c.message_encoding)
            .map_err(|e| anyhow!("topic {}: {e}", c.topic))?;
        if let Some(ex) = frame_extractor(&defs, wire, role) {
            out.frames.insert(c.id, ex);
        }
        let encoder = matches!(role, Role::Encoder | Role::WheelLeft | Role::WheelRight);
        let plan = plan_for(&defs, wire, role, &fields, q.as_deref(), time).with_context(|| {
            let seen = numeric_fields(&defs);
            let list: Vec<String> = seen.iter().map(|(p, t)| format!("{p} ({t})")).collect();
            match encoder {
                true if !list.is_empty() => format!(
                    "topic {} ({}): its numeric fields are {}; name the [encoder] fields among them",
                    c.topic,
                    c.msgtype,
                    list.join(", ")
                ),
                _ => format!("topic {} ({})", c.topic, c.msgtype),
            }
        })?;
        let list = match (plan.has_stamp, encoder) {
            (false, true) => Some(&mut out.log_time_encoders),
            (true, false) => Some(&mut out.stamped_topics),
            _ => None,
        };
        if let Some(l) = list.filter(|l| !l.contains(&c.topic)) {
            l.push(c.topic.clone());
        }
        if !plan.has_stamp {
            notes.push(format!("{}: no header stamp, log time used", c.topic));
        }
        out.roles.insert(c.id, plan);
        out.topics.push(c.topic.clone());
    }
    Ok(out)
}

/// A pose sample: time, x, y, yaw as recorded.
type RawPose = (i64, f64, f64, f64);

/// The samples of each role as read (before time order and units), the frames seen, and
/// what was skipped.
#[derive(Default)]
struct Raw {
    enc_t: Vec<i64>,
    enc_v: Vec<[f64; 4]>,
    tick_raw: Vec<[i64; 2]>,
    /// Each wheel's samples when each has its own topic (left, right).
    sides: [SideRaw; 2],
    gyro: GyroTrack,
    gyro_w: Vec<[f64; 3]>,
    seen: super::frames::FramesSeen,
    /// Messages per topic that reached their role.
    role_messages: HashMap<String, (Role, u64)>,
    /// Messages with non-finite values per (topic, field).
    nonfinite: BTreeMap<(String, String), u64>,
    truth: Vec<RawPose>,
    reference: Vec<RawPose>,
    gps: Vec<(i64, [f64; 5])>,
    gps_msgs: usize,
    gps_no_fix: usize,
    gps_non_finite: usize,
    missing: HashMap<&'static str, u64>,
    bad: u64,
    first_error: Option<String>,
}

/// One wheel's samples from its own topic as read: stamps, and counts (ticks) or numbers.
#[derive(Default)]
struct SideRaw {
    t: Vec<i64>,
    counts: Vec<i64>,
    values: Vec<f64>,
}

/// The raw samples of one pass over the role and tf topics, and the reader's report.
fn read_raw(
    rec: &Recording,
    plans: &Plans,
    unit: EncoderUnit,
    quiet: bool,
) -> Result<(Raw, ReadReport)> {
    let total: u64 = rec
        .connections()
        .iter()
        .filter(|c| plans.roles.contains_key(&c.id) || plans.tf.contains_key(&c.id))
        .map(|c| c.message_count)
        .sum();
    let bar = progress(total, quiet);
    let mut raw = Raw::default();
    let mut n = 0u64;
    let report = rec.read(&TopicFilter::topics(plans.topics.iter().cloned()), |m| {
        n += 1;
        if n.is_multiple_of(65536) {
            bar.set_position(n);
        }
        let id = m.connection.id;
        if let Some((d, is_static)) = plans.tf.get(&id) {
            if let Ok(v) = d.decode(m.data) {
                raw.seen.add_tf_message(&v, *is_static);
            }
        } else if let Some(p) = plans.roles.get(&id) {
            raw.message(p, plans.frames.get(&id), &m, unit);
        }
        ControlFlow::Continue(())
    })?;
    bar.finish_and_clear();
    Ok((raw, report))
}

impl Raw {
    /// Takes one message of a role's connection (plan `p`, frame-name extractor `frame`).
    fn message(&mut self, p: &Plan, frame: Option<&Extractor>, m: &MessageRef, unit: EncoderUnit) {
        if let Some(ex) = frame {
            self.frame_name(p.role, ex, m.data);
        }
        let k = p.has_stamp as usize + p.fields;
        let mut out = [Scalar::Missing; 10];
        if let Err(e) = p.extractor.extract(m.data, &mut out[..k]) {
            self.bad += 1;
            if self.first_error.is_none() {
                self.first_error = Some(format!(
                    "topic {} at log time {} ns: {e}",
                    m.connection.topic, m.log_time_ns
                ));
            }
            return;
        }
        let t = if p.has_stamp {
            as_i64(&out[0]).unwrap_or(m.log_time_ns as i64)
        } else {
            m.log_time_ns as i64
        };
        let v = &out[p.has_stamp as usize..k];
        self.role_messages
            .entry(m.connection.topic.clone())
            .or_insert((p.role, 0))
            .1 += 1;
        // A GPS without a fix publishes NaN positions (status −1): the GPS track counts and
        // diagnoses them itself (gps-no-fix, gps-non-finite), and they end no calibration.
        if let Some(i) = v
            .iter()
            .position(|x| matches!(x, Scalar::F64(f) if !f.is_finite()))
            .filter(|_| p.role != Role::Gps)
        {
            *self
                .nonfinite
                .entry((m.connection.topic.clone(), p.names[i].clone()))
                .or_default() += 1;
            return;
        }
        match p.role {
            Role::Encoder => self.encoder(unit, t, v),
            Role::WheelLeft => self.side(0, unit, t, &v[0]),
            Role::WheelRight => self.side(1, unit, t, &v[0]),
            Role::Gyro => self.gyro(t, v),
            Role::Gps => self.gps(t, v),
            Role::Truth | Role::Reference => self.pose(p, t, v),
        }
    }

    /// Keeps the first frame name a gyro, GPS or pose message carries.
    fn frame_name(&mut self, role: Role, ex: &Extractor, data: &[u8]) {
        let slot = match role {
            Role::Gyro => &mut self.seen.imu_frame,
            Role::Truth => &mut self.seen.truth_frame,
            Role::Reference => &mut self.seen.reference_frame,
            Role::Gps => &mut self.seen.gps_frame,
            Role::Encoder | Role::WheelLeft | Role::WheelRight => &mut None,
        };
        if slot.is_none() {
            let mut out = [Scalar::Missing];
            if ex.extract(data, &mut out).is_ok() {
                if let Scalar::Str(f) = out[0] {
                    *slot = Some(f.to_string());
                }
            }
        }
    }

    /// Takes the encoder fields of one message: ticks, wheel rad or m, or odometry.
    fn encoder(&mut self, unit: EncoderUnit, t: i64, v: &[Scalar]) {
        if unit == EncoderUnit::Ticks {
            match (as_i64(&v[0]), as_i64(&v[1])) {
                (Some(l), Some(r)) => {
                    self.enc_t.push(t);
                    self.tick_raw.push([l, r]);
                }
                _ => *self.missing.entry("encoder").or_default() += 1,
            }
            return;
        }
        let vals: Option<Vec<f64>> = v.iter().map(as_f64).collect();
        match vals {
            Some(vals) => {
                let mut a = [0.0; 4];
                if unit == EncoderUnit::Odometry {
                    a = [
                        vals[0],
                        vals[1],
                        yaw_from_quaternion(vals[2], vals[3], vals[4], vals[5]),
                        0.0,
                    ];
                } else {
                    a[0] = vals[0];
                    a[1] = vals[1];
                }
                self.enc_t.push(t);
                self.enc_v.push(a);
            }
            None => *self.missing.entry("encoder").or_default() += 1,
        }
    }

    /// Takes one wheel's field from its own topic (`side` 0 left, 1 right): a count for
    /// ticks, else a number.
    fn side(&mut self, side: usize, unit: EncoderUnit, t: i64, v: &Scalar) {
        let s = &mut self.sides[side];
        let ok = if unit == EncoderUnit::Ticks {
            as_i64(v).map(|c| s.counts.push(c)).is_some()
        } else {
            as_f64(v).map(|x| s.values.push(x)).is_some()
        };
        if ok {
            s.t.push(t);
        } else {
            *self.missing.entry("encoder").or_default() += 1;
        }
    }

    /// Takes the gyro fields of one message: three rates, or one yaw rate.
    fn gyro(&mut self, t: i64, v: &[Scalar]) {
        if v.len() == 3 {
            match (as_f64(&v[0]), as_f64(&v[1]), as_f64(&v[2])) {
                (Some(x), Some(y), Some(z)) => {
                    self.gyro.t_ns.push(t);
                    self.gyro_w.push([x, y, z]);
                }
                _ => *self.missing.entry("gyro").or_default() += 1,
            }
            return;
        }
        match as_f64(&v[0]) {
            Some(r) => {
                self.gyro.t_ns.push(t);
                self.gyro.rate.push(r);
            }
            None => *self.missing.entry("gyro").or_default() += 1,
        }
    }

    /// Takes one NavSatFix: a fix with its variances, or counts it as without fix or invalid.
    fn gps(&mut self, t: i64, v: &[Scalar]) {
        self.gps_msgs += 1;
        let status = as_i64(&v[0]);
        let vals: Option<Vec<f64>> = v[1..].iter().map(as_f64).collect();
        match (status, vals) {
            (Some(s), _) if s < 0 => self.gps_no_fix += 1,
            (Some(_), Some(vals)) => {
                let fix = crate::model::geodesy::Geodetic::new(vals[0], vals[1], vals[2]);
                if !fix.is_valid() {
                    self.gps_non_finite += 1;
                } else {
                    // position_covariance is ENU, row-major; type 0: unknown.
                    let known = vals[5] > 0.0;
                    let var = |x: f64| {
                        if known && x.is_finite() && x > 0.0 {
                            x
                        } else {
                            f64::NAN
                        }
                    };
                    self.gps
                        .push((t, [vals[0], vals[1], vals[2], var(vals[3]), var(vals[4])]));
                }
            }
            _ => *self.missing.entry("GPS").or_default() += 1,
        }
    }

    /// Takes one ground-truth or reference pose: x, y and the yaw or its quaternion.
    fn pose(&mut self, p: &Plan, t: i64, v: &[Scalar]) {
        let vals: Option<Vec<f64>> = v.iter().map(as_f64).collect();
        let (sink, what) = if p.role == Role::Truth {
            (&mut self.truth, "ground truth")
        } else {
            (&mut self.reference, "reference")
        };
        match vals {
            Some(vals) => {
                let yaw = if p.quaternion {
                    yaw_from_quaternion(vals[2], vals[3], vals[4], vals[5])
                } else {
                    vals[2]
                };
                sink.push((t, vals[0], vals[1], yaw));
            }
            None => *self.missing.entry(what).or_default() += 1,
        }
    }
}

/// Nothing, after pushing the warnings about what was lost or skipped while reading; an
/// error when a track is mostly not numbers.
fn read_diagnoses(report: &ReadReport, raw: &Raw, warnings: &mut Vec<Diagnosis>) -> Result<()> {
    for w in &report.warnings {
        warnings.push(warn(Code::IngestWarning, w.to_string()));
    }
    if raw.bad > 0 {
        warnings.push(warn(
            Code::UndecodableMessages,
            format!(
                "{} message(s) could not be decoded and were skipped; first: {}",
                raw.bad,
                raw.first_error.as_deref().unwrap_or_default()
            ),
        ));
    }
    for (role, k) in &raw.missing {
        warnings.push(warn(Code::MissingFields, format!("{k} {role} message(s) lack the configured fields (e.g. a joint missing after a restart) and were skipped")));
    }
    non_finite_check(&raw.nonfinite, &raw.role_messages, warnings)
}

/// One wheel's samples in time order: stamps and counts (ticks) or numbers (other units).
struct SideSamples<'a> {
    t: &'a [i64],
    counts: &'a [i64],
    values: &'a [f64],
}

impl<'a> SideSamples<'a> {
    fn new(t: &'a [i64], counts: &'a [i64], values: &'a [f64]) -> Self {
        SideSamples { t, counts, values }
    }
}

/// A warning when a speed's stamps (`t`, sorted) have gaps beyond a few nominal periods: the
/// trapezoid bridges them with a straight line between the speeds either side.
fn velocity_gaps(t: &[i64], rate: &[f64], what: &str, warnings: &mut Vec<Diagnosis>) {
    let Some(g) = stamp_gaps(t).filter(|g| !g.gaps.is_empty()) else {
        return;
    };
    let largest = g.gaps.iter().map(|x| x.1).fold(0.0, f64::max);
    let moving: Vec<&(usize, f64)> = (g.gaps.iter())
        .filter(|(i, _)| rate[*i].abs().max(rate[i - 1].abs()) > 1e-3)
        .collect();
    let bridged: f64 = moving
        .iter()
        .map(|&&(i, d)| 0.5 * (rate[i] + rate[i - 1]) * d)
        .map(f64::abs)
        .sum();
    warnings.push(warn(Code::EncoderGaps, format!(
        "{what}: speeds with {} gap(s) in the stamps longer than {} nominal periods of {:.1} ms (largest {:.2} s), {} of them while the wheel turned: integrated across them as a straight line between the speeds either side ({bridged:.3} rad of rotation); the motion inside a gap is not known, so runs across them are less accurate",
        g.gaps.len(), crate::signals::wheels::GAP_PERIODS, g.nominal_s * 1e3, largest, moving.len()
    )));
}

/// An `encoder-log-time` diagnosis when encoder topics have no header stamp and are stamped
/// by log time while other role topics use header stamps.
fn log_time_diagnosis(plans: &Plans, time: TimeSource, warnings: &mut Vec<Diagnosis>) {
    if plans.log_time_encoders.is_empty() || time == TimeSource::Log {
        return;
    }
    let stamped = &plans.stamped_topics;
    let others = if stamped.is_empty() {
        String::new()
    } else {
        format!(
            ", while {} use their header stamps (the sensor's time, before the transport latency)",
            stamped.join(", ")
        )
    };
    warnings.push(warn(Code::EncoderLogTime, format!(
        "wheel encoders {} carry no header stamp: stamped by the recorder's log time (when each message was recorded){others}; set [time] source = \"log\" to stamp every topic by log time",
        plans.log_time_encoders.join(", ")
    )));
}

/// A diagnosis with the config lines that fix it when the wheels turn against the heading
/// of the ground truth (or else the gyro) as one side counting backwards, both, or left and
/// right swapped ([`crate::signals::wheels::side_check`]).
fn side_diagnosis(
    ctx: &Ctx,
    wheels: &WheelTrack,
    (gyro, truth): (Option<&GyroTrack>, Option<&PoseTrack>),
    warnings: &mut Vec<Diagnosis>,
) {
    use crate::signals::wheels::{side_check, HeadingRef, SideFault};
    if ctx.enc.unit == EncoderUnit::Odometry {
        return; // wheels recovered from odometry cannot turn against it
    }
    let (r, b) = (ctx.belief.mean_radius(), ctx.belief.wheelbase);
    let (check, source) = if let Some(t) = truth.filter(|t| t.len() > 20) {
        let mut heading = Vec::with_capacity(t.len());
        for (i, &y) in t.yaw.iter().enumerate() {
            let prev = if i == 0 {
                y
            } else {
                heading[i - 1] + wrap_angle(y - t.yaw[i - 1])
            };
            heading.push(prev);
        }
        let h = HeadingRef {
            t_ns: &t.t_ns,
            heading: &heading,
            xy: Some((&t.x, &t.y)),
        };
        (side_check(wheels, &h, r, b), "the ground truth")
    } else if let Some(g) = gyro.filter(|g| g.t_ns.len() > 20) {
        let heading = integrate_trapezoid(&g.t_ns, &g.rate);
        let h = HeadingRef {
            t_ns: &g.t_ns,
            heading: &heading,
            xy: None,
        };
        (side_check(wheels, &h, r, b), "the gyro")
    } else {
        return;
    };
    let enc = ctx.enc;
    let fit = format!(
        "against {source}'s heading over {} windows ({:.0} turns), the wheels' difference follows the turning with gain {:+.2} of b/r (R² {:.2}), their sum with {:+.2} (R² {:.2})",
        check.windows,
        check.turned_rad / std::f64::consts::TAU,
        check.diff.0,
        check.diff.1,
        check.sum.0,
        check.sum.1
    );
    let (code, what, fixes) = match check.verdict() {
        SideFault::None | SideFault::Unclear => return,
        SideFault::LeftReversed => (Code::EncoderReversed, "the left wheel's encoder counts backwards (mounted mirrored?)", vec![encoder_lines(enc, false, [true, false])]),
        SideFault::RightReversed => (Code::EncoderReversed, "the right wheel's encoder counts backwards (mounted mirrored?)", vec![encoder_lines(enc, false, [false, true])]),
        SideFault::BothReversed => (Code::EncoderReversed, "both encoders count backwards (the robot drove forward while they counted back)", vec![encoder_lines(enc, false, [true, true])]),
        SideFault::Swapped => (Code::WheelsSwapped, "the left and right wheels are swapped (the robot drove forward but the wheels turn it the other way)", vec![encoder_lines(enc, true, [false, false])]),
        SideFault::SwappedOrBothReversed => (Code::WheelsSwapped, "the left and right wheels are swapped, or both encoders count backwards (the gyro cannot tell which; a ground truth would); or the gyro is mounted upside down", vec![encoder_lines(enc, true, [false, false]), encoder_lines(enc, false, [true, true])]),
    };
    warnings.push(warn(code, format!(
        "{what}: {fit}; E_b, E_d from these wheels mean nothing. Fix it in the config (--config):\n{}",
        fixes.join("\n  or\n")
    )));
}

/// The `[encoder]` section that reads `enc` with left and right swapped and the sides in
/// `flip` negated (two-space indented lines).
fn encoder_lines(enc: &EncoderRole, swap: bool, flip: [bool; 2]) -> String {
    let mut topics = [
        enc.topic.clone(),
        enc.right_topic.clone().unwrap_or_default(),
    ];
    let mut fields = [enc.left.clone(), enc.right.clone()];
    let mut signs = [enc.left_sign, enc.right_sign];
    if swap {
        topics.swap(0, 1);
        fields.swap(0, 1);
        signs.swap(0, 1);
    }
    for (s, f) in signs.iter_mut().zip(flip) {
        if f {
            *s = -*s;
        }
    }
    let mut l = vec!["[encoder]".to_string()];
    if enc.right_topic.is_some() {
        l.push(format!("left_topic = \"{}\"", topics[0]));
        l.push(format!("left_field = \"{}\"", fields[0]));
        l.push(format!("right_topic = \"{}\"", topics[1]));
        l.push(format!("right_field = \"{}\"", fields[1]));
    } else {
        l.push(format!("topic = \"{}\"", enc.topic));
        l.push(format!("left = \"{}\"", fields[0]));
        l.push(format!("right = \"{}\"", fields[1]));
    }
    l.push(format!("unit = \"{}\"", enc.unit.as_str()));
    if enc.unit == EncoderUnit::Ticks {
        l.push(format!("counter_bits = {}", enc.counter_bits));
    }
    for (side, s) in ["left", "right"].iter().zip(signs) {
        if s != 1 {
            l.push(format!("{side}_sign = {s}"));
        }
    }
    l.iter()
        .map(|x| format!("  {x}"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// What every conditioning step reads: the recording, the config, the belief and the roles.
struct Ctx<'a> {
    rec: &'a Recording,
    cfg: &'a Config,
    belief: &'a WheelParams,
    roles: &'a Roles,
    enc: &'a EncoderRole,
}

impl Ctx<'_> {
    /// The encoders' accumulated wheel rotation in time order, each side's sign applied (an
    /// error with fewer than 10 samples).
    fn wheels(&self, raw: &Raw, log: &mut Log) -> Result<WheelTrack> {
        let enc = self.enc;
        let mut w = match enc.right_topic {
            Some(_) => self.side_wheels(raw, log),
            None => self.one_topic_wheels(raw, log),
        };
        if enc.unit == EncoderUnit::Ticks {
            log.notes.push(format!(
                "encoder ticks unwrapped at {} bits, {} ticks/rev",
                enc.counter_bits,
                super::config::fmt_ticks(self.cfg.robot.geometry().ticks_per_rev)
            ));
        }
        for (sign, v, side) in [
            (enc.left_sign, &mut w.left_rad, "left"),
            (enc.right_sign, &mut w.right_rad, "right"),
        ] {
            if sign < 0 {
                v.iter_mut().for_each(|x| *x = -*x);
                log.notes.push(format!(
                    "the {side} encoder negated ([encoder] {side}_sign = -1)"
                ));
            }
        }
        if w.len() < 10 {
            anyhow::bail!(
                "encoder topic {} has {} usable message(s); a calibration needs a log of the robot driving the test runs",
                enc.describe(),
                w.len()
            );
        }
        Ok(w)
    }

    /// Accumulated rotation, rad, of one wheel's samples in time order (`t`, and `counts`
    /// for ticks or `values` for the other units): counters unwrapped, metres over the
    /// wheel's radius, speeds integrated (gaps reported, with `what` naming the wheel).
    fn side_rad(&self, s: SideSamples, radius: f64, what: &str, log: &mut Log) -> Vec<f64> {
        let enc = self.enc;
        match enc.unit {
            EncoderUnit::Ticks => ticks_to_rad(
                &unwrap_ticks(s.counts, enc.counter_bits),
                self.cfg.robot.geometry().ticks_per_rev,
            ),
            EncoderUnit::Rad => s.values.to_vec(),
            EncoderUnit::M => s.values.iter().map(|v| v / radius).collect(),
            EncoderUnit::RadPerS | EncoderUnit::MPerS => {
                let k = if enc.unit == EncoderUnit::MPerS {
                    1.0 / radius
                } else {
                    1.0
                };
                let rate: Vec<f64> = s.values.iter().map(|v| v * k).collect();
                velocity_gaps(s.t, &rate, what, &mut log.warnings);
                integrate_trapezoid(s.t, &rate)
            }
            EncoderUnit::Odometry => unreachable!("odometry is read from one topic"),
        }
    }

    /// Both wheels from one topic.
    fn one_topic_wheels(&self, raw: &Raw, log: &mut Log) -> WheelTrack {
        let (enc, belief) = (self.enc, self.belief);
        let (idx, back) = sort_by_time(&raw.enc_t);
        if back > 0 {
            log.warnings.push(warn(Code::StampsOutOfOrder, format!("encoder stamps went backwards {back} time(s) (clock jump or out-of-order delivery); samples were put in time order")));
        }
        let t_sorted: Vec<i64> = idx.iter().map(|&i| raw.enc_t[i]).collect();
        let enc_v = &raw.enc_v;
        if enc.unit == EncoderUnit::Odometry {
            let odom = PoseTrack {
                t_ns: t_sorted,
                x: idx.iter().map(|&i| enc_v[i][0]).collect(),
                y: idx.iter().map(|&i| enc_v[i][1]).collect(),
                yaw: idx.iter().map(|&i| enc_v[i][2]).collect(),
            };
            log.notes.push("wheel motion recovered from the robot's own wheel odometry through the nominal geometry (an approximation: the controller's own parameters are what E_b, E_d are then relative to)".into());
            return from_odometry(&odom, belief.mean_radius(), belief.wheelbase);
        }
        let side = |k: usize| -> (Vec<i64>, Vec<f64>) {
            if enc.unit == EncoderUnit::Ticks {
                (
                    idx.iter().map(|&i| raw.tick_raw[i][k]).collect(),
                    Vec::new(),
                )
            } else {
                (Vec::new(), idx.iter().map(|&i| enc_v[i][k]).collect())
            }
        };
        let ((lc, lv), (rc, rv)) = (side(0), side(1));
        let what = |s: &str| format!("{} ({s} wheel)", enc.topic);
        let left_rad = self.side_rad(
            SideSamples::new(&t_sorted, &lc, &lv),
            belief.r_left,
            &what("left"),
            log,
        );
        let right_rad = self.side_rad(
            SideSamples::new(&t_sorted, &rc, &rv),
            belief.r_right,
            &what("right"),
            log,
        );
        WheelTrack {
            t_ns: t_sorted,
            left_rad,
            right_rad,
        }
    }

    /// Each wheel from its own topic, in time order and converted, merged at the stamps of
    /// the side with more samples (the other interpolated), with a note saying so and a
    /// warning when the interpolated side has gaps.
    fn side_wheels(&self, raw: &Raw, log: &mut Log) -> WheelTrack {
        let enc = self.enc;
        let topics = [enc.topic.as_str(), enc.right_topic.as_deref().unwrap_or("")];
        let radii = [self.belief.r_left, self.belief.r_right];
        let sides: Vec<(Vec<i64>, Vec<f64>)> = (0..2)
            .map(|k| {
                let s = &raw.sides[k];
                let (idx, back) = sort_by_time(&s.t);
                if back > 0 {
                    log.warnings.push(warn(Code::StampsOutOfOrder, format!("encoder stamps on {} went backwards {back} time(s); samples were put in time order", topics[k])));
                }
                let t: Vec<i64> = idx.iter().map(|&i| s.t[i]).collect();
                let pick = |v: &[i64]| -> Vec<i64> { idx.iter().filter_map(|&i| v.get(i).copied()).collect() };
                let counts = pick(&s.counts);
                let values: Vec<f64> = idx.iter().filter_map(|&i| s.values.get(i).copied()).collect();
                let rad = self.side_rad(SideSamples::new(&t, &counts, &values), radii[k], topics[k], log);
                (t, rad)
            })
            .collect();
        let m = merge_sides((&sides[0].0, &sides[0].1), (&sides[1].0, &sides[1].1));
        let other = 1 - m.base;
        log.notes.push(format!(
            "wheels from two topics merged at the {} stamps of {} ({} of them shared by {}, the rest interpolated linearly; {} outside the span both cover left out)",
            m.track.len(),
            topics[m.base],
            m.shared,
            topics[other],
            m.outside
        ));
        if let Some(g) =
            stamp_gaps(&sides[other].0).filter(|g| !g.gaps.is_empty() && !enc.unit.is_velocity())
        {
            let largest = g.gaps.iter().map(|x| x.1).fold(0.0, f64::max);
            log.warnings.push(warn(Code::EncoderGaps, format!(
                "{}: {} gap(s) in the stamps longer than {} nominal periods of {:.1} ms (largest {:.2} s): its rotation is interpolated linearly across them at {}'s stamps; motion inside a gap is not known",
                topics[other], g.gaps.len(), crate::signals::wheels::GAP_PERIODS, g.nominal_s * 1e3, largest, topics[m.base]
            )));
        }
        m.track
    }

    /// The gyro's yaw rate in time order through its mounting, and its frame (both `None`
    /// without gyro samples).
    fn gyro(
        &self,
        raw: &Raw,
        tree: &FrameTree,
        wheels: &WheelTrack,
        log: &mut Log,
    ) -> (Option<GyroTrack>, Option<GyroFrame>) {
        let gyro = &raw.gyro;
        if gyro.t_ns.is_empty() {
            return (None, None);
        }
        let (idx, back) = sort_by_time(&gyro.t_ns);
        if back > 0 {
            log.warnings.push(warn(
                Code::StampsOutOfOrder,
                format!("gyro stamps went backwards {back} time(s); put in time order"),
            ));
        }
        let t_ns: Vec<i64> = idx.iter().map(|&i| gyro.t_ns[i]).collect();
        let g = (self.roles.gyro.as_ref()).expect("gyro samples come from the gyro role");
        let imu_frame = raw.seen.imu_frame.as_deref();
        if raw.gyro_w.is_empty() {
            let frame = super::frames::scalar_gyro_frame(&g.rate, imu_frame);
            let check =
                super::frames::scalar_rate_check(self.cfg, tree, &g.topic, &g.rate, imu_frame);
            log.warnings.extend(check);
            let rate = idx.iter().map(|&i| gyro.rate[i]).collect();
            return (Some(GyroTrack { t_ns, rate }), Some(frame));
        }
        let w: Vec<[f64; 3]> = idx.iter().map(|&i| raw.gyro_w[i]).collect();
        let imu = super::frames::ImuSamples {
            topic: &g.topic,
            frame: imu_frame,
            t_ns,
            w: &w,
        };
        let (track, frame, diags, note) =
            super::frames::gyro_track(self.cfg, tree, imu, wheels, self.belief);
        log.warnings.extend(diags);
        log.notes.push(note);
        (track, Some(frame))
    }

    /// The clock offsets of the ground truth's files (applied to `truth`), when there is a
    /// ground truth.
    fn clock_offsets(
        &self,
        wheels: &WheelTrack,
        truth: Option<&mut PoseTrack>,
        log: &mut Log,
    ) -> Vec<ClockOffset> {
        match (&self.roles.ground_truth, truth) {
            (Some(tr), Some(track)) => clock_offset(
                self.rec,
                [&self.enc.topic, &tr.topic],
                wheels,
                self.belief,
                track,
                self.cfg.time.ground_truth_offset_s,
                log,
            ),
            _ => Vec::new(),
        }
    }

    /// The ground truth and the reference moved to the axle midpoint, and their frames.
    fn pose_frames(
        &self,
        tracks: [Option<PoseTrack>; 2],
        seen: &super::frames::FramesSeen,
        tree: &FrameTree,
        windows: &[TurnWindow],
        log: &mut Log,
    ) -> ([Option<PoseTrack>; 2], [Option<SensorFrame>; 2]) {
        let (cfg, roles) = (self.cfg, self.roles);
        let imu = seen.imu_frame.clone();
        let [truth, reference] = tracks;
        let sensors = [
            (
                truth,
                roles.ground_truth.as_ref(),
                cfg.ground_truth.as_ref(),
                seen.truth_frame.as_deref(),
                "ground truth",
                "ground_truth",
            ),
            (
                reference,
                roles.reference.as_ref(),
                cfg.reference.as_ref().map(|r| r.as_truth()).as_ref(),
                seen.reference_frame.as_deref(),
                "reference",
                "reference",
            ),
        ]
        .map(|(track, role, c, msg_frame, name, section)| {
            let (Some(track), Some(role)) = (track, role) else {
                return (None, None);
            };
            let input = super::frames::SensorInput {
                role: name,
                section,
                topic: &role.topic,
                frame_cfg: c.and_then(|c| c.frame.as_deref()),
                lever_cfg: c.and_then(|c| c.lever_arm_m),
                prefer: c.map_or(Default::default(), |c| c.prefer),
                msg_frame,
                other_frames: imu.as_deref().into_iter().collect(),
                apply_estimate: section == "ground_truth",
            };
            let (moved, frame, diags, note) =
                super::frames::sensor_track(&input, track, cfg, self.belief, tree, windows);
            log.warnings.extend(diags);
            log.notes.push(note);
            (Some(moved), Some(frame))
        });
        let [(t, tf), (r, rf)] = sensors;
        ([t, r], [tf, rf])
    }
}

/// A pose track in SI units from the raw samples `raw` taken in the order `idx`.
fn pose_track(raw: &[RawPose], idx: &[usize], tr: &TruthRole) -> PoseTrack {
    let s = tr.position_scale;
    let yaw_k = if tr.yaw_unit == AngleUnit::Deg {
        std::f64::consts::PI / 180.0
    } else {
        1.0
    };
    PoseTrack {
        t_ns: idx.iter().map(|&i| raw[i].0).collect(),
        x: idx.iter().map(|&i| raw[i].1 * s).collect(),
        y: idx.iter().map(|&i| raw[i].2 * s).collect(),
        yaw: idx.iter().map(|&i| raw[i].3 * yaw_k).collect(),
    }
}

/// The ground truth in SI units and time order, gross outliers rejected (`None` without
/// samples).
fn truth_track(raw: &[RawPose], tr: &TruthRole, notes: &mut Vec<String>) -> Option<PoseTrack> {
    if raw.is_empty() {
        return None;
    }
    let t: Vec<i64> = raw.iter().map(|s| s.0).collect();
    let (idx, _) = sort_by_time(&t);
    let (track, dropped) = condition_truth(&pose_track(raw, &idx, tr));
    if dropped > 0 {
        notes.push(format!("ground truth: {dropped} gross outlier(s) rejected (jumps beyond what the robot can do)"));
    }
    Some(track)
}

/// The moving reference in SI units and time order only (the trajectory method's χ² test
/// deals with outliers; its mounting and motion are not those of the axle centre); `None`,
/// with a warning, without samples.
fn reference_track(
    raw: &[RawPose],
    tr: &TruthRole,
    warnings: &mut Vec<Diagnosis>,
) -> Option<PoseTrack> {
    if raw.is_empty() {
        warnings.push(warn(
            Code::RoleMissingInRecording,
            format!("reference topic {}: no usable messages", tr.topic),
        ));
        return None;
    }
    let t: Vec<i64> = raw.iter().map(|s| s.0).collect();
    let (idx, back) = sort_by_time(&t);
    if back > 0 {
        warnings.push(warn(
            Code::StampsOutOfOrder,
            format!("reference stamps went backwards {back} time(s); put in time order"),
        ));
    }
    Some(pose_track(raw, &idx, tr))
}

/// The GPS fixes in time order, with the counts of what was dropped and the antenna's
/// position as the recording declares it (with a note saying where it is taken to be).
fn gps_track(
    rec: &Recording,
    raw: &Raw,
    g: &GpsRole,
    (cfg, tree): (&Config, &FrameTree),
    log: &mut Log,
) -> crate::signals::GpsTrack {
    let warnings = &mut log.warnings;
    let gps_raw = &raw.gps;
    let t: Vec<i64> = gps_raw.iter().map(|s| s.0).collect();
    let (idx, back) = sort_by_time(&t);
    if back > 0 {
        warnings.push(warn(
            Code::StampsOutOfOrder,
            format!(
                "GPS stamps on {} went backwards {back} time(s); put in time order",
                g.topic
            ),
        ));
    }
    let col = |k: usize| idx.iter().map(|&i| gps_raw[i].1[k]).collect::<Vec<f64>>();
    let mut track = crate::signals::GpsTrack {
        t_ns: idx.iter().map(|&i| gps_raw[i].0).collect(),
        lat_deg: col(0),
        lon_deg: col(1),
        alt_m: col(2),
        var_east: col(3),
        var_north: col(4),
        topic: g.topic.clone(),
        files: rec
            .files_with_topic(&g.topic)
            .iter()
            .map(|&i| rec.files[i].display().to_string())
            .collect::<Vec<_>>()
            .join(" + "),
        messages: raw.gps_msgs,
        no_fix: raw.gps_no_fix,
        non_finite: raw.gps_non_finite,
        frame: raw.seen.gps_frame.clone(),
        declared_antenna: None,
    };
    track.declared_antenna = declared_antenna(cfg, tree, track.frame.as_deref());
    log.notes.push(antenna_note(&track, cfg));
    track
}

/// The antenna's position as the recording declares it: tf from base_link to the fixes'
/// frame, or nothing to move when that frame is base_link itself.
fn declared_antenna(
    cfg: &Config,
    tree: &crate::frames::FrameTree,
    frame: Option<&str>,
) -> Option<crate::signals::DeclaredAntenna> {
    let frame = frame.filter(|f| !f.is_empty())?;
    let base = super::frames::base_frame(cfg, tree);
    if crate::frames::frame_name(frame) == base {
        return Some(crate::signals::DeclaredAntenna {
            lever_arm_m: [0.0; 2],
            source: "frame_id",
            how: format!("its frame is {base}"),
        });
    }
    let l = tree.lookup(&base, frame)?;
    let t = l.transform.translation;
    Some(crate::signals::DeclaredAntenna {
        lever_arm_m: [t.x, t.y],
        source: match l.source {
            crate::frames::TfSource::TfStatic => "tf_static",
            crate::frames::TfSource::Tf => "tf",
        },
        how: format!("{} {}", l.source.topic(), l.path.join(" → ")),
    })
}

/// The note saying where the GPS antenna is taken to be, and from what.
fn antenna_note(g: &crate::signals::GpsTrack, cfg: &Config) -> String {
    let frame = g.frame.as_deref().unwrap_or("unnamed");
    let fmt = |l: [f64; 2]| format!("[{:+.3}, {:+.3}] m", l[0], l[1]);
    match (cfg.gps.as_ref().and_then(|c| c.lever_arm_m), &g.declared_antenna) {
        (Some(l), Some(d)) => format!(
            "GPS antenna (frame {frame}): {} from config [gps] (the recording declares {} by {})",
            fmt(l),
            fmt(d.lever_arm_m),
            d.how
        ),
        (Some(l), None) => format!("GPS antenna (frame {frame}): {} from config [gps]", fmt(l)),
        (None, Some(d)) => format!("GPS antenna (frame {frame}): {} from {}", fmt(d.lever_arm_m), d.how),
        (None, None) => format!(
            "GPS antenna (frame {frame}): none declared, taken at the axle midpoint (declare base_link → {frame} in /tf_static or set [gps] lever_arm_m)"
        ),
    }
}

/// Non-finite samples were left out of their tracks: a diagnosis per topic, or an error when
/// most of a topic's messages had them.
fn non_finite_check(
    nonfinite: &std::collections::BTreeMap<(String, String), u64>,
    role_messages: &HashMap<String, (Role, u64)>,
    warnings: &mut Vec<Diagnosis>,
) -> Result<()> {
    let mut per_topic: std::collections::BTreeMap<&str, Vec<(&str, u64)>> = Default::default();
    for ((topic, field), n) in nonfinite {
        per_topic.entry(topic).or_default().push((field, *n));
    }
    for (topic, fields) in per_topic {
        let bad: u64 = fields.iter().map(|f| f.1).sum();
        let (role, total) = role_messages
            .get(topic)
            .copied()
            .unwrap_or((Role::Encoder, bad));
        let worst = fields.iter().max_by_key(|f| f.1).map_or("", |f| f.0);
        if 2 * bad > total {
            return Err(NonFiniteTrack {
                topic: topic.to_string(),
                field: worst.to_string(),
                role: role.name(),
                bad,
                total,
            }
            .into());
        }
        let list: Vec<String> = fields.iter().map(|(f, n)| format!("{f} ×{n}")).collect();
        warnings.push(warn(
            Code::NonFiniteSamples,
            format!(
                "topic {topic}: {bad} of {total} {} message(s) had NaN or infinite values ({}) and were dropped",
                role.name(),
                list.join(", ")
            ),
        ));
    }
    Ok(())
}

/// Estimates (or takes from the config) the clock offset of the ground truth's file when it
/// is not a file the encoders are in (`[encoder topic, ground-truth topic]`), and shifts the
/// ground-truth times onto the robot's clock when the offset is worth correcting.
fn clock_offset(
    rec: &Recording,
    [enc_topic, truth_topic]: [&str; 2],
    wheels: &WheelTrack,
    belief: &WheelParams,
    track: &mut PoseTrack,
    configured: Option<f64>,
    log: &mut Log,
) -> Vec<ClockOffset> {
    let Log { notes, warnings } = log;
    let gt_files = rec.files_with_topic(truth_topic);
    let enc_files = rec.files_with_topic(enc_topic);
    let elsewhere = !gt_files.is_empty() && gt_files.iter().all(|i| !enc_files.contains(i));
    let file = files_label(rec, truth_topic);
    if let Some(s) = configured {
        shift_times(track, s);
        notes.push(format!(
            "ground truth clock offset {:+.4} s from the config ([time] ground_truth_offset_s); ground-truth times corrected",
            s
        ));
        return vec![ClockOffset {
            sensor: "ground_truth",
            file,
            offset_s: s,
            ci95: None,
            source: "config",
            applied: true,
        }];
    }
    if !elsewhere {
        return Vec::new();
    }
    estimated_clock_offset(file, wheels, belief, track, notes, warnings)
        .into_iter()
        .collect()
}

/// Moves the track's times back by `s` seconds.
fn shift_times(track: &mut PoseTrack, s: f64) {
    let d = (s * 1e9).round() as i64;
    for t in &mut track.t_ns {
        *t -= d;
    }
}

/// The clock offset of the ground truth's `file` estimated from the motion (`None`, with a
/// warning, when it cannot be); the track's times are corrected when it is worth it.
fn estimated_clock_offset(
    file: String,
    wheels: &WheelTrack,
    belief: &WheelParams,
    track: &mut PoseTrack,
    notes: &mut Vec<String>,
    warnings: &mut Vec<Diagnosis>,
) -> Option<ClockOffset> {
    use crate::signals::clock::{dead_reckon, estimate_offset, OffsetOptions};
    let robot = dead_reckon(wheels, belief.r_left, belief.r_right, belief.wheelbase);
    let e = match estimate_offset(&robot, track, &OffsetOptions::default()) {
        Ok(e) => e,
        Err(err) => {
            warnings.push(warn(Code::ClockOffsetUnestimated, format!(
                "ground truth comes from another file ({file}) but its clock offset against the robot's could not be estimated ({err}); used as recorded (set [time] ground_truth_offset_s if the clocks differ)"
            )));
            return None;
        }
    };
    let ci95 = e.ci95_s.map(|h| [e.offset_s - h, e.offset_s + h]);
    let applied = !e.at_search_limit && e.offset_s.abs() >= MIN_OFFSET_CORRECTION_S;
    let ci_text = e
        .ci95_s
        .map_or("interval unknown: too few turns and stops".into(), |h| {
            format!("95 % ± {:.4} s", h)
        });
    notes.push(format!(
        "ground truth from another file ({file}): its clock is {:+.4} s against the robot's ({ci_text}, from turn rates and starts/stops){}",
        e.offset_s,
        if applied {
            "; ground-truth times corrected"
        } else {
            "; too small to correct"
        }
    ));
    if e.at_search_limit {
        warnings.push(warn(Code::ClockOffsetAtLimit, format!(
            "the clock offset of {file} lies at the edge of the ±{} s search: not corrected; give it as [time] ground_truth_offset_s",
            OffsetOptions::default().max_lag_s
        )));
    } else if applied {
        shift_times(track, e.offset_s);
    }
    Some(ClockOffset {
        sensor: "ground_truth",
        file,
        offset_s: e.offset_s,
        ci95,
        source: "estimated",
        applied: applied && !e.at_search_limit,
    })
}

/// The files that hold `topic`, joined with " + ".
fn files_label(rec: &Recording, topic: &str) -> String {
    rec.files_with_topic(topic)
        .iter()
        .map(|&i| rec.files[i].display().to_string())
        .collect::<Vec<_>>()
        .join(" + ")
}

/// Rejects gross ground-truth outliers (jumps of more than 0.15 m beyond what 1.5 m/s
/// allows); returns the cleaned track and the number dropped.
pub fn condition_truth(track: &PoseTrack) -> (PoseTrack, usize) {
    let keep = reject_outliers(track, 5, 0.15, 1.5);
    let dropped = keep.iter().filter(|k| !**k).count();
    (filter(track, &keep), dropped)
}

/// A progress bar on stderr when it is a terminal and not `quiet`.
pub fn progress(total: u64, quiet: bool) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    if quiet || !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(total);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} reading {pos}/{len} messages [{elapsed_precise}] {wide_bar} {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar
}
