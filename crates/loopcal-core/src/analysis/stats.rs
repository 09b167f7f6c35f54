//! Error statistics over a set of poses.

use std::borrow::Cow;

use crate::campaign::PoseRecord;
use crate::loops::{Loops, PoseError};
use crate::model::Kinematics;

/// Per-pose position errors and their summaries. The full per-pose errors (angles, tool
/// point deltas) are kept only for sets of at most [`KEPT_ERRORS`] poses, so that a large
/// set's memory holds one number per pose: a file that needs them and finds them not kept
/// recomputes them ([`Loops::pose_errors`] on [`closing_poses`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ErrorStats {
    /// Per-pose position errors ([`crate::loops::PoseError::position`], m), of the poses that close a
    /// loop equation ([`closing_poses`]) in their order.
    pub positions: Vec<f64>,
    /// sqrt(mean |e_i|^2) of the position errors (m).
    pub rms: f64,
    /// Largest position error (m).
    pub max: f64,
    /// sqrt(mean angle^2) (rad) over the poses that measure an orientation (pose, pose5);
    /// `None` when none does.
    pub rms_angle: Option<f64>,
    /// The full errors of the same poses, in the same order, for a set of at most
    /// [`KEPT_ERRORS`] poses; empty for a larger one.
    pub errors: Vec<PoseError>,
}

/// Most poses of a set whose full errors [`error_stats`] keeps ([`ErrorStats::errors`],
/// 56 bytes a pose: 7 MiB): below it, `errors.csv` takes them instead of recomputing them.
pub const KEPT_ERRORS: usize = 1 << 17;

/// Poses whose errors are computed in one piece: bounds the memory of the full errors.
const ERRORS_CHUNK: usize = 1 << 16;

/// The poses that close a loop equation (those that have an error): poses of blocks with
/// no equation (the Jacobian method's data) left out; borrowed when every pose closes one.
pub fn closing_poses<'a>(loops: &Loops, poses: &'a [PoseRecord]) -> Cow<'a, [PoseRecord]> {
    if poses.iter().any(|p| loops.block(p).equations() == 0) {
        Cow::Owned(poses.iter().filter(|p| loops.block(p).equations() > 0).cloned().collect())
    } else {
        Cow::Borrowed(poses)
    }
}

/// Errors of the model `phi` on `poses`.
/// Poses of blocks that close no loop equation (the Jacobian method's data) have no error:
/// without other poses, the RMS and largest errors are NaN.
pub fn error_stats(model: &dyn Kinematics, loops: &Loops, phi: &[f64], poses: &[PoseRecord]) -> ErrorStats {
    let poses = closing_poses(loops, poses);
    let keep = poses.len() <= KEPT_ERRORS;
    let mut positions = Vec::with_capacity(poses.len());
    let mut kept = Vec::with_capacity(if keep { poses.len() } else { 0 });
    let (mut angles, mut angle_squares) = (0usize, 0.0);
    for piece in poses.chunks(ERRORS_CHUNK) {
        let errors = loops.pose_errors(model, phi, piece);
        positions.extend(errors.iter().map(|e| e.position));
        for a in errors.iter().filter_map(|e| e.angle) {
            angles += 1;
            angle_squares += a * a;
        }
        if keep {
            kept.extend(errors);
        }
    }
    let n = positions.len().max(1) as f64;
    let (rms, max) = if positions.is_empty() {
        (f64::NAN, f64::NAN)
    } else {
        (
            (positions.iter().map(|e| e * e).sum::<f64>() / n).sqrt(),
            positions.iter().cloned().fold(0.0, f64::max),
        )
    };
    let rms_angle = (angles > 0).then(|| (angle_squares / angles as f64).sqrt());
    ErrorStats {
        positions,
        rms,
        max,
        rms_angle,
        errors: kept,
    }
}
