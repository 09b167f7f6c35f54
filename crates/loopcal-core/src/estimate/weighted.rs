//! `weighted`: weighted least squares with input noise (seed 000, section 5). With noisy
//! joint readings, P = diag(joint_sigma^2), the whitened loop residual of a pose has
//! covariance I + J_q P J_q^T (J_q its whitened Jacobian in the readings), so each pose is
//! weighted by L^-1, L L^T that covariance ([`crate::problem::input_noise_weights`]). The
//! weights are evaluated at the current estimate (starting from the ordinary least-squares
//! one) and held for one solve, until the estimate stops moving (relative change below
//! 1e-9, at most six re-weightings).
//!
//! A measurement row seen at several markers (one joint reading, a record per marker,
//! [`crate::campaign::measurement_rows`]) is weighted as one unit: its markers' residuals
//! share the joint noise, so the stacked residual of the row has covariance
//! I + J_q,row P J_q,row^T (J_q,row the records' J_q stacked, 3k x n for k markers) and one
//! L_row^-1 whitens the row's stacked rows together ([`crate::problem::RowWeight`]).
//! Weighting each record on its own would count the one joint reading once per marker: on
//! three markers a few cm apart with the joints dominating, its a priori z-score RMS is
//! 1.43 against 1.00 tied (`tests/weighted_markers.rs`). A row of one record is weighted
//! as before, bit for bit.

use super::{solve_options, Estimator, Input, Report};
use crate::lm::{levenberg_marquardt, LmReport};
use crate::problem::input_noise_weights;

/// Most re-weightings.
pub const MAX_REWEIGHTINGS: usize = 6;

/// The `weighted` estimator.
#[derive(Debug)]
pub struct Weighted;

impl Estimator for Weighted {
    fn name(&self) -> &'static str {
        "weighted"
    }
    fn requirements(&self, joint_sigma: &[f64]) -> Result<(), String> {
        if joint_sigma.iter().any(|&s| s > 0.0) {
            Ok(())
        } else {
            Err("weighted least squares with input noise needs the joint readings' noise: give `measurement.joint_sigma` > 0 (with noise-free joints use \"lm\")".into())
        }
    }
    fn estimate(&self, input: &Input) -> Report {
        let p = input.problem;
        let opts = solve_options(input.max_iterations);
        let mut lm = levenberg_marquardt(p, &p.start(), &opts);
        let mut estimate = p.full(&lm.x);
        let mut last = None;
        let mut moved = f64::INFINITY;
        for _ in 0..MAX_REWEIGHTINGS {
            let mut wp = p.with(estimate.clone(), p.free.clone());
            wp.weights = Some(input_noise_weights(p.model, p.loops, p.poses, &estimate, input.joint_sigma));
            let next = levenberg_marquardt(&wp, &wp.start(), &opts);
            let new_estimate = wp.full(&next.x);
            moved = p
                .free
                .iter()
                .map(|&k| (new_estimate[k] - estimate[k]).abs() / (estimate[k].abs() + 1e-3))
                .fold(0.0, f64::max);
            let mut history = lm.history.clone();
            history.extend(next.history.iter().skip(1));
            lm = LmReport {
                iterations: lm.iterations + next.iterations,
                evaluations: lm.evaluations + next.evaluations,
                history,
                ..next
            };
            estimate = new_estimate;
            last = Some(wp);
            if moved < 1e-9 || !lm.termination.converged() {
                break;
            }
        }
        let solved = last.as_ref().unwrap_or(p);
        let converged = lm.termination.converged();
        let mut report = Report::from_lm(solved, lm);
        if !converged {
            report.warnings.push(format!(
                "the weighted fit did not converge ({}): its weights, estimates and standard errors are not final",
                report.termination
            ));
        } else if moved >= 1e-9 {
            report.warnings.push(format!(
                "the weighted fit did not settle after {MAX_REWEIGHTINGS} re-weightings (the last one still moved a parameter by {moved:.2e} relative): its weights, and so its standard errors, are approximate"
            ));
        }
        report
    }
}
