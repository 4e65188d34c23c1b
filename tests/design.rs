//! `odocal design` and the Monte Carlo study (math.md §5).

mod common;

use common::RunOk;

use odocal::design::{leg_error, monte_carlo, McConfig};
use odocal::model::execute::NoiseConstants;
use odocal::model::ErrorFactors;
use serde_json::Value;

fn leg_at(v: &Value, side: f64) -> &Value {
    v["legs"]
        .as_array()
        .unwrap()
        .iter()
        .find(|l| (l["side_m"].as_f64().unwrap() - side).abs() < 1e-12)
        .unwrap()
}

#[test]
fn cli_json_has_the_keys_and_the_paper_values() {
    let out = common::odocal().args(["design", "--json"]).run_ok();
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let l4 = leg_at(&v, 4.0);
    let g = |k: &str| l4[k].as_f64().unwrap();
    assert!((g("systematic_deg") - 3.014).abs() < 0.005);
    assert!((g("nonsystematic_sd_deg") - 0.421).abs() < 0.005);
    assert!((g("total_deg") - 3.435).abs() < 0.005);
    assert!((g("relative_size") - 0.878).abs() < 0.002);
    let mc = v["monte_carlo"].as_array().unwrap();
    assert_eq!(mc.len(), 6);
    for row in mc {
        for k in ["side_m", "mean_error_m", "sd_error_m", "t", "df", "p"] {
            assert!(row.get(k).is_some(), "missing {k}");
        }
    }
    let half = mc
        .iter()
        .find(|r| r["side_m"].as_f64() == Some(0.5))
        .unwrap();
    assert!(half["t"].as_f64().unwrap() > 0.0);
    assert!(v["recommended_side_m"].as_f64().is_some());
}

#[test]
fn cli_fig8_relative_size_and_errors() {
    let out = common::odocal()
        .args([
            "design",
            "--json",
            "--no-monte-carlo",
            "--e-b",
            "0.98",
            "--e-d",
            "0.992",
            "--k-r",
            "1.69e-6",
            "--k-l",
            "1.69e-6",
        ])
        .output()
        .unwrap();
    assert!(out.status.success());
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!((leg_at(&v, 4.0)["relative_size"].as_f64().unwrap() - 0.899).abs() < 0.002);
    let bad = common::odocal()
        .args(["design", "--k-r=-1"])
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--k-r"));
    let bad = common::odocal()
        .args(["design", "--reps", "1"])
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(1));
}

#[test]
fn cli_human_output_and_svg_plots() {
    let dir = common::tempdir();
    let out = common::odocal()
        .args([
            "design",
            "--reps",
            "4",
            "--variant",
            "B",
            "--sides",
            "0.5,2,4",
            "--plot",
        ])
        .arg(dir.path())
        .run_ok();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("Recommended side"));
    assert!(text.contains("3.014"));
    for f in [
        "fig3_leg_error.svg",
        "fig4_relative_size.svg",
        "fig5_monte_carlo.svg",
    ] {
        let s = std::fs::read_to_string(dir.path().join(f)).unwrap();
        assert!(
            s.starts_with("<svg") && s.trim_end().ends_with("</svg>"),
            "{f}"
        );
        assert!(
            s.contains("<polyline") || s.contains("<rect"),
            "{f} has no drawing"
        );
        assert!(s.contains("<text"), "{f} has no labels");
        assert!(s.len() > 5000, "{f} is nearly empty");
    }
    // Valid XML according to Python's parser.
    let files: Vec<String> = [
        "fig3_leg_error.svg",
        "fig4_relative_size.svg",
        "fig5_monte_carlo.svg",
    ]
    .iter()
    .map(|f| dir.path().join(f).display().to_string())
    .collect();
    let script = "import sys, xml.etree.ElementTree as E\nfor f in sys.argv[1:]:\n    r = E.parse(f).getroot()\n    assert r.tag.endswith('svg') and len(list(r.iter())) > 50, f\nprint('ok')";
    let args: Vec<&dyn AsRef<std::ffi::OsStr>> = files
        .iter()
        .map(|f| f as &dyn AsRef<std::ffi::OsStr>)
        .collect();
    assert_eq!(common::run_python(script, &args).trim(), "ok");
}

#[test]
fn monte_carlo_half_metre_is_worse_and_eight_is_not_better() {
    let cfg = McConfig {
        sides_m: vec![0.5, 4.0, 8.0],
        reps: 100,
        seed: 11,
        ..McConfig::default()
    };
    let r = monte_carlo(&cfg).unwrap();
    let side = |s: f64| r.sides.iter().find(|x| x.side_m == s).unwrap();
    let half = side(0.5).test.unwrap();
    assert!(
        half.reported_row().t > 0.0 && half.reported_row().p < 0.01,
        "{half:?}"
    );
    let eight = side(8.0);
    let t8 = eight.test.unwrap();
    // Not better: the one-sided test "8 m has the smaller mean error" is not significant at
    // 5 % (t > 0 means a larger mean than the 4 m reference), and the mean is variant B's
    // population value (math.md §5.3: 0.017 m at 8 m).
    let row = t8.reported_row();
    let p_better = if row.t < 0.0 {
        row.p / 2.0
    } else {
        1.0 - row.p / 2.0
    };
    assert!(p_better >= 0.05, "{t8:?}");
    assert!(
        (eight.mean_error_m - 0.017).abs() < 0.004,
        "{}",
        eight.mean_error_m
    );
    // Variant B population values (math.md §5.3): 0.5 m ≈ 0.039, 4 m ≈ 0.016.
    assert!(
        (side(0.5).mean_error_m - 0.039).abs() < 0.008,
        "{}",
        side(0.5).mean_error_m
    );
    assert!(
        (side(4.0).mean_error_m - 0.016).abs() < 0.004,
        "{}",
        side(4.0).mean_error_m
    );
    // Deterministic for a seed.
    let again = monte_carlo(&cfg).unwrap();
    assert_eq!(again.sides[0].errors_m, r.sides[0].errors_m);
}

#[test]
fn leg_budget_matches_math_md_table() {
    let f = ErrorFactors {
        e_b: 0.990,
        e_d: 0.995,
    };
    let k = NoiseConstants::equal(1e-6);
    for (l, sys, sd, ratio) in [
        (0.5, 0.377, 0.149, 0.717),
        (2.0, 1.507, 0.298, 0.835),
        (3.0, 2.261, 0.365, 0.861),
    ] {
        let e = leg_error(l, f, k, 0.385);
        assert!(
            (e.systematic_deg - sys).abs() < 6e-4 && (e.nonsystematic_sd_deg - sd).abs() < 6e-4
        );
        assert!((e.relative_size - ratio).abs() < 1e-3);
    }
}
