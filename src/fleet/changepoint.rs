//! Change points in a series of estimates with intervals: has a robot's parameter moved by
//! more than the recordings' own uncertainty explains?
//!
//! Model under "no change": estimate i is x_i = μ + ε_i, ε_i ~ N(0, s_i²) independent, with
//! s_i the standard error its 95 % interval states (half-width / 1.96). For a split after m
//! points, A_m and B_m are the inverse-variance-weighted means before and after and
//!
//!   z_m = (B_m − A_m) / √(1/W_A + 1/W_B),   W = Σ 1/s_i²,
//!
//! which is N(0, 1) for every m under the model. The statistic is T = max_m |z_m|. Its null
//! distribution depends only on the s_i, and is taken by simulation: `draws` series of
//! ε_i ~ N(0, s_i²) give T*, and p = (1 + #{T* ≥ T}) / (draws + 1), a Monte Carlo test, whose
//! false-alarm probability P(p ≤ α) is at most α (exactly α up to the draws' granularity).
//! A series is flagged when p ≤ α; the split of the largest |z| locates the change, and
//! each side is tested again the same way (binary segmentation) for further changes.
//!
//! Pure: no I/O; the draws come from a seeded generator, so results are reproducible.

use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

/// One estimate: when, what, its standard error.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    pub t_ns: i64,
    pub value: f64,
    pub sd: f64,
}

/// The best split of a series.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Split {
    /// Index of the first point after the change.
    pub index: usize,
    /// Signed standardized difference after − before.
    pub z: f64,
    /// Weighted means before and after.
    pub before: f64,
    pub after: f64,
}

/// A detected change: the split and its p-value, in indices of the whole series.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Change {
    pub split: Split,
    pub p: f64,
}

/// Test settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Test {
    /// False-alarm probability per series.
    pub alpha: f64,
    /// Simulated null series per test.
    pub draws: usize,
    pub seed: u64,
}

impl Default for Test {
    /// α = 1 %, 4000 draws.
    fn default() -> Self {
        Test {
            alpha: 0.01,
            draws: 4000,
            seed: 0x0d0c_a1f1,
        }
    }
}

/// The split with the largest |z| of values with weights w = 1/s²; None for fewer than 2.
fn best_split(x: &[f64], w: &[f64]) -> Option<Split> {
    let n = x.len();
    if n < 2 {
        return None;
    }
    let (tw, twx): (f64, f64) = x
        .iter()
        .zip(w)
        .fold((0.0, 0.0), |(a, b), (x, w)| (a + w, b + w * x));
    let (mut aw, mut awx) = (0.0, 0.0);
    let mut best: Option<Split> = None;
    for m in 1..n {
        aw += w[m - 1];
        awx += w[m - 1] * x[m - 1];
        let (bw, bwx) = (tw - aw, twx - awx);
        if aw <= 0.0 || bw <= 0.0 {
            continue;
        }
        let (a, b) = (awx / aw, bwx / bw);
        let z = (b - a) / (1.0 / aw + 1.0 / bw).sqrt();
        if best.is_none_or(|s| z.abs() > s.z.abs()) {
            best = Some(Split {
                index: m,
                z,
                before: a,
                after: b,
            });
        }
    }
    best
}

/// max_m |z_m| of a series (0 when it has fewer than 2 points).
pub fn statistic(points: &[Point]) -> f64 {
    let (x, w) = split_xw(points);
    best_split(&x, &w).map_or(0.0, |s| s.z.abs())
}

fn split_xw(points: &[Point]) -> (Vec<f64>, Vec<f64>) {
    points
        .iter()
        .map(|p| (p.value, 1.0 / (p.sd * p.sd)))
        .unzip()
}

/// Monte Carlo p-value of T = `t` for a series with these standard errors.
pub fn p_value(sds: &[f64], t: f64, test: &Test) -> f64 {
    let w: Vec<f64> = sds.iter().map(|s| 1.0 / (s * s)).collect();
    let mut rng =
        rand_pcg::Pcg64::seed_from_u64(test.seed ^ (sds.len() as u64).wrapping_mul(0x9e37_79b9));
    let mut x = vec![0.0; sds.len()];
    let mut exceed = 0usize;
    for _ in 0..test.draws {
        for (xi, s) in x.iter_mut().zip(sds) {
            let e: f64 = StandardNormal.sample(&mut rng);
            *xi = s * e;
        }
        if best_split(&x, &w).is_some_and(|s| s.z.abs() >= t) {
            exceed += 1;
        }
    }
    (1 + exceed) as f64 / (test.draws + 1) as f64
}

/// The changes of a series (points in time order, every sd > 0), by binary segmentation at
/// level `test.alpha`; sorted by index.
pub fn detect(points: &[Point], test: &Test) -> Vec<Change> {
    let mut out = Vec::new();
    segment(points, 0, test, &mut out);
    out.sort_by_key(|c| c.split.index);
    out
}

fn segment(points: &[Point], offset: usize, test: &Test, out: &mut Vec<Change>) {
    let (x, w) = split_xw(points);
    let Some(s) = best_split(&x, &w) else {
        return;
    };
    let sds: Vec<f64> = points.iter().map(|p| p.sd).collect();
    let p = p_value(&sds, s.z.abs(), test);
    if p > test.alpha {
        return;
    }
    out.push(Change {
        split: Split {
            index: s.index + offset,
            ..s
        },
        p,
    });
    segment(&points[..s.index], offset, test, out);
    segment(&points[s.index..], offset + s.index, test, out);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series(values: &[f64], sd: f64) -> Vec<Point> {
        values
            .iter()
            .enumerate()
            .map(|(i, &v)| Point {
                t_ns: i as i64,
                value: v,
                sd,
            })
            .collect()
    }

    #[test]
    fn the_statistic_is_the_standardized_difference_of_weighted_means() {
        // Two points 1 and 3 with sd 1: z = (3 − 1) / √(1 + 1) = √2.
        let p = series(&[1.0, 3.0], 1.0);
        assert!((statistic(&p) - 2f64.sqrt()).abs() < 1e-12);
        // Weights: before (1, sd 1) and (3, sd 0.5) → A = (1 + 12)/5 = 2.6, W_A = 5;
        // after (10, sd 1): z = 7.4 / √(0.2 + 1) at m = 2.
        let mut p = series(&[1.0, 3.0, 10.0], 1.0);
        p[1].sd = 0.5;
        let (x, w) = split_xw(&p);
        let s = best_split(&x, &w).unwrap();
        assert_eq!(s.index, 2);
        assert!((s.before - 2.6).abs() < 1e-12 && (s.z - 7.4 / 1.2f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn a_step_is_found_where_it_is_and_a_flat_series_is_not_flagged() {
        let mut v = vec![1.0; 10];
        v.extend([1.01; 10]);
        let c = detect(&series(&v, 0.001), &Test::default());
        assert_eq!(c.len(), 1);
        assert_eq!(c[0].split.index, 10);
        assert!(c[0].p < 0.001);
        assert!(detect(&series(&[1.0; 20], 0.001), &Test::default()).is_empty());
        // Two steps: both found.
        let mut v = vec![1.0; 8];
        v.extend([1.01; 8]);
        v.extend([1.0; 8]);
        let idx: Vec<usize> = detect(&series(&v, 0.001), &Test::default())
            .iter()
            .map(|c| c.split.index)
            .collect();
        assert_eq!(idx, [8, 16]);
    }

    #[test]
    fn the_p_value_of_a_single_split_is_the_normal_tail() {
        // Two points: one split, T = |z| ~ |N(0,1)|, so P(T ≥ 1.96) = 0.05 (± 3.5 sd of the
        // Monte Carlo estimate with 20000 draws: 0.0046).
        let t = Test {
            draws: 20_000,
            ..Test::default()
        };
        let p = p_value(&[0.3, 2.0], 1.959_964, &t);
        assert!((p - 0.05).abs() < 0.0055, "p = {p}");
    }
}
