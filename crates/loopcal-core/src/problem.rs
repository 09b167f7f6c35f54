//! The stacked calibration problem: loop-closure blocks over all poses, as whitened
//! residuals and Jacobians in the free parameters.

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use crate::estimate::lm::LeastSquares;
use crate::io::data::PoseRecord;
use crate::loops::Block;
use crate::model::{Chain, Prepared, ToolDerivatives};

/// Poses per parallel work item; below two chunks the work stays on one thread.
const CHUNK: usize = 512;

/// Calibration as a least-squares problem in the free parameters.
pub struct CalibrationProblem<'a> {
    /// The kinematic chain.
    pub chain: &'a Chain,
    /// The block (instrument) of every pose.
    pub block: &'a Block,
    /// The poses.
    pub poses: &'a [PoseRecord],
    /// Values of all parameters; the free ones are overwritten by the iterate.
    pub phi: Vec<f64>,
    /// Indices (into phi) of the free parameters.
    pub free: Vec<usize>,
    /// A priori pseudo-observations (parameter, centre, sigma): residual rows
    /// (phi_k - centre) / sigma after the poses' rows, for free parameters.
    pub priors: Vec<(usize, f64, f64)>,
}

impl<'a> CalibrationProblem<'a> {
    /// A problem without priors.
    pub fn new(chain: &'a Chain, block: &'a Block, poses: &'a [PoseRecord], phi: Vec<f64>, free: Vec<usize>) -> Self {
        CalibrationProblem {
            chain,
            block,
            poses,
            phi,
            free,
            priors: vec![],
        }
    }

    fn pose_rows(&self) -> usize {
        self.poses.len() * self.block.equations()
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

    fn evaluate_poses(&self, phi: &[f64], r: &mut DVector<f64>, mut jac: Option<&mut DMatrix<f64>>) {
        let c = self.block.equations();
        let n = self.free.len();
        let models: Vec<Prepared> = (0..self.chain.tools.len()).map(|t| Prepared::new(self.chain, phi, t)).collect();
        if self.poses.len() < 2 * CHUNK {
            let mut d = ToolDerivatives::new(self.chain);
            for (i, pose) in self.poses.iter().enumerate() {
                let row0 = i * c;
                let jac = jac.as_deref_mut().map(|j| (j, row0, self.free.as_slice()));
                self.block
                    .evaluate(&models, pose, &mut d, &mut r.as_mut_slice()[row0..row0 + c], jac);
            }
            return;
        }
        // Parallel: each chunk fills its own residual slice and a local Jacobian block.
        let want_jac = jac.is_some();
        let blocks: Vec<Option<DMatrix<f64>>> = self
            .poses
            .par_chunks(CHUNK)
            .zip(r.as_mut_slice()[..self.poses.len() * c].par_chunks_mut(CHUNK * c))
            .map(|(poses, rs)| {
                let mut d = ToolDerivatives::new(self.chain);
                let mut local = want_jac.then(|| DMatrix::zeros(poses.len() * c, n));
                for (i, pose) in poses.iter().enumerate() {
                    let jac = local.as_mut().map(|j| (j, i * c, self.free.as_slice()));
                    self.block.evaluate(&models, pose, &mut d, &mut rs[i * c..(i + 1) * c], jac);
                }
                local
            })
            .collect();
        if let Some(jac) = jac {
            for (b, local) in blocks.into_iter().enumerate() {
                if let Some(local) = local {
                    let rows = local.nrows();
                    jac.view_mut((b * CHUNK * c, 0), (rows, n)).copy_from(&local);
                }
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
