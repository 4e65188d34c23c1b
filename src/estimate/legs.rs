//! k_r, k_l and the distance scale E_s from individual straight legs with ground truth at
//! both ends (math.md §4, generalised from N identical runs to any set of legs).
//!
//! Each leg i of signed belief length L_i has a final error e_i ∈ R³ (x, y, θ in the leg's
//! start frame, true − odometry with the calibrated parameters) modelled as
//!
//! e_i ~ N(X_i β, P_i(k)),   P_i(k) = k_r A_r,i + k_l A_l,i + R_i,
//!
//! with (A_r,i, A_l,i) of eq. 9 along the leg's recorded increments, R_i the ground-truth
//! measurement noise of the two stop poses, and a mean X_i β that absorbs what the
//! calibration left: β_s = E_s − 1 (every distance wrong by the same factor) and β_θ, a
//! residual heading drift per metre (a residual E_d error). X_i is the end pose's sensitivity
//! to (β_s, β_θ) along the recorded leg ([`LegObs::design`]; (β_s L_i, β_θ L_i²/2, β_θ L_i)
//! on a straight leg, and on an arc also an along-track effect of β_θ). k is fitted by
//! restricted maximum likelihood (the mean profiled out by generalised least squares, with
//! the REML log-det term so that the two mean parameters do not bias k down), over log k by
//! Nelder–Mead. Intervals: k_r and k_l by profile likelihood (the REML deviance minimised
//! over the other k, cut at χ²₁(level)), k_s from the Fisher information, Wald on the log
//! scale; E_s from the GLS covariance at k̂. Legs of one direction with ground-truth noise R_i ≪ A k carry
//! k_d = k_r − k_l through corr(x, θ) = k_d L/(2b)/…, which the turn-around protocol's run
//! errors cancel; the Fisher information says how well the legs at hand separate them.

use super::nonsys::Identifiability;
use super::uncertainty::{chi2_quantile, normal_quantile, Interval};
use super::{EstimateError, Result};
use crate::model::covariance::Cov3;
use nalgebra::{Matrix2, Matrix3, Matrix3x2, Vector2, Vector3};
use serde::Serialize;

/// One straight leg.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LegObs {
    /// Final error (x, y, θ) in the leg's start frame, true − odometry.
    pub error: [f64; 3],
    /// Signed belief length, m.
    pub length_m: f64,
    /// Sensitivity of the error's mean to (β_s, β_θ) along the recorded leg
    /// ([`LegObs::straight_design`] for a leg that does not curve).
    pub design: [[f64; 2]; 3],
    /// Eq. 9 sensitivities along the leg for unit k_r and unit k_l.
    pub a_r: Cov3,
    pub a_l: Cov3,
    /// Ground-truth measurement covariance of the error.
    pub noise: Cov3,
}

/// Result of [`fit_legs`].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LegFit {
    pub k_r: Interval,
    pub k_l: Interval,
    /// k_s = k_r + k_l.
    pub k_s: Interval,
    /// Distance scale E_s = 1 + β_s (true mean wheel radius / the radius used).
    pub e_s: Interval,
    /// Residual heading drift, rad per metre of straight travel.
    pub drift_rad_per_m: Interval,
    /// Fisher-information identifiability of k_r and k_l from these legs.
    pub identifiability: Option<Identifiability>,
    pub legs: usize,
    /// A k at the lower search bound (≈ 0): its interval is one-sided in effect.
    pub at_boundary: bool,
}

impl LegObs {
    /// The mean's design for a straight leg of signed length `l`: (β_s L, β_θ L²/2, β_θ L).
    pub fn straight_design(l: f64) -> [[f64; 2]; 3] {
        [[l, 0.0], [0.0, 0.5 * l * l], [0.0, l]]
    }

    fn x(&self) -> Matrix3x2<f64> {
        let d = &self.design;
        Matrix3x2::new(d[0][0], d[0][1], d[1][0], d[1][1], d[2][0], d[2][1])
    }
}

fn cov(k_r: f64, k_l: f64, o: &LegObs) -> Matrix3<f64> {
    o.a_r * k_r + o.a_l * k_l + o.noise
}

/// Expected shortfall of the true along-track travel of a straight leg below the odometry's,
/// m (see [`centred_error`]).
fn wiggle_shortfall(k_r: f64, k_l: f64, o: &LegObs) -> f64 {
    (k_r * o.a_r[(2, 2)] + k_l * o.a_l[(2, 2)]) * o.length_m.abs() / 4.0
}

/// The leg's error less its second-order mean in k: the heading random walk the slip drives
/// makes the true path wiggle about the straight odometry, so the true along-track travel is
/// shorter by E ∫₀ᴸ δθ(s)²/2 ds = (k_r A_r,θθ + k_l A_l,θθ)·|L|/4 (var δθ(s) grows linearly
/// with s to A_θθ at the end). At the paper's k ≈ 2·10⁻⁶ m and b = 0.385 m this is 0.3 mm on
/// a 10 m leg, a bias of −3·10⁻⁵ in E_s if left in the scale.
fn centred_error(k_r: f64, k_l: f64, o: &LegObs) -> Vector3<f64> {
    let wiggle = wiggle_shortfall(k_r, k_l, o);
    // Along the direction of travel: a reverse leg's shortfall is in +x.
    Vector3::new(
        o.error[0] + wiggle * o.length_m.signum(),
        o.error[1],
        o.error[2],
    )
}

/// GLS of the mean at given k: (β̂, M = Σ XᵀP⁻¹X, REML objective). None if some P_i is not
/// positive definite.
fn profile(k_r: f64, k_l: f64, obs: &[LegObs]) -> Option<(Vector2<f64>, Matrix2<f64>, f64)> {
    let mut m = Matrix2::zeros();
    let mut v = Vector2::zeros();
    let mut logdet = 0.0;
    let mut chols = Vec::with_capacity(obs.len());
    for o in obs {
        let c = cov(k_r, k_l, o).cholesky()?;
        logdet += 2.0 * c.l().diagonal().iter().map(|d| d.ln()).sum::<f64>();
        let x = o.x();
        let pix = c.solve(&x);
        m += x.transpose() * pix;
        v += pix.transpose() * centred_error(k_r, k_l, o);
        chols.push(c);
    }
    let mc = m.cholesky()?;
    let beta = mc.solve(&v);
    let mut quad = 0.0;
    for (o, c) in obs.iter().zip(&chols) {
        let r = centred_error(k_r, k_l, o) - o.x() * beta;
        quad += r.dot(&c.solve(&r));
    }
    let reml = 2.0 * mc.l().diagonal().iter().map(|d| d.ln()).sum::<f64>();
    Some((beta, m, logdet + quad + reml))
}

pub(super) const LOG_K_MIN: f64 = -32.0; // k ≈ 1.3e-14 m
pub(super) const LOG_K_MAX: f64 = -2.0;

/// Minimises `f` over R² by Nelder–Mead from `x0` with initial step `step`.
pub fn nelder_mead(f: impl Fn([f64; 2]) -> f64, x0: [f64; 2], step: f64, iters: usize) -> [f64; 2] {
    let mut s = [x0, [x0[0] + step, x0[1]], [x0[0], x0[1] + step]];
    let mut fs = s.map(&f);
    for _ in 0..iters {
        let mut idx = [0usize, 1, 2];
        idx.sort_by(|&a, &b| fs[a].total_cmp(&fs[b]));
        s = idx.map(|i| s[i]);
        fs = idx.map(|i| fs[i]);
        if (fs[2] - fs[0]).abs() <= 1e-10 * (1.0 + fs[0].abs())
            && (s[2][0] - s[0][0]).abs().max((s[2][1] - s[0][1]).abs()) < 1e-7
        {
            break;
        }
        let c = [(s[0][0] + s[1][0]) / 2.0, (s[0][1] + s[1][1]) / 2.0];
        let at = |t: f64| [c[0] + t * (s[2][0] - c[0]), c[1] + t * (s[2][1] - c[1])];
        let xr = at(-1.0);
        let fr = f(xr);
        if fr < fs[0] {
            let xe = at(-2.0);
            let fe = f(xe);
            if fe < fr {
                s[2] = xe;
                fs[2] = fe;
            } else {
                s[2] = xr;
                fs[2] = fr;
            }
        } else if fr < fs[1] {
            s[2] = xr;
            fs[2] = fr;
        } else {
            let xc = if fr < fs[2] { at(-0.5) } else { at(0.5) };
            let fc = f(xc);
            if fc < fs[2].min(fr) {
                s[2] = xc;
                fs[2] = fc;
            } else {
                for i in 1..3 {
                    s[i] = [(s[i][0] + s[0][0]) / 2.0, (s[i][1] + s[0][1]) / 2.0];
                    fs[i] = f(s[i]);
                }
            }
        }
    }
    let best = (0..3).min_by(|&a, &b| fs[a].total_cmp(&fs[b])).unwrap_or(0);
    s[best]
}

/// Expected Fisher information of (k_r, k_l): I_ab = ½ Σ tr(P⁻¹A_a P⁻¹A_b).
pub fn leg_fisher(k_r: f64, k_l: f64, obs: &[LegObs]) -> Option<Matrix2<f64>> {
    let mut f = Matrix2::zeros();
    for o in obs {
        let pinv = cov(k_r, k_l, o).try_inverse()?;
        let m = [pinv * o.a_r, pinv * o.a_l];
        for a in 0..2 {
            for b in 0..2 {
                f[(a, b)] += 0.5 * (m[a] * m[b]).trace();
            }
        }
    }
    Some(f)
}

/// Minimises `f` over [lo, hi] from `x0`: bracketing downhill in steps that double from
/// `step`, then golden-section search to `tol`. Returns (argmin, min).
fn min_1d(f: impl Fn(f64) -> f64, x0: f64, step: f64, lo: f64, hi: f64, tol: f64) -> (f64, f64) {
    let x0 = x0.clamp(lo, hi);
    let f0 = f(x0);
    // Downhill direction.
    let (mut dir, mut x1) = (1.0, (x0 + step).min(hi));
    let mut f1 = f(x1);
    if f1 > f0 {
        dir = -1.0;
        x1 = (x0 - step).max(lo);
        f1 = f(x1);
        if f1 > f0 {
            return golden(&f, x0 - step, x0 + step, lo, hi, tol);
        }
    }
    // Walk downhill until the function rises again or the bound is reached.
    let (mut a, mut b, mut fb) = (x0, x1, f1);
    let mut h = step;
    loop {
        h *= 2.0;
        let c = (b + dir * h).clamp(lo, hi);
        let fc = f(c);
        if fc > fb || c == b {
            return golden(&f, a.min(c), a.max(c), lo, hi, tol);
        }
        (a, b, fb) = (b, c, fc);
    }
}

/// Golden-section search on [a, b] ∩ [lo, hi].
fn golden(f: &impl Fn(f64) -> f64, a: f64, b: f64, lo: f64, hi: f64, tol: f64) -> (f64, f64) {
    const R: f64 = 0.618_033_988_749_894_8;
    let (mut a, mut b) = (a.max(lo), b.min(hi));
    let mut c = b - R * (b - a);
    let mut d = a + R * (b - a);
    let (mut fc, mut fd) = (f(c), f(d));
    while b - a > tol {
        if fc < fd {
            b = d;
            (d, fd) = (c, fc);
            c = b - R * (b - a);
            fc = f(c);
        } else {
            a = c;
            (c, fc) = (d, fd);
            d = a + R * (b - a);
            fd = f(d);
        }
    }
    if fc < fd {
        (c, fc)
    } else {
        (d, fd)
    }
}

/// One profile-likelihood interval on the log scale ([`profile_interval`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct ProfileEnds {
    /// Lower end; `LOG_K_MIN` when it reaches k ≈ 0.
    pub lo: f64,
    /// Upper end; +∞ when the deviance stays within the cut up to `LOG_K_MAX` (the data do
    /// not bound k from above).
    pub hi: f64,
    /// The deviance at the optimum the search started from.
    pub at_optimum: f64,
    /// The lowest deviance the search met, and where: below `at_optimum` when the optimiser
    /// stopped short of the minimum.
    pub lowest: f64,
    pub lowest_at: [f64; 2],
}

/// Profile-likelihood interval of coordinate `which` of a deviance `dev` over (log k_r,
/// log k_l) with minimum at `u_hat`: the values u with min over the other coordinate of
/// dev − min dev ≤ χ²₁(level).
pub(super) fn profile_interval(
    dev: &impl Fn([f64; 2]) -> f64,
    u_hat: [f64; 2],
    which: usize,
    scale: f64,
    level: f64,
) -> ProfileEnds {
    let other = 1 - which;
    let at = move |u: f64, v: f64| {
        let mut x = [0.0; 2];
        x[which] = u;
        x[other] = v;
        x
    };
    let prof = |u: f64, v0: f64| min_1d(|v| dev(at(u, v)), v0, 0.25, LOG_K_MIN, LOG_K_MAX, 1e-4);
    let (v_hat, p_hat) = prof(u_hat[which], u_hat[other]);
    let f_min = p_hat.min(dev(u_hat));
    let q = chi2_quantile(level, 1.0);
    let step = if scale.is_finite() && scale > 0.0 {
        scale.clamp(0.05, 3.0)
    } else {
        0.5
    };
    let mut seen = (p_hat, at(u_hat[which], v_hat));
    let mut see = |u: f64, v: f64, p: f64| {
        if p < seen.0 {
            seen = (p, at(u, v));
        }
    };
    let mut end = |sign: f64| -> f64 {
        // Outward until the profile deviance exceeds the threshold (or a bound is reached).
        let (mut inside, mut v) = (u_hat[which], u_hat[other]);
        let mut h = step;
        let mut outside = loop {
            let u = (inside + sign * h).clamp(LOG_K_MIN, LOG_K_MAX);
            let (vv, p) = prof(u, v);
            see(u, vv, p);
            if p - f_min > q {
                break u;
            }
            if u == LOG_K_MIN || u == LOG_K_MAX {
                return if u == LOG_K_MAX { f64::INFINITY } else { u };
            }
            (inside, v) = (u, vv);
            h *= 1.6;
        };
        // Bisection on the log scale to 10⁻³ (0.1 % of k).
        while (outside - inside).abs() > 1e-3 {
            let mid = 0.5 * (inside + outside);
            let (vv, p) = prof(mid, v);
            see(mid, vv, p);
            if p - f_min > q {
                outside = mid;
            } else {
                (inside, v) = (mid, vv);
            }
        }
        0.5 * (inside + outside)
    };
    let (lo, hi) = (end(-1.0), end(1.0));
    ProfileEnds {
        lo,
        hi,
        at_optimum: f_min,
        lowest: seen.0,
        lowest_at: seen.1,
    }
}

/// A deviance drop that says the optimiser stopped short (χ²₁'s 95 % cut is 3.84: 10⁻³
/// moves an interval end by well under 0.1 %).
const MISSED_MINIMUM: f64 = 1e-3;

/// The optimum of `dev` from `u` with both profile intervals (`scale(u)`: their initial steps
/// on the log scale). When a profile search meets a deviance lower than the optimum's by
/// more than [`MISSED_MINIMUM`], the optimiser had stopped short: it is restarted from the
/// lowest point met and the intervals are redone (at most three times).
pub(super) fn checked_optimum(
    dev: &impl Fn([f64; 2]) -> f64,
    mut u: [f64; 2],
    scale: impl Fn([f64; 2]) -> [f64; 2],
    level: f64,
) -> ([f64; 2], [ProfileEnds; 2]) {
    let mut round = 0;
    loop {
        let s = scale(u);
        let ends = [0, 1].map(|i| profile_interval(dev, u, i, s[i], level));
        let worst = if ends[0].lowest <= ends[1].lowest {
            ends[0]
        } else {
            ends[1]
        };
        if round == 3 || worst.lowest >= worst.at_optimum - MISSED_MINIMUM {
            return (u, ends);
        }
        u = nelder_mead(dev, worst.lowest_at, 0.2, 400).map(|v| v.clamp(LOG_K_MIN, LOG_K_MAX));
        round += 1;
    }
}

/// Profile-likelihood interval for k from [`profile_interval`]'s ends: a lower end at the
/// search bound is reported as 0, an upper end beyond it as +∞.
pub(super) fn profile_k(k: f64, sd: f64, ends: &ProfileEnds, level: f64) -> Interval {
    Interval {
        estimate: k,
        sd,
        lo: if ends.lo <= LOG_K_MIN {
            0.0
        } else {
            ends.lo.exp()
        },
        hi: ends.hi.exp(),
        level,
    }
}

/// Wald interval on the log scale: k̂·exp(±z·sd/k̂) (k > 0 always).
fn log_wald(k: f64, sd: f64, level: f64) -> Interval {
    let z = normal_quantile(0.5 + level / 2.0);
    let s = sd / k;
    Interval {
        estimate: k,
        sd,
        lo: k * (-z * s).exp(),
        hi: k * (z * s).exp(),
        level,
    }
}

/// Fits k_r, k_l, E_s and the residual drift to straight legs (see the module doc).
pub fn fit_legs(obs: &[LegObs], level: f64) -> Result<LegFit> {
    if obs.len() < 4 {
        return Err(EstimateError::NotEnoughData(format!(
            "k from straight legs needs at least 4 legs with ground truth at both ends (got {})",
            obs.len()
        )));
    }
    if obs
        .iter()
        .any(|o| o.error.iter().any(|v| !v.is_finite()) || !o.length_m.is_finite())
    {
        return Err(EstimateError::InvalidInput(
            "non-finite leg error or length".into(),
        ));
    }
    let obj = |u: [f64; 2]| -> f64 {
        let u = u.map(|v| v.clamp(LOG_K_MIN, LOG_K_MAX));
        profile(u[0].exp(), u[1].exp(), obs).map_or(f64::INFINITY, |p| p.2)
    };
    // Start from the heading moment estimate: var θ ≈ k_s |L| / b² with b from A's θθ entry.
    let ks0: f64 = {
        let (mut num, mut den) = (0.0, 0.0);
        for o in obs {
            num += o.error[2].powi(2);
            den += o.a_r[(2, 2)] + o.a_l[(2, 2)];
        }
        (num / den.max(1e-300)).max(1e-12)
    };
    let x0 = [(0.5 * ks0).ln(), (0.5 * ks0).ln()];
    let mut u = nelder_mead(obj, x0, 1.0, 400);
    // Polish from the optimum (NM can stall on the first simplex's scale).
    u = nelder_mead(obj, u, 0.2, 400);
    let u = u.map(|v| v.clamp(LOG_K_MIN, LOG_K_MAX));
    // k_r and k_l by profile likelihood: their difference is weakly identified by few legs
    // of one direction, and a profile interval is as wide and as lopsided as that leaves it
    // (down to k = 0), where a Wald interval at k̂'s Fisher information is not (docs/coverage.md).
    let rel_sd = |u: [f64; 2]| {
        let k = u.map(f64::exp);
        match leg_fisher(k[0], k[1], obs).and_then(|f| f.try_inverse()) {
            Some(c) => [c[(0, 0)].sqrt() / k[0], c[(1, 1)].sqrt() / k[1]],
            None => [f64::NAN; 2],
        }
    };
    let (u, [r_ends, l_ends]) = checked_optimum(&obj, u, rel_sd, level);
    let (k_r, k_l) = (u[0].exp(), u[1].exp());
    let (beta, m, _) = profile(k_r, k_l, obs).ok_or_else(|| {
        EstimateError::Degenerate("leg covariance not positive definite at the optimum".into())
    })?;
    let at_boundary = u.iter().any(|&v| v <= LOG_K_MIN + 1.0);
    let fisher = leg_fisher(k_r, k_l, obs).and_then(|f| f.try_inverse());
    let (sd_r, sd_l, c_rl) = match fisher {
        Some(c) => (c[(0, 0)].sqrt(), c[(1, 1)].sqrt(), c[(0, 1)]),
        None => (f64::NAN, f64::NAN, f64::NAN),
    };
    let sd_s = (sd_r * sd_r + sd_l * sd_l + 2.0 * c_rl).max(0.0).sqrt();
    let mcov = m.try_inverse().ok_or_else(|| {
        EstimateError::Degenerate("legs do not determine the scale (all lengths zero?)".into())
    })?;
    let identifiability = fisher.map(|c| Identifiability {
        rel_sd_k_r: sd_r / k_r,
        rel_sd_k_l: sd_l / k_l,
        corr: c[(0, 1)] / (c[(0, 0)] * c[(1, 1)]).sqrt(),
    });
    Ok(LegFit {
        k_r: profile_k(k_r, sd_r, &r_ends, level),
        k_l: profile_k(k_l, sd_l, &l_ends, level),
        k_s: log_wald(k_r + k_l, sd_s, level),
        e_s: Interval::wald(1.0 + beta[0], mcov[(0, 0)].sqrt(), level),
        drift_rad_per_m: Interval::wald(beta[1], mcov[(1, 1)].sqrt(), level),
        identifiability,
        legs: obs.len(),
        at_boundary,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::covariance::closed_form_line;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    const B: f64 = 0.385;

    fn legs(n: usize, k_r: f64, k_l: f64, e_s: f64, noise_sd: f64, seed: u64) -> Vec<LegObs> {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
        (0..n)
            .map(|i| {
                let l = if i % 3 == 0 { 4.0 } else { 10.0 };
                let a_r = closed_form_line(l, 1.0, 0.0, B);
                let a_l = closed_form_line(l, 0.0, 1.0, B);
                let noise = Cov3::from_diagonal(&Vector3::new(
                    noise_sd * noise_sd,
                    noise_sd * noise_sd,
                    (noise_sd / 2.0).powi(2),
                ));
                let p = a_r * k_r + a_l * k_l + noise;
                let ch = p.cholesky().unwrap();
                let z = Vector3::from_fn(|_, _| StandardNormal.sample(&mut rng));
                let mut o = LegObs {
                    error: [0.0; 3],
                    length_m: l,
                    design: LegObs::straight_design(l),
                    a_r,
                    a_l,
                    noise,
                };
                let short = wiggle_shortfall(k_r, k_l, &o);
                let e = ch.l() * z + Vector3::new((e_s - 1.0) * l - short, 0.0, 0.0);
                o.error = [e[0], e[1], e[2]];
                o
            })
            .collect()
    }

    #[test]
    fn wiggle_shortfall_matches_a_monte_carlo_of_slipping_wheels() {
        // Independent kinematics: 10 m straight legs in 2000 steps, each wheel's ground
        // travel ds + √(k ds)·z, exact-enough midpoint integration of the heading. The mean
        // along-track shortfall must be (k_r + k_l) L²/(4 b²) (second order in the heading).
        let (l, b, k_r, k_l) = (10.0, B, 3e-5, 1e-5);
        let (n_legs, steps) = (3000, 2000);
        let ds = l / steps as f64;
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(42);
        let (mut sum, mut sum2) = (0.0, 0.0);
        for _ in 0..n_legs {
            let (mut x, mut th) = (0.0f64, 0.0f64);
            for _ in 0..steps {
                let zr: f64 = StandardNormal.sample(&mut rng);
                let zl: f64 = StandardNormal.sample(&mut rng);
                let (sr, sl) = (ds + (k_r * ds).sqrt() * zr, ds + (k_l * ds).sqrt() * zl);
                let dth = (sr - sl) / b;
                x += 0.5 * (sr + sl) * (th + 0.5 * dth).cos();
                th += dth;
            }
            let short = l - x;
            sum += short;
            sum2 += short * short;
        }
        let mean = sum / n_legs as f64;
        let se = ((sum2 / n_legs as f64 - mean * mean) / n_legs as f64).sqrt();
        let o = LegObs {
            error: [0.0; 3],
            length_m: l,
            design: LegObs::straight_design(l),
            a_r: closed_form_line(l, 1.0, 0.0, b),
            a_l: closed_form_line(l, 0.0, 1.0, b),
            noise: Cov3::zeros(),
        };
        let want = wiggle_shortfall(k_r, k_l, &o);
        assert!(
            ((k_r + k_l) * l * l / (4.0 * b * b) - want).abs() < 1e-12 * want.max(1.0),
            "closed form {want}"
        );
        // 4·10⁻⁵·100/(4·0.148) ≈ 6.7 mm against a standard error of ≈ 0.2 mm.
        assert!(mean > 10.0 * se, "mean {mean} se {se}");
        assert!(
            (mean - want).abs() < 4.0 * se,
            "mean {mean} vs {want} (se {se})"
        );
    }

    #[test]
    fn profile_interval_of_a_correlated_quadratic_is_its_marginal_wald_interval() {
        // Deviance dᵀC⁻¹d with C = [[0.09, −0.06], [−0.06, 0.16]] about (−14, −13): minimising
        // over the other coordinate leaves (u_i − û_i)²/C_ii, so the 95 % profile interval is
        // û_i ± 1.959964·√C_ii exactly (0.588, 0.784).
        let (c00, c01, c11) = (0.09, -0.06, 0.16);
        let det = c00 * c11 - c01 * c01;
        let u_hat = [-14.0, -13.0];
        let dev = |u: [f64; 2]| {
            let (a, b) = (u[0] - u_hat[0], u[1] - u_hat[1]);
            (c11 * a * a - 2.0 * c01 * a * b + c00 * b * b) / det
        };
        for (i, c) in [(0, c00), (1, c11)] {
            let e = profile_interval(&dev, u_hat, i, 0.3, 0.95);
            let half = 1.959_963_985 * f64::sqrt(c);
            assert!((e.lo - (u_hat[i] - half)).abs() < 1e-3, "{i}: lo {}", e.lo);
            assert!((e.hi - (u_hat[i] + half)).abs() < 1e-3, "{i}: hi {}", e.hi);
            assert!(e.lowest.abs() < 1e-8 && e.at_optimum.abs() < 1e-8);
        }
        // A lower end that reaches the search bound is k = 0.
        let flat = |u: [f64; 2]| {
            (u[1] + 13.0).powi(2)
                + if u[0] > -20.0 {
                    (u[0] + 20.0).powi(2)
                } else {
                    0.0
                }
        };
        let e = profile_interval(&flat, [-25.0, -13.0], 0, 1.0, 0.95);
        assert_eq!(e.lo, LOG_K_MIN);
        assert_eq!(profile_k(1e-11, 1e-11, &e, 0.95).lo, 0.0);
        // An upper end that the deviance never reaches within the search is unbounded, not
        // the bound's k = e⁻² ≈ 0.135 m.
        let rising_slowly = |u: [f64; 2]| (u[1] + 13.0).powi(2) + 1e-3 * (u[0] + 20.0).abs();
        let e = profile_interval(&rising_slowly, [-20.0, -13.0], 0, 1.0, 0.95);
        assert_eq!(e.hi, f64::INFINITY);
        assert_eq!(profile_k(2e-9, 1e-9, &e, 0.95).hi, f64::INFINITY);
        assert!(e.lo < -20.0);
    }

    #[test]
    fn a_profile_search_that_meets_a_lower_deviance_restarts_the_optimum_there() {
        // Two basins along u₀: a shallow one at −16 (deviance 2) where the optimiser stopped,
        // and the true minimum at −12 (deviance 0), 4 log units away: within the profile
        // search's reach but not a local step's.
        let dev = |u: [f64; 2]| {
            let a = 2.0 + 4.0 * (u[0] + 16.0).powi(2);
            let b = 0.5 * (u[0] + 12.0).powi(2);
            a.min(b) + (u[1] + 14.0).powi(2)
        };
        let first = profile_interval(&dev, [-16.0, -14.0], 0, 0.5, 0.95);
        assert!(first.lowest < first.at_optimum - 1.0, "{first:?}");
        let (u, [e0, e1]) = checked_optimum(&dev, [-16.0, -14.0], |_| [0.5, 0.5], 0.95);
        assert!(
            (u[0] + 12.0).abs() < 1e-3 && (u[1] + 14.0).abs() < 1e-3,
            "{u:?}"
        );
        // At the true minimum the intervals are the quadratic's: ±√(3.8415/0.5) in u₀
        // (cut off below by the other basin, whose deviance 2 + … exceeds 3.84 only beyond
        // ±0.46 of −16) and ±√3.8415 in u₁.
        assert!(
            (e0.hi - (-12.0 + (3.841_459_f64 / 0.5).sqrt())).abs() < 2e-3,
            "{e0:?}"
        );
        assert!(
            (e1.hi - (-14.0 + 3.841_459_f64.sqrt())).abs() < 2e-3,
            "{e1:?}"
        );
        assert!(e0.lowest >= e0.at_optimum - MISSED_MINIMUM);
    }

    #[test]
    fn nelder_mead_finds_a_quadratic_minimum() {
        let x = nelder_mead(
            |u| (u[0] - 1.5).powi(2) + 3.0 * (u[1] + 0.5).powi(2) + u[0] * u[1],
            [0.0, 0.0],
            1.0,
            500,
        );
        // ∂/∂u0: 2(u0−1.5) + u1 = 0; ∂/∂u1: 6(u1+0.5) + u0 = 0 → u1 = 3 − 2u0, 21 − 11u0 = 0:
        // u0 = 21/11, u1 = −9/11.
        assert!((x[0] - 21.0 / 11.0).abs() < 1e-5 && (x[1] + 9.0 / 11.0).abs() < 1e-5);
    }

    #[test]
    fn a_scale_error_appears_as_x_growing_with_length() {
        // Noise-free errors: x = 0.01·L exactly, k tiny: E_s = 1.01.
        let obs: Vec<LegObs> = legs(12, 1e-6, 1e-6, 1.0, 0.002, 3)
            .into_iter()
            .map(|mut o| {
                o.error = [0.01 * o.length_m, 0.0, 0.0];
                o
            })
            .collect();
        let f = fit_legs(&obs, 0.95).unwrap();
        assert!((f.e_s.estimate - 1.01).abs() < 1e-9, "{:?}", f.e_s);
        assert!(f.drift_rad_per_m.estimate.abs() < 1e-12);
    }

    #[test]
    fn recovers_unequal_k_from_many_legs() {
        let f = fit_legs(&legs(400, 3e-6, 1e-6, 1.003, 0.001, 9), 0.95).unwrap();
        assert!(f.k_r.contains(3e-6) && f.k_l.contains(1e-6), "{f:?}");
        assert!((f.k_r.estimate / 3e-6 - 1.0).abs() < 0.3);
        assert!(f.e_s.contains(1.003));
        assert!(f.identifiability.unwrap().separable());
    }

    #[test]
    fn too_few_legs_is_an_error() {
        assert!(fit_legs(&legs(3, 1e-6, 1e-6, 1.0, 0.001, 1), 0.95).is_err());
    }
}
