//! Issue 24 (encoders however they are published), end to end through the recording: the
//! same simulated session written in each encoder layout (`simulate --encoder-layout`) and
//! calibrated from the file gives the E_b, E_d of the JointState original, for several
//! seeds; a mirrored encoder is named with the config line that fixes it.

mod common;

use odocal::calibrate::config::Config;
use odocal::calibrate::pipeline::Calibration;
use odocal::calibrate::session;
use odocal::diagnosis::{Code, Diagnoses, Diagnosis};
use odocal::model::ErrorFactors;
use odocal::sim::mcap_out::write_mcap_file;
use odocal::sim::{simulate, EncoderLayout, SessionSpec};

/// 2+2 squares, 3 turn-around runs on a 5 m line and the verification triangle; encoders at
/// 50 Hz (a 16-bit counter of 4096 ticks/rev wraps every 3.8 m of wheel travel).
fn spec(seed: u64, layout: EncoderLayout) -> SessionSpec {
    let mut s = SessionSpec::paper();
    s.seed = seed;
    s.factors = ErrorFactors {
        e_b: 0.985,
        e_d: 0.993,
    };
    s.protocols.back_and_forth = 3;
    s.protocols.line_m = 5.0;
    s.protocols.squares = 2;
    s.gyro.rate_hz = 50.0;
    s.ground_truth.rate_hz = 10.0;
    s.encoder.layout = layout;
    s
}

fn calibrate_file(s: &SessionSpec, cfg: &str) -> (Calibration, Vec<Diagnosis>) {
    let cfg = Config::parse(cfg).unwrap();
    let sess = simulate(s);
    let dir = common::tempdir();
    let path = dir.path().join("s.mcap");
    write_mcap_file(&sess, &path, false).unwrap();
    let l = session::load_one(&path, &cfg, true).unwrap();
    let c = session::run(&l, &cfg, s.seed);
    let all: Vec<Diagnosis> = l.warnings.iter().chain(&c.warnings).cloned().collect();
    (c, all)
}

/// Each layout with the config it needs (none for the robot bases' own messages).
const LAYOUTS: [(EncoderLayout, &str); 6] = [
    (
        EncoderLayout::TwoTopics,
        "[encoder]\nleft_topic = \"/wheel_left/joint_states\"\nright_topic = \"/wheel_right/joint_states\"\n",
    ),
    (
        EncoderLayout::Int16Wrap,
        "[encoder]\nleft_topic = \"/lwheel\"\nright_topic = \"/rwheel\"\n",
    ),
    (
        EncoderLayout::Velocity,
        "[encoder]\ntopic = \"/joint_states\"\nunit = \"rad/s\"\n",
    ),
    (
        EncoderLayout::MirroredLeft,
        "[encoder]\ntopic = \"/joint_states\"\nleft_sign = -1\n",
    ),
    (EncoderLayout::Turtlebot3, ""),
    (EncoderLayout::Kobuki, ""),
];

/// (E_b, E_d, half-width of the E_b and E_d intervals) of the heading method, UMBmark and
/// the gyro method.
fn estimates(c: &Calibration) -> Vec<(&'static str, [f64; 4])> {
    let half = |ci: [f64; 2]| 0.5 * (ci[1] - ci[0]);
    let mut out = Vec::new();
    for (name, m) in [("heading", &c.heading), ("umbmark", &c.umbmark)] {
        let m = m.as_ref().unwrap_or_else(|| panic!("{name} estimate"));
        out.push((name, [m.e_b, m.e_d, half(m.e_b_ci95), half(m.e_d_ci95)]));
    }
    let g = c.gyro.as_ref().expect("gyro method");
    out.push(("gyro", [g.e_b, g.e_d, half(g.e_b_ci95), half(g.e_d_ci95)]));
    out
}

/// The largest difference a layout may make, as a fraction of the original's interval
/// half-width. The layouts that carry the same numbers (a JointState per wheel at the same
/// stamps, a sign negated twice, integer ticks instead of ticks × 2π/N) differ by rounding
/// only (measured: exactly 0). Int16 counters are stamped by log time (2-4 ms after the
/// header stamps) and the right wheel, recorded 1 ms after the left, is interpolated: a few
/// ms of timing that moves stop boundaries by at most a sample (measured ≤ 0.024). Speeds
/// (each the wheel's mean rate over its sample period) integrated by the trapezoid agree
/// with the counter at every stop but lag it by half a period (10 ms at 50 Hz) while
/// driving, and are not quantised to ticks: the segmentation's boundaries and the gyro
/// method's IMU clock offset and interval cuts move by about a sample, so the gyro method
/// integrates other stretches of gyro noise (measured ≤ 0.27, seeds 31-33).
fn tolerance(layout: EncoderLayout) -> f64 {
    match layout {
        EncoderLayout::Int16Wrap => 0.05,
        EncoderLayout::Velocity => 0.4,
        _ => 1e-9,
    }
}

#[test]
fn every_layout_calibrates_to_the_joint_state_originals_numbers() {
    let mut worst: Vec<(EncoderLayout, f64)> = LAYOUTS.iter().map(|l| (l.0, 0.0)).collect();
    for seed in [31, 32, 33] {
        let (orig, _) = calibrate_file(&spec(seed, EncoderLayout::JointState), "");
        let want = estimates(&orig);
        for (k, (layout, cfg)) in LAYOUTS.iter().enumerate() {
            let (c, diags) = calibrate_file(&spec(seed, *layout), cfg);
            for bad in [
                Code::EncoderReversed,
                Code::WheelsSwapped,
                Code::EncoderGaps,
                Code::GeometryMismatch,
            ] {
                assert!(
                    !diags.has(bad),
                    "{layout:?} seed {seed}: {bad} in {diags:#?}"
                );
            }
            assert_eq!(
                diags.has(Code::EncoderLogTime),
                *layout == EncoderLayout::Int16Wrap,
                "{layout:?}: {diags:#?}"
            );
            for ((name, got), (_, w)) in estimates(&c).iter().zip(&want) {
                let (db, dd) = ((got[0] - w[0]) / w[2], (got[1] - w[1]) / w[3]);
                eprintln!(
                    "seed {seed} {layout:?} {name}: ΔE_b {:+.2e} ({db:+.4} of the half-width), ΔE_d {:+.2e} ({dd:+.4})",
                    got[0] - w[0],
                    got[1] - w[1]
                );
                worst[k].1 = worst[k].1.max(db.abs()).max(dd.abs());
                assert!(
                    db.abs() <= tolerance(*layout) && dd.abs() <= tolerance(*layout),
                    "{layout:?} seed {seed} {name}: E_b {} vs {}, E_d {} vs {}",
                    got[0],
                    w[0],
                    got[1],
                    w[1]
                );
            }
        }
    }
    eprintln!("largest |Δ| / half-width per layout: {worst:?}");
}

#[test]
fn a_mirrored_encoder_is_named_with_the_config_line_that_fixes_it() {
    let s = spec(34, EncoderLayout::MirroredLeft);
    let (_, diags) = calibrate_file(&s, "");
    let d = diags
        .iter()
        .find(|d| d.code == Code::EncoderReversed)
        .unwrap_or_else(|| panic!("no encoder-reversed in {diags:#?}"));
    assert!(d.message.contains("left wheel"), "{}", d.message);
    let section = d.message.split("(--config):\n").nth(1).unwrap();
    assert!(section.contains("left_sign = -1"), "{section}");
    // The section it gives is a config that reads the wheels the right way.
    let (c, diags) = calibrate_file(&s, section);
    assert!(!diags.has(Code::EncoderReversed), "{diags:#?}");
    let (orig, _) = calibrate_file(&spec(34, EncoderLayout::JointState), "");
    let (h, o) = (c.heading.unwrap(), orig.heading.unwrap());
    assert_eq!((h.e_b, h.e_d), (o.e_b, o.e_d));
    // Left and right swapped in the config: named as swapped, with the section that swaps
    // them back.
    let s = spec(34, EncoderLayout::JointState);
    let swapped = "[encoder]\ntopic = \"/joint_states\"\nleft = \"position[name=right_wheel_joint]\"\nright = \"position[name=left_wheel_joint]\"\n";
    let (_, diags) = calibrate_file(&s, swapped);
    let d = diags
        .iter()
        .find(|d| d.code == Code::WheelsSwapped && d.message.contains("(--config)"))
        .unwrap_or_else(|| panic!("no wheels-swapped with a section in {diags:#?}"));
    let section = d.message.split("(--config):\n").nth(1).unwrap();
    assert!(
        section.contains("left = \"position[name=left_wheel_joint]\""),
        "{section}"
    );
    assert!(!diags.has(Code::EncoderReversed), "{diags:#?}");
}

#[test]
fn velocity_gaps_are_reported_not_silently_bridged() {
    // A publisher restart leaves 2 s without messages in a stop before the middle run.
    let mut s = spec(35, EncoderLayout::Velocity);
    s.field.publisher_restart = true;
    let (_, diags) = calibrate_file(&s, LAYOUTS[2].1);
    let gaps: Vec<&Diagnosis> = diags
        .iter()
        .filter(|d| d.code == Code::EncoderGaps)
        .collect();
    assert!(!gaps.is_empty(), "{diags:#?}");
    assert!(
        gaps[0].message.contains("1 gap(s)")
            && gaps[0].message.contains("0 of them while the wheel turned"),
        "{}",
        gaps[0].message
    );
}
