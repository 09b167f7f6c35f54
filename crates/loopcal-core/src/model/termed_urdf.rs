//! A URDF arm with non-geometric joint terms named after its joints: `J.ecc.s`, `J.ecc.c`
//! (gear eccentricity), `J.compliance` (gravity torques of the URDF's own `<inertial>`
//! masses, or of `[[robot.masses]]`) and `J.backlash` (the `dir.J` CSV column), as
//! [`super::termed_arm`] adds them to a DH/MDH arm.

use std::sync::Arc;

use super::gravity::PointMass;
use super::joint_terms::{Gravity, JointTermsModel};
use super::termed_arm::{decorate, JointTerms, TERMS};
use super::urdf_arm::UrdfArm;
use super::{JointType, Kinematics, RobotModel};
use crate::params::Layout;

/// The parameter name of term `term` (`ecc.s`, `ecc.c`, `compliance`, `backlash`) of URDF
/// joint `joint`.
pub fn urdf_term_name(joint: &str, term: &str) -> String {
    format!("{joint}.{term}")
}

/// Names of the terms a URDF arm can add: per movable joint J, `J.ecc.s`, `J.ecc.c`,
/// `J.compliance`, `J.backlash`.
pub fn urdf_term_names(arm: &UrdfArm) -> Vec<String> {
    arm.joint_names().iter().flat_map(|j| TERMS.map(|t| urdf_term_name(j, t))).collect()
}

/// A URDF arm with joint terms and the point masses that load it.
#[derive(Debug, Clone, PartialEq)]
pub struct TermedUrdfArm {
    /// The geometric arm.
    pub arm: UrdfArm,
    /// One entry per movable joint.
    pub terms: Vec<JointTerms>,
    /// Point masses (segment k: the child link of the k-th movable joint) for the gravity
    /// torques: the URDF's `<inertial>` elements, or `[[robot.masses]]`.
    pub masses: Vec<PointMass>,
    /// Whether the masses are `[[robot.masses]]` (else the URDF's own).
    pub masses_given: bool,
}

impl TermedUrdfArm {
    /// The decorated model and its layout: the arm's, then the terms (as a DH arm's).
    pub fn model(&self) -> (JointTermsModel, Layout) {
        let names = self.arm.joint_names();
        let name = |j: usize, t: &str| urdf_term_name(&names[j], t);
        decorate(self.arm.chain(), &self.terms, &self.arm.joint_types(), &name, || {
            Gravity::Urdf(self.arm.chain.clone(), self.masses.clone())
        })
    }
}

impl RobotModel for TermedUrdfArm {
    fn build(&self) -> (Arc<dyn Kinematics>, Layout) {
        let (model, layout) = self.model();
        (Arc::new(model), layout)
    }
    fn joint_types(&self) -> Vec<JointType> {
        self.arm.joint_types()
    }
    fn joint_columns(&self) -> Vec<String> {
        self.arm.joint_names()
    }
    fn offset_name(&self, joint: usize) -> String {
        RobotModel::offset_name(&self.arm, joint)
    }
    fn extra_parameter_names(&self) -> Vec<String> {
        urdf_term_names(&self.arm)
    }
    fn direction_columns(&self) -> Vec<(usize, String)> {
        let names = self.arm.joint_names();
        (self.terms.iter().enumerate())
            .filter(|(_, t)| t.backlash.is_some())
            .map(|(j, _)| (j, format!("dir.{}", names[j])))
            .collect()
    }
    fn with_values(&self, layout: &Layout, values: &[f64]) -> Box<dyn RobotModel> {
        let arm = self.arm.with_values(layout, values);
        let arm = arm
            .as_any()
            .downcast_ref::<UrdfArm>()
            .expect("a URDF arm's values give a URDF arm")
            .clone();
        let names = self.arm.joint_names();
        let terms = super::termed_arm::terms_with_values(&self.terms, layout, values, &|j, t| urdf_term_name(&names[j], t));
        Box::new(TermedUrdfArm {
            arm,
            terms,
            ..self.clone()
        })
    }
    fn clone_box(&self) -> Box<dyn RobotModel> {
        Box::new(self.clone())
    }
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}
