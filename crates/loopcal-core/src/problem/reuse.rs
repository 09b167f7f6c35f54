//! Work one pass over the poses does for more than its own problem: the rank test's pass
//! as the fit's first evaluation ([`Pass`], [`CalibrationProblem::prime`]), and the fit's
//! final pass summing the cross-validation's folds ([`Folds`],
//! [`CalibrationProblem::sum_folds`]). See docs/design.md, items 20 and 21.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};

use super::{CalibrationProblem, FoldSums, RowWeight};
use crate::loops::Loops;
use crate::model::Kinematics;

/// One pass over the poses at `phi`: their residual rows and normal equations in the
/// parameters `columns` (with the problem's weights). The rank test's pass, at the point
/// where the fit then starts, serves as the fit's first evaluation
/// ([`CalibrationProblem::prime`]): one pass over the poses fewer. The model, loops and
/// poses are known by address (a lifetime here would make every problem invariant in its
/// own): a pass is made and used while its caller's borrow of the poses stays alive.
pub struct Pass {
    /// Addresses of the model, the loops and the first pose, and the number of poses.
    of: (usize, usize, usize, usize),
    weights: Option<Vec<RowWeight>>,
    robust: Option<Vec<f64>>,
    phi: Vec<f64>,
    columns: Vec<usize>,
    residuals: Vec<f64>,
    gram: DMatrix<f64>,
    jtr: DVector<f64>,
}

impl Pass {
    /// The normal equations in parameters `free` (each among the pass's columns), or `None`.
    fn restricted(&self, free: &[usize]) -> Option<(DMatrix<f64>, DVector<f64>)> {
        let at: Vec<usize> = free
            .iter()
            .map(|k| self.columns.iter().position(|c| c == k))
            .collect::<Option<_>>()?;
        let n = at.len();
        Some((
            DMatrix::from_fn(n, n, |i, j| self.gram[(at[i], at[j])]),
            DVector::from_fn(n, |i, _| self.jtr[at[i]]),
        ))
    }
}

/// The folds of k-fold cross-validation: each pose's fold and their number. A problem given
/// them ([`CalibrationProblem::sum_folds`]) sums the folds' normal equations in its final
/// evaluation too, so that the cross-validation about the fit needs no pass of its own.
#[derive(Debug, Clone, PartialEq)]
pub struct Folds {
    /// Fold of each pose.
    pub of_pose: Vec<usize>,
    /// Number of folds.
    pub count: usize,
}

impl CalibrationProblem<'_> {
    /// [`Self::gram_root_at`], with the pass it came from (residuals and J^T r formed in
    /// the same pass) for a later problem starting at `phi` ([`Self::prime`]).
    pub fn gram_root_and_pass_at(&self, phi: &[f64]) -> (DMatrix<f64>, Pass) {
        let mut residuals = vec![0.0; self.pose_rows()];
        let (gram, jtr) = self.normal_equations(phi, None, Some(&mut residuals));
        let root = Self::gram_root(&gram);
        let pass = Pass {
            of: self.identity(),
            weights: self.weights.clone(),
            robust: self.robust.clone(),
            phi: phi.to_vec(),
            columns: self.free.clone(),
            residuals,
            gram,
            jtr,
        };
        (root, pass)
    }

    /// Gives the problem an earlier `pass` for its first residual evaluation: used (no pass
    /// over the poses) if that evaluation is at the pass's values, on the same model, loops,
    /// poses and weights, with the free parameters among its columns; dropped otherwise.
    pub fn prime(&self, pass: Pass) {
        if let Ok(mut p) = self.primed.lock() {
            *p = Some(pass);
        }
    }

    /// The primed pass (taken: only the first evaluation may use it) if it applies at
    /// `phi`, as the residual rows and the normal equations in the free parameters.
    pub(super) fn take_primed(&self, phi: &[f64]) -> Option<(Vec<f64>, DMatrix<f64>, DVector<f64>)> {
        let pass = self.primed.lock().ok()?.take()?;
        let same = pass.of == self.identity() && pass.phi == phi && pass.weights == self.weights && pass.robust == self.robust;
        if !same {
            return None;
        }
        let (gram, jtr) = pass.restricted(&self.free)?;
        Some((pass.residuals, gram, jtr))
    }

    /// The model's, the loops' and the first pose's addresses, and the number of poses.
    fn identity(&self) -> (usize, usize, usize, usize) {
        (
            self.model as *const dyn Kinematics as *const () as usize,
            self.loops as *const Loops as usize,
            self.poses.as_ptr() as usize,
            self.poses.len(),
        )
    }

    /// The folds' sums of the final evaluation ([`Self::sum_folds`]) if it was at `at`
    /// (taken).
    pub fn take_final_folds(&self, at: &[f64]) -> Option<Vec<FoldSums>> {
        let (phi, sums) = self.final_folds.lock().ok()?.take()?;
        (phi == at).then_some(sums)
    }

    /// The folds a final evaluation sums ([`Self::sum_folds`]), when its pass can form the
    /// normal equations (those of a problem with no free parameter, or fewer rows than
    /// parameters, or too ill-conditioned for them, cannot).
    pub(super) fn folds_to_sum(&self) -> Option<Arc<Folds>> {
        self.sum_folds.as_ref().filter(|_| self.fuses()).map(Arc::clone)
    }

    /// The final evaluation at `x` with `folds`: one pass for the residuals, the folds'
    /// sums and their total, the normal equations the next factor needs
    /// ([`crate::lm::LeastSquares::final_residuals`]).
    pub(super) fn final_pass(&self, x: &DVector<f64>, r: &mut DVector<f64>, folds: &Folds) -> bool {
        let rows = self.pose_rows();
        let phi = self.full(x);
        self.evaluate_priors(&phi, r, None);
        let sums = self.fold_sums(&phi, folds.count, &|i| folds.of_pose[i], Some(&mut r.as_mut_slice()[..rows]));
        let n = self.free.len();
        let (mut gram, mut jtr) = (DMatrix::zeros(n, n), DVector::zeros(n));
        for f in &sums {
            gram += &f.gram;
            jtr += &f.jtr;
        }
        self.keep_normal_equations(phi.clone(), &r.as_slice()[..rows], gram, jtr);
        if let Ok(mut kept) = self.final_folds.lock() {
            *kept = Some((phi, sums));
        }
        r.iter().all(|v| v.is_finite())
    }
}
