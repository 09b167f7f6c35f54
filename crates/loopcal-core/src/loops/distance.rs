//! `distance`: an LVDT or wire potentiometer between an unknown pivot c and the tool point
//! reads d_m = |p - c| - offset (C = 1): f = |p - c| - offset - d_m. Own parameters
//! `pivot.x`, `pivot.y`, `pivot.z`, `distance.offset`.

use nalgebra::{Isometry3, Vector3};
use rand::RngCore;

use super::local::v3;
use super::shared::{indices, named, quantity_in, random_dir, POINT};
use super::{Closure, Column, ColumnUnit, Columns, Description, EndJoint, Flags, Local, LoopKind, OwnParameter, OwnSlot, Reading};
use crate::geometry::fit::{centroid, sphere_fit};
use crate::params::Quantity;

/// The `distance` kind.
#[derive(Debug)]
pub struct Distance;

const D: [Column; 1] = [Column::required("distance", ColumnUnit::Length)];

/// What the `distance` kind is.
const DESCRIPTION: Description = Description {
    name: "distance",
    equations: 1,
    end_joint: EndJoint { freedom: 6, sensed: 1 },
    flags: Flags {
        length_reference: true,
        own_geometry: true,
        ..Flags::NONE
    },
    columns: Columns {
        marker_point: false,
        extra: &D,
        per_joint: &[],
    },
    reading_noise: &[Quantity::Length],
};

impl LoopKind for Distance {
    fn describe(&self) -> &Description {
        &DESCRIPTION
    }
    fn perturb(&self, r: &Reading, dx: &[f64]) -> Reading {
        Reading::new(vec![r.values[0] + dx[0]])
    }
    fn guess_quantity(&self, name: &str) -> Option<Quantity> {
        quantity_in("pivot", &POINT, name).or_else(|| (name == "distance.offset").then_some(Quantity::Length))
    }
    /// Pivot from an algebraic sphere fit of the predicted points; offset the mean of
    /// |p - c| - d_m.
    fn start(&self, data: &[(Isometry3<f64>, &Reading)]) -> Vec<OwnParameter> {
        let pts: Vec<Vector3<f64>> = data.iter().map(|(f, _)| f.translation.vector).collect();
        let (c, _) = sphere_fit(&pts).unwrap_or((centroid(&pts) + Vector3::new(0.0, 0.0, 0.3), 0.3));
        let d: f64 = data.iter().zip(&pts).map(|((_, r), x)| (x - c).norm() - r.values[0]).sum();
        let offset = d / data.len().max(1) as f64;
        let mut out = named("pivot", &POINT, c.as_slice());
        out.push(OwnParameter::new("distance.offset", Quantity::Length, offset));
        out
    }
    fn simulated(&self, f0: &Isometry3<f64>, _instances: usize, rng: &mut dyn RngCore) -> Vec<OwnParameter> {
        let c = f0.translation.vector + random_dir(rng) * 0.4;
        let mut out = named("pivot", &POINT, c.as_slice());
        out.push(OwnParameter::new("distance.offset", Quantity::Length, 0.1));
        out
    }
    fn closure(&self, own: &[OwnSlot], _phi: &[f64]) -> Box<dyn Closure> {
        Box::new(Pivot {
            own: indices(own),
            read: true,
        })
    }
}

/// |p - c| - L - reading, for a pivot c = θ 0..2 and a length θ 3 (ball bar: no reading).
#[derive(Debug)]
pub(super) struct Pivot {
    pub(super) own: Vec<usize>,
    /// Whether the length is read (distance) or fixed (ball bar).
    pub(super) read: bool,
}

impl Closure for Pivot {
    fn evaluate(&self, phi: &[f64], frame: &Isometry3<f64>, r: &Reading, lever: f64) -> Local {
        let p = frame.translation.vector;
        let own = &self.own;
        let mut l = Local::new(1, lever);
        l.set_theta(&own[..4]);
        let c = v3(phi, &own[..3]);
        let v = p - c;
        let d = v.norm().max(f64::MIN_POSITIVE);
        let reading = if self.read { r.values[0] } else { 0.0 };
        l.r[0] = d - phi[own[3]] - reading;
        l.dp[0] = v / d;
        for j in 0..3 {
            l.dtheta[0][j] = -v[j] / d;
        }
        l.dtheta[0][3] = -1.0;
        if self.read {
            l.nx = 1;
            l.dx[0][0] = -1.0;
        }
        l
    }
    fn reading(&self, phi: &[f64], frame: &Isometry3<f64>) -> Reading {
        let c = v3(phi, &self.own[..3]);
        Reading::new(vec![(frame.translation.vector - c).norm() - phi[self.own[3]]])
    }
}
