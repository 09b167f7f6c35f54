//! Files: the setup TOML, measurement CSV, URDF, mechanism files, `result.json`,
//! `calibrated.toml` and simulated campaigns (exchange format v1). Raw files become
//! validated SI types here and results are written from the core's result types; the
//! numerical layers never see a file.

/// Largest magnitude accepted of a number in a setup or data file (in the file's units):
/// nothing a robot measures or is built from comes near it, while values beyond it (1e200,
/// 1e300) only overflow the kinematics into NaN.
pub const MAX_MAGNITUDE: f64 = 1e9;

pub mod campaign;
pub mod data;
pub mod decimal;
pub mod frames;
pub mod line_blocks;
pub mod mechanism;
pub mod output;
pub mod plan;
pub mod setup;
pub mod targets;
pub mod text;
pub mod toml_errors;
pub mod units;
pub mod urdf;
