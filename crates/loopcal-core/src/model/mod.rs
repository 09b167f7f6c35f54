//! Kinematic models: how the tool frames of a robot depend on its parameters phi and its
//! joint readings q, with both Jacobians.
//!
//! Two traits, after Pinocchio's split of an immutable *model* from its reusable *data*:
//!
//! - [`Kinematics`] is the immutable description (a chain of elementary transforms for DH,
//!   MDH and URDF arms today; a planar arm or a parallel mechanism tomorrow). It never
//!   stores parameter values: [`Kinematics::workspace`] evaluates whatever depends on phi
//!   alone once, and the [`Workspace`] then gives the tool frame and its derivatives for any
//!   readings. Problems, loops, the simulator and the covariance see only these two traits.
//! - [`RobotModel`] is what the user described (a DH table, a URDF chain): the parameter
//!   layout and names, joint columns, and the same description with estimated values.
//!
//! Derivatives are world-frame: for each parameter k and reading j, the tool point moves by
//! dp and the tool orientation by the rotation vector dω per unit change
//! ([`FrameDerivatives`]). Every implementation is checked against central differences.

pub mod axes;
pub mod axes_urdf;
pub mod chain;
pub mod chain_pass;
pub mod convert;
pub mod element;
pub mod frame;
pub mod gravity;
pub mod joint_terms;
pub mod planar3;
pub mod rebuild;
pub mod robot;
pub mod serial;
pub mod termed_arm;
pub mod termed_urdf;
pub mod urdf_arm;
pub mod urdf_chain;

use nalgebra::{Isometry3, Vector3};

pub use chain::{Chain, Element, Motion};
pub use frame::Frame6;
pub use robot::RobotModel;

/// Joint type of a joint with a reading.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointType {
    /// Rotation about the joint axis (reading in rad).
    Revolute,
    /// Translation along the joint axis (reading in m).
    Prismatic,
}

/// Tool frame and its derivatives for one reading vector, reused between poses.
#[derive(Debug, Clone)]
pub struct FrameDerivatives {
    /// Tool frame in the measurement frame.
    pub frame: Isometry3<f64>,
    /// dp/dphi_k for each robot parameter k.
    pub dp_dphi: Vec<Vector3<f64>>,
    /// dω/dphi_k (world-frame rotation) for each robot parameter k.
    pub dw_dphi: Vec<Vector3<f64>>,
    /// dp/dq_j for each joint j.
    pub dp_dq: Vec<Vector3<f64>>,
    /// dω/dq_j for each joint j.
    pub dw_dq: Vec<Vector3<f64>>,
    /// Scratch of the model that filled it (world axes and origins of its elements).
    pub(crate) scratch: Vec<(Vector3<f64>, Vector3<f64>)>,
}

impl FrameDerivatives {
    /// Zeroed storage for a model with `num_params` parameters and `num_joints` readings.
    pub fn new(num_params: usize, num_joints: usize) -> Self {
        FrameDerivatives {
            frame: Isometry3::identity(),
            dp_dphi: vec![Vector3::zeros(); num_params],
            dw_dphi: vec![Vector3::zeros(); num_params],
            dp_dq: vec![Vector3::zeros(); num_joints],
            dw_dq: vec![Vector3::zeros(); num_joints],
            scratch: Vec::new(),
        }
    }
    /// Zeroed storage for `model`.
    pub fn for_model(model: &dyn Kinematics) -> Self {
        FrameDerivatives::new(model.num_params(), model.num_joints())
    }
    /// Sets every derivative to zero.
    pub fn clear(&mut self) {
        // Four fills, not one chained iterator: this runs once per pose and pass.
        for v in [&mut self.dp_dphi, &mut self.dw_dphi, &mut self.dp_dq, &mut self.dw_dq] {
            v.fill(Vector3::zeros());
        }
    }
}

/// The direction each joint last moved in before a pose (the `dir{i}` CSV columns of
/// backlash terms): per joint +1, -1 or unknown (a model reads an unknown direction as 0,
/// the middle of the backlash). Two bit sets over the first [`Directions::MAX_JOINTS`]
/// joints, so that a pose carries them in 8 bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Default, Hash)]
pub struct Directions {
    known: u32,
    plus: u32,
}

impl Directions {
    /// No direction known.
    pub const NONE: Directions = Directions { known: 0, plus: 0 };
    /// Joints (0-based) whose direction can be held.
    pub const MAX_JOINTS: usize = 32;
    /// Joint `joint`'s direction: +1.0, -1.0, or 0.0 when unknown.
    pub fn get(&self, joint: usize) -> f64 {
        if joint >= Self::MAX_JOINTS || self.known >> joint & 1 == 0 {
            0.0
        } else if self.plus >> joint & 1 == 1 {
            1.0
        } else {
            -1.0
        }
    }
    /// Sets joint `joint`'s direction to the sign of `dir` (unknown for 0 or NaN).
    ///
    /// # Panics
    ///
    /// If `joint` is at least [`Directions::MAX_JOINTS`] (the setup refuses such terms).
    pub fn set(&mut self, joint: usize, dir: f64) {
        assert!(joint < Self::MAX_JOINTS, "direction of joint {joint} beyond {}", Self::MAX_JOINTS);
        let bit = 1u32 << joint;
        self.known &= !bit;
        self.plus &= !bit;
        if dir > 0.0 {
            self.known |= bit;
            self.plus |= bit;
        } else if dir < 0.0 {
            self.known |= bit;
        }
    }
    /// Whether no direction is known.
    pub fn is_empty(&self) -> bool {
        self.known == 0
    }
}

/// An immutable kinematic model (see the module documentation).
pub trait Kinematics: Send + Sync + std::fmt::Debug {
    /// Number of joint readings.
    fn num_joints(&self) -> usize;
    /// Number of robot parameters (the first entries of every parameter vector).
    fn num_params(&self) -> usize;
    /// Number of tools (marker points or tool frames).
    fn num_tools(&self) -> usize;
    /// The model evaluated at parameter values `phi`: everything that does not depend on
    /// a reading is computed once here.
    fn workspace<'a>(&'a self, phi: &'a [f64]) -> Box<dyn Workspace + 'a>;
    /// Frame of the last link, without a tool (used to measure the tool's length).
    fn flange_frame(&self, phi: &[f64], q: &[f64]) -> Isometry3<f64>;
    /// Forward kinematics: the frame of tool `tool` in the measurement frame.
    fn tool_frame(&self, phi: &[f64], q: &[f64], tool: usize) -> Isometry3<f64> {
        self.workspace(phi).frame(q, tool)
    }
    /// A closed-form evaluator of the sum of distances between the tool points at readings
    /// `data` (readings, tool, measured point) and the measured points, for
    /// derivative-free estimators that evaluate it millions of times (`None`: the model
    /// has none, and the generic path through [`Kinematics::workspace`] is used).
    fn distance_sum<'a>(&'a self, _data: &[MeasuredPoint]) -> Option<Box<dyn DistanceSum + 'a>> {
        None
    }
    /// Parameter values near `phi` at which no parameter is invisible to first order only
    /// because `phi` sits on a singular point of the parametrisation (the planar arm's
    /// reflector radius 0); `phi` itself by default. Used where identifiability is judged
    /// without data to start from (the simulator's choice of what to perturb).
    fn regular_point(&self, phi: &[f64]) -> Vec<f64> {
        phi.to_vec()
    }
    /// A start for the iterative fit of the `free` parameters from `phi` when `phi` sits on
    /// a singular point of the parametrisation, from measured tool points `data`
    /// (readings of tool 0, measured point): `None` (the default) when there is nothing to
    /// lift. See [`planar3`] for the planar arm's.
    fn lift_start(&self, _phi: &[f64], _free: &[usize], _data: &[(&[f64], Vector3<f64>)]) -> Option<Vec<f64>> {
        None
    }
}

/// One measured tool point: the readings, the tool and the point in the measurement frame.
pub type MeasuredPoint<'a> = (&'a [f64], usize, Vector3<f64>);

/// The sum of distances between predicted and measured tool points over fixed readings
/// (seed 002, equation 11), as a function of the parameters ([`Kinematics::distance_sum`]).
pub trait DistanceSum: Send + Sync {
    /// Sum over the readings of |p(q_i, phi) - m_i| (m).
    fn distance_sum(&self, phi: &[f64]) -> f64;
}

/// A model at fixed parameter values, shared read-only by every pose (and thread).
pub trait Workspace: Sync {
    /// The parameter values it was evaluated at.
    fn phi(&self) -> &[f64];
    /// Forward kinematics at readings `q`.
    fn frame(&self, q: &[f64], tool: usize) -> Isometry3<f64>;
    /// Forward kinematics with the analytic derivatives in every parameter and reading.
    fn derivatives(&self, q: &[f64], tool: usize, out: &mut FrameDerivatives);
    /// [`Workspace::frame`] of a pose whose joints last moved in the directions `dirs`
    /// (they matter to backlash terms only; other models ignore them).
    fn frame_dirs(&self, q: &[f64], dirs: Directions, tool: usize) -> Isometry3<f64> {
        let _ = dirs;
        self.frame(q, tool)
    }
    /// [`Workspace::derivatives`] of a pose whose joints last moved in the directions
    /// `dirs` (see [`Workspace::frame_dirs`]).
    fn derivatives_dirs(&self, q: &[f64], dirs: Directions, tool: usize, out: &mut FrameDerivatives) {
        let _ = dirs;
        self.derivatives(q, tool, out)
    }
}
