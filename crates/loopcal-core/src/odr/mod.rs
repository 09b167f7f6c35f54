//! Orthogonal distance regression (errors in variables): nonlinear least squares with
//! errors in the inputs as well as in the responses.
//!
//! Two forms, as in ODRPACK (Boggs, Byrd & Schnabel 1987, "A stable and efficient algorithm
//! for nonlinear orthogonal distance regression", SIAM J. Sci. Stat. Comput. 8(6):1052;
//! Boggs, Byrd, Rogers & Schnabel 1992, the ODRPACK user's guide):
//!
//! - explicit, y_i = f(x_i + delta_i; beta) - eps_i: minimise over beta and every input
//!   correction delta_i
//!
//!   ```text
//!   S(beta, delta) = sum_i eps_i^T W_eps,i eps_i + delta_i^T W_delta,i delta_i,
//!   eps_i = f(x_i + delta_i; beta) - y_i;
//!   ```
//!
//!   solved by Levenberg–Marquardt on the joint unknowns (beta, delta) ([`explicit`]) with
//!   each observation's corrections eliminated from the damped normal equations: their
//!   block is block diagonal (one m x m block per observation), so a step costs
//!   O(n (m^3 + m p^2) + p^3), never the dense (p + n m)^2 system (Boggs, Byrd &
//!   Schnabel 1987, section 3);
//! - implicit, f(x_i + delta_i; beta) = 0: minimise sum_i delta_i^T W_delta,i delta_i
//!   subject to the constraints ([`implicit`]): each observation's corrections are the
//!   weighted-nearest point of its constraint surface (a small Gauss–Newton projection),
//!   and beta is found by [`crate::lm`] on the whitened linearised constraints, the
//!   structure of the implicit loop method (Wampler, Hollerbach & Arai 1995, equations
//!   17-21).
//!
//! Standard errors are ODRPACK's: the covariance of beta from the problem linearised at
//! the solution, including the corrections (the inverse of the Schur complement
//! sum_i J_beta,i^T (W_eps,i - W_eps,i J_x,i C_i^-1 J_x,i^T W_eps,i) J_beta,i with
//! C_i = J_x,i^T W_eps,i J_x,i + W_delta,i), scaled by the residual variance
//! S / (n - p), n the number of weighted observations (times the number of constraints in
//! the implicit form).

pub mod data;
pub mod explicit;
pub mod implicit;
pub mod model;

use nalgebra::{DMatrix, DVector};

pub use crate::lm::Termination;
pub use data::Observations;
pub use model::{finite_difference_jacobians, OdrModel};

use crate::error::{Error, Location, Result};

/// Options of [`fit`].
#[derive(Debug, Clone, PartialEq)]
pub struct OdrOptions {
    /// Maximum number of Jacobian evaluations (outer iterations).
    pub max_iterations: usize,
    /// Relative scaled step below which the iteration stops.
    pub xtol: f64,
    /// Gradient cosine below which the iteration stops.
    pub gtol: f64,
    /// Initial input corrections delta (n x m; ODRPACK's DELTA on entry), zero if None.
    /// Entries of fixed inputs are ignored.
    pub initial_delta: Option<DMatrix<f64>>,
}

impl Default for OdrOptions {
    fn default() -> Self {
        OdrOptions {
            max_iterations: 500,
            xtol: 1e-12,
            gtol: 1e-14,
            initial_delta: None,
        }
    }
}

/// Outcome of [`fit`].
#[derive(Debug, Clone)]
pub struct OdrFit {
    /// Estimated parameters.
    pub beta: DVector<f64>,
    /// Standard errors of beta: sqrt(diag(cov_beta) res_var) (ODRPACK's SD_BETA).
    pub sd_beta: DVector<f64>,
    /// Covariance of beta from the linearised problem, not scaled by `res_var`
    /// (ODRPACK's COVB divided by the residual variance, as SciPy's `cov_beta`).
    pub cov_beta: DMatrix<f64>,
    /// Input corrections delta (n x m); x + delta are the estimated true inputs.
    pub delta: DMatrix<f64>,
    /// Response errors eps = f(x + delta; beta) - y (n x q) in the explicit form; the
    /// constraint values f(x + delta; beta) (zero to solver tolerance) in the implicit one.
    pub eps: DMatrix<f64>,
    /// Weighted sum of squares S at the solution.
    pub wss: f64,
    /// Its input part, sum_i delta_i^T W_delta,i delta_i.
    pub wss_delta: f64,
    /// Its response part, sum_i eps_i^T W_eps,i eps_i (zero in the implicit form).
    pub wss_eps: f64,
    /// Degrees of freedom n - p.
    pub dof: usize,
    /// Residual variance wss / dof.
    pub res_var: f64,
    /// Outer iterations (Jacobian evaluations).
    pub iterations: usize,
    /// Why the iteration stopped.
    pub termination: Termination,
}

impl OdrFit {
    /// Whether the iteration reached a minimum.
    pub fn converged(&self) -> bool {
        self.termination.converged()
    }
}

pub(crate) fn unsolvable(message: impl Into<String>) -> Error {
    Error::unsolvable(Location::default(), message)
}

pub(crate) fn bad_input(message: impl Into<String>) -> Error {
    Error::input(Location::default(), message)
}

/// Fits `model` to `obs` from `beta0`: the explicit form when the observations have
/// responses ([`Observations::explicit`]), the implicit form otherwise.
///
/// Errors: dimensions that do not match the model, non-finite start values, input weights
/// not positive definite on the free inputs, no more weighted equations than parameters,
/// a model undefined at the start, or a singular covariance (parameters that the data do
/// not determine).
pub fn fit<M: OdrModel + ?Sized>(model: &M, obs: &Observations, beta0: &[f64], opts: &OdrOptions) -> Result<OdrFit> {
    let (p, m) = (model.num_params(), model.input_dim());
    if beta0.len() != p {
        return Err(bad_input(format!("{} start values for {p} parameters", beta0.len())));
    }
    if beta0.iter().any(|b| !b.is_finite()) {
        return Err(bad_input("start values must be finite"));
    }
    if obs.input_dim() != m {
        return Err(bad_input(format!("inputs have {} components, the model {m}", obs.input_dim())));
    }
    if obs.is_explicit() && obs.response_dim() != model.output_dim() {
        return Err(bad_input(format!(
            "responses have {} components, the model {}",
            obs.response_dim(),
            model.output_dim()
        )));
    }
    if let Some(d) = &opts.initial_delta {
        if d.shape() != (obs.len(), m) || d.iter().any(|v| !v.is_finite()) {
            return Err(bad_input(format!("initial delta must be a finite {} x {m} matrix", obs.len())));
        }
    }
    obs.check_input_weights()?;
    if obs.is_explicit() {
        explicit::solve(model, obs, beta0, opts)
    } else {
        implicit::solve(model, obs, beta0, opts)
    }
}

/// Degrees of freedom: weighted equations minus parameters, at least one.
pub(crate) fn degrees_of_freedom(equations: usize, p: usize) -> Result<usize> {
    if equations <= p {
        return Err(unsolvable(format!(
            "{equations} weighted equations for {p} parameters: no degrees of freedom left"
        )));
    }
    Ok(equations - p)
}

/// The inverse of a symmetric positive definite information matrix, or an error naming
/// the parameters the data do not determine.
pub(crate) fn invert_information(info: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    let scale = DVector::from_iterator(info.nrows(), (0..info.nrows()).map(|j| info[(j, j)].max(0.0).sqrt()));
    if scale.iter().any(|&s| s == 0.0 || !s.is_finite()) {
        return Err(unsolvable("the data do not determine every parameter (singular covariance)"));
    }
    let scaled = DMatrix::from_fn(info.nrows(), info.ncols(), |i, j| info[(i, j)] / (scale[i] * scale[j]));
    let chol = scaled
        .cholesky()
        .ok_or_else(|| unsolvable("the data do not determine every parameter (singular covariance)"))?;
    let inv = chol.inverse();
    Ok(DMatrix::from_fn(info.nrows(), info.ncols(), |i, j| {
        inv[(i, j)] / (scale[i] * scale[j])
    }))
}
