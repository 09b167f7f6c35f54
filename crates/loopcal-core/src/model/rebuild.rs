//! Robot descriptions that measured joint axes rebuild (seed 003, "From screw axes to
//! parameters"): DH/MDH tables ([`super::axes::arm_from_axes`]) and URDF arms
//! ([`super::axes_urdf::urdf_from_axes`]), behind one interface for the screw-axis
//! estimators.

use nalgebra::{Isometry3, Vector3};

use super::axes::{arm_from_axes, arm_from_axes_unverified, AxesError, JointAxis};
use super::axes_urdf::urdf_from_axes;
use super::serial::{tool_prefix, SerialArm};
use super::urdf_arm::UrdfArm;
use super::{Chain, JointType, Kinematics, RobotModel};
use crate::params::Layout;

/// A nominal robot whose parameters measured axes determine.
#[derive(Debug, Clone, Copy)]
pub enum Rebuildable<'a> {
    /// A DH or MDH table.
    Serial(&'a SerialArm),
    /// A URDF chain (joint origins).
    Urdf(&'a UrdfArm),
}

impl<'a> Rebuildable<'a> {
    /// The robot as a rebuildable description, if it is one.
    pub fn of(robot: &'a dyn RobotModel) -> Option<Self> {
        let any = robot.as_any();
        any.downcast_ref::<SerialArm>()
            .map(Rebuildable::Serial)
            .or_else(|| any.downcast_ref::<UrdfArm>().map(Rebuildable::Urdf))
    }

    /// Why `robot` is not rebuildable, for an estimator's refusal (`what` derives it).
    pub fn refusal(robot: &dyn RobotModel, what: &str) -> String {
        if robot.as_any().is::<super::termed_arm::TermedArm>() {
            format!(
                "{what} does not model gear eccentricity, joint compliance or backlash: leave `ecc{{i}}.*`, `compliance{{i}}` and `backlash{{i}}` out of `[identify] extra` (and the joint rows' `ecc`, `compliance`, `backlash` keys), or use a least-squares estimator"
            )
        } else if robot.as_any().is::<super::termed_urdf::TermedUrdfArm>() {
            format!(
                "{what} does not model gear eccentricity, joint compliance or backlash: leave `J.ecc.*`, `J.compliance` and `J.backlash` out of `[identify] extra` (and `[robot.joint_terms]`), or use a least-squares estimator"
            )
        } else {
            format!(
                "{what} derives a DH or MDH table or a URDF chain's joint origins: give the robot as `[[robot.joints]]` or `urdf = ...`"
            )
        }
    }

    /// Joint types, base to tip.
    pub fn joint_types(&self) -> Vec<JointType> {
        match self {
            Rebuildable::Serial(a) => a.joints.iter().map(|j| j.joint_type).collect(),
            Rebuildable::Urdf(a) => a.joint_types(),
        }
    }

    /// Number of tools (marker points).
    pub fn tools(&self) -> usize {
        match self {
            Rebuildable::Serial(a) => a.tools.len(),
            Rebuildable::Urdf(a) => a.tools.len(),
        }
    }

    /// Name prefix of tool `t`'s parameters.
    pub fn tool_prefix(&self, t: usize) -> String {
        let (ids, n) = match self {
            Rebuildable::Serial(a) => (&a.tool_ids, a.tools.len()),
            Rebuildable::Urdf(a) => (&a.tool_ids, a.tools.len()),
        };
        tool_prefix(ids[t] - 1, n)
    }

    /// Whether the description has joint gains (which axes do not measure).
    pub fn has_gains(&self) -> bool {
        matches!(self, Rebuildable::Serial(a) if !a.gains.is_empty())
    }

    /// The chain and layout of the rebuilt values.
    pub fn chain(&self) -> (Chain, Layout) {
        match self {
            Rebuildable::Serial(a) => a.chain(),
            Rebuildable::Urdf(a) => a.chain(),
        }
    }

    /// The flange frame at readings `q` of the description with `values`.
    pub fn flange(&self, values: &[f64], q: &[f64]) -> Isometry3<f64> {
        self.chain().0.flange_frame(values, q)
    }

    /// The values (layout of [`Rebuildable::chain`]) whose joint axes at readings `q` are
    /// `axes` and whose tool points there are `tools`, with notes on the choices made;
    /// `verify` checks that they reproduce the inputs (the centre of a propagation, not its
    /// differences).
    pub fn rebuild(
        &self,
        axes: &[JointAxis],
        q: &[f64],
        tools: &[Vector3<f64>],
        verify: bool,
    ) -> Result<(Vec<f64>, Vec<String>), AxesError> {
        match self {
            Rebuildable::Serial(nominal) => {
                let assemble = if verify { arm_from_axes } else { arm_from_axes_unverified };
                let from = assemble(axes, q, tools, nominal)?;
                Ok((from.arm.values(), from.notes))
            }
            Rebuildable::Urdf(nominal) => urdf_from_axes(axes, q, tools, nominal, verify),
        }
    }
}
