//! Implicit orthogonal distance regression f(x + delta; beta) = 0: minimise
//! S = sum_i delta_i^T W_delta,i delta_i subject to the constraints (ODRPACK's implicit
//! form; the implicit loop method of Wampler, Hollerbach & Arai 1995).
//!
//! For a given beta each observation's corrections are the weighted-nearest point of its
//! constraint surface, found by the Gauss–Newton iteration on the linearised constraint
//!
//! ```text
//! g + G (delta' - delta) = 0,  delta' = -W^-1 G^T M^-1 c,  M = G W^-1 G^T,  c = g - G delta
//! ```
//!
//! (g = f(x + delta; beta), G = df/dx on the free inputs, W = W_delta on them; it stops
//! when the change reaches 1e-14 of |x_i| + |delta_i|, or stops shrinking below 1e-8 of it,
//! the noise floor of difference derivatives), whose fixed point satisfies the constraint and the first-order conditions of the nearest point.
//! There S_i = c^T M^-1 c, and with M = L L^T the whitened constraint r_i = L^-1 c has
//! |r_i|^2 = S_i and, by the envelope theorem, the exact gradient
//! dS/dbeta = 2 sum_i (L^-1 G_beta,i)^T r_i; so beta is found by [`crate::lm`] on the
//! residuals r_i with the Gauss–Newton Jacobian L^-1 G_beta,i. The covariance of beta is
//! (sum_i G_beta,i^T M_i^-1 G_beta,i)^-1, ODRPACK's linearised covariance in the limit of
//! an infinite penalty on the constraints.

use std::cell::RefCell;

use nalgebra::{Cholesky, DMatrix, DVector, Dyn};

use super::model::jacobians;
use super::{degrees_of_freedom, invert_information, unsolvable, Observations, OdrFit, OdrModel, OdrOptions};
use crate::error::Result;
use crate::lm::{levenberg_marquardt, LeastSquares, LmOptions};

/// The projection of one observation onto its constraint surface.
struct Projected {
    /// Corrections on the free inputs.
    delta: DVector<f64>,
    /// Constraint values at x + delta.
    g: DVector<f64>,
    /// Whitened constraint L^-1 c (q).
    r: DVector<f64>,
    /// Whitened parameter Jacobian L^-1 G_beta (q x p).
    j: DMatrix<f64>,
}

struct Problem<'a, M: ?Sized> {
    model: &'a M,
    obs: &'a Observations,
    free: Vec<Vec<usize>>,
    /// Cholesky factors of W_delta on the free inputs.
    wd: Vec<Cholesky<f64, Dyn>>,
    /// The last corrections of each observation (the next projection's start).
    warm: RefCell<Vec<DVector<f64>>>,
}

/// The next corrections, the linearised constraint c = g - G delta, and the Cholesky
/// factor of M = G W^-1 G^T.
type Update = (DVector<f64>, DVector<f64>, Cholesky<f64, Dyn>);

const MAX_PROJECTION_STEPS: usize = 100;

impl<M: OdrModel + ?Sized> Problem<'_, M> {
    /// Linearisation at corrections `d`: (g, G_beta, G on the free inputs).
    fn linearise(&self, i: usize, beta: &[f64], d: &DVector<f64>) -> Option<(DVector<f64>, DMatrix<f64>, DMatrix<f64>)> {
        let (p, m, q) = (self.model.num_params(), self.model.input_dim(), self.model.output_dim());
        let mut x: Vec<f64> = self.obs.x.row(i).iter().cloned().collect();
        for (k, &j) in self.free[i].iter().enumerate() {
            x[j] += d[k];
        }
        let mut g = vec![0.0; q];
        let (mut gb, mut gx) = (DMatrix::zeros(q, p), DMatrix::zeros(q, m));
        if !self.model.value(beta, &x, &mut g) || !g.iter().all(|v| v.is_finite()) {
            return None;
        }
        if !jacobians(self.model, beta, &x, &mut gb, &mut gx) {
            return None;
        }
        Some((DVector::from_vec(g), gb, gx.select_columns(&self.free[i])))
    }

    /// The next corrections and the factor of M at the linearisation (g, G) and `d`.
    fn update(&self, i: usize, g: &DVector<f64>, gx: &DMatrix<f64>, d: &DVector<f64>) -> Option<Update> {
        let winv_gt = self.wd[i].solve(&gx.transpose());
        let mchol = (gx * &winv_gt).cholesky()?;
        let c = g - gx * d;
        let next = -(&winv_gt * mchol.solve(&c));
        next.iter().all(|v| v.is_finite()).then_some((next, c, mchol))
    }

    /// Projects observation `i` onto its constraint surface from corrections `start`.
    fn project_from(&self, i: usize, beta: &[f64], start: &DVector<f64>) -> Option<Projected> {
        let mut d = start.clone();
        let scale = self.obs.x.row(i).norm() + f64::MIN_POSITIVE;
        let mut previous = f64::INFINITY;
        for _ in 0..MAX_PROJECTION_STEPS {
            let (g, _, gx) = self.linearise(i, beta, &d)?;
            let (next, _, _) = self.update(i, &g, &gx, &d)?;
            let change = (&next - &d).norm();
            d = next;
            let size = scale + d.norm();
            // converged to rounding, or (derivatives by differences) at their noise floor
            let stalled = change <= 1e-8 * size && change >= 0.5 * previous;
            previous = change;
            if change <= 1e-14 * size || stalled {
                let (g, gb, gx) = self.linearise(i, beta, &d)?;
                let (_, c, mchol) = self.update(i, &g, &gx, &d)?;
                let l = mchol.l();
                let r = l.solve_lower_triangular(&c)?;
                let j = l.solve_lower_triangular(&gb)?;
                return Some(Projected { delta: d, g, r, j });
            }
        }
        None
    }

    fn project(&self, i: usize, beta: &[f64]) -> Option<Projected> {
        let warm = self.warm.borrow()[i].clone();
        let out = self
            .project_from(i, beta, &warm)
            .or_else(|| self.project_from(i, beta, &DVector::zeros(warm.len())))?;
        self.warm.borrow_mut()[i] = out.delta.clone();
        Some(out)
    }

    fn project_all(&self, beta: &[f64]) -> Option<Vec<Projected>> {
        (0..self.obs.len()).map(|i| self.project(i, beta)).collect()
    }
}

impl<M: OdrModel + ?Sized> LeastSquares for Problem<'_, M> {
    fn num_residuals(&self) -> usize {
        self.obs.len() * self.model.output_dim()
    }
    fn num_params(&self) -> usize {
        self.model.num_params()
    }
    fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) -> bool {
        let q = self.model.output_dim();
        match self.project_all(x.as_slice()) {
            Some(ps) => {
                for (i, pr) in ps.iter().enumerate() {
                    r.rows_mut(i * q, q).copy_from(&pr.r);
                }
                true
            }
            None => false,
        }
    }
    fn jacobian(&self, x: &DVector<f64>, j: &mut DMatrix<f64>) {
        let q = self.model.output_dim();
        match self.project_all(x.as_slice()) {
            Some(ps) => {
                for (i, pr) in ps.iter().enumerate() {
                    j.rows_mut(i * q, q).copy_from(&pr.j);
                }
            }
            // not finite: levenberg_marquardt reports NonFinite
            None => j.fill(f64::NAN),
        }
    }
}

/// The implicit fit (called by [`super::fit`] after its checks).
pub(crate) fn solve<M: OdrModel + ?Sized>(model: &M, obs: &Observations, beta0: &[f64], opts: &OdrOptions) -> Result<OdrFit> {
    let (p, m, q, n) = (model.num_params(), model.input_dim(), model.output_dim(), obs.len());
    let free: Vec<Vec<usize>> = (0..n).map(|i| obs.free(i)).collect();
    if let Some(i) = (0..n).find(|&i| free[i].len() < q) {
        return Err(unsolvable(format!(
            "observation {i}: {} free inputs cannot satisfy {q} constraints",
            free[i].len()
        )));
    }
    let dof = degrees_of_freedom(n * q, p)?;
    let wd = (0..n)
        .map(|i| {
            obs.wd[i]
                .select_rows(&free[i])
                .select_columns(&free[i])
                .cholesky()
                .expect("checked by fit")
        })
        .collect();
    let warm = (0..n)
        .map(|i| {
            DVector::from_iterator(
                free[i].len(),
                free[i].iter().map(|&j| opts.initial_delta.as_ref().map_or(0.0, |d| d[(i, j)])),
            )
        })
        .collect();
    let problem = Problem {
        model,
        obs,
        free,
        wd,
        warm: RefCell::new(warm),
    };
    let beta0 = DVector::from_column_slice(beta0);
    if let Some(i) = (0..n).find(|&i| problem.project(i, beta0.as_slice()).is_none()) {
        return Err(unsolvable(format!(
            "observation {i}: no point of the constraint surface found near it at the start values \
             (or its constraint Jacobian with respect to the inputs is rank deficient)"
        )));
    }
    let lm_opts = LmOptions {
        max_iterations: opts.max_iterations,
        xtol: opts.xtol,
        gtol: opts.gtol,
        ..LmOptions::default()
    };
    let report = levenberg_marquardt(&problem, &beta0, &lm_opts);
    let beta = report.x;
    let ps = problem
        .project_all(beta.as_slice())
        .ok_or_else(|| unsolvable("an observation cannot be projected onto the constraint surface at the solution"))?;
    let mut info = DMatrix::zeros(p, p);
    let mut delta = DMatrix::zeros(n, m);
    let mut eps = DMatrix::zeros(n, q);
    let mut wss = 0.0;
    for (i, pr) in ps.iter().enumerate() {
        info += pr.j.transpose() * &pr.j;
        for (k, &j) in problem.free[i].iter().enumerate() {
            delta[(i, j)] = pr.delta[k];
        }
        eps.row_mut(i).copy_from(&pr.g.transpose());
        let w = obs.wd[i].select_rows(&problem.free[i]).select_columns(&problem.free[i]);
        wss += (pr.delta.transpose() * w * &pr.delta)[0];
    }
    let cov_beta = invert_information(&info)?;
    let res_var = wss / dof as f64;
    let sd_beta = cov_beta.diagonal().map(|v| (v * res_var).sqrt());
    Ok(OdrFit {
        beta,
        sd_beta,
        cov_beta,
        delta,
        eps,
        wss,
        wss_delta: wss,
        wss_eps: 0.0,
        dof,
        res_var,
        iterations: report.iterations,
        termination: report.termination,
    })
}
