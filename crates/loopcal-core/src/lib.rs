//! # loopcal-core
//!
//! The numerical core of loopcal, a toolkit for the kinematic calibration of robots.
//! Every calibration is a closed loop (Hollerbach & Wampler, seed 000, section 2): each pose
//! gives loop-closure equations f(x_i, phi) = 0 in the readings x_i and the parameters
//! phi, stacked over poses and solved by iterative least squares.
//!
//! Layers, each depending only on those above it: [`error`], [`io`], [`model`], [`params`],
//! [`loops`], [`problem`], [`analysis`], [`estimate`], [`calibrate`], [`sim`].

pub mod analysis;
pub mod calibrate;
pub mod error;
pub mod estimate;
pub mod io;
pub mod loops;
pub mod mechanism;
pub mod model;
pub mod params;
pub mod problem;
pub mod register;
pub mod sim;
pub mod urdf;

pub use error::{Error, Location, Result};
