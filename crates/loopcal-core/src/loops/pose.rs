//! `pose`: an optical tracker measures the whole tool frame (C = 6): the position rows
//! p - p_m and the rotation-error vector s(R R_m^T) (see
//! [`crate::geometry::rotation::rotation_error`]). The reading is x, y, z, qw, qx, qy, qz
//! (unit quaternion, Hamilton); its tangent coordinates are the position and a world-frame
//! rotation vector δ of the measured frame, R_m -> exp(\[δ\]) R_m.

use nalgebra::{Isometry3, Quaternion, UnitQuaternion, Vector3};

use super::shared::{check_unit_norm, point};
use super::{
    Closure, Column, ColumnError, ColumnUnit, Columns, Description, EndJoint, Flags, Local, LoopKind, OwnSlot, PoseError, Reading,
};
use crate::geometry::rotation::{rotation_error, rotation_error_wrt_reference};
use crate::params::Quantity;

/// How far a pose quaternion's norm may stray from 1 before the row is rejected.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// The `pose` kind.
#[derive(Debug)]
pub struct Pose;

/// The measured orientation of a pose reading.
fn orientation(r: &Reading) -> UnitQuaternion<f64> {
    let v = &r.values;
    UnitQuaternion::new_unchecked(Quaternion::new(v[3], v[4], v[5], v[6]))
}

fn reading_of(p: Vector3<f64>, q: UnitQuaternion<f64>) -> Reading {
    let q = q.quaternion();
    Reading::new(vec![p.x, p.y, p.z, q.w, q.i, q.j, q.k])
}

const Q: [Column; 4] = [
    Column::required("qw", ColumnUnit::Ratio),
    Column::required("qx", ColumnUnit::Ratio),
    Column::required("qy", ColumnUnit::Ratio),
    Column::required("qz", ColumnUnit::Ratio),
];

/// What the `pose` kind is.
const DESCRIPTION: Description = Description {
    name: "pose",
    equations: 6,
    end_joint: EndJoint { freedom: 6, sensed: 6 },
    flags: Flags {
        length_reference: true,
        orientation: true,
        registers_base: true,
        angular_rows: true,
        one_marker: true,
        ..Flags::NONE
    },
    columns: Columns {
        marker_point: true,
        extra: &Q,
        per_joint: &[],
    },
    reading_noise: &[
        Quantity::Length,
        Quantity::Length,
        Quantity::Length,
        Quantity::Angle,
        Quantity::Angle,
        Quantity::Angle,
    ],
};

impl LoopKind for Pose {
    fn describe(&self) -> &Description {
        &DESCRIPTION
    }
    fn reading(&self, v: Vec<f64>) -> Result<Reading, ColumnError> {
        let quat = Quaternion::new(v[3], v[4], v[5], v[6]);
        check_unit_norm(quat.norm(), QUATERNION_NORM_TOLERANCE, "qw", "quaternion (qw, qx, qy, qz)")?;
        Ok(reading_of(Vector3::new(v[0], v[1], v[2]), UnitQuaternion::from_quaternion(quat)))
    }
    fn perturb(&self, r: &Reading, dx: &[f64]) -> Reading {
        let p = point(r) + Vector3::new(dx[0], dx[1], dx[2]);
        reading_of(
            p,
            UnitQuaternion::from_scaled_axis(Vector3::new(dx[3], dx[4], dx[5])) * orientation(r),
        )
    }
    fn measured_point(&self, r: &Reading) -> Option<Vector3<f64>> {
        Some(point(r))
    }
    fn measured_orientation(&self, r: &Reading) -> Option<UnitQuaternion<f64>> {
        Some(orientation(r))
    }
    /// Mean point, and the normalised sum of the quaternions turned into one hemisphere.
    fn average(&self, readings: &[&Reading]) -> Reading {
        let k = readings.len().max(1) as f64;
        let p = readings.iter().map(|r| point(r)).sum::<Vector3<f64>>() / k;
        let first = readings.first().map_or(UnitQuaternion::identity(), |r| orientation(r));
        let sum = readings.iter().fold(Quaternion::new(0.0, 0.0, 0.0, 0.0), |acc, r| {
            let q = orientation(r).into_inner();
            acc + if q.coords.dot(&first.coords) < 0.0 { -q } else { q }
        });
        reading_of(p, UnitQuaternion::from_quaternion(sum))
    }
    fn closure(&self, _own: &[OwnSlot], _phi: &[f64]) -> Box<dyn Closure> {
        Box::new(PoseClosure)
    }
}

#[derive(Debug)]
struct PoseClosure;

impl Closure for PoseClosure {
    fn evaluate(&self, _phi: &[f64], frame: &Isometry3<f64>, r: &Reading, lever: f64) -> Local {
        let mut l = Local::new(6, lever);
        l.nx = 6;
        l.point_rows(0, &frame.translation.vector, &point(r), false, Some(0));
        let qm = orientation(r);
        let (s, d) = rotation_error(&frame.rotation, &qm);
        let dm = rotation_error_wrt_reference(&frame.rotation, &qm);
        for i in 0..3 {
            l.r[3 + i] = s[i];
            l.angular[3 + i] = true;
            l.dw[3 + i] = d.row(i).transpose();
            for j in 0..3 {
                l.dx[3 + i][3 + j] = dm[(i, j)];
            }
        }
        l
    }
    fn pose_error(&self, _phi: &[f64], frame: &Isometry3<f64>, r: &Reading, _lever: f64) -> PoseError {
        let delta = frame.translation.vector - point(r);
        PoseError {
            position: delta.norm(),
            angle: Some(frame.rotation.angle_to(&orientation(r))),
            delta: Some(delta),
        }
    }
    fn reading(&self, _phi: &[f64], frame: &Isometry3<f64>) -> Reading {
        reading_of(frame.translation.vector, frame.rotation)
    }
}
