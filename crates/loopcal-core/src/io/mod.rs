//! Files: the setup TOML, measurement CSV, URDF, mechanism files, `result.json`,
//! `calibrated.toml` and simulated campaigns (exchange format v1). Raw files become
//! validated SI types here and results are written from the core's result types; the
//! numerical layers never see a file.

pub mod campaign;
pub mod data;
pub mod frames;
pub mod mechanism;
pub mod output;
pub mod plan;
pub mod setup;
pub mod targets;
pub mod text;
pub mod toml_errors;
pub mod units;
pub mod urdf;
