//! Levenberg–Marquardt on the QR factors of the (whitened) Jacobian.
//!
//! Minimises S(x) = |r(x)|^2 by the trust-region form of Levenberg–Marquardt of Moré (1978,
//! "The Levenberg–Marquardt algorithm: implementation and theory", the method of MINPACK's
//! `lmder`). Each iteration factors J = Q R once (Householder QR, never the normal
//! equations); a trial step solves the damped subproblem
//!
//! ```text
//!     min_p | [ R        ] p + [ Q^T r ] |
//!           | [ sqrt(l) D]     [   0   ] |
//! ```
//!
//! by a second, small (2n x n) QR (MINPACK's `qrsolv` idea). D holds the running maximum
//! of the Jacobian's column norms, so the method is invariant to the scaling of the
//! parameters.
//!
//! Damping and trust region: the damping l is not adapted by a fixed rule but chosen for a
//! trust radius Delta, as in MINPACK's `lmpar`: l = 0 if the Gauss–Newton step satisfies
//! |D p| <= 1.1 Delta, otherwise the l for which |D p(l)| is within 10% of Delta, found by
//! at most 10 safeguarded Newton iterations on the secular equation. Delta follows the gain
//! ratio rho (actual over predicted reduction of S): rho <= 1/4 shrinks it by 1/2 (or by an
//! interpolated factor in [1/10, 1/2] when S grew), rho >= 3/4, or a Gauss–Newton step with
//! rho > 1/4, sets it to 2 |D p|; a step is accepted when rho >= 1e-4. Residuals that are
//! undefined at a trial point (`residuals` returns false, or non-finite values) reject the
//! step and shrink Delta tenfold. The first radius is |D x0| (the first step changes the
//! scaled parameters by at most their own size; MINPACK's default of 100 |D x0| lets far
//! starts jump onto asymptotes, e.g. NIST's BoxBOD from its first start); from x0 = 0 it is
//! the length of the step damped by `initial_damping`.
//!
//! Gauss–Newton refinement: near the minimum the relative changes of S reach rounding level
//! (often around 1e-16 to 1e-10 relative, depending on how much the residuals cancel), the
//! gain ratio becomes noise and the damped iteration stalls with the parameters still far
//! from their attainable accuracy (typically 6-8 digits in the NIST StRD problems). The
//! Gauss–Newton step, computed from J and r alone, stays accurate. So before returning
//! `Gradient`, `Cost` or `NoFurtherReduction` the iterate is refined by at most 30
//! undamped Gauss–Newton steps, each taken only while its predicted relative reduction of
//! S is below 1e-10 (the cost cannot judge it), it is at most 0.9 times the previous step
//! (scaled; the first is compared with the last accepted step), and S stays within 1e-10
//! (relative) of its value when the refinement began. Each step costs a Jacobian evaluation
//! and counts as an iteration. If a refinement step passes the `xtol` test, the
//! termination is `Step`.
//!
//! Stopping rules (checked in this order, see [`Termination`]):
//! - `ZeroResidual`: |r| <= `zero_residual` (absolute), or r = 0;
//! - `Gradient`: max_j |(J^T r)_j| / (|r| |J_j|) <= `gtol` (cosine of the angle between r
//!   and each column of J, MINPACK's test);
//! - `Cost`: after a trial step, both actual and predicted relative reductions of S are
//!   <= `ftol` (and rho <= 2);
//! - `Step`: after an accepted step, |D p| <= `xtol` (|D x| + `xtol`);
//! - `NoFurtherReduction`: the cost can no longer tell steps apart: a Gauss–Newton step
//!   with a predicted relative reduction below 1e-10 was rejected, or actual and predicted
//!   relative reductions fell below machine precision, or Delta shrank below machine
//!   precision times |D x| (MINPACK info 6/7): a minimum to rounding;
//! - `MaxIterations` (more than `max_iterations` Jacobian evaluations would be needed) and
//!   `NonFinite` (residuals at the start point, or a Jacobian, not finite) are failures
//!   (not converged).
//!
//! [`Termination::converged`] means that one of these tests passed: a stationary point of S
//! to rounding. On an asymptote where the residuals stop depending on some parameter (e.g.
//! b1 exp(-b2 x) with b2 -> infinity) the tests pass as well; such a "minimum" shows as a
//! singular or huge covariance, which is worth checking before trusting the estimate.

use nalgebra::{DMatrix, DVector};

/// A nonlinear least-squares problem: residuals r(x) (length m) and Jacobian dr/dx (m x n).
pub trait LeastSquares {
    /// Number of residuals m.
    fn num_residuals(&self) -> usize;
    /// Number of parameters n.
    fn num_params(&self) -> usize;
    /// Writes r(x) into `r`; returns false where r is undefined at x (out of domain,
    /// non-finite), so that the step is rejected.
    fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) -> bool;
    /// Writes dr/dx at x into `j` (m x n).
    fn jacobian(&self, x: &DVector<f64>, j: &mut DMatrix<f64>);
    /// Optionally, the triangular factor R (n x n) of J = Q R at x and the first n entries
    /// of Q^T r, where `r` holds r(x), computed without forming J (for example block by
    /// block). When it returns `Some`, [`levenberg_marquardt`] never asks for the full
    /// Jacobian, so its memory stays O(n^2) however many residuals there are.
    fn r_factor(&self, _x: &DVector<f64>, _r: &DVector<f64>) -> Option<(DMatrix<f64>, DVector<f64>)> {
        None
    }
    /// As [`Self::residuals`], at a trial point whose step passes the `xtol` test: if it is
    /// accepted, the run ends there, so a problem may also form what is wanted at the
    /// estimate afterwards (the same residuals either way).
    fn final_residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) -> bool {
        self.residuals(x, r)
    }
}

/// The `xtol` test of a step of scaled length `pnorm` to a point of scaled norm `xnorm`:
/// |D p| <= xtol (|D x| + xtol).
fn passes_xtol(pnorm: f64, xnorm: f64, opts: &LmOptions) -> bool {
    pnorm <= opts.xtol * (xnorm + opts.xtol)
}

/// The evaluation of a trial point `x` reached by a step of scaled length `pnorm`: the
/// final one ([`LeastSquares::final_residuals`]) when the step passes the `xtol` test.
fn trial_residuals<P: LeastSquares + ?Sized>(
    problem: &P,
    x: &DVector<f64>,
    diag: &DVector<f64>,
    pnorm: f64,
    opts: &LmOptions,
    r: &mut DVector<f64>,
) -> bool {
    if passes_xtol(pnorm, x.component_mul(diag).norm(), opts) {
        problem.final_residuals(x, r)
    } else {
        problem.residuals(x, r)
    }
}

/// Tolerances and limits of [`levenberg_marquardt`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LmOptions {
    /// Relative reduction of the cost below which the iteration stops.
    pub ftol: f64,
    /// Relative scaled step length below which the iteration stops.
    pub xtol: f64,
    /// Gradient cosine below which the iteration stops.
    pub gtol: f64,
    /// Absolute residual norm counted as an exact fit.
    pub zero_residual: f64,
    /// Maximum number of Jacobian evaluations (outer iterations, including the
    /// Gauss–Newton refinement steps).
    pub max_iterations: usize,
    /// Initial damping, relative to the scaled Gauss–Newton curvature (which is 1): the
    /// first guess of the damping for the trust radius, and, when |D x0| = 0 (x0 = 0), the
    /// damping of the step whose length is the first trust radius.
    pub initial_damping: f64,
}

impl Default for LmOptions {
    fn default() -> Self {
        LmOptions {
            ftol: 1e-15,
            xtol: 1e-12,
            gtol: 1e-14,
            zero_residual: 1e-300,
            max_iterations: 200,
            initial_damping: 1e-3,
        }
    }
}

/// Why the iteration stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Termination {
    /// The residual is zero to `zero_residual`.
    ZeroResidual,
    /// The gradient test passed.
    Gradient,
    /// The relative cost reduction test passed.
    Cost,
    /// The relative step test passed.
    Step,
    /// No step could reduce the cost any more: a minimum to rounding.
    NoFurtherReduction,
    /// The iteration limit was reached first.
    MaxIterations,
    /// The residuals at the start point, or a Jacobian, are not finite.
    NonFinite,
}

impl Termination {
    /// True for the terminations that mean a (local) minimum was reached.
    pub fn converged(self) -> bool {
        !matches!(self, Termination::MaxIterations | Termination::NonFinite)
    }
    /// A short human-readable description.
    pub fn describe(self) -> &'static str {
        match self {
            Termination::ZeroResidual => "residual is zero",
            Termination::Gradient => "gradient orthogonal to the Jacobian's columns (gtol)",
            Termination::Cost => "relative reduction of the cost below ftol",
            Termination::Step => "relative step below xtol",
            Termination::NoFurtherReduction => "no further reduction possible (minimum to rounding)",
            Termination::MaxIterations => "iteration limit reached",
            Termination::NonFinite => "residuals at the start point, or a Jacobian, not finite",
        }
    }
}

/// Outcome of [`levenberg_marquardt`].
#[derive(Debug, Clone)]
pub struct LmReport {
    /// Final parameters.
    pub x: DVector<f64>,
    /// Residuals at `x`.
    pub residuals: DVector<f64>,
    /// Residual sum of squares |r(x)|^2.
    pub cost: f64,
    /// Jacobian evaluations (outer iterations).
    pub iterations: usize,
    /// Residual evaluations.
    pub evaluations: usize,
    /// Why the iteration stopped.
    pub termination: Termination,
    /// Residual sum of squares at the start and after each accepted step.
    pub history: Vec<f64>,
}

impl LmReport {
    /// Whether the iteration reached a minimum.
    pub fn converged(&self) -> bool {
        self.termination.converged()
    }
}

/// Solution of the damped subproblem min |R p + qtr|^2 + par |D p|^2 for one `par`.
struct DampedStep {
    /// The step p.
    p: DVector<f64>,
    /// Upper-triangular S with S^T S = R^T R + par D^2 (S = R when par = 0).
    s: DMatrix<f64>,
}

/// Solves the damped subproblem from the R factor by a QR of the stacked (2n x n) matrix
/// [R; sqrt(par) D] (MINPACK's `qrsolv` idea, with Householder reflections); `par = 0` is
/// the Gauss–Newton step R p = -qtr. None when the system is singular or the step is not
/// finite.
fn damped_step(r: &DMatrix<f64>, qtr: &DVector<f64>, diag: &DVector<f64>, par: f64) -> Option<DampedStep> {
    let n = r.ncols();
    if par == 0.0 {
        let mut p = -qtr;
        if !r.solve_upper_triangular_mut(&mut p) || !p.iter().all(|v| v.is_finite()) {
            return None;
        }
        return Some(DampedStep { p, s: r.clone() });
    }
    let mut a = DMatrix::<f64>::zeros(2 * n, n);
    a.view_mut((0, 0), (n, n)).copy_from(r);
    let sp = par.sqrt();
    for j in 0..n {
        a[(n + j, j)] = sp * diag[j];
    }
    let mut rhs = DVector::<f64>::zeros(2 * n);
    rhs.rows_mut(0, n).copy_from(&(-qtr));
    let qr = a.qr();
    qr.q_tr_mul(&mut rhs);
    let s = qr.r();
    let mut p = rhs.rows(0, n).into_owned();
    if !s.solve_upper_triangular_mut(&mut p) || !p.iter().all(|v| v.is_finite()) {
        return None;
    }
    Some(DampedStep { p, s })
}

/// Newton correction of the damping for the secular equation |D p(par)| = delta (Moré
/// 1978, section 5): with q = D^2 p / |D p| and S^T w = q, the correction is
/// (|D p| - delta) / (delta |w|^2).
fn par_correction(step: &DampedStep, diag: &DVector<f64>, dxnorm: f64, delta: f64) -> Option<f64> {
    let mut w = step.p.component_mul(diag).component_mul(diag) / dxnorm;
    if !step.s.tr_solve_upper_triangular_mut(&mut w) {
        return None;
    }
    let wn = w.norm_squared();
    let c = (dxnorm - delta) / (delta * wn);
    c.is_finite().then_some(c)
}

/// The Levenberg–Marquardt parameter for the trust radius `delta` (Moré's `lmpar`): returns
/// par >= 0 and the step p(par) such that either par = 0 and |D p| <= 1.1 delta (the
/// Gauss–Newton step fits), or |D p| is within 10% of delta (at most 10 safeguarded Newton
/// iterations on the secular equation, bracketed by [parl, paru]). `par0` is the previous
/// value, the first guess.
fn lm_parameter(r: &DMatrix<f64>, qtr: &DVector<f64>, diag: &DVector<f64>, delta: f64, par0: f64) -> Option<(f64, DampedStep)> {
    let dwarf = f64::MIN_POSITIVE;
    // Gauss–Newton step, if R is nonsingular.
    let gn = damped_step(r, qtr, diag, 0.0);
    let mut parl = 0.0;
    let mut gn_dxnorm = None;
    if let Some(step) = gn {
        let dxnorm = step.p.component_mul(diag).norm();
        let fp = dxnorm - delta;
        if fp <= 0.1 * delta {
            return Some((0.0, step));
        }
        // Lower bound from the Newton step at par = 0 (the secular function is convex).
        if let Some(c) = par_correction(&step, diag, dxnorm, delta) {
            parl = c.max(0.0);
        }
        gn_dxnorm = Some(dxnorm);
    }
    // Upper bound |D^-1 J^T r| / delta.
    let g = r.tr_mul(qtr);
    let gnorm = g.component_div(diag).norm();
    let mut paru = gnorm / delta;
    if paru == 0.0 || !paru.is_finite() {
        paru = dwarf / delta.min(0.1);
    }
    let mut par = par0.max(parl).min(paru);
    if par == 0.0 {
        par = match gn_dxnorm {
            Some(dxnorm) => gnorm / dxnorm,
            None => 0.0,
        };
    }
    let mut best: Option<(f64, DampedStep)> = None;
    let mut fp_prev = f64::NAN;
    for iter in 1..=10 {
        if par == 0.0 || !par.is_finite() {
            par = dwarf.max(0.001 * paru);
        }
        let Some(step) = damped_step(r, qtr, diag, par) else {
            // Singular even with damping (an all-zero R and tiny par): raise par.
            parl = parl.max(par);
            par = (10.0 * par).max(0.001 * paru);
            continue;
        };
        let dxnorm = step.p.component_mul(diag).norm();
        let fp = dxnorm - delta;
        let done = fp.abs() <= 0.1 * delta || (parl == 0.0 && fp <= fp_prev && fp_prev < 0.0) || iter == 10 || dxnorm == 0.0;
        if done {
            return Some((par, step));
        }
        let corr = par_correction(&step, diag, dxnorm, delta);
        if fp > 0.0 {
            parl = parl.max(par);
        } else if fp < 0.0 {
            paru = paru.min(par);
        }
        fp_prev = fp;
        best = Some((par, step));
        par = match corr {
            Some(c) => parl.max(par + c),
            None => 0.5 * (parl + paru),
        };
    }
    best
}

/// Initial trust radius relative to |D x0| (MINPACK's `factor`, which defaults to 100
/// there; 1 keeps the first steps from far starts shorter, see the module documentation).
const FACTOR: f64 = 1.0;

/// Accepted steps need a gain ratio (actual / predicted reduction) of at least this.
const ACCEPT_RATIO: f64 = 1e-4;

/// Gauss–Newton refinement steps taken at most after the cost has stopped decreasing.
const REFINE_STEPS: usize = 30;

/// Predicted relative cost reduction below which a Gauss–Newton step is within rounding
/// noise of the cost (so that its gain ratio means nothing).
const REFINE_PRERED: f64 = 1e-10;

/// Each refinement step must be at most this fraction of the previous step (scaled).
const REFINE_CONTRACTION: f64 = 0.9;

/// Relative cost increase (rounding noise, not a real increase) the refinement may cause in
/// total.
const REFINE_COST_TOL: f64 = 1e-10;

/// Mutable state of the iteration, shared by the main loop and the refinement.
struct State {
    x: DVector<f64>,
    r: DVector<f64>,
    cost: f64,
    iterations: usize,
    evaluations: usize,
    history: Vec<f64>,
    /// Scaled length |D p| of the last accepted step (infinite before the first).
    last_step: f64,
}

/// Jacobian at `st.x`, its column norms folded into the running maximum `diag`, and the
/// QR factors: returns (R, first n entries of Q^T r, largest gradient cosine), or None if
/// the Jacobian is not finite.
fn factor<P: LeastSquares + ?Sized>(
    problem: &P,
    st: &State,
    jac: &mut DMatrix<f64>,
    diag: &mut DVector<f64>,
) -> Option<(DMatrix<f64>, DVector<f64>, f64)> {
    let n = diag.len();
    let rnorm = st.cost.sqrt();
    if let Some((rfac, qtr)) = problem.r_factor(&st.x, &st.r) {
        // Column norms of J are those of R, and J^T r = R^T (Q^T r).
        if !rfac.iter().chain(qtr.iter()).all(|v| v.is_finite()) {
            return None;
        }
        let g = rfac.transpose() * &qtr;
        let mut gmax: f64 = 0.0;
        for j in 0..n {
            let cn = rfac.column(j).norm();
            diag[j] = diag[j].max(cn);
            if cn > 0.0 {
                gmax = gmax.max((g[j] / (cn * rnorm)).abs());
            }
        }
        for d in diag.iter_mut() {
            if *d == 0.0 {
                *d = 1.0;
            }
        }
        return Some((rfac, qtr, gmax));
    }
    if jac.nrows() != st.r.len() {
        *jac = DMatrix::zeros(st.r.len(), n);
    }
    problem.jacobian(&st.x, jac);
    if !jac.iter().all(|v| v.is_finite()) {
        return None;
    }
    let mut gmax: f64 = 0.0;
    for j in 0..n {
        let col = jac.column(j);
        let cn = col.norm();
        diag[j] = diag[j].max(cn);
        if cn > 0.0 {
            gmax = gmax.max((col.dot(&st.r) / (cn * rnorm)).abs());
        }
    }
    for d in diag.iter_mut() {
        if *d == 0.0 {
            *d = 1.0;
        }
    }
    let qr = jac.clone().qr();
    let mut qtr = st.r.clone();
    qr.q_tr_mul(&mut qtr);
    Some((qr.r(), qtr.rows(0, n).into_owned(), gmax))
}

/// Gauss–Newton refinement once the cost has stopped measurably decreasing: its relative
/// changes are then at rounding level, so the gain ratio is noise, while the Gauss–Newton
/// step, computed from J and r, is still accurate. Takes up to [`REFINE_STEPS`] undamped
/// steps, each accepted only while it is at most [`REFINE_CONTRACTION`] times the previous
/// step (scaled; the first is compared with the last accepted step of the main iteration,
/// or the trust radius `delta` if there was none) and the cost stays within
/// [`REFINE_COST_TOL`] (relative) of its value at the start of the refinement. Returns
/// true if the last step met the `xtol` test.
fn refine<P: LeastSquares + ?Sized>(
    problem: &P,
    st: &mut State,
    jac: &mut DMatrix<f64>,
    diag: &mut DVector<f64>,
    delta: f64,
    opts: &LmOptions,
    r_trial: &mut DVector<f64>,
) -> bool {
    let mut prev = if st.last_step.is_finite() { st.last_step } else { delta };
    let max_cost = st.cost * (1.0 + REFINE_COST_TOL);
    for _ in 0..REFINE_STEPS {
        if st.iterations >= opts.max_iterations || st.cost == 0.0 || st.cost.sqrt() <= opts.zero_residual {
            return false;
        }
        st.iterations += 1;
        let Some((rfac, qtr, _)) = factor(problem, st, jac, diag) else {
            return false;
        };
        let Some(step) = damped_step(&rfac, &qtr, diag, 0.0) else {
            return false;
        };
        let pnorm = step.p.component_mul(diag).norm();
        let pred = (&rfac * &step.p).norm_squared() / st.cost;
        let in_noise = pred <= REFINE_PRERED;
        if !in_noise || pnorm.is_nan() || pnorm > REFINE_CONTRACTION * prev {
            return false;
        }
        let x_trial = &st.x + &step.p;
        st.evaluations += 1;
        if !trial_residuals(problem, &x_trial, diag, pnorm, opts, r_trial) {
            return false;
        }
        let trial_cost = r_trial.norm_squared();
        if trial_cost.is_nan() || trial_cost > max_cost {
            return false;
        }
        st.x = x_trial;
        std::mem::swap(&mut st.r, r_trial);
        st.cost = trial_cost;
        st.history.push(trial_cost);
        prev = pnorm;
        let xnorm = st.x.component_mul(diag).norm();
        if passes_xtol(pnorm, xnorm, opts) {
            return true;
        }
    }
    false
}

/// Minimises |r(x)|^2 from `x0` (see the module documentation for the method and its
/// stopping rules). Never panics on bad numbers: a non-finite start is a `NonFinite`
/// termination.
pub fn levenberg_marquardt<P: LeastSquares + ?Sized>(problem: &P, x0: &DVector<f64>, opts: &LmOptions) -> LmReport {
    let m = problem.num_residuals();
    let n = problem.num_params();
    let mut r0 = DVector::<f64>::zeros(m);
    let ok = problem.residuals(x0, &mut r0);
    let cost0 = r0.norm_squared();
    let mut st = State {
        x: x0.clone(),
        r: r0,
        cost: cost0,
        iterations: 0,
        evaluations: 1,
        history: vec![cost0],
        last_step: f64::INFINITY,
    };
    let finish = |st: State, termination| LmReport {
        x: st.x,
        residuals: st.r,
        cost: st.cost,
        iterations: st.iterations,
        evaluations: st.evaluations,
        termination,
        history: st.history,
    };
    if !ok || !cost0.is_finite() || !x0.iter().all(|v| v.is_finite()) {
        return finish(st, Termination::NonFinite);
    }
    if n == 0 {
        return finish(st, Termination::Step);
    }
    let eps = f64::EPSILON;
    // Allocated on first use: problems that give `r_factor` never need it.
    let mut jac = DMatrix::<f64>::zeros(0, n);
    let mut diag = DVector::<f64>::zeros(n);
    let mut r_trial = DVector::<f64>::zeros(m);
    let mut par = opts.initial_damping.max(0.0);
    let mut delta = 0.0;
    // Converged terminations go through the Gauss–Newton refinement first.
    // The main loop's trial buffer is lent to the refinement (no third residual vector).
    let done = |mut st: State, jac: &mut DMatrix<f64>, diag: &mut DVector<f64>, delta: f64, t: Termination, r_trial: &mut DVector<f64>| {
        let t = if refine(problem, &mut st, jac, diag, delta, opts, r_trial) {
            Termination::Step
        } else {
            t
        };
        finish(st, t)
    };
    loop {
        if st.cost == 0.0 || st.cost.sqrt() <= opts.zero_residual {
            return finish(st, Termination::ZeroResidual);
        }
        if st.iterations >= opts.max_iterations {
            return finish(st, Termination::MaxIterations);
        }
        st.iterations += 1;
        let Some((rfac, qtr, gmax)) = factor(problem, &st, &mut jac, &mut diag) else {
            return finish(st, Termination::NonFinite);
        };
        if gmax <= opts.gtol {
            return done(st, &mut jac, &mut diag, delta, Termination::Gradient, &mut r_trial);
        }
        let rnorm = st.cost.sqrt();
        let mut xnorm = st.x.component_mul(&diag).norm();
        if st.iterations == 1 {
            // Initial trust radius FACTOR |D x0|; from x0 = 0, the length of the step
            // damped by `initial_damping`.
            let damped = || {
                damped_step(&rfac, &qtr, &diag, par)
                    .map(|s| s.p.component_mul(&diag).norm())
                    .filter(|d| *d > 0.0 && d.is_finite())
            };
            delta = if xnorm > 0.0 { FACTOR * xnorm } else { damped().unwrap_or(1.0) };
        }
        // Inner loop: find an acceptable step inside the trust region.
        loop {
            let Some((new_par, step)) = lm_parameter(&rfac, &qtr, &diag, delta, par) else {
                return done(st, &mut jac, &mut diag, delta, Termination::NoFurtherReduction, &mut r_trial);
            };
            par = new_par;
            let p = step.p;
            let pnorm = p.component_mul(&diag).norm();
            if st.iterations == 1 {
                delta = delta.min(pnorm);
            }
            let x_trial = &st.x + &p;
            st.evaluations += 1;
            let ok = trial_residuals(problem, &x_trial, &diag, pnorm, opts, &mut r_trial);
            let trial_cost = r_trial.norm_squared();
            let trial_norm = if ok && trial_cost.is_finite() {
                trial_cost.sqrt()
            } else {
                f64::INFINITY
            };
            // Relative actual and predicted reductions of the cost, and the gain ratio.
            let actred = if 0.1 * trial_norm < rnorm {
                1.0 - (trial_norm / rnorm).powi(2)
            } else {
                -1.0
            };
            let jp = (&rfac * &p).norm() / rnorm;
            let dp = par.sqrt() * pnorm / rnorm;
            let prered = jp * jp + 2.0 * dp * dp;
            let dirder = -(jp * jp + dp * dp);
            let ratio = if prered > 0.0 { actred / prered } else { 0.0 };
            // Trust-radius update (Moré 1978, section 4).
            if ratio <= 0.25 {
                let mut temp = if actred >= 0.0 {
                    0.5
                } else {
                    0.5 * dirder / (dirder + 0.5 * actred)
                };
                if 0.1 * trial_norm >= rnorm || temp.is_nan() || temp < 0.1 {
                    temp = 0.1;
                }
                delta = temp * delta.min(pnorm / 0.1);
                par /= temp;
            } else if par == 0.0 || ratio >= 0.75 {
                delta = pnorm / 0.5;
                par *= 0.5;
            }
            let accepted = ratio >= ACCEPT_RATIO;
            if accepted {
                st.x = x_trial;
                std::mem::swap(&mut st.r, &mut r_trial);
                st.cost = trial_cost;
                st.history.push(trial_cost);
                st.last_step = pnorm;
                xnorm = st.x.component_mul(&diag).norm();
            }
            if actred.abs() <= opts.ftol && prered <= opts.ftol && ratio <= 2.0 {
                return done(st, &mut jac, &mut diag, delta, Termination::Cost, &mut r_trial);
            }
            if accepted && passes_xtol(pnorm, xnorm, opts) {
                return finish(st, Termination::Step);
            }
            if !accepted && par == 0.0 && prered <= REFINE_PRERED {
                // A Gauss–Newton step whose predicted gain is below the cost's rounding.
                return done(st, &mut jac, &mut diag, delta, Termination::NoFurtherReduction, &mut r_trial);
            }
            let noise = actred.abs() <= eps && prered <= eps && ratio <= 2.0;
            if noise || prered == 0.0 || delta <= eps * xnorm || delta < f64::MIN_POSITIVE {
                return done(st, &mut jac, &mut diag, delta, Termination::NoFurtherReduction, &mut r_trial);
            }
            if accepted {
                break;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rosenbrock as least squares: r = (10 (x2 - x1^2), 1 - x1); minimum at (1, 1).
    struct Rosenbrock;
    impl LeastSquares for Rosenbrock {
        fn num_residuals(&self) -> usize {
            2
        }
        fn num_params(&self) -> usize {
            2
        }
        fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) -> bool {
            r[0] = 10.0 * (x[1] - x[0] * x[0]);
            r[1] = 1.0 - x[0];
            true
        }
        fn jacobian(&self, x: &DVector<f64>, j: &mut DMatrix<f64>) {
            j[(0, 0)] = -20.0 * x[0];
            j[(0, 1)] = 10.0;
            j[(1, 0)] = -1.0;
            j[(1, 1)] = 0.0;
        }
    }

    #[test]
    fn rosenbrock_converges_to_closed_form_minimum() {
        let rep = levenberg_marquardt(&Rosenbrock, &DVector::from_vec(vec![-1.2, 1.0]), &LmOptions::default());
        assert!(rep.converged(), "{:?}", rep.termination);
        assert!((rep.x[0] - 1.0).abs() < 1e-12 && (rep.x[1] - 1.0).abs() < 1e-12, "{}", rep.x);
        assert!(rep.cost < 1e-24);
    }

    /// Linear least squares has the closed-form solution of the normal equations.
    struct Line {
        t: Vec<f64>,
        y: Vec<f64>,
    }
    impl LeastSquares for Line {
        fn num_residuals(&self) -> usize {
            self.t.len()
        }
        fn num_params(&self) -> usize {
            2
        }
        fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) -> bool {
            for i in 0..self.t.len() {
                r[i] = x[0] + x[1] * self.t[i] - self.y[i];
            }
            true
        }
        fn jacobian(&self, _x: &DVector<f64>, j: &mut DMatrix<f64>) {
            for i in 0..self.t.len() {
                j[(i, 0)] = 1.0;
                j[(i, 1)] = self.t[i];
            }
        }
    }

    #[test]
    fn linear_fit_matches_closed_form() {
        let t: Vec<f64> = (0..10).map(|i| i as f64).collect();
        let y: Vec<f64> = t
            .iter()
            .map(|&v| 2.0 + 0.5 * v + if (v as i32) % 2 == 0 { 0.1 } else { -0.1 })
            .collect();
        let n = t.len() as f64;
        let (st, sy) = (t.iter().sum::<f64>(), y.iter().sum::<f64>());
        let stt: f64 = t.iter().map(|v| v * v).sum();
        let sty: f64 = t.iter().zip(&y).map(|(a, b)| a * b).sum();
        let slope = (n * sty - st * sy) / (n * stt - st * st);
        let icpt = (sy - slope * st) / n;
        let rep = levenberg_marquardt(&Line { t, y }, &DVector::from_vec(vec![0.0, 0.0]), &LmOptions::default());
        assert!(rep.converged());
        assert!(
            (rep.x[0] - icpt).abs() < 1e-12 && (rep.x[1] - slope).abs() < 1e-12,
            "{rep:?} {icpt} {slope}"
        );
        assert_history_decreases(&rep);
    }

    /// The cost never rises, except by rounding in the Gauss–Newton refinement.
    fn assert_history_decreases(rep: &LmReport) {
        let start = rep.history[0];
        for w in rep.history.windows(2) {
            assert!(w[1] <= w[0] + REFINE_COST_TOL * start, "{:?}", rep.history);
        }
    }

    #[test]
    fn rosenbrock_history_decreases_and_limit_is_reported() {
        let x0 = DVector::from_vec(vec![-1.2, 1.0]);
        let rep = levenberg_marquardt(&Rosenbrock, &x0, &LmOptions::default());
        assert_history_decreases(&rep);
        assert!(rep.evaluations >= rep.history.len());
        let opts = LmOptions {
            max_iterations: 2,
            ..LmOptions::default()
        };
        let rep = levenberg_marquardt(&Rosenbrock, &x0, &opts);
        assert_eq!(rep.termination, Termination::MaxIterations);
        assert_eq!(rep.iterations, 2);
        assert!(!rep.converged());
    }

    /// Deterministic pseudo-random numbers in [-1, 1) for the tests.
    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64) / ((1u64 << 52) as f64) - 1.0
    }

    #[test]
    fn lm_parameter_fits_the_trust_radius_and_solves_the_damped_system() {
        let mut seed = 7;
        for n in 1..6 {
            let mut r = DMatrix::<f64>::zeros(n, n);
            for i in 0..n {
                for j in i..n {
                    r[(i, j)] = lcg(&mut seed) + if i == j { 2.0 } else { 0.0 };
                }
            }
            let qtr = DVector::from_fn(n, |_, _| lcg(&mut seed));
            let diag = DVector::from_fn(n, |_, _| 0.5 + lcg(&mut seed).abs());
            let gn = damped_step(&r, &qtr, &diag, 0.0).unwrap();
            let gn_len = gn.p.component_mul(&diag).norm();
            for frac in [1e-3, 0.1, 0.5, 0.95, 2.0] {
                let delta = frac * gn_len;
                let (par, step) = lm_parameter(&r, &qtr, &diag, delta, 1e-3).unwrap();
                let len = step.p.component_mul(&diag).norm();
                if par == 0.0 {
                    assert!(len <= 1.1 * delta, "n {n} frac {frac}: {len} > 1.1 {delta}");
                } else {
                    assert!((len - delta).abs() <= 0.1 * delta, "n {n} frac {frac}: |D p| {len}, delta {delta}");
                }
                // (R^T R + par D^2) p = -R^T qtr.
                let dd = DMatrix::from_diagonal(&diag.component_mul(&diag));
                let lhs = (r.transpose() * &r + dd * par) * &step.p;
                let rhs = -(r.transpose() * &qtr);
                assert!((lhs - &rhs).norm() <= 1e-12 * (1.0 + rhs.norm()), "n {n} frac {frac}");
                // S^T S = R^T R + par D^2.
                let sts = step.s.transpose() * &step.s;
                let want = r.transpose() * &r + DMatrix::from_diagonal(&diag.component_mul(&diag)) * par;
                assert!((sts - &want).norm() <= 1e-12 * (1.0 + want.norm()));
            }
        }
    }

    /// r_i = (x0 + x1) t_i - y_i: two identical Jacobian columns (rank 1).
    struct Degenerate {
        t: Vec<f64>,
        y: Vec<f64>,
    }
    impl LeastSquares for Degenerate {
        fn num_residuals(&self) -> usize {
            self.t.len()
        }
        fn num_params(&self) -> usize {
            2
        }
        fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) -> bool {
            for i in 0..self.t.len() {
                r[i] = (x[0] + x[1]) * self.t[i] - self.y[i];
            }
            true
        }
        fn jacobian(&self, _x: &DVector<f64>, j: &mut DMatrix<f64>) {
            for i in 0..self.t.len() {
                j[(i, 0)] = self.t[i];
                j[(i, 1)] = self.t[i];
            }
        }
    }

    #[test]
    fn rank_deficient_problem_reaches_the_minimum_cost() {
        let t: Vec<f64> = (1..8).map(|i| i as f64).collect();
        let y: Vec<f64> = t.iter().map(|&v| 3.0 * v + if (v as i32) % 2 == 0 { 0.2 } else { -0.2 }).collect();
        let slope = t.iter().zip(&y).map(|(a, b)| a * b).sum::<f64>() / t.iter().map(|v| v * v).sum::<f64>();
        let min_cost: f64 = t.iter().zip(&y).map(|(a, b)| (slope * a - b).powi(2)).sum();
        let rep = levenberg_marquardt(&Degenerate { t, y }, &DVector::from_vec(vec![1.0, 0.5]), &LmOptions::default());
        assert!(rep.converged(), "{:?}", rep.termination);
        assert!(rep.x.iter().all(|v| v.is_finite()));
        assert!((rep.x[0] + rep.x[1] - slope).abs() < 1e-10, "{} vs {slope}", rep.x);
        assert!((rep.cost - min_cost).abs() <= 1e-12 * min_cost);
    }

    #[test]
    fn undefined_residuals_reject_the_step() {
        // r = ln(x); from x = 10 the Gauss–Newton step (-23) leaves the domain x > 0.
        struct Log;
        impl LeastSquares for Log {
            fn num_residuals(&self) -> usize {
                1
            }
            fn num_params(&self) -> usize {
                1
            }
            fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) -> bool {
                r[0] = x[0].ln();
                x[0] > 0.0
            }
            fn jacobian(&self, x: &DVector<f64>, j: &mut DMatrix<f64>) {
                j[(0, 0)] = 1.0 / x[0];
            }
        }
        let rep = levenberg_marquardt(&Log, &DVector::from_vec(vec![10.0]), &LmOptions::default());
        assert!(rep.converged(), "{:?}", rep.termination);
        assert!((rep.x[0] - 1.0).abs() < 1e-12, "{}", rep.x);
    }

    #[test]
    fn non_finite_jacobian_is_reported() {
        struct BadJacobian;
        impl LeastSquares for BadJacobian {
            fn num_residuals(&self) -> usize {
                1
            }
            fn num_params(&self) -> usize {
                1
            }
            fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) -> bool {
                r[0] = x[0] - 1.0;
                true
            }
            fn jacobian(&self, _x: &DVector<f64>, j: &mut DMatrix<f64>) {
                j[(0, 0)] = f64::INFINITY;
            }
        }
        let rep = levenberg_marquardt(&BadJacobian, &DVector::from_vec(vec![0.0]), &LmOptions::default());
        assert_eq!(rep.termination, Termination::NonFinite);
        assert!(!rep.converged());
    }

    #[test]
    fn non_finite_start_is_reported_not_panicked() {
        struct Bad;
        impl LeastSquares for Bad {
            fn num_residuals(&self) -> usize {
                1
            }
            fn num_params(&self) -> usize {
                1
            }
            fn residuals(&self, _x: &DVector<f64>, r: &mut DVector<f64>) -> bool {
                r[0] = f64::NAN;
                true
            }
            fn jacobian(&self, _x: &DVector<f64>, j: &mut DMatrix<f64>) {
                j[(0, 0)] = 1.0;
            }
        }
        let rep = levenberg_marquardt(&Bad, &DVector::from_vec(vec![0.0]), &LmOptions::default());
        assert_eq!(rep.termination, Termination::NonFinite);
        assert!(!rep.converged());
    }
}
