//! Issue 20 item 2: NaN and ±inf samples in the encoder, gyro and ground-truth topics are
//! dropped, counted and diagnosed (`non-finite-samples`); a topic that is mostly non-finite
//! is an error naming the topic and the field.

mod common;

use odocal::calibrate::config::Config;
use odocal::calibrate::extract::NonFiniteTrack;
use odocal::calibrate::session::load_one;
use odocal::diagnosis::Code;
use odocal::sim::mcap_out::write_mcap_file;
use odocal::sim::{simulate, Session, SessionSpec};

fn small() -> Session {
    let mut s = SessionSpec::paper();
    s.seed = 5;
    s.protocols.back_and_forth = 1;
    s.protocols.line_m = 3.0;
    s.protocols.squares = 1;
    s.protocols.side_m = 2.0;
    s.protocols.verification = 0;
    s.protocols.standstill_s = 5.0;
    s.encoder.rate_hz = 20.0;
    s.gyro.rate_hz = 20.0;
    s.ground_truth.rate_hz = 5.0;
    s.ground_truth.dropout_prob = 0.0;
    s.ground_truth.outlier_prob = 0.0;
    simulate(&s)
}

#[test]
fn non_finite_samples_are_dropped_counted_and_diagnosed() {
    let mut sess = small();
    let (n_joints, n_imu, n_gt) = (sess.joints.len(), sess.imu.len(), sess.ground_truth.len());
    // In the middle of the motion: 10 wheel samples, 5 gyro samples, 3 poses.
    for j in &mut sess.joints[400..410] {
        j.position[1] = f64::NAN;
    }
    for s in &mut sess.imu[500..505] {
        s.yaw_rate = f64::INFINITY;
    }
    for p in &mut sess.ground_truth[100..103] {
        p.pose.y = f64::NEG_INFINITY;
    }
    let dir = common::tempdir();
    let path = dir.path().join("nan.mcap");
    write_mcap_file(&sess, &path, false).unwrap();
    let l = load_one(&path, &Config::default(), true).unwrap();
    let s = &l.signals;
    assert_eq!(s.wheels.len(), n_joints - 10);
    assert!(s
        .wheels
        .left_rad
        .iter()
        .chain(&s.wheels.right_rad)
        .all(|v| v.is_finite()));
    let g = s.gyro.as_ref().unwrap();
    assert_eq!(g.rate.len(), n_imu - 5);
    assert!(g.rate.iter().all(|v| v.is_finite()));
    let t = s.truth.as_ref().unwrap();
    assert!(t.len() <= n_gt - 3);
    assert!(t.x.iter().chain(&t.y).all(|v| v.is_finite()));
    let msgs: Vec<&str> = l
        .warnings
        .iter()
        .filter(|w| w.code == Code::NonFiniteSamples)
        .map(|w| w.message.as_str())
        .collect();
    assert_eq!(msgs.len(), 3, "{:#?}", l.warnings);
    let has = |topic: &str, field: &str, n: &str| {
        msgs.iter()
            .any(|m| m.contains(topic) && m.contains(&format!("{field} ×{n}")))
    };
    assert!(
        has("/joint_states", "position[name=right_wheel_joint]", "10"),
        "{msgs:#?}"
    );
    assert!(has("/imu", "angular_velocity.z", "5"), "{msgs:#?}");
    assert!(has("/stargazer/pose", "pose.position.y", "3"), "{msgs:#?}");
}

#[test]
fn a_mostly_non_finite_track_is_an_error_naming_topic_and_field() {
    let mut sess = small();
    let n = sess.imu.len();
    for s in &mut sess.imu[..n * 3 / 5] {
        s.yaw_rate = f64::NAN;
    }
    let dir = common::tempdir();
    let path = dir.path().join("nan.mcap");
    write_mcap_file(&sess, &path, false).unwrap();
    let err = match load_one(&path, &Config::default(), true) {
        Ok(_) => panic!("a mostly-NaN gyro was accepted"),
        Err(e) => e,
    };
    let typed = err
        .downcast_ref::<NonFiniteTrack>()
        .unwrap_or_else(|| panic!("not a NonFiniteTrack: {err:#}"));
    assert_eq!(typed.topic, "/imu");
    assert_eq!(typed.field, "angular_velocity.z");
    assert_eq!((typed.bad, typed.total), ((n * 3 / 5) as u64, n as u64));
    // The command line says so and exits 1.
    let out = common::odocal()
        .args(["calibrate", "--quiet"])
        .arg(&path)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(
        e.contains("/imu") && e.contains("angular_velocity.z") && e.contains("NaN"),
        "{e}"
    );
}
