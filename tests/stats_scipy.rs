//! t-tests and Levene against scipy (run through the Python oracle) and golden.json.

mod common;

use odocal::stats::{levene_mean, spss_ttest, student_t, welch_t, Row};

const SCRIPT: &str = r#"
import json, sys
from scipy import stats
cases = json.loads(sys.argv[1])
out = []
for a, b in cases:
    p = stats.ttest_ind(a, b, equal_var=True)
    w = stats.ttest_ind(a, b, equal_var=False)
    l = stats.levene(a, b, center='mean')
    out.append({"pooled": [float(p.statistic), float(p.pvalue), float(p.df)],
                "welch": [float(w.statistic), float(w.pvalue), float(w.df)],
                "levene": [float(l.statistic), float(l.pvalue)]})
print(json.dumps(out))
"#;

fn samples() -> Vec<(Vec<f64>, Vec<f64>)> {
    // A small deterministic generator (no RNG dependency on the Python side).
    let mut s = 0x2545_F491_4F6C_DD1Du64;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut gen = |n: usize, m: f64, sd: f64| {
        (0..n)
            .map(|_| m + sd * (next() + next() + next() - 1.5))
            .collect::<Vec<_>>()
    };
    vec![
        (
            vec![0.021, 0.035, 0.012, 0.05, 0.041, 0.018],
            vec![0.01, 0.012, 0.008, 0.015, 0.011, 0.009, 0.013],
        ),
        (gen(20, 0.039, 0.03), gen(20, 0.016, 0.012)),
        (gen(20, 0.016, 0.012), gen(20, 0.017, 0.013)),
        (gen(5, 1.0, 0.1), gen(30, 1.2, 0.5)),
        (gen(3, -2.0, 1.0), gen(4, 3.0, 0.01)),
        (gen(50, 0.0, 1.0), gen(2, 0.1, 1.0)),
    ]
}

#[test]
fn matches_scipy() {
    let cases = samples();
    let arg = serde_json::to_string(&cases).unwrap();
    let out = common::run_python(SCRIPT, &[&arg]);
    let refs: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    let close = |a: f64, b: f64, what: &str| {
        assert!(
            (a - b).abs() <= 1e-10 * b.abs().max(1.0),
            "{what}: {a} vs scipy {b}"
        );
    };
    for ((a, b), r) in cases.iter().zip(refs.as_array().unwrap()) {
        let v = |k: &str, i: usize| r[k][i].as_f64().unwrap();
        let s = student_t(a, b).unwrap();
        close(s.t, v("pooled", 0), "student t");
        close(s.p, v("pooled", 1), "student p");
        close(s.df, v("pooled", 2), "student df");
        let w = welch_t(a, b).unwrap();
        close(w.t, v("welch", 0), "welch t");
        close(w.p, v("welch", 1), "welch p");
        close(w.df, v("welch", 2), "welch df");
        let l = levene_mean(&[a, b]).unwrap();
        close(l.f, v("levene", 0), "levene F");
        close(l.p, v("levene", 1), "levene p");
        let spss = spss_ttest(a, b, 0.05).unwrap();
        assert_eq!(spss.reported == Row::Welch, l.p < 0.05);
    }
}

#[test]
fn golden_example_hard_coded() {
    let a = [0.021, 0.035, 0.012, 0.05, 0.041, 0.018];
    let b = [0.01, 0.012, 0.008, 0.015, 0.011, 0.009, 0.013];
    let s = student_t(&a, &b).unwrap();
    assert!((s.t - 3.2578501775816298).abs() < 1e-12 && s.df == 11.0);
    assert!((s.p - 0.007628066268938186).abs() < 1e-12);
    let w = welch_t(&a, &b).unwrap();
    assert!((w.t - 3.006543778737101).abs() < 1e-12 && (w.df - 5.228024040275822).abs() < 1e-10);
    assert!((w.p - 0.028245014241799246).abs() < 1e-12);
    let l = levene_mean(&[&a, &b]).unwrap();
    assert!(
        (l.f - 24.130548582995942).abs() < 1e-9 && (l.p - 0.00046249539376324634).abs() < 1e-12
    );
}

#[test]
fn paper_table1_p_values_follow_from_t_and_df() {
    // math.md §6: (t, ν) printed in Table 1 → p.
    use odocal::stats::two_sided_p;
    for (t, df, p) in [
        (4.96, 21.44, 6.2e-5),
        (6.25, 28.36, 8.8e-7),
        (4.16, 38.0, 1.7e-4),
        (2.44, 38.0, 0.0195),
        (0.15, 38.0, 0.885),
    ] {
        let got = two_sided_p(t, df);
        assert!(((got - p) / p).abs() < 0.05, "t {t} df {df}: {got} vs {p}");
    }
}
