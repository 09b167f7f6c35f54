//! Frames given as a translation and roll-pitch-yaw angles (base and tool frames).

use nalgebra::{Isometry3, Translation3};

use crate::geometry::rotation::{rotation_from_rpy, rpy_of};

/// A frame given as xyz (m) and rpy (rad).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Frame6 {
    /// Translation.
    pub xyz: [f64; 3],
    /// Roll, pitch, yaw: R = Rz(yaw) Ry(pitch) Rx(roll).
    pub rpy: [f64; 3],
}

impl Frame6 {
    /// The frame as an isometry.
    pub fn isometry(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(self.xyz[0], self.xyz[1], self.xyz[2]),
            rotation_from_rpy(self.rpy),
        )
    }
    /// The frame of an isometry (rpy of [`crate::geometry::rotation::rpy_from_rotation`],
    /// accurate at and near pitch = ±pi/2).
    pub fn from_isometry(t: &Isometry3<f64>) -> Self {
        Frame6 {
            xyz: [t.translation.x, t.translation.y, t.translation.z],
            rpy: rpy_of(&t.rotation),
        }
    }
}
