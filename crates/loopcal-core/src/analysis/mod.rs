//! Observability and identifiability before and after solving, covariance, residual
//! statistics.

pub mod covariance;
pub mod identifiability;
pub mod stats;
