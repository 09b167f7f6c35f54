//! Estimators. [`lm`] is the Levenberg–Marquardt core every other estimator builds on.

pub mod lm;
