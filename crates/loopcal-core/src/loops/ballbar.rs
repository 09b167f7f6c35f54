//! `ballbar`: a bar of unknown fixed length L between an unknown pivot c and the tool point
//! (C = 1, no reading): f = |p - c| - L. Own parameters `pivot.x`, `pivot.y`, `pivot.z`,
//! `ballbar.length`.

use nalgebra::{Isometry3, Vector3};
use rand::RngCore;

use super::distance::Pivot;
use super::shared::{indices, named, quantity_in, random_dir, POINT};
use super::{Closure, Columns, Description, EndJoint, Flags, LoopKind, OwnParameter, OwnSlot, Reading};
use crate::geometry::fit::{centroid, sphere_fit};
use crate::params::Quantity;

/// The `ballbar` kind.
#[derive(Debug)]
pub struct Ballbar;

/// What the `ballbar` kind is.
const DESCRIPTION: Description = Description {
    name: "ballbar",
    equations: 1,
    end_joint: EndJoint { freedom: 5, sensed: 0 },
    flags: Flags {
        own_geometry: true,
        ..Flags::NONE
    },
    columns: Columns::NONE,
    reading_noise: &[],
};

impl LoopKind for Ballbar {
    fn describe(&self) -> &Description {
        &DESCRIPTION
    }
    fn guess_quantity(&self, name: &str) -> Option<Quantity> {
        quantity_in("pivot", &POINT, name).or_else(|| (name == "ballbar.length").then_some(Quantity::Length))
    }
    /// Pivot and length from an algebraic sphere fit of the predicted points.
    fn start(&self, data: &[(Isometry3<f64>, &Reading)]) -> Vec<OwnParameter> {
        let pts: Vec<Vector3<f64>> = data.iter().map(|(f, _)| f.translation.vector).collect();
        let (c, r) = sphere_fit(&pts).unwrap_or((centroid(&pts) + Vector3::new(0.0, 0.0, 0.3), 0.3));
        let mut out = named("pivot", &POINT, c.as_slice());
        out.push(OwnParameter::new("ballbar.length", Quantity::Length, r));
        out
    }
    fn simulated(&self, f0: &Isometry3<f64>, _instances: usize, rng: &mut dyn RngCore) -> Vec<OwnParameter> {
        let c = f0.translation.vector + random_dir(rng) * 0.25;
        let mut out = named("pivot", &POINT, c.as_slice());
        out.push(OwnParameter::new("ballbar.length", Quantity::Length, 0.25));
        out
    }
    fn closure(&self, own: &[OwnSlot], _phi: &[f64]) -> Box<dyn Closure> {
        Box::new(Pivot {
            own: indices(own),
            read: false,
        })
    }
}
