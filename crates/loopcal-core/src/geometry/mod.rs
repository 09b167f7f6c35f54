//! Small geometry shared by every layer: rotations and their parameterisations, fits of
//! points to planes, lines and spheres, circle (and line) fits of joint axes for circle
//! point analysis, rigid point-set registration, and total least squares planes and lines
//! with their RMS distances and degeneracy checks (`tls`).

pub mod circle;
pub mod fit;
pub mod register;
pub mod rotation;
pub mod tls;
