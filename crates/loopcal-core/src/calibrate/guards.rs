//! Stage "guards": what keeps a loop without a length reference in the physical basin.
//! The scale direction is detected from the Jacobian, and a priori sigmas on the robot's
//! geometry become pseudo-observations (with the scale reference that
//! [`super::select::identify`] holds, seed 000, section 4.1.1: every plane, point or
//! ball-bar constraint is also met by an arm whose axes all pass through one point).

use nalgebra::DVector;

use super::spec::Options;
use crate::campaign::PoseRecord;
use crate::loops::Loops;
use crate::model::Kinematics;
use crate::params::{Group, Layout, PerQuantity, Quantity};
use crate::problem::{CalibrationProblem, Prior};

/// Scale of "implausibly far" moves of the robot's lengths, angles and ratios: a move of
/// more than five of these from nominal is flagged; the first two are also the default a
/// priori sigmas of a guarded loop.
pub const PLAUSIBLE_MOVE: PerQuantity = PerQuantity {
    length: 0.005,
    angle: 0.02,
    ratio: 0.01,
    compliance: 1e-4,
};

/// Whether the overall scale of lengths is observable. For a loop without a length
/// reference the whitened residual is homogeneous of degree one in all lengths, so the
/// Jacobian along the scale direction v_s (the length every length parameter carries: its
/// value, plus the constant it corrects for a URDF joint origin; zero elsewhere) reproduces
/// the residual: J v_s = r. That identity, tested to 1e-6, is
/// the scale's null direction at any exact solution. J v_s is formed block by block.
pub fn scale_is_observable(
    opts: &Options,
    model: &dyn Kinematics,
    loops: &Loops,
    layout: &Layout,
    poses: &[PoseRecord],
    phi: &[f64],
) -> bool {
    if super::select::has_length_reference(opts, loops, layout) {
        // Measured positions or lengths, or a known length, fix the scale by construction.
        return true;
    }
    let lengths: Vec<usize> = (0..layout.len())
        .filter(|&k| layout.params[k].quantity == Quantity::Length)
        .collect();
    let vs = DVector::from_iterator(lengths.len(), lengths.iter().map(|&k| phi[k] + layout.params[k].length_offset));
    let probe = CalibrationProblem::new(model, loops, poses, phi.to_vec(), lengths);
    let r = probe.residuals_at(phi);
    let jv = probe.jacobian_times(phi, &vs);
    (jv - &r).norm() > 1e-6 * r.norm().max(f64::MIN_POSITIVE)
}

/// The a priori sigmas (length, angle) that apply: the user's (`[identify] prior_length`,
/// `prior_angle`), and for a guarded loop without a length reference 5 mm and 0.02 rad
/// where the user gave none.
pub fn prior_sigmas(opts: &Options, guarded: bool) -> (Option<f64>, Option<f64>) {
    let guard = |given: Option<f64>, default: f64| given.or(guarded.then_some(default));
    (
        guard(opts.prior_length, PLAUSIBLE_MOVE.length),
        guard(opts.prior_angle, PLAUSIBLE_MOVE.angle),
    )
}

/// Pseudo-observations about nominal on the free robot lengths and angles (joints, tools,
/// non-geometric terms) with sigmas `(length, angle)`.
pub fn priors(layout: &Layout, free: &[usize], sigmas: (Option<f64>, Option<f64>)) -> Vec<Prior> {
    free.iter()
        .filter(|&&k| matches!(layout.params[k].group, Group::Joint(_) | Group::Tool(_) | Group::Extra))
        .filter_map(|&k| {
            let p = &layout.params[k];
            let sigma = match p.quantity {
                Quantity::Length => sigmas.0,
                Quantity::Angle => sigmas.1,
                Quantity::Ratio | Quantity::Compliance | Quantity::LinearCompliance => None,
            }?;
            Some(Prior {
                index: k,
                centre: p.nominal,
                sigma,
            })
        })
        .collect()
}
