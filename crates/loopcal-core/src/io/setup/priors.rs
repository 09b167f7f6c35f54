//! The `[priors]` table: a priori estimates of the parameters (seed 000, section 5), per
//! class (`sigma_length`, `sigma_angle`, `sigma_ratio`, about each robot parameter's
//! nominal) and per parameter (`[priors.parameters] NAME = { mean, sigma }`), in the
//! setup's units. A sigma must be a finite number >= 0 (0: the parameter is held at its
//! mean); a per-parameter prior must name a parameter of the robot or of the measurement
//! blocks. Unknown keys are refused by the table's shape (with their line).

use std::collections::BTreeMap;
use std::path::Path;

use serde::Deserialize;

use super::Units;
use crate::calibrate::priors::{ParameterPrior, Priors};
use crate::error::{Error, Location, Result};
use crate::estimate::Estimator;
use crate::io::toml_errors::key_line;
use crate::loops::LoopKind;
use crate::params::{Layout, Quantity};

/// `[priors]` as written.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawPriors {
    sigma_length: Option<f64>,
    sigma_angle: Option<f64>,
    sigma_ratio: Option<f64>,
    #[serde(default)]
    parameters: BTreeMap<String, RawParameterPrior>,
}

/// One `[priors.parameters]` entry.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawParameterPrior {
    mean: Option<f64>,
    sigma: f64,
}

/// Where a field is: the file, the field and, when it can be found, its line.
fn at(path: &Path, text: &str, field: &str, key: &str) -> Location {
    let loc = Location::file(path).field(field);
    match key_line(text, key).or_else(|| key_line(text, &format!("\"{key}\""))) {
        Some(n) => loc.line(n),
        None => loc,
    }
}

/// Checks a sigma: a finite number, not negative.
fn sigma(path: &Path, text: &str, field: &str, key: &str, v: f64) -> Result<f64> {
    if v.is_finite() && v >= 0.0 {
        Ok(v)
    } else {
        Err(Error::input(
            at(path, text, field, key),
            format!("a prior sigma must be a finite number >= 0 (0 fixes the parameter at its mean), got {v}"),
        ))
    }
}

/// The quantity of a parameter named `name`: the robot's (`layout`) or a measurement
/// block's own geometry (`kinds`).
fn quantity(layout: &Layout, kinds: &[&'static dyn LoopKind], name: &str) -> Option<Quantity> {
    layout
        .index_of(name)
        .map(|k| layout.params[k].quantity)
        .or_else(|| kinds.iter().find_map(|k| k.guess_quantity(name)))
}

/// Parses `[priors]` (SI) for the robot parameters `layout` and the blocks' `kinds`;
/// `estimator` must be one that minimises a least-squares objective by derivatives (the
/// priors are rows of that objective).
pub(super) fn parse(
    raw: Option<&RawPriors>,
    text: &str,
    units: &Units,
    layout: &Layout,
    kinds: &[&'static dyn LoopKind],
    estimator: &dyn Estimator,
    path: &Path,
) -> Result<Priors> {
    let Some(raw) = raw else { return Ok(Priors::default()) };
    let class = |v: Option<f64>, key: &str, scale: f64| -> Result<Option<f64>> {
        v.map(|v| Ok(sigma(path, text, &format!("priors.{key}"), key, v)? * scale))
            .transpose()
    };
    let mut priors = Priors {
        sigma_length: class(raw.sigma_length, "sigma_length", units.length)?,
        sigma_angle: class(raw.sigma_angle, "sigma_angle", units.angle)?,
        sigma_ratio: class(raw.sigma_ratio, "sigma_ratio", 1.0)?,
        parameters: Vec::new(),
    };
    for (name, p) in &raw.parameters {
        let field = format!("priors.parameters.{name}");
        let Some(q) = quantity(layout, kinds, name) else {
            return Err(Error::input(
                at(path, text, &field, name),
                format!(
                    "a prior on unknown parameter `{name}` (the robot's parameters: {})",
                    layout.names().join(", ")
                ),
            ));
        };
        let s = sigma(path, text, &format!("{field}.sigma"), name, p.sigma)?;
        let mean = match p.mean {
            Some(m) if m.is_finite() && m.abs() <= crate::io::MAX_MAGNITUDE => Some(m * units.scale(q)),
            Some(m) => {
                return Err(Error::input(
                    at(path, text, &format!("{field}.mean"), name),
                    format!(
                        "a prior mean must be a finite number, at most {:e} in magnitude, got {m}",
                        crate::io::MAX_MAGNITUDE
                    ),
                ))
            }
            None => None,
        };
        priors.parameters.push(ParameterPrior {
            name: name.clone(),
            mean,
            sigma: s * units.scale(q),
        });
    }
    let least_squares = estimator.refines() && estimator.uses_derivatives();
    if !priors.is_empty() && !least_squares {
        return Err(Error::input(
            Location::file(path).field("priors"),
            format!(
                "priors are rows of a least-squares objective; estimator `{}` does not minimise one (use \"lm\", \"weighted\" or \"cpa+lm\")",
                estimator.name()
            ),
        ));
    }
    Ok(priors)
}
