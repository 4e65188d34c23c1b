//! The dense GLS of the GPS fit as it was first written (test-only reference): the model's
//! full 2·fixes × (4 + knots) Jacobian, whitened column by column by the scalar Kalman
//! filters, its normal equations by nalgebra, REML from them. The sequential solution
//! (`sequential`) must agree with it.

use super::*;
use nalgebra::{DMatrix, DVector};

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

/// The old dense model evaluation: predictions and the 2·fixes × (4 + knots) Jacobian
/// (rows 2j east, 2j+1 north; columns p0x, p0y, E_s, drift, c_0..c_M).
fn evaluate(
    p: &Prepared,
    kn: &Knots,
    beta: &[f64],
    lever: [f64; 2],
) -> (Vec<[f64; 2]>, DMatrix<f64>) {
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
    let mut jm = DMatrix::zeros(2 * nf, np);
    // Cumulative track (from the track's start) at each fix; the first fix's value is
    // subtracted below, so the track starts at p0.
    let (t, h) = (&p.dr.t_s, &p.dr.heading_rad);
    let mut cum_s = vec![[0.0f64; 2]; nf];
    // The track part of the first fix's knot derivatives.
    let mut g_first = vec![[0.0f64; 2]; nk];
    for (j, &(k, fr, head)) in p.at.iter().enumerate() {
        sum.advance(p, kn, (c, e_s), k, true);
        // The partial increment k up to the fix, at the midpoint of the part driven.
        let tm = t[k - 1] + 0.5 * fr * (t[k] - t[k - 1]);
        let hm = h[k - 1] + 0.5 * fr * (h[k] - h[k - 1]);
        let dir = hm + kn.delta(c, tm);
        let (sn, cs) = dir.sin_cos();
        let ds = fr * p.dr.ds_m[k];
        cum_s[j] = [sum.s[0] + ds * cs, sum.s[1] + ds * sn];
        let tj = fix_time(p, j);
        let th = head + kn.delta(c, tj);
        let (st, ct) = th.sin_cos();
        let lev = [lever[0] * ct - lever[1] * st, lever[0] * st + lever[1] * ct];
        pred.push(lev);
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
    let s0 = cum_s.first().copied().unwrap_or([0.0; 2]);
    for j in 0..nf {
        let d = [cum_s[j][0] - s0[0], cum_s[j][1] - s0[1]];
        pred[j][0] += p0[0] + e_s * d[0];
        pred[j][1] += p0[1] + e_s * d[1];
        jm[(2 * j, 0)] = 1.0;
        jm[(2 * j + 1, 1)] = 1.0;
        jm[(2 * j, 2)] = d[0];
        jm[(2 * j + 1, 2)] = d[1];
    }
    (pred, jm)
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

/// Gauss–Newton under noise (q, τ), starting at `beta`.
pub(super) fn gauss_newton(
    pr: &Problem,
    beta: Vec<f64>,
    (q, tau): (f64, f64),
    sigma_ref: f64,
) -> Result<Solved, GpsError> {
    let mut beta = beta;
    for it in 0..MAX_ITER {
        let (pred, jac) = evaluate(&pr.p, &pr.kn, &beta, pr.lever);
        let res = residuals(&pr.fixes, &pred);
        let (x, _) = whiten(&jac, &res, &pr.times, &pr.v, q, tau);
        let (a, b, rr) = normal(&x, &pr.prior, sigma_ref, &beta);
        let chol = a.clone().cholesky().ok_or_else(|| {
            GpsError::Degenerate("the GPS fit is singular (no driving between the fixes?)".into())
        })?;
        let step = chol.solve(&b);
        let beta_lin = beta.clone();
        for (bi, s) in beta.iter_mut().zip(step.iter()) {
            *bi += s;
        }
        let small =
            step.iter().skip(2).all(|s| s.abs() < 1e-8) && step[0].abs().max(step[1].abs()) < 1e-5;
        if small || it == MAX_ITER - 1 {
            let n = x.nrows();
            let rss = rr - b.dot(&step);
            let sigma2 = (rss / (n as f64 - beta.len() as f64).max(1.0)).max(0.0);
            return Ok(Solved {
                beta,
                var_es_unit: chol.inverse()[(2, 2)],
                sigma2,
                beta_lin,
                noise: (q, tau),
                converged: small,
            });
        }
    }
    unreachable!("the loop returns on its last round")
}

/// REML criterion (to be maximised) of the noise (q, τ), the model linearised at the current
/// parameters; the scale σ² is profiled out.
pub(super) fn reml(pr: &Problem, beta: &[f64], (q, tau): (f64, f64), sigma_ref: f64) -> f64 {
    let (pred, jac) = evaluate(&pr.p, &pr.kn, beta, pr.lever);
    let res = residuals(&pr.fixes, &pred);
    let (x, logdet) = whiten(&jac, &res, &pr.times, &pr.v, q, tau);
    // The knots are fixed effects here (a prior only to keep them determined): a prior
    // scaled by the previous fit's σ would pull the noise estimate towards it.
    let loose = Prior {
        step_var: vec![REML_KNOT_VAR; pr.prior.step_var.len()],
        h: pr.prior.h,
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

#[cfg(test)]
mod equality_tests {
    //! The sequential solution against this dense one: the same Gauss–Newton steps and REML
    //! criteria on one linearisation, and the same fit end to end, across noises, fix rates,
    //! dropouts, gaps, weights, lever arms and knot spacings.
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_distr::StandardNormal;

    /// A simulated session: wheels at 50 Hz on a curvy track with stops, the true scale
    /// `e_s`, a dead-reckoned heading error drifting and wandering; fixes at `rate_hz` with
    /// white + Gauss–Markov errors, dropouts, one long GPS gap, varying covariances.
    #[derive(Clone, Copy)]
    struct Spec {
        seed: u64,
        dur: f64,
        rate_hz: f64,
        white: f64,
        gm: (f64, f64),
        dropout: f64,
        lever: [f64; 2],
        varying_cov: bool,
        /// Gross errors on the first and last fixes and a few between.
        outliers: bool,
    }

    impl Default for Spec {
        fn default() -> Self {
            Spec {
                seed: 1,
                dur: 1800.0,
                rate_hz: 5.0,
                white: 0.7,
                gm: (0.7, 60.0),
                dropout: 0.0,
                lever: [0.0, 0.0],
                varying_cov: false,
                outliers: false,
            }
        }
    }

    fn session(s: &Spec) -> (DeadReckoning, Vec<Fix>) {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(s.seed);
        let dt = 0.02;
        let n = (s.dur / dt) as usize;
        let every = ((1.0 / s.rate_hz) / dt).round().max(1.0) as usize;
        let (mut x, mut y, mut th, mut err) = (0.0, 0.0, 0.4, 0.0);
        let mut dr = DeadReckoning::default();
        let mut fixes = Vec::new();
        let (mut v, mut w) = (1.0, 0.0);
        let mut g = [0.0, 0.0];
        let (gap_a, gap_b) = (0.4 * s.dur, 0.4 * s.dur + 150.0);
        for k in 0..n {
            let t = k as f64 * dt;
            if k % 500 == 0 {
                let stop = rng.random_range(0.0..1.0) < 0.1;
                v = if stop {
                    0.0
                } else {
                    rng.random_range(0.3..1.5)
                };
                w = rng.random_range(-0.1..0.1);
            }
            let ds = if k > 0 { v * dt } else { 0.0 };
            th += w * dt;
            x += 1.0013 * ds * (th - 0.5 * w * dt).cos();
            y += 1.0013 * ds * (th - 0.5 * w * dt).sin();
            err += 1e-4 * dt + 3e-4 * dt.sqrt() * rng.sample::<f64, _>(StandardNormal);
            dr.ds_m.push(ds);
            dr.t_s.push(t);
            dr.heading_rad.push(th - 0.4 + err);
            if k % every != 0 {
                continue;
            }
            let phi = (-(every as f64 * dt) / s.gm.1).exp();
            for gi in &mut g {
                *gi = phi * *gi
                    + (1.0 - phi * phi).sqrt() * s.gm.0 * rng.sample::<f64, _>(StandardNormal);
            }
            let drop = rng.random_range(0.0..1.0) < s.dropout || (t > gap_a && t < gap_b);
            if drop && s.dropout > 0.0 {
                continue;
            }
            let rel: f64 = if s.varying_cov {
                rng.random_range(0.5..3.0)
            } else {
                1.0
            };
            let (sn, cs) = th.sin_cos();
            let l = s.lever;
            let noise = |rng: &mut rand_pcg::Pcg64Mcg| {
                s.white * rel.sqrt() * rng.sample::<f64, _>(StandardNormal)
            };
            fixes.push(Fix {
                t_s: t,
                east_m: 5.0 + x + l[0] * cs - l[1] * sn + g[0] + noise(&mut rng),
                north_m: -3.0 + y + l[0] * sn + l[1] * cs + g[1] + noise(&mut rng),
                rel_var_east: rel,
                rel_var_north: if s.varying_cov { rel * 1.5 } else { rel },
            });
        }
        if s.outliers {
            let n = fixes.len();
            for j in (0..3).chain(n - 3..n).chain((0..n).step_by(997)) {
                fixes[j].east_m += 60.0;
            }
        }
        (dr, fixes)
    }

    fn options(s: &Spec, knot_s: f64, density: Option<f64>) -> Options {
        Options {
            lever_arm_m: s.lever,
            knot_s,
            heading_rw_density: density,
            ..Options::default()
        }
    }

    /// The problem of a session as `fit_with` builds it, and its start parameters.
    fn problem<'a>(dr: &'a DeadReckoning, fixes: &[Fix], o: &Options) -> (Problem<'a>, Vec<f64>) {
        let (fx, _) = usable_fixes(dr, fixes, o).unwrap();
        let (span, _) = span_and_travel(dr, &fx, o).unwrap();
        let v = relative_variances(&fx);
        let kn = Knots {
            t0: fx[0].t_s,
            h: span / (span / o.knot_s).round().max(1.0),
            m: (span / o.knot_s).round().max(1.0) as usize,
        };
        let prior = heading_prior(dr, &kn, o);
        let gps_xy: Vec<[f64; 2]> = fx.iter().map(|f| [f.east_m, f.north_m]).collect();
        let pr = Problem::new(dr, fx, v, kn, prior, o.lever_arm_m);
        let mut beta0 = vec![0.0; 4 + kn.m + 1];
        beta0[2] = 1.0;
        let track0 = predict(&pr.p, &kn, &beta0, [0.0; 2]);
        let beta = start(&pr, &gps_xy, &track0).unwrap();
        (pr, beta)
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * a.abs().max(b.abs()).max(1.0)
    }

    #[test]
    fn one_linearisation_same_steps_and_reml_criteria() {
        let noises = [
            (0.0, 1.0),
            (0.1, 1.0),
            (0.5, 8.0),
            (0.85, 60.0),
            (0.998, 240.0),
            (0.3, 0.5),
        ];
        for (spec, knot_s, density) in [
            (
                Spec {
                    dur: 900.0,
                    ..Spec::default()
                },
                60.0,
                Some(4.5e-4),
            ),
            (
                Spec {
                    seed: 2,
                    dur: 700.0,
                    rate_hz: 10.0,
                    dropout: 0.05,
                    lever: [0.3, -0.1],
                    varying_cov: true,
                    ..Spec::default()
                },
                20.0,
                None,
            ),
            (
                Spec {
                    seed: 3,
                    dur: 900.0,
                    rate_hz: 1.0,
                    gm: (0.0, 1.0),
                    ..Spec::default()
                },
                60.0,
                None,
            ),
        ] {
            let (dr, fixes) = session(&spec);
            let o = options(&spec, knot_s, density);
            let (pr, beta) = problem(&dr, &fixes, &o);
            let seq = super::super::reml(&pr, &beta, &noises, 0.9);
            for (nz, s) in noises.iter().zip(&seq) {
                let d = reml(&pr, &beta, *nz, 0.9);
                assert!(
                    close(*s, d, 1e-10),
                    "REML at {nz:?}: sequential {s} dense {d}"
                );
            }
            for nz in [noises[0], noises[3], noises[4]] {
                let a = gauss_newton_sequential(&pr, beta.clone(), nz, 0.9).unwrap();
                let b = gauss_newton(&pr, beta.clone(), nz, 0.9).unwrap();
                for (x, y) in a.beta.iter().zip(&b.beta) {
                    assert!(close(*x, *y, 1e-9), "{nz:?}: {x} vs {y}");
                }
                assert!(close(a.sigma2, b.sigma2, 1e-9), "{} {}", a.sigma2, b.sigma2);
                assert!(close(a.var_es_unit, b.var_es_unit, 1e-8));
            }
        }
    }

    /// The sessions of the whole-fit comparison: (session, knot spacing, random-walk density).
    fn cases() -> Vec<(Spec, f64, Option<f64>)> {
        vec![
            (Spec::default(), 60.0, Some(4.5e-4)),
            (
                Spec {
                    seed: 4,
                    gm: (0.0, 1.0),
                    white: 1.0,
                    ..Spec::default()
                },
                60.0,
                Some(4.5e-4),
            ),
            (
                Spec {
                    seed: 5,
                    rate_hz: 10.0,
                    dropout: 0.02,
                    lever: [0.3, 0.0],
                    ..Spec::default()
                },
                60.0,
                Some(4.5e-4),
            ),
            (
                Spec {
                    seed: 6,
                    rate_hz: 1.0,
                    gm: (1.0, 20.0),
                    varying_cov: true,
                    ..Spec::default()
                },
                60.0,
                Some(4.5e-4),
            ),
            (
                Spec {
                    seed: 7,
                    dur: 1200.0,
                    white: 0.3,
                    gm: (1.2, 120.0),
                    dropout: 0.05,
                    ..Spec::default()
                },
                20.0,
                None,
            ),
            (
                Spec {
                    seed: 8,
                    outliers: true,
                    ..Spec::default()
                },
                60.0,
                Some(4.5e-4),
            ),
        ]
    }

    #[test]
    fn fit_equals_the_dense_fit_on_half_hour_sessions() {
        for (spec, knot_s, density) in cases() {
            let (dr, fixes) = session(&spec);
            let o = options(&spec, knot_s, density);
            let a = fit_with(&dr, &fixes, &o, Solver::Sequential).unwrap();
            let b = fit_with(&dr, &fixes, &o, Solver::Dense).unwrap();
            let what = format!("seed {}: {:?} vs {:?}", spec.seed, a.e_s, b.e_s);
            assert!((a.e_s.estimate - b.e_s.estimate).abs() < 1e-6, "{what}");
            assert!(
                (a.e_s.sd - b.e_s.sd).abs() < 1e-6 * b.e_s.sd.max(1e-3),
                "{what}"
            );
            assert_eq!(
                a.noise.correlation_time_s, b.noise.correlation_time_s,
                "{what}"
            );
            assert!(
                close(a.noise.correlated_sd_m, b.noise.correlated_sd_m, 1e-6),
                "{what}"
            );
            assert!(
                close(a.noise.white_sd_m, b.noise.white_sd_m, 1e-6),
                "{what}"
            );
            assert!(
                (a.heading_drift_radps - b.heading_drift_radps).abs() < 1e-9,
                "{what}"
            );
            for (x, y) in a.knots_rad.iter().zip(&b.knots_rad) {
                assert!((x - y).abs() < 1e-6, "{what}: knots {x} vs {y}");
            }
            assert_eq!(
                (a.fixes_used, a.fixes_rejected),
                (b.fixes_used, b.fixes_rejected)
            );
            assert_eq!(a.fixes_rejected > 0, spec.outliers, "{what}");
            assert!((a.residual_rms_m - b.residual_rms_m).abs() < 1e-9);
            assert!((a.beyond_1_96 - b.beyond_1_96).abs() <= 1.0 / a.fixes_used as f64);
            eprintln!("{what}: noise {:?}", a.noise);
        }
    }
}
