//! `pose5`: the tool point and the pointing direction of the tool z axis (C = 5): p - p_m
//! and e_i . (z - u_m), e_1, e_2 = [`perpendicular_pair`] of the measured direction. The
//! reading is x, y, z, ux, uy, uz; its tangent coordinates are the position and
//! u_m -> normalize(u_m + e_1 δ_1 + e_2 δ_2).

use nalgebra::{Isometry3, Vector3};

use super::shared::{check_unit_norm, point};
use super::{
    Closure, Column, ColumnError, ColumnUnit, Columns, Description, EndJoint, Flags, Local, LoopKind, OwnSlot, PoseError, Reading,
};
use crate::geometry::rotation::{perpendicular_pair, perpendicular_pair_derivative};
use crate::params::Quantity;

/// How far a measured unit direction's norm may stray from 1.
pub const DIRECTION_NORM_TOLERANCE: f64 = 1e-3;

/// The `pose5` kind.
#[derive(Debug)]
pub struct Pose5;

fn direction(r: &Reading) -> Vector3<f64> {
    Vector3::new(r.values[3], r.values[4], r.values[5])
}

fn reading_of(p: Vector3<f64>, u: Vector3<f64>) -> Reading {
    Reading::new(vec![p.x, p.y, p.z, u.x, u.y, u.z])
}

const U: [Column; 3] = [
    Column::required("ux", ColumnUnit::Ratio),
    Column::required("uy", ColumnUnit::Ratio),
    Column::required("uz", ColumnUnit::Ratio),
];

/// What the `pose5` kind is.
const DESCRIPTION: Description = Description {
    name: "pose5",
    equations: 5,
    end_joint: EndJoint { freedom: 6, sensed: 5 },
    flags: Flags {
        length_reference: true,
        orientation: true,
        registers_base: true,
        angular_rows: true,
        ..Flags::NONE
    },
    columns: Columns {
        marker_point: true,
        extra: &U,
        per_joint: &[],
    },
    reading_noise: &[
        Quantity::Length,
        Quantity::Length,
        Quantity::Length,
        Quantity::Angle,
        Quantity::Angle,
    ],
};

impl LoopKind for Pose5 {
    fn describe(&self) -> &Description {
        &DESCRIPTION
    }
    fn reading(&self, v: Vec<f64>) -> Result<Reading, ColumnError> {
        let u = Vector3::new(v[3], v[4], v[5]);
        let norm = u.norm();
        check_unit_norm(norm, DIRECTION_NORM_TOLERANCE, "ux", "direction (ux, uy, uz)")?;
        Ok(reading_of(Vector3::new(v[0], v[1], v[2]), u / norm))
    }
    fn perturb(&self, r: &Reading, dx: &[f64]) -> Reading {
        let u = direction(r);
        let [e1, e2] = perpendicular_pair(&u);
        let w = e1 * dx[3] + e2 * dx[4];
        reading_of(point(r) + Vector3::new(dx[0], dx[1], dx[2]), (u + w).normalize())
    }
    fn measured_point(&self, r: &Reading) -> Option<Vector3<f64>> {
        Some(point(r))
    }
    /// Mean point and normalised mean direction.
    fn average(&self, readings: &[&Reading]) -> Reading {
        let k = readings.len().max(1) as f64;
        let p = readings.iter().map(|r| point(r)).sum::<Vector3<f64>>() / k;
        let u = readings.iter().map(|r| direction(r)).sum::<Vector3<f64>>();
        reading_of(p, u.try_normalize(0.0).unwrap_or_else(Vector3::z))
    }
    fn closure(&self, _own: &[OwnSlot], _phi: &[f64]) -> Box<dyn Closure> {
        Box::new(Pose5Closure)
    }
}

#[derive(Debug)]
struct Pose5Closure;

impl Closure for Pose5Closure {
    fn evaluate(&self, _phi: &[f64], frame: &Isometry3<f64>, r: &Reading, lever: f64) -> Local {
        let mut l = Local::new(5, lever);
        l.nx = 5;
        l.point_rows(0, &frame.translation.vector, &point(r), false, Some(0));
        let um = direction(r);
        let z = frame.rotation * Vector3::z();
        let basis = perpendicular_pair(&um);
        l.direction_rows(3, &z, &um, &basis, false);
        // Rows e_i(u) . (z - u) along the tangent directions h = e_j of the reading.
        for (j, h) in basis.iter().enumerate() {
            let de = perpendicular_pair_derivative(&um, h);
            for i in 0..2 {
                l.dx[3 + i][3 + j] = de[i].dot(&(z - um)) - basis[i].dot(h);
            }
        }
        l
    }
    fn pose_error(&self, _phi: &[f64], frame: &Isometry3<f64>, r: &Reading, _lever: f64) -> PoseError {
        let delta = frame.translation.vector - point(r);
        PoseError {
            position: delta.norm(),
            angle: Some((frame.rotation * Vector3::z()).angle(&direction(r))),
            delta: Some(delta),
        }
    }
    fn reading(&self, _phi: &[f64], frame: &Isometry3<f64>) -> Reading {
        reading_of(frame.translation.vector, frame.rotation * Vector3::z())
    }
}
