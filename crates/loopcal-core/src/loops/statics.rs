//! `wrench` and `twist`: the data of the Jacobian measurement method (seed 003, section 2;
//! exchange format "Jacobian measurement"). They close no loop equation of their own (C =
//! 0 here): the arm's Jacobian at each configuration is measured from joint torques and the
//! endpoint wrench (tau = J^T w + g), or from joint rates and the endpoint twist
//! (J qd = [v; w]), by the `jacobian` estimator ([`crate::estimate::jacobian`]). Readings
//! are `config`, the six wrench (or twist) components and one value per joint.

use nalgebra::Isometry3;

use super::{Closure, Column, ColumnUnit, Columns, Description, EndJoint, Flags, Local, LoopKind, OwnSlot, Reading};

/// The `wrench` kind: joint torques and the wrench the endpoint exerts on a 6-axis sensor.
#[derive(Debug)]
pub struct Wrench;

/// The `twist` kind: joint rates and the endpoint's measured twist.
#[derive(Debug)]
pub struct Twist;

/// Where a reading's parts sit among its values.
pub const CONFIG: usize = 0;
/// First of the six wrench or twist components.
pub const SIX: usize = 1;
/// First per-joint value (torque or rate).
pub const PER_JOINT: usize = 7;

const CONFIG_COLUMN: Column = Column::required("config", ColumnUnit::Label("configuration number"));

const WRENCH_COLUMNS: [Column; 7] = [
    CONFIG_COLUMN,
    Column::required("fx", ColumnUnit::Ratio),
    Column::required("fy", ColumnUnit::Ratio),
    Column::required("fz", ColumnUnit::Ratio),
    Column::required("mx", ColumnUnit::Ratio),
    Column::required("my", ColumnUnit::Ratio),
    Column::required("mz", ColumnUnit::Ratio),
];

const TWIST_COLUMNS: [Column; 7] = [
    CONFIG_COLUMN,
    Column::required("vx", ColumnUnit::Length),
    Column::required("vy", ColumnUnit::Length),
    Column::required("vz", ColumnUnit::Length),
    Column::required("wx", ColumnUnit::Angle),
    Column::required("wy", ColumnUnit::Angle),
    Column::required("wz", ColumnUnit::Angle),
];

const TORQUES: [Column; 1] = [Column::required("tau", ColumnUnit::Ratio)];
const RATES: [Column; 1] = [Column::required("qd", ColumnUnit::Joint)];

/// Neither closes a loop equation; the base is derived by the estimator.
const FLAGS: Flags = Flags {
    length_reference: true,
    one_marker: true,
    ..Flags::NONE
};

const WRENCH: Description = Description {
    name: "wrench",
    equations: 0,
    end_joint: EndJoint { freedom: 6, sensed: 0 },
    flags: FLAGS,
    columns: Columns {
        marker_point: false,
        extra: &WRENCH_COLUMNS,
        per_joint: &TORQUES,
    },
    reading_noise: &[],
};

const TWIST: Description = Description {
    name: "twist",
    equations: 0,
    end_joint: EndJoint { freedom: 6, sensed: 0 },
    flags: FLAGS,
    columns: Columns {
        marker_point: false,
        extra: &TWIST_COLUMNS,
        per_joint: &RATES,
    },
    reading_noise: &[],
};

/// The closure of both: no rows.
#[derive(Debug)]
struct NoRows;

impl Closure for NoRows {
    fn evaluate(&self, _phi: &[f64], _frame: &Isometry3<f64>, _reading: &Reading, lever: f64) -> Local {
        Local::new(0, lever)
    }
}

impl LoopKind for Wrench {
    fn describe(&self) -> &Description {
        &WRENCH
    }
    fn closure(&self, _own: &[OwnSlot], _phi: &[f64]) -> Box<dyn Closure> {
        Box::new(NoRows)
    }
    fn extra_sigmas(&self) -> &'static [(&'static str, ColumnUnit)] {
        &[
            ("sigma_torque", ColumnUnit::Ratio),
            ("sigma_force", ColumnUnit::Ratio),
            ("sigma_moment", ColumnUnit::Ratio),
        ]
    }
    fn validation_kind(&self) -> Option<&'static str> {
        Some("position")
    }
}

impl LoopKind for Twist {
    fn describe(&self) -> &Description {
        &TWIST
    }
    fn closure(&self, _own: &[OwnSlot], _phi: &[f64]) -> Box<dyn Closure> {
        Box::new(NoRows)
    }
    fn extra_sigmas(&self) -> &'static [(&'static str, ColumnUnit)] {
        &[
            ("sigma_rate", ColumnUnit::Joint),
            ("sigma_velocity", ColumnUnit::Length),
            ("sigma_angular_velocity", ColumnUnit::Angle),
        ]
    }
    fn validation_kind(&self) -> Option<&'static str> {
        Some("position")
    }
}
