//! `position`: a laser tracker or CMM measures the tool point in its own frame (C = 3):
//! f = p(q, phi) - p_m.

use nalgebra::Isometry3;

use super::shared::point;
use super::{Closure, Columns, Description, EndJoint, Flags, Local, LoopKind, OwnSlot, PoseError, Reading};
use crate::params::Quantity;

/// The `position` kind.
#[derive(Debug)]
pub struct Position;

/// What the `position` kind is.
const DESCRIPTION: Description = Description {
    name: "position",
    equations: 3,
    end_joint: EndJoint { freedom: 6, sensed: 3 },
    flags: Flags {
        length_reference: true,
        registers_base: true,
        ..Flags::NONE
    },
    columns: Columns {
        marker_point: true,
        extra: &[],
        per_joint: &[],
    },
    reading_noise: &[Quantity::Length; 3],
};

impl LoopKind for Position {
    fn describe(&self) -> &Description {
        &DESCRIPTION
    }
    fn perturb(&self, r: &Reading, dx: &[f64]) -> Reading {
        Reading::new((point(r) + nalgebra::Vector3::new(dx[0], dx[1], dx[2])).as_slice().to_vec())
    }
    fn measured_point(&self, r: &Reading) -> Option<nalgebra::Vector3<f64>> {
        Some(point(r))
    }
    fn closure(&self, _own: &[OwnSlot], _phi: &[f64]) -> Box<dyn Closure> {
        Box::new(PositionClosure)
    }
}

#[derive(Debug)]
struct PositionClosure;

impl Closure for PositionClosure {
    fn evaluate(&self, _phi: &[f64], frame: &Isometry3<f64>, r: &Reading, lever: f64) -> Local {
        let mut l = Local::new(3, lever);
        l.nx = 3;
        l.point_rows(0, &frame.translation.vector, &point(r), false, Some(0));
        l
    }
    fn pose_error(&self, _phi: &[f64], frame: &Isometry3<f64>, r: &Reading, _lever: f64) -> PoseError {
        let delta = frame.translation.vector - point(r);
        PoseError {
            position: delta.norm(),
            angle: None,
            delta: Some(delta),
        }
    }
    fn reading(&self, _phi: &[f64], frame: &Isometry3<f64>) -> Reading {
        Reading::new(frame.translation.vector.as_slice().to_vec())
    }
}
