//! Levenberg–Marquardt on the QR factors of the (whitened) Jacobian.
//!
//! Minimises S(x) = |r(x)|^2. Each iteration factors J = Q R once (Householder QR, never
//! the normal equations) and solves the damped step
//!
//! ```text
//!     min_p | [ R        ] p + [ Q^T r ] |
//!           | [ sqrt(l) D]     [   0   ] |
//! ```
//!
//! by a second, small (2n x n) QR, which is the MINPACK `lmpar`/`qrsolv` idea (Moré 1978,
//! "The Levenberg–Marquardt algorithm: implementation and theory"). D holds the running
//! maximum of the Jacobian's column norms, so the method is invariant to the scaling of
//! the parameters. The damping l is adapted with Nielsen's rule (gain ratio rho):
//! accepted steps shrink l by max(1/3, 1 - (2 rho - 1)^3), rejected ones grow it by a
//! doubling factor.
//!
//! Stopping rules (checked in this order, see [`Termination`]):
//! - `ZeroResidual`: |r| <= `zero_residual` (absolute);
//! - `Gradient`: max_j |(J^T r)_j| / (|r| |J_j|) <= `gtol` (cosine of the angle between r
//!   and each column of J, MINPACK's test);
//! - `Cost`: after an accepted step, both actual and predicted relative reductions of S are
//!   <= `ftol`;
//! - `Step`: after an accepted step, |D p| <= `xtol` (|D x| + `xtol`);
//! - `NoFurtherReduction`: the predicted relative reduction of the damped step fell below
//!   machine precision while steps kept failing, so the iterate is a minimum to rounding
//!   (MINPACK info 6/7);
//! - `MaxIterations` and `NonFinite` are failures (not converged).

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
    /// Maximum number of Jacobian evaluations (outer iterations).
    pub max_iterations: usize,
    /// Initial damping, relative to the scaled Gauss–Newton curvature (which is 1).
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
    /// The residuals are not finite at the start point.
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
            Termination::NonFinite => "residuals not finite at the start point",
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

/// Solves the damped least-squares subproblem from the R factor:
/// min |R p + qtr|^2 + lambda |D p|^2, by a QR of the stacked (2n x n) matrix.
fn damped_step(r: &DMatrix<f64>, qtr: &DVector<f64>, diag: &DVector<f64>, lambda: f64) -> Option<DVector<f64>> {
    let n = r.ncols();
    let mut a = DMatrix::<f64>::zeros(2 * n, n);
    a.view_mut((0, 0), (n, n)).copy_from(r);
    let s = lambda.sqrt();
    for j in 0..n {
        a[(n + j, j)] = s * diag[j];
    }
    let mut rhs = DVector::<f64>::zeros(2 * n);
    rhs.rows_mut(0, n).copy_from(&(-qtr));
    let qr = a.qr();
    qr.q_tr_mul(&mut rhs);
    let rr = qr.r();
    let mut p = rhs.rows(0, n).into_owned();
    if !rr.solve_upper_triangular_mut(&mut p) {
        return None;
    }
    p.iter().all(|v| v.is_finite()).then_some(p)
}

/// Minimises |r(x)|^2 from `x0` (see the module documentation for the method and its
/// stopping rules). Never panics on bad numbers: a non-finite start is a `NonFinite`
/// termination.
pub fn levenberg_marquardt<P: LeastSquares + ?Sized>(problem: &P, x0: &DVector<f64>, opts: &LmOptions) -> LmReport {
    let m = problem.num_residuals();
    let n = problem.num_params();
    let mut x = x0.clone();
    let mut r = DVector::<f64>::zeros(m);
    let mut evaluations = 1;
    let ok = problem.residuals(&x, &mut r);
    let mut cost = r.norm_squared();
    let mut history = vec![cost];
    let finish = |x, residuals, cost, iterations, evaluations, termination, history| LmReport {
        x,
        residuals,
        cost,
        iterations,
        evaluations,
        termination,
        history,
    };
    if !ok || !cost.is_finite() {
        return finish(x, r, cost, 0, evaluations, Termination::NonFinite, history);
    }
    if n == 0 {
        return finish(x, r, cost, 0, evaluations, Termination::Step, history);
    }
    let mut jac = DMatrix::<f64>::zeros(m, n);
    let mut diag = DVector::<f64>::zeros(n);
    let mut lambda = opts.initial_damping;
    let mut nu = 2.0;
    let mut r_trial = DVector::<f64>::zeros(m);
    let mut iterations = 0;
    loop {
        if cost.sqrt() <= opts.zero_residual {
            return finish(x, r, cost, iterations, evaluations, Termination::ZeroResidual, history);
        }
        if iterations >= opts.max_iterations {
            return finish(x, r, cost, iterations, evaluations, Termination::MaxIterations, history);
        }
        iterations += 1;
        problem.jacobian(&x, &mut jac);
        let rnorm = cost.sqrt();
        // Gradient test and scaling.
        let mut gmax: f64 = 0.0;
        for j in 0..n {
            let col = jac.column(j);
            let cn = col.norm();
            diag[j] = diag[j].max(cn);
            if cn > 0.0 {
                gmax = gmax.max((col.dot(&r) / (cn * rnorm)).abs());
            }
        }
        for j in 0..n {
            if diag[j] == 0.0 {
                diag[j] = 1.0;
            }
        }
        if gmax <= opts.gtol {
            return finish(x, r, cost, iterations, evaluations, Termination::Gradient, history);
        }
        let qr = jac.clone().qr();
        let rfac = qr.r();
        let mut qtr_full = r.clone();
        qr.q_tr_mul(&mut qtr_full);
        let qtr = qtr_full.rows(0, n).into_owned();
        // Inner loop: find an acceptable damped step.
        loop {
            let step = damped_step(&rfac, &qtr, &diag, lambda);
            let Some(p) = step else {
                lambda *= nu;
                nu *= 2.0;
                if !lambda.is_finite() || lambda > 1e300 {
                    return finish(x, r, cost, iterations, evaluations, Termination::NoFurtherReduction, history);
                }
                continue;
            };
            // Predicted residual |r + J p|^2 = |qtr + R p|^2 + (|r|^2 - |qtr|^2).
            let rp = &rfac * &p + &qtr;
            let pred_cost = (rp.norm_squared() + (cost - qtr.norm_squared())).max(0.0);
            let pred_red = cost - pred_cost;
            let x_trial = &x + &p;
            evaluations += 1;
            let ok = problem.residuals(&x_trial, &mut r_trial);
            let trial_cost = r_trial.norm_squared();
            let dp = p.component_mul(&diag).norm();
            let dx = x.component_mul(&diag).norm();
            if ok && trial_cost.is_finite() && pred_red > 0.0 {
                let actual_red = cost - trial_cost;
                let rho = actual_red / pred_red;
                if rho > 1e-4 {
                    x = x_trial;
                    std::mem::swap(&mut r, &mut r_trial);
                    let old_cost = cost;
                    cost = trial_cost;
                    history.push(cost);
                    lambda *= (1.0f64 / 3.0).max(1.0 - (2.0 * rho - 1.0).powi(3));
                    lambda = lambda.max(1e-300);
                    nu = 2.0;
                    if actual_red.abs() <= opts.ftol * old_cost && pred_red <= opts.ftol * old_cost && rho <= 2.0 {
                        return finish(x, r, cost, iterations, evaluations, Termination::Cost, history);
                    }
                    if dp <= opts.xtol * (dx + opts.xtol) {
                        return finish(x, r, cost, iterations, evaluations, Termination::Step, history);
                    }
                    break;
                }
            }
            // Rejected step.
            if pred_red <= f64::EPSILON * cost || dp <= f64::EPSILON * dx {
                return finish(x, r, cost, iterations, evaluations, Termination::NoFurtherReduction, history);
            }
            lambda *= nu;
            nu *= 2.0;
            if !lambda.is_finite() || lambda > 1e300 {
                return finish(x, r, cost, iterations, evaluations, Termination::NoFurtherReduction, history);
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
        assert!((rep.x[0] - 1.0).abs() < 1e-10 && (rep.x[1] - 1.0).abs() < 1e-10, "{}", rep.x);
        assert!(rep.cost < 1e-20);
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
        let y: Vec<f64> = t.iter().map(|&v| 2.0 + 0.5 * v + if (v as i32) % 2 == 0 { 0.1 } else { -0.1 }).collect();
        let n = t.len() as f64;
        let (st, sy) = (t.iter().sum::<f64>(), y.iter().sum::<f64>());
        let stt: f64 = t.iter().map(|v| v * v).sum();
        let sty: f64 = t.iter().zip(&y).map(|(a, b)| a * b).sum();
        let slope = (n * sty - st * sy) / (n * stt - st * st);
        let icpt = (sy - slope * st) / n;
        let rep = levenberg_marquardt(&Line { t, y }, &DVector::from_vec(vec![0.0, 0.0]), &LmOptions::default());
        assert!(rep.converged());
        assert!((rep.x[0] - icpt).abs() < 1e-10 && (rep.x[1] - slope).abs() < 1e-10, "{rep:?} {icpt} {slope}");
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
