//! The calibration pipeline: registration of an unknown instrument pose, identifiability,
//! the least-squares solve, covariance and error statistics (exchange format v1).

use nalgebra::{DMatrix, DVector, Vector3};

use crate::analysis::covariance::{covariance_parts, Covariance};
use crate::analysis::identifiability::{self, Dropped};
use crate::analysis::stats::{error_stats, ErrorStats};
use crate::error::{Error, Location, Result};
use crate::estimate::lm::{levenberg_marquardt, LeastSquares, LmOptions, LmReport};
use crate::io::data::{Campaign, PoseRecord};
use crate::io::setup::{Kind, Selection, Setup};
use crate::loops::kinds::perpendicular_pair;
use crate::loops::{start, Block, Loops};
use crate::model::serial::Frame6;
use crate::model::Chain;
use crate::params::{Group, Layout, Quantity};
use crate::problem::{input_noise_weights, CalibrationProblem};
use crate::register::{register, RegistrationError};

/// Whether a parameter was estimated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// Estimated from the data.
    Identified,
    /// Kept at its nominal value (by the user, or because it is unidentifiable).
    Fixed,
}

/// An unidentifiable parameter with the reason, by name.
#[derive(Debug, Clone, PartialEq)]
pub struct Unidentifiable {
    /// Parameter index in the layout.
    pub index: usize,
    /// Human-readable reason, e.g. "no effect on the measurements" or
    /// "d1 = +1.000 base.z".
    pub reason: String,
    /// The combination of kept parameters (index, coefficient).
    pub combination: Vec<(usize, f64)>,
}

/// Everything a calibration produced.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The model.
    pub chain: Chain,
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
    /// Levenberg–Marquardt report.
    pub lm: LmReport,
    /// Errors on the calibration data: nominal (before) and calibrated (after).
    pub calibration: (ErrorStats, ErrorStats),
    /// Errors on the validation data, if any.
    pub validation: Option<(ErrorStats, ErrorStats)>,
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
    /// Per block: independent loop equations per pose measured from the Jacobian rank
    /// (median over poses); equals the calibration index C unless the setup or data are
    /// special.
    pub measured_equations: Vec<usize>,
}

/// Registers the nominal model's tool points onto the measured ones and returns the base
/// frame (measurement frame -> robot base).
pub fn register_base(chain: &Chain, layout: &Layout, phi: &[f64], poses: &[PoseRecord], data: &Location) -> Result<Frame6> {
    // Model points with an identity base.
    let mut phi0 = phi.to_vec();
    for (k, p) in layout.params.iter().enumerate() {
        if p.group == Group::Base {
            phi0[k] = 0.0;
        }
    }
    let with_point: Vec<&PoseRecord> = poses.iter().filter(|p| p.measured.position().is_some()).collect();
    let a: Vec<Vector3<f64>> = with_point
        .iter()
        .map(|p| chain.tool_frame(&phi0, &p.q, p.tool).translation.vector)
        .collect();
    let b: Vec<Vector3<f64>> = with_point.iter().filter_map(|p| p.measured.position()).collect();
    match register(&a, &b) {
        Ok(t) => Ok(Frame6::from_isometry(&t)),
        Err(RegistrationError::TooFewPoints(n)) => Err(Error::unsolvable(
            data.clone(),
            format!("{n} poses are too few to register the unknown instrument pose (need at least 3)"),
        )),
        Err(RegistrationError::Collinear) => Err(Error::unsolvable(
            data.clone(),
            "degenerate data: the nominal tool points are collinear, so the unknown instrument pose cannot be registered",
        )),
    }
}

/// Candidate parameters (layout indices, priority order) for the setup's selection.
pub fn candidates(setup: &Setup, layout: &Layout) -> Result<Vec<usize>> {
    let loc = Location::file(&setup.path).field("identify.parameters");
    let mut c: Vec<usize> = match &setup.selection {
        Selection::Auto => (0..layout.len()).filter(|&k| layout.params[k].group != Group::Extra).collect(),
        Selection::Offsets => (0..layout.len())
            .filter(|&k| {
                let p = &layout.params[k];
                match p.group {
                    Group::Block | Group::Base | Group::Tool(_) => true,
                    Group::Joint(i) => p.name == setup.robot.offset_name(i),
                    Group::Extra => false,
                }
            })
            .collect(),
        Selection::List(names) => {
            let mut v = Vec::new();
            for n in names {
                match layout.index_of(n) {
                    Some(k) if !v.contains(&k) => v.push(k),
                    Some(_) => {}
                    None => {
                        return Err(Error::input(
                            loc.clone(),
                            format!("unknown parameter `{n}` (known: {})", layout.names().join(", ")),
                        ))
                    }
                }
            }
            v
        }
    };
    for e in &setup.extra {
        if let Some(k) = layout.index_of(e) {
            if !c.contains(&k) {
                c.push(k);
            }
        }
    }
    if !setup.measurement.kind.uses_orientation() {
        // Tool orientation cannot move a point: not a candidate of a point loop, unless
        // the user insists (then identifiability names it).
        if !matches!(setup.selection, Selection::List(_)) {
            c.retain(|&k| !(matches!(layout.params[k].group, Group::Tool(_)) && layout.params[k].quantity == Quantity::Angle));
        }
    }
    c.sort_by_key(|&k| layout.params[k].group);
    Ok(c)
}

/// Formats "name = +1.000 other - 0.500 third".
fn combination_text(layout: &Layout, name: &str, combo: &[(usize, f64)]) -> String {
    let mut s = format!("{name} =");
    for (i, (k, c)) in combo.iter().take(4).enumerate() {
        let sign = if *c < 0.0 {
            "-"
        } else if i == 0 {
            ""
        } else {
            "+"
        };
        s += &format!(" {sign}{:.4} {}", c.abs(), layout.params[*k].name);
    }
    if combo.len() > 4 {
        s += &format!(" (+{} more)", combo.len() - 4);
    }
    s
}

/// Splits the candidates into free and unidentifiable parameters at values `phi`
/// (see [`identifiability`]); an explicit list with unidentifiable names is an error.
pub fn identify(
    setup: &Setup,
    chain: &Chain,
    loops: &Loops,
    layout: &Layout,
    poses: &[PoseRecord],
    phi: &[f64],
    cand: &[usize],
) -> Result<(Vec<usize>, Vec<Unidentifiable>)> {
    // A constraint's own geometry (plane, line, pivot, fixture) is expressed in the robot
    // base frame, so the instrument-to-base pose cannot be separated from it; the residual
    // vector is not exactly invariant under the constraint's symmetries (only its norm is),
    // so the rank test alone would not catch every such direction.
    let base_inseparable = loops.has_own_geometry() && !loops.measures_positions();
    let mut pre_dropped = Vec::new();
    let cand: Vec<usize> = cand
        .iter()
        .cloned()
        .filter(|&k| {
            let drop = base_inseparable && layout.params[k].group == Group::Base;
            if drop {
                pre_dropped.push(Unidentifiable {
                    index: k,
                    reason: format!(
                        "{} is not separable from the `{}` constraint's own geometry, which is expressed in the robot base frame",
                        layout.params[k].name,
                        loops.kind_names()
                    ),
                    combination: vec![],
                });
            }
            !drop
        })
        .collect();
    let cand = &cand[..];
    let probe = CalibrationProblem::new(chain, loops, poses, phi.to_vec(), cand.to_vec());
    // Identifiability from the triangular factor R of J: same inner products (J^T J =
    // R^T R), so the same decisions and combinations, at O(n^2) memory.
    let mut r0 = DVector::zeros(probe.num_residuals());
    probe.evaluate(phi, &mut r0, None);
    let (j0, _) = probe.factor_at(phi, &r0);
    let max_std: Vec<f64> = cand
        .iter()
        .map(|&k| match layout.params[k].quantity {
            Quantity::Length => setup.max_std.0,
            Quantity::Angle => setup.max_std.1,
            Quantity::Ratio => setup.max_std.2,
        })
        .collect();
    let sel = identifiability::select_with_bounds(&j0, setup.rank_tolerance, &max_std);
    let mut unidentifiable: Vec<Unidentifiable> = pre_dropped;
    unidentifiable.extend(sel.dropped.iter().map(|d: &Dropped| {
        let index = cand[d.candidate];
        let combination: Vec<(usize, f64)> = d.combination.iter().map(|&(c, v)| (cand[c], v)).collect();
        let name = &layout.params[index].name;
        let reason = if d.no_effect {
            format!("{name} has no effect on the measurements")
        } else if combination.is_empty() {
            format!("{name} is not separable from the other parameters")
        } else {
            combination_text(layout, name, &combination)
        };
        Unidentifiable {
            index,
            reason,
            combination,
        }
    }));
    if let Selection::List(_) = setup.selection {
        if !unidentifiable.is_empty() && (loops.has_length_reference() || !setup.guards) {
            let why: Vec<String> = unidentifiable.iter().map(|u| u.reason.clone()).collect();
            return Err(Error::unsolvable(
                Location::file(&setup.path).field("identify.parameters"),
                format!(
                    "unobservable parameters in these data: {}; remove them or use \"auto\"",
                    why.join("; ")
                ),
            ));
        }
    }
    let mut kept: Vec<usize> = sel.kept.iter().map(|&c| cand[c]).collect();
    // Without a length reference the loop cannot see the overall scale: hold the longest
    // identifiable robot length (the scale reference) at nominal, so that the fit cannot
    // slide along the scale direction toward the zero-length solution.
    if !loops.has_length_reference() && setup.guards {
        let reference = kept
            .iter()
            .cloned()
            .filter(|&k| matches!(layout.params[k].group, Group::Joint(_)) && layout.params[k].quantity == Quantity::Length)
            .max_by(|&a, &b| layout.params[a].nominal.abs().total_cmp(&layout.params[b].nominal.abs()));
        if let Some(k) = reference {
            unidentifiable.push(Unidentifiable {
                index: k,
                reason: format!(
                    "{} is held at nominal as the scale reference: the `{}` loop has no length reference, so every length is estimated relative to it",
                    layout.params[k].name,
                    loops.kind_names()
                ),
                combination: vec![],
            });
            kept.retain(|&c| c != k);
        }
    }
    Ok((kept, unidentifiable))
}

/// Scale of "implausibly far" moves of the robot's lengths, angles and ratios: a move of
/// more than five of these from nominal is flagged.
pub const PLAUSIBLE_MOVE: (f64, f64, f64) = (0.005, 0.02, 0.01);

/// A variance factor below this flags a solution whose residuals are far below the
/// stated noise (a degenerate fit).
pub const SUSPICIOUS_VARIANCE_FACTOR: f64 = 0.05;

fn prior_sigma(q: Quantity) -> f64 {
    match q {
        Quantity::Length => PLAUSIBLE_MOVE.0,
        Quantity::Angle => PLAUSIBLE_MOVE.1,
        Quantity::Ratio => PLAUSIBLE_MOVE.2,
    }
}

/// Appends the block's own parameters (exchange format "Closed-loop kinds") to the layout
/// with start values (user guesses, else fitted to the nominal predictions).
fn attach_block(setup: &Setup, chain: &Chain, layout: &mut Layout, phi: &mut Vec<f64>, block: &mut Block, poses: &[PoseRecord]) {
    let kind = block.kind;
    let planes = start::plane_ids(poses);
    if !start::parameter_names(kind, &planes).is_empty() && poses.is_empty() {
        return;
    }
    let names = start::parameter_names(kind, &planes);
    let starts = start::start_values(kind, &planes, chain, phi, poses);
    let mut own = Vec::new();
    for ((name, q), v0) in names.iter().zip(starts) {
        let v = setup.measurement.guesses.iter().find(|g| &g.0 == name).map_or(v0, |g| g.1);
        own.push(layout.push(name.clone(), v, *q, Group::Block));
        phi.push(v);
    }
    if matches!(kind, Kind::Line | Kind::LineOrientation | Kind::Hinge) {
        let u = Vector3::new(phi[own[3]], phi[own[4]], phi[own[5]]);
        let u = if u.norm() > 0.0 { u.normalize() } else { Vector3::z() };
        block.geometry.basis = perpendicular_pair(&u);
    }
    block.geometry.own = own;
    block.geometry.planes = planes;
    let q0 = vec![0.0; chain.num_joints];
    let t = chain.tool_frame(phi, &q0, 0).translation.vector - chain.flange_frame(phi, &q0).translation.vector;
    block.geometry.tool_length = t.norm().max(0.05);
}

/// Runs the whole calibration of `setup` on `calib` (and scores on `valid`).
pub fn calibrate(setup: &Setup, calib: &Campaign, valid: Option<&Campaign>) -> Result<Outcome> {
    let data_loc = Location::file(&setup.measurement.data);
    let (chain, mut layout) = setup.robot.build();
    let mut loops = Block::from_measurement(&setup.measurement);
    let mut phi = layout.nominal();
    let base_registered = !setup.base_known && loops.measures_positions();
    if loops.blocks.iter().any(|b| b.kind == Kind::Theodolite) && !setup.base_known && !loops.measures_positions() {
        return Err(Error::input(
            Location::file(&setup.path).field("robot.base"),
            "a theodolite measurement needs the instrument's approximate pose in [robot.base] (it cannot be registered from angles)",
        ));
    }
    if base_registered {
        let base = register_base(&chain, &layout, &phi, &calib.poses, &data_loc)?;
        let vals = [base.xyz[0], base.xyz[1], base.xyz[2], base.rpy[0], base.rpy[1], base.rpy[2]];
        for (name, v) in ["base.x", "base.y", "base.z", "base.roll", "base.pitch", "base.yaw"]
            .iter()
            .zip(vals)
        {
            let k = layout.index_of(name).expect("base parameters exist");
            layout.params[k].nominal = v;
            phi[k] = v;
        }
    }
    for (b, block) in loops.blocks.iter_mut().enumerate() {
        // A single-kind campaign uses its poses as they are; a mixed one copies each block's.
        let own_poses: std::borrow::Cow<[PoseRecord]> = if b == 0 && calib.poses.iter().all(|p| p.block == 0) {
            std::borrow::Cow::Borrowed(&calib.poses[..])
        } else {
            std::borrow::Cow::Owned(calib.poses.iter().filter(|p| p.block == b).cloned().collect())
        };
        attach_block(setup, &chain, &mut layout, &mut phi, block, &own_poses);
        let m = own_poses.len() * block.equations();
        let own_count = block.geometry.own.len();
        if own_count > 0 && m <= own_count {
            return Err(Error::unsolvable(
                data_loc,
                format!(
                    "too few poses for the `{}` block's own geometry: {} poses give {m} equations for its {own_count} parameters",
                    block.kind.name(),
                    own_poses.len()
                ),
            ));
        }
    }
    if let Some(v) = valid {
        let planes: Vec<usize> = loops.blocks.iter().flat_map(|b| b.geometry.planes.clone()).collect();
        for id in start::plane_ids(&v.poses) {
            if !planes.contains(&id) {
                return Err(Error::input(
                    Location::file(setup.validation.as_deref().unwrap_or(&setup.measurement.data)).field("plane"),
                    format!("plane {id} of the validation data is not in the calibration data, so its geometry is unknown"),
                ));
            }
        }
    }
    let m = CalibrationProblem::new(&chain, &loops, &calib.poses, vec![], vec![]).pose_rows();
    let cand = candidates(setup, &layout)?;
    let opts = LmOptions {
        max_iterations: setup.method.max_iterations,
        ftol: 1e-12,
        xtol: 1e-10,
        ..LmOptions::default()
    };
    // Stage 1: the instrument, constraint and tool frames alone (the robot held at
    // nominal: a well-posed fit), so that the identifiability of the robot's own
    // parameters is judged at a sensible tool point and constraint rather than at rough
    // guesses (a tool guess on the last axis hides that joint's offset).
    let frames: Vec<usize> = cand
        .iter()
        .cloned()
        .filter(|&k| matches!(layout.params[k].group, Group::Block | Group::Base | Group::Tool(_)))
        .collect();
    let mut start = phi.clone();
    if !frames.is_empty() && frames.len() < cand.len() {
        let auto = Setup {
            selection: Selection::Auto,
            ..setup.clone()
        };
        let (fr, _) = identify(&auto, &chain, &loops, &layout, &calib.poses, &phi, &frames)?;
        if !fr.is_empty() && fr.len() < m {
            let rigid = CalibrationProblem::new(&chain, &loops, &calib.poses, phi.clone(), fr);
            // Only a start for the full fit: loose tolerances.
            let pre_opts = LmOptions {
                max_iterations: 30,
                ftol: 1e-8,
                xtol: 1e-6,
                ..opts
            };
            let pre = levenberg_marquardt(&rigid, &rigid.start(), &pre_opts);
            let moved_sanely = rigid.full(&pre.x).iter().zip(&phi).all(|(a, b)| (a - b).abs() < 10.0);
            if pre.converged() && moved_sanely {
                start = rigid.full(&pre.x);
            }
        }
    }
    // Identifiability at the start values.
    let (free, unidentifiable) = identify(setup, &chain, &loops, &layout, &calib.poses, &start, &cand)?;
    // Unidentifiable parameters stay at their nominal values (their stage-1 moves are
    // absorbed by the parameters they combine with, which the solve below re-fits).
    for u in &unidentifiable {
        start[u.index] = phi[u.index];
    }
    if free.is_empty() {
        return Err(Error::unsolvable(data_loc, "no parameter is identifiable from these data"));
    }
    if m <= free.len() {
        return Err(Error::unsolvable(
            data_loc,
            format!(
                "too few poses: {} poses give {m} equations ({} per pose), not more than the {} parameters they would have to determine; add poses",
                calib.poses.len(),
                loops.blocks.iter().map(|b| b.equations().to_string()).collect::<Vec<_>>().join(" or "),
                free.len()
            ),
        ));
    }
    let scale_observable = scale_is_observable(&chain, &loops, &layout, &calib.poses, &start);
    // A priori sigmas on the robot's geometry (`[identify] prior_length`, `prior_angle`;
    // by default 5 mm and 0.02 rad for loops without a length reference): pseudo-
    // observations that keep the fit in the physical basin near the nominal, away from the
    // degenerate exact solutions (an arm whose axes meet in one point never moves its tool
    // point, and satisfies every plane, point or ball-bar constraint).
    let guarded = !loops.has_length_reference() && setup.guards;
    let prior_sigmas = setup.priors.or(guarded.then_some((PLAUSIBLE_MOVE.0, PLAUSIBLE_MOVE.1)));
    let priors: Vec<(usize, f64, f64)> = match prior_sigmas {
        Some((pl, pa)) => free
            .iter()
            .filter(|&&k| matches!(layout.params[k].group, Group::Joint(_) | Group::Tool(_) | Group::Extra))
            .filter_map(|&k| match layout.params[k].quantity {
                Quantity::Length => Some((k, layout.params[k].nominal, pl)),
                Quantity::Angle => Some((k, layout.params[k].nominal, pa)),
                Quantity::Ratio => None,
            })
            .collect(),
        None => vec![],
    };
    let mut problem = CalibrationProblem::new(&chain, &loops, &calib.poses, start, free.clone());
    problem.priors = priors.clone();
    let mut lm = levenberg_marquardt(&problem, &problem.start(), &opts);
    let mut estimate = problem.full(&lm.x);
    // Weighted least squares with input noise: the readings' noise enters each pose's
    // residual covariance as J_q P J_q^T; the weights are evaluated at the current
    // estimate and held for one solve, until the estimate stops moving.
    let mut weights = None;
    if setup.method.estimator == "weighted" && setup.measurement.joint_sigma.iter().any(|&s| s > 0.0) {
        for _ in 0..6 {
            let w = input_noise_weights(&chain, &loops, &calib.poses, &estimate, &setup.measurement.joint_sigma);
            let mut wp = CalibrationProblem::new(&chain, &loops, &calib.poses, estimate.clone(), free.clone());
            wp.priors = problem.priors.clone();
            wp.weights = Some(w.clone());
            let next = levenberg_marquardt(&wp, &wp.start(), &opts);
            let new_estimate = wp.full(&next.x);
            let moved = free
                .iter()
                .map(|&k| (new_estimate[k] - estimate[k]).abs() / (estimate[k].abs() + 1e-3))
                .fold(0.0, f64::max);
            let mut history = lm.history.clone();
            history.extend(next.history.iter().skip(1));
            lm = LmReport {
                iterations: lm.iterations + next.iterations,
                evaluations: lm.evaluations + next.evaluations,
                history,
                ..next
            };
            estimate = new_estimate;
            weights = Some(w);
            if moved < 1e-9 {
                break;
            }
        }
    }
    // Covariance from R of the data rows, with the prior rows below it.
    let data_rows = problem.pose_rows();
    let mut data_only = CalibrationProblem::new(&chain, &loops, &calib.poses, estimate.clone(), free.clone());
    data_only.weights = weights;
    let (r_data, _) = data_only.factor_at(&estimate, &lm.residuals.rows(0, data_rows).into_owned());
    let np = problem.priors.len();
    let mut compact = DMatrix::zeros(r_data.nrows() + np, free.len());
    compact.view_mut((0, 0), (r_data.nrows(), free.len())).copy_from(&r_data);
    for (i, &(k, _, sg)) in problem.priors.iter().enumerate() {
        if let Some(col) = free.iter().position(|&f| f == k) {
            compact[(r_data.nrows() + i, col)] = 1.0 / sg;
        }
    }
    let data_cost = lm.residuals.rows(0, data_rows).norm_squared();
    let cov = covariance_parts(&compact, data_rows, data_cost, np, setup.method.scale_covariance);
    let mut std = vec![0.0; layout.len()];
    let mut status = vec![Status::Fixed; layout.len()];
    for (c, &k) in free.iter().enumerate() {
        std[k] = cov.std[c];
        status[k] = Status::Identified;
    }
    let calibration = (
        error_stats(&chain, &loops, &phi, &calib.poses),
        error_stats(&chain, &loops, &estimate, &calib.poses),
    );
    let validation = valid.map(|v| {
        (
            error_stats(&chain, &loops, &phi, &v.poses),
            error_stats(&chain, &loops, &estimate, &v.poses),
        )
    });
    let measured_equations: Vec<usize> = (0..loops.blocks.len())
        .map(|b| measured_equations_per_pose(&chain, &loops.blocks[b], &estimate, calib.poses.iter().filter(|p| p.block == b)))
        .collect();
    let mut warnings = Vec::new();
    for (b, &me) in loops.blocks.iter().zip(&measured_equations) {
        if me != b.equations() {
            warnings.push(format!(
                "the data give {me} independent loop equations per pose, not the {} of the calibration index of a `{}` loop (a special or degenerate configuration)",
                b.equations(),
                b.kind.name()
            ));
        }
    }
    if !scale_observable {
        warnings.push(format!(
            "the `{}` loop has no length reference: scaling every length of arm and constraint together leaves the residuals unchanged{}",
            loops.kind_names(),
            if guarded {
                "; the longest robot length is held at nominal to set the scale (lengths are relative to it) and a priori sigmas keep the geometry near nominal"
            } else {
                " and no guard is on: the fit may collapse toward zero lengths"
            }
        ));
    }
    if cov.variance_factor.is_finite() && cov.variance_factor < SUSPICIOUS_VARIANCE_FACTOR {
        warnings.push(format!(
            "the residuals are far below the stated noise (variance factor {:.3e}): the solution may be degenerate (lengths collapsing toward zero, a constraint fitted exactly) or the stated sigma too large",
            cov.variance_factor
        ));
    }
    for &k in &free {
        let p = &layout.params[k];
        // Tool points are often rough guesses; the robot's own geometry is not.
        if matches!(p.group, Group::Joint(_)) {
            let moved = (estimate[k] - p.nominal).abs();
            let limit = 5.0 * prior_sigma(p.quantity);
            if moved > limit {
                warnings.push(format!(
                    "{} moved implausibly far from nominal ({moved:.4e}, more than {limit:.3e})",
                    p.name
                ));
            }
        }
    }
    let degenerate = !scale_observable && cov.variance_factor.is_finite() && cov.variance_factor < SUSPICIOUS_VARIANCE_FACTOR;
    Ok(Outcome {
        degenerate,
        warnings,
        scale_observable,
        measured_equations,
        chain,
        layout,
        loops,
        estimate,
        std,
        status,
        free,
        unidentifiable,
        covariance: cov,
        lm,
        calibration,
        validation,
        base_registered,
        poses: calib.poses.len(),
    })
}

/// Whether the overall scale of lengths is observable. For a loop without a length
/// reference the whitened residual is homogeneous of degree one in all lengths, so the
/// Jacobian along the scale direction v_s (the current value of every length parameter,
/// zero elsewhere) reproduces the residual: J v_s = r. That identity, tested to 1e-6, is
/// the scale's null direction at any exact solution.
fn scale_is_observable(chain: &Chain, loops: &Loops, layout: &Layout, poses: &[PoseRecord], phi: &[f64]) -> bool {
    if loops.has_length_reference() {
        // Measured positions or lengths fix the scale by construction.
        return true;
    }
    let lengths: Vec<usize> = (0..layout.len())
        .filter(|&k| layout.params[k].quantity == Quantity::Length)
        .collect();
    let probe = CalibrationProblem::new(chain, loops, poses, phi.to_vec(), lengths.clone());
    let mut j = DMatrix::zeros(probe.num_residuals(), lengths.len());
    let mut r = DVector::zeros(probe.num_residuals());
    probe.evaluate(phi, &mut r, Some(&mut j));
    let vs = DVector::from_iterator(lengths.len(), lengths.iter().map(|&k| phi[k]));
    let jv = &j * vs;
    (jv - &r).norm() > 1e-6 * r.norm().max(f64::MIN_POSITIVE)
}

/// Median over poses of the rank of the whitened loop Jacobian in all the loop's joint
/// variables of one pose: the robot's readings and the instrument's readings (seed 000,
/// section 3: C = S - M counts the independent equations each pose gives).
fn measured_equations_per_pose<'p>(chain: &Chain, block: &Block, phi: &[f64], poses: impl Iterator<Item = &'p PoseRecord>) -> usize {
    let c = block.equations();
    let readings = block.kind.readings();
    if readings >= c {
        // The instrument's own readings enter with an invertible Jacobian.
        return c;
    }
    let mut d = crate::model::ToolDerivatives::new(chain);
    let mut ranks: Vec<usize> = poses
        .take(200)
        .map(|p| {
            chain.tool_derivatives(phi, &p.q, p.tool, &mut d);
            let jq = block.joint_jacobian(phi, p, &d);
            let sv = jq.singular_values();
            let smax = sv.iter().cloned().fold(0.0, f64::max);
            sv.iter().filter(|&&s| s > 1e-9 * smax.max(f64::MIN_POSITIVE)).count()
        })
        .collect();
    ranks.sort_unstable();
    ranks.get(ranks.len() / 2).cloned().unwrap_or(0)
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

/// The estimated robot (the setup's with estimated values) for writing out.
pub fn estimated_robot(setup: &Setup, outcome: &Outcome) -> crate::model::robot::Robot {
    setup.robot.with_values(&outcome.layout, &outcome.estimate)
}

/// Residuals of `phi` on `poses` (whitened), for tests and diagnostics.
pub fn whitened_residuals(chain: &Chain, loops: &Loops, phi: &[f64], poses: &[PoseRecord]) -> DVector<f64> {
    let problem = CalibrationProblem::new(chain, loops, poses, phi.to_vec(), vec![]);
    let mut r = DVector::zeros(problem.num_residuals());
    problem.evaluate(phi, &mut r, None);
    r
}
