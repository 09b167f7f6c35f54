//! Small geometry shared by every layer: rotations and their parameterisations, fits of
//! points to planes, lines and spheres, circle (and line) fits of joint axes for circle
//! point analysis, and rigid point-set registration.

pub mod circle;
pub mod fit;
pub mod register;
pub mod rotation;
