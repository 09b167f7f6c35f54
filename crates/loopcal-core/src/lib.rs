//! # loopcal-core
//!
//! The numerical core of loopcal, a toolkit for the kinematic calibration of robots.
//! Every calibration is a closed loop (Hollerbach & Wampler, seed 000, section 2): each pose
//! gives loop-closure equations f(x_i, phi) = 0 in the readings x_i and the parameters
//! phi, stacked over poses and solved by iterative least squares.
//!
//! Layers, each depending only on those before it: [`error`], [`params`], [`geometry`],
//! [`lm`] (Levenberg–Marquardt on QR, for any least-squares problem), [`odr`] (orthogonal
//! distance regression, errors in inputs and responses), [`planar`] (the heavy-load planar arm of seed 002: its equations, sensitivity, patterns, servo rounding,
//! feedforward and simulator),
//! [`model`] (kinematic models behind [`model::Kinematics`]), [`mechanism`] (the
//! calibration index), [`campaign`], [`loops`] (loop kinds behind [`loops::LoopKind`]),
//! [`problem`], [`analysis`], [`estimate`] (estimators behind [`estimate::Estimator`]),
//! [`calibrate`] (the staged pipeline), [`sim`]; and [`io`], which turns files into these
//! types and results into files.

pub mod analysis;
pub mod calibrate;
pub mod campaign;
pub mod control;
pub mod error;
pub mod estimate;
pub mod geometry;
pub mod io;
pub mod lm;
pub mod loops;
pub mod mechanism;
pub mod model;
pub mod odr;
pub mod params;
pub mod plan;
pub mod planar;
pub mod problem;
pub mod sim;

pub use error::{Error, Location, Result, Source};
