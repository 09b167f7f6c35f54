//! Error statistics over a set of poses.

use crate::campaign::PoseRecord;
use crate::loops::{Loops, PoseError};
use crate::model::Kinematics;

/// Per-pose errors and their summaries.
#[derive(Debug, Clone, PartialEq)]
pub struct ErrorStats {
    /// Per-pose errors.
    pub errors: Vec<PoseError>,
    /// sqrt(mean |e_i|^2) of the position errors (m).
    pub rms: f64,
    /// Largest position error (m).
    pub max: f64,
    /// sqrt(mean angle^2) (rad) over the poses that measure an orientation (pose, pose5);
    /// `None` when none does.
    pub rms_angle: Option<f64>,
}

/// Errors of the model `phi` on `poses`.
/// Poses of blocks that close no loop equation (the Jacobian method's data) have no error:
/// without other poses, the RMS and largest errors are NaN.
pub fn error_stats(model: &dyn Kinematics, loops: &Loops, phi: &[f64], poses: &[PoseRecord]) -> ErrorStats {
    let closing: Vec<PoseRecord>;
    let poses = if poses.iter().any(|p| loops.block(p).equations() == 0) {
        closing = poses.iter().filter(|p| loops.block(p).equations() > 0).cloned().collect();
        &closing[..]
    } else {
        poses
    };
    let errors: Vec<PoseError> = loops.pose_errors(model, phi, poses);
    let n = errors.len().max(1) as f64;
    let (rms, max) = if errors.is_empty() {
        (f64::NAN, f64::NAN)
    } else {
        (
            (errors.iter().map(|e| e.position * e.position).sum::<f64>() / n).sqrt(),
            errors.iter().map(|e| e.position).fold(0.0, f64::max),
        )
    };
    let angles: Vec<f64> = errors.iter().filter_map(|e| e.angle).collect();
    let rms_angle = (!angles.is_empty()).then(|| (angles.iter().map(|a| a * a).sum::<f64>() / angles.len() as f64).sqrt());
    ErrorStats {
        errors,
        rms,
        max,
        rms_angle,
    }
}
