//! Parameters that move the whole robot as one rigid motion of its base.
//!
//! The first joint's offset and slide (DH `theta1`, `d1`; a URDF first joint's origin
//! corrections) turn or shift every tool frame about or along a line fixed in the base: for
//! every pose the tool point and orientation change by the same twist (v, ω),
//!
//! ```text
//!     dω_i = ω,    dp_i = v + ω x p_i.
//! ```
//!
//! A constraint's own geometry (plane, line, pivot, hinge, fixture) is expressed in the base
//! frame, so it follows any base motion and such a parameter is as inseparable from it as
//! the base itself. The rank test cannot always see this at the nominal values: rows written
//! in a fixed basis (a point's x, y, z; a line's two normal components) turn with the
//! motion, so only their norm is invariant, and the direction looks observable while the
//! residuals are large. At the solution it is flat, and a fit left free along it crawls.

use crate::campaign::PoseRecord;
use crate::model::{FrameDerivatives, Kinematics};

/// Relative size of the departure from one twist below which a parameter is a base motion.
const TOLERANCE: f64 = 1e-9;

/// Most poses the test looks at (spread through the campaign): the property is structural.
const SAMPLE: usize = 64;

/// Which of the parameters `cand` move the tool frames of `poses` by one rigid motion of
/// the base at values `phi` (module documentation); a parameter without any effect does not.
pub fn base_motions(model: &dyn Kinematics, phi: &[f64], poses: &[PoseRecord], cand: &[usize]) -> Vec<bool> {
    let n = model.num_params();
    let ws = model.workspace(phi);
    let mut d = FrameDerivatives::for_model(model);
    let step = poses.len().div_ceil(SAMPLE).max(1);
    // Per candidate: the twist of the first pose, the largest effect and departure.
    let mut twist = vec![None; cand.len()];
    let mut scale = vec![0.0f64; cand.len()];
    let mut departure = vec![0.0f64; cand.len()];
    for pose in poses.iter().step_by(step) {
        ws.derivatives_dirs(&pose.q, pose.dirs, pose.tool, &mut d);
        let p = d.frame.translation.vector;
        for (c, &k) in cand.iter().enumerate().filter(|(_, &k)| k < n) {
            let (dp, dw) = (d.dp_dphi[k], d.dw_dphi[k]);
            scale[c] = scale[c].max(dp.norm() + dw.norm() * p.norm());
            let (v, w) = *twist[c].get_or_insert((dp - dw.cross(&p), dw));
            departure[c] = departure[c].max((dw - w).norm() * p.norm() + (dp - v - w.cross(&p)).norm());
        }
    }
    (0..cand.len())
        .map(|c| scale[c] > 0.0 && departure[c] <= TOLERANCE * scale[c])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Chain, Element};

    /// A two-joint arm: Rz(theta1 + q1) Tz(d1) Tx(a1) Rx(alpha1) Rz(theta2 + q2) Tx(a2).
    fn arm() -> (Chain, Vec<f64>) {
        let body = vec![
            Element::rot(2, vec![0]).with_joint(0, None),
            Element::trans(2, vec![1]),
            Element::trans(0, vec![2]),
            Element::rot(0, vec![3]),
            Element::rot(2, vec![4]).with_joint(1, None),
            Element::trans(0, vec![5]),
        ];
        let chain = Chain {
            body,
            tools: vec![vec![]],
            num_joints: 2,
            num_params: 6,
        };
        (chain, vec![0.0, 0.4, 0.3, 1.2, 0.1, 0.25])
    }

    fn poses() -> Vec<PoseRecord> {
        (0..20u32)
            .map(|i| {
                let t = f64::from(i);
                PoseRecord::new(
                    i.to_string(),
                    i + 2,
                    vec![(0.7 * t).sin() * 2.0, (1.3 * t).cos() * 1.5],
                    crate::loops::Reading::none(),
                )
            })
            .collect()
    }

    #[test]
    fn the_first_joints_offset_and_slide_are_base_motions_and_nothing_else_is() {
        let (chain, phi) = arm();
        let cand: Vec<usize> = (0..6).collect();
        let base_like = base_motions(&chain, &phi, &poses(), &cand);
        assert_eq!(base_like, vec![true, true, false, false, false, false]);
    }
}
