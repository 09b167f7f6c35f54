//! Mechanism topology and the calibration index (seed 000, section 3). Placeholder until the index branch lands.
use crate::{Error, Location, Result};
use std::path::Path;
/// Placeholder.
pub struct Mechanism;
/// Placeholder.
#[derive(serde::Serialize)]
pub struct CalibrationIndex;
/// Placeholder.
pub fn load(path: &Path) -> Result<Mechanism> {
    Err(Error::input(Location::file(path), "not yet"))
}
impl Mechanism {
    /// Placeholder.
    pub fn index(&self) -> CalibrationIndex {
        CalibrationIndex
    }
}
impl CalibrationIndex {
    /// Placeholder.
    pub fn min_poses(&self, _n: usize) -> Option<usize> {
        None
    }
    /// Placeholder.
    pub fn describe(&self) -> String {
        String::new()
    }
}
