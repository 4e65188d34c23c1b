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
//! Kalman filter per axis. The E_s interval is Wald from the GLS covariance at the REML
//! noise: it widens with the correlated share and its correlation time, which an ordinary
//! least-squares interval would ignore (too narrow by √(τ·rate) and more).
//!
//! **Linear time, flat memory.** The Jacobian is never formed: the model is evaluated fix by
//! fix ([`RowGen`]) and each fix's rows go, whitened, into the normal equations of the few
//! variables still active ([`sequential`]: passed knots folded into the start, carried as
//! two combinations, the rest eliminated), the REML grid's noises in lockstep. The dense
//! solution is kept as the tests' reference (`dense`, test-only).
//!
//! Pure: no I/O.

use super::uncertainty::Interval;
use sequential::{PriorRows, Sweep};
use serde::Serialize;

#[cfg(test)]
mod dense;
mod sequential;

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
    /// The fixes were thinned to this spacing, s, because their error's dominant
    /// correlation was short (a receiver's own filter; None: all used).
    pub thinned_to_s: Option<f64>,
    /// Fixes left out as gross outliers (beyond 8 robust sd of the first fit).
    pub fixes_rejected: usize,
    /// The scale of the first alignment of the two tracks (before the fit's noise model and
    /// heading correction): a fit that ends far from it did not settle.
    pub start_e_s: f64,
    /// The last Gauss–Newton fit converged (its steps fell below tolerance).
    pub converged: bool,
    /// Fixes left out before the fit (non-finite, outside the wheels' span, duplicate stamps).
    pub dropped: FixesDropped,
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

/// Precomputed per-fix interpolation into the dead-reckoned track `dr`: the wheel increment
/// k the fix falls in, its fraction, and the interpolated dead-reckoned heading.
struct Prepared<'a> {
    dr: &'a DeadReckoning,
    /// Per fix: increment index k (t_{k-1} < t_j ≤ t_k), fraction, heading at t_j.
    at: Vec<(usize, f64, f64)>,
}

impl Prepared<'_> {
    /// Mid time and mid heading of wheel increment k (1..).
    fn mid(&self, k: usize) -> (f64, f64) {
        let (t, h) = (&self.dr.t_s, &self.dr.heading_rad);
        (0.5 * (t[k] + t[k - 1]), 0.5 * (h[k] + h[k - 1]))
    }
}

fn prepare<'a>(dr: &'a DeadReckoning, fixes: &[Fix]) -> Prepared<'a> {
    let n = dr.t_s.len();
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
    Prepared { dr, at }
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
            let (mid_t, mid_h) = p.mid(kk);
            let dir = mid_h + kn.delta(c, mid_t);
            let (sn, cs) = dir.sin_cos();
            let ds = p.dr.ds_m[kk];
            self.s[0] += ds * cs;
            self.s[1] += ds * sn;
            if jac {
                let (i, f) = kn.at(mid_t);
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

/// Most knots in one fix's row: its time and the midpoint of the partial wheel increment
/// before it fall within one knot spacing of each other ([`Problem::check_window`]).
const ROW_KNOTS: usize = 3;

/// One fix's rows (east, north) of the model linearised at the parameters: the predicted
/// antenna position, the E_s column `d` and the knot columns `k` of the knots `lo..=hi`.
/// Knots before `lo` are settled (their columns stay [`RowGen::settled`] at every later
/// fix), knots after `hi` have zero columns; the p₀ columns are 1.
#[derive(Clone, Copy, Debug, Default)]
struct Row {
    pred: [f64; 2],
    d: [f64; 2],
    lo: usize,
    hi: usize,
    k: [[f64; 2]; ROW_KNOTS],
}

/// The model evaluated fix by fix in time order (predictions and, when `jac`, the Jacobian's
/// rows in [`Row`] form), in one pass over the wheel increments: O(1) memory per fix.
struct RowGen<'a> {
    p: &'a Prepared<'a>,
    kn: Knots,
    c: &'a [f64],
    p0: [f64; 2],
    e_s: f64,
    lever: [f64; 2],
    jac: bool,
    sum: TrackSum,
    j: usize,
    /// The track at the first fix (the track starts at p₀ there) and its knot derivatives.
    s0: [f64; 2],
    g_first: Vec<[f64; 2]>,
}

impl<'a> RowGen<'a> {
    fn new(p: &'a Prepared<'a>, kn: Knots, beta: &'a [f64], lever: [f64; 2], jac: bool) -> Self {
        RowGen {
            p,
            kn,
            c: &beta[4..],
            p0: [beta[0], beta[1]],
            e_s: beta[2],
            lever,
            jac,
            sum: TrackSum {
                s: [0.0; 2],
                g: if jac {
                    vec![[0.0; 2]; kn.m + 1]
                } else {
                    Vec::new()
                },
                k_done: 0,
            },
            j: 0,
            s0: [0.0; 2],
            g_first: Vec::new(),
        }
    }

    /// The next fix's row.
    fn next_row(&mut self) -> Option<Row> {
        let j = self.j;
        let &(k, fr, head) = self.p.at.get(j)?;
        let (c, e_s, kn) = (self.c, self.e_s, self.kn);
        self.sum.advance(self.p, &kn, (c, e_s), k, self.jac);
        let (t, h) = (&self.p.dr.t_s, &self.p.dr.heading_rad);
        // The partial increment k up to the fix, at the midpoint of the part driven.
        let tm = t[k - 1] + 0.5 * fr * (t[k] - t[k - 1]);
        let hm = h[k - 1] + 0.5 * fr * (h[k] - h[k - 1]);
        let (sn, cs) = (hm + kn.delta(c, tm)).sin_cos();
        let ds = fr * self.p.dr.ds_m[k];
        let cum = [self.sum.s[0] + ds * cs, self.sum.s[1] + ds * sn];
        if j == 0 {
            self.s0 = cum;
        }
        let tj = fix_time(self.p, j);
        let (st, ct) = (head + kn.delta(c, tj)).sin_cos();
        let l = self.lever;
        let lev = [l[0] * ct - l[1] * st, l[0] * st + l[1] * ct];
        let d = [cum[0] - self.s0[0], cum[1] - self.s0[1]];
        let mut row = Row {
            pred: [
                lev[0] + (self.p0[0] + e_s * d[0]),
                lev[1] + (self.p0[1] + e_s * d[1]),
            ],
            d,
            ..Row::default()
        };
        if self.jac {
            let b = [-ds * sn * e_s, ds * cs * e_s];
            self.knot_columns(&mut row, (tm, tj), b, [-lev[1], lev[0]]);
        }
        self.j += 1;
        Some(row)
    }

    /// The knot columns of the row: the whole increments' derivatives, the partial
    /// increment's (at its mid time, derivative `b` by the direction) and the lever arm's
    /// (`dl`, at the fix time), less the first fix's.
    fn knot_columns(&mut self, row: &mut Row, (tm, tj): (f64, f64), b: [f64; 2], dl: [f64; 2]) {
        let (it, ft) = self.kn.at(tm);
        let at_fix = self.kn.at(tj);
        row.lo = it.min(at_fix.0);
        row.hi = (it.max(at_fix.0) + 1).min(row.lo + ROW_KNOTS - 1);
        if self.j == 0 {
            // Knots before the first fix's are settled there: their columns stay zero.
            self.g_first = self.sum.g.clone();
        }
        for (i, m) in (row.lo..=row.hi).enumerate() {
            let mut v = self.sum.g[m];
            if m == it {
                v[0] += (1.0 - ft) * b[0];
                v[1] += (1.0 - ft) * b[1];
            }
            if m == it + 1 {
                v[0] += ft * b[0];
                v[1] += ft * b[1];
            }
            if self.j == 0 {
                self.g_first[m] = v;
            }
            let gf = self.g_first[m];
            let w = hat_weight(m, at_fix);
            row.k[i] = [v[0] - gf[0] + w * dl[0], v[1] - gf[1] + w * dl[1]];
        }
    }

    /// The column of a settled knot m (before the current row's `lo`), east and north: it
    /// holds at every later fix.
    fn settled(&self, m: usize) -> [f64; 2] {
        let (g, gf) = (self.sum.g[m], self.g_first[m]);
        [g[0] - gf[0], g[1] - gf[1]]
    }
}

/// The predicted antenna positions at the parameters `beta`.
fn predict(p: &Prepared, kn: &Knots, beta: &[f64], lever: [f64; 2]) -> Vec<[f64; 2]> {
    let mut gen = RowGen::new(p, *kn, beta, lever, false);
    std::iter::from_fn(|| gen.next_row())
        .map(|r| r.pred)
        .collect()
}

fn fix_time(p: &Prepared, j: usize) -> f64 {
    let (k, fr, _) = p.at[j];
    let t = &p.dr.t_s;
    t[k - 1] + fr * (t[k] - t[k - 1])
}

/// The heading correction's prior: its steps between knots, less the mean drift β·h, are
/// independent with these variances (rad²) — the gyro's random walk (and a scale-factor
/// allowance on the turning), or a loose bound without a gyro model.
struct Prior {
    step_var: Vec<f64>,
    h: f64,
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
    /// (JᵀWJ)⁻¹ of E_s at unit scale.
    var_es_unit: f64,
    /// σ̂² (REML scale at the final fit).
    sigma2: f64,
    /// The parameters of the last linearisation (before the last step) and the noise (q, τ):
    /// the whitened residuals there are the fit's.
    beta_lin: Vec<f64>,
    noise: (f64, f64),
    /// The Gauss–Newton steps fell below their tolerance (not stopped at [`MAX_ITER`]).
    converged: bool,
}

/// Most Gauss–Newton steps.
const MAX_ITER: usize = 15;

/// One GLS problem: the fixes with their relative white variances and times, their
/// interpolation into the dead-reckoned track, the knots, the heading prior and the antenna's
/// lever arm.
struct Problem<'a> {
    p: Prepared<'a>,
    kn: Knots,
    fixes: Vec<Fix>,
    v: Vec<[f64; 2]>,
    /// The fixes' times (interpolated on the track), s.
    times: Vec<f64>,
    prior: Prior,
    lever: [f64; 2],
}

impl<'a> Problem<'a> {
    /// The problem of these fixes (and their relative variances) on the track `dr`.
    fn new(
        dr: &'a DeadReckoning,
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
    fn keeping(self, keep: &[bool]) -> Self {
        if keep.iter().all(|k| *k) {
            return self;
        }
        let Problem {
            p,
            kn,
            fixes: old_fixes,
            v: old_v,
            times,
            prior,
            lever,
        } = self;
        let kept = |j: &usize| keep[*j];
        let fixes: Vec<Fix> = (0..old_fixes.len())
            .filter(kept)
            .map(|j| old_fixes[j])
            .collect();
        let v: Vec<[f64; 2]> = (0..old_v.len()).filter(kept).map(|j| old_v[j]).collect();
        let dr = p.dr;
        drop((p, old_fixes, old_v, times));
        Problem::new(dr, fixes, v, kn, prior, lever)
    }

    /// Predicted antenna positions at the parameters `beta`.
    fn predict(&self, beta: &[f64]) -> Vec<[f64; 2]> {
        predict(&self.p, &self.kn, beta, self.lever)
    }

    /// Residuals of the fixes at the parameters `beta`.
    fn residuals(&self, beta: &[f64]) -> Vec<f64> {
        residuals(&self.fixes, &self.predict(beta))
    }

    /// Refuses fixes whose time and the midpoint of the wheel increment before them are more
    /// than a knot spacing apart (a gap in the wheel data spanning knots while the GPS goes
    /// on): a row of the fit then involves more than [`ROW_KNOTS`] knots.
    fn check_window(&self) -> Result<(), GpsError> {
        let t = &self.p.dr.t_s;
        for (j, &(k, fr, _)) in self.p.at.iter().enumerate() {
            let tm = t[k - 1] + 0.5 * fr * (t[k] - t[k - 1]);
            let (a, b) = (self.kn.at(tm).0, self.kn.at(self.times[j]).0);
            if a.max(b) - a.min(b) > 1 {
                return Err(GpsError::InvalidInput(format!(
                    "the wheel data has a gap of {:.0} s before the GPS fix at {:.1} s, longer than the heading correction's knot spacing ({:.0} s); split the recording at the gap",
                    t[k] - t[k - 1],
                    self.times[j],
                    self.kn.h
                )));
            }
        }
        Ok(())
    }

    /// Runs the fixes' rows, linearised at `beta`, through every sweep (in lockstep, so the
    /// model is evaluated once for all of them): a block of rows at a time, each sweep over
    /// the block, so that a sweep's state stays in the cache.
    fn sweep(&self, beta: &[f64], sweeps: &mut [Sweep]) {
        const BLOCK: usize = 256;
        let mut gen = RowGen::new(&self.p, self.kn, beta, self.lever, true);
        let mut block: Vec<(Row, [f64; 2])> = Vec::with_capacity(BLOCK);
        let mut j0 = 0;
        loop {
            block.clear();
            while block.len() < BLOCK {
                let Some(row) = gen.next_row() else { break };
                let f = &self.fixes[j0 + block.len()];
                block.push((row, [f.east_m - row.pred[0], f.north_m - row.pred[1]]));
            }
            if block.is_empty() {
                return;
            }
            // A knot's settled column is final once it has settled, so reading it at the
            // block's end is reading it where it settled.
            for s in sweeps.iter_mut() {
                for (i, (row, r)) in block.iter().enumerate() {
                    let j = j0 + i;
                    s.add_fix(row, *r, self.times[j], self.v[j], |m| gen.settled(m));
                }
            }
            j0 += block.len();
        }
    }

    /// The heading prior's residuals −e at `beta` (per knot step).
    fn prior_residuals(&self, beta: &[f64]) -> Vec<f64> {
        (0..self.prior.step_var.len())
            .map(|m| beta[5 + m] - beta[4 + m] - beta[3] * self.prior.h)
            .collect()
    }
}

/// The fixes' times, interpolated on the track.
fn fix_times(p: &Prepared, nf: usize) -> Vec<f64> {
    (0..nf).map(|j| fix_time(p, j)).collect()
}

/// Which GLS solver: the sequential one, or (in the tests) the dense reference.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Solver {
    Sequential,
    #[cfg(test)]
    Dense,
}

/// Gauss–Newton under noise (q, τ), starting at `beta`.
fn gauss_newton(
    pr: &Problem,
    beta: Vec<f64>,
    noise: (f64, f64),
    sigma_ref: f64,
    solver: Solver,
) -> Result<Solved, GpsError> {
    match solver {
        Solver::Sequential => gauss_newton_sequential(pr, beta, noise, sigma_ref),
        #[cfg(test)]
        Solver::Dense => dense::gauss_newton(pr, beta, noise, sigma_ref),
    }
}

/// Gauss–Newton by [`Sweep`]s (linear in the fixes).
fn gauss_newton_sequential(
    pr: &Problem,
    beta: Vec<f64>,
    noise: (f64, f64),
    sigma_ref: f64,
) -> Result<Solved, GpsError> {
    let singular =
        || GpsError::Degenerate("the GPS fit is singular (no driving between the fixes?)".into());
    let w2: Vec<f64> = (pr.prior.step_var.iter())
        .map(|var| sigma_ref * sigma_ref / var)
        .collect();
    let mut beta = beta;
    for it in 0..MAX_ITER {
        let e = pr.prior_residuals(&beta);
        let rows = PriorRows {
            w2: &w2,
            e: &e,
            h: pr.prior.h,
        };
        let mut sw = [Sweep::new(noise, pr.kn.m + 1, &rows, true)];
        pr.sweep(&beta, &mut sw);
        let [sw] = sw;
        let sol = sw.solve(beta.len()).ok_or_else(singular)?;
        let step = sol.step.ok_or_else(singular)?;
        let beta_lin = beta.clone();
        for (bi, s) in beta.iter_mut().zip(&step) {
            *bi += s;
        }
        let small =
            step.iter().skip(2).all(|s| s.abs() < 1e-8) && step[0].abs().max(step[1].abs()) < 1e-5;
        if small || it == MAX_ITER - 1 {
            let n = sol.rows as f64;
            let sigma2 = (sol.rss / (n - beta.len() as f64).max(1.0)).max(0.0);
            return Ok(Solved {
                beta,
                var_es_unit: sol.var_es,
                sigma2,
                beta_lin,
                noise,
                converged: small,
            });
        }
    }
    unreachable!("the loop returns on its last round")
}

/// Variance of the knot steps in the REML criterion, rad² (knots as fixed effects).
const REML_KNOT_VAR: f64 = 1.0;

/// REML criteria (to be maximised) of the noises `noises` (q, τ), the model linearised at
/// `beta`; the scale σ² is profiled out. One pass over the fixes for all of them.
fn reml(pr: &Problem, beta: &[f64], noises: &[(f64, f64)], sigma_ref: f64) -> Vec<f64> {
    // The knots are fixed effects here (a prior only to keep them determined): a prior
    // scaled by the previous fit's σ would pull the noise estimate towards it.
    let w2 = vec![sigma_ref * sigma_ref / REML_KNOT_VAR; pr.prior.step_var.len()];
    let e = pr.prior_residuals(beta);
    let rows = PriorRows {
        w2: &w2,
        e: &e,
        h: pr.prior.h,
    };
    let mut sweeps: Vec<Sweep> = (noises.iter())
        .map(|&nz| Sweep::new(nz, pr.kn.m + 1, &rows, false))
        .collect();
    pr.sweep(beta, &mut sweeps);
    let pp = beta.len() as f64;
    sweeps
        .into_iter()
        .map(|s| match s.solve(beta.len()) {
            None => f64::NEG_INFINITY,
            Some(sol) => {
                let n = sol.rows as f64;
                let rss = sol.rss.max(1e-300);
                -0.5 * ((n - pp) * (rss / (n - pp)).ln() + sol.logdet_s + sol.logdet_a)
            }
        })
        .collect()
}

/// [`reml`] by the solver `solver`.
fn reml_by(
    pr: &Problem,
    beta: &[f64],
    noises: &[(f64, f64)],
    sigma_ref: f64,
    solver: Solver,
) -> Vec<f64> {
    match solver {
        Solver::Sequential => reml(pr, beta, noises, sigma_ref),
        #[cfg(test)]
        Solver::Dense => (noises.iter())
            .map(|&nz| dense::reml(pr, beta, nz, sigma_ref))
            .collect(),
    }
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

/// Fixes the fit leaves out before it starts, counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FixesDropped {
    /// Non-finite time or position.
    pub non_finite: usize,
    /// Outside the wheels' time span (no dead reckoning to compare with).
    pub outside_wheels: usize,
    /// A second fix with the same stamp as one kept (the first in time order is kept).
    pub duplicate_stamps: usize,
}

/// The fixes inside the track, finite, in time order (one per time), and what was left out;
/// too few refused.
fn usable_fixes(
    dr: &DeadReckoning,
    fixes: &[Fix],
    o: &Options,
) -> Result<(Vec<Fix>, FixesDropped), GpsError> {
    let (t_a, t_b) = (dr.t_s[0], dr.t_s[dr.t_s.len() - 1]);
    let finite = |f: &&Fix| f.t_s.is_finite() && f.east_m.is_finite() && f.north_m.is_finite();
    let n_finite = fixes.iter().filter(finite).count();
    let mut fx: Vec<Fix> = fixes
        .iter()
        .filter(finite)
        .filter(|f| f.t_s >= t_a && f.t_s <= t_b)
        .copied()
        .collect();
    let inside = fx.len();
    fx.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    fx.dedup_by(|a, b| a.t_s == b.t_s);
    let dropped = FixesDropped {
        non_finite: fixes.len() - n_finite,
        outside_wheels: n_finite - inside,
        duplicate_stamps: inside - fx.len(),
    };
    if fx.len() < o.min_fixes {
        return Err(GpsError::TooShort(format!(
            "{} GPS fixes within the wheel data, at least {} needed",
            fx.len(),
            o.min_fixes
        )));
    }
    Ok((fx, dropped))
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
        // The times are in order: the fixes with lo ≤ t ≤ hi are one run of indices.
        let (a, b) = (
            times.partition_point(|&t| t < lo),
            times.partition_point(|&t| t <= hi),
        );
        let idx: Vec<usize> = (a..b.max(a)).collect();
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
    let track1 = predict(&pr.p, &pr.kn, &beta, [0.0; 2]);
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

/// The noise (q, τ) of the highest criterion `crit` (which scores a batch of noises at
/// once): a grid over the correlated share q and the correlation time τ (up to a quarter of
/// the span), refined twice around the best.
fn best_noise(crit: impl Fn(&[(f64, f64)]) -> Vec<f64>, span: f64) -> (f64, f64) {
    let tau_max = (span / 4.0).max(2.0);
    let taus: Vec<f64> = [1.0, 2.0, 4.0, 8.0, 15.0, 30.0, 60.0, 120.0, 240.0, 480.0]
        .into_iter()
        .filter(|t| *t <= tau_max)
        .collect();
    let qs = [0.1, 0.25, 0.4, 0.55, 0.7, 0.85, 0.95, 0.99, 0.998];
    let mut grid = vec![(0.0, 1.0)];
    grid.extend(
        taus.iter()
            .flat_map(|&tau| qs.iter().map(move |&q| (q, tau))),
    );
    let mut best = (f64::NAN, 0.0, 1.0);
    for (i, (&(q, tau), l)) in grid.iter().zip(crit(&grid)).enumerate() {
        if i == 0 || l > best.0 {
            best = (l, q, tau);
        }
    }
    // Refine around the best.
    for _ in 0..2 {
        let (_, q0, t0) = best;
        let mut near = Vec::with_capacity(25);
        for dq in [-0.06, -0.03, 0.0, 0.03, 0.06] {
            for ft in [0.7, 0.85, 1.0, 1.18, 1.4] {
                let q = if q0 > 0.95 {
                    (q0 + dq / 20.0).clamp(0.9, 0.999)
                } else {
                    (q0 + dq).clamp(0.0, 0.98)
                };
                let tau = (t0 * ft).clamp(0.5, tau_max);
                if !(q == 0.0 && (q0 != 0.0 || ft != 1.0)) {
                    near.push((q, tau));
                }
            }
        }
        for (&(q, tau), l) in near.iter().zip(crit(&near)) {
            if l > best.0 {
                best = (l, q, tau);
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
    (sd0, span): (f64, f64),
    solver: Solver,
) -> Result<(Solved, (f64, f64)), GpsError> {
    let mut beta = beta;
    let mut sigma_ref = sd0;
    let mut noise = (0.0, 1.0);
    let mut solved = None;
    for _round in 0..2 {
        noise = best_noise(|nz| reml_by(pr, &beta, nz, sigma_ref, solver), span);
        let s = gauss_newton(pr, beta.clone(), noise, sigma_ref, solver)?;
        beta = s.beta.clone();
        sigma_ref = s.sigma2.sqrt().max(1e-6);
        solved = Some(s);
    }
    Ok((solved.expect("two rounds ran"), noise))
}

/// A correlated share at least this, with a correlation time at most [`SHORT_TAU_S`], is
/// read as a receiver's own filter (or an interpolation for its latency) and thinned.
const SHORT_Q: f64 = 0.5;
/// The longest correlation time thinned, s: receivers' navigation filters and latencies
/// (≤ 3 s) give REML correlation times under it; multipath and atmosphere wander over tens
/// of seconds.
const SHORT_TAU_S: f64 = 10.0;
/// The fixes kept are this many correlation times apart (the filter's error correlation
/// e^{−3}·(1 + 3) ≈ 0.2 at that lag for a critically damped α–β filter).
const THIN_TAUS: f64 = 3.0;
/// At least this many fixes are kept over the span (the spacing is capped at span / this).
const MIN_THINNED: f64 = 150.0;

/// The median spacing of the times, s.
fn median_spacing(times: &[f64]) -> f64 {
    let mut d: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
    if d.is_empty() {
        return 0.0;
    }
    d.sort_by(f64::total_cmp);
    d[d.len() / 2]
}

/// Keeps the first fix and then each fix at least `spacing` s after the last kept.
fn thin(times: &[f64], spacing: f64) -> Vec<bool> {
    let mut last = f64::NEG_INFINITY;
    times
        .iter()
        .map(|&t| {
            let k = t - last >= spacing * (1.0 - 1e-9);
            if k {
                last = t;
            }
            k
        })
        .collect()
}

/// When REML puts the error mostly into a process with a short correlation time (a receiver's
/// constant-velocity filter smooths its error over a few seconds; a latency read between
/// solutions averages neighbours), the white + Gauss–Markov model cannot also hold the slow
/// wander (multipath, atmosphere) that sets E_s's precision, and the interval would be
/// several times too narrow. The fixes are thinned to a few such correlation times apart
/// and the noise estimated again, up to twice: the result, the noise (q, τ) and the spacing
/// the fixes were thinned to (None when not thinned).
#[allow(clippy::type_complexity)]
fn thin_short_correlation<'a>(
    pr: Problem<'a>,
    s: Solved,
    noise: (f64, f64),
    span: f64,
    solver: Solver,
) -> Result<(Problem<'a>, Solved, (f64, f64), Option<f64>), GpsError> {
    let (mut pr, mut s, mut noise) = (pr, s, noise);
    let mut spacing: Option<f64> = None;
    for _ in 0..2 {
        let (q, tau) = noise;
        if !(q >= SHORT_Q && tau <= SHORT_TAU_S) {
            break;
        }
        let period = median_spacing(&pr.times);
        let want = (THIN_TAUS * tau).min(span / MIN_THINNED);
        if want < 1.5 * period || spacing.is_some_and(|sp| want <= 1.2 * sp) {
            break;
        }
        let keep = thin(&pr.times, want);
        let sd = s.sigma2.sqrt().max(1e-6);
        pr = pr.keeping(&keep);
        let (s2, n2) = fit_noise(&pr, s.beta.clone(), (sd, span), solver)?;
        (s, noise, spacing) = (s2, n2, Some(want));
    }
    Ok((pr, s, noise, spacing))
}

/// The number of whitened residuals (both axes) beyond `limit`, the residuals at `beta`
/// whitened by the scalar Kalman filters of the noise (q, τ).
fn whitened_beyond(pr: &Problem, beta: &[f64], (q, tau): (f64, f64), limit: f64) -> usize {
    let res = pr.residuals(beta);
    let mut count = 0;
    for axis in 0..2 {
        let (mut mean, mut pvar, mut prev_t) = (0.0, q, f64::NAN);
        for (j, &t) in pr.times.iter().enumerate() {
            let (phi, pminus) = if j == 0 || q == 0.0 {
                (0.0, q)
            } else {
                let phi = (-(t - prev_t).max(0.0) / tau).exp();
                (phi, phi * phi * pvar + q * (1.0 - phi * phi))
            };
            prev_t = t;
            let s = pminus + (1.0 - q) * pr.v[j][axis];
            let gain = pminus / s;
            let mm = phi * mean;
            let nu = res[2 * j + axis] - mm;
            count += usize::from((nu / s.sqrt()).abs() > limit);
            mean = mm + gain * nu;
            pvar = (1.0 - gain) * pminus;
        }
    }
    count
}

/// RMS residual of the fit (both axes), m, and the share of whitened residuals beyond 1.96 sd.
fn residual_summary(pr: &Problem, s: &Solved) -> (f64, f64) {
    let res = pr.residuals(&s.beta);
    let rms = (res.iter().map(|r| r * r).sum::<f64>() / res.len() as f64).sqrt();
    let z = crate::estimate::uncertainty::normal_quantile(0.975);
    let sig = s.sigma2.sqrt().max(1e-12);
    let beyond = whitened_beyond(pr, &s.beta_lin, s.noise, z * sig) as f64 / res.len() as f64;
    (rms, beyond)
}

/// Fits E_s (see the module docs).
pub fn fit(dr: &DeadReckoning, fixes: &[Fix], o: &Options) -> Result<GpsFit, GpsError> {
    fit_with(dr, fixes, o, Solver::Sequential)
}

/// [`fit`] by the GLS solver `solver`.
fn fit_with(
    dr: &DeadReckoning,
    fixes: &[Fix],
    o: &Options,
    solver: Solver,
) -> Result<GpsFit, GpsError> {
    check_inputs(dr, o)?;
    let (fx, dropped) = usable_fixes(dr, fixes, o)?;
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
    pr.check_window()?;

    // Static GPS: the fixes' spread against the dead-reckoned track's.
    let mut beta0 = vec![0.0; 4 + nk];
    beta0[2] = 1.0;
    let track0 = predict(&pr.p, &kn, &beta0, [0.0; 2]);
    check_moving(&gps_xy, &track0, travel)?;
    let beta = start(&pr, &gps_xy, &track0)?;
    let start_e_s = beta[2];
    drop((gps_xy, track0));

    // Ordinary least squares first (white noise), then gross outliers out.
    let ols = gauss_newton(&pr, beta, (0.0, 1.0), 1.0, solver)?;
    let sd0 = ols.sigma2.sqrt().max(1e-6);
    let ols = gauss_newton(&pr, ols.beta, (0.0, 1.0), sd0, solver)?;
    let keep = inliers(&pr, &ols.beta);
    let rejected = keep.iter().filter(|k| !**k).count();
    let pr = pr.keeping(&keep);

    // Noise model by REML over a grid (correlated share q, correlation time τ), twice.
    let (s, noise) = fit_noise(&pr, ols.beta, (sd0, span), solver)?;
    // A receiver that filters: the error's dominant correlation is short; thinned.
    let (pr, s, (q_best, tau_best), thinned_to) =
        thin_short_correlation(pr, s, noise, span, solver)?;
    let var_es = s.sigma2 * s.var_es_unit;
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
        thinned_to_s: thinned_to,
        start_e_s,
        converged: s.converged,
        fixes_rejected: rejected,
        dropped,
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
    fn fixes_left_out_before_the_fit_are_counted() {
        // 600 s of wheels; 3 fixes before them, 2 after, 4 repeated stamps, 1 NaN: the fit
        // counts each and gives the same E_s as without them.
        let (dr, clean) = synth(5, 600.0, 1.0, 0.3, (1e-4, 10.0), [0.0, 0.0]);
        let mut fx = clean.clone();
        let f0 = clean[0];
        for dt in [-3.0, -2.0, -1.0] {
            fx.push(Fix { t_s: dt, ..f0 });
        }
        for dt in [700.0, 701.0] {
            fx.push(Fix { t_s: dt, ..f0 });
        }
        for k in [10, 20, 30, 40] {
            fx.push(Fix {
                east_m: clean[k].east_m + 50.0,
                ..clean[k]
            });
        }
        fx.push(Fix {
            east_m: f64::NAN,
            ..clean[50]
        });
        let o = Options::default();
        let (a, b) = (fit(&dr, &clean, &o).unwrap(), fit(&dr, &fx, &o).unwrap());
        assert_eq!(
            b.dropped,
            FixesDropped {
                non_finite: 1,
                outside_wheels: 5,
                duplicate_stamps: 4
            }
        );
        assert_eq!(a.dropped, FixesDropped::default());
        assert_eq!(a.e_s, b.e_s);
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
