//! A DH/MDH arm with non-geometric joint terms (gear eccentricity `ecc{i}.s`, `ecc{i}.c`,
//! compliance `compliance{i}` and backlash `backlash{i}`, after the arm's own `gain{i}`):
//! the robot description that builds a [`JointTermsModel`] around the arm's chain.

use std::sync::Arc;

use super::gravity::PointMass;
use super::joint_terms::{Backlash, Compliance, Eccentricity, Gravity, JointTermsModel};
use super::serial::SerialArm;
use super::{Chain, JointType, Kinematics, RobotModel};
use crate::params::{Group, Layout, Quantity};

/// Per-joint terms of a [`TermedArm`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointTerms {
    /// Gear ratio N of the eccentricity harmonic (default 1).
    pub gear_ratio: f64,
    /// Eccentricity amplitudes (sine, cosine; rad), when the joint has the term.
    pub ecc: Option<[f64; 2]>,
    /// Compliance (rad per N m), when the joint has the term.
    pub compliance: Option<f64>,
    /// Backlash (rad, or m on a prismatic joint), when the joint has the term.
    pub backlash: Option<f64>,
}

impl Default for JointTerms {
    fn default() -> Self {
        JointTerms {
            gear_ratio: 1.0,
            ecc: None,
            compliance: None,
            backlash: None,
        }
    }
}

impl JointTerms {
    /// Whether the joint has any term.
    pub fn any(&self) -> bool {
        self.ecc.is_some() || self.compliance.is_some() || self.backlash.is_some()
    }
}

/// A serial arm with eccentricity and compliance terms and the point masses that load it.
#[derive(Debug, Clone, PartialEq)]
pub struct TermedArm {
    /// The geometric arm (its gains included).
    pub arm: SerialArm,
    /// One entry per joint.
    pub terms: Vec<JointTerms>,
    /// Point masses (`[[robot.masses]]`) for the gravity torques.
    pub masses: Vec<PointMass>,
}

/// The terms a joint can have, as [`push_terms`] names them: eccentricity (sine, cosine),
/// compliance, backlash.
pub const TERMS: [&str; 4] = ["ecc.s", "ecc.c", "compliance", "backlash"];

/// Names of the terms a DH/MDH arm of `n` joints can add beyond its gains.
pub fn term_names(n: usize) -> Vec<String> {
    (0..n).flat_map(|j| TERMS.map(|t| dh_term_name(j, t))).collect()
}

/// The terms `terms` (one per joint, of joint types `types`) pushed onto `layout` after the
/// arm's parameters, named by `name(joint, term)` (`term`: `ecc.s`, `ecc.c`, `compliance`,
/// `backlash`): per joint the eccentricities, then the compliances, then the backlashes.
pub fn push_terms(
    layout: &mut Layout,
    terms: &[JointTerms],
    types: &[JointType],
    name: &dyn Fn(usize, &str) -> String,
) -> (Vec<Eccentricity>, Vec<Compliance>, Vec<Backlash>) {
    let mut ecc = Vec::new();
    let mut compliance = Vec::new();
    let mut backlash = Vec::new();
    for (j, t) in terms.iter().enumerate() {
        if let Some([s, c]) = t.ecc {
            ecc.push(Eccentricity {
                joint: j,
                ratio: t.gear_ratio,
                s: layout.push(name(j, "ecc.s"), s, Quantity::Angle, Group::Extra),
                c: layout.push(name(j, "ecc.c"), c, Quantity::Angle, Group::Extra),
            });
        }
    }
    for (j, t) in terms.iter().enumerate() {
        if let Some(k) = t.compliance {
            let quantity = match types[j] {
                JointType::Revolute => Quantity::Compliance,
                JointType::Prismatic => Quantity::LinearCompliance,
            };
            compliance.push(Compliance {
                joint: j,
                index: layout.push(name(j, "compliance"), k, quantity, Group::Extra),
            });
        }
    }
    for (j, t) in terms.iter().enumerate() {
        if let Some(b) = t.backlash {
            let quantity = match types[j] {
                JointType::Revolute => Quantity::Angle,
                JointType::Prismatic => Quantity::Length,
            };
            backlash.push(Backlash {
                joint: j,
                index: layout.push(name(j, "backlash"), b, quantity, Group::Extra),
            });
        }
    }
    (ecc, compliance, backlash)
}

/// `terms` with the values of `values` (in `layout` order) where the layout has them,
/// named as [`push_terms`] names them.
pub fn terms_with_values(terms: &[JointTerms], layout: &Layout, values: &[f64], name: &dyn Fn(usize, &str) -> String) -> Vec<JointTerms> {
    let v = |name: String, old: f64| layout.index_of(&name).map_or(old, |k| values[k]);
    let mut terms = terms.to_vec();
    for (j, t) in terms.iter_mut().enumerate() {
        if let Some([s, c]) = t.ecc {
            t.ecc = Some([v(name(j, "ecc.s"), s), v(name(j, "ecc.c"), c)]);
        }
        if let Some(k) = t.compliance {
            t.compliance = Some(v(name(j, "compliance"), k));
        }
        if let Some(b) = t.backlash {
            t.backlash = Some(v(name(j, "backlash"), b));
        }
    }
    terms
}

/// The name of term `term` (`ecc.s`, `ecc.c`, `compliance`, `backlash`) of DH joint `joint`
/// (0-based): `ecc{i}.s`, `ecc{i}.c`, `compliance{i}`, `backlash{i}`.
pub fn dh_term_name(joint: usize, term: &str) -> String {
    match term.split_once('.') {
        Some((t, part)) => format!("{t}{}.{part}", joint + 1),
        None => format!("{term}{}", joint + 1),
    }
}

/// An arm's chain and layout decorated by `terms` (one per joint, of joint types `types`):
/// the terms' parameters pushed onto the layout by [`push_terms`], named by `name`, and
/// `gravity()` giving the compliance terms' torques when there are any.
pub(crate) fn decorate(
    (mut chain, mut layout): (Chain, Layout),
    terms: &[JointTerms],
    types: &[JointType],
    name: &dyn Fn(usize, &str) -> String,
    gravity: impl FnOnce() -> Gravity,
) -> (JointTermsModel, Layout) {
    let (ecc, compliance, backlash) = push_terms(&mut layout, terms, types, name);
    chain.num_params = layout.len();
    let gravity = (!compliance.is_empty()).then(gravity);
    let model = JointTermsModel {
        inner: Arc::new(chain),
        ecc,
        compliance,
        backlash,
        gravity,
    };
    (model, layout)
}

impl TermedArm {
    /// The decorated model and its layout: the arm's (base, joints, tools, gains), then per
    /// joint with the terms `ecc{i}.s`, `ecc{i}.c`, then `compliance{i}`, then `backlash{i}`.
    pub fn model(&self) -> (JointTermsModel, Layout) {
        decorate(self.arm.chain(), &self.terms, &self.arm.joint_types(), &dh_term_name, || {
            Gravity::Serial(self.arm.clone(), self.masses.clone())
        })
    }
}

impl RobotModel for TermedArm {
    fn build(&self) -> (Arc<dyn Kinematics>, Layout) {
        let (model, layout) = self.model();
        (Arc::new(model), layout)
    }
    fn joint_types(&self) -> Vec<JointType> {
        self.arm.joint_types()
    }
    fn joint_columns(&self) -> Vec<String> {
        self.arm.joint_columns()
    }
    fn offset_name(&self, joint: usize) -> String {
        self.arm.offset_name(joint)
    }
    fn extra_parameter_names(&self) -> Vec<String> {
        let mut names = self.arm.extra_parameter_names();
        names.extend(term_names(self.arm.joints.len()));
        names
    }
    fn direction_columns(&self) -> Vec<(usize, String)> {
        (self.terms.iter().enumerate())
            .filter(|(_, t)| t.backlash.is_some())
            .map(|(j, _)| (j, format!("dir{}", j + 1)))
            .collect()
    }
    fn with_values(&self, layout: &Layout, values: &[f64]) -> Box<dyn RobotModel> {
        let arm = self.arm.with_values(layout, values);
        let arm = arm
            .as_any()
            .downcast_ref::<SerialArm>()
            .expect("a serial arm's values give a serial arm")
            .clone();
        let terms = terms_with_values(&self.terms, layout, values, &dh_term_name);
        Box::new(TermedArm {
            arm,
            terms,
            masses: self.masses.clone(),
        })
    }
    fn clone_box(&self) -> Box<dyn RobotModel> {
        Box::new(self.clone())
    }
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}
