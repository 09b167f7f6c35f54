//! `position` of a planar arm (seed 002, section 4: a laser tracker measures the end point
//! in the arm's plane): columns `x, y` only, C = 2, f = (p_x - x_m, p_y - y_m). The setup
//! selects it for `kind = "position"` when the robot is planar (`model = "planar3"`); in
//! code, any model whose tool points lie in z = 0 can use [`PLANAR_POSITION`]. It is not in
//! the registry (its name is the spatial kind's), so it is reached only that way.

use nalgebra::{Isometry3, Vector3};

use super::{Closure, Column, ColumnUnit, Columns, Description, EndJoint, Flags, Local, LoopKind, OwnSlot, PoseError, Reading};
use crate::params::Quantity;

/// The planar `position` kind.
#[derive(Debug)]
pub struct PlanarPosition;

/// The planar kind (module documentation).
pub static PLANAR_POSITION: PlanarPosition = PlanarPosition;

const DESCRIPTION: Description = Description {
    name: "position",
    equations: 2,
    end_joint: EndJoint { freedom: 6, sensed: 2 },
    flags: Flags {
        length_reference: true,
        registers_base: true,
        ..Flags::NONE
    },
    columns: Columns {
        marker_point: false,
        extra: &[Column::required("x", ColumnUnit::Length), Column::required("y", ColumnUnit::Length)],
        per_joint: &[],
    },
    reading_noise: &[Quantity::Length; 2],
};

/// The measured point (x, y, 0).
fn point(r: &Reading) -> Vector3<f64> {
    Vector3::new(r.values[0], r.values[1], 0.0)
}

impl LoopKind for PlanarPosition {
    fn describe(&self) -> &Description {
        &DESCRIPTION
    }
    fn perturb(&self, r: &Reading, dx: &[f64]) -> Reading {
        Reading::new(vec![r.values[0] + dx[0], r.values[1] + dx[1]])
    }
    fn measured_point(&self, r: &Reading) -> Option<Vector3<f64>> {
        Some(point(r))
    }
    fn closure(&self, _own: &[OwnSlot], _phi: &[f64]) -> Box<dyn Closure> {
        Box::new(PlanarClosure)
    }
}

#[derive(Debug)]
struct PlanarClosure;

impl Closure for PlanarClosure {
    fn evaluate(&self, _phi: &[f64], frame: &Isometry3<f64>, r: &Reading, lever: f64) -> Local {
        let mut l = Local::new(2, lever);
        l.nx = 2;
        let p = frame.translation.vector;
        for i in 0..2 {
            l.r[i] = p[i] - r.values[i];
            l.dp[i] = Vector3::ith(i, 1.0);
            l.dx[i][i] = -1.0;
        }
        l
    }
    fn pose_error(&self, _phi: &[f64], frame: &Isometry3<f64>, r: &Reading, _lever: f64) -> PoseError {
        let p = frame.translation.vector;
        let delta = Vector3::new(p.x - r.values[0], p.y - r.values[1], 0.0);
        PoseError {
            position: delta.norm(),
            angle: None,
            delta: Some(delta),
        }
    }
    fn reading(&self, _phi: &[f64], frame: &Isometry3<f64>) -> Reading {
        Reading::new(vec![frame.translation.x, frame.translation.y])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rows, their derivatives in the tool point and in the reading, against differences.
    #[test]
    fn rows_and_derivatives() {
        let c = PlanarPosition.closure(&[], &[]);
        let f = Isometry3::translation(0.3, -0.2, 0.0);
        let r = Reading::new(vec![0.31, -0.19]);
        let l = c.evaluate(&[], &f, &r, 0.1);
        assert_eq!(l.rows, 2);
        assert!((l.r[0] + 0.01).abs() < 1e-15 && (l.r[1] + 0.01).abs() < 1e-15);
        let h = 1e-6;
        for j in 0..2 {
            let mut dx = [0.0; 2];
            dx[j] = h;
            let (a, b) = (PlanarPosition.perturb(&r, &dx), PlanarPosition.perturb(&r, &dx.map(|v| -v)));
            for i in 0..2 {
                let fd = (c.evaluate(&[], &f, &a, 0.1).r[i] - c.evaluate(&[], &f, &b, 0.1).r[i]) / (2.0 * h);
                assert!((fd - l.dx[i][j]).abs() < 1e-9);
            }
        }
        assert_eq!(l.dp[0], Vector3::x());
        assert_eq!(l.dp[1], Vector3::y());
        assert!((c.pose_error(&[], &f, &r, 0.1).position - 0.01 * 2f64.sqrt()).abs() < 1e-15);
        let back = c.reading(&[], &f);
        assert_eq!(back.values.as_slice(), [0.3, -0.2]);
    }
}
