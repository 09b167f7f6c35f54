//! The model of an orthogonal distance regression and its derivatives.

use nalgebra::DMatrix;

/// A model f(x; beta) of one observation: p parameters beta, an input x of dimension m and
/// q outputs. For an explicit regression the outputs predict the response y; for an
/// implicit one they are the constraint values, zero at the true input.
pub trait OdrModel {
    /// Number of parameters p.
    fn num_params(&self) -> usize;
    /// Dimension m of the input x of one observation.
    fn input_dim(&self) -> usize;
    /// Number q of outputs (responses, or constraint equations) of one observation.
    fn output_dim(&self) -> usize;
    /// Writes f(x; beta) (length q) into `out`; returns false where f is undefined.
    fn value(&self, beta: &[f64], x: &[f64], out: &mut [f64]) -> bool;
    /// Analytic derivatives: writes df/dbeta (q x p) into `d_beta` and df/dx (q x m) into
    /// `d_x` and returns true. The default returns false, and the solvers then use
    /// [`finite_difference_jacobians`].
    fn jacobians(&self, _beta: &[f64], _x: &[f64], _d_beta: &mut DMatrix<f64>, _d_x: &mut DMatrix<f64>) -> bool {
        false
    }
}

/// Central-difference step for a variable of value `v`: cbrt(eps) max(|v|, 1), which
/// balances truncation (h^2) against rounding (eps / h) for variables of order one or
/// larger.
fn step(v: f64) -> f64 {
    f64::EPSILON.cbrt() * v.abs().max(1.0)
}

/// df/dbeta and df/dx by central differences (relative error about eps^(2/3) for smooth
/// f). False where f is undefined at a difference point.
pub fn finite_difference_jacobians<M: OdrModel + ?Sized>(
    model: &M,
    beta: &[f64],
    x: &[f64],
    d_beta: &mut DMatrix<f64>,
    d_x: &mut DMatrix<f64>,
) -> bool {
    let q = model.output_dim();
    let mut plus = vec![0.0; q];
    let mut minus = vec![0.0; q];
    let mut b = beta.to_vec();
    for j in 0..beta.len() {
        let h = step(beta[j]);
        b[j] = beta[j] + h;
        let ok = model.value(&b, x, &mut plus);
        b[j] = beta[j] - h;
        let ok = ok && model.value(&b, x, &mut minus);
        b[j] = beta[j];
        if !ok {
            return false;
        }
        for k in 0..q {
            d_beta[(k, j)] = (plus[k] - minus[k]) / (2.0 * h);
        }
    }
    let mut xs = x.to_vec();
    for j in 0..x.len() {
        let h = step(x[j]);
        xs[j] = x[j] + h;
        let ok = model.value(beta, &xs, &mut plus);
        xs[j] = x[j] - h;
        let ok = ok && model.value(beta, &xs, &mut minus);
        xs[j] = x[j];
        if !ok {
            return false;
        }
        for k in 0..q {
            d_x[(k, j)] = (plus[k] - minus[k]) / (2.0 * h);
        }
    }
    true
}

/// The model's analytic derivatives where it has them, central differences otherwise;
/// false where either is undefined or not finite.
pub fn jacobians<M: OdrModel + ?Sized>(model: &M, beta: &[f64], x: &[f64], d_beta: &mut DMatrix<f64>, d_x: &mut DMatrix<f64>) -> bool {
    let ok = model.jacobians(beta, x, d_beta, d_x) || finite_difference_jacobians(model, beta, x, d_beta, d_x);
    ok && d_beta.iter().chain(d_x.iter()).all(|v| v.is_finite())
}
