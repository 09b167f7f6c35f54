//! Stage "diagnostics": errors before and after on calibration and validation data, the
//! loop equations per pose (the calibration index of each block's mechanism, and the rank
//! the data show), and the warnings a calibration engineer should read.

use super::guards::PLAUSIBLE_MOVE;
use crate::analysis::covariance::Covariance;
use crate::campaign::PoseRecord;
use crate::loops::{Block, Loops};
use crate::mechanism::Mechanism;
use crate::model::{FrameDerivatives, JointType, Kinematics};
use crate::params::{Group, Layout};

/// A variance factor below this flags a solution whose residuals are far below the
/// stated noise (a degenerate fit).
pub const SUSPICIOUS_VARIANCE_FACTOR: f64 = 0.05;

/// A variance factor above this says the residuals are more than 10 times the stated
/// noise: a sigma far too small, a model that does not fit, or data in other units.
pub const LARGE_VARIANCE_FACTOR: f64 = 100.0;

/// Equations per pose of one block.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Equations {
    /// The calibration index C = S - M of the loop of the robot closed by the block's end
    /// joint (seed 000, eqs. 4-7).
    pub index: usize,
    /// Independent loop equations per pose measured from the Jacobian rank (median).
    pub measured: usize,
}

/// The calibration index C of the robot's loop closed by `block` ([`Mechanism::serial_loop`]).
pub fn index_of(joints: &[JointType], block: &Block) -> usize {
    let end = block.kind.end_joint();
    Mechanism::serial_loop(joints, end.freedom, end.sensed)
        .ok()
        .and_then(|m| usize::try_from(m.index().calibration_index).ok())
        .unwrap_or_else(|| block.equations())
}

/// Median over poses of the rank of the whitened loop Jacobian in all the loop's joint
/// variables of one pose: the robot's readings and the instrument's readings (seed 000,
/// section 3: C = S - M counts the independent equations each pose gives).
pub fn measured_equations_per_pose<'p>(
    model: &dyn Kinematics,
    block: &Block,
    phi: &[f64],
    poses: impl Iterator<Item = &'p PoseRecord>,
) -> usize {
    let c = block.equations();
    if block.kind.end_joint().sensed >= c {
        // The instrument's own readings enter with an invertible Jacobian.
        return c;
    }
    let ws = model.workspace(phi);
    let mut d = FrameDerivatives::for_model(model);
    let mut ranks: Vec<usize> = poses
        .take(200)
        .map(|p| {
            ws.derivatives_dirs(&p.q, p.dirs, p.tool, &mut d);
            let jq = block.joint_jacobian(phi, p, &d);
            let sv = jq.singular_values();
            let smax = sv.iter().cloned().fold(0.0, f64::max);
            sv.iter().filter(|&&s| s > 1e-9 * smax.max(f64::MIN_POSITIVE)).count()
        })
        .collect();
    ranks.sort_unstable();
    ranks.get(ranks.len() / 2).cloned().unwrap_or(0)
}

/// What the diagnostics look at.
pub struct Findings<'a> {
    /// The loops.
    pub loops: &'a Loops,
    /// Equations per pose of each block.
    pub equations: &'a [Equations],
    /// Whether the scale is observable.
    pub scale_observable: bool,
    /// Whether the guards were on for a loop without a length reference.
    pub guarded: bool,
    /// The covariance.
    pub covariance: &'a Covariance,
    /// Layout with nominal values.
    pub layout: &'a Layout,
    /// Estimated values.
    pub estimate: &'a [f64],
    /// Free parameters.
    pub free: &'a [usize],
}

/// The warnings of a calibration (index not reached, no length reference, residuals far
/// below the noise, implausible moves), and whether the fit looks degenerate.
pub fn warnings(f: &Findings) -> (Vec<String>, bool) {
    let mut warnings = Vec::new();
    for (b, e) in f.loops.blocks.iter().zip(f.equations) {
        if e.measured != e.index {
            warnings.push(format!(
                "the data give {} independent loop equations per pose, not the {} of the calibration index of a `{}` loop (a special or degenerate configuration)",
                e.measured,
                e.index,
                b.kind.name()
            ));
        }
    }
    if !f.scale_observable {
        warnings.push(format!(
            "the `{}` loop has no length reference: scaling every length of arm and constraint together leaves the residuals unchanged{}",
            f.loops.kind_names(),
            if f.guarded {
                "; the longest robot length is held at nominal to set the scale (lengths are relative to it) and a priori sigmas keep the geometry near nominal"
            } else {
                " and no guard is on: the fit may collapse toward zero lengths"
            }
        ));
    }
    let vf = f.covariance.variance_factor;
    if vf.is_finite() && vf < SUSPICIOUS_VARIANCE_FACTOR {
        warnings.push(format!(
            "the residuals are far below the stated noise (variance factor {vf:.3e}): the solution may be degenerate (lengths collapsing toward zero, a constraint fitted exactly) or the stated sigma too large"
        ));
    }
    if vf.is_finite() && vf > LARGE_VARIANCE_FACTOR {
        warnings.push(format!(
            "the residuals are {:.0} times the stated noise (variance factor {vf:.3e}): the stated sigma is too small, \
             some poses are outliers, the model does not fit, or the data are in other units than the setup's `[units]` \
             (millimetres read as metres?)",
            vf.sqrt()
        ));
    }
    for &k in f.free {
        let p = &f.layout.params[k];
        // Tool points are often rough guesses; the robot's own geometry is not.
        if matches!(p.group, Group::Joint(_)) {
            let moved = (f.estimate[k] - p.nominal).abs();
            let limit = 5.0 * PLAUSIBLE_MOVE.of(p.quantity);
            if moved > limit {
                // Standard error of this parameter, when it is as large as the move: the
                // parameterisation is ill-conditioned there (nearly parallel DH axes).
                let std = f.free.iter().position(|&x| x == k).map_or(0.0, |c| f.covariance.std[c]);
                let why = if std > 0.3 * moved {
                    format!(
                        " with a standard error of {std:.3e}: the data determine it poorly (nearly parallel axes, or a noisy instrument)"
                    )
                } else {
                    String::new()
                };
                warnings.push(format!(
                    "{} moved implausibly far from nominal ({moved:.4e}, more than {limit:.3e}){why}",
                    p.name
                ));
            }
        }
    }
    let degenerate = !f.scale_observable && vf.is_finite() && vf < SUSPICIOUS_VARIANCE_FACTOR;
    (warnings, degenerate)
}

/// A warning when joint readings lie outside the joint limits by more than the limits'
/// own range (degrees read as radians, a wrong column): how many, and the first.
pub fn readings_outside_limits(poses: &[PoseRecord], limits: &[(f64, f64)], columns: &[String]) -> Option<String> {
    let far = |(j, &q): (usize, &f64)| {
        let (lo, hi) = limits.get(j).copied().unwrap_or((f64::NEG_INFINITY, f64::INFINITY));
        let range = hi - lo;
        q < lo - range || q > hi + range
    };
    let bad: Vec<(&PoseRecord, usize)> = poses
        .iter()
        .filter_map(|p| p.q.iter().enumerate().find(|x| far(*x)).map(|(j, _)| (p, j)))
        .collect();
    let (p, j) = bad.first()?;
    let (lo, hi) = limits[*j];
    Some(format!(
        "{} poses have joint readings far outside the joint limits (first: line {}, {} = {:.6} against [{lo:.4}, {hi:.4}], SI): \
         check the `[units]` of the joint columns (degrees read as radians?) and the column order",
        bad.len(),
        p.line,
        columns.get(*j).map_or("?", |s| s.as_str()),
        p.q[*j]
    ))
}
