//! The stacked calibration problem: loop-closure blocks over all poses, as whitened
//! residuals and Jacobians in the free parameters.

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use crate::estimate::lm::LeastSquares;
use crate::io::data::PoseRecord;
use crate::loops::Loops;
use crate::model::{Chain, Prepared, ToolDerivatives};

/// Poses per parallel work item; below two chunks the work stays on one thread.
const CHUNK: usize = 128;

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
    /// Input-noise weights: per pose, the inverse Cholesky factor L^-1 of the whitened
    /// residual's covariance I + J_q P J_q^T (see [`input_noise_weights`]), applied to
    /// its rows; `None` for ordinary least squares.
    pub weights: Option<Vec<DMatrix<f64>>>,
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
            weights: None,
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
            let rows = jac.as_deref_mut().map(|j| (j, a, self.free.as_slice()));
            self.loops
                .block(&self.poses[i])
                .evaluate(models, &self.poses[i], &mut d, &mut r[a..b], rows);
            if let Some(w) = &self.weights {
                let w = &w[i];
                let rr = w * DVector::from_column_slice(&r[a..b]);
                r[a..b].copy_from_slice(rr.as_slice());
                if let Some(j) = jac.as_deref_mut() {
                    let rows = j.rows(a, b - a).into_owned();
                    j.rows_mut(a, b - a).copy_from(&(w * rows));
                }
            }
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

/// Input-noise weights (seed 000, weighted least squares with input noise): with the joint
/// readings noisy, P = diag(joint_sigma^2), the whitened loop residual of a pose has
/// covariance I + J_q P J_q^T (J_q its whitened Jacobian in the readings); returns, per
/// pose, L^-1 with L L^T that covariance, evaluated at `phi`.
pub fn input_noise_weights(chain: &Chain, loops: &Loops, poses: &[PoseRecord], phi: &[f64], joint_sigma: &[f64]) -> Vec<DMatrix<f64>> {
    let mut d = ToolDerivatives::new(chain);
    poses
        .iter()
        .map(|p| {
            chain.tool_derivatives(phi, &p.q, p.tool, &mut d);
            let jq = loops.joint_jacobian(phi, p, &d);
            let c = jq.nrows();
            let mut jp = jq.clone();
            for (j, s) in joint_sigma.iter().enumerate() {
                jp.column_mut(j).scale_mut(*s);
            }
            let cov = DMatrix::<f64>::identity(c, c) + &jp * jp.transpose();
            match cov.cholesky() {
                Some(ch) => {
                    let l = ch.l();
                    l.try_inverse().unwrap_or_else(|| DMatrix::identity(c, c))
                }
                None => DMatrix::identity(c, c),
            }
        })
        .collect()
}

/// Stacks a block of rows [a; b] under a triangular factor and re-triangularises:
/// returns the n x n factor R of [r_acc; a] and the first n entries of Q^T [q_acc; b].
fn stack_rows(acc: Option<(DMatrix<f64>, DVector<f64>)>, a: DMatrix<f64>, b: DVector<f64>) -> (DMatrix<f64>, DVector<f64>) {
    let n = a.ncols();
    let (m, rhs) = match acc {
        Some((r, q)) => {
            let rows = r.nrows() + a.nrows();
            let mut m = DMatrix::zeros(rows.max(n), n);
            m.view_mut((0, 0), (r.nrows(), n)).copy_from(&r);
            m.view_mut((r.nrows(), 0), (a.nrows(), n)).copy_from(&a);
            let mut rhs = DVector::zeros(rows.max(n));
            rhs.rows_mut(0, q.len()).copy_from(&q);
            rhs.rows_mut(q.len(), b.len()).copy_from(&b);
            (m, rhs)
        }
        None => {
            let rows = a.nrows();
            let mut m = DMatrix::zeros(rows.max(n), n);
            m.view_mut((0, 0), (rows, n)).copy_from(&a);
            let mut rhs = DVector::zeros(rows.max(n));
            rhs.rows_mut(0, rows).copy_from(&b);
            (m, rhs)
        }
    };
    let qr = m.qr();
    let mut rhs = rhs;
    qr.q_tr_mul(&mut rhs);
    (qr.r(), rhs.rows(0, n).into_owned())
}

/// Poses per block of the streaming QR.
const QR_CHUNK: usize = 64;

impl CalibrationProblem<'_> {
    /// The triangular factor R of the whitened Jacobian J = Q R at all-parameter values
    /// `phi` and Q^T r for residuals `r`, accumulated block by block (a tall-skinny QR:
    /// each block of poses is stacked under the running R and re-triangularised, blocks
    /// reduced in parallel), so that J is never formed: memory O(n^2 + block), and the
    /// same factor up to row signs as a QR of the whole J.
    pub fn factor_at(&self, phi: &[f64], r: &DVector<f64>) -> (DMatrix<f64>, DVector<f64>) {
        let n = self.free.len();
        let np = self.poses.len();
        let models: Vec<Prepared> = (0..self.chain.tools.len()).map(|t| Prepared::new(self.chain, phi, t)).collect();
        let leaves: Vec<usize> = (0..np.div_ceil(QR_CHUNK)).collect();
        let reduce = |a: Option<(DMatrix<f64>, DVector<f64>)>, b: Option<(DMatrix<f64>, DVector<f64>)>| match (a, b) {
            (Some(a), Some((rb, qb))) => Some(stack_rows(Some(a), rb, qb)),
            (a, None) => a,
            (None, b) => b,
        };
        let leaf = |c: usize| {
            let range = c * QR_CHUNK..((c + 1) * QR_CHUNK).min(np);
            let (r0, r1) = (self.offsets[range.start], self.offsets[range.end]);
            let mut rl = vec![0.0; r1 - r0];
            let mut jl = DMatrix::zeros(r1 - r0, n);
            self.evaluate_range(&models, range, &mut rl, Some(&mut jl));
            Some(stack_rows(None, jl, r.rows(r0, r1 - r0).into_owned()))
        };
        let acc = if np < 4 * QR_CHUNK {
            leaves.into_iter().map(leaf).fold(None, reduce)
        } else {
            leaves.into_par_iter().map(leaf).reduce(|| None, reduce)
        };
        let mut acc = acc.unwrap_or_else(|| (DMatrix::zeros(n, n), DVector::zeros(n)));
        if !self.priors.is_empty() {
            let row0 = self.pose_rows();
            let mut jp = DMatrix::zeros(self.priors.len(), n);
            for (i, &(k, _, s)) in self.priors.iter().enumerate() {
                if let Some(col) = self.free.iter().position(|&f| f == k) {
                    jp[(i, col)] = 1.0 / s;
                }
            }
            acc = stack_rows(Some(acc), jp, r.rows(row0, self.priors.len()).into_owned());
        }
        acc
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
    fn r_factor(&self, x: &DVector<f64>, r: &DVector<f64>) -> Option<(DMatrix<f64>, DVector<f64>)> {
        Some(self.factor_at(&self.full(x), r))
    }
    fn jacobian(&self, x: &DVector<f64>, j: &mut DMatrix<f64>) {
        let phi = self.full(x);
        let mut r = DVector::zeros(self.num_residuals());
        self.evaluate(&phi, &mut r, Some(j));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::setup;
    use crate::loops::Block;
    use crate::sim::{simulate, SimOptions};

    /// The streaming factor reproduces the normal-equation quantities of the full
    /// Jacobian (R^T R = J^T J, R^T Q^T r = J^T r), with and without priors, serial and
    /// parallel.
    #[test]
    fn streaming_factor_matches_the_full_jacobian() {
        let text = include_str!("../../../examples/puma560/setup.toml");
        let s = setup::parse(text, std::path::Path::new("examples/puma560/setup.toml")).unwrap();
        for poses in [30, 700] {
            let sim = simulate(
                &s,
                &SimOptions {
                    poses,
                    ..Default::default()
                },
            );
            let (chain, layout) = s.robot.build();
            let loops = Block::from_measurement(&s.measurement);
            let free: Vec<usize> = (6..20).collect();
            let mut p = CalibrationProblem::new(&chain, &loops, &sim.calibration, layout.nominal(), free.clone());
            p.priors = vec![(free[2], 0.1, 0.01), (free[5], -0.2, 0.05)];
            let x = p.start();
            let mut r = DVector::zeros(p.num_residuals());
            assert!(p.residuals(&x, &mut r));
            let mut j = DMatrix::zeros(p.num_residuals(), free.len());
            p.jacobian(&x, &mut j);
            let (rf, qtr) = p.r_factor(&x, &r).unwrap();
            let jtj = j.transpose() * &j;
            let rtr = rf.transpose() * &rf;
            assert!((&jtj - &rtr).norm() < 1e-9 * jtj.norm(), "{poses} poses");
            let jtr = j.transpose() * &r;
            assert!((jtr - rf.transpose() * qtr).norm() < 1e-9 * (j.norm() * r.norm()));
        }
    }
}
