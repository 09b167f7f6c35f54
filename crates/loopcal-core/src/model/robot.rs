//! The robot as the user described it (a DH/MDH table, a URDF chain), behind one trait.

use std::any::Any;
use std::sync::Arc;

use super::{Frame6, JointType, Kinematics};
use crate::params::Layout;

/// A robot description: it builds the [`Kinematics`] and the named parameter layout, and
/// gives the same description back with estimated values.
pub trait RobotModel: Send + Sync + std::fmt::Debug {
    /// The kinematic model and its parameter layout (nominal values from the description).
    fn build(&self) -> (Arc<dyn Kinematics>, Layout);
    /// Types of the joints that have readings, base to tip.
    fn joint_types(&self) -> Vec<JointType>;
    /// CSV column of each joint reading (`q1..qn`, or URDF joint names).
    fn joint_columns(&self) -> Vec<String>;
    /// Name of the parameter that offsets joint `joint`'s reading (0-based), for
    /// `parameters = "offsets"`.
    fn offset_name(&self, joint: usize) -> String;
    /// Names of the non-geometric parameters this description can add (`gain{i}`).
    fn extra_parameter_names(&self) -> Vec<String>;
    /// The joints (0-based) whose poses must say which direction they last moved in (their
    /// backlash terms), with the CSV column of each (`dir{i}`, or `dir.J` for URDF joint J).
    fn direction_columns(&self) -> Vec<(usize, String)> {
        Vec::new()
    }
    /// The same robot with every parameter set from `values` (in `layout` order).
    fn with_values(&self, layout: &Layout, values: &[f64]) -> Box<dyn RobotModel>;
    /// A copy.
    fn clone_box(&self) -> Box<dyn RobotModel>;
    /// For file writers that know the concrete description.
    fn as_any(&self) -> &dyn Any;
}

impl Clone for Box<dyn RobotModel> {
    fn clone(&self) -> Self {
        self.clone_box()
    }
}

/// `frame` with the values of parameters `prefix.x ... prefix.yaw` where the layout has them.
pub fn frame_with_values(prefix: &str, frame: &Frame6, layout: &Layout, values: &[f64]) -> Frame6 {
    let v = |name: &str, old: f64| layout.index_of(&format!("{prefix}.{name}")).map_or(old, |k| values[k]);
    Frame6 {
        xyz: [v("x", frame.xyz[0]), v("y", frame.xyz[1]), v("z", frame.xyz[2])],
        rpy: [v("roll", frame.rpy[0]), v("pitch", frame.rpy[1]), v("yaw", frame.rpy[2])],
    }
}
