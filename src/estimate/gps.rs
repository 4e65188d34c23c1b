//! The distance scale E_s from GPS (docs/gps.md): the wheels' dead-reckoned track (distance
//! from the wheels, heading from the gyro or the wheels) against the GPS antenna's track in
//! local east-north coordinates, fitted jointly with a heading correction that wanders
//! (offset + drift, piecewise linear in time) and the start position.
//!
//! ```text
//! a_j = p₀ + E_s·Σ_{k ≤ t_j} Δs_k·u(θ_k + δ(t_k)) + R(θ_j + δ(t_j))·ℓ + e_j
//! δ(t) = Σ_m c_m·h_m(t)   (hat functions on knots every `knot_s`)
//! e_j = g_j + w_j,   g: Gauss–Markov (σ_g, τ) per axis,   w: white (σ_w²·v_j)
//! ```
//!
//! u(θ) = (cos θ, sin θ), ℓ the antenna's lever arm on the robot (x forward, y left), v_j the
//! fix's own variance relative to the median (its `position_covariance`). Only the distance
//! scale is a scale: a heading error turns the track but does not stretch it, so E_s is
//! measured along the track and the heading correction absorbs a gyro bias left over from
//! the stops, its random walk, or the wheels' heading drift.
//!
//! **Errors correlated in time.** GPS errors wander (multipath, atmosphere) over tens of
//! seconds. The fit is generalised least squares under the white + Gauss–Markov model, whose
//! three parameters are estimated by restricted maximum likelihood from the data (a grid over
//! the correlated share and τ, the scale profiled out); the model is whitened by a scalar
//! Kalman filter per axis (O(n) per column). The E_s interval is Wald from the GLS covariance
//! at the REML noise: it widens with the correlated share and its correlation time, which an
//! ordinary least-squares interval would ignore (too narrow by √(τ·rate) and more).
//!
//! Pure: no I/O.

use super::uncertainty::Interval;
use nalgebra::{DMatrix, DVector};
use serde::Serialize;

/// The dead-reckoned track at the wheel samples.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DeadReckoning {
    /// s, increasing.
    pub t_s: Vec<f64>,
    /// Distance of the increment ending at each sample (signed, the odometry's radii), m;
    /// `ds_m[0]` is ignored.
    pub ds_m: Vec<f64>,
    /// Heading at each sample (unwrapped), rad; any offset.
    pub heading_rad: Vec<f64>,
}

/// One GPS fix in local east-north coordinates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fix {
    pub t_s: f64,
    pub east_m: f64,
    pub north_m: f64,
    /// Variance of the fix's white error relative to a typical fix (1 when unknown), per axis.
    pub rel_var_east: f64,
    pub rel_var_north: f64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Options {
    pub level: f64,
    /// Antenna position on the robot (x forward, y left), m.
    pub lever_arm_m: [f64; 2],
    /// Spacing of the heading correction's knots, s.
    pub knot_s: f64,
    /// Least GPS time span, s.
    pub min_span_s: f64,
    /// Least wheel travel over the GPS span, m.
    pub min_travel_m: f64,
    /// Least number of fixes.
    pub min_fixes: usize,
    /// Random-walk density of the dead-reckoned heading, rad/√s (the gyro's white noise):
    /// the heading correction's steps between knots, less a free mean drift, have variance
    /// density²·h + (turn_scale_sd·turn)². None: a loose bound `knot_step_sd_rad` per step.
    pub heading_rw_density: Option<f64>,
    /// Allowance for a gyro scale-factor error on the turning between two knots (relative).
    pub turn_scale_sd: f64,
    /// Prior sd of the heading correction's step between two knots without a random-walk
    /// model, rad (keeps knots over standstills determined).
    pub knot_step_sd_rad: f64,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            level: 0.95,
            lever_arm_m: [0.0, 0.0],
            knot_s: 60.0,
            min_span_s: 120.0,
            min_travel_m: 50.0,
            min_fixes: 60,
            heading_rw_density: None,
            turn_scale_sd: 0.003,
            knot_step_sd_rad: 0.1,
        }
    }
}

/// The GPS error model: white + Gauss–Markov per axis.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct NoiseModel {
    /// sd of the white part at a typical fix, m.
    pub white_sd_m: f64,
    /// sd of the correlated (Gauss–Markov) part, m.
    pub correlated_sd_m: f64,
    /// Its correlation time, s.
    pub correlation_time_s: f64,
}

/// Why no estimate.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GpsError {
    #[error("{0}")]
    InvalidInput(String),
    /// Too few fixes, too short or too little driving.
    #[error("{0}")]
    TooShort(String),
    /// The GPS positions do not move while the wheels do (frozen receiver, antenna not on
    /// this robot).
    #[error("the GPS positions stay within {extent_m:.1} m while the wheels travelled {travel_m:.0} m and their track spans {track_extent_m:.0} m")]
    Static {
        extent_m: f64,
        travel_m: f64,
        track_extent_m: f64,
    },
    /// The fit is singular or did not converge.
    #[error("{0}")]
    Degenerate(String),
}

/// The fit.
#[derive(Clone, Debug, PartialEq)]
pub struct GpsFit {
    pub e_s: Interval,
    pub noise: NoiseModel,
    /// The heading correction δ at the knots (true − dead-reckoned heading), rad.
    pub knots_rad: Vec<f64>,
    /// Knot times, s.
    pub knot_t_s: Vec<f64>,
    /// Mean slope of the heading correction over the span, rad/s (a gyro bias left over
    /// shows as minus this).
    pub heading_drift_radps: f64,
    pub fixes_used: usize,
    /// Fixes left out as gross outliers (beyond 8 robust sd of the first fit).
    pub fixes_rejected: usize,
    /// Wheel travel over the GPS span, m.
    pub travel_m: f64,
    pub span_s: f64,
    /// RMS residual, m (both axes).
    pub residual_rms_m: f64,
    /// Share of fixes beyond 1.96 whitened sd (≈ 0.05 when the noise model holds).
    pub beyond_1_96: f64,
}

/// Hat-function weights at time t: (knot index, weight of it, weight of the next).
#[derive(Clone, Copy)]
struct Knots {
    t0: f64,
    h: f64,
    m: usize,
}

impl Knots {
    fn at(&self, t: f64) -> (usize, f64) {
        let u = ((t - self.t0) / self.h).clamp(0.0, self.m as f64);
        let i = (u.floor() as usize).min(self.m - 1);
        (i, u - i as f64)
    }
    fn delta(&self, c: &[f64], t: f64) -> f64 {
        let (i, f) = self.at(t);
        (1.0 - f) * c[i] + f * c[i + 1]
    }
}

/// Model evaluation: predicted antenna positions and the Jacobian (rows 2j east, 2j+1
/// north; columns p0x, p0y, E_s, c_0..c_M).
struct Eval {
    pred: Vec<[f64; 2]>,
    jac: DMatrix<f64>,
}

/// Precomputed per-fix interpolation: the wheel increment k the fix falls in and its
/// fraction, and the interpolated dead-reckoned heading.
struct Prepared {
    /// Per wheel increment k (1..): mid time, mid heading, ds.
    mid_t: Vec<f64>,
    mid_h: Vec<f64>,
    ds: Vec<f64>,
    t: Vec<f64>,
    h: Vec<f64>,
    /// Per fix: increment index k (t_{k-1} < t_j ≤ t_k), fraction, heading at t_j.
    at: Vec<(usize, f64, f64)>,
}

fn prepare(dr: &DeadReckoning, fixes: &[Fix]) -> Prepared {
    let n = dr.t_s.len();
    let mut mid_t = vec![0.0; n];
    let mut mid_h = vec![0.0; n];
    for k in 1..n {
        mid_t[k] = 0.5 * (dr.t_s[k] + dr.t_s[k - 1]);
        mid_h[k] = 0.5 * (dr.heading_rad[k] + dr.heading_rad[k - 1]);
    }
    let at = fixes
        .iter()
        .map(|f| {
            let k = dr.t_s.partition_point(|&t| t < f.t_s).clamp(1, n - 1);
            let (a, b) = (dr.t_s[k - 1], dr.t_s[k]);
            let fr = if b > a {
                ((f.t_s - a) / (b - a)).clamp(0.0, 1.0)
            } else {
                1.0
            };
            let h = dr.heading_rad[k - 1] + fr * (dr.heading_rad[k] - dr.heading_rad[k - 1]);
            (k, fr, h)
        })
        .collect();
    Prepared {
        mid_t,
        mid_h,
        ds: dr.ds_m.clone(),
        t: dr.t_s.clone(),
        h: dr.heading_rad.clone(),
        at,
    }
}

fn evaluate(p: &Prepared, kn: &Knots, beta: &[f64], lever: [f64; 2], jac: bool) -> Eval {
    let nf = p.at.len();
    let nk = kn.m + 1;
    let np = 4 + nk;
    let (p0, e_s, c) = ([beta[0], beta[1]], beta[2], &beta[4..]);
    let mut s = [0.0f64; 2];
    let mut g = vec![[0.0f64; 2]; nk];
    let mut pred = Vec::with_capacity(nf);
    let mut jm = if jac {
        DMatrix::zeros(2 * nf, np)
    } else {
        DMatrix::zeros(0, 0)
    };
    // Cumulative track (from the track's start) at each fix; the first fix's value is
    // subtracted below, so the track starts at p0.
    let mut cum_s = vec![[0.0f64; 2]; nf];
    // The track part of the first fix's knot derivatives.
    let mut g_first = vec![[0.0f64; 2]; nk];
    let mut k_done = 0usize; // increments 1..=k_done are in s, g
    for (j, &(k, fr, head)) in p.at.iter().enumerate() {
        while k_done + 1 < k {
            k_done += 1;
            let kk = k_done;
            let dir = p.mid_h[kk] + kn.delta(c, p.mid_t[kk]);
            let (sn, cs) = dir.sin_cos();
            let ds = p.ds[kk];
            s[0] += ds * cs;
            s[1] += ds * sn;
            if jac {
                let (i, f) = kn.at(p.mid_t[kk]);
                let b = [-ds * sn * e_s, ds * cs * e_s];
                g[i][0] += (1.0 - f) * b[0];
                g[i][1] += (1.0 - f) * b[1];
                g[i + 1][0] += f * b[0];
                g[i + 1][1] += f * b[1];
            }
        }
        // The partial increment k up to the fix, at the midpoint of the part driven.
        let tm = p.t[k - 1] + 0.5 * fr * (p.t[k] - p.t[k - 1]);
        let hm = p.h[k - 1] + 0.5 * fr * (p.h[k] - p.h[k - 1]);
        let dir = hm + kn.delta(c, tm);
        let (sn, cs) = dir.sin_cos();
        let ds = fr * p.ds[k];
        cum_s[j] = [s[0] + ds * cs, s[1] + ds * sn];
        let tj = fix_time(p, j);
        let th = head + kn.delta(c, tj);
        let (st, ct) = th.sin_cos();
        let lev = [lever[0] * ct - lever[1] * st, lever[0] * st + lever[1] * ct];
        pred.push(lev);
        if jac {
            let row = 2 * j;
            let (i, f) = kn.at(tm);
            let b = [-ds * sn * e_s, ds * cs * e_s];
            let (ia, fa) = kn.at(tj);
            let dl = [-lev[1], lev[0]];
            for m in 0..nk {
                let mut v = g[m];
                if m == i {
                    v[0] += (1.0 - f) * b[0];
                    v[1] += (1.0 - f) * b[1];
                }
                if m == i + 1 {
                    v[0] += f * b[0];
                    v[1] += f * b[1];
                }
                if j == 0 {
                    g_first[m] = v;
                }
                let w = if m == ia {
                    1.0 - fa
                } else if m == ia + 1 {
                    fa
                } else {
                    0.0
                };
                jm[(row, 4 + m)] = v[0] - g_first[m][0] + w * dl[0];
                jm[(row + 1, 4 + m)] = v[1] - g_first[m][1] + w * dl[1];
            }
        }
    }
    let s0 = cum_s.first().copied().unwrap_or([0.0; 2]);
    for j in 0..nf {
        let d = [cum_s[j][0] - s0[0], cum_s[j][1] - s0[1]];
        pred[j][0] += p0[0] + e_s * d[0];
        pred[j][1] += p0[1] + e_s * d[1];
        if jac {
            let row = 2 * j;
            jm[(row, 0)] = 1.0;
            jm[(row + 1, 1)] = 1.0;
            jm[(row, 2)] = d[0];
            jm[(row + 1, 2)] = d[1];
        }
    }
    Eval { pred, jac: jm }
}

fn fix_time(p: &Prepared, j: usize) -> f64 {
    let (k, fr, _) = p.at[j];
    p.t[k - 1] + fr * (p.t[k] - p.t[k - 1])
}

/// Whitening of the rows of one axis under the white + Gauss–Markov model with unit total
/// variance: correlated share q, correlation time tau; relative white variances v. Applies
/// the Kalman filter's innovations map to every column of `x` (rows of this axis only, in
/// time order) in place; returns Σ ln S.
fn whiten_axis(
    x: &mut DMatrix<f64>,
    rows: &[usize],
    t: &[f64],
    v: &[f64],
    q: f64,
    tau: f64,
) -> f64 {
    let nc = x.ncols();
    let mut mean = vec![0.0; nc];
    let mut pvar = q;
    let mut logdet = 0.0;
    let mut prev_t = f64::NAN;
    for (idx, &r) in rows.iter().enumerate() {
        let (phi, pminus) = if idx == 0 || q == 0.0 {
            (0.0, q)
        } else {
            let phi = (-(t[idx] - prev_t).max(0.0) / tau).exp();
            (phi, phi * phi * pvar + q * (1.0 - phi * phi))
        };
        prev_t = t[idx];
        let s = pminus + (1.0 - q) * v[idx];
        let gain = pminus / s;
        let rs = 1.0 / s.sqrt();
        logdet += s.ln();
        for (c, m) in mean.iter_mut().enumerate() {
            let mm = phi * *m;
            let nu = x[(r, c)] - mm;
            x[(r, c)] = nu * rs;
            *m = mm + gain * nu;
        }
        pvar = (1.0 - gain) * pminus;
    }
    logdet
}

/// Whitened [J | r] and Σ ln S for noise parameters (q, τ).
fn whiten(
    jac: &DMatrix<f64>,
    res: &[f64],
    t: &[f64],
    v: &[[f64; 2]],
    q: f64,
    tau: f64,
) -> (DMatrix<f64>, f64) {
    let (n, p) = jac.shape();
    let mut x = DMatrix::zeros(n, p + 1);
    x.view_mut((0, 0), (n, p)).copy_from(jac);
    for (i, r) in res.iter().enumerate() {
        x[(i, p)] = *r;
    }
    let nf = n / 2;
    let mut logdet = 0.0;
    for axis in 0..2 {
        let rows: Vec<usize> = (0..nf).map(|j| 2 * j + axis).collect();
        let va: Vec<f64> = v.iter().map(|w| w[axis]).collect();
        logdet += whiten_axis(&mut x, &rows, t, &va, q, tau);
    }
    (x, logdet)
}

/// The heading correction's prior: its steps between knots, less the mean drift β·h, are
/// independent with these variances (rad²) — the gyro's random walk (and a scale-factor
/// allowance on the turning), or a loose bound without a gyro model.
struct Prior {
    step_var: Vec<f64>,
    h: f64,
}

/// Normal equations of whitened [J | r] with the prior's rows added (in whitened units: the
/// data's scale is `sigma_ref`): (A, b, r̃ᵀr̃).
fn normal(
    x: &DMatrix<f64>,
    prior: &Prior,
    sigma_ref: f64,
    beta: &[f64],
) -> (DMatrix<f64>, DVector<f64>, f64) {
    let p = x.ncols() - 1;
    let j = x.columns(0, p);
    let r = x.column(p);
    let mut a = j.transpose() * j;
    let mut b = j.transpose() * r;
    let mut rr = r.dot(&r);
    // Prior rows e_m = c_{m+1} − c_m − β·h, derivative g = (β: −h, c_m: −1, c_{m+1}: +1).
    for (m, var) in prior.step_var.iter().enumerate() {
        let w2 = sigma_ref * sigma_ref / var;
        let idx = [3, 4 + m, 5 + m];
        let g = [-prior.h, -1.0, 1.0];
        let e = beta[5 + m] - beta[4 + m] - beta[3] * prior.h;
        for (u, gu) in idx.iter().zip(g) {
            for (v, gv) in idx.iter().zip(g) {
                a[(*u, *v)] += w2 * gu * gv;
            }
            b[*u] -= w2 * gu * e;
        }
        rr += w2 * e * e;
    }
    (a, b, rr)
}

/// Residual vector (rows 2j, 2j+1) of the fixes against a prediction.
fn residuals(fixes: &[Fix], pred: &[[f64; 2]]) -> Vec<f64> {
    let mut r = Vec::with_capacity(2 * fixes.len());
    for (f, p) in fixes.iter().zip(pred) {
        r.push(f.east_m - p[0]);
        r.push(f.north_m - p[1]);
    }
    r
}

struct Solved {
    beta: Vec<f64>,
    /// (JᵀWJ)⁻¹ at unit scale.
    cov_unit: DMatrix<f64>,
    /// σ̂² (REML scale at the final fit).
    sigma2: f64,
    /// Whitened residuals (rows as the fixes).
    white_res: Vec<f64>,
}

/// Most Gauss–Newton steps.
const MAX_ITER: usize = 15;

/// Gauss–Newton under noise (q, τ), starting at `beta`.
#[allow(clippy::too_many_arguments)]
fn gauss_newton(
    p: &Prepared,
    kn: &Knots,
    fixes: &[Fix],
    v: &[[f64; 2]],
    beta: Vec<f64>,
    o: &Options,
    q: f64,
    tau: f64,
    sigma_ref: f64,
    prior: &Prior,
) -> Result<Solved, GpsError> {
    let t: Vec<f64> = (0..fixes.len()).map(|j| fix_time(p, j)).collect();
    let mut beta = beta;
    for it in 0..MAX_ITER {
        let e = evaluate(p, kn, &beta, o.lever_arm_m, true);
        let res = residuals(fixes, &e.pred);
        let (x, _) = whiten(&e.jac, &res, &t, v, q, tau);
        let (a, b, rr) = normal(&x, prior, sigma_ref, &beta);
        let chol = a.clone().cholesky().ok_or_else(|| {
            GpsError::Degenerate("the GPS fit is singular (no driving between the fixes?)".into())
        })?;
        let step = chol.solve(&b);
        for (bi, s) in beta.iter_mut().zip(step.iter()) {
            *bi += s;
        }
        let small =
            step.iter().skip(2).all(|s| s.abs() < 1e-8) && step[0].abs().max(step[1].abs()) < 1e-5;
        if small || it == MAX_ITER - 1 {
            let n = x.nrows();
            let rss = rr - b.dot(&step);
            let sigma2 = (rss / (n as f64 - beta.len() as f64).max(1.0)).max(0.0);
            let pcol = x.ncols() - 1;
            let white_res: Vec<f64> = (0..n).map(|i| x[(i, pcol)]).collect();
            return Ok(Solved {
                beta,
                cov_unit: chol.inverse(),
                sigma2,
                white_res,
            });
        }
    }
    unreachable!("the loop returns on its last round")
}

/// Variance of the knot steps in the REML criterion, rad² (knots as fixed effects).
const REML_KNOT_VAR: f64 = 1.0;

/// REML criterion (to be maximised) of the noise (q, τ), the model linearised at the current
/// parameters (Jacobian `jac`, residuals `res`); the scale σ² is profiled out.
#[allow(clippy::too_many_arguments)]
fn reml(
    jac: &DMatrix<f64>,
    res: &[f64],
    t: &[f64],
    v: &[[f64; 2]],
    (q, tau): (f64, f64),
    prior: &Prior,
    sigma_ref: f64,
    beta: &[f64],
) -> f64 {
    let (x, logdet) = whiten(jac, res, t, v, q, tau);
    // The knots are fixed effects here (a prior only to keep them determined): a prior
    // scaled by the previous fit's σ would pull the noise estimate towards it.
    let loose = Prior {
        step_var: vec![REML_KNOT_VAR; prior.step_var.len()],
        h: prior.h,
    };
    let (a, b, rr) = normal(&x, &loose, sigma_ref, beta);
    let Some(ch) = a.cholesky() else {
        return f64::NEG_INFINITY;
    };
    let sol = ch.solve(&b);
    let n = x.nrows() as f64;
    let pp = beta.len() as f64;
    let rss = (rr - b.dot(&sol)).max(1e-300);
    let logdet_a: f64 = 2.0 * ch.l().diagonal().iter().map(|d| d.ln()).sum::<f64>();
    -0.5 * ((n - pp) * (rss / (n - pp)).ln() + logdet + logdet_a)
}

/// Fits E_s (see the module docs).
pub fn fit(dr: &DeadReckoning, fixes: &[Fix], o: &Options) -> Result<GpsFit, GpsError> {
    let n = dr.t_s.len();
    if n < 2 || dr.ds_m.len() != n || dr.heading_rad.len() != n {
        return Err(GpsError::InvalidInput(
            "the dead-reckoned track needs at least 2 samples with a distance and a heading each"
                .into(),
        ));
    }
    if dr
        .t_s
        .iter()
        .chain(&dr.ds_m)
        .chain(&dr.heading_rad)
        .any(|v| !v.is_finite())
        || dr.t_s.windows(2).any(|w| w[1] < w[0])
    {
        return Err(GpsError::InvalidInput(
            "the dead-reckoned track has a non-finite value or times out of order".into(),
        ));
    }
    if !(o.lever_arm_m.iter().all(|v| v.is_finite()) && o.knot_s > 0.0) {
        return Err(GpsError::InvalidInput(
            "lever arm must be finite and the knot spacing positive".into(),
        ));
    }
    // Fixes inside the track, finite, in time order.
    let (t_a, t_b) = (dr.t_s[0], dr.t_s[n - 1]);
    let mut fx: Vec<Fix> = fixes
        .iter()
        .filter(|f| {
            f.t_s.is_finite()
                && f.east_m.is_finite()
                && f.north_m.is_finite()
                && f.t_s >= t_a
                && f.t_s <= t_b
        })
        .copied()
        .collect();
    fx.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    fx.dedup_by(|a, b| a.t_s == b.t_s);
    if fx.len() < o.min_fixes {
        return Err(GpsError::TooShort(format!(
            "{} GPS fixes within the wheel data, at least {} needed",
            fx.len(),
            o.min_fixes
        )));
    }
    let span = fx[fx.len() - 1].t_s - fx[0].t_s;
    let (ka, kb) = (
        dr.t_s.partition_point(|&t| t < fx[0].t_s),
        dr.t_s.partition_point(|&t| t <= fx[fx.len() - 1].t_s),
    );
    let travel: f64 = dr.ds_m[ka.max(1)..kb.max(ka.max(1))]
        .iter()
        .map(|d| d.abs())
        .sum();
    if span < o.min_span_s || travel < o.min_travel_m {
        return Err(GpsError::TooShort(format!(
            "{span:.0} s of GPS with {travel:.0} m of driving; at least {:.0} s and {:.0} m needed",
            o.min_span_s, o.min_travel_m
        )));
    }
    // Relative white variances (median 1).
    let rel = |v: f64| {
        if v.is_finite() && v > 0.0 {
            v
        } else {
            f64::NAN
        }
    };
    let mut all: Vec<f64> = fx
        .iter()
        .flat_map(|f| [rel(f.rel_var_east), rel(f.rel_var_north)])
        .filter(|v| v.is_finite())
        .collect();
    all.sort_by(f64::total_cmp);
    let med = all.get(all.len() / 2).copied().unwrap_or(1.0);
    let v: Vec<[f64; 2]> = fx
        .iter()
        .map(|f| {
            let g = |x: f64| {
                let r = rel(x) / med;
                if r.is_finite() {
                    r.clamp(0.01, 100.0)
                } else {
                    1.0
                }
            };
            [g(f.rel_var_east), g(f.rel_var_north)]
        })
        .collect();

    let kn = Knots {
        t0: fx[0].t_s,
        h: span / (span / o.knot_s).round().max(1.0),
        m: (span / o.knot_s).round().max(1.0) as usize,
    };
    let nk = kn.m + 1;
    let p = prepare(dr, &fx);
    let heading_at = |t: f64| {
        let k = dr.t_s.partition_point(|&x| x < t).clamp(1, n - 1);
        let (a, b) = (dr.t_s[k - 1], dr.t_s[k]);
        let f = if b > a {
            ((t - a) / (b - a)).clamp(0.0, 1.0)
        } else {
            1.0
        };
        dr.heading_rad[k - 1] + f * (dr.heading_rad[k] - dr.heading_rad[k - 1])
    };
    let prior = Prior {
        step_var: (0..kn.m)
            .map(|m| match o.heading_rw_density {
                Some(d) => {
                    let turn = heading_at(kn.t0 + (m + 1) as f64 * kn.h)
                        - heading_at(kn.t0 + m as f64 * kn.h);
                    (d * d * kn.h + (o.turn_scale_sd * turn).powi(2)).max(1e-12)
                }
                None => o.knot_step_sd_rad.powi(2),
            })
            .collect(),
        h: kn.h,
    };

    // Static GPS: the fixes' spread against the dead-reckoned track's.
    let spread = |xs: &[[f64; 2]]| -> f64 {
        let c = xs
            .iter()
            .fold([0.0, 0.0], |a, x| [a[0] + x[0], a[1] + x[1]]);
        let c = [c[0] / xs.len() as f64, c[1] / xs.len() as f64];
        let mut d: Vec<f64> = xs
            .iter()
            .map(|x| (x[0] - c[0]).hypot(x[1] - c[1]))
            .collect();
        d.sort_by(f64::total_cmp);
        d[(d.len() * 9) / 10]
    };
    let mut beta0 = vec![0.0; 4 + nk];
    beta0[2] = 1.0;
    let track0: Vec<[f64; 2]> = evaluate(&p, &kn, &beta0, [0.0; 2], false).pred;
    let gps_xy: Vec<[f64; 2]> = fx.iter().map(|f| [f.east_m, f.north_m]).collect();
    let (g_ext, t_ext) = (spread(&gps_xy), spread(&track0));
    if t_ext > 10.0 && g_ext < 0.2 * t_ext {
        return Err(GpsError::Static {
            extent_m: g_ext,
            travel_m: travel,
            track_extent_m: t_ext,
        });
    }

    // Start: per knot the rotation of the track onto the fixes around it, unwrapped; then
    // E_s and p0 from a global complex fit.
    let times: Vec<f64> = (0..fx.len()).map(|j| fix_time(&p, j)).collect();
    let mut rot: Vec<Option<f64>> = Vec::with_capacity(nk);
    for m in 0..nk {
        let tc = kn.t0 + m as f64 * kn.h;
        let (lo, hi) = (tc - kn.h, tc + kn.h);
        let idx: Vec<usize> = (0..fx.len())
            .filter(|&j| times[j] >= lo && times[j] <= hi)
            .collect();
        if idx.len() < 5 {
            rot.push(None);
            continue;
        }
        let k = idx.len() as f64;
        let (mut zc, mut dc) = ([0.0; 2], [0.0; 2]);
        for &j in &idx {
            zc[0] += gps_xy[j][0] / k;
            zc[1] += gps_xy[j][1] / k;
            dc[0] += track0[j][0] / k;
            dc[1] += track0[j][1] / k;
        }
        let (mut re, mut im, mut dd) = (0.0, 0.0, 0.0);
        for &j in &idx {
            let z = [gps_xy[j][0] - zc[0], gps_xy[j][1] - zc[1]];
            let d = [track0[j][0] - dc[0], track0[j][1] - dc[1]];
            // z · conj(d)
            re += z[0] * d[0] + z[1] * d[1];
            im += z[1] * d[0] - z[0] * d[1];
            dd += d[0] * d[0] + d[1] * d[1];
        }
        rot.push((dd > 25.0).then(|| im.atan2(re)));
    }
    let Some(first) = rot.iter().flatten().next().copied() else {
        return Err(GpsError::TooShort(
            "no stretch of driving long enough to align the wheels' track with the GPS".into(),
        ));
    };
    let mut c = Vec::with_capacity(nk);
    let mut last = first;
    for r in &rot {
        let a = match r {
            Some(a) => last + crate::model::odometry::wrap_angle(a - last),
            None => last,
        };
        c.push(a);
        last = a;
    }
    let mut beta = vec![0.0; 4 + nk];
    beta[2] = 1.0;
    beta[4..].copy_from_slice(&c);
    let track1 = evaluate(&p, &kn, &beta, [0.0; 2], false).pred;
    {
        let k = fx.len() as f64;
        let (mut zc, mut dc) = ([0.0; 2], [0.0; 2]);
        for j in 0..fx.len() {
            zc[0] += gps_xy[j][0] / k;
            zc[1] += gps_xy[j][1] / k;
            dc[0] += track1[j][0] / k;
            dc[1] += track1[j][1] / k;
        }
        let (mut re, mut im, mut dd) = (0.0, 0.0, 0.0);
        for j in 0..fx.len() {
            let z = [gps_xy[j][0] - zc[0], gps_xy[j][1] - zc[1]];
            let d = [track1[j][0] - dc[0], track1[j][1] - dc[1]];
            re += z[0] * d[0] + z[1] * d[1];
            im += z[1] * d[0] - z[0] * d[1];
            dd += d[0] * d[0] + d[1] * d[1];
        }
        let (re, im) = (re / dd, im / dd);
        let es = re.hypot(im);
        let ang = im.atan2(re);
        // p0 = zc − a·dc with the track's own first point at the origin.
        let (ca, sa) = (es * ang.cos(), es * ang.sin());
        beta[0] = zc[0] - (ca * dc[0] - sa * dc[1]);
        beta[1] = zc[1] - (sa * dc[0] + ca * dc[1]);
        beta[2] = es;
        for cm in &mut beta[4..] {
            *cm += ang;
        }
    }
    if !(beta[2].is_finite() && beta[2] > 0.5 && beta[2] < 2.0) {
        return Err(GpsError::Degenerate(format!(
            "the wheels' track and the GPS track do not match (best scale {:.3}); is the GPS on this robot, and are the wheel radius and encoder units right?",
            beta[2]
        )));
    }

    // Ordinary least squares first (white noise), then gross outliers out.
    let ols = gauss_newton(&p, &kn, &fx, &v, beta, o, 0.0, 1.0, 1.0, &prior)?;
    let sd0 = ols.sigma2.sqrt().max(1e-6);
    let ols = gauss_newton(&p, &kn, &fx, &v, ols.beta, o, 0.0, 1.0, sd0, &prior)?;
    let e = evaluate(&p, &kn, &ols.beta, o.lever_arm_m, false);
    let res = residuals(&fx, &e.pred);
    let mut absr: Vec<f64> = res.iter().map(|r| r.abs()).collect();
    absr.sort_by(f64::total_cmp);
    let robust = 1.4826 * absr[absr.len() / 2];
    let keep: Vec<bool> = (0..fx.len())
        .map(|j| res[2 * j].hypot(res[2 * j + 1]) <= 8.0 * robust.max(1e-6))
        .collect();
    let rejected = keep.iter().filter(|k| !**k).count();
    let (fx, v, p, beta) = if rejected > 0 {
        let fx2: Vec<Fix> = fx
            .iter()
            .zip(&keep)
            .filter(|(_, k)| **k)
            .map(|(f, _)| *f)
            .collect();
        let v2: Vec<[f64; 2]> = v
            .iter()
            .zip(&keep)
            .filter(|(_, k)| **k)
            .map(|(f, _)| *f)
            .collect();
        let p2 = prepare(dr, &fx2);
        (fx2, v2, p2, ols.beta)
    } else {
        (fx, v, p, ols.beta)
    };
    let times: Vec<f64> = (0..fx.len()).map(|j| fix_time(&p, j)).collect();

    // Noise model by REML over a grid (correlated share q, correlation time τ), twice.
    let mut beta = beta;
    let mut sigma_ref = sd0;
    let (mut q_best, mut tau_best) = (0.0, 1.0);
    let mut solved = None;
    for _round in 0..2 {
        let e = evaluate(&p, &kn, &beta, o.lever_arm_m, true);
        let res = residuals(&fx, &e.pred);
        let crit =
            |q: f64, tau: f64| reml(&e.jac, &res, &times, &v, (q, tau), &prior, sigma_ref, &beta);
        let tau_max = (span / 4.0).max(2.0);
        let taus: Vec<f64> = [1.0, 2.0, 4.0, 8.0, 15.0, 30.0, 60.0, 120.0, 240.0, 480.0]
            .into_iter()
            .filter(|t| *t <= tau_max)
            .collect();
        let qs = [0.1, 0.25, 0.4, 0.55, 0.7, 0.85, 0.95, 0.99, 0.998];
        let mut best = (crit(0.0, 1.0), 0.0, 1.0);
        for &tau in &taus {
            for &q in &qs {
                let l = crit(q, tau);
                if l > best.0 {
                    best = (l, q, tau);
                }
            }
        }
        // Refine around the best.
        for _ in 0..2 {
            let (_, q0, t0) = best;
            for dq in [-0.06, -0.03, 0.0, 0.03, 0.06] {
                for ft in [0.7, 0.85, 1.0, 1.18, 1.4] {
                    let q = if q0 > 0.95 {
                        (q0 + dq / 20.0).clamp(0.9, 0.999)
                    } else {
                        (q0 + dq).clamp(0.0, 0.98)
                    };
                    let tau = (t0 * ft).clamp(0.5, tau_max);
                    if q == 0.0 && (q0 != 0.0 || ft != 1.0) {
                        continue;
                    }
                    let l = crit(q, tau);
                    if l > best.0 {
                        best = (l, q, tau);
                    }
                }
            }
        }
        q_best = best.1;
        tau_best = best.2;
        let s = gauss_newton(
            &p,
            &kn,
            &fx,
            &v,
            beta.clone(),
            o,
            q_best,
            tau_best,
            sigma_ref,
            &prior,
        )?;
        beta = s.beta.clone();
        sigma_ref = s.sigma2.sqrt().max(1e-6);
        solved = Some(s);
    }
    let s = solved.expect("two rounds ran");
    let var_es = s.sigma2 * s.cov_unit[(2, 2)];
    let e_s = Interval::wald(s.beta[2], var_es.max(0.0).sqrt(), o.level);
    let e = evaluate(&p, &kn, &s.beta, o.lever_arm_m, false);
    let res = residuals(&fx, &e.pred);
    let rms = (res.iter().map(|r| r * r).sum::<f64>() / res.len() as f64).sqrt();
    let z = crate::estimate::uncertainty::normal_quantile(0.975);
    let sig = s.sigma2.sqrt().max(1e-12);
    let beyond = s.white_res.iter().filter(|r| (*r / sig).abs() > z).count() as f64
        / s.white_res.len() as f64;
    let knots = s.beta[4..].to_vec();
    Ok(GpsFit {
        e_s,
        noise: NoiseModel {
            white_sd_m: (s.sigma2 * (1.0 - q_best)).sqrt(),
            correlated_sd_m: (s.sigma2 * q_best).sqrt(),
            correlation_time_s: if q_best > 0.0 { tau_best } else { 0.0 },
        },
        heading_drift_radps: s.beta[3],
        knot_t_s: (0..nk).map(|m| kn.t0 + m as f64 * kn.h).collect(),
        knots_rad: knots,
        fixes_used: fx.len(),
        fixes_rejected: rejected,
        travel_m: travel,
        span_s: span,
        residual_rms_m: rms,
        beyond_1_96: beyond,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_distr::StandardNormal;

    /// A curvy track at 10 Hz: true scale `e_s`, a heading error that drifts linearly, and
    /// fixes at 5 Hz with white + Gauss–Markov noise from the antenna at `lever`.
    fn synth(
        seed: u64,
        dur: f64,
        e_s: f64,
        white: f64,
        gm: (f64, f64),
        lever: [f64; 2],
    ) -> (DeadReckoning, Vec<Fix>) {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
        let dt = 0.1;
        let n = (dur / dt) as usize;
        let (mut x, mut y, mut th) = (0.0, 0.0, 0.4);
        let mut dr = DeadReckoning::default();
        let mut fixes = Vec::new();
        let (mut v, mut w) = (1.0, 0.0);
        let mut g = [0.0, 0.0];
        let drift = 2e-4; // rad/s of dead-reckoned heading error
        for k in 0..n {
            let t = k as f64 * dt;
            if k % 50 == 0 {
                v = rng.random_range(0.3..1.2);
                w = rng.random_range(-0.3..0.3);
            }
            if k > 0 {
                let ds = v * dt;
                th += w * dt;
                x += e_s * ds * (th - 0.5 * w * dt).cos();
                y += e_s * ds * (th - 0.5 * w * dt).sin();
                dr.ds_m.push(ds);
            } else {
                dr.ds_m.push(0.0);
            }
            dr.t_s.push(t);
            dr.heading_rad.push(th - 0.4 + drift * t);
            if k % 2 == 0 {
                let phi = (-0.2 / gm.1).exp();
                for gi in &mut g {
                    *gi = phi * *gi
                        + (1.0 - phi * phi).sqrt() * gm.0 * rng.sample::<f64, _>(StandardNormal);
                }
                let (s, c) = th.sin_cos();
                fixes.push(Fix {
                    t_s: t,
                    east_m: 5.0 + x + lever[0] * c - lever[1] * s
                        + g[0]
                        + white * rng.sample::<f64, _>(StandardNormal),
                    north_m: -3.0
                        + y
                        + lever[0] * s
                        + lever[1] * c
                        + g[1]
                        + white * rng.sample::<f64, _>(StandardNormal),
                    rel_var_east: 1.0,
                    rel_var_north: 1.0,
                });
            }
        }
        (dr, fixes)
    }

    #[test]
    fn noise_free_recovers_scale_and_drift() {
        let (dr, fx) = synth(1, 600.0, 1.013, 1e-4, (1e-4, 10.0), [0.3, -0.1]);
        let o = Options {
            lever_arm_m: [0.3, -0.1],
            ..Options::default()
        };
        let f = fit(&dr, &fx, &o).unwrap();
        assert!((f.e_s.estimate - 1.013).abs() < 1e-5, "{:?}", f.e_s);
        assert!(
            (f.heading_drift_radps + 2e-4).abs() < 1e-6,
            "{}",
            f.heading_drift_radps
        );
        assert!(f.residual_rms_m < 1e-3);
    }

    #[test]
    fn noisy_scale_within_its_interval_mostly() {
        let mut hits = 0;
        let n = 8;
        let mut worst = 0.0f64;
        for seed in 0..n {
            let (dr, fx) = synth(seed, 900.0, 0.99, 1.0, (0.7, 60.0), [0.0, 0.0]);
            let f = fit(&dr, &fx, &Options::default()).unwrap();
            hits += f.e_s.contains(0.99) as usize;
            worst = worst.max((f.e_s.estimate - 0.99).abs());
            eprintln!(
                "{seed}: {:.5} ± {:.5} {:?}",
                f.e_s.estimate, f.e_s.sd, f.noise
            );
        }
        // A small, curly track (sd ≈ 0.004): all but two covered, none absurd.
        assert!(hits >= n as usize - 2, "{hits}/{n}");
        assert!(worst < 0.012, "{worst}");
    }

    #[test]
    fn static_gps_is_refused() {
        let (dr, mut fx) = synth(3, 600.0, 1.0, 0.5, (0.0, 10.0), [0.0, 0.0]);
        for f in &mut fx {
            f.east_m = 1.0;
            f.north_m = 2.0;
        }
        assert!(matches!(
            fit(&dr, &fx, &Options::default()),
            Err(GpsError::Static { .. })
        ));
    }
}

#[cfg(test)]
mod whitening_tests {
    use super::*;

    #[test]
    fn kalman_whitening_is_the_inverse_covariance() {
        // Irregular times, relative variances, two columns: J̃ᵀJ̃ = Jᵀ C⁻¹ J with
        // C_ij = q·exp(−|t_i − t_j|/τ) + (1 − q)·v_i·δ_ij.
        let t = [0.0, 0.2, 0.4, 1.0, 1.1, 3.0, 3.2];
        let v = [1.0, 2.0, 0.5, 1.0, 1.0, 3.0, 1.0];
        let (q, tau) = (0.6, 0.8);
        let n = t.len();
        let j = DMatrix::from_fn(
            n,
            2,
            |i, c| if c == 0 { 1.0 } else { t[i] * t[i] - i as f64 },
        );
        let mut x = j.clone();
        let rows: Vec<usize> = (0..n).collect();
        let logdet = whiten_axis(&mut x, &rows, &t, &v, q, tau);
        let c = DMatrix::from_fn(n, n, |a, b| {
            q * (-(t[a] - t[b]).abs() / tau).exp() + if a == b { (1.0 - q) * v[a] } else { 0.0 }
        });
        let want = j.transpose() * c.clone().try_inverse().unwrap() * &j;
        let got = x.transpose() * &x;
        for (a, b) in want.iter().zip(got.iter()) {
            assert!((a - b).abs() < 1e-9 * a.abs().max(1.0), "{want} vs {got}");
        }
        assert!((logdet - c.determinant().ln()).abs() < 1e-9);
    }
}
