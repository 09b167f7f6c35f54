//! Units of a setup and its CSV files (`[units]`): file values are multiplied by these
//! scales to get SI, and SI values divided by them to write files.

use crate::loops::ColumnUnit;
use crate::model::JointType;
use crate::params::Quantity;

/// Units of the setup file and its CSV files.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Units {
    /// Metres per file length unit.
    pub length: f64,
    /// Radians per file angle unit.
    pub angle: f64,
    /// Name of the file length unit.
    pub length_name: &'static str,
    /// Name of the file angle unit.
    pub angle_name: &'static str,
}

impl Default for Units {
    fn default() -> Self {
        Units {
            length: 1.0,
            angle: 1.0,
            length_name: "m",
            angle_name: "rad",
        }
    }
}

/// Length units a setup may use (name, metres).
pub const LENGTH_UNITS: [(&str, f64); 4] = [("m", 1.0), ("cm", 1e-2), ("mm", 1e-3), ("um", 1e-6)];
/// Angle units a setup may use (name, radians).
pub const ANGLE_UNITS: [(&str, f64); 2] = [("rad", 1.0), ("deg", std::f64::consts::PI / 180.0)];

impl Units {
    /// SI per file unit of a quantity (ratios are unitless).
    pub fn scale(&self, q: Quantity) -> f64 {
        match q {
            Quantity::Length => self.length,
            Quantity::Angle => self.angle,
            Quantity::Ratio | Quantity::Compliance | Quantity::LinearCompliance => 1.0,
        }
    }
    /// Scale of a joint reading of `kind` (angle for revolute, length for prismatic).
    pub fn joint(&self, kind: JointType) -> f64 {
        match kind {
            JointType::Revolute => self.angle,
            JointType::Prismatic => self.length,
        }
    }
    /// Scale of a CSV column of a reading.
    pub fn column(&self, unit: ColumnUnit) -> f64 {
        match unit {
            ColumnUnit::Length => self.length,
            ColumnUnit::Angle => self.angle,
            ColumnUnit::Ratio | ColumnUnit::Label(_) | ColumnUnit::Joint => 1.0,
        }
    }
}
