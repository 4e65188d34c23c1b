//! Uncertainty helpers: intervals, normal/chi-square/Student quantiles, and a seeded bootstrap
//! over runs (math.md §3.5 for the analytic cases).

use serde::Serialize;
use statrs::distribution::{ChiSquared, ContinuousCDF, Normal, StudentsT};

/// An estimate with its standard deviation and a two-sided confidence interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Interval {
    pub estimate: f64,
    pub sd: f64,
    pub lo: f64,
    pub hi: f64,
    /// Confidence level, e.g. 0.95.
    pub level: f64,
}

impl Interval {
    /// Wald interval estimate ± z·sd.
    pub fn wald(estimate: f64, sd: f64, level: f64) -> Self {
        let z = normal_quantile(0.5 + level / 2.0);
        Interval {
            estimate,
            sd,
            lo: estimate - z * sd,
            hi: estimate + z * sd,
            level,
        }
    }

    /// Student-t interval estimate ± t_{ν}·sd.
    pub fn student(estimate: f64, sd: f64, df: f64, level: f64) -> Self {
        let t = student_quantile(0.5 + level / 2.0, df);
        Interval {
            estimate,
            sd,
            lo: estimate - t * sd,
            hi: estimate + t * sd,
            level,
        }
    }

    /// Whether `v` lies inside [lo, hi].
    pub fn contains(&self, v: f64) -> bool {
        self.lo <= v && v <= self.hi
    }

    /// Maps the interval through a monotone function (endpoints re-ordered if decreasing);
    /// `sd` is replaced by `sd_new` (e.g. from the delta method).
    pub fn map(&self, f: impl Fn(f64) -> f64, sd_new: f64) -> Self {
        let (a, b) = (f(self.lo), f(self.hi));
        Interval {
            estimate: f(self.estimate),
            sd: sd_new,
            lo: a.min(b),
            hi: a.max(b),
            level: self.level,
        }
    }
}

/// Standard normal quantile.
pub fn normal_quantile(p: f64) -> f64 {
    Normal::new(0.0, 1.0)
        .map(|d| d.inverse_cdf(p))
        .unwrap_or(f64::NAN)
}

/// Student-t quantile with ν degrees of freedom.
pub fn student_quantile(p: f64, df: f64) -> f64 {
    StudentsT::new(0.0, 1.0, df)
        .map(|d| d.inverse_cdf(p))
        .unwrap_or(f64::NAN)
}

/// Chi-square quantile with ν degrees of freedom.
pub fn chi2_quantile(p: f64, df: f64) -> f64 {
    ChiSquared::new(df)
        .map(|d| d.inverse_cdf(p))
        .unwrap_or(f64::NAN)
}

/// Interval for a scale parameter c from a statistic with ν·ĉ/c ~ χ²_ν (exact):
/// [ν ĉ / χ²_{(1+level)/2}, ν ĉ / χ²_{(1−level)/2}]. `sd` is ĉ·√(2/ν).
pub fn chi2_scale_interval(estimate: f64, df: f64, level: f64) -> Interval {
    let hi_q = chi2_quantile(0.5 + level / 2.0, df);
    let lo_q = chi2_quantile(0.5 - level / 2.0, df);
    Interval {
        estimate,
        sd: estimate * (2.0 / df).sqrt(),
        lo: df * estimate / hi_q,
        hi: df * estimate / lo_q,
        level,
    }
}

/// Percentile interval and sd of bootstrap replicates around `estimate` (NaNs dropped).
pub fn percentile_interval(estimate: f64, reps: &mut [f64], level: f64) -> Interval {
    let mut v: Vec<f64> = reps.iter().copied().filter(|x| x.is_finite()).collect();
    if v.len() < 2 {
        return Interval {
            estimate,
            sd: f64::NAN,
            lo: f64::NAN,
            hi: f64::NAN,
            level,
        };
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let q = |p: f64| {
        let h = p * (v.len() - 1) as f64;
        let i = h.floor() as usize;
        let j = (i + 1).min(v.len() - 1);
        v[i] + (h - i as f64) * (v[j] - v[i])
    };
    Interval {
        estimate,
        sd: crate::stats::sd(&v),
        lo: q(0.5 - level / 2.0),
        hi: q(0.5 + level / 2.0),
        level,
    }
}

/// A 64-bit mixing function (SplitMix64 finaliser) for deriving independent seeds.
pub fn mix_seed(seed: u64, a: u64, b: u64) -> u64 {
    let mut z = seed
        .wrapping_add(a.wrapping_mul(0x9E37_79B9_7F4A_7C15))
        .wrapping_add(b.wrapping_mul(0xD1B5_4A32_D192_ED03));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_by_hand() {
        assert!((normal_quantile(0.975) - 1.959963984540054).abs() < 1e-9);
        assert!((student_quantile(0.975, 10.0) - 2.228138851986274).abs() < 1e-9);
        assert!((chi2_quantile(0.975, 9.0) - 19.02276780221112).abs() < 1e-8);
        let i = chi2_scale_interval(1.0, 9.0, 0.95);
        assert!((i.lo - 9.0 / 19.02276780221112).abs() < 1e-8);
        assert!(i.hi > 3.0 && i.hi < 3.4);
    }

    #[test]
    fn percentile_of_uniform_grid() {
        let mut v: Vec<f64> = (0..=100).map(|i| i as f64).collect();
        let i = percentile_interval(50.0, &mut v, 0.9);
        assert!((i.lo - 5.0).abs() < 1e-12 && (i.hi - 95.0).abs() < 1e-12);
        assert!(percentile_interval(0.0, &mut [1.0], 0.9).sd.is_nan());
    }
}
