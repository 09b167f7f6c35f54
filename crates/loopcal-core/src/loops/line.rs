//! `line`: the tool point held on an unknown line (C = 2, no reading): the two offsets
//! e_i . (v - (v.û) û), v = p - c, perpendicular to it. Own parameters `line.px` ...
//! `line.uz` (a point's slide along the line and the direction's length are gauges that
//! `auto` names).

use nalgebra::Isometry3;
use rand::RngCore;

use super::shared::{named, quantity_in, random_dir, LineGeometry, LINE};
use super::{Closure, Columns, Description, EndJoint, Flags, Local, LoopKind, OwnParameter, OwnSlot, Reading};
use crate::geometry::fit::principal_axes;
use crate::params::Quantity;

/// The `line` kind.
#[derive(Debug)]
pub struct Line;

/// What the `line` kind is.
const DESCRIPTION: Description = Description {
    name: "line",
    equations: 2,
    end_joint: EndJoint { freedom: 4, sensed: 0 },
    flags: Flags {
        own_geometry: true,
        ..Flags::NONE
    },
    columns: Columns::NONE,
    reading_noise: &[],
};

impl LoopKind for Line {
    fn describe(&self) -> &Description {
        &DESCRIPTION
    }
    fn guess_quantity(&self, name: &str) -> Option<Quantity> {
        quantity_in("line", &LINE, name)
    }
    /// The principal axis of the predicted points.
    fn start(&self, data: &[(Isometry3<f64>, &Reading)]) -> Vec<OwnParameter> {
        let pts: Vec<_> = data.iter().map(|(f, _)| f.translation.vector).collect();
        let (c, axes) = principal_axes(&pts);
        let u = axes[0];
        named("line", &LINE, &[c.x, c.y, c.z, u.x, u.y, u.z])
    }
    fn simulated(&self, f0: &Isometry3<f64>, _instances: usize, rng: &mut dyn RngCore) -> Vec<OwnParameter> {
        let p0 = f0.translation.vector;
        let u = random_dir(rng);
        named("line", &LINE, &[p0.x, p0.y, p0.z, u.x, u.y, u.z])
    }
    fn closure(&self, own: &[OwnSlot], phi: &[f64]) -> Box<dyn Closure> {
        Box::new(LineClosure(LineGeometry::new(own, phi)))
    }
}

#[derive(Debug)]
struct LineClosure(LineGeometry);

impl Closure for LineClosure {
    fn evaluate(&self, phi: &[f64], frame: &Isometry3<f64>, _r: &Reading, lever: f64) -> Local {
        let g = &self.0;
        let mut l = Local::new(2, lever);
        l.set_theta(&g.own[..6]);
        let (c, u) = g.at(phi);
        l.line_rows(0, &frame.translation.vector, &c, &u, &g.basis);
        l
    }
}
