//! Observability and identifiability before and after solving, covariance, residual
//! statistics.

pub mod covariance;
pub mod identifiability;
pub mod iso9283;
pub mod observability;
pub mod prediction;
pub mod stats;
