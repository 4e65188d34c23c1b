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

/// The track summed over the whole wheel increments so far, and its derivatives by the knots.
struct TrackSum {
    s: [f64; 2],
    g: Vec<[f64; 2]>,
    /// Increments 1..=k_done are in s, g.
    k_done: usize,
}

impl TrackSum {
    /// Adds the whole increments before increment k (and their knot derivatives when `jac`),
    /// each at its midpoint's direction corrected by the knots `c`, scaled by `e_s`.
    fn advance(&mut self, p: &Prepared, kn: &Knots, (c, e_s): (&[f64], f64), k: usize, jac: bool) {
        while self.k_done + 1 < k {
            self.k_done += 1;
            let kk = self.k_done;
            let dir = p.mid_h[kk] + kn.delta(c, p.mid_t[kk]);
            let (sn, cs) = dir.sin_cos();
            let ds = p.ds[kk];
            self.s[0] += ds * cs;
            self.s[1] += ds * sn;
            if jac {
                let (i, f) = kn.at(p.mid_t[kk]);
                let b = [-ds * sn * e_s, ds * cs * e_s];
                let g = &mut self.g;
                g[i][0] += (1.0 - f) * b[0];
                g[i][1] += (1.0 - f) * b[1];
                g[i + 1][0] += f * b[0];
                g[i + 1][1] += f * b[1];
            }
        }
    }
}

/// The track's knot derivatives at a fix: those of the whole increments `g` plus the partial
/// increment's (at its mid time `tm`, derivative `b` by the direction).
fn knot_derivs(kn: &Knots, g: &[[f64; 2]], tm: f64, b: [f64; 2]) -> Vec<[f64; 2]> {
    let (i, f) = kn.at(tm);
    let mut out = Vec::with_capacity(g.len());
    for (m, gm) in g.iter().enumerate() {
        let mut v = *gm;
        if m == i {
            v[0] += (1.0 - f) * b[0];
            v[1] += (1.0 - f) * b[1];
        }
        if m == i + 1 {
            v[0] += f * b[0];
            v[1] += f * b[1];
        }
        out.push(v);
    }
    out
}

/// Weight of knot m in the hat functions (i, f) of a time.
fn hat_weight(m: usize, (ia, fa): (usize, f64)) -> f64 {
    if m == ia {
        1.0 - fa
    } else if m == ia + 1 {
        fa
    } else {
        0.0
    }
}

fn evaluate(p: &Prepared, kn: &Knots, beta: &[f64], lever: [f64; 2], jac: bool) -> Eval {
    let nf = p.at.len();
    let nk = kn.m + 1;
    let np = 4 + nk;
    let (p0, e_s, c) = ([beta[0], beta[1]], beta[2], &beta[4..]);
    let mut sum = TrackSum {
        s: [0.0f64; 2],
        g: vec![[0.0f64; 2]; nk],
        k_done: 0,
    };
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
    for (j, &(k, fr, head)) in p.at.iter().enumerate() {
        sum.advance(p, kn, (c, e_s), k, jac);
        // The partial increment k up to the fix, at the midpoint of the part driven.
        let tm = p.t[k - 1] + 0.5 * fr * (p.t[k] - p.t[k - 1]);
        let hm = p.h[k - 1] + 0.5 * fr * (p.h[k] - p.h[k - 1]);
        let dir = hm + kn.delta(c, tm);
        let (sn, cs) = dir.sin_cos();
        let ds = fr * p.ds[k];
        cum_s[j] = [sum.s[0] + ds * cs, sum.s[1] + ds * sn];
        let tj = fix_time(p, j);
        let th = head + kn.delta(c, tj);
        let (st, ct) = th.sin_cos();
        let lev = [lever[0] * ct - lever[1] * st, lever[0] * st + lever[1] * ct];
        pred.push(lev);
        if jac {
            let row = 2 * j;
            let v = knot_derivs(kn, &sum.g, tm, [-ds * sn * e_s, ds * cs * e_s]);
            if j == 0 {
                g_first.copy_from_slice(&v);
            }
            let at_fix = kn.at(tj);
            let dl = [-lev[1], lev[0]];
            for m in 0..nk {
                let w = hat_weight(m, at_fix);
                jm[(row, 4 + m)] = v[m][0] - g_first[m][0] + w * dl[0];
                jm[(row + 1, 4 + m)] = v[m][1] - g_first[m][1] + w * dl[1];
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

/// One GLS problem: the fixes with their relative white variances and times, their
/// interpolation into the dead-reckoned track, the knots, the heading prior and the antenna's
/// lever arm.
struct Problem {
    p: Prepared,
    kn: Knots,
    fixes: Vec<Fix>,
    v: Vec<[f64; 2]>,
    /// The fixes' times (interpolated on the track), s.
    times: Vec<f64>,
    prior: Prior,
    lever: [f64; 2],
}

impl Problem {
    /// The problem of these fixes (and their relative variances) on the track `dr`.
    fn new(
        dr: &DeadReckoning,
        fixes: Vec<Fix>,
        v: Vec<[f64; 2]>,
        kn: Knots,
        prior: Prior,
        lever: [f64; 2],
    ) -> Self {
        let p = prepare(dr, &fixes);
        let times = fix_times(&p, fixes.len());
        Problem {
            p,
            kn,
            fixes,
            v,
            times,
            prior,
            lever,
        }
    }

    /// The same problem with only the fixes marked in `keep` (unchanged when all are kept).
    fn keeping(self, dr: &DeadReckoning, keep: &[bool]) -> Self {
        if keep.iter().all(|k| *k) {
            return self;
        }
        let fixes: Vec<Fix> = self
            .fixes
            .iter()
            .zip(keep)
            .filter(|(_, k)| **k)
            .map(|(f, _)| *f)
            .collect();
        let v: Vec<[f64; 2]> = self
            .v
            .iter()
            .zip(keep)
            .filter(|(_, k)| **k)
            .map(|(f, _)| *f)
            .collect();
        Problem::new(dr, fixes, v, self.kn, self.prior, self.lever)
    }

    /// Predicted antenna positions (and the Jacobian when `jac`) at the parameters `beta`.
    fn evaluate(&self, beta: &[f64], jac: bool) -> Eval {
        evaluate(&self.p, &self.kn, beta, self.lever, jac)
    }

    /// Residuals of the fixes at the parameters `beta`.
    fn residuals(&self, beta: &[f64]) -> Vec<f64> {
        residuals(&self.fixes, &self.evaluate(beta, false).pred)
    }
}

/// The fixes' times, interpolated on the track.
fn fix_times(p: &Prepared, nf: usize) -> Vec<f64> {
    (0..nf).map(|j| fix_time(p, j)).collect()
}

/// Gauss–Newton under noise (q, τ), starting at `beta`.
fn gauss_newton(
    pr: &Problem,
    beta: Vec<f64>,
    (q, tau): (f64, f64),
    sigma_ref: f64,
) -> Result<Solved, GpsError> {
    let mut beta = beta;
    for it in 0..MAX_ITER {
        let e = pr.evaluate(&beta, true);
        let res = residuals(&pr.fixes, &e.pred);
        let (x, _) = whiten(&e.jac, &res, &pr.times, &pr.v, q, tau);
        let (a, b, rr) = normal(&x, &pr.prior, sigma_ref, &beta);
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

/// The model linearised at the current parameters `beta`: Jacobian `jac`, residuals `res`.
struct Linearised<'a> {
    jac: &'a DMatrix<f64>,
    res: &'a [f64],
    beta: &'a [f64],
}

/// REML criterion (to be maximised) of the noise (q, τ), the model linearised at the current
/// parameters; the scale σ² is profiled out.
fn reml(pr: &Problem, lin: &Linearised, (q, tau): (f64, f64), sigma_ref: f64) -> f64 {
    let (x, logdet) = whiten(lin.jac, lin.res, &pr.times, &pr.v, q, tau);
    // The knots are fixed effects here (a prior only to keep them determined): a prior
    // scaled by the previous fit's σ would pull the noise estimate towards it.
    let loose = Prior {
        step_var: vec![REML_KNOT_VAR; pr.prior.step_var.len()],
        h: pr.prior.h,
    };
    let (a, b, rr) = normal(&x, &loose, sigma_ref, lin.beta);
    let Some(ch) = a.cholesky() else {
        return f64::NEG_INFINITY;
    };
    let sol = ch.solve(&b);
    let n = x.nrows() as f64;
    let pp = lin.beta.len() as f64;
    let rss = (rr - b.dot(&sol)).max(1e-300);
    let logdet_a: f64 = 2.0 * ch.l().diagonal().iter().map(|d| d.ln()).sum::<f64>();
    -0.5 * ((n - pp) * (rss / (n - pp)).ln() + logdet + logdet_a)
}

/// Refuses a dead-reckoned track too short, non-finite or out of order, and options without
/// a finite lever arm and a positive knot spacing.
fn check_inputs(dr: &DeadReckoning, o: &Options) -> Result<(), GpsError> {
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
    Ok(())
}

/// The fixes inside the track, finite, in time order (one per time); too few refused.
fn usable_fixes(dr: &DeadReckoning, fixes: &[Fix], o: &Options) -> Result<Vec<Fix>, GpsError> {
    let (t_a, t_b) = (dr.t_s[0], dr.t_s[dr.t_s.len() - 1]);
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
    Ok(fx)
}

/// The fixes' time span, s, and the wheel travel over it, m; too short or too little
/// driving refused.
fn span_and_travel(dr: &DeadReckoning, fx: &[Fix], o: &Options) -> Result<(f64, f64), GpsError> {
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
    Ok((span, travel))
}

/// The fixes' relative white variances per axis, scaled to median 1 and clamped to
/// [0.01, 100] (1 where unknown).
fn relative_variances(fx: &[Fix]) -> Vec<[f64; 2]> {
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
    fx.iter()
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
        .collect()
}

/// The dead-reckoned heading at time t, interpolated.
fn heading_at(dr: &DeadReckoning, t: f64) -> f64 {
    let n = dr.t_s.len();
    let k = dr.t_s.partition_point(|&x| x < t).clamp(1, n - 1);
    let (a, b) = (dr.t_s[k - 1], dr.t_s[k]);
    let f = if b > a {
        ((t - a) / (b - a)).clamp(0.0, 1.0)
    } else {
        1.0
    };
    dr.heading_rad[k - 1] + f * (dr.heading_rad[k] - dr.heading_rad[k - 1])
}

/// The heading correction's prior on the knots `kn`: the gyro's random walk and the
/// scale-factor allowance on the turning between two knots, or the loose bound.
fn heading_prior(dr: &DeadReckoning, kn: &Knots, o: &Options) -> Prior {
    Prior {
        step_var: (0..kn.m)
            .map(|m| match o.heading_rw_density {
                Some(d) => {
                    let turn = heading_at(dr, kn.t0 + (m + 1) as f64 * kn.h)
                        - heading_at(dr, kn.t0 + m as f64 * kn.h);
                    (d * d * kn.h + (o.turn_scale_sd * turn).powi(2)).max(1e-12)
                }
                None => o.knot_step_sd_rad.powi(2),
            })
            .collect(),
        h: kn.h,
    }
}

/// The 90th percentile of the points' distances from their centroid, m.
fn spread(xs: &[[f64; 2]]) -> f64 {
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
}

/// Refuses static GPS: the fixes' spread small against the dead-reckoned track's.
fn check_moving(gps_xy: &[[f64; 2]], track0: &[[f64; 2]], travel: f64) -> Result<(), GpsError> {
    let (g_ext, t_ext) = (spread(gps_xy), spread(track0));
    if t_ext > 10.0 && g_ext < 0.2 * t_ext {
        return Err(GpsError::Static {
            extent_m: g_ext,
            travel_m: travel,
            track_extent_m: t_ext,
        });
    }
    Ok(())
}

/// Centroids of the fixes `z` and the track `d` over the indices `idx`, and the moments of
/// their centred points: z·conj(d) (real, imaginary) and |d|².
struct Moments {
    zc: [f64; 2],
    dc: [f64; 2],
    re: f64,
    im: f64,
    dd: f64,
}

/// The [`Moments`] of the fixes `z` against the track `d` over the indices `idx`.
fn moments(idx: &[usize], z: &[[f64; 2]], d: &[[f64; 2]]) -> Moments {
    let k = idx.len() as f64;
    let (mut zc, mut dc) = ([0.0; 2], [0.0; 2]);
    for &j in idx {
        zc[0] += z[j][0] / k;
        zc[1] += z[j][1] / k;
        dc[0] += d[j][0] / k;
        dc[1] += d[j][1] / k;
    }
    let (mut re, mut im, mut dd) = (0.0, 0.0, 0.0);
    for &j in idx {
        let zz = [z[j][0] - zc[0], z[j][1] - zc[1]];
        let dj = [d[j][0] - dc[0], d[j][1] - dc[1]];
        // z · conj(d)
        re += zz[0] * dj[0] + zz[1] * dj[1];
        im += zz[1] * dj[0] - zz[0] * dj[1];
        dd += dj[0] * dj[0] + dj[1] * dj[1];
    }
    Moments { zc, dc, re, im, dd }
}

/// Per knot the rotation of the track onto the fixes within a knot spacing of it (None with
/// fewer than 5 fixes or too little driving there).
fn knot_rotations(
    kn: &Knots,
    times: &[f64],
    gps_xy: &[[f64; 2]],
    track0: &[[f64; 2]],
) -> Vec<Option<f64>> {
    let nk = kn.m + 1;
    let mut rot: Vec<Option<f64>> = Vec::with_capacity(nk);
    for m in 0..nk {
        let tc = kn.t0 + m as f64 * kn.h;
        let (lo, hi) = (tc - kn.h, tc + kn.h);
        let idx: Vec<usize> = (0..gps_xy.len())
            .filter(|&j| times[j] >= lo && times[j] <= hi)
            .collect();
        if idx.len() < 5 {
            rot.push(None);
            continue;
        }
        let mo = moments(&idx, gps_xy, track0);
        rot.push((mo.dd > 25.0).then(|| mo.im.atan2(mo.re)));
    }
    rot
}

/// The knot rotations unwrapped, a knot without one taking its predecessor's (the first
/// found before the first); none at all refused.
fn unwrap_rotations(rot: &[Option<f64>]) -> Result<Vec<f64>, GpsError> {
    let Some(first) = rot.iter().flatten().next().copied() else {
        return Err(GpsError::TooShort(
            "no stretch of driving long enough to align the wheels' track with the GPS".into(),
        ));
    };
    let mut c = Vec::with_capacity(rot.len());
    let mut last = first;
    for r in rot {
        let a = match r {
            Some(a) => last + crate::model::odometry::wrap_angle(a - last),
            None => last,
        };
        c.push(a);
        last = a;
    }
    Ok(c)
}

/// The start parameters: per knot the rotation of the track onto the fixes around it,
/// unwrapped; then E_s, p0 and a common rotation from a global complex fit. A scale outside
/// (0.5, 2) refused.
fn start(pr: &Problem, gps_xy: &[[f64; 2]], track0: &[[f64; 2]]) -> Result<Vec<f64>, GpsError> {
    let nk = pr.kn.m + 1;
    let rot = knot_rotations(&pr.kn, &pr.times, gps_xy, track0);
    let c = unwrap_rotations(&rot)?;
    let mut beta = vec![0.0; 4 + nk];
    beta[2] = 1.0;
    beta[4..].copy_from_slice(&c);
    let track1 = evaluate(&pr.p, &pr.kn, &beta, [0.0; 2], false).pred;
    let all: Vec<usize> = (0..gps_xy.len()).collect();
    let Moments { zc, dc, re, im, dd } = moments(&all, gps_xy, &track1);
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
    if !(beta[2].is_finite() && beta[2] > 0.5 && beta[2] < 2.0) {
        return Err(GpsError::Degenerate(format!(
            "the wheels' track and the GPS track do not match (best scale {:.3}); is the GPS on this robot, and are the wheel radius and encoder units right?",
            beta[2]
        )));
    }
    Ok(beta)
}

/// Which fixes to keep: those within 8 robust sd (of the residuals at `beta`) of the model.
fn inliers(pr: &Problem, beta: &[f64]) -> Vec<bool> {
    let res = pr.residuals(beta);
    let mut absr: Vec<f64> = res.iter().map(|r| r.abs()).collect();
    absr.sort_by(f64::total_cmp);
    let robust = 1.4826 * absr[absr.len() / 2];
    (0..pr.fixes.len())
        .map(|j| res[2 * j].hypot(res[2 * j + 1]) <= 8.0 * robust.max(1e-6))
        .collect()
}

/// The noise (q, τ) of the highest criterion `crit`: a grid over the correlated share q and
/// the correlation time τ (up to a quarter of the span), refined twice around the best.
fn best_noise(crit: impl Fn(f64, f64) -> f64, span: f64) -> (f64, f64) {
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
    (best.1, best.2)
}

/// The GLS fit under the noise model estimated by REML, twice (each round linearised at the
/// previous round's parameters, starting at `beta` with scale `sd0`): the fit and (q, τ).
fn fit_noise(
    pr: &Problem,
    beta: Vec<f64>,
    sd0: f64,
    span: f64,
) -> Result<(Solved, (f64, f64)), GpsError> {
    let mut beta = beta;
    let mut sigma_ref = sd0;
    let mut noise = (0.0, 1.0);
    let mut solved = None;
    for _round in 0..2 {
        let e = pr.evaluate(&beta, true);
        let res = residuals(&pr.fixes, &e.pred);
        let lin = Linearised {
            jac: &e.jac,
            res: &res,
            beta: &beta,
        };
        noise = best_noise(|q, tau| reml(pr, &lin, (q, tau), sigma_ref), span);
        let s = gauss_newton(pr, beta.clone(), noise, sigma_ref)?;
        beta = s.beta.clone();
        sigma_ref = s.sigma2.sqrt().max(1e-6);
        solved = Some(s);
    }
    Ok((solved.expect("two rounds ran"), noise))
}

/// RMS residual of the fit (both axes), m, and the share of whitened residuals beyond 1.96 sd.
fn residual_summary(pr: &Problem, s: &Solved) -> (f64, f64) {
    let res = pr.residuals(&s.beta);
    let rms = (res.iter().map(|r| r * r).sum::<f64>() / res.len() as f64).sqrt();
    let z = crate::estimate::uncertainty::normal_quantile(0.975);
    let sig = s.sigma2.sqrt().max(1e-12);
    let beyond = s.white_res.iter().filter(|r| (*r / sig).abs() > z).count() as f64
        / s.white_res.len() as f64;
    (rms, beyond)
}

/// Fits E_s (see the module docs).
pub fn fit(dr: &DeadReckoning, fixes: &[Fix], o: &Options) -> Result<GpsFit, GpsError> {
    check_inputs(dr, o)?;
    let fx = usable_fixes(dr, fixes, o)?;
    let (span, travel) = span_and_travel(dr, &fx, o)?;
    let v = relative_variances(&fx);
    let kn = Knots {
        t0: fx[0].t_s,
        h: span / (span / o.knot_s).round().max(1.0),
        m: (span / o.knot_s).round().max(1.0) as usize,
    };
    let nk = kn.m + 1;
    let prior = heading_prior(dr, &kn, o);
    let gps_xy: Vec<[f64; 2]> = fx.iter().map(|f| [f.east_m, f.north_m]).collect();
    let pr = Problem::new(dr, fx, v, kn, prior, o.lever_arm_m);

    // Static GPS: the fixes' spread against the dead-reckoned track's.
    let mut beta0 = vec![0.0; 4 + nk];
    beta0[2] = 1.0;
    let track0: Vec<[f64; 2]> = evaluate(&pr.p, &kn, &beta0, [0.0; 2], false).pred;
    check_moving(&gps_xy, &track0, travel)?;
    let beta = start(&pr, &gps_xy, &track0)?;

    // Ordinary least squares first (white noise), then gross outliers out.
    let ols = gauss_newton(&pr, beta, (0.0, 1.0), 1.0)?;
    let sd0 = ols.sigma2.sqrt().max(1e-6);
    let ols = gauss_newton(&pr, ols.beta, (0.0, 1.0), sd0)?;
    let keep = inliers(&pr, &ols.beta);
    let rejected = keep.iter().filter(|k| !**k).count();
    let pr = pr.keeping(dr, &keep);

    // Noise model by REML over a grid (correlated share q, correlation time τ), twice.
    let (s, (q_best, tau_best)) = fit_noise(&pr, ols.beta, sd0, span)?;
    let var_es = s.sigma2 * s.cov_unit[(2, 2)];
    let e_s = Interval::wald(s.beta[2], var_es.max(0.0).sqrt(), o.level);
    let (rms, beyond) = residual_summary(&pr, &s);
    Ok(GpsFit {
        e_s,
        noise: NoiseModel {
            white_sd_m: (s.sigma2 * (1.0 - q_best)).sqrt(),
            correlated_sd_m: (s.sigma2 * q_best).sqrt(),
            correlation_time_s: if q_best > 0.0 { tau_best } else { 0.0 },
        },
        heading_drift_radps: s.beta[3],
        knot_t_s: (0..nk).map(|m| kn.t0 + m as f64 * kn.h).collect(),
        knots_rad: s.beta[4..].to_vec(),
        fixes_used: pr.fixes.len(),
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
