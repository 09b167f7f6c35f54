//! Small geometry shared by every layer: rotations and their parameterisations, fits of
//! points to planes, lines and spheres, and rigid point-set registration.

pub mod fit;
pub mod register;
pub mod rotation;
