//! The calibration pipeline: registration of an unknown instrument pose, identifiability,
//! the least-squares solve, covariance and error statistics (exchange format v1).

use nalgebra::{DMatrix, DVector, Vector3};

use crate::analysis::covariance::{covariance, Covariance};
use crate::analysis::identifiability::{self, Dropped};
use crate::analysis::stats::{error_stats, ErrorStats};
use crate::error::{Error, Location, Result};
use crate::estimate::lm::{levenberg_marquardt, LeastSquares, LmOptions, LmReport};
use crate::io::data::{Campaign, PoseRecord};
use crate::io::setup::{Kind, Selection, Setup};
use crate::loops::Block;
use crate::model::serial::Frame6;
use crate::model::Chain;
use crate::params::{Group, Layout, Quantity};
use crate::problem::CalibrationProblem;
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
    /// The measurement block.
    pub block: Block,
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
    let a: Vec<Vector3<f64>> = poses.iter().map(|p| chain.tool_frame(&phi0, &p.q, p.tool).translation.vector).collect();
    let b: Vec<Vector3<f64>> = poses.iter().map(|p| p.measured.position()).collect();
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
                    Group::Base | Group::Tool(_) => true,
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
                    None => return Err(Error::input(loc.clone(), format!("unknown parameter `{n}` (known: {})", layout.names().join(", ")))),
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
    if setup.measurement.kind == Kind::Position {
        // Tool orientation cannot move a point: not a candidate of a position loop, unless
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
        let sign = if *c < 0.0 { "-" } else if i == 0 { "" } else { "+" };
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
    block: &Block,
    layout: &Layout,
    poses: &[PoseRecord],
    phi: &[f64],
    cand: &[usize],
) -> Result<(Vec<usize>, Vec<Unidentifiable>)> {
    let probe = CalibrationProblem {
        chain,
        block,
        poses,
        phi: phi.to_vec(),
        free: cand.to_vec(),
    };
    let mut j0 = DMatrix::zeros(probe.num_residuals(), cand.len());
    probe.jacobian(&probe.start(), &mut j0);
    let max_std: Vec<f64> = cand
        .iter()
        .map(|&k| match layout.params[k].quantity {
            Quantity::Length => setup.max_std.0,
            Quantity::Angle => setup.max_std.1,
            Quantity::Ratio => setup.max_std.2,
        })
        .collect();
    let sel = identifiability::select_with_bounds(&j0, setup.rank_tolerance, &max_std);
    let unidentifiable: Vec<Unidentifiable> = sel
        .dropped
        .iter()
        .map(|d: &Dropped| {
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
            Unidentifiable { index, reason, combination }
        })
        .collect();
    if let Selection::List(_) = setup.selection {
        if !unidentifiable.is_empty() {
            let why: Vec<String> = unidentifiable.iter().map(|u| u.reason.clone()).collect();
            return Err(Error::unsolvable(
                Location::file(&setup.path).field("identify.parameters"),
                format!("unobservable parameters in these data: {}; remove them or use \"auto\"", why.join("; ")),
            ));
        }
    }
    Ok((sel.kept.iter().map(|&c| cand[c]).collect(), unidentifiable))
}

/// Runs the whole calibration of `setup` on `calib` (and scores on `valid`).
pub fn calibrate(setup: &Setup, calib: &Campaign, valid: Option<&Campaign>) -> Result<Outcome> {
    let data_loc = Location::file(&setup.measurement.data);
    let (chain, mut layout) = setup.robot.build();
    let block = Block::from_measurement(&setup.measurement);
    let mut phi = layout.nominal();
    let base_registered = !setup.base_known;
    if base_registered {
        let base = register_base(&chain, &layout, &phi, &calib.poses, &data_loc)?;
        let vals = [base.xyz[0], base.xyz[1], base.xyz[2], base.rpy[0], base.rpy[1], base.rpy[2]];
        for (name, v) in ["base.x", "base.y", "base.z", "base.roll", "base.pitch", "base.yaw"].iter().zip(vals) {
            let k = layout.index_of(name).expect("base parameters exist");
            layout.params[k].nominal = v;
            phi[k] = v;
        }
    }
    let cand = candidates(setup, &layout)?;
    let m = calib.poses.len() * block.equations();
    let opts = LmOptions {
        max_iterations: setup.method.max_iterations,
        ftol: 1e-12,
        xtol: 1e-10,
        ..LmOptions::default()
    };
    // Stage 1: the instrument and tool frames alone (a well-posed rigid fit), so that the
    // identifiability of the robot's own parameters is judged at a sensible tool point
    // rather than at a rough guess (a tool guess on the last axis hides that joint's offset).
    let frames: Vec<usize> = cand.iter().cloned().filter(|&k| matches!(layout.params[k].group, Group::Base | Group::Tool(_))).collect();
    let mut start = phi.clone();
    if !frames.is_empty() && frames.len() < cand.len() {
        let auto = Setup {
            selection: Selection::Auto,
            ..setup.clone()
        };
        let (fr, _) = identify(&auto, &chain, &block, &layout, &calib.poses, &phi, &frames)?;
        if !fr.is_empty() && fr.len() < m {
            let rigid = CalibrationProblem {
                chain: &chain,
                block: &block,
                poses: &calib.poses,
                phi: phi.clone(),
                free: fr,
            };
            let pre = levenberg_marquardt(&rigid, &rigid.start(), &opts);
            if pre.converged() {
                start = rigid.full(&pre.x);
            }
        }
    }
    // Identifiability at the start values.
    let (free, unidentifiable) = identify(setup, &chain, &block, &layout, &calib.poses, &start, &cand)?;
    if free.is_empty() {
        return Err(Error::unsolvable(data_loc, "no parameter is identifiable from these data"));
    }
    if m <= free.len() {
        return Err(Error::unsolvable(
            data_loc,
            format!(
                "too few poses: {} poses give {m} equations ({} per pose), not more than the {} parameters they would have to determine; add poses",
                calib.poses.len(),
                block.equations(),
                free.len()
            ),
        ));
    }
    let problem = CalibrationProblem {
        chain: &chain,
        block: &block,
        poses: &calib.poses,
        phi: start,
        free: free.clone(),
    };
    let lm = levenberg_marquardt(&problem, &problem.start(), &opts);
    let lm_x = lm.x.clone();
    let estimate = problem.full(&lm.x);
    let mut jac = DMatrix::zeros(m, free.len());
    problem.jacobian(&lm_x, &mut jac);
    let cov = covariance(&jac, &lm.residuals, setup.method.scale_covariance);
    let mut std = vec![0.0; layout.len()];
    let mut status = vec![Status::Fixed; layout.len()];
    for (c, &k) in free.iter().enumerate() {
        std[k] = cov.std[c];
        status[k] = Status::Identified;
    }
    let calibration = (
        error_stats(&chain, &block, &phi, &calib.poses),
        error_stats(&chain, &block, &estimate, &calib.poses),
    );
    let validation = valid.map(|v| (error_stats(&chain, &block, &phi, &v.poses), error_stats(&chain, &block, &estimate, &v.poses)));
    Ok(Outcome {
        chain,
        layout,
        block,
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

/// The identified parameters' z-scores (estimate - truth) / std against `truth` values.
pub fn z_scores(outcome: &Outcome, truth: &[f64]) -> Vec<(String, f64)> {
    outcome
        .free
        .iter()
        .map(|&k| (outcome.layout.params[k].name.clone(), (outcome.estimate[k] - truth[k]) / outcome.std[k]))
        .collect()
}

/// The estimated robot (the setup's with estimated values) for writing out.
pub fn estimated_robot(setup: &Setup, outcome: &Outcome) -> crate::model::robot::Robot {
    setup.robot.with_values(&outcome.layout, &outcome.estimate)
}

/// Residuals of `phi` on `poses` (whitened), for tests and diagnostics.
pub fn whitened_residuals(chain: &Chain, block: &Block, phi: &[f64], poses: &[PoseRecord]) -> DVector<f64> {
    let problem = CalibrationProblem {
        chain,
        block,
        poses,
        phi: phi.to_vec(),
        free: vec![],
    };
    let mut r = DVector::zeros(problem.num_residuals());
    problem.evaluate(phi, &mut r, None);
    r
}
