//! `point`: the tool point held at an unknown fixed point c (C = 3, no reading): f = p - c.
//! Own parameters `point.x`, `point.y`, `point.z`.

use nalgebra::Isometry3;
use rand::RngCore;

use super::local::v3;
use super::shared::{indices, named, quantity_in, POINT};
use super::{Closure, Columns, Description, EndJoint, Flags, Local, LoopKind, OwnParameter, OwnSlot, Reading};
use crate::geometry::fit::centroid;
use crate::params::Quantity;

/// The `point` kind.
#[derive(Debug)]
pub struct Point;

/// What the `point` kind is.
const DESCRIPTION: Description = Description {
    name: "point",
    equations: 3,
    end_joint: EndJoint { freedom: 3, sensed: 0 },
    flags: Flags {
        own_geometry: true,
        ..Flags::NONE
    },
    columns: Columns::NONE,
    reading_noise: &[],
};

impl LoopKind for Point {
    fn describe(&self) -> &Description {
        &DESCRIPTION
    }
    fn guess_quantity(&self, name: &str) -> Option<Quantity> {
        quantity_in("point", &POINT, name)
    }
    /// The centroid of the predicted points.
    fn start(&self, data: &[(Isometry3<f64>, &Reading)]) -> Vec<OwnParameter> {
        let pts: Vec<_> = data.iter().map(|(f, _)| f.translation.vector).collect();
        named("point", &POINT, centroid(&pts).as_slice())
    }
    fn simulated(&self, f0: &Isometry3<f64>, _instances: usize, _rng: &mut dyn RngCore) -> Vec<OwnParameter> {
        named("point", &POINT, f0.translation.vector.as_slice())
    }
    fn closure(&self, own: &[OwnSlot], _phi: &[f64]) -> Box<dyn Closure> {
        Box::new(PointClosure(indices(own)))
    }
}

#[derive(Debug)]
struct PointClosure(Vec<usize>);

impl Closure for PointClosure {
    fn evaluate(&self, phi: &[f64], frame: &Isometry3<f64>, _r: &Reading, lever: f64) -> Local {
        let mut l = Local::new(3, lever);
        l.set_theta(&self.0[..3]);
        l.point_rows(0, &frame.translation.vector, &v3(phi, &self.0[..3]), true, None);
        l
    }
}
