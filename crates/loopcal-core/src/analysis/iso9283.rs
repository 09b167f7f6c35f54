//! Pose accuracy and repeatability after ISO 9283 (sections 7.2.1 and 7.2.2) from repeated
//! visits of the same commanded poses: poses sharing a `target` are n visits of one command.
//! With x_j the attained (measured) tool points, x̄ their barycentre and x_c the commanded
//! point (the model's prediction at the visits' mean joint readings):
//!
//! ```text
//!     AP = |x̄ - x_c|  (APx, APy, APz its components)
//!     RP = l̄ + 3 S_l,  l_j = |x_j - x̄|,  S_l = sqrt(sum (l_j - l̄)² / (n - 1))
//!     RPx = 3 S_x,  S_x = sqrt(sum (x_j - x̄)² / (n - 1))  (likewise y, z; the form
//!                   ISO 9283 gives the orientation components, applied to each axis)
//! ```
//!
//! AP is computed for the nominal and the calibrated model; RP depends on the attained
//! points alone.

use std::collections::BTreeMap;

use nalgebra::Vector3;
use serde::Serialize;

use crate::campaign::PoseRecord;
use crate::loops::Loops;
use crate::model::Kinematics;

/// AP and RP of one commanded pose.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TargetAccuracy {
    /// The target's id.
    pub target: String,
    /// Visits.
    pub visits: usize,
    /// AP of the nominal model (m).
    pub ap_before: f64,
    /// AP of the calibrated model (m).
    pub ap_after: f64,
    /// APx, APy, APz of the calibrated model (m).
    pub ap_axes_after: [f64; 3],
    /// RP (m).
    pub rp: f64,
    /// RPx, RPy, RPz (m).
    pub rp_axes: [f64; 3],
}

/// ISO 9283 figures of a data set.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Iso9283 {
    /// Per commanded pose with at least two visits.
    pub targets: Vec<TargetAccuracy>,
    /// Mean AP over the targets, nominal model (m).
    pub ap_before: f64,
    /// Mean AP over the targets, calibrated model (m).
    pub ap_after: f64,
    /// Largest AP, calibrated model (m).
    pub ap_after_max: f64,
    /// Mean RP over the targets (m).
    pub rp: f64,
    /// Largest RP (m).
    pub rp_max: f64,
    /// Mean over the targets of |APx|, |APy|, |APz|, calibrated model (m).
    pub ap_axes_after: [f64; 3],
    /// Mean over the targets of RPx, RPy, RPz (m).
    pub rp_axes: [f64; 3],
}

/// The ISO 9283 figures of `poses` (those of kinds that measure a tool point, grouped by
/// target and tool), for nominal values `before` and calibrated `after`; `None` without
/// targets visited at least twice.
pub fn iso9283(model: &dyn Kinematics, loops: &Loops, before: &[f64], after: &[f64], poses: &[PoseRecord]) -> Option<Iso9283> {
    let mut groups: BTreeMap<(String, usize), Vec<&PoseRecord>> = BTreeMap::new();
    for p in poses {
        if let Some(t) = &p.target {
            if loops.block(p).kind.measured_point(&p.reading).is_some() {
                groups.entry((t.to_string(), p.tool)).or_default().push(p);
            }
        }
    }
    let targets: Vec<TargetAccuracy> = groups
        .into_iter()
        .filter(|(_, g)| g.len() >= 2)
        .map(|((target, _), g)| {
            let n = g.len() as f64;
            let attained: Vec<Vector3<f64>> = g.iter().filter_map(|p| loops.block(p).kind.measured_point(&p.reading)).collect();
            let bary = attained.iter().sum::<Vector3<f64>>() / n;
            let nq = g[0].q.len();
            let q: Vec<f64> = (0..nq).map(|j| g.iter().map(|p| p.q[j]).sum::<f64>() / n).collect();
            let tool = g[0].tool;
            let commanded = |phi: &[f64]| model.tool_frame(phi, &q, tool).translation.vector;
            let ap = bary - commanded(after);
            let l: Vec<f64> = attained.iter().map(|x| (x - bary).norm()).collect();
            let lbar = l.iter().sum::<f64>() / n;
            let sl = (l.iter().map(|v| (v - lbar).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
            let axis = |k: usize| 3.0 * (attained.iter().map(|x| (x[k] - bary[k]).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
            TargetAccuracy {
                target,
                visits: g.len(),
                ap_before: (bary - commanded(before)).norm(),
                ap_after: ap.norm(),
                ap_axes_after: [ap.x, ap.y, ap.z],
                rp: lbar + 3.0 * sl,
                rp_axes: [axis(0), axis(1), axis(2)],
            }
        })
        .collect();
    if targets.is_empty() {
        return None;
    }
    let m = targets.len() as f64;
    let mean = |f: &dyn Fn(&TargetAccuracy) -> f64| targets.iter().map(f).sum::<f64>() / m;
    let max = |f: &dyn Fn(&TargetAccuracy) -> f64| targets.iter().map(f).fold(0.0, f64::max);
    Some(Iso9283 {
        ap_before: mean(&|t| t.ap_before),
        ap_after: mean(&|t| t.ap_after),
        ap_after_max: max(&|t| t.ap_after),
        rp: mean(&|t| t.rp),
        rp_max: max(&|t| t.rp),
        ap_axes_after: [0, 1, 2].map(|k| mean(&|t| t.ap_axes_after[k].abs())),
        rp_axes: [0, 1, 2].map(|k| mean(&|t| t.rp_axes[k])),
        targets,
    })
}
