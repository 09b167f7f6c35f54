//! `lm`: ordinary least squares on the whitened loop residuals (and the priors' rows), by
//! the trust-region Levenberg–Marquardt of [`super::lm`].

use super::{solve_options, Estimator, Input, Report};
use crate::lm::levenberg_marquardt;

/// The `lm` estimator.
#[derive(Debug)]
pub struct OrdinaryLeastSquares;

impl Estimator for OrdinaryLeastSquares {
    fn name(&self) -> &'static str {
        "lm"
    }
    fn estimate(&self, input: &Input) -> Report {
        let p = input.problem;
        let lm = levenberg_marquardt(p, &p.start(), &solve_options(input.max_iterations));
        Report::from_lm(p, lm)
    }
}
