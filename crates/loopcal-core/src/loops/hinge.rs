//! `hinge`: the tool attached to an unsensed passive hinge (C = 5, no reading): the
//! `line-orientation` rows and the axial row (p - c) . û ([`AxisLine`] with `axial`). Own
//! parameters `hinge.px` ... `hinge.uz` (its axis line).

use super::line_orientation::AxisLine;
use super::{Columns, Description, EndJoint, Flags};

/// The `hinge` kind: a revolute end joint, nothing sensed.
pub static HINGE: AxisLine = AxisLine {
    prefix: "hinge",
    axial: true,
    description: Description {
        name: "hinge",
        equations: 5,
        end_joint: EndJoint { freedom: 1, sensed: 0 },
        flags: Flags {
            orientation: true,
            angular_rows: true,
            own_geometry: true,
            ..Flags::NONE
        },
        columns: Columns::NONE,
        reading_noise: &[],
    },
};
