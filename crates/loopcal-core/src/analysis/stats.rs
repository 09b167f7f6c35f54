//! Error statistics over a set of poses.

use crate::io::data::PoseRecord;
use crate::loops::{Loops, PoseError};
use crate::model::Chain;

/// Per-pose errors and their summaries.
#[derive(Debug, Clone, PartialEq)]
pub struct ErrorStats {
    /// Per-pose errors.
    pub errors: Vec<PoseError>,
    /// sqrt(mean |e_i|^2) of the position errors (m).
    pub rms: f64,
    /// Largest position error (m).
    pub max: f64,
    /// sqrt(mean angle^2) (rad), pose measurements only.
    pub rms_angle: Option<f64>,
}

/// Errors of the model `phi` on `poses`.
pub fn error_stats(chain: &Chain, loops: &Loops, phi: &[f64], poses: &[PoseRecord]) -> ErrorStats {
    let errors: Vec<PoseError> = loops.pose_errors(chain, phi, poses);
    let n = errors.len().max(1) as f64;
    let rms = (errors.iter().map(|e| e.position * e.position).sum::<f64>() / n).sqrt();
    let max = errors.iter().map(|e| e.position).fold(0.0, f64::max);
    let rms_angle = errors
        .first()
        .and_then(|e| e.angle)
        .map(|_| (errors.iter().map(|e| e.angle.unwrap_or(0.0).powi(2)).sum::<f64>() / n).sqrt());
    ErrorStats {
        errors,
        rms,
        max,
        rms_angle,
    }
}
