//! `theodolite`: pan and tilt angles of the tool point seen from an instrument at the
//! measurement frame's origin (C = 2): pan(p) - pan_m (wrapped to ±pi) and
//! tilt(p) - tilt_m, pan = atan2(y, x), tilt = atan2(z, sqrt(x² + y²)). Its angular rows
//! are converted to metres at the instrument distance |p|. The instrument's pose cannot be
//! registered from angles: `[robot.base]` must give a start.

use nalgebra::{Isometry3, Vector3};

use super::{local::MAX_ROWS, Closure, Column, ColumnUnit, Columns, Description, EndJoint, Flags, Local, LoopKind, OwnSlot, Reading};
use crate::params::Quantity;

/// The `theodolite` kind.
#[derive(Debug)]
pub struct Theodolite;

const A: [Column; 2] = [
    Column::required("pan", ColumnUnit::Angle),
    Column::required("tilt", ColumnUnit::Angle),
];

/// What the `theodolite` kind is.
const DESCRIPTION: Description = Description {
    name: "theodolite",
    equations: 2,
    end_joint: EndJoint { freedom: 6, sensed: 2 },
    flags: Flags {
        angular_rows: true,
        needs_base: true,
        ..Flags::NONE
    },
    columns: Columns {
        marker_point: false,
        extra: &A,
        per_joint: &[],
    },
    reading_noise: &[Quantity::Angle, Quantity::Angle],
};

impl LoopKind for Theodolite {
    fn describe(&self) -> &Description {
        &DESCRIPTION
    }
    fn perturb(&self, r: &Reading, dx: &[f64]) -> Reading {
        Reading::new(vec![r.values[0] + dx[0], r.values[1] + dx[1]])
    }
    fn closure(&self, _own: &[OwnSlot], _phi: &[f64]) -> Box<dyn Closure> {
        Box::new(TheodoliteClosure)
    }
}

#[derive(Debug)]
struct TheodoliteClosure;

impl Closure for TheodoliteClosure {
    fn evaluate(&self, _phi: &[f64], frame: &Isometry3<f64>, r: &Reading, _lever: f64) -> Local {
        let p = frame.translation.vector;
        let (pan_m, tilt_m) = (r.values[0], r.values[1]);
        let mut l = Local::new(2, p.norm());
        let rho2 = p.x * p.x + p.y * p.y;
        let rho = rho2.sqrt().max(f64::MIN_POSITIVE);
        let r2 = (rho2 + p.z * p.z).max(f64::MIN_POSITIVE);
        let pan = p.y.atan2(p.x);
        let tilt = p.z.atan2(rho);
        let mut dpan = pan - pan_m;
        dpan -= (dpan / std::f64::consts::TAU).round() * std::f64::consts::TAU;
        l.r[0] = dpan;
        l.r[1] = tilt - tilt_m;
        l.angular = [true; MAX_ROWS];
        l.dp[0] = Vector3::new(-p.y / rho2.max(f64::MIN_POSITIVE), p.x / rho2.max(f64::MIN_POSITIVE), 0.0);
        l.dp[1] = Vector3::new(-p.x * p.z / (rho * r2), -p.y * p.z / (rho * r2), rho / r2);
        l.nx = 2;
        l.dx[0][0] = -1.0;
        l.dx[1][1] = -1.0;
        l
    }
    fn reading(&self, _phi: &[f64], frame: &Isometry3<f64>) -> Reading {
        let p = frame.translation.vector;
        Reading::new(vec![p.y.atan2(p.x), p.z.atan2((p.x * p.x + p.y * p.y).sqrt())])
    }
}
