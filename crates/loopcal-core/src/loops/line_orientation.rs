//! `line-orientation`: the tool z axis held along an unknown line, as a peg in a hole
//! (C = 4, no reading): the two `line` rows and two angular rows e_i . (z - û). Own
//! parameters `line.px` ... `line.uz`.

use nalgebra::{Isometry3, Vector3};
use rand::RngCore;

use super::shared::{axis_line_start, named, quantity_in, LineGeometry, LINE};
use super::{Closure, Columns, Description, EndJoint, Flags, Local, LoopKind, OwnParameter, OwnSlot, Reading};
use crate::params::Quantity;

/// A kind that holds the tool z axis along an unknown line: `line-orientation` (the axis
/// may slide along and turn about the line) and, with the axial row, `hinge` (it may only
/// turn). Own parameters `{prefix}.px` ... `{prefix}.uz`.
#[derive(Debug)]
pub struct AxisLine {
    /// Prefix of the line's parameter names.
    pub prefix: &'static str,
    /// Whether the tool is also stopped along the line (the axial row of a hinge).
    pub axial: bool,
    /// What the kind is.
    pub description: Description,
}

/// The `line-orientation` kind.
pub static LINE_ORIENTATION: AxisLine = AxisLine {
    prefix: "line",
    axial: false,
    description: Description {
        name: "line-orientation",
        equations: 4,
        end_joint: EndJoint { freedom: 2, sensed: 0 },
        flags: Flags {
            orientation: true,
            angular_rows: true,
            own_geometry: true,
            ..Flags::NONE
        },
        columns: Columns::NONE,
        reading_noise: &[],
    },
};

impl LoopKind for AxisLine {
    fn describe(&self) -> &Description {
        &self.description
    }
    fn guess_quantity(&self, name: &str) -> Option<Quantity> {
        quantity_in(self.prefix, &LINE, name)
    }
    /// Through the centroid of the predicted points along their mean tool axis.
    fn start(&self, data: &[(Isometry3<f64>, &Reading)]) -> Vec<OwnParameter> {
        named(self.prefix, &LINE, &axis_line_start(data))
    }
    /// Along the tool axis at `f0`.
    fn simulated(&self, f0: &Isometry3<f64>, _instances: usize, _rng: &mut dyn RngCore) -> Vec<OwnParameter> {
        let (p0, z0) = (f0.translation.vector, f0.rotation * Vector3::z());
        named(self.prefix, &LINE, &[p0.x, p0.y, p0.z, z0.x, z0.y, z0.z])
    }
    fn closure(&self, own: &[OwnSlot], phi: &[f64]) -> Box<dyn Closure> {
        Box::new(AxisClosure {
            line: LineGeometry::new(own, phi),
            hinge: self.axial,
        })
    }
}

/// The tool axis along a line (line-orientation), and also stopped along it (hinge).
#[derive(Debug)]
pub(super) struct AxisClosure {
    pub(super) line: LineGeometry,
    pub(super) hinge: bool,
}

impl Closure for AxisClosure {
    fn evaluate(&self, phi: &[f64], frame: &Isometry3<f64>, _r: &Reading, lever: f64) -> Local {
        let g = &self.line;
        let p = frame.translation.vector;
        let z = frame.rotation * Vector3::z();
        let mut l = Local::new(if self.hinge { 5 } else { 4 }, lever);
        l.set_theta(&g.own[..6]);
        let (c, u) = g.at(phi);
        l.line_rows(0, &p, &c, &u, &g.basis);
        l.direction_rows(2, &z, &u, &g.basis, true);
        if self.hinge {
            let nu = u.norm();
            let uh = u / nu;
            let v = p - c;
            l.r[4] = v.dot(&uh);
            l.dp[4] = uh;
            let du = (v - uh * v.dot(&uh)) / nu;
            for j in 0..3 {
                l.dtheta[4][j] = -uh[j];
                l.dtheta[4][3 + j] = du[j];
            }
        }
        l
    }
    /// The direction rows are also met by the antipodal axis (z = -u): a peg inserted the
    /// wrong way round is not a real pose.
    fn admissible(&self, phi: &[f64], frame: &Isometry3<f64>) -> bool {
        let (_, u) = self.line.at(phi);
        (frame.rotation * Vector3::z()).dot(&u) > 0.0
    }
}
