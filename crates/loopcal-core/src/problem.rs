//! The stacked calibration problem: loop-closure blocks over all poses, as whitened
//! residuals and Jacobians in the free parameters.

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use crate::estimate::lm::LeastSquares;
use crate::io::data::PoseRecord;
use crate::loops::Loops;
use crate::model::{Chain, Prepared, ToolDerivatives};

/// Poses per parallel work item; below two chunks the work stays on one thread.
const CHUNK: usize = 512;

/// Calibration as a least-squares problem in the free parameters.
pub struct CalibrationProblem<'a> {
    /// The kinematic chain.
    pub chain: &'a Chain,
    /// The loops (instrument or constraint blocks) the poses belong to.
    pub loops: &'a Loops,
    /// The poses.
    pub poses: &'a [PoseRecord],
    /// Values of all parameters; the free ones are overwritten by the iterate.
    pub phi: Vec<f64>,
    /// Indices (into phi) of the free parameters.
    pub free: Vec<usize>,
    /// A priori pseudo-observations (parameter, centre, sigma): residual rows
    /// (phi_k - centre) / sigma after the poses' rows, for free parameters.
    pub priors: Vec<(usize, f64, f64)>,
    /// First residual row of each pose, and the total after the last.
    offsets: Vec<usize>,
}

impl<'a> CalibrationProblem<'a> {
    /// A problem without priors.
    pub fn new(chain: &'a Chain, loops: &'a Loops, poses: &'a [PoseRecord], phi: Vec<f64>, free: Vec<usize>) -> Self {
        let mut offsets = Vec::with_capacity(poses.len() + 1);
        let mut row = 0;
        for p in poses {
            offsets.push(row);
            row += loops.block(p).equations();
        }
        offsets.push(row);
        CalibrationProblem {
            chain,
            loops,
            poses,
            phi,
            free,
            priors: vec![],
            offsets,
        }
    }

    /// Residual rows of the poses (before the priors' rows).
    pub fn pose_rows(&self) -> usize {
        self.offsets[self.poses.len()]
    }

    /// Writes the prior rows (after the poses' rows).
    fn evaluate_priors(&self, phi: &[f64], r: &mut DVector<f64>, jac: Option<&mut DMatrix<f64>>) {
        let row0 = self.pose_rows();
        for (i, &(k, c, s)) in self.priors.iter().enumerate() {
            r[row0 + i] = (phi[k] - c) / s;
        }
        if let Some(jac) = jac {
            for (i, &(k, _, s)) in self.priors.iter().enumerate() {
                for (col, &f) in self.free.iter().enumerate() {
                    jac[(row0 + i, col)] = if f == k { 1.0 / s } else { 0.0 };
                }
            }
        }
    }

    /// All parameter values for free values `x`.
    pub fn full(&self, x: &DVector<f64>) -> Vec<f64> {
        let mut phi = self.phi.clone();
        for (c, &k) in self.free.iter().enumerate() {
            phi[k] = x[c];
        }
        phi
    }

    /// Free values of the current full vector.
    pub fn start(&self) -> DVector<f64> {
        DVector::from_iterator(self.free.len(), self.free.iter().map(|&k| self.phi[k]))
    }

    /// Whitened residuals and (optionally) the Jacobian at all-parameter values `phi`.
    pub fn evaluate(&self, phi: &[f64], r: &mut DVector<f64>, mut jac: Option<&mut DMatrix<f64>>) {
        self.evaluate_priors(phi, r, jac.as_deref_mut());
        self.evaluate_poses(phi, r, jac);
    }

    /// Poses `range` into `r` (their rows, from 0) and `jac` (same rows).
    fn evaluate_range(&self, models: &[Prepared], range: std::ops::Range<usize>, r: &mut [f64], mut jac: Option<&mut DMatrix<f64>>) {
        let mut d = ToolDerivatives::new(self.chain);
        let base = self.offsets[range.start];
        for i in range {
            let (a, b) = (self.offsets[i] - base, self.offsets[i + 1] - base);
            let jac = jac.as_deref_mut().map(|j| (j, a, self.free.as_slice()));
            self.loops
                .block(&self.poses[i])
                .evaluate(models, &self.poses[i], &mut d, &mut r[a..b], jac);
        }
    }

    fn evaluate_poses(&self, phi: &[f64], r: &mut DVector<f64>, jac: Option<&mut DMatrix<f64>>) {
        let n = self.free.len();
        let np = self.poses.len();
        let models: Vec<Prepared> = (0..self.chain.tools.len()).map(|t| Prepared::new(self.chain, phi, t)).collect();
        if np < 2 * CHUNK {
            let rows = self.pose_rows();
            self.evaluate_range(&models, 0..np, &mut r.as_mut_slice()[..rows], jac);
            return;
        }
        // Parallel: each chunk of poses fills local residuals and a local Jacobian block.
        let want_jac = jac.is_some();
        let chunks: Vec<(usize, Vec<f64>, Option<DMatrix<f64>>)> = (0..np.div_ceil(CHUNK))
            .into_par_iter()
            .map(|c| {
                let range = c * CHUNK..((c + 1) * CHUNK).min(np);
                let rows = self.offsets[range.end] - self.offsets[range.start];
                let mut rl = vec![0.0; rows];
                let mut local = want_jac.then(|| DMatrix::zeros(rows, n));
                let row0 = self.offsets[range.start];
                self.evaluate_range(&models, range, &mut rl, local.as_mut());
                (row0, rl, local)
            })
            .collect();
        let mut jac = jac;
        for (row0, rl, local) in chunks {
            r.rows_mut(row0, rl.len()).copy_from_slice(&rl);
            if let (Some(jac), Some(local)) = (jac.as_deref_mut(), local) {
                jac.view_mut((row0, 0), (rl.len(), n)).copy_from(&local);
            }
        }
    }
}

impl LeastSquares for CalibrationProblem<'_> {
    fn num_residuals(&self) -> usize {
        self.pose_rows() + self.priors.len()
    }
    fn num_params(&self) -> usize {
        self.free.len()
    }
    fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) -> bool {
        let phi = self.full(x);
        self.evaluate(&phi, r, None);
        r.iter().all(|v| v.is_finite())
    }
    fn jacobian(&self, x: &DVector<f64>, j: &mut DMatrix<f64>) {
        let phi = self.full(x);
        let mut r = DVector::zeros(self.num_residuals());
        self.evaluate(&phi, &mut r, Some(j));
    }
}
