//! A robot model of either kind (DH/MDH table or URDF chain), behind one interface.

use super::serial::{JointType, SerialArm};
use super::urdf_arm::UrdfArm;
use super::Chain;
use crate::params::Layout;

/// The robot of a setup.
#[derive(Debug, Clone, PartialEq)]
pub enum Robot {
    /// A DH or MDH table.
    Serial(SerialArm),
    /// A URDF chain.
    Urdf(UrdfArm),
}

impl Robot {
    /// The chain and its parameter layout.
    pub fn build(&self) -> (Chain, Layout) {
        match self {
            Robot::Serial(a) => a.build(),
            Robot::Urdf(u) => u.build(),
        }
    }
    /// Types of the joints that have readings, base to tip.
    pub fn joint_types(&self) -> Vec<JointType> {
        match self {
            Robot::Serial(a) => a.joints.iter().map(|j| j.joint_type).collect(),
            Robot::Urdf(u) => u.joint_types(),
        }
    }
    /// CSV column of each joint reading: `q1..qn`, or the URDF joint names.
    pub fn joint_columns(&self) -> Vec<String> {
        match self {
            Robot::Serial(a) => (1..=a.joints.len()).map(|j| format!("q{j}")).collect(),
            Robot::Urdf(u) => u.joint_names(),
        }
    }
    /// Marker numbers of the tools (1-based).
    pub fn tool_ids(&self) -> &[usize] {
        match self {
            Robot::Serial(a) => &a.tool_ids,
            Robot::Urdf(u) => &u.tool_ids,
        }
    }
    /// Name of the joint-offset parameter of joint `i` (0-based): `theta{i}`/`d{i}` for
    /// DH arms, `J.offset` for URDF chains.
    pub fn offset_name(&self, i: usize) -> String {
        match self {
            Robot::Serial(a) => match a.joints[i].joint_type {
                JointType::Revolute => format!("theta{}", i + 1),
                JointType::Prismatic => format!("d{}", i + 1),
            },
            Robot::Urdf(u) => format!("{}.offset", u.joint_names()[i]),
        }
    }
    /// The same robot with every parameter set from `values` (in `layout` order): for a
    /// URDF chain, corrections and offsets folded into the joint origins.
    pub fn with_values(&self, layout: &Layout, values: &[f64]) -> Robot {
        let v = |name: &str| layout.index_of(name).map(|k| values[k]);
        let frame = |prefix: &str, f: &super::serial::Frame6| super::serial::Frame6 {
            xyz: [
                v(&format!("{prefix}.x")).unwrap_or(f.xyz[0]),
                v(&format!("{prefix}.y")).unwrap_or(f.xyz[1]),
                v(&format!("{prefix}.z")).unwrap_or(f.xyz[2]),
            ],
            rpy: [
                v(&format!("{prefix}.roll")).unwrap_or(f.rpy[0]),
                v(&format!("{prefix}.pitch")).unwrap_or(f.rpy[1]),
                v(&format!("{prefix}.yaw")).unwrap_or(f.rpy[2]),
            ],
        };
        match self {
            Robot::Serial(a) => {
                let mut out = a.clone();
                out.base = frame("base", &a.base);
                let n = out.tools.len();
                for k in 0..n {
                    out.tools[k] = frame(&super::serial::tool_prefix(a.tool_ids[k] - 1, n), &a.tools[k]);
                }
                for (i, row) in out.joints.iter_mut().enumerate() {
                    let n = i + 1;
                    row.a = v(&format!("a{n}")).unwrap_or(row.a);
                    row.alpha = v(&format!("alpha{n}")).unwrap_or(row.alpha);
                    row.d = v(&format!("d{n}")).unwrap_or(row.d);
                    row.theta = v(&format!("theta{n}")).unwrap_or(row.theta);
                    row.gain = v(&format!("gain{n}")).unwrap_or(row.gain);
                }
                Robot::Serial(out)
            }
            Robot::Urdf(u) => {
                let mut out = u.clone();
                out.base = frame("base", &u.base);
                let n = out.tools.len();
                for k in 0..n {
                    out.tools[k] = frame(&super::serial::tool_prefix(u.tool_ids[k] - 1, n), &u.tools[k]);
                }
                let origins = u.calibrated_origins(layout, values);
                for j in out.chain.joints.iter_mut() {
                    if let Some((_, xyz, rpy)) = origins.iter().find(|o| o.0 == j.name) {
                        j.xyz = *xyz;
                        j.rpy = *rpy;
                    }
                }
                Robot::Urdf(out)
            }
        }
    }
}
