//! Pieces several loop kinds share: own-parameter lists, the measured tool point, lines
//! with their fixed perpendicular basis, and random directions for simulated geometry.

use nalgebra::{Isometry3, Vector3};
use rand::RngCore;
use rand_distr::{Distribution, StandardNormal};

use super::local::v3;
use super::{ColumnError, OwnParameter, OwnSlot, Reading};
use crate::geometry::fit::principal_axes;
use crate::geometry::rotation::perpendicular_pair;
use crate::params::Quantity;

/// Names and quantities of the six parameters of a line (point and direction).
pub const LINE: [(&str, Quantity); 6] = [
    ("px", Quantity::Length),
    ("py", Quantity::Length),
    ("pz", Quantity::Length),
    ("ux", Quantity::Ratio),
    ("uy", Quantity::Ratio),
    ("uz", Quantity::Ratio),
];

/// Names and quantities of a point.
pub const POINT: [(&str, Quantity); 3] = [("x", Quantity::Length), ("y", Quantity::Length), ("z", Quantity::Length)];

/// `prefix.name` parameters with `values`.
pub fn named(prefix: &str, list: &[(&str, Quantity)], values: &[f64]) -> Vec<OwnParameter> {
    list.iter()
        .zip(values)
        .map(|((n, q), &v)| OwnParameter::new(format!("{prefix}.{n}"), *q, v))
        .collect()
}

/// The quantity of `name` among `prefix.name` parameters.
pub fn quantity_in(prefix: &str, list: &[(&str, Quantity)], name: &str) -> Option<Quantity> {
    let short = name.strip_prefix(prefix)?.strip_prefix('.')?;
    list.iter().find(|(n, _)| *n == short).map(|(_, q)| *q)
}

/// Indices of the slots.
pub fn indices(own: &[OwnSlot]) -> Vec<usize> {
    own.iter().map(|s| s.index).collect()
}

/// The tool point that leads a measured reading.
pub fn point(r: &Reading) -> Vector3<f64> {
    Vector3::new(r.values[0], r.values[1], r.values[2])
}

/// Refuses a reading whose `vector` (named by its columns, say `quaternion (qw, qx, qy, qz)`,
/// the first of them `column`) has a norm `norm` farther than `tolerance` from 1, or NaN.
pub fn check_unit_norm(norm: f64, tolerance: f64, column: &'static str, vector: &str) -> Result<(), ColumnError> {
    if (norm - 1.0).abs() > tolerance || norm.is_nan() {
        return Err(ColumnError {
            column,
            message: format!("{vector} has norm {norm:.6}, not 1 (tolerance {tolerance})"),
        });
    }
    Ok(())
}

/// A unit direction drawn uniformly (three standard normal draws, normalised).
pub fn random_dir(rng: &mut dyn RngCore) -> Vector3<f64> {
    Vector3::from_fn(|_, _| StandardNormal.sample(rng)).normalize()
}

/// Tool points and the mean tool z axis of predicted frames.
pub fn points_and_mean_z(data: &[(Isometry3<f64>, &Reading)]) -> (Vec<Vector3<f64>>, Vector3<f64>) {
    let pts = data.iter().map(|(f, _)| f.translation.vector).collect();
    let zs: Vector3<f64> = data.iter().map(|(f, _)| f.rotation * Vector3::z()).sum();
    (pts, if zs.norm() > 0.0 { zs.normalize() } else { Vector3::z() })
}

/// Start of a line along the mean tool axis (line-orientation, hinge): the centroid of the
/// predicted points and the mean z axis.
pub fn axis_line_start(data: &[(Isometry3<f64>, &Reading)]) -> [f64; 6] {
    let (pts, mean_z) = points_and_mean_z(data);
    let (c, _) = principal_axes(&pts);
    let u = mean_z;
    [c.x, c.y, c.z, u.x, u.y, u.z]
}

/// A line's parameters (point θ 0..2, direction θ 3..5) and the fixed pair perpendicular
/// to its start direction.
#[derive(Debug, Clone, PartialEq)]
pub struct LineGeometry {
    /// Indices of px, py, pz, ux, uy, uz.
    pub own: Vec<usize>,
    /// e_1, e_2 perpendicular to the start direction.
    pub basis: [Vector3<f64>; 2],
}

impl LineGeometry {
    /// The geometry of slots `own` at start values `phi`.
    pub fn new(own: &[OwnSlot], phi: &[f64]) -> Self {
        let own = indices(own);
        let u = v3(phi, &own[3..6]);
        // A unit start direction is used as it is (a simulated line's); others normalised.
        let n = u.norm();
        let u = if (n - 1.0).abs() < 1e-12 {
            u
        } else if n > 0.0 {
            u / n
        } else {
            Vector3::z()
        };
        LineGeometry {
            basis: perpendicular_pair(&u),
            own,
        }
    }
    /// Point and direction at `phi`.
    pub fn at(&self, phi: &[f64]) -> (Vector3<f64>, Vector3<f64>) {
        (v3(phi, &self.own[..3]), v3(phi, &self.own[3..6]))
    }
}
