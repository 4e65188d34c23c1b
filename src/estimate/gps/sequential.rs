//! The GLS normal equations of the GPS fit, whitened and solved fix by fix in time order
//! (docs/gps.md, "Solution in linear time").
//!
//! The white + Gauss–Markov error of each axis is whitened by its scalar Kalman filter, run
//! over every column of the Jacobian and the residual at once (same gains). Instead of the
//! dense Jacobian, a [`Sweep`] holds the information (normal matrix Λ, vector η, r̃ᵀr̃) of a
//! handful of *active* variables and eliminates the others as soon as no later whitened row
//! can involve them, which makes the cost linear in the fixes and the memory independent of
//! them:
//!
//! - The p₀ columns are 1 and a knot's column is constant once the track has passed it
//!   (its settled value Ḡ_m, east and north). So p₀ is replaced by P = p₀ + Σ Ḡ_m·c_m over
//!   the settled knots (a unit-triangular change of variables): a settled knot's raw column is
//!   zero from then on.
//! - A variable with zero raw columns still enters later whitened rows through the filters'
//!   predictions (its filter means decay, all by the same factor per axis). So the settled
//!   knots are *carried*: at most two linear combinations of them matter for the future (one
//!   per axis); an orthonormal rotation of the carried variables isolates the others, which
//!   are eliminated (a Schur complement step) with their pivot logged for the log-determinant
//!   and their conditional for back-substitution.
//!
//! The knots' random-walk prior rows are added when a knot becomes active. The result is
//! exactly the dense GLS (same whitened normal equations, in another basis reached by
//! transformations of determinant ±1): the solution, r̃ᵀr̃ − ηᵀΛ⁻¹η, log det of the normal
//! matrix and Σ ln S of the filters, as REML needs them.
//!
//! Pure: no I/O.

use super::Row;

/// Most active variables: P (2), E_s, the drift, the row's knots and one entering (4),
/// carried (2), one settling knot carried transiently, and a scratch position that is never
/// a variable.
const N: usize = 12;
/// The scratch position: a local slot without a variable points here (its values stay 0).
const NONE: usize = N - 1;
/// Local slots of one axis's rows: P, E_s, the row's knots, the carried variables.
const L: usize = 2 + super::ROW_KNOTS + 2;
/// Variable ids: P east, P north, E_s, the drift; knot m is `KNOT0 + m`; carried
/// combinations get ids from `KNOT0 + knots` on.
const P_IDS: [usize; 2] = [0, 1];
const ES: usize = 2;
const DRIFT: usize = 3;
pub(super) const KNOT0: usize = 4;

/// The heading prior's rows: step m (knots m, m+1) has weight `w2[m]` (in whitened units)
/// and residual −`e[m]` at the linearisation point; derivative (drift −h, c_m −1, c_m+1 +1).
pub(super) struct PriorRows<'a> {
    pub w2: &'a [f64],
    pub e: &'a [f64],
    pub h: f64,
}

/// One change of basis or elimination, for the back-substitution.
enum Event {
    /// P_a ← P_a + g_a·c (knot `c` settled).
    Shift { c: usize, g: [f64; 2] },
    /// y = T·x over the variables `x` (ids), new ids `y`.
    Rotate {
        x: [usize; 3],
        y: [usize; 3],
        t: [[f64; 3]; 3],
    },
    /// x_id = (eta − Σ coupling·x) / pivot.
    Eliminate {
        id: usize,
        pivot: f64,
        eta: f64,
        coupling: Vec<(usize, f64)>,
    },
}

/// The Kalman filter's gains of one row, cached: (φ, v, P⁻) → (S, gain, 1/√S, ln S, P⁺).
#[derive(Clone, Copy, Default)]
struct Gains {
    key: [f64; 3],
    s: f64,
    gain: f64,
    rs: f64,
    ln_s: f64,
    p_next: f64,
}

impl Gains {
    /// The gains for the prediction factor φ, relative white variance v and filter variance
    /// `pvar` (unit total variance, correlated share q).
    fn get(&mut self, phi: f64, v: f64, pvar: f64, q: f64) -> Gains {
        if self.key == [phi, v, pvar] && self.s > 0.0 {
            return *self;
        }
        let pminus = if phi == 0.0 {
            q
        } else {
            phi * phi * pvar + q * (1.0 - phi * phi)
        };
        let s = pminus + (1.0 - q) * v;
        let gain = pminus / s;
        *self = Gains {
            key: [phi, v, pvar],
            s,
            gain,
            rs: 1.0 / s.sqrt(),
            ln_s: s.ln(),
            p_next: (1.0 - gain) * pminus,
        };
        *self
    }
}

/// The information of the active variables and the filters' state, for one noise (q, τ).
pub(super) struct Sweep<'a> {
    q: f64,
    tau: f64,
    prior: &'a PriorRows<'a>,
    ids: [usize; N],
    k: usize,
    lam: [[f64; N]; N],
    eta: [f64; N],
    rr: f64,
    /// Σ ln of the eliminated pivots, Σ ln S of the filters.
    logdet_pivots: f64,
    logdet_s: f64,
    /// Per axis: the filter means of every position and of the residual, filter variance.
    mean: [[f64; N]; 2],
    mean_r: [f64; 2],
    pvar: [f64; 2],
    /// Per axis: whitened rows accumulated in local slots (+ the residual last).
    acc: [[[f64; L + 1]; L + 1]; 2],
    map: [[usize; L]; 2],
    /// Active knots `knots.0..=knots.1` (none before the first row), carried ids.
    knots: Option<(usize, usize)>,
    carried: Vec<usize>,
    /// All knots; ids of new variables from here on.
    knots_total: usize,
    next_id: usize,
    rows: usize,
    prev_t: f64,
    dt_phi: (f64, f64),
    gains: Gains,
    log: Option<Vec<Event>>,
    failed: bool,
}

/// The solution of a finished sweep.
pub(super) struct Solution {
    /// r̃ᵀr̃ − ηᵀΛ⁻¹η (data and prior rows), the number of data rows.
    pub rss: f64,
    pub rows: usize,
    /// log det of the normal matrix, Σ ln S over both axes' filters.
    pub logdet_a: f64,
    pub logdet_s: f64,
    /// Λ⁻¹ of E_s (unit scale).
    pub var_es: f64,
    /// The step of every parameter (p₀x, p₀y, E_s, drift, knots), when logged.
    pub step: Option<Vec<f64>>,
}

impl<'a> Sweep<'a> {
    /// An empty sweep for noise (q, τ) over `knots` knots; `log`: keep what the
    /// back-substitution needs (the full step), else only the REML terms.
    pub fn new((q, tau): (f64, f64), knots: usize, prior: &'a PriorRows<'a>, log: bool) -> Self {
        let mut ids = [usize::MAX; N];
        ids[..4].copy_from_slice(&[P_IDS[0], P_IDS[1], ES, DRIFT]);
        let mut s = Sweep {
            q,
            tau,
            prior,
            ids,
            k: 4,
            lam: [[0.0; N]; N],
            eta: [0.0; N],
            rr: 0.0,
            logdet_pivots: 0.0,
            logdet_s: 0.0,
            mean: [[0.0; N]; 2],
            mean_r: [0.0; 2],
            pvar: [q; 2],
            acc: [[[0.0; L + 1]; L + 1]; 2],
            map: [[NONE; L]; 2],
            knots: None,
            carried: Vec::with_capacity(3),
            knots_total: knots,
            next_id: KNOT0 + knots,
            rows: 0,
            prev_t: f64::NAN,
            dt_phi: (f64::NAN, 0.0),
            gains: Gains::default(),
            log: log.then(Vec::new),
            failed: false,
        };
        s.remap(0);
        s
    }

    fn pos(&self, id: usize) -> usize {
        self.ids[..self.k]
            .iter()
            .position(|&i| i == id)
            .unwrap_or(NONE)
    }

    /// The local slots of both axes for rows whose knots start at `lo`.
    fn remap(&mut self, lo: usize) {
        for (a, &pid) in P_IDS.iter().enumerate() {
            let mut m = [NONE; L];
            m[0] = self.pos(pid);
            m[1] = self.pos(ES);
            for i in 0..super::ROW_KNOTS {
                m[2 + i] = self.pos(KNOT0 + lo + i);
            }
            for (i, &c) in self.carried.iter().take(2).enumerate() {
                m[2 + super::ROW_KNOTS + i] = self.pos(c);
            }
            self.map[a] = m;
        }
    }

    /// Adds one fix's rows: `row` (the model linearised), residuals `r`, the fix's time and
    /// relative white variances; `settled(m)`: knot m's column once settled.
    pub fn add_fix(
        &mut self,
        row: &Row,
        r: [f64; 2],
        t: f64,
        v: [f64; 2],
        settled: impl Fn(usize) -> [f64; 2],
    ) {
        if self.failed {
            return;
        }
        if self.knots != Some((row.lo, row.hi)) {
            self.flush();
            self.update_knots(row, &settled);
            self.remap(row.lo);
        }
        let phi = self.phi(t);
        for (a, &va) in v.iter().enumerate() {
            let g = self.gains.get(phi, va, self.pvar[a], self.q);
            self.pvar[a] = g.p_next;
            self.logdet_s += g.ln_s;
            let mut x = [0.0; L];
            x[0] = 1.0;
            x[1] = row.d[a];
            for i in 0..super::ROW_KNOTS {
                x[2 + i] = row.k[i][a];
            }
            self.whiten_row(a, &x, r[a], (phi, g));
        }
        self.rows += 2;
    }

    /// φ = exp(−Δt/τ) to the previous fix (0 at the first, or without a correlated part);
    /// the previous φ again when Δt is the previous Δt to 1e-9.
    fn phi(&mut self, t: f64) -> f64 {
        let dt = t - self.prev_t;
        self.prev_t = t;
        if self.rows == 0 || self.q == 0.0 {
            return 0.0;
        }
        let (dt0, phi0) = self.dt_phi;
        if (dt - dt0).abs() <= 1e-9 * dt0.abs() {
            return phi0;
        }
        let phi = (-dt.max(0.0) / self.tau).exp();
        self.dt_phi = (dt, phi);
        phi
    }

    /// Whitens one axis's row (raw local columns `x`, residual `r`) with its filter and adds
    /// it to the axis's accumulator.
    fn whiten_row(&mut self, a: usize, x: &[f64; L], r: f64, (phi, g): (f64, Gains)) {
        let map = self.map[a];
        let mean = &mut self.mean[a];
        let mut w = [0.0; L + 1];
        for i in 0..L {
            let mm = phi * mean[map[i]];
            let nu = x[i] - mm;
            w[i] = nu * g.rs;
            mean[map[i]] = mm + g.gain * nu;
        }
        mean[NONE] = 0.0;
        let mm = phi * self.mean_r[a];
        let nu = r - mm;
        w[L] = nu * g.rs;
        self.mean_r[a] = mm + g.gain * nu;
        let acc = &mut self.acc[a];
        for (ai, wi) in acc.iter_mut().zip(w) {
            for (aij, wj) in ai.iter_mut().zip(w) {
                *aij += wi * wj;
            }
        }
    }

    /// Moves the axes' accumulators into Λ, η, r̃ᵀr̃.
    fn flush(&mut self) {
        for a in 0..2 {
            let map = self.map[a];
            let acc = &mut self.acc[a];
            for i in 0..L {
                if map[i] == NONE {
                    continue;
                }
                for j in 0..L {
                    if map[j] != NONE {
                        self.lam[map[i]][map[j]] += acc[i][j];
                    }
                }
                self.eta[map[i]] += acc[i][L];
            }
            self.rr += acc[L][L];
            *acc = [[0.0; L + 1]; L + 1];
        }
    }

    /// The knots entering (with their prior rows) and settling at `row`: a knot settles once
    /// the next one (its prior row's partner) is in, so few are active even after a gap.
    fn update_knots(&mut self, row: &Row, settled: &impl Fn(usize) -> [f64; 2]) {
        let (mut lo, hi0) = match self.knots {
            Some((lo, hi)) => (lo, hi + 1),
            None => (0, 0),
        };
        for m in hi0..=row.hi {
            self.add_variable(KNOT0 + m);
            if m > 0 {
                self.prior_row(m - 1);
            }
            while lo < row.lo && lo < m {
                self.settle(lo, settled(lo));
                lo += 1;
            }
        }
        while lo < row.lo {
            self.settle(lo, settled(lo));
            lo += 1;
        }
        self.knots = Some((row.lo, row.hi));
    }

    /// The knots after the last row's (no fix reaches them: only their prior rows), each
    /// eliminated once its successor's prior row is in.
    fn trailing_knots(&mut self) {
        let Some((_, hi)) = self.knots else {
            return;
        };
        for m in hi + 1..self.knots_total {
            self.add_variable(KNOT0 + m);
            self.prior_row(m - 1);
            if m > hi + 1 {
                let p = self.pos(KNOT0 + m - 1);
                self.eliminate(p);
            }
        }
    }

    fn add_variable(&mut self, id: usize) {
        let p = self.k;
        assert!(p < NONE, "more active GPS-fit variables than planned");
        self.ids[p] = id;
        self.k += 1;
    }

    /// The prior row of the heading correction's step m (knots m, m+1, both active).
    fn prior_row(&mut self, m: usize) {
        let pr = self.prior;
        let w2 = pr.w2[m];
        let idx = [
            self.pos(DRIFT),
            self.pos(KNOT0 + m),
            self.pos(KNOT0 + m + 1),
        ];
        let g = [-pr.h, -1.0, 1.0];
        let e = pr.e[m];
        for (u, gu) in idx.iter().zip(g) {
            for (v, gv) in idx.iter().zip(g) {
                self.lam[*u][*v] += w2 * gu * gv;
            }
            self.eta[*u] -= w2 * gu * e;
        }
        self.rr += w2 * e * e;
    }

    /// Knot m settles with columns `g` (east, north): P ← P + g·c_m, so that its raw columns
    /// are zero from now on; it is carried, and three carried variables are reduced to two.
    fn settle(&mut self, m: usize, g: [f64; 2]) {
        let c = self.pos(KNOT0 + m);
        for (a, &pid) in P_IDS.iter().enumerate() {
            let p = self.pos(pid);
            // Column and row c −= g_a·(column and row P_a); η and the means likewise.
            for i in 0..self.k {
                self.lam[i][c] -= g[a] * self.lam[i][p];
            }
            for j in 0..self.k {
                self.lam[c][j] -= g[a] * self.lam[p][j];
            }
            self.eta[c] -= g[a] * self.eta[p];
            for mean in &mut self.mean {
                mean[c] -= g[a] * mean[p];
            }
        }
        if let Some(log) = &mut self.log {
            log.push(Event::Shift { c: KNOT0 + m, g });
        }
        self.carried.push(KNOT0 + m);
        if self.carried.len() == 3 {
            self.reduce_carried();
        }
    }

    /// Rotates the three carried variables so that the two filters' means involve only the
    /// first two, and eliminates the third.
    fn reduce_carried(&mut self) {
        let x: [usize; 3] = [self.carried[0], self.carried[1], self.carried[2]];
        let pos = x.map(|id| self.pos(id));
        let a = pos.map(|p| self.mean[0][p]);
        let b = pos.map(|p| self.mean[1][p]);
        let t = orthonormal_completion(a, b);
        let y = [self.next_id, self.next_id + 1, self.next_id + 2];
        self.next_id += 3;
        self.rotate(pos, &t);
        for (p, id) in pos.iter().zip(y) {
            self.ids[*p] = id;
        }
        for mean in &mut self.mean {
            mean[pos[2]] = 0.0;
        }
        if let Some(log) = &mut self.log {
            log.push(Event::Rotate { x, y, t });
        }
        self.carried = vec![y[0], y[1]];
        self.eliminate(pos[2]);
    }

    /// y = T·x over the positions `pos`: Λ ← TΛTᵀ there, η ← Tη, the means ← T·mean.
    fn rotate(&mut self, pos: [usize; 3], t: &[[f64; 3]; 3]) {
        let k = self.k;
        // Columns: Λ ← ΛTᵀ on pos; then rows: Λ ← TΛ.
        for row in self.lam.iter_mut().take(k) {
            let old = pos.map(|p| row[p]);
            for (r, tr) in t.iter().enumerate() {
                row[pos[r]] = (0..3).map(|d| tr[d] * old[d]).sum();
            }
        }
        let old = pos.map(|p| self.lam[p]);
        for (r, tr) in t.iter().enumerate() {
            for (j, x) in self.lam[pos[r]].iter_mut().enumerate().take(k) {
                *x = (0..3).map(|d| tr[d] * old[d][j]).sum();
            }
        }
        let rot = |v: &mut [f64; N]| {
            let old = pos.map(|p| v[p]);
            for (r, tr) in t.iter().enumerate() {
                v[pos[r]] = (0..3).map(|d| tr[d] * old[d]).sum();
            }
        };
        rot(&mut self.eta);
        for mean in &mut self.mean {
            rot(mean);
        }
    }

    /// Eliminates the variable at position p (no later row involves it): Schur complement,
    /// its pivot into the log-determinant, its conditional into the log.
    fn eliminate(&mut self, p: usize) {
        let k = self.k;
        let pivot = self.lam[p][p];
        if !(pivot.is_finite() && pivot > 0.0) {
            self.failed = true;
            return;
        }
        let col: Vec<f64> = (0..k).map(|i| self.lam[i][p]).collect();
        let eta_p = self.eta[p];
        for (i, ci) in col.iter().enumerate() {
            for (lij, cj) in self.lam[i].iter_mut().zip(&col) {
                *lij -= ci * cj / pivot;
            }
            self.eta[i] -= ci * eta_p / pivot;
        }
        self.rr -= eta_p * eta_p / pivot;
        self.logdet_pivots += pivot.ln();
        if let Some(log) = &mut self.log {
            let coupling = (0..k)
                .filter(|&i| i != p)
                .map(|i| (self.ids[i], col[i]))
                .collect();
            log.push(Event::Eliminate {
                id: self.ids[p],
                pivot,
                eta: eta_p,
                coupling,
            });
        }
        self.remove_position(p);
    }

    /// Moves the last active position into p.
    fn remove_position(&mut self, p: usize) {
        let last = self.k - 1;
        if p != last {
            self.ids[p] = self.ids[last];
            self.lam.swap(p, last);
            for row in &mut self.lam {
                row.swap(p, last);
            }
            self.eta.swap(p, last);
            for mean in &mut self.mean {
                mean.swap(p, last);
            }
        }
        self.ids[last] = usize::MAX;
        self.lam[last] = [0.0; N];
        for row in &mut self.lam {
            row[last] = 0.0;
        }
        self.eta[last] = 0.0;
        for mean in &mut self.mean {
            mean[last] = 0.0;
        }
        self.k -= 1;
    }

    /// The solution: the remaining variables by Cholesky, then (when logged) every
    /// eliminated one back. None when the normal matrix is not positive definite.
    pub fn solve(mut self, params: usize) -> Option<Solution> {
        self.flush();
        self.trailing_knots();
        if self.failed {
            return None;
        }
        let k = self.k;
        let a = nalgebra::DMatrix::from_fn(k, k, |i, j| self.lam[i][j]);
        let chol = a.cholesky()?;
        let eta = nalgebra::DVector::from_fn(k, |i, _| self.eta[i]);
        let x = chol.solve(&eta);
        let logdet_final: f64 = 2.0 * chol.l().diagonal().iter().map(|d| d.ln()).sum::<f64>();
        let p_es = self.pos(ES);
        let mut unit = nalgebra::DVector::zeros(k);
        unit[p_es] = 1.0;
        let var_es = chol.solve(&unit)[p_es];
        let step = self.log.take().map(|log| {
            let mut vals = vec![0.0; self.next_id];
            for i in 0..k {
                vals[self.ids[i]] = x[i];
            }
            back_substitute(&log, &mut vals);
            vals.truncate(params);
            vals
        });
        Some(Solution {
            rss: self.rr - eta.dot(&x),
            rows: self.rows,
            logdet_a: self.logdet_pivots + logdet_final,
            logdet_s: self.logdet_s,
            var_es,
            step,
        })
    }
}

/// The eliminated variables from the later ones, and the original basis, in reverse order.
fn back_substitute(log: &[Event], vals: &mut [f64]) {
    for e in log.iter().rev() {
        match e {
            Event::Eliminate {
                id,
                pivot,
                eta,
                coupling,
            } => {
                let s: f64 = coupling.iter().map(|(i, c)| c * vals[*i]).sum();
                vals[*id] = (eta - s) / pivot;
            }
            Event::Rotate { x, y, t } => {
                for (d, xd) in x.iter().enumerate() {
                    vals[*xd] = (0..3).map(|r| t[r][d] * vals[y[r]]).sum();
                }
            }
            Event::Shift { c, g } => {
                for (a, &pid) in P_IDS.iter().enumerate() {
                    vals[pid] -= g[a] * vals[*c];
                }
            }
        }
    }
}

/// An orthonormal basis (rows) of R³ whose first two vectors span a and b (the third is
/// orthogonal to both; when they span less, the basis is completed by unit vectors).
fn orthonormal_completion(a: [f64; 3], b: [f64; 3]) -> [[f64; 3]; 3] {
    let dot = |u: &[f64; 3], v: &[f64; 3]| u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
    let mut basis: Vec<[f64; 3]> = Vec::with_capacity(3);
    let units = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for (cand, tol) in [(a, 1e-12), (b, 1e-12)]
        .into_iter()
        .chain(units.into_iter().map(|u| (u, 0.1)))
    {
        let norm0 = dot(&cand, &cand).sqrt();
        if basis.len() == 3 || norm0 == 0.0 || !norm0.is_finite() {
            continue;
        }
        let mut v = cand;
        for u in &basis {
            let c = dot(&v, u);
            for d in 0..3 {
                v[d] -= c * u[d];
            }
        }
        let norm = dot(&v, &v).sqrt();
        if norm > tol * norm0 {
            basis.push(v.map(|x| x / norm));
        }
    }
    [basis[0], basis[1], basis[2]]
}
