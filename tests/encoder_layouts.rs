//! Issue 24 (encoders however they are published), end to end through the recording: the
//! same simulated session written in each encoder layout (`simulate --encoder-layout`) and
//! calibrated from the file gives the E_b, E_d of the JointState original, for several
//! seeds; a mirrored encoder is named with the config line that fixes it.

mod common;
#[path = "support/layouts.rs"]
mod layouts;

use layouts::{calibrate_file, estimates, original, platform_of, spec, LAYOUTS};
use odocal::diagnosis::{Code, Diagnoses, Diagnosis};
use odocal::sim::EncoderLayout;

/// The largest difference a layout may make, as a fraction of the original's interval
/// half-width. The layouts that carry the same numbers (a JointState per wheel at the same
/// stamps, a sign negated twice, integer ticks instead of ticks × 2π/N) differ by rounding
/// only (measured: exactly 0). Int16 counters are stamped by log time (2-4 ms after the
/// header stamps) and the right wheel, recorded 1 ms after the left, is interpolated: a few
/// ms of timing that moves stop boundaries by at most a sample (measured ≤ 0.050 over 20
/// seeds, docs/encoders.md). Speeds
/// (each the wheel's mean rate over its sample period) integrated by the trapezoid agree
/// with the counter at every stop but lag it by half a period (10 ms at 50 Hz) while
/// driving, and are not quantised to ticks: the segmentation's boundaries and the gyro
/// method's IMU clock offset and interval cuts move by about a sample, so the gyro method
/// integrates other stretches of gyro noise (measured ≤ 0.27 here, ≤ 0.25 over 20 seeds).
fn tolerance(layout: EncoderLayout) -> f64 {
    match layout {
        EncoderLayout::Int16Wrap => 0.1,
        EncoderLayout::Velocity => 0.4,
        _ => 1e-9,
    }
}

#[test]
fn every_layout_calibrates_to_the_joint_state_originals_numbers() {
    let mut worst: Vec<(EncoderLayout, f64)> = LAYOUTS.iter().map(|l| (l.0, 0.0)).collect();
    for seed in [31, 32, 33] {
        let (orig, _) = calibrate_file(&spec(seed, EncoderLayout::JointState), "");
        let paper = estimates(&orig);
        for (k, (layout, cfg)) in LAYOUTS.iter().enumerate() {
            // A robot base's layout against the JointState original on its own platform.
            let want = match platform_of(*layout) {
                Some(_) => {
                    let (s, cfg) = original(seed, *layout);
                    estimates(&calibrate_file(&s, &cfg).0)
                }
                None => paper.clone(),
            };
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

/// Through the command line: `simulate --encoder-layout int16-wrap` writes the two Int16
/// topics; `calibrate` without a config stops with an error that lists them with their
/// fields and gives the `[encoder]` section, and with that section as the config it
/// calibrates.
#[test]
fn the_command_line_writes_a_layout_and_the_error_gives_the_config_that_reads_it() {
    let dir = common::tempdir();
    let rec = dir.path().join("lwheel.mcap");
    let o = common::odocal()
        .args(["simulate", "--encoder-layout", "int16-wrap", "--seed", "36"])
        .args(["--back-and-forth", "2", "--line-m", "4", "--squares", "2"])
        .arg("-o")
        .arg(&rec)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("/lwheel + /rwheel"),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    let o = common::odocal()
        .args(["calibrate", "--quiet"])
        .arg(&rec)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("/lwheel (std_msgs/msg/Int16; fields data (int16))")
            && err.contains("/rwheel (std_msgs/msg/Int16; fields data (int16))"),
        "{err}"
    );
    let section = err.split("e.g.:\n").nth(1).expect("an example section");
    assert!(section.contains("left_topic = \"/lwheel\""), "{section}");
    let cfg = dir.path().join("odocal.toml");
    std::fs::write(&cfg, section).unwrap();
    let v = common::json_of(
        common::odocal()
            .args(["calibrate", "--quiet", "--json", "--config"])
            .arg(&cfg)
            .arg(&rec),
    );
    let e_b = v["methods"]["heading"]["e_b"].as_f64().unwrap();
    assert!((e_b - 0.98).abs() < 0.01, "{e_b}");
    let codes: Vec<&str> = (v["warnings"].as_array().unwrap().iter())
        .filter_map(|w| w["code"].as_str())
        .collect();
    assert!(codes.contains(&"encoder-log-time"), "{codes:?}");
}
