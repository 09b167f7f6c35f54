//! Pose selection before a campaign (exchange format "Planning"): which K configurations
//! of a pool of candidates make the best-conditioned identification, and what accuracy
//! they promise (the Cramér–Rao bound, [`crate::analysis::prediction`]).
//!
//! Candidates are configurations drawn uniformly within the joint limits (or given, or
//! reaching random points of a workspace box by inverse kinematics, [`box_candidates`]), moved
//! onto passive constraints by Gauss–Newton on the joints (the constraint's geometry from
//! the setup's guesses, or, without them, placed as the simulator places it around the tool
//! point at mid-range joints), and read by the nominal model. Candidates outside the joint
//! limits, and near-singular ones (the smallest singular value of the tool's Jacobian
//! [dp/dq; L dω/dq], L the workspace's size, below [`SINGULAR_FRACTION`] of the pool's
//! median), are left out. The parameters are those `auto` identifies on the whole pool.
//!
//! Selection works on each candidate's whitened identification Jacobian J_c, columns
//! scaled to unit RMS norm per candidate, with the priors' information and a ridge
//! [`RIDGE`] I (so that sets smaller than the parameters compare): a greedy start adds the
//! candidate with the largest gain of log det(A + J_c^T J_c) (determinant lemma,
//! log det(I + J_c A^-1 J_c^T), with A^-1 and every J_c A^-1 kept by Woodbury updates),
//! then an exchange refinement (DETMAX, Mitchell 1974) adds the best candidate and removes
//! the set's least useful pose until the removed pose is the one just added. For O3, O4 and
//! O5, which do not factor through the determinant, each step evaluates the exact
//! criterion on the [`SHORTLIST`] candidates of largest determinant gain.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::analysis::observability::{indices, Criterion, Indices};
use crate::analysis::prediction::tool_point_error;
use crate::calibrate::prepare::prepare;
use crate::calibrate::spec::Spec;
use crate::calibrate::{candidates, guards, identify};
use crate::campaign::{Campaign, PoseRecord};
use crate::error::{Error, Location, Result, Source};
use crate::lm::LeastSquares;
use crate::loops::Loops;
use crate::model::{FrameDerivatives, Kinematics};
use crate::params::Layout;
use crate::problem::CalibrationProblem;
use crate::sim::{draw, nominal_loops, Configurations};

/// A candidate whose tool Jacobian's smallest singular value is below this fraction of
/// the pool's median, or below [`SINGULAR_RATIO`] of its own largest, is near-singular and
/// left out.
pub const SINGULAR_FRACTION: f64 = 0.01;

/// See [`SINGULAR_FRACTION`].
pub const SINGULAR_RATIO: f64 = 1e-6;

/// The ridge added to the scaled information (one candidate adds about 1 per parameter).
pub const RIDGE: f64 = 1e-3;

/// Candidates whose exact O3, O4 or O5 is evaluated at each step.
pub const SHORTLIST: usize = 40;

/// Configurations over which the predicted tool-point error is averaged.
pub const WORKSPACE_SAMPLES: usize = 500;

/// Options of [`pool`] and [`plan`].
#[derive(Debug, Clone, PartialEq)]
pub struct PlanOptions {
    /// Poses to choose (K).
    pub poses: usize,
    /// Random candidates to draw (when none are given).
    pub candidates: usize,
    /// Given candidates (block, joint values), instead of random ones.
    pub given: Option<Vec<(usize, Vec<f64>)>>,
    /// The criterion to maximise.
    pub criterion: Criterion,
    /// Seed of every draw.
    pub seed: u64,
    /// Planes of a `plane` campaign.
    pub planes: usize,
}

impl Default for PlanOptions {
    fn default() -> Self {
        PlanOptions {
            poses: 30,
            candidates: 2000,
            given: None,
            criterion: Criterion::DOptimal,
            seed: 1,
            planes: 1,
        }
    }
}

/// The candidates' information, ready for selection.
pub struct Pool {
    /// The kinematic model.
    pub model: Arc<dyn Kinematics>,
    /// Parameter layout (nominal values with the blocks' geometry).
    pub layout: Layout,
    /// The loops.
    pub loops: Loops,
    /// Parameters identified from the pool (layout indices).
    pub free: Vec<usize>,
    /// Each candidate's configuration (block, joint values).
    pub configs: Vec<(usize, Vec<f64>)>,
    /// Each candidate's whitened Jacobian rows, columns scaled by `scale`.
    pub jacobians: Vec<DMatrix<f64>>,
    /// Column scale: RMS norm per candidate of each free parameter's column.
    pub scale: Vec<f64>,
    /// The priors' information in scaled coordinates (diagonal).
    pub prior: DVector<f64>,
    /// W = mean over workspace configurations of J_p^T J_p (tool point, scaled
    /// coordinates): the predicted mean squared tool-point error is tr(W C).
    pub workspace: DMatrix<f64>,
    /// The least number of poses the calibration index allows.
    pub min_poses: usize,
    /// Candidates left out as near-singular, and as outside the joint limits.
    pub left_out: (usize, usize),
    /// Things to know about the pool.
    pub notes: Vec<String>,
}

/// What a chosen set promises.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// Cramér–Rao standard error of each free parameter (SI), in `Pool::free` order.
    pub std: Vec<f64>,
    /// Predicted RMS tool-point position error over the workspace (m).
    pub position_rms: f64,
    /// Observability indices of the set's scaled Jacobian (data rows).
    pub indices: Indices,
}

/// A plan: the chosen configurations and their prediction.
pub struct Plan {
    /// The candidate pool.
    pub pool: Pool,
    /// Indices of the chosen candidates, in selection order.
    pub chosen: Vec<usize>,
    /// What they promise.
    pub prediction: Prediction,
}

/// Groups of consecutive records of one configuration (one per tool).
fn groups(records: &[PoseRecord]) -> Vec<std::ops::Range<usize>> {
    let mut out: Vec<std::ops::Range<usize>> = Vec::new();
    for (i, r) in records.iter().enumerate() {
        match out.last_mut() {
            Some(g) if records[g.start].id == r.id && records[g.start].block == r.block => g.end = i + 1,
            _ => out.push(i..i + 1),
        }
    }
    out
}

/// Smallest singular value of [dp/dq; L dω/dq] of tool 0 at each configuration, or 0 where
/// it is below [`SINGULAR_RATIO`] of the largest.
fn smallest_singular_values(model: &dyn Kinematics, phi: &[f64], configs: &[Vec<f64>]) -> Vec<f64> {
    let ws = model.workspace(phi);
    let points: Vec<_> = configs.iter().map(|q| ws.frame(q, 0).translation.vector).collect();
    let centre = points.iter().sum::<nalgebra::Vector3<f64>>() / points.len().max(1) as f64;
    let size = (points.iter().map(|p| (p - centre).norm_squared()).sum::<f64>() / points.len().max(1) as f64)
        .sqrt()
        .max(1e-3);
    let mut d = FrameDerivatives::for_model(model);
    configs
        .iter()
        .map(|q| {
            ws.derivatives(q, 0, &mut d);
            let n = d.dp_dq.len();
            let j = DMatrix::from_fn(6, n, |i, c| if i < 3 { d.dp_dq[c][i] } else { size * d.dw_dq[c][i - 3] });
            let sv = j.singular_values();
            let (min, max) = (sv.min(), sv.max());
            if min < SINGULAR_RATIO * max {
                0.0
            } else {
                min
            }
        })
        .collect()
}

/// The candidate pool of `spec` (module documentation).
pub fn pool(spec: &Spec, opts: &PlanOptions) -> Result<Pool> {
    if let Some(b) = spec.blocks.iter().find(|b| b.kind.equations() == 0) {
        return Err(Error::input(
            Location::of(Source::Setup).field("measurement.kind"),
            format!(
                "`{}` data close no loop equation (the Jacobian measurement method): planning chooses poses of loop-closure measurements",
                b.kind.name()
            ),
        ));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let (model, mut layout) = spec.robot.build();
    let mut phi = layout.nominal();
    let loops = nominal_loops(spec, &*model, &mut layout, &mut phi, opts.planes, &mut rng);
    let mut notes = Vec::new();
    if let Some(b) = loops.blocks.iter().find(|b| b.kind.end_joint().sensed == 0) {
        let guessed = spec
            .guesses
            .iter()
            .any(|g| layout.index_of(&g.0).is_some_and(|k| b.own.contains(&k)));
        if !guessed {
            notes.push(format!(
                "the `{}` constraint's geometry is not in the setup's guesses: candidates are placed on one around the tool point at mid-range joints",
                b.kind.name()
            ));
        }
    }
    let mut out_of_limits = 0;
    let records = match &opts.given {
        Some(list) => {
            let within: Vec<(usize, Vec<f64>)> = list
                .iter()
                .filter(|(_, q)| q.iter().zip(&spec.limits).all(|(v, (lo, hi))| v >= lo && v <= hi))
                .cloned()
                .collect();
            out_of_limits = list.len() - within.len();
            draw(spec, &*model, &loops, &phi, Configurations::Given(&within), false, &mut rng)
        }
        None => draw(
            spec,
            &*model,
            &loops,
            &phi,
            Configurations::Random(opts.candidates),
            false,
            &mut rng,
        ),
    };
    let groups = groups(&records);
    let configs: Vec<(usize, Vec<f64>)> = groups
        .iter()
        .map(|g| (records[g.start].block, records[g.start].q.to_vec()))
        .collect();
    // Near-singular candidates out.
    let smin = smallest_singular_values(&*model, &phi, &configs.iter().map(|c| c.1.clone()).collect::<Vec<_>>());
    let mut sorted = smin.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted.get(sorted.len() / 2).cloned().unwrap_or(0.0);
    let keep: Vec<usize> = (0..configs.len())
        .filter(|&i| smin[i] >= SINGULAR_FRACTION * median && smin[i] > 0.0)
        .collect();
    let singular = configs.len() - keep.len();
    if keep.is_empty() {
        return Err(Error::unsolvable(
            Location::default().field("--candidates"),
            format!(
                "no usable candidate: {} of {} are near-singular and {out_of_limits} outside the joint limits",
                singular,
                configs.len() + out_of_limits
            ),
        ));
    }
    let kept_records: Vec<PoseRecord> = keep.iter().flat_map(|&i| records[groups[i].clone()].iter().cloned()).collect();
    let configs: Vec<(usize, Vec<f64>)> = keep.iter().map(|&i| configs[i].clone()).collect();
    let campaign = Campaign::of(kept_records);
    let prepared = prepare(spec, &campaign, None)?;
    let (model, layout, loops) = (prepared.model, prepared.layout, prepared.loops);
    let phi = layout.nominal();
    let cand = candidates(&spec.options, &*spec.robot, &loops, &layout)?;
    let (free, _) = identify(&spec.options, &*model, &loops, &layout, &campaign.poses, &phi, &cand)?;
    if free.is_empty() {
        return Err(Error::unsolvable(
            Location::of(Source::Setup),
            "no parameter is identifiable from the candidates",
        ));
    }
    let guarded = !crate::calibrate::select::has_length_reference(&spec.options, &loops, &layout) && spec.options.guards;
    // The guards' a priori sigmas and the user's `[priors]`: information the campaign need
    // not bring (seed 000, section 5).
    let guard = guards::priors(&layout, &free, guards::prior_sigmas(&spec.options, guarded));
    let priors = crate::calibrate::priors::combine(guard, &spec.options.priors.soft(&layout, &free));
    // Each candidate's whitened rows.
    let problem = CalibrationProblem::new(&*model, &loops, &campaign.poses, phi.clone(), free.clone());
    let mut j = DMatrix::zeros(problem.num_residuals(), free.len());
    problem.jacobian(&problem.start(), &mut j);
    let groups = self::groups(&campaign.poses);
    let mut jacobians: Vec<DMatrix<f64>> = groups
        .iter()
        .map(|g| {
            let rows = problem.rows_of(g.start).start..problem.rows_of(g.end - 1).end;
            j.rows(rows.start, rows.len()).into_owned()
        })
        .collect();
    let n = free.len();
    let scale: Vec<f64> = (0..n)
        .map(|c| {
            let s = (jacobians.iter().map(|jc| jc.column(c).norm_squared()).sum::<f64>() / jacobians.len() as f64).sqrt();
            if s > 0.0 {
                s
            } else {
                1.0
            }
        })
        .collect();
    for jc in &mut jacobians {
        for (c, s) in scale.iter().enumerate() {
            jc.column_mut(c).scale_mut(1.0 / s);
        }
    }
    let mut prior = DVector::zeros(n);
    for p in &priors {
        if let Some(c) = free.iter().position(|&f| f == p.index) {
            prior[c] += 1.0 / (p.sigma * p.sigma * scale[c] * scale[c]);
        }
    }
    let rows = jacobians.iter().map(|jc| jc.nrows()).max().unwrap_or(1).max(1);
    let workspace = workspace_weight(&*model, &phi, &free, &scale, &workspace_configs(&spec.limits, opts.seed));
    Ok(Pool {
        model,
        layout,
        loops,
        free,
        configs,
        jacobians,
        scale,
        prior,
        workspace,
        min_poses: n / rows + 1,
        left_out: (singular, out_of_limits),
        notes,
    })
}

/// Configurations within the limits over which workspace errors are averaged.
fn workspace_configs(limits: &[(f64, f64)], seed: u64) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
    (0..WORKSPACE_SAMPLES)
        .map(|_| limits.iter().map(|&(lo, hi)| rng.random_range(lo..hi)).collect())
        .collect()
}

/// W = mean of J_p^T J_p over `configs` (tool 0, free parameters, scaled by `scale`).
fn workspace_weight(model: &dyn Kinematics, phi: &[f64], free: &[usize], scale: &[f64], configs: &[Vec<f64>]) -> DMatrix<f64> {
    let ws = model.workspace(phi);
    let mut d = FrameDerivatives::for_model(model);
    let nrobot = model.num_params();
    let n = free.len();
    let mut w = DMatrix::zeros(n, n);
    for q in configs {
        ws.derivatives(q, 0, &mut d);
        let jp = DMatrix::from_fn(3, n, |i, c| if free[c] < nrobot { d.dp_dphi[free[c]][i] / scale[c] } else { 0.0 });
        w += jp.transpose() * jp;
    }
    w / configs.len().max(1) as f64
}

/// log det of a small symmetric positive definite matrix (-inf when it is not).
fn log_det(m: &DMatrix<f64>) -> f64 {
    match m.clone().cholesky() {
        Some(c) => 2.0 * c.l().diagonal().iter().map(|d| d.ln()).sum::<f64>(),
        None => f64::NEG_INFINITY,
    }
}

/// The information of a set and, for every candidate, J_c A^-1 (kept by Woodbury updates,
/// refreshed from scratch every [`Self::REFRESH`] updates against drift).
struct State<'a> {
    pool: &'a Pool,
    selected: Vec<usize>,
    ainv: DMatrix<f64>,
    b: Vec<DMatrix<f64>>,
    updates: usize,
}

impl<'a> State<'a> {
    const REFRESH: usize = 20;

    fn new(pool: &'a Pool) -> Self {
        let mut s = State {
            pool,
            selected: Vec::new(),
            ainv: DMatrix::zeros(0, 0),
            b: Vec::new(),
            updates: 0,
        };
        s.refresh();
        s
    }

    /// A = ridge I + priors + sum of the selected candidates' J^T J.
    fn information(&self) -> DMatrix<f64> {
        let n = self.pool.free.len();
        let mut a = DMatrix::from_diagonal(&self.pool.prior.add_scalar(RIDGE));
        for &s in &self.selected {
            let j = &self.pool.jacobians[s];
            a += j.transpose() * j;
        }
        debug_assert_eq!(a.nrows(), n);
        a
    }

    fn refresh(&mut self) {
        let a = self.information();
        // A is the ridge plus positive semi-definite terms: positive definite.
        let n = a.nrows();
        self.ainv = a.cholesky().map_or_else(|| DMatrix::identity(n, n) / RIDGE, |c| c.inverse());
        let ainv = &self.ainv;
        self.b = self.pool.jacobians.par_iter().map(|j| j * ainv).collect();
        self.updates = 0;
    }

    /// log det(I ± J_c A^-1 J_c^T): the gain of adding (+) or the loss of removing (-) c.
    fn change(&self, c: usize, sign: f64) -> f64 {
        let j = &self.pool.jacobians[c];
        let m = &self.b[c] * j.transpose() * sign + DMatrix::identity(j.nrows(), j.nrows());
        log_det(&m)
    }

    /// The change of tr(W A^-1) by adding (+) or removing (-) c: -tr(S^-1 B_c W B_c^T) ± ...,
    /// S = I ± J_c A^-1 J_c^T (negative when adding: the error falls).
    fn workspace_change(&self, c: usize, sign: f64) -> f64 {
        let j = &self.pool.jacobians[c];
        let b = &self.b[c];
        let s = b * j.transpose() * sign + DMatrix::identity(j.nrows(), j.nrows());
        match s.try_inverse() {
            Some(si) => -sign * (si * b * &self.pool.workspace * b.transpose()).trace(),
            None => f64::INFINITY,
        }
    }

    /// Adds (`sign` 1) or removes (-1) candidate `c`, updating A^-1 and every J A^-1.
    fn apply(&mut self, c: usize, sign: f64) {
        if sign > 0.0 {
            self.selected.push(c);
        } else {
            self.selected.retain(|&s| s != c);
        }
        self.updates += 1;
        if self.updates >= Self::REFRESH {
            self.refresh();
            return;
        }
        let jc = self.pool.jacobians[c].clone();
        let bc = self.b[c].clone();
        // (A ± J^T J)^-1 = A^-1 ∓ A^-1 J^T S^-1 J A^-1, S = I ± J A^-1 J^T.
        let s = &bc * jc.transpose() * sign + DMatrix::identity(jc.nrows(), jc.nrows());
        let Some(sinv) = s.clone().try_inverse() else {
            self.refresh();
            return;
        };
        let w = &sinv * &bc * sign;
        self.ainv -= bc.transpose() * &w;
        let jct = jc.transpose();
        self.b.par_iter_mut().enumerate().for_each(|(_, b)| {
            let t = &*b * &jct;
            *b -= t * &w;
        });
    }

    /// The exact criterion of the selected set with candidate `add` added and `drop` removed.
    fn exact(&self, criterion: Criterion, add: Option<usize>, drop: Option<usize>) -> f64 {
        let set: Vec<usize> = self.selected.iter().cloned().filter(|&s| Some(s) != drop).chain(add).collect();
        set_indices(self.pool, &set).map_or(0.0, |i| criterion.of(&i))
    }
}

/// Observability indices of the stacked scaled Jacobian of candidates `set` (data rows).
pub fn set_indices(pool: &Pool, set: &[usize]) -> Option<Indices> {
    let n = pool.free.len();
    let mut info = DMatrix::zeros(n, n);
    let mut m = 0;
    for &s in set {
        let j = &pool.jacobians[s];
        info += j.transpose() * j;
        m += j.nrows();
    }
    let eig = info.symmetric_eigen();
    let sv: Vec<f64> = eig.eigenvalues.iter().map(|e| e.max(0.0).sqrt()).collect();
    Some(indices(&sv, m))
}

/// The best candidate to add: largest determinant gain, or, for O3/O4/O5, the largest exact
/// criterion among the shortlist of largest gains.
fn best_addition(st: &State, criterion: Criterion) -> Option<usize> {
    let chosen: std::collections::HashSet<usize> = st.selected.iter().cloned().collect();
    let workspace = criterion == Criterion::Workspace;
    let mut gains: Vec<(usize, f64)> = (0..st.pool.jacobians.len())
        .into_par_iter()
        .filter(|c| !chosen.contains(c))
        .map(|c| {
            (
                c,
                if workspace {
                    -st.workspace_change(c, 1.0)
                } else {
                    st.change(c, 1.0)
                },
            )
        })
        .collect();
    gains.sort_by(|a, b| b.1.total_cmp(&a.1));
    if criterion.is_determinant() || workspace {
        return gains.first().map(|g| g.0);
    }
    let short: Vec<usize> = gains.iter().take(SHORTLIST).map(|g| g.0).collect();
    let scores: Vec<f64> = short.par_iter().map(|&c| st.exact(criterion, Some(c), None)).collect();
    let best = scores.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    if best > 0.0 {
        short.iter().zip(&scores).find(|(_, &s)| s == best).map(|(&c, _)| c)
    } else {
        short.first().cloned()
    }
}

/// The selected pose whose removal costs least.
fn least_useful(st: &State, criterion: Criterion) -> usize {
    let scores: Vec<(usize, f64)> = st
        .selected
        .par_iter()
        .map(|&s| {
            let keep = if criterion == Criterion::Workspace {
                st.workspace_change(s, -1.0)
            } else if criterion.is_determinant() {
                -st.change(s, -1.0)
            } else {
                st.exact(criterion, None, Some(s))
            };
            (s, keep)
        })
        .collect();
    // Determinant and workspace: smallest loss; others: largest criterion once removed.
    let pick = if criterion.is_determinant() || criterion == Criterion::Workspace {
        scores.iter().min_by(|a, b| a.1.total_cmp(&b.1))
    } else {
        scores.iter().max_by(|a, b| a.1.total_cmp(&b.1))
    };
    pick.map_or(st.selected[0], |p| p.0)
}

/// Chooses `k` candidates of `pool` maximising `criterion` (module documentation).
pub fn select(pool: &Pool, k: usize, criterion: Criterion) -> Result<Vec<usize>> {
    let loc = Location::default().field("--poses");
    if k < pool.min_poses {
        let rows = pool.jacobians.iter().map(|j| j.nrows()).max().unwrap_or(0);
        return Err(Error::input(
            loc,
            format!(
                "{k} poses give {} equations for the {} parameters: the calibration index ({rows} equations per pose) needs at least {} poses",
                k * rows,
                pool.free.len(),
                pool.min_poses
            ),
        ));
    }
    if k > pool.jacobians.len() {
        return Err(Error::input(
            loc,
            format!(
                "{k} poses asked from {} usable candidates: draw more (--candidates)",
                pool.jacobians.len()
            ),
        ));
    }
    let mut st = State::new(pool);
    while st.selected.len() < k {
        let Some(c) = best_addition(&st, criterion) else { break };
        st.apply(c, 1.0);
    }
    // DETMAX excursions: add the best, remove the least useful, until they coincide.
    for _ in 0..2 * k {
        let Some(add) = best_addition(&st, criterion) else { break };
        st.apply(add, 1.0);
        let drop = least_useful(&st, criterion);
        st.apply(drop, -1.0);
        if drop == add {
            break;
        }
    }
    Ok(st.selected)
}

/// The Cramér–Rao prediction of candidates `set` (workspace errors over configurations
/// drawn with `seed`).
pub fn predict(pool: &Pool, set: &[usize], limits: &[(f64, f64)], seed: u64) -> Prediction {
    let n = pool.free.len();
    let mut info = DMatrix::from_diagonal(&pool.prior);
    for &s in set {
        let j = &pool.jacobians[s];
        info += j.transpose() * j;
    }
    // Back to SI: C = D^-1 (scaled information)^-1 D^-1.
    let mut cov = info
        .clone()
        .cholesky()
        .map(|c| c.inverse())
        .unwrap_or_else(|| DMatrix::from_element(n, n, f64::INFINITY));
    for i in 0..n {
        for j in 0..n {
            cov[(i, j)] /= pool.scale[i] * pool.scale[j];
        }
    }
    let configs = workspace_configs(limits, seed);
    let phi = pool.layout.nominal();
    Prediction {
        std: (0..n).map(|i| cov[(i, i)].max(0.0).sqrt()).collect(),
        position_rms: tool_point_error(&*pool.model, &phi, &pool.free, &cov, &configs, 0),
        indices: set_indices(pool, set).unwrap_or_else(|| indices(&[], 0)),
    }
}

impl Pool {
    /// The geometry of the blocks the candidates lie on (own parameters by name), for
    /// simulating a plan.
    pub fn geometry(&self) -> Vec<(String, f64)> {
        self.layout
            .params
            .iter()
            .filter(|p| p.group == crate::params::Group::Block)
            .map(|p| (p.name.clone(), p.nominal))
            .collect()
    }
}

/// Candidates that reach `n` points drawn uniformly in the box `lo`..`hi` (tool 0, in the
/// frame of the setup's nominal model: the measurement frame when the setup gives the base)
/// by inverse kinematics of the nominal model ([`crate::control::command_from`]). The starts
/// are the [`BOX_STARTS`] configurations of a bank of random ones within the limits whose
/// tool points lie nearest the box point, so that orientations and branches vary from point
/// to point; a point that no start reaches within the joint limits (within [`BOX_REACHED`] m)
/// is left out. Returns the candidates (blocks in turn for a mixed campaign) and the number
/// of points left out.
pub fn box_candidates(spec: &Spec, lo: [f64; 3], hi: [f64; 3], n: usize, seed: u64) -> (Vec<(usize, Vec<f64>)>, usize) {
    let (model, layout) = spec.robot.build();
    let phi = layout.nominal();
    let blocks = spec.blocks.len().max(1);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xb0c5);
    let bank: Vec<Vec<f64>> = (0..n.max(BOX_BANK))
        .map(|_| spec.limits.iter().map(|&(a, b)| rng.random_range(a..b)).collect())
        .collect();
    let ws = model.workspace(&phi);
    let reach: Vec<nalgebra::Vector3<f64>> = bank.iter().map(|q| ws.frame(q, 0).translation.vector).collect();
    let points: Vec<nalgebra::Vector3<f64>> = (0..n)
        .map(|_| nalgebra::Vector3::from_fn(|k, _| rng.random_range(lo[k]..hi[k])))
        .collect();
    let solved: Vec<Option<(usize, Vec<f64>)>> = points
        .par_iter()
        .enumerate()
        .map(|(i, &position)| {
            let mut near: Vec<(f64, usize)> = reach.iter().enumerate().map(|(k, p)| ((p - position).norm_squared(), k)).collect();
            let last = BOX_STARTS.min(near.len()) - 1;
            near.select_nth_unstable_by(last, |a, b| a.0.total_cmp(&b.0));
            near.truncate(BOX_STARTS);
            near.sort_by(|a, b| a.0.total_cmp(&b.0));
            let starts = near.iter().map(|&(_, k)| bank[k].clone()).collect();
            let target = crate::control::Target {
                position,
                orientation: None,
                seed: None,
            };
            let c = crate::control::command_from(&*model, &phi, 0, &target, &spec.limits, starts);
            (c.residual <= BOX_REACHED && c.within_limits).then_some((i % blocks, c.q))
        })
        .collect();
    let missed = solved.iter().filter(|c| c.is_none()).count();
    (solved.into_iter().flatten().collect(), missed)
}

/// Random configurations at least in the bank of starts of [`box_candidates`].
pub const BOX_BANK: usize = 2000;

/// How close inverse kinematics must bring the tool point to a box point (m).
pub const BOX_REACHED: f64 = 1e-7;

/// Random starts of the inverse kinematics per box point.
pub const BOX_STARTS: usize = 4;

/// Plans a campaign of `opts.poses` poses for `spec`.
pub fn plan(spec: &Spec, opts: &PlanOptions) -> Result<Plan> {
    let pool = pool(spec, opts)?;
    let chosen = select(&pool, opts.poses, opts.criterion)?;
    let prediction = predict(&pool, &chosen, &spec.limits, opts.seed);
    Ok(Plan { pool, chosen, prediction })
}

/// "How many poses": the predicted workspace error of planned sets of each size in `ks`
/// (sizes below the minimum are skipped).
pub fn how_many(pool: &Pool, ks: &[usize], criterion: Criterion, limits: &[(f64, f64)], seed: u64) -> Vec<(usize, f64)> {
    ks.iter()
        .filter(|&&k| k >= pool.min_poses && k <= pool.jacobians.len())
        .filter_map(|&k| {
            select(pool, k, criterion)
                .ok()
                .map(|set| (k, predict(pool, &set, limits, seed).position_rms))
        })
        .collect()
}
