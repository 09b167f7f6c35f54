//! URDF chains as calibration models.
//!
//! Each movable joint J of the chain contributes, in its parent's frame,
//!
//! ```text
//!   T_J = Trans(xyz_0 + (J.x, J.y, J.z)) Rz(J.yaw) Ry(J.pitch) Rx(J.roll) R(rpy_0) Motion(q + J.offset)
//! ```
//!
//! a correction of its origin (translation and a small rotation, both in the parent frame,
//! applied before the nominal rotation) and an offset added to the reading; fixed joints are
//! constant transforms. The base (measurement frame -> `base_link`) and the tool points
//! (marker points in `tip_link`) are frames as for DH arms.
//!
//! Export folds the corrections into new URDF origins: xyz = xyz_0 + (J.x, J.y, J.z) and
//! R = Rz(J.yaw) Ry(J.pitch) Rx(J.roll) R(rpy_0); the offset is folded into the origin too
//! (R <- R Rot(axis, offset) for revolute joints, xyz <- xyz + R axis offset for prismatic
//! ones), so that drivers that ignore `<calibration>` tags still get the calibrated
//! kinematics with the same joint readings.

use std::sync::Arc;

use nalgebra::{Isometry3, Unit, Vector3};

use super::robot::frame_with_values;
use super::serial::{frame_elements, tool_prefix};
use super::urdf_chain::{UrdfChain, UrdfJointKind};
use super::{Chain, Element, Frame6, JointType, Kinematics, Motion, RobotModel};
use crate::geometry::rotation::{rotation_from_rpy, rpy_from_rotation};
use crate::params::{Group, Layout, Quantity};

/// A URDF chain with base and tool frames.
#[derive(Debug, Clone, PartialEq)]
pub struct UrdfArm {
    /// The chain between the base and tip links.
    pub chain: UrdfChain,
    /// Measurement frame to `base_link`.
    pub base: Frame6,
    /// Marker points (tool frames) in `tip_link`.
    pub tools: Vec<Frame6>,
    /// Marker numbers (1-based, as in the CSV columns) of the tools.
    pub tool_ids: Vec<usize>,
}

/// Names of a joint's seven candidate parameters, in identifiability priority order.
const JOINT_PARAMS: [&str; 7] = ["offset", "x", "y", "z", "roll", "pitch", "yaw"];

impl UrdfArm {
    /// Joint types of the movable joints, base to tip.
    pub fn joint_types(&self) -> Vec<JointType> {
        self.chain
            .movable()
            .map(|j| match j.kind {
                UrdfJointKind::Prismatic => JointType::Prismatic,
                _ => JointType::Revolute,
            })
            .collect()
    }

    /// The CSV column of each movable joint (its URDF name).
    pub fn joint_names(&self) -> Vec<String> {
        self.chain.movable().map(|j| j.name.clone()).collect()
    }

    /// The chain and its parameter layout: `base.*`, per movable joint `J.offset`, `J.x`,
    /// `J.y`, `J.z`, `J.roll`, `J.pitch`, `J.yaw` (nominal 0), then the tools.
    pub fn chain(&self) -> (Chain, Layout) {
        let mut layout = Layout::default();
        let mut body = frame_elements(&mut layout, "base", &self.base, Group::Base);
        let mut qi = 0;
        for j in &self.chain.joints {
            if !j.is_movable() {
                body.push(fixed(j.origin()));
                continue;
            }
            let g = Group::Joint(qi);
            let mut idx = [0usize; 7];
            for (k, p) in JOINT_PARAMS.iter().enumerate() {
                let quantity = match (k, &j.kind) {
                    (0, UrdfJointKind::Prismatic) | (1..=3, _) => Quantity::Length,
                    _ => Quantity::Angle,
                };
                idx[k] = layout.push(format!("{}.{p}", j.name), 0.0, quantity, g);
            }
            for a in 0..3 {
                let mut e = Element::trans(a, vec![idx[1 + a]]);
                e.constant = j.xyz[a];
                layout.params[idx[1 + a]].length_offset = j.xyz[a];
                body.push(e);
            }
            body.push(Element::rot(2, vec![idx[6]]));
            body.push(Element::rot(1, vec![idx[5]]));
            body.push(Element::rot(0, vec![idx[4]]));
            body.push(fixed(Isometry3::from_parts(
                nalgebra::Translation3::identity(),
                rotation_from_rpy(j.rpy),
            )));
            let axis = Unit::new_normalize(Vector3::from(j.axis));
            let motion = match j.kind {
                UrdfJointKind::Prismatic => Motion::Translate(axis),
                _ => Motion::Rotate(axis),
            };
            body.push(Element {
                motion,
                constant: 0.0,
                params: vec![idx[0]],
                joint: Some(qi),
                gain: None,
            });
            qi += 1;
        }
        let n = self.tools.len();
        let tools = self
            .tools
            .iter()
            .zip(&self.tool_ids)
            .enumerate()
            .map(|(k, (f, &id))| frame_elements(&mut layout, &tool_prefix(id.saturating_sub(1), n), f, Group::Tool(k)))
            .collect();
        let chain = Chain {
            body,
            tools,
            num_joints: qi,
            num_params: layout.len(),
        };
        (chain, layout)
    }

    /// New origins (joint name, xyz, rpy) of the movable joints for parameter values
    /// `values` (module documentation: corrections and offsets folded in).
    pub fn calibrated_origins(&self, layout: &Layout, values: &[f64]) -> Vec<(String, [f64; 3], [f64; 3])> {
        let v = |name: String| layout.index_of(&name).map_or(0.0, |k| values[k]);
        self.chain
            .movable()
            .map(|j| {
                let n = &j.name;
                let mut xyz = [
                    j.xyz[0] + v(format!("{n}.x")),
                    j.xyz[1] + v(format!("{n}.y")),
                    j.xyz[2] + v(format!("{n}.z")),
                ];
                let corr =
                    nalgebra::UnitQuaternion::from_euler_angles(v(format!("{n}.roll")), v(format!("{n}.pitch")), v(format!("{n}.yaw")));
                let mut rot = corr * rotation_from_rpy(j.rpy);
                let axis = Unit::new_normalize(Vector3::from(j.axis));
                let offset = v(format!("{n}.offset"));
                match j.kind {
                    UrdfJointKind::Prismatic => {
                        let t = rot * (axis.into_inner() * offset);
                        for a in 0..3 {
                            xyz[a] += t[a];
                        }
                    }
                    _ => rot *= nalgebra::UnitQuaternion::from_axis_angle(&axis, offset),
                }
                (n.clone(), xyz, rpy_from_rotation(&rot.to_rotation_matrix()))
            })
            .collect()
    }
}

impl RobotModel for UrdfArm {
    fn build(&self) -> (Arc<dyn Kinematics>, Layout) {
        let (chain, layout) = self.chain();
        (Arc::new(chain), layout)
    }
    fn joint_types(&self) -> Vec<JointType> {
        UrdfArm::joint_types(self)
    }
    fn joint_columns(&self) -> Vec<String> {
        self.joint_names()
    }
    fn offset_name(&self, i: usize) -> String {
        format!("{}.offset", self.joint_names()[i])
    }
    fn extra_parameter_names(&self) -> Vec<String> {
        Vec::new()
    }
    /// Corrections and offsets folded into the joint origins.
    fn with_values(&self, layout: &Layout, values: &[f64]) -> Box<dyn RobotModel> {
        let mut out = self.clone();
        out.base = frame_with_values("base", &self.base, layout, values);
        let n = out.tools.len();
        for k in 0..n {
            out.tools[k] = frame_with_values(&tool_prefix(self.tool_ids[k] - 1, n), &self.tools[k], layout, values);
        }
        let origins = self.calibrated_origins(layout, values);
        for j in out.chain.joints.iter_mut() {
            if let Some((_, xyz, rpy)) = origins.iter().find(|o| o.0 == j.name) {
                j.xyz = *xyz;
                j.rpy = *rpy;
            }
        }
        Box::new(out)
    }
    fn clone_box(&self) -> Box<dyn RobotModel> {
        Box::new(self.clone())
    }
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}

fn fixed(t: Isometry3<f64>) -> Element {
    Element {
        motion: Motion::Fixed(t),
        constant: 0.0,
        params: vec![],
        joint: None,
        gain: None,
    }
}
