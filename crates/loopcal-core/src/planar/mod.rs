//! The heavy-load planar arm of seed 002 (Wang, Xie, Jiang, He, Chen 2024, "Kinematic
//! calibration and feedforward control of a heavy-load manipulator ..."), analysed on its
//! own closed-form equations: plain structs, no dependence on [`crate::model::Kinematics`]
//! (the `planar3` model wraps the same equations 1-4 for the calibration pipeline).
//!
//! - [`arm`]: position, Jacobians and inverse kinematics (equations 1-4);
//! - [`sensitivity`]: local and global sensitivity coefficients, the ratios mu (5-9);
//! - [`patterns`]: calibration point patterns (section 4.1, equation 10; section 4.3);
//! - [`identify`]: the six error sources by [`crate::lm`] (the reflector offset as a 2-vector);
//! - [`servo`]: discretisation and pulse rounding of a trajectory (15-19);
//! - [`repeat`]: correlation of repeated runs and feedforward compensation (20-22);
//! - [`sim`]: a seeded simulated heavy-load arm to run the paper's study on.

pub mod arm;
pub mod identify;
pub mod patterns;
pub mod repeat;
pub mod sensitivity;
pub mod servo;
pub mod sim;

pub use arm::{Arm, Elbow, ERROR_NAMES};
