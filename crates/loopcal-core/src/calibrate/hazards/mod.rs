//! Stage "diagnostics", numerical hazards of the data and the model (issue 12): joints that
//! never move, repeated configurations and copied rows, poses at kinematic singularities,
//! and nearly parallel consecutive axes of a DH/MDH table. Each check says, in one line,
//! what it found and what it costs; thresholds come from the noise or the observability
//! and are documented where they are defined (and in docs/exchange-format.md).

pub mod duplicates;
pub mod parallel;
pub mod singular;
pub mod still;

use super::select::Unidentifiable;
use super::spec::Spec;
use crate::analysis::covariance::Covariance;
use crate::campaign::PoseRecord;
use crate::loops::Loops;
use crate::model::Kinematics;
use crate::params::Layout;

/// What the hazard checks look at.
pub struct Context<'a> {
    /// The calibration as solved (joint noise per averaged pose).
    pub spec: &'a Spec,
    /// The calibration rows as read, before repeated samples are averaged.
    pub rows: &'a [PoseRecord],
    /// The calibration poses that were fitted (samples averaged).
    pub poses: &'a [PoseRecord],
    /// The kinematic model.
    pub model: &'a dyn Kinematics,
    /// The loops.
    pub loops: &'a Loops,
    /// Layout with nominal values.
    pub layout: &'a Layout,
    /// Estimated values of every parameter.
    pub estimate: &'a [f64],
    /// Free parameters, in the covariance's order.
    pub free: &'a [usize],
    /// The candidates `auto` (or the user) kept at nominal.
    pub unidentifiable: &'a [Unidentifiable],
    /// Covariance and observability at the solution.
    pub covariance: &'a Covariance,
}

impl Context<'_> {
    /// Whether layout parameter `name` was kept at nominal as unidentifiable.
    pub fn is_unidentifiable(&self, name: &str) -> bool {
        self.unidentifiable.iter().any(|u| self.layout.params[u.index].name == name)
    }

    /// Column of free parameter `name` in the covariance, if it is free.
    pub fn free_column(&self, name: &str) -> Option<usize> {
        self.free.iter().position(|&k| self.layout.params[k].name == name)
    }
}

/// Every hazard warning of a calibration, in the order: still joints, duplicates,
/// singular poses, nearly parallel axes.
pub fn warnings(c: &Context) -> Vec<String> {
    // Rows that close no loop equation (the Jacobian method's wrenches or twists, many per
    // configuration by design) are not poses of a loop.
    if c.loops.blocks.iter().all(|b| b.equations() == 0) {
        return Vec::new();
    }
    let mut w = still::warnings(c);
    w.extend(duplicates::warnings(c.rows, c.poses));
    w.extend(singular::warning(c));
    w.extend(parallel::warnings(c));
    w
}
