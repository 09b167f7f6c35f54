//! The calibration pipeline, in stages: prepare (model, registration of an unknown
//! instrument pose, the blocks' own geometry), pre-fit (instrument, constraint and tool
//! frames with the robot at nominal), identify (which parameters the data separate),
//! guards (scale reference and a priori sigmas for loops without a length reference),
//! solve (the estimator named by the options, through [`crate::estimate::Estimator`]),
//! covariance, and diagnostics. The result is an estimator-neutral [`Outcome`] that output
//! files and reports read.

pub mod base_motion;
pub mod cross_validation;
pub mod data_selection;
pub mod diagnostics;
pub mod gauge;
pub mod guards;
pub mod hazards;
pub mod outliers;
pub mod prepare;
pub mod priors;
pub mod samples;
pub mod select;
pub mod spec;

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};

use crate::analysis::covariance::{covariance_parts, Covariance};
use crate::analysis::iso9283::{iso9283, Iso9283};
use crate::analysis::prediction;
use crate::analysis::stats::{error_stats, ErrorStats};
use crate::campaign::{Campaign, PoseRecord};
use crate::error::{Error, Location, Result, Source};
use crate::estimate::{robust, solve_options, AxisEstimate, DeriveInput, Derived, Input, JacobianEstimate, Report, Run};
use crate::lm::{levenberg_marquardt, LmOptions};
use crate::loops::Loops;
use crate::model::{Kinematics, RobotModel};
use crate::params::{Group, Layout};
use crate::problem::{CalibrationProblem, FoldSums, Folds, Pass};
pub use diagnostics::Equations;
use select::identify_with_pass;
pub use select::{candidates, identify, Unidentifiable};
pub use spec::{BlockSpec, Options, Progress, Selection, Spec};

/// Whether a parameter was estimated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// Estimated from the data.
    Identified,
    /// Kept at its nominal value (by the user, or because it is unidentifiable).
    Fixed,
}

/// Everything a calibration produced.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The kinematic model.
    pub model: Arc<dyn Kinematics>,
    /// The calibrated robot description (the setup's with the estimates).
    pub robot: Box<dyn RobotModel>,
    /// Parameter layout; `nominal` holds the start values (registered base when unknown).
    pub layout: Layout,
    /// The loops (measurement blocks).
    pub loops: Loops,
    /// Estimated values of all parameters.
    pub estimate: Vec<f64>,
    /// 1-sigma standard errors of all parameters (0 for fixed).
    pub std: Vec<f64>,
    /// Status of every parameter.
    pub status: Vec<Status>,
    /// Indices of the free (identified) parameters, in solve order.
    pub free: Vec<usize>,
    /// Unidentifiable candidates.
    pub unidentifiable: Vec<Unidentifiable>,
    /// Covariance and observability at the solution.
    pub covariance: Covariance,
    /// Whether the covariance is scaled by the a posteriori variance factor.
    pub covariance_scaled: bool,
    /// The estimator's name.
    pub estimator: &'static str,
    /// The estimator's report.
    pub solve: Report,
    /// Errors on the calibration data: nominal (before) and calibrated (after).
    pub calibration: (ErrorStats, ErrorStats),
    /// Errors on the validation data, if any.
    pub validation: Option<(ErrorStats, ErrorStats)>,
    /// The validation error after calibration that the covariance predicts: RMS over the
    /// validation poses of the loop error the parameters' uncertainty leaves
    /// ([`crate::analysis::prediction::pose_error`]); noisy validation data add their noise.
    pub predicted_validation: Option<f64>,
    /// ISO 9283 pose accuracy and repeatability of the poses with a `target` (calibration
    /// data, validation data).
    pub iso9283: (Option<Iso9283>, Option<Iso9283>),
    /// Whether the base was registered from the data.
    pub base_registered: bool,
    /// Number of poses in the calibration data.
    pub poses: usize,
    /// Things a calibration engineer should look at (degenerate fits, no length reference,
    /// index not reached).
    pub warnings: Vec<String>,
    /// Whether the data fix the overall scale of lengths.
    pub scale_observable: bool,
    /// Whether the solution looks like a degenerate exact fit of a loop without a length
    /// reference (residuals far below the noise): flagged, and the command exits 1.
    pub degenerate: bool,
    /// Per block: loop equations per pose, from the index and measured.
    pub equations: Vec<Equations>,
    /// The screw axes a screw-axis method measured (empty for the others).
    pub axes: Vec<AxisEstimate>,
    /// The Jacobians the Jacobian measurement method measured.
    pub jacobians: Vec<JacobianEstimate>,
    /// What a derived estimator chose or found (conventions, degenerate geometry), and
    /// what the repeated samples say of the noise.
    pub notes: Vec<String>,
    /// The repeated samples averaged (rows sharing an id), if any.
    pub repeated: Option<samples::RepeatedSamples>,
    /// How the calibration frame's markers fit, for pose data given as marker points.
    pub marker_fit: Option<crate::campaign::MarkerFit>,
    /// The outlier diagnostics of the fit on every calibration pose.
    pub outliers: outliers::Outliers,
    /// The refit without the flagged poses, when asked for and some were flagged.
    pub refit: Option<outliers::Refit>,
    /// The robust loss's final weights in the fit on every calibration pose (before any
    /// refit), when a robust loss was used.
    pub robust: Option<robust::RobustFit>,
    /// The sum of Euclidean position errors over the calibration poses at the estimate
    /// (seed 002, equation 11, m), when every pose measures a tool point.
    pub objective: Option<f64>,
    /// The user's priors on the estimated (and the prior-fixed) parameters, with how far
    /// each estimate moved against its prior (seed 000, section 5).
    pub priors: Vec<priors::PriorRow>,
    /// How the data chose the parameter set (`auto` with `selection = "data"`), when there
    /// was a choice.
    pub selection: Option<data_selection::SelectionReport>,
    /// How `auto` chose its set ("data" or "noise-bound"); `None` for other selections.
    pub selection_method: Option<&'static str>,
}

impl Outcome {
    /// Per block: independent loop equations per pose measured from the Jacobian rank.
    pub fn measured_equations(&self) -> Vec<usize> {
        self.equations.iter().map(|e| e.measured).collect()
    }

    /// The poses' rows of the solver's residuals, taken out of [`Report::residuals`], when
    /// they are the plain whitened residuals of the calibration poses at the estimate
    /// ([`whitened_residuals`], the same operations): a least-squares fit by `lm` with no
    /// robust weights and no refit, whose estimate was not renormalised. `None` (and the
    /// residuals left) otherwise. A report takes them instead of another pass over the poses.
    pub fn take_plain_residuals(&mut self) -> Option<Vec<f64>> {
        let plain = self.estimator == "lm"
            && self.solve.robust.is_none()
            && self.refit.is_none()
            && self.solve.estimate == self.estimate
            && self.solve.residuals.len() >= self.solve.data_rows;
        plain.then(|| {
            let mut rows: Vec<f64> = std::mem::replace(&mut self.solve.residuals, DVector::zeros(0)).data.into();
            rows.truncate(self.solve.data_rows);
            rows
        })
    }
}

/// Stage "pre-fit": the instrument, constraint and tool frames alone, the robot held at
/// nominal (a well-posed fit), so that the identifiability of the robot's own parameters is
/// judged at a sensible tool point and constraint rather than at rough guesses (a tool
/// guess on the last axis hides that joint's offset). Returns the start of the full fit.
///
/// Only a start: on a large campaign it fits [`PREFIT_POSES`] poses evenly spread through
/// it (the frames' few parameters are well determined by them, and the full fit moves them
/// again), so that its cost does not grow with the campaign.
fn prefit(spec: &Spec, p: &prepare::Prepared, poses: &[PoseRecord], cand: &[usize], rows: usize, phi: Vec<f64>) -> Result<Vec<f64>> {
    let sample = spread_sample(poses, PREFIT_POSES);
    let (poses, rows) = match &sample {
        Some(s) => (&s[..], s.iter().map(|q| p.loops.block(q).equations()).sum()),
        None => (poses, rows),
    };
    let frames: Vec<usize> = cand
        .iter()
        .cloned()
        .filter(|&k| matches!(p.layout.params[k].group, Group::Block | Group::Base | Group::Tool(_)))
        .collect();
    if frames.is_empty() || frames.len() >= cand.len() {
        return Ok(phi);
    }
    let auto = Options {
        selection: Selection::Auto,
        ..spec.options.clone()
    };
    let ((fr, _), pass) = identify_with_pass(&auto, &*p.model, &p.loops, &p.layout, poses, &phi, &frames)?;
    if fr.is_empty() || fr.len() >= rows {
        return Ok(phi);
    }
    let rigid = CalibrationProblem::new(&*p.model, &p.loops, poses, phi.clone(), fr);
    // Its rank test's pass, at the same values, is the fit's first evaluation.
    if let Some(pass) = pass {
        rigid.prime(pass);
    }
    // Only a start for the full fit: loose tolerances.
    let opts = LmOptions {
        max_iterations: 30,
        ftol: 1e-8,
        xtol: 1e-6,
        ..solve_options(spec.options.max_iterations)
    };
    let pre = levenberg_marquardt(&rigid, &rigid.start(), &opts);
    let moved_sanely = rigid.full(&pre.x).iter().zip(&phi).all(|(a, b)| (a - b).abs() < 10.0);
    Ok(if pre.converged() && moved_sanely { rigid.full(&pre.x) } else { phi })
}

/// Poses the pre-fit uses at most.
pub const PREFIT_POSES: usize = 256;

/// At most `max` of `poses`, evenly spread through the campaign (every k-th, so mixed
/// blocks and tools keep their shares); `None` when there are no more than `max`.
fn spread_sample(poses: &[PoseRecord], max: usize) -> Option<Vec<PoseRecord>> {
    (poses.len() > max).then(|| (0..max).map(|i| poses[i * poses.len() / max].clone()).collect())
}

/// Stage "covariance": from the estimator's factor of the data rows with the priors' rows
/// below it; the variance factor from the sum of squares and rows `fit` (all the data's,
/// or a robust fit's inliers': [`crate::estimate::robust`]).
fn covariance_of(problem: &CalibrationProblem, report: &Report, scale: bool, fit: (f64, usize)) -> Covariance {
    let n = problem.free.len();
    let r_data = &report.data_factor;
    let jp = problem.prior_jacobian();
    let mut compact = DMatrix::zeros(r_data.nrows() + jp.nrows(), n);
    compact.view_mut((0, 0), (r_data.nrows(), n)).copy_from(r_data);
    compact.view_mut((r_data.nrows(), 0), (jp.nrows(), n)).copy_from(&jp);
    covariance_parts(&compact, fit.1, fit.0, jp.nrows(), scale)
}

/// [`covariance_of`] with the variance factor from every data row.
fn covariance(problem: &CalibrationProblem, report: &Report, scale: bool) -> Covariance {
    covariance_of(problem, report, scale, (report.data_cost(), report.data_rows))
}

/// What a solve produced, before the scoring common to every estimator.
struct Solved {
    free: Vec<usize>,
    unidentifiable: Vec<Unidentifiable>,
    report: Report,
    cov: Covariance,
    covariance_scaled: bool,
    scale_observable: bool,
    guarded: bool,
    derived: Option<Derived>,
    outliers: outliers::Outliers,
    /// What the solve did that the user should know (a lifted start).
    notes: Vec<String>,
    /// How the data chose the parameter set, when they did.
    selection: Option<data_selection::SelectionReport>,
    /// The folds' normal equations at the estimate, when the solve's final pass summed
    /// them ([`Reuse::folds`]).
    folds: Option<Vec<FoldSums>>,
}

/// The closed-form answer of a derived estimator (`cpa`, `jacobian`): the derived values
/// and their covariance; the data rows at those values give the residuals and the
/// observability figures.
fn take_derived(spec: &Spec, prepared: &prepare::Prepared, poses: &[PoseRecord], d: Derived) -> Result<Solved> {
    let (model, loops) = (&*prepared.model, &prepared.loops);
    if d.params.is_empty() {
        return Err(Error::unsolvable(
            Location::of(Source::Calibration),
            "the method derived no parameter from these data",
        ));
    }
    let problem = CalibrationProblem::new(model, loops, poses, d.values.clone(), d.params.clone());
    let residuals = problem.residuals_at(&d.values);
    let run = Run {
        iterations: 0,
        evaluations: 1,
        converged: true,
        termination: format!("derived in closed form ({})", spec.options.estimator.name()),
        history: vec![residuals.norm_squared()],
    };
    let report = Report::at(&problem, &problem.start(), residuals, run);
    let outliers = outliers::find(&problem, &report, d.params.len());
    let std: Vec<f64> = (0..d.params.len()).map(|c| d.covariance[(c, c)].max(0.0).sqrt()).collect();
    let mut cov = if problem.pose_rows() > 0 {
        covariance(&problem, &report, false)
    } else {
        // Data that close no loop equation (the Jacobian method): no residual figures.
        let nan = f64::NAN;
        Covariance {
            covariance: d.covariance.clone(),
            std: std.clone(),
            variance_factor: nan,
            dof: 0,
            singular_values: Vec::new(),
            rank: d.params.len(),
            condition_number: nan,
            o1: nan,
            indices: crate::analysis::observability::Indices {
                o1: nan,
                o3: nan,
                o4: nan,
                o5: nan,
                d_optimality: nan,
            },
        }
    };
    cov.std = std;
    cov.covariance = d.covariance.clone();
    let scale_observable = guards::scale_is_observable(&spec.options, model, loops, &prepared.layout, poses, &d.values);
    Ok(Solved {
        free: d.params.clone(),
        unidentifiable: Vec::new(),
        report,
        cov,
        covariance_scaled: false,
        scale_observable,
        guarded: false,
        derived: Some(d),
        outliers,
        notes: Vec::new(),
        selection: None,
        folds: None,
    })
}

/// Pre-fit (or derived start), identify, guards and the iterative solve.
fn solve_iteratively(spec: &Spec, prepared: &prepare::Prepared, poses: &[PoseRecord], derived: Option<Derived>) -> Result<Solved> {
    let (model, layout, loops) = (&*prepared.model, &prepared.layout, &prepared.loops);
    // Nominal values, with the parameters a zero prior sigma fixes at their prior means.
    let mut phi = layout.nominal();
    let held = spec.options.priors.fixed(layout);
    held.iter().for_each(|p| phi[p.index] = p.centre);
    let rows: usize = poses.iter().map(|p| loops.block(p).equations()).sum();
    let cand = candidates(&spec.options, &*spec.robot, loops, layout)?;
    spec.options.progress.stage("identifying");
    let mut start = match &derived {
        Some(d) => d.values.clone(),
        None => prefit(spec, prepared, poses, &cand, rows, phi.clone())?,
    };
    held.iter().for_each(|p| start[p.index] = p.centre);
    // A start on a singular point of the model's parametrisation (the planar arm's zero
    // reflector radius hides dth3) is lifted from the measured points.
    let mut notes: Vec<String> = priors::fixed_note(&spec.options.priors, layout).into_iter().collect();
    let lift = if spec.options.estimator.uses_derivatives() {
        // The measured points, for the lift only (dropped before the solve).
        let points: Vec<(&[f64], nalgebra::Vector3<f64>)> = poses
            .iter()
            .filter(|p| p.tool == 0)
            .filter_map(|p| loops.block(p).kind.measured_point(&p.reading).map(|m| (p.q.as_slice(), m)))
            .collect();
        model.lift_start(&start, &cand, &points)
    } else {
        None
    };
    if let Some(lifted) = lift {
        notes.push(lifted_note(layout, &start, &lifted));
        start = lifted;
    }
    // Identifiability is judged off any singular point of the parametrisation (a
    // derivative-free estimator keeps its nominal start).
    let judged_at = model.regular_point(&start);
    let solved = if data_selection::applies(&spec.options) {
        data_selection::select_and_fit(spec, prepared, poses, &judged_at, &cand, &start, notes)?
    } else {
        let ((free, unidentifiable), pass) = identify_with_pass(&spec.options, model, loops, layout, poses, &judged_at, &cand)?;
        let reuse = Reuse { pass, folds: None };
        fit_set(spec, prepared, poses, &start, reuse, free, unidentifiable, notes)?
    };
    Ok(Solved { derived, ..solved })
}

/// What a fit takes from earlier work and gives for later ([`fit_set`]).
struct Reuse {
    /// An earlier pass over the poses (the rank test's), the solve's first evaluation if it
    /// was at the same point ([`CalibrationProblem::prime`]).
    pass: Option<Pass>,
    /// Folds whose normal equations the solve's final pass also sums
    /// ([`CalibrationProblem::sum_folds`]), kept in [`Solved::folds`].
    folds: Option<Arc<Folds>>,
}

/// The iterative solve of one parameter set `free` from `start` (the unidentifiable
/// parameters held at nominal), with the guards, the covariance and the outlier diagnostics;
/// see [`Reuse`] for `reuse`.
#[allow(clippy::too_many_arguments)]
fn fit_set(
    spec: &Spec,
    prepared: &prepare::Prepared,
    poses: &[PoseRecord],
    start: &[f64],
    reuse: Reuse,
    free: Vec<usize>,
    unidentifiable: Vec<Unidentifiable>,
    notes: Vec<String>,
) -> Result<Solved> {
    let data_loc = Location::of(Source::Calibration);
    let (model, layout, loops) = (&*prepared.model, &prepared.layout, &prepared.loops);
    let mut notes = notes;
    let start = held_start(spec, layout, start, &unidentifiable);
    let rows: usize = poses.iter().map(|p| loops.block(p).equations()).sum();
    if free.is_empty() {
        return Err(Error::unsolvable(data_loc, "no parameter is identifiable from these data"));
    }
    if rows <= free.len() {
        return Err(Error::unsolvable(
            data_loc,
            format!(
                "too few poses: {} poses give {rows} equations ({} per pose), not more than the {} parameters they would have to determine; add poses",
                poses.len(),
                loops.blocks.iter().map(|b| b.equations().to_string()).collect::<Vec<_>>().join(" or "),
                free.len()
            ),
        ));
    }
    let scale_observable = guards::scale_is_observable(&spec.options, model, loops, layout, poses, &start);
    let guarded = !select::has_length_reference(&spec.options, loops, layout) && spec.options.guards;
    let mut problem = CalibrationProblem::new(model, loops, poses, start, free.clone());
    problem.priors = fit_priors(spec, layout, &free, guarded);
    if let Some(pass) = reuse.pass {
        problem.prime(pass);
    }
    // (A robust loss reweights in rounds of other problems: the folds would be summed in
    // vain.)
    if spec.options.loss.loss == robust::Loss::Linear {
        problem.sum_folds = reuse.folds;
    }
    spec.options.progress.stage(&format!("solving ({} parameters)", free.len()));
    let observer = |s: &str| spec.options.progress.stage(s);
    let input = Input {
        problem: &problem,
        joint_sigma: &spec.joint_sigma,
        max_iterations: spec.options.max_iterations,
        layout,
        aco: &spec.options.aco,
        progress: &observer,
    };
    spec.options.estimator.check(&input)?;
    let report = robust::solve(spec.options.estimator, &input, spec.options.loss);
    spec.options
        .progress
        .stage(&format!("covariance (solved in {} iterations)", report.iterations));
    let folds = problem.take_final_folds(&report.estimate).filter(|_| report.robust.is_none());
    let outliers = outliers::find(&problem, &report, free.len());
    let cov = if report.robust.is_some() {
        covariance_of(
            &problem,
            &report,
            spec.options.scale_covariance,
            outliers::inlier_cost(&problem, &report, &outliers),
        )
    } else {
        covariance(&problem, &report, spec.options.scale_covariance)
    };
    if report.corrected.is_some() {
        notes.push(corrections_note(
            spec.options.estimator.name(),
            report.data_cost(),
            &cov,
            spec.options.scale_covariance,
        ));
    }
    Ok(Solved {
        free,
        unidentifiable,
        report,
        cov,
        covariance_scaled: spec.options.scale_covariance,
        scale_observable,
        guarded,
        derived: None,
        outliers,
        notes,
        selection: None,
        folds,
    })
}

/// The start of a fit: `start` with the unidentifiable parameters at nominal (their
/// pre-fit moves are absorbed by the parameters they combine with, which the fit re-fits)
/// and the ones a zero prior sigma fixes at their prior means.
fn held_start(spec: &Spec, layout: &Layout, start: &[f64], unidentifiable: &[Unidentifiable]) -> Vec<f64> {
    let phi = layout.nominal();
    let mut start = start.to_vec();
    for u in unidentifiable {
        start[u.index] = phi[u.index];
    }
    spec.options.priors.fixed(layout).iter().for_each(|p| start[p.index] = p.centre);
    start
}

/// The pseudo-observations of a fit of `free`: the guards' a priori sigmas (loops without
/// a length reference) and the user's priors.
fn fit_priors(spec: &Spec, layout: &Layout, free: &[usize], guarded: bool) -> Vec<crate::problem::Prior> {
    let guard = guards::priors(layout, free, guards::prior_sigmas(&spec.options, guarded));
    priors::combine(guard, &spec.options.priors.soft(layout, free))
}

/// What an errors-in-variables estimator's chi-square says of the covariance (seed 000,
/// section 5.2: covariance matrices scaled post facto by chi^2).
fn corrections_note(name: &str, chi2: f64, cov: &Covariance, scaled: bool) -> String {
    let dof = chi2 / cov.variance_factor;
    let how = if scaled {
        "the covariance is scaled post facto by chi^2 / dof"
    } else {
        "the covariance is not scaled (`covariance = \"a-priori\"`)"
    };
    format!(
        "`{name}` estimated corrections to every reading (joints, instrument, constraint equations) with the parameters (maximum likelihood, seed 000, section 5.2; written to corrections.csv): chi^2 = {chi2:.4} over {dof:.1} degrees of freedom, chi^2 / dof = {:.4}; {how}",
        cov.variance_factor
    )
}

/// What the lifted start did (planar arm: the reflector offset as a 2-vector).
fn lifted_note(layout: &Layout, from: &[f64], to: &[f64]) -> String {
    let moved: Vec<String> = layout
        .params
        .iter()
        .enumerate()
        .filter(|(k, _)| (from[*k] - to[*k]).abs() > 0.0)
        .map(|(k, p)| format!("{} {:.4e} -> {:.4e} {}", p.name, from[k], to[k], p.quantity.unit()))
        .collect();
    format!(
        "the start sat on a singular point of the model's parametrisation (the planar arm's reflector radius l3 + dl3 = 0 hides dth3 from Gauss-Newton): the reflector offset was first estimated as a 2-vector (u, v) = (l3 + dl3)(cos dth3, sin dth3) by one linear least-squares step, and the fit started from dl3 = |(u, v)| - l3 and dth3 = its angle ({}); dl3, dth3 and their standard errors are then those of the regular polar fit, equal to first order to (u, v) and its covariance propagated",
        moved.join(", ")
    )
}

/// The campaign of averaged poses, or `None` when there was nothing to average.
fn averaged(poses: std::borrow::Cow<'_, [PoseRecord]>) -> Option<Campaign> {
    match poses {
        std::borrow::Cow::Borrowed(_) => None,
        std::borrow::Cow::Owned(p) => Some(Campaign::of(p)),
    }
}

/// Runs the whole calibration of `spec` on `calib` (and scores on `valid`).
pub fn calibrate(spec: &Spec, calib: &Campaign, valid: Option<&Campaign>) -> Result<Outcome> {
    // Repeated samples of a pose (rows sharing an id) are averaged first.
    let calib_blocks = spec.blocks.clone();
    let marker_fit = calib.marker_fit.clone();
    let kinds: Vec<&'static dyn crate::loops::LoopKind> = spec.blocks.iter().map(|b| b.kind).collect();
    let rows = &calib.poses;
    let (calib_poses, repeated) = samples::average(&kinds, &calib.poses);
    // Without repeated samples the campaigns are used as they are (no copy).
    let calib_owned = averaged(calib_poses);
    let calib = calib_owned.as_ref().unwrap_or(calib);
    let valid_owned = valid.and_then(|v| averaged(samples::average(&kinds, &v.poses).0));
    let valid = valid_owned.as_ref().or(valid);
    let averaged_spec;
    let spec = match &repeated {
        Some(r) => {
            let mut s = spec.clone();
            for (b, k) in s.blocks.iter_mut().zip(&r.samples_per_pose) {
                b.noise.sigma /= k.sqrt();
                b.noise.sigma_angle /= k.sqrt();
            }
            // The joint readings are averaged too.
            let k = r.rows as f64 / r.poses.max(1) as f64;
            for j in &mut s.joint_sigma {
                *j /= k.sqrt();
            }
            averaged_spec = s;
            &averaged_spec
        }
        None => spec,
    };
    let poses = &calib.poses[..];
    let estimator = spec.options.estimator;
    // A derived estimator works from the data and the robot's topology alone.
    let derived = {
        let (model, layout) = spec.robot.build();
        let loops = prepare::unattached(&spec.blocks);
        estimator.derive(&DeriveInput {
            model: &*model,
            robot: &*spec.robot,
            layout: &layout,
            loops: &loops,
            poses,
            joint_sigma: &spec.joint_sigma,
            instrument_sigmas: &spec.instrument_sigmas,
        })?
    };
    // The nominal model's errors (before) need the instrument registered where the data
    // measure tool points; the Jacobian method's data do not, and derive the base.
    let measures_points = calib.poses.iter().any(|p| {
        spec.blocks
            .get(p.block)
            .is_some_and(|b| b.kind.measured_point(&p.reading).is_some())
    });
    spec.options.progress.stage("registering the instrument");
    let prepared = prepare::prepare_with(spec, calib, valid, measures_points || derived.is_none())?;
    let (model, layout, loops) = (&*prepared.model, &prepared.layout, &prepared.loops);
    let phi = layout.nominal();
    // Derived values by name into the prepared layout (which adds the blocks' geometry).
    let derived = derived.map(|d| d.into_layout(&spec.robot.build().1, layout));
    let first = match derived.clone() {
        Some(d) if !estimator.refines() => take_derived(spec, &prepared, poses, d)?,
        d => solve_iteratively(spec, &prepared, poses, d)?,
    };
    let robust_fit = first.report.robust.clone();
    // The optional refit without the flagged poses (reported in the outcome, never silent).
    let (solved, refit) = if spec.options.refit && estimator.refines() && !first.outliers.flagged.is_empty() {
        let dropped = &first.outliers.flagged_index;
        let kept: Vec<PoseRecord> = poses
            .iter()
            .enumerate()
            .filter(|(i, _)| !dropped.contains(i))
            .map(|(_, p)| p.clone())
            .collect();
        let second = solve_iteratively(spec, &prepared, &kept, derived)?;
        let refit = outliers::Refit {
            dropped: first.outliers.flagged.clone(),
            poses: kept.len(),
            flagged_after: second.outliers.flagged.clone(),
        };
        (
            Solved {
                outliers: first.outliers,
                ..second
            },
            Some(refit),
        )
    } else {
        (first, None)
    };
    let Solved {
        free,
        unidentifiable,
        report,
        cov,
        covariance_scaled,
        scale_observable,
        guarded,
        derived,
        outliers,
        notes: solve_notes,
        selection,
        folds: _,
    } = solved;
    spec.options.progress.stage("scoring");
    let mut estimate = report.estimate.clone();
    let mut std = vec![0.0; layout.len()];
    let mut status = vec![Status::Fixed; layout.len()];
    for (c, &k) in free.iter().enumerate() {
        std[k] = cov.std[c];
        status[k] = Status::Identified;
    }
    // Unit vectors up to a gauge (plane normals) reported normalised.
    let mut cov = cov;
    gauge::normalise_unit_vectors(loops, layout, &free, &mut estimate, &mut std, &mut cov.covariance);
    for (c, &k) in free.iter().enumerate() {
        cov.std[c] = std[k];
    }
    // The hazard screens and the error statistics are independent: side by side.
    let hazard_context = hazards::Context {
        spec,
        rows,
        poses,
        model,
        loops,
        layout,
        estimate: &estimate,
        free: &free,
        unidentifiable: &unidentifiable,
        covariance: &cov,
    };
    let (hazard_warnings, (calibration, validation, predicted_validation, iso)) = rayon::join(
        || hazards::warnings(&hazard_context),
        || {
            let calibration = (error_stats(model, loops, &phi, poses), error_stats(model, loops, &estimate, poses));
            let validation = valid.map(|v| {
                (
                    error_stats(model, loops, &phi, &v.poses),
                    error_stats(model, loops, &estimate, &v.poses),
                )
            });
            let predicted_validation = valid.map(|v| {
                let at = CalibrationProblem::new(model, loops, &v.poses, estimate.clone(), free.clone());
                prediction::pose_error(&at, &estimate, &cov.covariance, &v.poses)
            });
            let iso = (
                iso9283(model, loops, &phi, &estimate, poses),
                valid.and_then(|v| iso9283(model, loops, &phi, &estimate, &v.poses)),
            );
            (calibration, validation, predicted_validation, iso)
        },
    );
    let joint_types = spec.robot.joint_types();
    let equations: Vec<Equations> = loops
        .blocks
        .iter()
        .enumerate()
        .map(|(b, block)| Equations {
            index: diagnostics::index_of(&joint_types, block),
            measured: diagnostics::measured_equations_per_pose(model, block, &estimate, poses.iter().filter(|p| p.block == b)),
        })
        .collect();
    let (mut warnings, degenerate) = diagnostics::warnings(&diagnostics::Findings {
        loops,
        equations: &equations,
        scale_observable,
        guarded,
        covariance: &cov,
        layout,
        estimate: &estimate,
        free: &free,
    });
    warnings.extend(report.warnings.iter().cloned());
    warnings.extend(diagnostics::readings_outside_limits(
        poses,
        &spec.limits,
        &spec.robot.joint_columns(),
    ));
    warnings.extend(hazard_warnings);
    warnings.extend(outliers::describe(&outliers, refit.as_ref(), spec.options.loss.loss));
    let robot = spec.robot.with_values(layout, &estimate);
    let (axes, jacobians, mut notes) = derived.map_or_else(Default::default, |d| (d.axes, d.jacobians, d.notes));
    if let Some(r) = &repeated {
        notes.push(samples::describe(r, &calib_blocks));
    }
    notes.extend(solve_notes);
    if report.trace.is_some() {
        notes.push(format!(
            "`{}` is derivative-free: its standard errors are the Gauss-Newton covariance at its estimate",
            estimator.name()
        ));
    }
    // The calibrated errors are the objective's terms when every pose has one (no pass
    // over the poses again).
    let objective = if calibration.1.positions.len() == poses.len() {
        measures_points_everywhere(loops, poses).then(|| calibration.1.positions.iter().fold(0.0, |s, e| s + e))
    } else {
        crate::estimate::aco::objective(model, loops, poses, &estimate)
    };
    let prior_rows = priors::rows(&spec.options.priors, layout, &free, &estimate, &std);
    Ok(Outcome {
        model: prepared.model.clone(),
        robot,
        layout: prepared.layout.clone(),
        loops: prepared.loops.clone(),
        estimate,
        std,
        status,
        free,
        unidentifiable,
        covariance: cov,
        covariance_scaled,
        estimator: estimator.name(),
        solve: report,
        calibration,
        validation,
        predicted_validation,
        iso9283: iso,
        base_registered: prepared.base_registered,
        poses: poses.len(),
        warnings,
        scale_observable,
        degenerate,
        equations,
        axes,
        jacobians,
        notes,
        repeated,
        marker_fit,
        outliers,
        refit,
        robust: robust_fit,
        objective,
        priors: prior_rows,
        selection,
        selection_method: (spec.options.selection == Selection::Auto).then(|| {
            if data_selection::applies(&spec.options) {
                "data"
            } else {
                "noise-bound"
            }
        }),
    })
}

/// Whether every pose measures a tool point (the objective of
/// [`crate::estimate::aco::objective`] is then defined).
fn measures_points_everywhere(loops: &Loops, poses: &[PoseRecord]) -> bool {
    poses.iter().all(|p| loops.block(p).kind.measured_point(&p.reading).is_some())
}

/// The identified parameters' z-scores (estimate - truth) / std against `truth` values.
pub fn z_scores(outcome: &Outcome, truth: &[f64]) -> Vec<(String, f64)> {
    outcome
        .free
        .iter()
        .map(|&k| {
            (
                outcome.layout.params[k].name.clone(),
                (outcome.estimate[k] - truth[k]) / outcome.std[k],
            )
        })
        .collect()
}

/// Whitened residuals of `phi` on `poses`, for diagnostics.
pub fn whitened_residuals(model: &dyn Kinematics, loops: &Loops, phi: &[f64], poses: &[PoseRecord]) -> DVector<f64> {
    CalibrationProblem::new(model, loops, poses, phi.to_vec(), vec![]).residuals_at(phi)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::campaign::Reading;

    fn pose(i: usize) -> PoseRecord {
        PoseRecord {
            id: i.to_string().into(),
            line: (i + 2) as u32,
            q: smallvec::smallvec![i as f64],
            reading: Reading::none(),
            tool: 0,
            block: 0,
            target: None,
            joint: None,
            dirs: Default::default(),
        }
    }

    #[test]
    fn spread_sample_takes_evenly_spaced_distinct_poses() {
        let poses: Vec<PoseRecord> = (0..1000).map(pose).collect();
        assert!(spread_sample(&poses[..256], 256).is_none());
        let s = spread_sample(&poses, 256).unwrap();
        assert_eq!(s.len(), 256);
        let idx: Vec<usize> = s.iter().map(|p| p.q[0] as usize).collect();
        assert_eq!(idx[0], 0);
        assert!(idx.windows(2).all(|w| w[1] > w[0] && w[1] - w[0] <= 4));
        assert!(*idx.last().unwrap() >= 995);
    }
}
