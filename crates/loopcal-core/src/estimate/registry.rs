//! The estimators known by name: the built-in ones and any registered at run time (a new
//! estimator is one file and one line below, or one call to [`register`]).

use std::sync::{LazyLock, RwLock};

use super::Estimator;

fn builtin() -> Vec<&'static dyn Estimator> {
    vec![
        &super::ols::OrdinaryLeastSquares,
        &super::weighted::Weighted,
        &super::implicit_loop::ImplicitLoop,
        &super::cpa::CirclePointAnalysis,
        &super::cpa::CirclePointAnalysisThenLm,
        &super::jacobian::JacobianMeasurement,
        &super::aco::AntColony,
    ]
}

static ESTIMATORS: LazyLock<RwLock<Vec<&'static dyn Estimator>>> = LazyLock::new(|| RwLock::new(builtin()));

/// Every known estimator, built-in ones first.
pub fn all() -> Vec<&'static dyn Estimator> {
    ESTIMATORS.read().unwrap_or_else(|e| e.into_inner()).clone()
}

/// The estimator called `name`.
pub fn find(name: &str) -> Option<&'static dyn Estimator> {
    all().into_iter().find(|e| e.name() == name)
}

/// The default estimator (`lm`).
pub fn default_estimator() -> &'static dyn Estimator {
    &super::ols::OrdinaryLeastSquares
}

/// Makes `estimator` known by its name; refused when the name is taken.
pub fn register(estimator: &'static dyn Estimator) -> Result<(), String> {
    let mut list = ESTIMATORS.write().unwrap_or_else(|e| e.into_inner());
    if list.iter().any(|e| e.name() == estimator.name()) {
        return Err(format!("an estimator named `{}` is already registered", estimator.name()));
    }
    list.push(estimator);
    Ok(())
}
