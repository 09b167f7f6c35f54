//! The stacked calibration problem: loop-closure blocks over all poses, as whitened
//! residuals and Jacobians in the free parameters, with a priori pseudo-observations and
//! optional input-noise weights (one whitening per measurement row: a row measured at
//! several markers is whitened as one unit). Per-pose structure stays visible (each pose's
//! rows, df/dq, df/dx) for the estimators that need it.

use std::ops::Range;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use crate::campaign::{measurement_rows, PoseRecord};
use crate::lm::LeastSquares;
use crate::loops::Loops;
use crate::model::{FrameDerivatives, Kinematics, Workspace};

mod reuse;
pub use reuse::{Folds, Pass};

/// Poses per parallel work item.
const CHUNK: usize = 128;

/// Poses times model parameters below which a pass over the poses stays on one thread
/// (waking another costs more than it saves): about 250 poses of a 6-joint chain with base
/// and tool, 900 of the planar arm.
const PARALLEL_WORK: usize = 8192;

/// An a priori pseudo-observation: residual (phi_k - centre) / sigma.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prior {
    /// Parameter index.
    pub index: usize,
    /// A priori value.
    pub centre: f64,
    /// A priori standard deviation.
    pub sigma: f64,
}

/// Calibration as a least-squares problem in the free parameters.
pub struct CalibrationProblem<'a> {
    /// The kinematic model.
    pub model: &'a dyn Kinematics,
    /// The loops (instrument or constraint blocks) the poses belong to.
    pub loops: &'a Loops,
    /// The poses.
    pub poses: &'a [PoseRecord],
    /// Values of all parameters; the free ones are overwritten by the iterate.
    pub phi: Vec<f64>,
    /// Indices (into phi) of the free parameters.
    pub free: Vec<usize>,
    /// A priori pseudo-observations, rows after the poses' rows (free parameters only).
    pub priors: Vec<Prior>,
    /// First residual row of each pose, and the total after the last.
    offsets: Vec<usize>,
    /// Input-noise weights: per measurement row (consecutive poses, in order), the inverse
    /// Cholesky factor L^-1 of its stacked whitened residual's covariance
    /// I + J_q P J_q^T (see [`input_noise_weights`]), applied to the row's rows together;
    /// poses in no unit are unweighted; `None` for ordinary least squares.
    pub weights: Option<Vec<RowWeight>>,
    /// Robust-loss weights: per pose, sqrt(w_i) of iteratively reweighted least squares
    /// ([`crate::estimate::robust`]), multiplying its rows after `weights`; `None` for a
    /// plain (linear) loss.
    pub robust: Option<Vec<f64>>,
    /// The normal equations of the poses' rows kept from the last residual evaluation, for
    /// the factor that usually follows at the same point ([`GramCache`]).
    gram: Mutex<Option<GramCache>>,
    /// Whether residual evaluations also form the normal equations (cleared once they
    /// proved too ill-conditioned to be used).
    fuse: AtomicBool,
    /// An earlier pass for the first residual evaluation, if it is at the same point
    /// ([`Self::prime`]).
    primed: Mutex<Option<Pass>>,
    /// Passes over the poses made so far ([`Self::passes`]).
    passes: AtomicUsize,
    /// Folds whose normal equations the final evaluation of a solve also sums
    /// ([`crate::lm::LeastSquares::final_residuals`], [`Self::take_final_folds`]).
    pub sum_folds: Option<Arc<Folds>>,
    /// The folds' sums of the last final evaluation, at its values.
    final_folds: Mutex<Option<(Vec<f64>, Vec<FoldSums>)>>,
}

/// The input-noise whitening of one measurement row ([`input_noise_weights`]).
#[derive(Debug, Clone, PartialEq)]
pub struct RowWeight {
    /// The row's records (consecutive indices into the poses).
    pub poses: Range<usize>,
    /// L^-1, L L^T the covariance of the records' stacked whitened residuals (square, the
    /// records' rows).
    pub factor: DMatrix<f64>,
}

/// Multiplies residual rows `r` and (optionally) Jacobian rows `jac` (the matrix and its
/// first row) by a row's whitening factor `w`.
fn whiten(w: &DMatrix<f64>, r: &mut [f64], jac: Option<(&mut DMatrix<f64>, usize)>) {
    let rr = w * DVector::from_column_slice(r);
    r.copy_from_slice(rr.as_slice());
    if let Some((j, a)) = jac {
        let rows = j.rows(a, r.len()).into_owned();
        j.rows_mut(a, r.len()).copy_from(&(w * rows));
    }
}

/// J^T J and J^T r of the poses' rows at values `phi` and residuals with `fingerprint`:
/// Levenberg–Marquardt evaluates the residuals at a trial point and, when the step is
/// accepted (most are), factors the Jacobian at that same point next, so one pass over the
/// poses serves both.
struct GramCache {
    phi: Vec<f64>,
    fingerprint: u64,
    gram: DMatrix<f64>,
    jtr: DVector<f64>,
}

/// One fold's share of the normal equations ([`CalibrationProblem::fold_normal_equations`]).
#[derive(Debug, Clone)]
pub struct FoldSums {
    /// J_f^T J_f (free x free).
    pub gram: DMatrix<f64>,
    /// J_f^T r_f.
    pub jtr: DVector<f64>,
    /// r_f^T r_f.
    pub rtr: f64,
    /// Rows of the fold.
    pub rows: usize,
}

impl FoldSums {
    fn zeros(n: usize) -> Self {
        FoldSums {
            gram: DMatrix::zeros(n, n),
            jtr: DVector::zeros(n),
            rtr: 0.0,
            rows: 0,
        }
    }
}

/// A hash of the bits of `r` (which residual vector a cached J^T r belongs to).
fn fingerprint(r: &[f64]) -> u64 {
    r.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, v| {
        (h ^ v.to_bits()).wrapping_mul(0x0100_0000_01b3).rotate_left(5)
    })
}

impl<'a> CalibrationProblem<'a> {
    /// A problem without priors or weights.
    pub fn new(model: &'a dyn Kinematics, loops: &'a Loops, poses: &'a [PoseRecord], phi: Vec<f64>, free: Vec<usize>) -> Self {
        let mut offsets = Vec::with_capacity(poses.len() + 1);
        let mut row = 0;
        for p in poses {
            offsets.push(row);
            row += loops.block(p).equations();
        }
        offsets.push(row);
        Self::assembled(model, loops, poses, phi, free, offsets)
    }

    /// The same problem at other values and free parameters (priors and weights kept).
    pub fn with(&self, phi: Vec<f64>, free: Vec<usize>) -> Self {
        CalibrationProblem {
            priors: self.priors.clone(),
            weights: self.weights.clone(),
            robust: self.robust.clone(),
            ..Self::assembled(self.model, self.loops, self.poses, phi, free, self.offsets.clone())
        }
    }

    /// A problem with the poses' row `offsets`, without priors or weights, nothing cached.
    fn assembled(
        model: &'a dyn Kinematics,
        loops: &'a Loops,
        poses: &'a [PoseRecord],
        phi: Vec<f64>,
        free: Vec<usize>,
        offsets: Vec<usize>,
    ) -> Self {
        CalibrationProblem {
            model,
            loops,
            poses,
            phi,
            free,
            priors: vec![],
            offsets,
            weights: None,
            robust: None,
            gram: Mutex::new(None),
            fuse: AtomicBool::new(true),
            primed: Mutex::new(None),
            passes: AtomicUsize::new(0),
            sum_folds: None,
            final_folds: Mutex::new(None),
        }
    }

    /// Whether residual evaluations also form the normal equations: the fusion is on (not
    /// switched off by ill-conditioning) and there are free parameters and rows enough.
    fn fuses(&self) -> bool {
        self.fuse.load(Ordering::Relaxed) && !self.free.is_empty() && self.pose_rows() >= self.free.len()
    }

    /// Passes over the poses this problem has made (each evaluation of their residuals, with
    /// or without derivatives, counts one): what an evaluation kept or reused saves.
    pub fn passes(&self) -> usize {
        self.passes.load(Ordering::Relaxed)
    }

    /// The model at `phi` for one pass over the poses (counted, [`Self::passes`]).
    fn pass_workspace<'w>(&'w self, phi: &'w [f64]) -> Box<dyn Workspace + 'w> {
        self.passes.fetch_add(1, Ordering::Relaxed);
        self.model.workspace(phi)
    }

    /// Residual rows of the poses (before the priors' rows).
    pub fn pose_rows(&self) -> usize {
        self.offsets[self.poses.len()]
    }

    /// Whether a pass over the poses is worth splitting between threads ([`PARALLEL_WORK`]).
    fn worth_parallel(&self) -> bool {
        self.poses.len() * self.model.num_params().max(1) >= PARALLEL_WORK
    }

    /// [`ordered_fold`] over `items`, in parallel when the pass is worth it.
    fn fold_in_order<I: Send, A: Send>(
        &self,
        items: impl ExactSizeIterator<Item = I>,
        zero: impl Fn() -> A + Sync,
        fold: impl Fn(A, I) -> A + Sync,
        combine: impl Fn(A, A) -> A,
    ) -> A {
        ordered_fold(items, self.worth_parallel(), zero, fold, combine)
    }

    /// Rows `range` of pose `i`.
    pub fn rows_of(&self, i: usize) -> Range<usize> {
        self.offsets[i]..self.offsets[i + 1]
    }

    /// The priors' rows of the Jacobian (priors x free): 1 / sigma in the prior's column.
    pub fn prior_jacobian(&self) -> DMatrix<f64> {
        let mut jp = DMatrix::zeros(self.priors.len(), self.free.len());
        for (i, p) in self.priors.iter().enumerate() {
            if let Some(col) = self.free.iter().position(|&f| f == p.index) {
                jp[(i, col)] = 1.0 / p.sigma;
            }
        }
        jp
    }

    /// Writes the prior rows (after the poses' rows).
    fn evaluate_priors(&self, phi: &[f64], r: &mut DVector<f64>, jac: Option<&mut DMatrix<f64>>) {
        let row0 = self.pose_rows();
        for (i, p) in self.priors.iter().enumerate() {
            r[row0 + i] = (phi[p.index] - p.centre) / p.sigma;
        }
        if let Some(jac) = jac {
            jac.rows_mut(row0, self.priors.len()).copy_from(&self.prior_jacobian());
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

    /// Whitened residuals at `phi` (poses, then priors).
    pub fn residuals_at(&self, phi: &[f64]) -> DVector<f64> {
        let mut r = DVector::zeros(self.num_residuals());
        self.evaluate(phi, &mut r, None);
        r
    }

    /// Poses `range` into `r` (their rows, from 0) and `jac` (same rows). With input-noise
    /// weights each measurement row is whitened whole: a row that straddles an end of
    /// `range` (the parallel and block-wise passes split the poses in fixed ranges) is
    /// evaluated whole here and only its rows inside `range` kept.
    fn evaluate_range(&self, ws: &dyn Workspace, range: Range<usize>, r: &mut [f64], mut jac: Option<&mut DMatrix<f64>>) {
        let mut d = FrameDerivatives::for_model(self.model);
        let base = self.offsets[range.start];
        let units = self.weights.as_deref().unwrap_or(&[]);
        let mut k = units.partition_point(|u| u.poses.end <= range.start);
        let mut i = range.start;
        while i < range.end {
            while k < units.len() && units[k].poses.end <= i {
                k += 1;
            }
            match units.get(k).filter(|u| u.poses.start <= i) {
                Some(u) => {
                    self.evaluate_row(ws, &mut d, u, &range, r, jac.as_deref_mut());
                    i = u.poses.end;
                }
                None => {
                    let (a, b) = (self.offsets[i] - base, self.offsets[i + 1] - base);
                    self.evaluate_pose(ws, &mut d, i, &mut r[a..b], jac.as_deref_mut().map(|j| (j, a)));
                    i += 1;
                }
            }
        }
        if let Some(w) = &self.robust {
            for i in range {
                let (a, b) = (self.offsets[i] - base, self.offsets[i + 1] - base);
                let w = w[i];
                r[a..b].iter_mut().for_each(|v| *v *= w);
                if let Some(j) = jac.as_deref_mut() {
                    j.rows_mut(a, b - a).scale_mut(w);
                }
            }
        }
    }

    /// Pose `i`'s unweighted rows into `r` and (optionally) `jac` from its row given.
    fn evaluate_pose(
        &self,
        ws: &dyn Workspace,
        d: &mut FrameDerivatives,
        i: usize,
        r: &mut [f64],
        jac: Option<(&mut DMatrix<f64>, usize)>,
    ) {
        let rows = jac.map(|(j, a)| (j, a, self.free.as_slice()));
        self.loops.block(&self.poses[i]).evaluate(ws, &self.poses[i], d, r, rows);
    }

    /// The whitened rows of measurement row `u` inside poses `range` into `r` and `jac`
    /// (rows from `range`'s first; see [`Self::evaluate_range`]).
    fn evaluate_row(
        &self,
        ws: &dyn Workspace,
        d: &mut FrameDerivatives,
        u: &RowWeight,
        range: &Range<usize>,
        r: &mut [f64],
        jac: Option<&mut DMatrix<f64>>,
    ) {
        let base = self.offsets[range.start];
        let (u0, u1) = (self.offsets[u.poses.start], self.offsets[u.poses.end]);
        if range.start <= u.poses.start && u.poses.end <= range.end {
            // Inside: evaluated and whitened in place.
            let mut jac = jac;
            for i in u.poses.clone() {
                let (a, b) = (self.offsets[i] - base, self.offsets[i + 1] - base);
                self.evaluate_pose(ws, d, i, &mut r[a..b], jac.as_deref_mut().map(|j| (j, a)));
            }
            whiten(&u.factor, &mut r[u0 - base..u1 - base], jac.map(|j| (j, u0 - base)));
            return;
        }
        // Straddling: the whole row in scratch, then the rows inside `range` copied out.
        let mut ru = vec![0.0; u1 - u0];
        let mut ju = jac.is_some().then(|| DMatrix::zeros(u1 - u0, self.free.len()));
        for i in u.poses.clone() {
            let (a, b) = (self.offsets[i] - u0, self.offsets[i + 1] - u0);
            self.evaluate_pose(ws, d, i, &mut ru[a..b], ju.as_mut().map(|j| (j, a)));
        }
        whiten(&u.factor, &mut ru, ju.as_mut().map(|j| (j, 0)));
        let (g0, g1) = (
            self.offsets[u.poses.start.max(range.start)],
            self.offsets[u.poses.end.min(range.end)],
        );
        r[g0 - base..g1 - base].copy_from_slice(&ru[g0 - u0..g1 - u0]);
        if let (Some(j), Some(ju)) = (jac, ju) {
            j.rows_mut(g0 - base, g1 - g0).copy_from(&ju.rows(g0 - u0, g1 - g0));
        }
    }

    fn evaluate_poses(&self, phi: &[f64], r: &mut DVector<f64>, jac: Option<&mut DMatrix<f64>>) {
        let n = self.free.len();
        let np = self.poses.len();
        let ws = self.pass_workspace(phi);
        if !self.worth_parallel() {
            let rows = self.pose_rows();
            self.evaluate_range(&*ws, 0..np, &mut r.as_mut_slice()[..rows], jac);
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
                self.evaluate_range(&*ws, range, &mut rl, local.as_mut());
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

    /// J v (poses' rows only) at `phi`, evaluated block by block so that J is never formed.
    pub fn jacobian_times(&self, phi: &[f64], v: &DVector<f64>) -> DVector<f64> {
        let np = self.poses.len();
        let ws = self.pass_workspace(phi);
        let parts: Vec<(usize, DVector<f64>)> = (0..np.div_ceil(QR_CHUNK))
            .into_par_iter()
            .map(|c| {
                let (rows, _, jl) = self.block_jacobian(&*ws, c);
                (rows.start, jl * v)
            })
            .collect();
        let mut out = DVector::zeros(self.pose_rows());
        for (r0, part) in parts {
            out.rows_mut(r0, part.len()).copy_from(&part);
        }
        out
    }
}

/// Input-noise weights (seed 000, section 5, weighted least squares with input noise):
/// with the joint readings noisy, P = diag(joint_sigma^2), the whitened loop residual of a
/// pose has covariance I + J_q P J_q^T (J_q its whitened Jacobian in the readings). The
/// records of one measurement row ([`measurement_rows`]: one joint reading seen at several
/// markers) share that reading's noise, so their stacked residual has covariance
/// I + J_q,row P J_q,row^T with J_q,row their J_q stacked (3k x n for k markers): returns,
/// per row, L^-1 with L L^T that covariance, evaluated at `phi` (the identity where it is
/// not positive definite).
pub fn input_noise_weights(
    model: &dyn Kinematics,
    loops: &Loops,
    poses: &[PoseRecord],
    phi: &[f64],
    joint_sigma: &[f64],
) -> Vec<RowWeight> {
    let ws = model.workspace(phi);
    let mut d = FrameDerivatives::for_model(model);
    measurement_rows(poses)
        .into_iter()
        .map(|row| {
            let parts: Vec<DMatrix<f64>> = poses[row.clone()]
                .iter()
                .map(|p| {
                    ws.derivatives_dirs(&p.q, p.dirs, p.tool, &mut d);
                    loops.joint_jacobian(phi, p, &d)
                })
                .collect();
            let c: usize = parts.iter().map(|j| j.nrows()).sum();
            let n = parts.first().map_or(0, |j| j.ncols());
            let mut jp = DMatrix::zeros(c, n);
            let mut at = 0;
            for j in &parts {
                jp.view_mut((at, 0), (j.nrows(), n)).copy_from(j);
                at += j.nrows();
            }
            for (j, s) in joint_sigma.iter().enumerate() {
                jp.column_mut(j).scale_mut(*s);
            }
            let cov = DMatrix::<f64>::identity(c, c) + &jp * jp.transpose();
            let factor = match cov.cholesky() {
                Some(ch) => {
                    let l = ch.l();
                    l.try_inverse().unwrap_or_else(|| DMatrix::identity(c, c))
                }
                None => DMatrix::identity(c, c),
            };
            RowWeight { poses: row, factor }
        })
        .collect()
}

/// Whether A = L L^T certainly has its smallest eigenvalue at least `limit`: it is at least
/// 1 / tr(A^-1) = 1 / |L^-1|_F^2 (A^-1 = L^-T L^-1), a triangular inverse instead of the
/// eigenvalues. At most n times pessimistic: `false` leaves the decision to them.
fn smallest_eigenvalue_at_least(l: &DMatrix<f64>, limit: f64) -> bool {
    let n = l.nrows();
    l.solve_lower_triangular(&DMatrix::identity(n, n))
        .is_some_and(|inverse| inverse.norm_squared() * limit <= 1.0)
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
        None if a.nrows() >= n => (a, b),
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

/// Partial results of a pass over the blocks: a fixed number, so that the grouping of every
/// floating-point sum depends on the number of blocks alone, not on threads or timing
/// (rayon's `reduce` splits where work is stolen: a campaign's results differed in the last
/// digits from run to run).
const PARTIALS: usize = 64;

/// `items` folded in [`PARTIALS`] runs of consecutive items (each run from `zero`, in
/// parallel when `parallel`), the runs' results then combined in order: the same sums in
/// the same order on any number of threads.
fn ordered_fold<I: Send, A: Send>(
    items: impl ExactSizeIterator<Item = I>,
    parallel: bool,
    zero: impl Fn() -> A + Sync,
    fold: impl Fn(A, I) -> A + Sync,
    combine: impl Fn(A, A) -> A,
) -> A {
    let per_run = items.len().div_ceil(PARTIALS).max(1);
    let mut runs: Vec<Vec<I>> = Vec::with_capacity(PARTIALS);
    let mut items = items.peekable();
    while items.peek().is_some() {
        runs.push(items.by_ref().take(per_run).collect());
    }
    let fold_run = |run: Vec<I>| run.into_iter().fold(zero(), &fold);
    let partials: Vec<A> = if parallel {
        runs.into_par_iter().map(fold_run).collect()
    } else {
        runs.into_iter().map(fold_run).collect()
    };
    partials.into_iter().reduce(combine).unwrap_or_else(zero)
}

/// Smallest rank tolerance (relative part of a column outside the others' span) that
/// [`CalibrationProblem::gram_root_at`] resolves with a wide margin (its rounding is about
/// 1.5e-8); below it rank decisions use the Householder factor.
pub const GRAM_RANK_TOLERANCE: f64 = 1e-7;

/// Smallest eigenvalue of the column-scaled normal matrix for which R is taken from the
/// normal equations (1/cond(J)^2: cond(J) up to 10^4).
pub const NORMAL_PIVOT: f64 = 1e-8;

impl CalibrationProblem<'_> {
    /// The triangular factor R of the whitened Jacobian J = Q R at all-parameter values
    /// `phi` and Q^T r for residuals `r`, accumulated block by block (a tall-skinny QR:
    /// each block of poses is stacked under the running R and re-triangularised, blocks
    /// reduced in parallel), so that J is never formed: memory O(n^2 + block), and the
    /// same factor up to row signs as a QR of the whole J. The priors' rows come last.
    pub fn factor_at(&self, phi: &[f64], r: &DVector<f64>) -> (DMatrix<f64>, DVector<f64>) {
        let mut acc = self.data_factor_at(phi, r);
        if !self.priors.is_empty() {
            let row0 = self.pose_rows();
            acc = stack_rows(Some(acc), self.prior_jacobian(), r.rows(row0, self.priors.len()).into_owned());
        }
        acc
    }

    /// As [`Self::factor_at`] for the poses' rows only (`r` may hold just those).
    ///
    /// When the column-scaled normal matrix is well conditioned (its smallest eigenvalue at
    /// least [`NORMAL_PIVOT`], so a condition number of J below about 10^4), R comes from the normal equations: R = L^T D with D^-1 J^T J D^-1 = L L^T,
    /// D = diag(|J_k|), and Q^T r = R^-T J^T r; the relative error of R is then below
    /// cond(J)^2 eps, about 10^-8, while the Gram blocks J_b^T J_b are matrix products
    /// (several times faster than reflections). Otherwise, and for a rank-deficient J, the
    /// Householder QR below, which is exact to eps cond(J).
    pub fn data_factor_at(&self, phi: &[f64], r: &DVector<f64>) -> (DMatrix<f64>, DVector<f64>) {
        match self.normal_factor_at(phi, r) {
            Some(f) => f,
            None => self.householder_factor_at(phi, r),
        }
    }

    /// Each block's rows of `fill` (of [`QR_CHUNK`] poses; all `None` without it), split up
    /// front so that blocks write their residuals in place (nothing per block is kept but
    /// the running sums).
    fn block_slices<'f>(&self, fill: Option<&'f mut [f64]>) -> Vec<Option<&'f mut [f64]>> {
        let leaves = self.poses.len().div_ceil(QR_CHUNK);
        let mut outs: Vec<Option<&mut [f64]>> = Vec::with_capacity(leaves);
        match fill {
            Some(mut rest) => {
                for c in 0..leaves {
                    let poses = self.block_poses(c);
                    let rows = self.offsets[poses.end] - self.offsets[poses.start];
                    let (head, tail) = std::mem::take(&mut rest).split_at_mut(rows);
                    outs.push(Some(head));
                    rest = tail;
                }
            }
            None => outs.resize_with(leaves, || None),
        }
        outs
    }

    /// The poses of block `c` of [`QR_CHUNK`].
    fn block_poses(&self, c: usize) -> Range<usize> {
        c * QR_CHUNK..((c + 1) * QR_CHUNK).min(self.poses.len())
    }

    /// Block `c` of [`QR_CHUNK`] poses: its residual rows (indices into the stacked
    /// residual), their whitened residuals and their whitened Jacobian in the free
    /// parameters.
    fn block_jacobian(&self, ws: &dyn Workspace, c: usize) -> (Range<usize>, Vec<f64>, DMatrix<f64>) {
        let range = self.block_poses(c);
        let (r0, r1) = (self.offsets[range.start], self.offsets[range.end]);
        let mut rl = vec![0.0; r1 - r0];
        let mut jl = DMatrix::zeros(r1 - r0, self.free.len());
        self.evaluate_range(ws, range, &mut rl, Some(&mut jl));
        (r0..r1, rl, jl)
    }

    /// R and Q^T r from the normal equations (see [`Self::data_factor_at`]), or `None` when
    /// they are not well enough conditioned.
    fn normal_factor_at(&self, phi: &[f64], r: &DVector<f64>) -> Option<(DMatrix<f64>, DVector<f64>)> {
        let n = self.free.len();
        if n == 0 || self.pose_rows() < n {
            return None;
        }
        let cached = self
            .gram
            .lock()
            .ok()
            .and_then(|mut c| c.take())
            .filter(|c| c.phi == phi && c.fingerprint == fingerprint(&r.as_slice()[..self.pose_rows()]));
        let (gram, jtr) = match cached {
            Some(c) => (c.gram, c.jtr),
            None => self.normal_equations(phi, Some(r.as_slice()), None),
        };
        let factor = self.normal_factor_from(&gram, &jtr);
        if factor.is_none() {
            self.fuse.store(false, Ordering::Relaxed);
        }
        factor
    }

    /// J^T J and J^T r of the poses' rows at `phi`, block by block; with `fill`, the
    /// residuals are evaluated in the same pass and written there (then `r` is unused).
    fn normal_equations(&self, phi: &[f64], r: Option<&[f64]>, fill: Option<&mut [f64]>) -> (DMatrix<f64>, DVector<f64>) {
        let n = self.free.len();
        let ws = self.pass_workspace(phi);
        let ws = &*ws;
        let outs = self.block_slices(fill);
        let fills = outs.iter().any(Option::is_some);
        let leaf = |(c, out): (usize, Option<&mut [f64]>)| {
            let range = self.block_poses(c);
            let (r0, r1) = (self.offsets[range.start], self.offsets[range.end]);
            let mut local = Vec::new();
            let rows = out.unwrap_or_else(|| {
                local.resize(r1 - r0, 0.0);
                &mut local[..]
            });
            let mut jl = DMatrix::zeros(r1 - r0, n);
            self.evaluate_range(ws, range, rows, Some(&mut jl));
            let jt = jl.transpose();
            let residuals = if fills { Some(&rows[..]) } else { r.map(|r| &r[r0..r1]) };
            let jtr = residuals.map_or_else(|| DVector::zeros(n), |v| &jt * DVector::from_column_slice(v));
            (&jt * &jl, jtr)
        };
        let add = |(ga, ba): (DMatrix<f64>, DVector<f64>), (gb, bb): (DMatrix<f64>, DVector<f64>)| (ga + gb, ba + bb);
        let zero = || (DMatrix::zeros(n, n), DVector::zeros(n));
        self.fold_in_order(outs.into_iter().enumerate(), zero, |acc, item| add(acc, leaf(item)), add)
    }

    /// The normal equations of the poses' rows at `phi` split into folds: for each fold f,
    /// (J_f^T J_f, J_f^T r_f, r_f^T r_f, rows) over the poses `fold(i) == f` (the pieces of
    /// k-fold cross-validation, [`crate::calibrate::cross_validation`]). One pass over the
    /// poses, block by block; a pose's rows carry the problem's weights.
    pub fn fold_normal_equations(&self, phi: &[f64], folds: usize, fold: &(dyn Fn(usize) -> usize + Sync)) -> Vec<FoldSums> {
        self.fold_sums(phi, folds, fold, None)
    }

    /// [`Self::fold_normal_equations`]; with `fill`, the residuals are written there in the
    /// same pass.
    fn fold_sums(&self, phi: &[f64], folds: usize, fold: &(dyn Fn(usize) -> usize + Sync), fill: Option<&mut [f64]>) -> Vec<FoldSums> {
        let n = self.free.len();
        let ws = self.pass_workspace(phi);
        let ws = &*ws;
        let zero = || vec![FoldSums::zeros(n); folds];
        // Adds block `c` of [`QR_CHUNK`] poses to the running sums (one set per worker,
        // not per block: the folds' Grams are n x n each), its residuals to `out`.
        let add_block = |mut sums: Vec<FoldSums>, (c, out): (usize, Option<&mut [f64]>)| {
            let (rows, rl, jl) = self.block_jacobian(ws, c);
            if let Some(out) = out {
                out.copy_from_slice(&rl);
            }
            let r0 = rows.start;
            // The block's rows gathered fold by fold, so that each fold's share is one
            // product of a contiguous slice.
            let mut order: Vec<usize> = self.block_poses(c).collect();
            order.sort_by_key(|&i| fold(i));
            let rows_of = |i: usize| self.offsets[i] - r0..self.offsets[i + 1] - r0;
            let gathered: Vec<usize> = order.iter().flat_map(|&i| rows_of(i)).collect();
            let jg = jl.select_rows(gathered.iter());
            // Transposed once, so that each share is a plain product (`gemm` goes through
            // matrixmultiply; `gemm_tr` would take column dot products).
            let jgt = jg.transpose();
            let rg = DVector::from_iterator(gathered.len(), gathered.iter().map(|&k| rl[k]));
            let mut at = 0;
            for group in order.chunk_by(|&a, &b| fold(a) == fold(b)) {
                let len: usize = group.iter().map(|&i| rows_of(i).len()).sum();
                if len > 0 {
                    let s = &mut sums[fold(group[0])];
                    let cols = jgt.columns(at, len);
                    let res = rg.rows(at, len);
                    s.gram.gemm(1.0, &cols, &jg.rows(at, len), 1.0);
                    s.jtr.gemv(1.0, &cols, &res, 1.0);
                    s.rtr += res.norm_squared();
                    s.rows += len;
                }
                at += len;
            }
            sums
        };
        let add = |mut a: Vec<FoldSums>, b: Vec<FoldSums>| {
            for (x, y) in a.iter_mut().zip(b) {
                x.gram += y.gram;
                x.jtr += y.jtr;
                x.rtr += y.rtr;
                x.rows += y.rows;
            }
            a
        };
        self.fold_in_order(self.block_slices(fill).into_iter().enumerate(), zero, add_block, add)
    }

    /// R and Q^T r from the normal equations `gram`, `jtr` (see [`Self::data_factor_at`]).
    fn normal_factor_from(&self, gram: &DMatrix<f64>, jtr: &DVector<f64>) -> Option<(DMatrix<f64>, DVector<f64>)> {
        let n = self.free.len();
        let d = DVector::from_iterator(n, (0..n).map(|k| gram[(k, k)].sqrt()));
        if !d.iter().all(|v| v.is_finite() && *v > 0.0) {
            return None;
        }
        let scaled = DMatrix::from_fn(n, n, |i, j| gram[(i, j)] / (d[i] * d[j]));
        // A matrix that is not positive definite has no Cholesky factor (and its smallest
        // eigenvalue is below the pivot limit).
        let l = scaled.clone().cholesky()?.unpack();
        // The smallest eigenvalue decides, not a Cholesky pivot (a pivot can be far larger);
        // most problems are certified without it.
        if !smallest_eigenvalue_at_least(&l, NORMAL_PIVOT) && scaled.symmetric_eigenvalues().min() < NORMAL_PIVOT {
            return None;
        }
        let mut rf = l.transpose();
        for j in 0..n {
            rf.column_mut(j).scale_mut(d[j]);
        }
        let qtr = rf.tr_solve_upper_triangular(jtr)?;
        Some((rf, qtr))
    }

    /// A square root S of the Gram matrix J^T J of the poses' whitened rows at `phi`
    /// (S^T S = J^T J), for rank decisions: S = Λ^(1/2) V^T D from the eigen-decomposition
    /// V Λ V^T of the column-scaled Gram D^-1 J^T J D^-1 (D = diag(|J_k|); rounding's tiny
    /// negative eigenvalues set to zero). S has the column inner products of R in J = Q R,
    /// so the same decisions, to the Gram's rounding: about sqrt(eps) = 1.5e-8 in the
    /// relative part of a column outside the others' span, which is why it is used only
    /// for tolerances at or above [`GRAM_RANK_TOLERANCE`]. One matrix product per block of
    /// poses instead of their reflections.
    pub fn gram_root_at(&self, phi: &[f64]) -> DMatrix<f64> {
        let (gram, _) = self.normal_equations(phi, None, None);
        Self::gram_root(&gram)
    }

    /// Keeps the normal equations at `phi` of the poses' residual rows `r` for the factor
    /// that usually follows ([`GramCache`]).
    fn keep_normal_equations(&self, phi: Vec<f64>, r: &[f64], gram: DMatrix<f64>, jtr: DVector<f64>) {
        let fingerprint = fingerprint(r);
        if let Ok(mut c) = self.gram.lock() {
            *c = Some(GramCache {
                phi,
                fingerprint,
                gram,
                jtr,
            });
        }
    }

    /// The square root of a Gram matrix (see [`Self::gram_root_at`]).
    fn gram_root(gram: &DMatrix<f64>) -> DMatrix<f64> {
        let n = gram.nrows();
        // Column norms; a column without effect (or not finite) scales by 1, then by 0.
        let d: Vec<f64> = (0..n)
            .map(|k| gram[(k, k)].sqrt())
            .map(|v| if v > 0.0 && v.is_finite() { v } else { 0.0 })
            .collect();
        let unit = |k: usize| if d[k] > 0.0 { d[k] } else { 1.0 };
        let scaled = DMatrix::from_fn(n, n, |i, j| gram[(i, j)] / (unit(i) * unit(j)));
        let eig = scaled.symmetric_eigen();
        let mut root = eig.eigenvectors.transpose();
        for (i, &l) in eig.eigenvalues.iter().enumerate() {
            root.row_mut(i).scale_mut(l.max(0.0).sqrt());
        }
        for (k, &dk) in d.iter().enumerate() {
            root.column_mut(k).scale_mut(dk);
        }
        root
    }

    /// R and Q^T r by the block-wise Householder QR (see [`Self::factor_at`]), whatever
    /// the conditioning: for rank decisions, where J is rank-deficient by design.
    pub fn householder_factor_at(&self, phi: &[f64], r: &DVector<f64>) -> (DMatrix<f64>, DVector<f64>) {
        let n = self.free.len();
        let np = self.poses.len();
        let ws = self.pass_workspace(phi);
        let ws = &*ws;
        let leaves = 0..np.div_ceil(QR_CHUNK);
        let reduce = |a: Option<(DMatrix<f64>, DVector<f64>)>, b: Option<(DMatrix<f64>, DVector<f64>)>| match (a, b) {
            (Some(a), Some((rb, qb))) => Some(stack_rows(Some(a), rb, qb)),
            (a, None) => a,
            (None, b) => b,
        };
        let leaf = |c: usize| {
            let (rows, _, jl) = self.block_jacobian(ws, c);
            Some(stack_rows(None, jl, r.rows(rows.start, rows.len()).into_owned()))
        };
        let acc = self.fold_in_order(leaves, || None, |acc, c| reduce(acc, leaf(c)), reduce);
        acc.unwrap_or_else(|| (DMatrix::zeros(n, n), DVector::zeros(n)))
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
        let rows = self.pose_rows();
        if let Some((residuals, gram, jtr)) = self.take_primed(&phi) {
            // The earlier pass at this point (the rank test's): no pass of its own.
            r.as_mut_slice()[..rows].copy_from_slice(&residuals);
            self.evaluate_priors(&phi, r, None);
            self.keep_normal_equations(phi, &r.as_slice()[..rows], gram, jtr);
        } else if self.fuses() {
            // One pass for the residuals and the normal equations the next factor needs.
            self.evaluate_priors(&phi, r, None);
            let (gram, jtr) = self.normal_equations(&phi, None, Some(&mut r.as_mut_slice()[..rows]));
            self.keep_normal_equations(phi, &r.as_slice()[..rows], gram, jtr);
        } else {
            self.evaluate(&phi, r, None);
        }
        r.iter().all(|v| v.is_finite())
    }
    fn r_factor(&self, x: &DVector<f64>, r: &DVector<f64>) -> Option<(DMatrix<f64>, DVector<f64>)> {
        Some(self.factor_at(&self.full(x), r))
    }
    fn final_residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) -> bool {
        match self.folds_to_sum() {
            Some(folds) => self.final_pass(x, r, &folds),
            None => self.residuals(x, r),
        }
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
    use rand::{Rng, SeedableRng};

    /// The certificate never passes a matrix whose smallest eigenvalue is below the limit,
    /// and passes those well above it: random 26 x 26 SPD matrices Q diag(l) Q^T with
    /// eigenvalues spread over ten decades (seeded).
    #[test]
    fn smallest_eigenvalue_certificate_is_a_lower_bound() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let n = 26;
        let (mut passed, mut below) = (0, 0);
        for trial in 0..300 {
            let q = DMatrix::from_fn(n, n, |_, _| rng.random_range(-1.0..1.0)).qr().q();
            let smallest = 10f64.powf(rng.random_range(-10.0..0.0));
            let l = DVector::from_fn(n, |i, _| if i == 0 { smallest } else { rng.random_range(smallest..1.0) });
            let a = &q * DMatrix::from_diagonal(&l) * q.transpose();
            let a = (&a + a.transpose()) * 0.5;
            let Some(chol) = a.clone().cholesky() else {
                continue;
            };
            let lambda = a.symmetric_eigenvalues().min();
            if smallest_eigenvalue_at_least(&chol.unpack(), NORMAL_PIVOT) {
                assert!(lambda >= NORMAL_PIVOT, "trial {trial}: certified {lambda:e}");
                passed += 1;
            } else {
                assert!(lambda < n as f64 * 10.0 * NORMAL_PIVOT, "trial {trial}: refused {lambda:e}");
            }
            below += usize::from(lambda < NORMAL_PIVOT);
        }
        assert!(below > 30 && passed > 100, "{below} below the limit, {passed} certified");
    }
}
