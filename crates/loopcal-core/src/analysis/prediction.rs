//! What a pose set and a noise model promise before any data exist: the Cramér–Rao bound
//! of the parameters, C = (J^T J)^-1 with J the whitened identification Jacobian of the
//! poses (and the priors' rows), and the errors it implies: the RMS tool-point position
//! error over configurations, E|dp|² = tr(J_p C J_p^T) with J_p = dp/dphi, and the RMS of
//! a loop's own pose errors (the metric of `rms_after`) over poses.

use nalgebra::{DMatrix, DVector};

use crate::campaign::PoseRecord;
use crate::model::{FrameDerivatives, Kinematics};
use crate::problem::CalibrationProblem;

/// The information matrix J^T J = R^T R of `problem` (poses' rows and priors) at `phi`.
pub fn information(problem: &CalibrationProblem, phi: &[f64]) -> DMatrix<f64> {
    let r = DVector::zeros(problem.pose_rows() + problem.priors.len());
    let (rf, _) = problem.factor_at(phi, &r);
    rf.transpose() * rf
}

/// The Cramér–Rao bound C = information^-1, or `None` when the information is singular.
pub fn bound(information: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    information.clone().cholesky().map(|c| c.inverse())
}

/// RMS over `configs` of the predicted tool-point position error of tool `tool`:
/// sqrt(mean tr(J_p C J_p^T)), J_p = dp/dphi of the parameters `free` (covariance `cov`).
pub fn tool_point_error(model: &dyn Kinematics, phi: &[f64], free: &[usize], cov: &DMatrix<f64>, configs: &[Vec<f64>], tool: usize) -> f64 {
    if configs.is_empty() {
        return 0.0;
    }
    let ws = model.workspace(phi);
    let mut d = FrameDerivatives::for_model(model);
    let nrobot = model.num_params();
    let sum: f64 = configs
        .iter()
        .map(|q| {
            ws.derivatives(q, tool, &mut d);
            let jp = DMatrix::from_fn(3, free.len(), |i, c| if free[c] < nrobot { d.dp_dphi[free[c]][i] } else { 0.0 });
            (&jp * cov * jp.transpose()).trace()
        })
        .sum();
    (sum / configs.len() as f64).sqrt()
}

/// RMS over `poses` of the predicted loop pose error ([`crate::loops::PoseError::position`])
/// from the parameters' covariance `cov` (free parameters of `problem`).
pub fn pose_error(problem: &CalibrationProblem, phi: &[f64], cov: &DMatrix<f64>, poses: &[PoseRecord]) -> f64 {
    if poses.is_empty() {
        return 0.0;
    }
    use rayon::prelude::*;
    let ws = problem.model.workspace(phi);
    let ws = &*ws;
    // sum_i tr(J_i C J_i^T) = <sum_i J_i^T J_i, C>: per chunk of poses, their rows stacked
    // and one matrix product. Chunks in parallel, their sums added in order (the same
    // result on any thread count).
    let n = problem.free.len();
    let parts: Vec<f64> = poses
        .par_chunks(64)
        .map(|chunk| {
            let mut d = FrameDerivatives::for_model(problem.model);
            let blocks: Vec<DMatrix<f64>> = chunk
                .iter()
                .map(|p| problem.loops.block(p).metres_jacobian(ws, p, &mut d, &problem.free))
                .collect();
            let rows = blocks.iter().map(|j| j.nrows()).sum();
            let mut stacked = DMatrix::zeros(rows, n);
            let mut row = 0;
            for j in &blocks {
                stacked.rows_mut(row, j.nrows()).copy_from(j);
                row += j.nrows();
            }
            let gram = stacked.transpose() * &stacked;
            gram.component_mul(cov).sum()
        })
        .collect();
    let sum: f64 = parts.iter().sum();
    (sum / poses.len() as f64).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bound_inverts_the_information() {
        let a = DMatrix::from_row_slice(2, 2, &[4.0, 1.0, 1.0, 3.0]);
        let c = bound(&a).unwrap();
        assert!((&a * &c - DMatrix::identity(2, 2)).norm() < 1e-14);
        assert!(bound(&DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 1.0])).is_none());
    }
}
