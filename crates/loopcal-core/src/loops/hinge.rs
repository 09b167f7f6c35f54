//! `hinge`: the tool attached to an unsensed passive hinge (C = 5, no reading): the
//! `line-orientation` rows and the axial row (p - c) . û. Own parameters `hinge.px` ...
//! `hinge.uz` (its axis line).

use nalgebra::{Isometry3, Vector3};
use rand::RngCore;

use super::line_orientation::AxisClosure;
use super::shared::{axis_line_start, named, quantity_in, LineGeometry, LINE};
use super::{Closure, Columns, EndJoint, Flags, LoopKind, OwnParameter, OwnSlot, Reading};
use crate::params::Quantity;

/// The `hinge` kind.
#[derive(Debug)]
pub struct Hinge;

impl LoopKind for Hinge {
    fn name(&self) -> &'static str {
        "hinge"
    }
    fn equations(&self) -> usize {
        5
    }
    fn end_joint(&self) -> EndJoint {
        EndJoint { freedom: 1, sensed: 0 }
    }
    fn flags(&self) -> Flags {
        Flags {
            orientation: true,
            angular_rows: true,
            own_geometry: true,
            ..Flags::default()
        }
    }
    fn columns(&self) -> Columns {
        Columns {
            marker_point: false,
            extra: &[],
        }
    }
    fn guess_quantity(&self, name: &str) -> Option<Quantity> {
        quantity_in("hinge", &LINE, name)
    }
    /// Through the centroid of the predicted points along their mean tool axis.
    fn start(&self, data: &[(Isometry3<f64>, &Reading)]) -> Vec<OwnParameter> {
        named("hinge", &LINE, &axis_line_start(data))
    }
    /// Along the tool axis at `f0`.
    fn simulated(&self, f0: &Isometry3<f64>, _instances: usize, _rng: &mut dyn RngCore) -> Vec<OwnParameter> {
        let (p0, z0) = (f0.translation.vector, f0.rotation * Vector3::z());
        named("hinge", &LINE, &[p0.x, p0.y, p0.z, z0.x, z0.y, z0.z])
    }
    fn closure(&self, own: &[OwnSlot], phi: &[f64]) -> Box<dyn Closure> {
        Box::new(AxisClosure {
            line: LineGeometry::new(own, phi),
            hinge: true,
        })
    }
}
