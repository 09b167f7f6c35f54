//! Files: the setup TOML, measurement CSV, `result.json` and `calibrated.toml`
//! (exchange format v1). Raw files become validated SI types here.

pub mod data;
pub mod output;
pub mod setup;
