//! Observations of an orthogonal distance regression: inputs, responses, weights and the
//! inputs held fixed.

use nalgebra::DMatrix;

use crate::error::{Error, Location, Result};

/// The observations of an orthogonal distance regression, in ODRPACK's terms (Boggs,
/// Byrd, Rogers & Schnabel 1992, "User's reference guide for ODRPACK version 2.01"):
/// inputs x_i (m each), responses y_i (q each, explicit form only), weights w_eps,i
/// (q x q, symmetric positive semi-definite; ODRPACK's WE) of the response errors and
/// w_delta,i (m x m, symmetric positive definite on the free inputs; ODRPACK's WD) of the
/// input errors, and which inputs are held fixed (ODRPACK's IFIXX = 0). The weighted sum
/// of squares is sum_i eps_i^T w_eps,i eps_i + delta_i^T w_delta,i delta_i; weights are
/// inverse variances (1 / sigma^2) when the errors are independent.
#[derive(Debug, Clone)]
pub struct Observations {
    pub(crate) x: DMatrix<f64>,
    pub(crate) y: Option<DMatrix<f64>>,
    pub(crate) we: Vec<DMatrix<f64>>,
    pub(crate) wd: Vec<DMatrix<f64>>,
    pub(crate) fixed: Vec<Vec<bool>>,
}

fn bad(message: String) -> Error {
    Error::input(Location::default(), message)
}

fn check_finite(m: &DMatrix<f64>, what: &str) -> Result<()> {
    match m.iter().position(|v| !v.is_finite()) {
        Some(k) => Err(bad(format!("{what}: entry {k} is not finite"))),
        None => Ok(()),
    }
}

fn check_symmetric(w: &DMatrix<f64>, what: &str) -> Result<()> {
    check_finite(w, what)?;
    let scale = w.amax().max(f64::MIN_POSITIVE);
    for i in 0..w.nrows() {
        for j in 0..i {
            if (w[(i, j)] - w[(j, i)]).abs() > 1e-12 * scale {
                return Err(bad(format!("{what} is not symmetric")));
            }
        }
    }
    Ok(())
}

impl Observations {
    /// Explicit observations y_i = f(x_i; beta): one row of `x` (n x m) and of `y` (n x q)
    /// per observation, unit weights, no input fixed.
    pub fn explicit(x: DMatrix<f64>, y: DMatrix<f64>) -> Result<Self> {
        if x.nrows() != y.nrows() {
            return Err(bad(format!("{} inputs but {} responses", x.nrows(), y.nrows())));
        }
        check_finite(&y, "responses")?;
        let q = y.ncols();
        let mut obs = Self::implicit(x)?;
        obs.we = vec![DMatrix::identity(q, q); obs.len()];
        obs.y = Some(y);
        Ok(obs)
    }

    /// Implicit observations f(x_i; beta) = 0: one row of `x` (n x m) per observation,
    /// unit input weights, no input fixed.
    pub fn implicit(x: DMatrix<f64>) -> Result<Self> {
        check_finite(&x, "inputs")?;
        let (n, m) = x.shape();
        if m == 0 {
            return Err(bad("inputs have no components".to_string()));
        }
        Ok(Observations {
            x,
            y: None,
            we: Vec::new(),
            wd: vec![DMatrix::identity(m, m); n],
            fixed: vec![vec![false; m]; n],
        })
    }

    /// Number of observations n.
    pub fn len(&self) -> usize {
        self.x.nrows()
    }
    /// True for no observation.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Input dimension m.
    pub fn input_dim(&self) -> usize {
        self.x.ncols()
    }
    /// Number of responses q (0 for implicit observations).
    pub fn response_dim(&self) -> usize {
        self.y.as_ref().map_or(0, |y| y.ncols())
    }
    /// Whether the observations are of the explicit form (they have responses).
    pub fn is_explicit(&self) -> bool {
        self.y.is_some()
    }

    fn index(&self, i: usize) -> Result<()> {
        if i >= self.len() {
            return Err(bad(format!("observation {i} out of range ({} observations)", self.len())));
        }
        Ok(())
    }

    /// Sets the response weight matrix w_eps of observation `i` (q x q, symmetric,
    /// positive semi-definite; zero drops the observation's responses from the fit).
    pub fn set_response_weight(&mut self, i: usize, w: DMatrix<f64>) -> Result<()> {
        self.index(i)?;
        let q = self.response_dim();
        if !self.is_explicit() {
            return Err(bad("implicit observations have no responses to weight".to_string()));
        }
        if w.shape() != (q, q) {
            return Err(bad(format!("response weight of observation {i} is not {q} x {q}")));
        }
        let what = format!("response weight of observation {i}");
        check_symmetric(&w, &what)?;
        if w.clone().symmetric_eigenvalues().iter().any(|&l| l < -1e-12 * w.amax()) {
            return Err(bad(format!("{what} is not positive semi-definite")));
        }
        self.we[i] = w;
        Ok(())
    }

    /// Sets the input weight matrix w_delta of observation `i` (m x m, symmetric,
    /// positive definite on the inputs that are not fixed).
    pub fn set_input_weight(&mut self, i: usize, w: DMatrix<f64>) -> Result<()> {
        self.index(i)?;
        let m = self.input_dim();
        if w.shape() != (m, m) {
            return Err(bad(format!("input weight of observation {i} is not {m} x {m}")));
        }
        check_symmetric(&w, &format!("input weight of observation {i}"))?;
        self.wd[i] = w;
        Ok(())
    }

    /// Independent response errors of standard deviations `sigmas` (w_eps = diag(1/sigma^2)).
    pub fn set_response_sigmas(&mut self, i: usize, sigmas: &[f64]) -> Result<()> {
        let w = diagonal_weight(sigmas, &format!("response sigma of observation {i}"))?;
        self.set_response_weight(i, w)
    }

    /// Independent input errors of standard deviations `sigmas` (w_delta = diag(1/sigma^2)).
    pub fn set_input_sigmas(&mut self, i: usize, sigmas: &[f64]) -> Result<()> {
        let w = diagonal_weight(sigmas, &format!("input sigma of observation {i}"))?;
        self.set_input_weight(i, w)
    }

    /// Holds input component `j` of observation `i` fixed (its correction delta is zero;
    /// ODRPACK's IFIXX = 0).
    pub fn fix_input(&mut self, i: usize, j: usize) -> Result<()> {
        self.index(i)?;
        if j >= self.input_dim() {
            return Err(bad(format!("input component {j} out of range ({})", self.input_dim())));
        }
        self.fixed[i][j] = true;
        Ok(())
    }

    /// Holds every input component of observation `i` fixed.
    pub fn fix_inputs(&mut self, i: usize) -> Result<()> {
        for j in 0..self.input_dim() {
            self.fix_input(i, j)?;
        }
        Ok(())
    }

    /// The indices of the free input components of observation `i`.
    pub(crate) fn free(&self, i: usize) -> Vec<usize> {
        (0..self.input_dim()).filter(|&j| !self.fixed[i][j]).collect()
    }

    /// Whether observation `i` carries weight (an explicit observation whose response
    /// weight is zero does not; ODRPACK leaves it out of the degrees of freedom).
    pub(crate) fn weighted(&self, i: usize) -> bool {
        !self.is_explicit() || self.we[i].iter().any(|&v| v != 0.0)
    }

    /// Checks the input weights on the free components (positive definite).
    pub(crate) fn check_input_weights(&self) -> Result<()> {
        for i in 0..self.len() {
            let free = self.free(i);
            let w = self.wd[i].select_rows(&free).select_columns(&free);
            if !free.is_empty() && w.cholesky().is_none() {
                return Err(bad(format!(
                    "input weight of observation {i} is not positive definite on its free inputs"
                )));
            }
        }
        Ok(())
    }
}

fn diagonal_weight(sigmas: &[f64], what: &str) -> Result<DMatrix<f64>> {
    if let Some(s) = sigmas.iter().find(|s| !(s.is_finite() && **s > 0.0)) {
        return Err(bad(format!("{what} must be positive and finite, got {s}")));
    }
    Ok(DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
        sigmas.len(),
        sigmas.iter().map(|s| 1.0 / (s * s)),
    )))
}
