//! Descriptive statistics and independent-samples tests (math.md §6): Student's pooled t-test,
//! Welch's t-test, Levene's test with mean centring, and the SPSS rule that picks the reported
//! row. p-values come from the real Student-t and F distributions (statrs).

use serde::Serialize;
use statrs::distribution::{ContinuousCDF, FisherSnedecor, StudentsT};

/// Why a statistic could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StatsError {
    #[error("need at least {need} values in {what}, got {got}")]
    TooFew {
        what: &'static str,
        need: usize,
        got: usize,
    },
    #[error("{0} contains a non-finite value")]
    NonFinite(&'static str),
    #[error("both samples have zero variance: the t statistic is undefined")]
    ZeroVariance,
}

/// Arithmetic mean (NaN for an empty slice).
pub fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

/// Sample variance with `ddof` delta degrees of freedom (NaN if `len ≤ ddof`).
pub fn variance(x: &[f64], ddof: usize) -> f64 {
    if x.len() <= ddof {
        return f64::NAN;
    }
    let m = mean(x);
    x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (x.len() - ddof) as f64
}

/// Sample standard deviation (ddof 1).
pub fn sd(x: &[f64]) -> f64 {
    variance(x, 1).sqrt()
}

/// Two-sided p-value of a Student-t statistic: p = 2·(1 − F_ν(|t|)), computed as 2·F_ν(−|t|)
/// to avoid cancellation (math.md §6).
pub fn two_sided_p(t: f64, df: f64) -> f64 {
    if t.is_nan() || df.is_nan() || df <= 0.0 {
        return f64::NAN;
    }
    match StudentsT::new(0.0, 1.0, df) {
        Ok(d) => (2.0 * d.cdf(-t.abs())).min(1.0),
        Err(_) => f64::NAN,
    }
}

/// One row of an independent-samples t-test.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TTest {
    pub t: f64,
    pub df: f64,
    pub p: f64,
    /// m₁ − m₂ (first sample minus second).
    pub mean_difference: f64,
}

fn check(x: &[f64], what: &'static str) -> Result<(), StatsError> {
    if x.len() < 2 {
        return Err(StatsError::TooFew {
            what,
            need: 2,
            got: x.len(),
        });
    }
    if x.iter().any(|v| !v.is_finite()) {
        return Err(StatsError::NonFinite(what));
    }
    Ok(())
}

/// Student's pooled two-sample t-test (math.md §6), equal to
/// `scipy.stats.ttest_ind(a, b, equal_var=True)`.
pub fn student_t(a: &[f64], b: &[f64]) -> Result<TTest, StatsError> {
    check(a, "first sample")?;
    check(b, "second sample")?;
    let (n1, n2) = (a.len() as f64, b.len() as f64);
    let (v1, v2) = (variance(a, 1), variance(b, 1));
    let df = n1 + n2 - 2.0;
    let sp2 = ((n1 - 1.0) * v1 + (n2 - 1.0) * v2) / df;
    if sp2 <= 0.0 {
        return Err(StatsError::ZeroVariance);
    }
    let d = mean(a) - mean(b);
    let t = d / (sp2 * (1.0 / n1 + 1.0 / n2)).sqrt();
    Ok(TTest {
        t,
        df,
        p: two_sided_p(t, df),
        mean_difference: d,
    })
}

/// Welch's unequal-variance t-test with Welch–Satterthwaite ν (math.md §6), equal to
/// `scipy.stats.ttest_ind(a, b, equal_var=False)`.
pub fn welch_t(a: &[f64], b: &[f64]) -> Result<TTest, StatsError> {
    check(a, "first sample")?;
    check(b, "second sample")?;
    let (n1, n2) = (a.len() as f64, b.len() as f64);
    let (q1, q2) = (variance(a, 1) / n1, variance(b, 1) / n2);
    if q1 + q2 <= 0.0 {
        return Err(StatsError::ZeroVariance);
    }
    let d = mean(a) - mean(b);
    let t = d / (q1 + q2).sqrt();
    let df = (q1 + q2).powi(2) / (q1 * q1 / (n1 - 1.0) + q2 * q2 / (n2 - 1.0));
    Ok(TTest {
        t,
        df,
        p: two_sided_p(t, df),
        mean_difference: d,
    })
}

/// Result of Levene's test.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Levene {
    pub f: f64,
    pub df1: f64,
    pub df2: f64,
    pub p: f64,
}

/// Levene's test for equal variances with mean centring over k ≥ 2 groups (the one-way ANOVA
/// F of |xᵢⱼ − x̄ᵢ|), equal to `scipy.stats.levene(*groups, center='mean')`.
pub fn levene_mean(groups: &[&[f64]]) -> Result<Levene, StatsError> {
    if groups.len() < 2 {
        return Err(StatsError::TooFew {
            what: "groups",
            need: 2,
            got: groups.len(),
        });
    }
    for g in groups {
        check(g, "group")?;
    }
    let z: Vec<Vec<f64>> = groups
        .iter()
        .map(|g| {
            let m = mean(g);
            g.iter().map(|v| (v - m).abs()).collect()
        })
        .collect();
    let k = groups.len() as f64;
    let n: f64 = z.iter().map(|g| g.len() as f64).sum();
    let zbar_all = z.iter().flatten().sum::<f64>() / n;
    let between: f64 = z
        .iter()
        .map(|g| g.len() as f64 * (mean(g) - zbar_all).powi(2))
        .sum();
    let within: f64 = z
        .iter()
        .map(|g| {
            let m = mean(g);
            g.iter().map(|v| (v - m).powi(2)).sum::<f64>()
        })
        .sum();
    let (df1, df2) = (k - 1.0, n - k);
    let f = (df2 * between) / (df1 * within);
    let p = if f.is_finite() {
        FisherSnedecor::new(df1, df2)
            .map(|d| d.sf(f))
            .unwrap_or(f64::NAN)
    } else {
        f64::NAN
    };
    Ok(Levene { f, df1, df2, p })
}

/// Which t-test row is reported.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Row {
    Student,
    Welch,
}

/// SPSS's "independent samples test" table: both rows plus Levene's test; the Welch row is
/// reported when Levene's p < `alpha` (math.md §6).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SpssTTest {
    pub levene: Levene,
    pub student: TTest,
    pub welch: TTest,
    pub reported: Row,
}

impl SpssTTest {
    /// The row chosen by Levene's test.
    pub fn reported_row(&self) -> &TTest {
        match self.reported {
            Row::Student => &self.student,
            Row::Welch => &self.welch,
        }
    }
}

/// Runs Levene, Student and Welch on `a` vs `b` and applies the SPSS rule at level `alpha`.
pub fn spss_ttest(a: &[f64], b: &[f64], alpha: f64) -> Result<SpssTTest, StatsError> {
    let student = student_t(a, b)?;
    let welch = welch_t(a, b)?;
    let levene = levene_mean(&[a, b])?;
    let reported = if levene.p < alpha {
        Row::Welch
    } else {
        Row::Student
    };
    Ok(SpssTTest {
        levene,
        student,
        welch,
        reported,
    })
}

/// Clopper–Pearson (exact binomial) two-sided interval of a proportion from k successes in
/// n trials at `level` (e.g. 0.95). `(NaN, NaN)` for n = 0.
pub fn clopper_pearson(k: usize, n: usize, level: f64) -> (f64, f64) {
    use statrs::distribution::Beta;
    if n == 0 || k > n {
        return (f64::NAN, f64::NAN);
    }
    let a = 0.5 * (1.0 - level);
    let beta = |x: usize, y: usize, p: f64| {
        Beta::new(x as f64, y as f64).map_or(f64::NAN, |b| b.inverse_cdf(p))
    };
    let lo = if k == 0 { 0.0 } else { beta(k, n - k + 1, a) };
    let hi = if k == n {
        1.0
    } else {
        beta(k + 1, n - k, 1.0 - a)
    };
    (lo, hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clopper_pearson_by_hand() {
        // k = 0: upper bound 1 − (α/2)^(1/n); k = n: lower bound (α/2)^(1/n).
        let (lo, hi) = clopper_pearson(0, 10, 0.95);
        assert_eq!(lo, 0.0);
        assert!((hi - (1.0 - 0.025f64.powf(0.1))).abs() < 1e-9, "{hi}");
        let (lo, hi) = clopper_pearson(10, 10, 0.95);
        assert!((lo - 0.025f64.powf(0.1)).abs() < 1e-9 && hi == 1.0);
        // scipy.stats.binomtest(5, 10).proportion_ci(): (0.187086, 0.812914).
        let (lo, hi) = clopper_pearson(5, 10, 0.95);
        assert!((lo - 0.187086).abs() < 1e-5 && (hi - 0.812914).abs() < 1e-5);
        assert!(clopper_pearson(1, 0, 0.95).0.is_nan());
    }

    const A: [f64; 6] = [0.021, 0.035, 0.012, 0.05, 0.041, 0.018];
    const B: [f64; 7] = [0.01, 0.012, 0.008, 0.015, 0.011, 0.009, 0.013];

    #[test]
    fn golden_example() {
        let s = student_t(&A, &B).unwrap();
        assert!((s.t - 3.2578501775816298).abs() < 1e-12);
        assert_eq!(s.df, 11.0);
        assert!((s.p - 0.007628066268938186).abs() < 1e-12);
        assert!((s.mean_difference - 0.018357142857142857).abs() < 1e-15);
        let w = welch_t(&A, &B).unwrap();
        assert!((w.t - 3.006543778737101).abs() < 1e-12);
        assert!((w.df - 5.228024040275822).abs() < 1e-10);
        assert!((w.p - 0.028245014241799246).abs() < 1e-12);
        let l = levene_mean(&[&A, &B]).unwrap();
        assert!((l.f - 24.130548582995942).abs() < 1e-9);
        assert!((l.p - 0.00046249539376324634).abs() < 1e-12);
        let r = spss_ttest(&A, &B, 0.05).unwrap();
        assert_eq!(r.reported, Row::Welch);
    }

    #[test]
    fn hand_values() {
        assert_eq!(mean(&[1.0, 2.0, 3.0]), 2.0);
        assert_eq!(variance(&[1.0, 2.0, 3.0], 1), 1.0);
        assert!(
            (sd(&[2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]) - (32.0f64 / 7.0).sqrt()).abs() < 1e-15
        );
        // t = 0 → p = 1; large t → p small.
        assert!((two_sided_p(0.0, 10.0) - 1.0).abs() < 1e-15);
        // t_{0.975, 10} = 2.228138851986274
        assert!((two_sided_p(2.228138851986274, 10.0) - 0.05).abs() < 1e-12);
    }

    #[test]
    fn degenerate_inputs_are_errors() {
        assert!(matches!(
            student_t(&[1.0], &B),
            Err(StatsError::TooFew { .. })
        ));
        assert_eq!(
            welch_t(&[1.0, 1.0], &[2.0, 2.0]),
            Err(StatsError::ZeroVariance)
        );
        assert!(levene_mean(&[&A]).is_err());
        assert!(student_t(&[1.0, f64::NAN], &B).is_err());
    }
}
