//! k-fold cross-validation of candidate parameter sets about one linearisation, for the
//! data-driven selection of `auto` ([`super::data_selection`]).
//!
//! About values phi_L (a fit of some set L) the whitened residuals of every pose are linear
//! in the parameters of the union U of all candidate sets: r(phi) = r_L + J (phi - phi_L).
//! A candidate S holds the parameters of U outside it at their start values h, so
//! phi - phi_L = delta + E_S d, delta = (h - phi_L) outside S and 0 in S. Leaving fold f
//! out, with A = sum_f J_f^T J_f + A_p (priors), g = sum_f J_f^T r_f + g_p, the fit of the
//! other folds solves
//!
//! ```text
//!     (E^T A_-f E) d = -E^T (g_-f + A_-f delta),      A_-f = A - A_f,  g_-f = g - g_f,
//! ```
//!
//! and the held-out fold's sum of squares is r_f^T r_f + 2 x^T g_f + x^T A_f x with
//! x = delta + E d. The score is the held-out sum over all folds per row (the mean squared
//! whitened residual a pose not used for fitting would show), with its standard error
//! from the folds' scatter. Linear least
//! squares makes this exact; about a nonlinear fit it is exact to first order in the moves,
//! which is why the selection re-linearises about its winner.

use nalgebra::{DMatrix, DVector};

use crate::campaign::PoseRecord;
use crate::problem::{CalibrationProblem, FoldSums};

/// Folds of the cross-validation (fewer when there are fewer poses).
pub const FOLDS: usize = 10;

/// Each record's fold: consecutive measured poses (records of one CSV row share a line and
/// stay together) dealt to the folds in turn, so that every fold spans the campaign.
pub fn fold_of_each(poses: &[PoseRecord]) -> (Vec<usize>, usize) {
    let mut distinct = 0;
    let mut last = None;
    let mut pose = Vec::with_capacity(poses.len());
    for p in poses {
        if last != Some((p.line, p.block)) {
            distinct += 1;
            last = Some((p.line, p.block));
        }
        pose.push(distinct - 1);
    }
    let folds = FOLDS.min(distinct).max(1);
    (pose.into_iter().map(|k| k % folds).collect(), folds)
}

/// The folds' normal equations about one point, ready to score any candidate set.
#[derive(Debug, Clone)]
pub struct Linearised {
    /// Parameters (layout indices) of the union, in column order.
    pub union: Vec<usize>,
    /// Per fold: J_f^T J_f, J_f^T r_f, r_f^T r_f over the union's columns.
    pub folds: Vec<FoldSums>,
    /// All folds' and the priors' J^T J and J^T r (the priors are never held out).
    pub total: (DMatrix<f64>, DVector<f64>),
    /// The linearisation point (all parameters).
    pub at: Vec<f64>,
}

impl Linearised {
    /// The folds of `problem` (free parameters: the union; priors: theirs) about `at`.
    pub fn about(problem: &CalibrationProblem, at: &[f64], fold: &[usize], folds: usize) -> Self {
        let sums = problem.fold_normal_equations(at, folds, &|i| fold[i]);
        Self::of_sums(problem, at, sums)
    }

    /// As [`Self::about`], from the folds' sums `sums` about `at` already formed (in the
    /// union's columns, with the problem's weights: the fit's final pass,
    /// [`CalibrationProblem::sum_folds`]).
    pub fn of_sums(problem: &CalibrationProblem, at: &[f64], sums: Vec<FoldSums>) -> Self {
        let jp = problem.prior_jacobian();
        let n = problem.free.len();
        let mut rp = DVector::zeros(jp.nrows());
        for (i, p) in problem.priors.iter().enumerate() {
            rp[i] = (at[p.index] - p.centre) / p.sigma;
        }
        let (mut a, mut g) = if jp.nrows() > 0 {
            (jp.transpose() * &jp, jp.transpose() * rp)
        } else {
            (DMatrix::zeros(n, n), DVector::zeros(n))
        };
        for f in &sums {
            a += &f.gram;
            g += &f.jtr;
        }
        Linearised {
            union: problem.free.clone(),
            folds: sums,
            total: (a, g),
            at: at.to_vec(),
        }
    }

    /// The cross-validated score of candidate `set` (layout indices, a subset of the union)
    /// with the others held at `held` (all parameters); `None` when a fold's fit is
    /// singular.
    pub fn score(&self, set: &[usize], held: &[f64]) -> Option<Score> {
        let n = self.union.len();
        let cols: Vec<usize> = set.iter().filter_map(|k| self.union.iter().position(|u| u == k)).collect();
        if cols.len() != set.len() || cols.is_empty() {
            return None;
        }
        let delta = DVector::from_iterator(
            n,
            self.union
                .iter()
                .enumerate()
                .map(|(c, &k)| if cols.contains(&c) { 0.0 } else { held[k] - self.at[k] }),
        );
        let (a, g) = &self.total;
        // Per fold: its held-out sum of squares and rows.
        let mut per_fold = Vec::with_capacity(self.folds.len());
        for f in self.folds.iter().filter(|f| f.rows > 0) {
            let a_train = a - &f.gram;
            let g_train = g - &f.jtr + &a_train * &delta;
            let m = a_train.select_rows(cols.iter()).select_columns(cols.iter());
            let rhs = -g_train.select_rows(cols.iter());
            let d = solve_scaled(&m, &rhs)?;
            let mut x = delta.clone();
            for (i, &c) in cols.iter().enumerate() {
                x[c] += d[i];
            }
            let held_out = f.rtr + 2.0 * x.dot(&f.jtr) + x.dot(&(&f.gram * &x));
            per_fold.push((held_out.max(0.0), f.rows));
        }
        Score::of(&per_fold)
    }
}

/// A candidate's cross-validation score.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Score {
    /// Held-out sum of squares per row over all folds (whitened): the mean squared
    /// residual of a pose not used for fitting.
    pub mse: f64,
    /// Its standard error from the folds' scatter: sd of the folds' mean squares over
    /// sqrt(folds).
    pub se: f64,
}

impl Score {
    /// From each fold's held-out sum of squares and rows.
    fn of(per_fold: &[(f64, usize)]) -> Option<Score> {
        let rows: usize = per_fold.iter().map(|f| f.1).sum();
        if rows == 0 {
            return None;
        }
        let mse = per_fold.iter().map(|f| f.0).sum::<f64>() / rows as f64;
        let k = per_fold.len() as f64;
        let means: Vec<f64> = per_fold.iter().map(|&(s, r)| s / r as f64).collect();
        let mean = means.iter().sum::<f64>() / k;
        let var = if k > 1.0 {
            means.iter().map(|m| (m - mean).powi(2)).sum::<f64>() / (k - 1.0)
        } else {
            0.0
        };
        Some(Score { mse, se: (var / k).sqrt() })
    }

    /// The RMS residual (whitened).
    pub fn rms(&self) -> f64 {
        self.mse.sqrt()
    }
}

/// Solves the symmetric positive semi-definite `m` x = `b` with its columns scaled to unit
/// diagonal (lengths and angles differ by orders of magnitude): by Cholesky when its pivots
/// are within 1e-5 of each other (a condition number within 1e10), else by the
/// eigen-decomposition:
/// directions with eigenvalues below 1e-12 of the largest (a constraint's gauge, which moves
/// no residual) get no step, the minimum-norm solution. `None` when a column has no
/// effect at all.
fn solve_scaled(m: &DMatrix<f64>, b: &DVector<f64>) -> Option<DVector<f64>> {
    let n = m.nrows();
    let d: Vec<f64> = (0..n).map(|i| m[(i, i)].sqrt()).collect();
    if !d.iter().all(|v| v.is_finite() && *v > 0.0) {
        return None;
    }
    let scaled = DMatrix::from_fn(n, n, |i, j| m[(i, j)] / (d[i] * d[j]));
    let bs = DVector::from_iterator(n, (0..n).map(|i| b[i] / d[i]));
    let unscale = |x: DVector<f64>| DVector::from_iterator(n, (0..n).map(|i| x[i] / d[i]));
    // Cholesky where it is well conditioned (the common case, several times cheaper).
    if let Some(c) = scaled.clone().cholesky() {
        let diag = c.l_dirty().diagonal();
        let (lo, hi) = diag.iter().fold((f64::INFINITY, 0.0f64), |(a, b), &v| (a.min(v), b.max(v)));
        if lo > 1e-5 * hi {
            return Some(unscale(c.solve(&bs)));
        }
    }
    let eig = scaled.symmetric_eigen();
    let top = eig.eigenvalues.iter().cloned().fold(0.0, f64::max);
    let coeffs = eig.eigenvectors.transpose() * &bs;
    let mut x = DVector::zeros(n);
    for (k, &l) in eig.eigenvalues.iter().enumerate() {
        if l > 1e-12 * top {
            x.axpy(coeffs[k] / l, &eig.eigenvectors.column(k), 1.0);
        }
    }
    Some(unscale(x))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::campaign::Reading;

    fn record(line: u32, tool: usize) -> PoseRecord {
        PoseRecord {
            id: line.to_string().into(),
            line,
            q: smallvec::smallvec![0.0],
            reading: Reading::none(),
            tool,
            block: 0,
            target: None,
            joint: None,
            dirs: Default::default(),
        }
    }

    #[test]
    fn records_of_one_row_share_a_fold_and_folds_take_turns() {
        let poses: Vec<PoseRecord> = (0..25u32).flat_map(|l| [record(l + 2, 0), record(l + 2, 1)]).collect();
        let (fold, k) = fold_of_each(&poses);
        assert_eq!(k, FOLDS);
        for pair in fold.chunks(2) {
            assert_eq!(pair[0], pair[1]);
        }
        assert_eq!(fold[0], 0);
        assert_eq!(fold[2], 1);
        assert_eq!(fold[2 * 10], 0);
        let (_, few) = fold_of_each(&poses[..6]);
        assert_eq!(few, 3);
    }

    #[test]
    fn score_pools_the_folds_and_its_error_is_their_scatter() {
        let s = Score::of(&[(4.0, 2), (8.0, 2)]).unwrap();
        assert!((s.mse - 3.0).abs() < 1e-15);
        // Fold means 2 and 4: sd sqrt(2), over sqrt(2) folds.
        assert!((s.se - 1.0).abs() < 1e-15);
        assert!(Score::of(&[]).is_none());
    }

    #[test]
    fn scaled_solve_matches_a_direct_solve_and_steps_nowhere_along_a_gauge() {
        let m = DMatrix::from_row_slice(2, 2, &[4.0e6, 3.0, 3.0, 2.0e-4]);
        let b = DVector::from_vec(vec![1.0, 2.0]);
        let x = solve_scaled(&m, &b).unwrap();
        assert!((&m * &x - &b).norm() < 1e-9 * b.norm());
        // A gauge direction (1, -1) of a singular matrix: the minimum-norm solution.
        let singular = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 1.0]);
        let x = solve_scaled(&singular, &DVector::from_vec(vec![2.0, 2.0])).unwrap();
        assert!((x[0] - 1.0).abs() < 1e-12 && (x[1] - 1.0).abs() < 1e-12);
        assert!(solve_scaled(&DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 0.0]), &b).is_none());
    }
}
