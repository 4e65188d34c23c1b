//! Non-systematic error constants k_r, k_l (paper eq. 10) from N repeated runs of the same path
//! (math.md §4.3). The final errors e_i ∈ R³ (x, y, θ in the start frame; or a subset) have
//! covariance P(k) = k_r A_r + k_l A_l (math.md §4.1, linearity), with (A_r, A_l) from
//! [`crate::model::covariance::sensitivity`] or the closed forms. The sample covariance S
//! (divisor N − 1, so the mean — the systematic part — is removed) carries ν = N − 1 degrees
//! of freedom: ν·S ~ Wishart(P, ν).

use super::uncertainty::{chi2_scale_interval, mix_seed, percentile_interval, Interval};
use super::{gt, EstimateError, Result};
use crate::model::covariance::Cov3;
use crate::model::Protocol;
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use serde::Serialize;

/// Component indices of the final error vector.
pub const X: usize = 0;
pub const Y: usize = 1;
pub const THETA: usize = 2;
/// All three components.
pub const ALL: [usize; 3] = [X, Y, THETA];

fn check(errors: &[[f64; 3]], comps: &[usize], need: usize) -> Result<()> {
    if errors.len() < need {
        return Err(EstimateError::NotEnoughData(format!(
            "k estimation needs at least {need} repeated runs (got {}); the paper uses 30",
            errors.len()
        )));
    }
    if comps.is_empty() || comps.iter().any(|&c| c > 2) {
        return Err(EstimateError::InvalidInput(
            "components must be a non-empty subset of {0: x, 1: y, 2: θ}".into(),
        ));
    }
    if errors.iter().flatten().any(|v| !v.is_finite()) {
        return Err(EstimateError::InvalidInput("non-finite final error".into()));
    }
    Ok(())
}

/// Sample covariance (divisor N − 1) of the selected components.
pub fn sample_cov(errors: &[[f64; 3]], comps: &[usize]) -> DMatrix<f64> {
    let d = comps.len();
    let n = errors.len() as f64;
    let mean: Vec<f64> = comps
        .iter()
        .map(|&c| errors.iter().map(|e| e[c]).sum::<f64>() / n)
        .collect();
    DMatrix::from_fn(d, d, |i, j| {
        errors
            .iter()
            .map(|e| (e[comps[i]] - mean[i]) * (e[comps[j]] - mean[j]))
            .sum::<f64>()
            / (n - 1.0)
    })
}

/// The selected sub-block of a 3×3 covariance.
pub fn sub(a: &Cov3, comps: &[usize]) -> DMatrix<f64> {
    DMatrix::from_fn(comps.len(), comps.len(), |i, j| a[(comps[i], comps[j])])
}

/// Equal-k result (k_r = k_l = k).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EqualK {
    /// k (m). The interval is chi-square: ν·tr(A⁻¹S)/k ~ χ²_{ν·d}, exact when the errors are
    /// Gaussian with covariance kA (heading exactly; positions to first order).
    pub k: Interval,
    pub dof: f64,
}

/// Equal-k closed form (math.md §4.3): k̂ = tr(A⁻¹S)/d with A = A_r + A_l; this is also the
/// Gaussian ML estimate under k_r = k_l.
pub fn equal_k(
    errors: &[[f64; 3]],
    comps: &[usize],
    a_r: &Cov3,
    a_l: &Cov3,
    level: f64,
) -> Result<EqualK> {
    check(errors, comps, 2)?;
    let s = sample_cov(errors, comps);
    let a = sub(&(a_r + a_l), comps);
    let chol = a.clone().cholesky().ok_or_else(|| {
        EstimateError::Degenerate("A_r + A_l is not positive definite for these components".into())
    })?;
    let d = comps.len() as f64;
    let k = (chol.solve(&s)).trace() / d;
    let dof = (errors.len() as f64 - 1.0) * d;
    Ok(EqualK {
        k: chi2_scale_interval(k, dof, level),
        dof,
    })
}

/// Heading-only estimate of k_s = k_r + k_l (math.md §4.3): σ_θ² = k_r A_r,θθ + k_l A_l,θθ, and
/// A_r,θθ = A_l,θθ (equal wheel travel), so k̂_s = 2 s_θ²/(A_r,θθ + A_l,θθ) (= s_θ² b²/travel).
/// The heading is exactly Gaussian under eq. 10, so the chi-square interval
/// (N − 1)s²/σ² ~ χ²_{N−1} is exact.
pub fn heading_only_ks(
    errors: &[[f64; 3]],
    a_r: &Cov3,
    a_l: &Cov3,
    level: f64,
) -> Result<Interval> {
    check(errors, &[THETA], 2)?;
    let s2 = sample_cov(errors, &[THETA])[(0, 0)];
    let a = a_r[(2, 2)] + a_l[(2, 2)];
    if !gt(a, 0.0) {
        return Err(EstimateError::Degenerate("path has no wheel travel".into()));
    }
    Ok(chi2_scale_interval(
        2.0 * s2 / a,
        errors.len() as f64 - 1.0,
        level,
    ))
}

/// Method of moments (math.md §4.3): least squares of the unique elements of S on those of
/// A_r and A_l, each element (i, j) scaled by 1/√(A_ii A_jj) (A = A_r + A_l) so that mixed units
/// weigh alike. Exact for S = P(k); may return negative values on noisy data.
pub fn moments(errors: &[[f64; 3]], comps: &[usize], a_r: &Cov3, a_l: &Cov3) -> Result<(f64, f64)> {
    check(errors, comps, 2)?;
    let s = sample_cov(errors, comps);
    let (ar, al) = (sub(a_r, comps), sub(a_l, comps));
    let d = comps.len();
    let mut rows = Vec::new();
    for i in 0..d {
        for j in i..d {
            let w = 1.0 / ((ar[(i, i)] + al[(i, i)]) * (ar[(j, j)] + al[(j, j)])).sqrt();
            rows.push((ar[(i, j)] * w, al[(i, j)] * w, s[(i, j)] * w));
        }
    }
    let m = DMatrix::from_fn(
        rows.len(),
        2,
        |r, c| if c == 0 { rows[r].0 } else { rows[r].1 },
    );
    let y = DVector::from_iterator(rows.len(), rows.iter().map(|r| r.2));
    let svd = m.svd(true, true);
    let smax = svd.singular_values.max();
    if !gt(svd.singular_values.min(), 1e-9 * smax) {
        return Err(EstimateError::Degenerate(
            "A_r and A_l are proportional on these components: k_r, k_l not separable".into(),
        ));
    }
    let c = svd
        .solve(&y, 1e-12 * smax)
        .map_err(|e| EstimateError::Degenerate(e.to_string()))?;
    Ok((c[0], c[1]))
}

/// Method of moments with parametric-bootstrap intervals: `boot_reps` samples of N Gaussian
/// errors with covariance P(k̂) (negative k̂ clamped to a tiny positive value for sampling),
/// re-estimated by [`moments`]; percentile intervals, APPROXIMATE: they cover about 90 %
/// (88–93 %) at N = 30 reverse runs (tests/est_nonsys.rs); [`ml`]'s cover 95 %.
pub fn moments_with_ci(
    errors: &[[f64; 3]],
    comps: &[usize],
    a_r: &Cov3,
    a_l: &Cov3,
    level: f64,
    boot_reps: usize,
    seed: u64,
) -> Result<(Interval, Interval)> {
    let (kr, kl) = moments(errors, comps, a_r, a_l)?;
    let floor = 1e-6 * (kr.abs() + kl.abs()).max(f64::MIN_POSITIVE);
    let p = a_r * kr.max(floor) + a_l * kl.max(floor);
    let l = nalgebra::Cholesky::new(p)
        .ok_or_else(|| EstimateError::Degenerate("fitted P(k) is not positive definite".into()))?
        .l();
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(mix_seed(seed, 41, 3));
    let mut sample = vec![[0.0; 3]; errors.len()];
    let (mut br, mut bl) = (Vec::new(), Vec::new());
    for _ in 0..boot_reps.max(1) {
        for e in sample.iter_mut() {
            let v = l * nalgebra::Vector3::from_fn(|_, _| StandardNormal.sample(&mut rng));
            *e = [v[0], v[1], v[2]];
        }
        if let Ok((r, q)) = moments(&sample, comps, a_r, a_l) {
            br.push(r);
            bl.push(q);
        }
    }
    Ok((
        percentile_interval(kr, &mut br, level),
        percentile_interval(kl, &mut bl, level),
    ))
}

/// Negative log-likelihood per ν/2: log det P + tr(P⁻¹S) (∞ if P is not positive definite).
pub fn objective(
    k_r: f64,
    k_l: f64,
    s: &DMatrix<f64>,
    ar: &DMatrix<f64>,
    al: &DMatrix<f64>,
) -> f64 {
    let p = ar * k_r + al * k_l;
    match p.cholesky() {
        Some(c) => {
            let logdet: f64 = 2.0 * c.l().diagonal().iter().map(|v| v.ln()).sum::<f64>();
            logdet + c.solve(s).trace()
        }
        None => f64::INFINITY,
    }
}

/// Fisher information of (k_r, k_l) for ν degrees of freedom:
/// I_ij = (ν/2) tr(P⁻¹A_i P⁻¹A_j).
pub fn fisher_information(
    k_r: f64,
    k_l: f64,
    ar: &DMatrix<f64>,
    al: &DMatrix<f64>,
    nu: f64,
) -> Option<[[f64; 2]; 2]> {
    let p = ar * k_r + al * k_l;
    let pinv = p.try_inverse()?;
    let m = [&pinv * ar, &pinv * al];
    let mut f = [[0.0; 2]; 2];
    for i in 0..2 {
        for j in 0..2 {
            f[i][j] = 0.5 * nu * (&m[i] * &m[j]).trace();
        }
    }
    Some(f)
}

fn inv2(f: [[f64; 2]; 2]) -> Option<[[f64; 2]; 2]> {
    let det = f[0][0] * f[1][1] - f[0][1] * f[1][0];
    (det.abs() > 0.0 && det.is_finite()).then(|| {
        [
            [f[1][1] / det, -f[0][1] / det],
            [-f[1][0] / det, f[0][0] / det],
        ]
    })
}

/// Identifiability of (k_r, k_l) from Fisher information at given k: relative sds and the
/// correlation of the two estimates (math.md §4.3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Identifiability {
    pub rel_sd_k_r: f64,
    pub rel_sd_k_l: f64,
    pub corr: f64,
}

impl Identifiability {
    /// Separable when the estimates are not almost perfectly anti-correlated and each relative
    /// sd is below 1.
    pub fn separable(&self) -> bool {
        self.corr > -0.99 && self.rel_sd_k_r < 1.0 && self.rel_sd_k_l < 1.0
    }
}

/// Fisher-information identifiability for N runs with components `comps`.
pub fn identifiability(
    k_r: f64,
    k_l: f64,
    a_r: &Cov3,
    a_l: &Cov3,
    comps: &[usize],
    n_runs: usize,
) -> Option<Identifiability> {
    let (ar, al) = (sub(a_r, comps), sub(a_l, comps));
    let c = inv2(fisher_information(k_r, k_l, &ar, &al, n_runs as f64 - 1.0)?)?;
    Some(Identifiability {
        rel_sd_k_r: c[0][0].sqrt() / k_r,
        rel_sd_k_l: c[1][1].sqrt() / k_l,
        corr: c[0][1] / (c[0][0] * c[1][1]).sqrt(),
    })
}

/// Gaussian ML result.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MlFit {
    /// Intervals by profile likelihood over log k (lower end 0 when it reaches k ≈ 0); `sd`
    /// from the Fisher information (NaN when the estimate sits on the k ≥ 0 boundary or the
    /// information is singular).
    pub k_r: Interval,
    pub k_l: Interval,
    pub corr: f64,
    pub at_boundary: bool,
    pub iterations: usize,
}

/// Gaussian maximum likelihood over k ≥ 0 (math.md §4.3):
/// argmin log det P(k) + tr(P(k)⁻¹S), by projected Fisher scoring with step halving, started
/// from the equal-k estimate.
pub fn ml(
    errors: &[[f64; 3]],
    comps: &[usize],
    a_r: &Cov3,
    a_l: &Cov3,
    level: f64,
) -> Result<MlFit> {
    check(errors, comps, 3)?;
    let s = sample_cov(errors, comps);
    let (ar, al) = (sub(a_r, comps), sub(a_l, comps));
    let nu = errors.len() as f64 - 1.0;
    let k0 = equal_k(errors, comps, a_r, a_l, level)?.k.estimate;
    let mut k = [k0, k0];
    let mut f = objective(k[0], k[1], &s, &ar, &al);
    let mut iterations = 0;
    for it in 0..500 {
        iterations = it + 1;
        let p = &ar * k[0] + &al * k[1];
        let Some(pinv) = p.try_inverse() else { break };
        let q = &pinv * &s * &pinv;
        // Score of −(ν/2)(…): g_i = (ν/2)[tr(P⁻¹SP⁻¹A_i) − tr(P⁻¹A_i)].
        let g = [
            0.5 * nu * ((&q * &ar).trace() - (&pinv * &ar).trace()),
            0.5 * nu * ((&q * &al).trace() - (&pinv * &al).trace()),
        ];
        let Some(fi) = fisher_information(k[0], k[1], &ar, &al, nu).and_then(inv2) else {
            break;
        };
        let step = [
            fi[0][0] * g[0] + fi[0][1] * g[1],
            fi[1][0] * g[0] + fi[1][1] * g[1],
        ];
        let mut t = 1.0;
        let mut moved = false;
        while t > 1e-12 {
            let kn = [(k[0] + t * step[0]).max(0.0), (k[1] + t * step[1]).max(0.0)];
            let fnew = objective(kn[0], kn[1], &s, &ar, &al);
            if fnew <= f {
                let change = (kn[0] - k[0]).abs() + (kn[1] - k[1]).abs();
                k = kn;
                moved = f - fnew > 0.0 || change > 0.0;
                f = fnew;
                if change <= 1e-12 * (k[0] + k[1]) {
                    moved = false;
                }
                break;
            }
            t *= 0.5;
        }
        if !moved {
            break;
        }
    }
    let at_boundary = k[0] <= 0.0 || k[1] <= 0.0;
    let cov = if at_boundary {
        None
    } else {
        fisher_information(k[0], k[1], &ar, &al, nu).and_then(inv2)
    };
    let (sd_r, sd_l, corr) = match cov {
        Some(c) => (
            c[0][0].sqrt(),
            c[1][1].sqrt(),
            c[0][1] / (c[0][0] * c[1][1]).sqrt(),
        ),
        None => (f64::NAN, f64::NAN, f64::NAN),
    };
    // Profile-likelihood intervals over log k (the Wald ones at the Fisher information of k̂
    // covered k_l 0.89 on 30 reverse runs, tests/est_nonsys.rs): deviance ν·(log det P +
    // tr(P⁻¹S)), the other k minimised out.
    use super::legs::{checked_optimum, profile_k, LOG_K_MAX, LOG_K_MIN};
    let dev = |u: [f64; 2]| {
        let u = u.map(|v| v.clamp(LOG_K_MIN, LOG_K_MAX));
        nu * objective(u[0].exp(), u[1].exp(), &s, &ar, &al)
    };
    let u_hat = k.map(|v| v.max(f64::MIN_POSITIVE).ln().clamp(LOG_K_MIN, LOG_K_MAX));
    // The profile searches' initial steps: the relative sds at the scoring optimum.
    let steps = |_: [f64; 2]| [sd_r / k[0], sd_l / k[1]];
    let (u, [r_ends, l_ends]) = checked_optimum(&dev, u_hat, steps, level);
    // A lower deviance met by the profile searches moves the estimate there.
    let k = if u == u_hat { k } else { u.map(f64::exp) };
    Ok(MlFit {
        k_r: profile_k(k[0], sd_r, &r_ends, level),
        k_l: profile_k(k[1], sd_l, &l_ends, level),
        corr,
        at_boundary,
        iterations,
    })
}

/// Reverse-protocol estimate (math.md §4.3): k_s from the heading only (exact chi-square
/// interval), ρ̂ = corr(x, θ) = k_d/k_s, k̂_d = k̂_s ρ̂, k_r = (k_s + k_d)/2, k_l = (k_s − k_d)/2.
/// The k_d, k_r, k_l intervals are from a parametric bootstrap (Gaussian errors with
/// covariance P(k̂_r, k̂_l), `boot_reps` replicates, seeded), APPROXIMATE: they cover about
/// 90 % (88–93 %) at N = 30 runs (tests/est_nonsys.rs); [`ml`]'s cover 95 %.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ReverseFit {
    pub k_s: Interval,
    pub k_d: Interval,
    pub k_r: Interval,
    pub k_l: Interval,
    pub rho_x_theta: f64,
}

fn reverse_point(errors: &[[f64; 3]], a_r: &Cov3, a_l: &Cov3) -> Result<(f64, f64, f64)> {
    let s = sample_cov(errors, &[X, THETA]);
    let rho = s[(0, 1)] / (s[(0, 0)] * s[(1, 1)]).sqrt();
    let ks = 2.0 * s[(1, 1)] / (a_r[(2, 2)] + a_l[(2, 2)]);
    if !rho.is_finite() || !ks.is_finite() {
        return Err(EstimateError::Degenerate(
            "zero spread in x or θ: cannot estimate k".into(),
        ));
    }
    Ok((ks, ks * rho, rho))
}

/// See [`ReverseFit`]. `errors` are the final (x, y, θ) errors of reverse-protocol runs.
pub fn reverse_protocol(
    errors: &[[f64; 3]],
    a_r: &Cov3,
    a_l: &Cov3,
    level: f64,
    boot_reps: usize,
    seed: u64,
) -> Result<ReverseFit> {
    check(errors, &ALL, 3)?;
    let k_s = heading_only_ks(errors, a_r, a_l, level)?;
    let (ks, kd, rho) = reverse_point(errors, a_r, a_l)?;
    let (kr, kl) = (0.5 * (ks + kd), 0.5 * (ks - kd));
    // Parametric bootstrap from the fitted model.
    let p = a_r * kr.max(ks * 1e-6) + a_l * kl.max(ks * 1e-6);
    let chol = nalgebra::Cholesky::new(p)
        .ok_or_else(|| EstimateError::Degenerate("fitted P(k) is not positive definite".into()))?;
    let l = chol.l();
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(mix_seed(seed, 31, 7));
    let n = errors.len();
    let mut sample = vec![[0.0; 3]; n];
    let (mut bd, mut br, mut bl) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..boot_reps.max(1) {
        for e in sample.iter_mut() {
            let z = nalgebra::Vector3::from_fn(|_, _| StandardNormal.sample(&mut rng));
            let v = l * z;
            *e = [v[0], v[1], v[2]];
        }
        if let Ok((s, d, _)) = reverse_point(&sample, a_r, a_l) {
            bd.push(d);
            br.push(0.5 * (s + d));
            bl.push(0.5 * (s - d));
        }
    }
    Ok(ReverseFit {
        k_s,
        k_d: percentile_interval(kd, &mut bd, level),
        k_r: percentile_interval(kr, &mut br, level),
        k_l: percentile_interval(kl, &mut bl, level),
        rho_x_theta: rho,
    })
}

/// What can be said about k_r, k_l from a protocol.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum KEstimate {
    /// k_r and k_l separately (reverse protocol).
    Separate {
        k_r: Interval,
        k_l: Interval,
        k_s: Interval,
        method: String,
    },
    /// Only k_r = k_l = k can be estimated; `reason` says why.
    NotSeparatelyIdentifiable {
        k: Interval,
        k_s: Interval,
        reason: String,
    },
}

/// k from N back-and-forth runs of `protocol` (math.md §4.3): the reverse protocol separates
/// k_r and k_l; the turn-around protocol only gives the equal-k estimate (x, y, θ).
pub fn estimate_k(
    errors: &[[f64; 3]],
    a_r: &Cov3,
    a_l: &Cov3,
    protocol: Protocol,
    level: f64,
    seed: u64,
) -> Result<KEstimate> {
    let k_s = heading_only_ks(errors, a_r, a_l, level)?;
    match protocol {
        Protocol::Reverse => {
            let r = reverse_protocol(errors, a_r, a_l, level, 1000, seed)?;
            Ok(KEstimate::Separate {
                k_r: r.k_r,
                k_l: r.k_l,
                k_s,
                method: "reverse protocol: k_s from heading (chi-square), k_d = k_s·corr(x, θ); \
                         k_r, k_l intervals by parametric bootstrap"
                    .into(),
            })
        }
        Protocol::TurnAround | Protocol::HandTurn => {
            let eq = equal_k(errors, &ALL, a_r, a_l, level)?;
            let mut reason = String::from(
                "turn-around protocol: the along-track/heading correlations that carry \
                 k_d = k_r − k_l cancel exactly (math.md §4.3), so k_r and k_l are not \
                 separately identifiable; reported k assumes k_r = k_l (chi-square interval). \
                 Drive forward and back in reverse to separate them.",
            );
            let k = eq.k.estimate;
            if let Some(id) = identifiability(k, k, a_r, a_l, &ALL, errors.len()) {
                reason.push_str(&format!(
                    " Fisher information at k̂: sd(k_r)/k_r = {:.1}, corr(k̂_r, k̂_l) = {:.3}.",
                    id.rel_sd_k_r, id.corr
                ));
            }
            Ok(KEstimate::NotSeparatelyIdentifiable {
                k: eq.k,
                k_s,
                reason,
            })
        }
    }
}
