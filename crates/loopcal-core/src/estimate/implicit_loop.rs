//! `implicit-loop`: the maximum-likelihood implicit loop method (Wampler, Hollerbach & Arai
//! 1995; seed 000, section 5.2, equations 16-21). Every reading is noisy: the joint readings
//! (`joint_sigma`), the instrument's reading (its tangent coordinates, with the block's
//! sigmas) and, for a passive constraint without readings, the constraint equation itself
//! (its `sigma`: the contact's error). With y the corrections to all of them scaled by
//! their standard deviations and the parameters' a priori estimates as pseudo-observations
//! (`[priors]`, [`crate::calibrate::priors`]), the method minimises (eqs. 16-17)
//!
//!   chi^2 = sum_i |y_i|^2 + sum_k ((phi_k - mean_k) / sigma_k)^2
//!   subject to g_i(y_i, phi) = f(x_i + S y_i, phi) - y_e,i = 0 for every pose i,
//!
//! f the whitened loop-closure residual of [`crate::loops`], x_i the pose's readings, S
//! their standard deviations, y_e the equation errors of a constraint without readings.
//!
//! Linearised at (y_i, phi) (eq. 18), g_i + J_y (y_i' - y_i) + J_phi dphi = 0 with
//! J_y = dg/dy = [J_q S_q, J_x S_x, -I]. With J_y^T = Q R~ (per pose; here R~ = L^T,
//! L L^T = J_y J_y^T) the smallest correction meeting the linearised constraint is
//! y_i' = Q (E - D dphi), E = Q^T y_i - R~^-T g_i, D = R~^-T J_phi (eqs. 19, 21), and
//! |y_i'|^2 = |E - D dphi|^2: the corrections are eliminated pose by pose (cost linear in
//! the poses) and the parameter step solves the least-squares problem (20)
//! [D; prior rows] dphi ~ [E; prior residuals]. Here the parameter part is solved as the
//! nonlinear problem min_phi sum_i |L_i^-1 (f(x_i + S y_i, phi) - J_qx y_qx,i)|^2 + priors
//! (the frozen linearisation in y, Levenberg–Marquardt on [`CalibrationProblem`]'s
//! weighted rows, which keeps its trust region); then every pose's corrections are
//! re-projected by (21), y_i' = -J_y^T L^-T r_i, and the linearisation is repeated until
//! neither the parameters nor the corrections move. At that fixed point g_i = 0 and
//! y_i lies in the row space of J_y: the first-order conditions of the constrained
//! minimum, so it is the maximum-likelihood estimate, not an approximation of it.
//!
//! The covariance is (sum_i D_i^T D_i + priors)^-1 (the weighted rows' factor), scaled post
//! facto by chi^2 over the degrees of freedom (the default `covariance = "a-posteriori"`).
//! With noise-free joints every sensed reading enters f linearly with unit whitened
//! covariance (L = I) and the method is ordinary least squares (`lm`).
//!
//! The corrected readings use the kind's retraction ([`crate::loops::LoopKind::perturb`])
//! from the measured reading; its df/dx is taken at the corrected reading (the tangent
//! coordinates there, which differ from the measured reading's at second order in the
//! correction, far below the noise).
//!
//! Several markers of one configuration (a measurement row: one joint reading, one
//! instrument reading per marker, a record each, [`measurement_rows`]) are one elimination
//! unit: their loop equations are stacked and the unit's corrections are
//! y = [y_q (shared), y_x of marker 1, ..., y_x of marker k], so J_y has the joint columns
//! of every marker's rows in the same place and L L^T = J_y J_y^T couples the markers' rows
//! (the same algebra, one bigger system per configuration). Treating each marker's record
//! as a pose of its own would count the one joint reading once per marker: with three
//! markers a few cm apart its standard errors understate the scatter (z-score RMS 1.43
//! against the tied 1.00, `tests/implicit_loop_markers.rs`). Each configuration's L^-1 is
//! one [`RowWeight`] of [`CalibrationProblem`], which whitens a row's records together in
//! its block-wise passes, so the cost stays linear in the rows whatever the markers (with
//! one record per configuration these are the per-pose weights, bit for bit the earlier
//! single-record results).

use std::ops::Range;

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use super::{solve_options, Estimator, Input, Report, Run};
use crate::campaign::{measurement_rows, PoseRecord};
use crate::error::{Error, Location, Result as LoopcalResult, Source};
use crate::lm::{levenberg_marquardt, LeastSquares, LmReport};
use crate::loops::Loops;
use crate::model::{FrameDerivatives, Kinematics, Workspace};
use crate::problem::{CalibrationProblem, RowWeight};

/// Most linearisations (outer iterations).
pub const MAX_LINEARISATIONS: usize = 30;

/// A pose's reading Jacobian J_y is rank deficient when its smallest singular value is
/// below this share of its largest.
pub const RANK_TOLERANCE: f64 = 1e-7;

/// Largest relative parameter change (and largest change of a scaled correction) at which
/// the linearisation is taken as settled.
pub const SETTLED: f64 = 1e-9;

/// The `implicit-loop` estimator.
#[derive(Debug)]
pub struct ImplicitLoop;

/// Scaled corrections of one pose: joints, reading coordinates, equation errors.
pub fn correction_len(loops: &Loops, pose: &PoseRecord) -> usize {
    let b = loops.block(pose);
    let nx = b.kind.reading_noise().len();
    pose.q.len() + nx + if nx == 0 { b.equations() } else { 0 }
}

/// The pose with its readings corrected by the scaled corrections `y` (see
/// [`correction_len`]): q + S_q y_q, and the instrument reading moved by S_x y_x in its
/// tangent coordinates.
pub fn corrected(loops: &Loops, pose: &PoseRecord, joint_sigma: &[f64], y: &[f64]) -> PoseRecord {
    let b = loops.block(pose);
    let n = pose.q.len();
    let q = pose.q.iter().zip(joint_sigma).zip(y).map(|((q, s), y)| q + s * y).collect();
    let noise = b.kind.reading_noise();
    let reading = if noise.is_empty() {
        pose.reading.clone()
    } else {
        let dx: Vec<f64> = noise.iter().zip(&y[n..]).map(|(&k, y)| b.noise.of(k) * y).collect();
        b.kind.perturb(&pose.reading, &dx)
    };
    PoseRecord {
        q,
        reading,
        ..pose.clone()
    }
}

/// One pose's constraint at its corrected readings (eq. 18).
#[derive(Debug, Clone)]
pub struct Linearised {
    /// g = f(x + S y, phi) - y_e, whitened (equations).
    pub g: DVector<f64>,
    /// J_y = dg/dy (equations x corrections): [J_q S_q, J_x S_x, -I].
    pub jy: DMatrix<f64>,
}

/// The constraint g and its Jacobian J_y of `pose` at scaled corrections `y`, with the
/// model `ws` at the parameters (`d`: scratch).
pub fn linearise(
    ws: &dyn Workspace,
    loops: &Loops,
    pose: &PoseRecord,
    joint_sigma: &[f64],
    y: &[f64],
    d: &mut FrameDerivatives,
) -> Linearised {
    let b = loops.block(pose);
    let c = b.equations();
    let n = pose.q.len();
    let pc = corrected(loops, pose, joint_sigma, y);
    let mut r = vec![0.0; c];
    let mut none = DMatrix::zeros(c, 0);
    b.evaluate(ws, &pc, d, &mut r, Some((&mut none, 0, &[])));
    let phi = ws.phi();
    let jq = b.joint_jacobian(phi, &pc, d);
    let jx = b.reading_jacobian(phi, &d.frame, &pc);
    let nx = jx.ncols();
    let m = y.len();
    let mut jy = DMatrix::zeros(c, m);
    for (j, s) in joint_sigma.iter().enumerate().take(n) {
        jy.column_mut(j).copy_from(&(jq.column(j) * *s));
    }
    jy.view_mut((0, n), (c, nx)).copy_from(&jx);
    let mut g = DVector::from_vec(r);
    if nx == 0 {
        for i in 0..c {
            jy[(i, n + i)] = -1.0;
            g[i] -= y[n + i];
        }
    }
    Linearised { g, jy }
}

/// A pose's elimination: L^-1 with L L^T = J_y J_y^T (so that R~ = L^T, Q = J_y^T L^-T),
/// or the rank J_y has when it is rank deficient ([`RANK_TOLERANCE`]).
pub fn elimination(jy: &DMatrix<f64>) -> Result<DMatrix<f64>, usize> {
    let c = jy.nrows();
    let sv = jy.clone().singular_values();
    let smax = sv.max();
    let rank = sv.iter().filter(|&&s| s > RANK_TOLERANCE * smax).count();
    if rank < c || smax == 0.0 || !smax.is_finite() {
        return Err(rank);
    }
    let gram = jy * jy.transpose();
    let l = gram.cholesky().ok_or(rank)?.unpack();
    l.try_inverse().ok_or(rank)
}

/// Where a configuration's records find their corrections in its scaled correction
/// vector [y_q (shared, n joints), marker 1's own, ..., marker k's own] (own: the reading's
/// coordinates, or a passive constraint's equation errors; see [`correction_len`]).
#[derive(Debug, Clone)]
pub struct Configuration {
    /// The records (indices into the poses).
    pub poses: Range<usize>,
    /// Joints n.
    pub joints: usize,
    /// Per record, its own corrections' range in the configuration's vector.
    pub own: Vec<Range<usize>>,
}

impl Configuration {
    /// The layout of the records `range` of `poses`.
    pub fn of(loops: &Loops, poses: &[PoseRecord], range: Range<usize>) -> Self {
        let joints = poses[range.start].q.len();
        let mut at = joints;
        let own = poses[range.clone()]
            .iter()
            .map(|p| {
                let len = correction_len(loops, p) - joints;
                at += len;
                at - len..at
            })
            .collect();
        Configuration { poses: range, joints, own }
    }

    /// Length of the configuration's correction vector.
    pub fn len(&self) -> usize {
        self.own.last().map_or(self.joints, |r| r.end)
    }

    /// Whether the configuration has no corrections.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Record `k`'s corrections (the layout of [`correction_len`]) out of the
    /// configuration's `y`: the shared joint part, then its own.
    pub fn record(&self, k: usize, y: &[f64]) -> Vec<f64> {
        y[..self.joints].iter().chain(&y[self.own[k].clone()]).copied().collect()
    }
}

/// The layouts of every configuration of `poses` (its measurement rows,
/// [`measurement_rows`]).
pub fn layouts(loops: &Loops, poses: &[PoseRecord]) -> Vec<Configuration> {
    measurement_rows(poses)
        .into_iter()
        .map(|r| Configuration::of(loops, poses, r))
        .collect()
}

/// One configuration's constraints at its corrected readings, stacked over its records
/// (eq. 18 with the shared joint corrections): g, J_y (the joint columns of every record's
/// rows in the shared columns, each record's own columns in its range) and the constant
/// part J_qx y_qx of the frozen rows (the readings' columns; a passive constraint's
/// equation errors excluded).
pub fn linearise_configuration(
    ws: &dyn Workspace,
    loops: &Loops,
    poses: &[PoseRecord],
    c: &Configuration,
    joint_sigma: &[f64],
    y: &[f64],
    d: &mut FrameDerivatives,
) -> (Linearised, DVector<f64>) {
    let n = c.joints;
    if c.poses.len() == 1 {
        // One record: its own linearisation.
        let pose = &poses[c.poses.start];
        let lin = linearise(ws, loops, pose, joint_sigma, y, d);
        let nqx = n + loops.block(pose).kind.reading_noise().len();
        let part = lin.jy.columns(0, nqx) * DVector::from_column_slice(&y[..nqx]);
        return (lin, part);
    }
    let rows: usize = poses[c.poses.clone()].iter().map(|p| loops.block(p).equations()).sum();
    let mut g = DVector::zeros(rows);
    let mut jy = DMatrix::zeros(rows, c.len());
    let mut part = DVector::zeros(rows);
    let mut r0 = 0;
    for (k, pose) in poses[c.poses.clone()].iter().enumerate() {
        let yk = c.record(k, y);
        let lin = linearise(ws, loops, pose, joint_sigma, &yk, d);
        let m = lin.g.len();
        g.rows_mut(r0, m).copy_from(&lin.g);
        jy.view_mut((r0, 0), (m, n)).copy_from(&lin.jy.columns(0, n));
        let own = c.own[k].clone();
        jy.view_mut((r0, own.start), (m, own.len()))
            .copy_from(&lin.jy.columns(n, own.len()));
        let nqx = n + loops.block(pose).kind.reading_noise().len();
        part.rows_mut(r0, m)
            .copy_from(&(lin.jy.columns(0, nqx) * DVector::from_column_slice(&yk[..nqx])));
        r0 += m;
    }
    (Linearised { g, jy }, part)
}
/// The error naming a configuration (its first record: line and id) whose reading Jacobian
/// has rank `rank`.
fn rank_error(loops: &Loops, poses: &[PoseRecord], c: &Configuration, rank: usize) -> Error {
    let pose = &poses[c.poses.start];
    let b = loops.block(pose);
    let mut loc = Location::of(Source::Calibration);
    if pose.line > 0 {
        loc = loc.line(pose.line());
    }
    let equations: usize = poses[c.poses.clone()].iter().map(|p| loops.block(p).equations()).sum();
    let markers = match c.poses.len() {
        1 => String::new(),
        k => format!(" (its {k} markers' records, which share the joint reading)"),
    };
    Error::input(
        loc,
        format!(
            "pose `{}`{markers}: the `{}` loop equations' Jacobian with respect to the pose's readings (joints, instrument) has rank {rank}, not {equations}: the implicit-loop method cannot correct its readings (a reading that no noise explains, such as an orientation a quarter turn from the model's, or joint_sigma = 0 on joints the equation needs); check the pose, or use \"lm\"",
            pose.id,
            b.kind.name(),
        ),
    )
}

/// A configuration linearised, the constant part of its frozen rows, and its
/// elimination L^-1.
type Eliminated = (Linearised, DVector<f64>, DMatrix<f64>);

/// A configuration whose J_y is rank deficient: its index and J_y's rank.
#[derive(Debug, Clone, Copy)]
struct RankLoss {
    configuration: usize,
    rank: usize,
}

/// Every configuration linearised at (y, phi), in parallel, or the first whose J_y is rank
/// deficient.
fn linearise_all(
    model: &dyn Kinematics,
    loops: &Loops,
    poses: &[PoseRecord],
    configurations: &[Configuration],
    phi: &[f64],
    joint_sigma: &[f64],
    y: &[Vec<f64>],
) -> Result<Vec<Eliminated>, RankLoss> {
    let ws = model.workspace(phi);
    let ws = &*ws;
    let out: Vec<Result<Eliminated, RankLoss>> = (0..configurations.len())
        .into_par_iter()
        .with_min_len(64)
        .map_init(
            || FrameDerivatives::for_model(model),
            |d, i| {
                let (lin, part) = linearise_configuration(ws, loops, poses, &configurations[i], joint_sigma, &y[i], d);
                let w = elimination(&lin.jy).map_err(|rank| RankLoss { configuration: i, rank })?;
                Ok((lin, part, w))
            },
        )
        .collect();
    out.into_iter().collect()
}

/// The linearised parameter problem of one linearisation: the weighted rows
/// L^-1 f(x + S y, phi) of `inner` (at the corrected readings; one whitening per
/// configuration, [`RowWeight`], which couples a configuration's records' rows when it has
/// several) minus the constant L^-1 J_qx y_qx (the robust weights applied to both).
struct Frozen<'a> {
    inner: CalibrationProblem<'a>,
    /// The constant part of each pose's rows (pose rows; the priors' rows get none).
    offset: DVector<f64>,
}

impl LeastSquares for Frozen<'_> {
    fn num_residuals(&self) -> usize {
        self.inner.num_residuals()
    }
    fn num_params(&self) -> usize {
        self.inner.num_params()
    }
    fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) -> bool {
        let ok = self.inner.residuals(x, r);
        let m = self.offset.len();
        let mut rows = r.rows_mut(0, m);
        rows -= &self.offset;
        ok
    }
    fn jacobian(&self, x: &DVector<f64>, j: &mut DMatrix<f64>) {
        self.inner.jacobian(x, j);
    }
    fn r_factor(&self, x: &DVector<f64>, r: &DVector<f64>) -> Option<(DMatrix<f64>, DVector<f64>)> {
        self.inner.r_factor(x, r)
    }
}

/// The robust sqrt-weight of pose `i` (1 without a robust loss).
fn robust_weight(p: &CalibrationProblem, i: usize) -> f64 {
    p.robust.as_ref().map_or(1.0, |w| w[i])
}

/// Checks every configuration's reading Jacobian at the start values: the first
/// rank-deficient one is named ([`ImplicitLoop::check`]).
pub fn check_readings(model: &dyn Kinematics, loops: &Loops, poses: &[PoseRecord], phi: &[f64], joint_sigma: &[f64]) -> LoopcalResult<()> {
    let configurations = layouts(loops, poses);
    let y: Vec<Vec<f64>> = configurations.iter().map(|c| vec![0.0; c.len()]).collect();
    match linearise_all(model, loops, poses, &configurations, phi, joint_sigma, &y) {
        Ok(_) => Ok(()),
        Err(l) => Err(rank_error(loops, poses, &configurations[l.configuration], l.rank)),
    }
}

/// The last linearisation's solve, for its report: the corrected poses, their weights and
/// the solve (the report is formed at the end, [`report_of`]).
struct LastSolve(Vec<PoseRecord>, Vec<RowWeight>, LmReport);

/// The report of the last linearisation's solve: its rows (the weighted ones at its
/// corrected readings, the priors') and the factor of their Jacobian at its estimate.
fn report_of(p: &CalibrationProblem, last: LastSolve, run: Run) -> Report {
    let LastSolve(poses, weights, lm) = last;
    let mut inner = CalibrationProblem::new(p.model, p.loops, &poses, p.phi.clone(), p.free.clone());
    inner.priors = p.priors.clone();
    inner.robust = p.robust.clone();
    inner.weights = Some(weights);
    Report::at(&inner, &lm.x, lm.residuals, run)
}

/// Every record corrected by its configuration's scaled corrections.
fn corrected_all(loops: &Loops, poses: &[PoseRecord], configurations: &[Configuration], sigma: &[f64], y: &[Vec<f64>]) -> Vec<PoseRecord> {
    configurations
        .iter()
        .zip(y)
        .flat_map(|(c, y)| {
            c.poses.clone().enumerate().map(move |(k, i)| match c.poses.len() {
                1 => corrected(loops, &poses[i], sigma, y),
                _ => corrected(loops, &poses[i], sigma, &c.record(k, y)),
            })
        })
        .collect()
}

/// The implicit loop iteration (module documentation): the report, with the corrected
/// poses when it got that far.
fn solve(input: &Input) -> Report {
    let p = input.problem;
    let (model, loops, poses) = (p.model, p.loops, p.poses);
    let sigma = input.joint_sigma;
    let opts = solve_options(input.max_iterations);
    let configurations = layouts(loops, poses);
    let mut y: Vec<Vec<f64>> = configurations.iter().map(|c| vec![0.0; c.len()]).collect();
    let mut phi = p.phi.clone();
    let mut run = Run {
        iterations: 0,
        evaluations: 0,
        converged: false,
        termination: String::new(),
        history: Vec::new(),
    };
    let mut last: Option<LastSolve> = None;
    let mut settled = false;
    let mut lm_converged = true;
    for step in 1..=MAX_LINEARISATIONS {
        let lin = match linearise_all(model, loops, poses, &configurations, &phi, sigma, &y) {
            Ok(l) => l,
            Err(l) => {
                // (Checked at the start values by [`ImplicitLoop::check`]; lost on the way.)
                let why = rank_error(loops, poses, &configurations[l.configuration], l.rank).to_string();
                let mut report = match last {
                    Some(last) => report_of(p, last, run),
                    None => Report::at_start(p),
                };
                report.converged = false;
                report.termination = why.clone();
                report.warnings.push(why);
                return report;
            }
        };
        let corrected_poses = corrected_all(loops, poses, &configurations, sigma, &y);
        let mut inner = CalibrationProblem::new(model, loops, &corrected_poses, phi.clone(), p.free.clone());
        inner.priors = p.priors.clone();
        // A configuration's rows, from its first record's to its last's.
        let rows_of =
            |inner: &CalibrationProblem, c: &Configuration| inner.rows_of(c.poses.start).start..inner.rows_of(c.poses.end - 1).end;
        // The constant part L^-1 (J_q S_q y_q + J_x S_x y_x) of each configuration's rows.
        let mut offset = DVector::zeros(inner.pose_rows());
        for (c, (_, part, w)) in configurations.iter().zip(&lin) {
            let rows = rows_of(&inner, c);
            let mut own = w * part;
            for i in c.poses.clone() {
                let r = inner.rows_of(i);
                own.rows_mut(r.start - rows.start, r.len()).scale_mut(robust_weight(p, i));
            }
            offset.rows_mut(rows.start, rows.len()).copy_from(&own);
        }
        let weights: Vec<RowWeight> = configurations
            .iter()
            .zip(&lin)
            .map(|(c, (_, _, w))| RowWeight {
                poses: c.poses.clone(),
                factor: w.clone(),
            })
            .collect();
        inner.robust = p.robust.clone();
        inner.weights = Some(weights);
        let mut frozen = Frozen { inner, offset };
        let lm: LmReport = levenberg_marquardt(&frozen, &frozen.inner.start(), &opts);
        let new_phi = frozen.inner.full(&lm.x);
        run.iterations += lm.iterations;
        run.evaluations += lm.evaluations;
        if run.history.is_empty() {
            run.history.push(lm.history.first().copied().unwrap_or(f64::NAN));
        }
        run.history.extend(lm.history.iter().skip(1));
        lm_converged = lm.termination.converged();
        run.termination = lm.termination.describe().to_string();
        // Eq. 21: y' = Q (E - D dphi) = -J_y^T L^-T r, r the configuration's unrobust rows
        // at phi'.
        let mut moved_y = 0.0f64;
        for ((c, (l, _, w)), yc) in configurations.iter().zip(&lin).zip(y.iter_mut()) {
            let rows = rows_of(&frozen.inner, c);
            let mut r = lm.residuals.rows(rows.start, rows.len()).into_owned();
            for i in c.poses.clone() {
                let own = frozen.inner.rows_of(i);
                let weight = robust_weight(p, i).max(f64::MIN_POSITIVE);
                r.rows_mut(own.start - rows.start, own.len()).iter_mut().for_each(|v| *v /= weight);
            }
            let next = -(l.jy.transpose() * (w.transpose() * r));
            for (a, b) in yc.iter_mut().zip(next.iter()) {
                moved_y = moved_y.max((*a - b).abs());
                *a = *b;
            }
        }
        let moved_phi = p
            .free
            .iter()
            .map(|&k| (new_phi[k] - phi[k]).abs() / (phi[k].abs() + 1e-3))
            .fold(0.0, f64::max);
        phi = new_phi;
        (input.progress)(&format!(
            "implicit-loop linearisation {step}: chi^2 {:.6e}, largest move {moved_phi:.1e} (parameters), {moved_y:.1e} (corrections, sigmas)",
            lm.cost
        ));
        // The weights go to the report (the problem borrows the corrected poses).
        let weights = frozen.inner.weights.take().expect("set above");
        drop(frozen);
        last = Some(LastSolve(corrected_poses, weights, lm));
        if !lm_converged {
            break;
        }
        if moved_phi < SETTLED && moved_y < 1e3 * SETTLED {
            settled = true;
            break;
        }
    }
    let last = last.expect("at least one linearisation");
    let mut report = report_of(p, last, run);
    let corrected = corrected_all(loops, poses, &configurations, sigma, &y);
    report.converged = lm_converged && settled;
    if !lm_converged {
        report.warnings.push(format!(
            "the implicit-loop fit did not converge ({}): its corrections, estimates and standard errors are not final",
            report.termination
        ));
    } else if !settled {
        report.termination = format!("the linearisation did not settle in {MAX_LINEARISATIONS} steps");
        report.warnings.push(format!(
            "the implicit-loop fit did not settle after {MAX_LINEARISATIONS} linearisations: its estimates and standard errors are approximate"
        ));
    }
    report.corrected = Some(corrected);
    report
}

impl Estimator for ImplicitLoop {
    fn name(&self) -> &'static str {
        "implicit-loop"
    }
    fn check(&self, input: &Input) -> LoopcalResult<()> {
        let p = input.problem;
        check_readings(p.model, p.loops, p.poses, &p.phi, input.joint_sigma)
    }
    fn estimate(&self, input: &Input) -> Report {
        solve(input)
    }
}
