//! The `[identify]` and `[method]` tables: which parameters to estimate and how.

use std::path::Path;

use serde::Deserialize;

use super::{positive, Units};
use crate::calibrate::spec::DEFAULT_MAX_STD;
use crate::calibrate::{Options, Selection};
use crate::error::{Error, Location, Result};
use crate::estimate::registry;
use crate::estimate::robust::Loss;
use crate::params::PerQuantity;

#[derive(Deserialize)]
#[serde(untagged)]
enum RawSelection {
    Word(String),
    List(Vec<String>),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawIdentify {
    parameters: Option<RawSelection>,
    #[serde(default)]
    extra: Vec<String>,
    #[serde(default)]
    fixed: Vec<String>,
    rank_tolerance: Option<f64>,
    max_std_length: Option<f64>,
    guards: Option<bool>,
    prior_length: Option<f64>,
    prior_angle: Option<f64>,
    max_std_angle: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawMethod {
    estimator: Option<String>,
    max_iterations: Option<usize>,
    covariance: Option<String>,
    loss: Option<String>,
    loss_scale: Option<f64>,
    refit: Option<bool>,
}

/// `[identify] extra`.
pub(super) fn extra(identify: Option<&RawIdentify>) -> Vec<String> {
    identify.map(|i| i.extra.clone()).unwrap_or_default()
}

/// Parses `[identify]` and `[method]`; the estimator's requirements are checked against the
/// joint readings' noise `joint_sigma`.
pub(super) fn parse(
    identify: Option<&RawIdentify>,
    method: Option<&RawMethod>,
    units: &Units,
    joint_sigma: &[f64],
    path: &Path,
) -> Result<Options> {
    let loc = |field: &str| Location::file(path).field(field);
    let selection = match identify.and_then(|i| i.parameters.as_ref()) {
        None => Selection::Auto,
        Some(RawSelection::Word(w)) if w == "auto" => Selection::Auto,
        Some(RawSelection::Word(w)) if w == "offsets" => Selection::Offsets,
        Some(RawSelection::Word(w)) => {
            return Err(Error::input(
                loc("identify.parameters"),
                format!("`{w}` is not \"auto\", \"offsets\" or a list of parameter names"),
            ))
        }
        Some(RawSelection::List(l)) => Selection::List(l.clone()),
    };
    let mut o = Options {
        selection,
        extra: extra(identify),
        fixed: identify.map(|i| i.fixed.clone()).unwrap_or_default(),
        ..Options::default()
    };
    let optional =
        |v: Option<f64>, field: &str, scale: f64| -> Result<Option<f64>> { v.map(|v| Ok(positive(path, field, v)? * scale)).transpose() };
    if let Some(t) = optional(identify.and_then(|i| i.rank_tolerance), "identify.rank_tolerance", 1.0)? {
        o.rank_tolerance = t;
    }
    o.max_std = PerQuantity {
        length: optional(identify.and_then(|i| i.max_std_length), "identify.max_std_length", units.length)?
            .unwrap_or(DEFAULT_MAX_STD.length),
        angle: optional(identify.and_then(|i| i.max_std_angle), "identify.max_std_angle", units.angle)?.unwrap_or(DEFAULT_MAX_STD.angle),
        ratio: DEFAULT_MAX_STD.ratio,
    };
    o.prior_length = optional(identify.and_then(|i| i.prior_length), "identify.prior_length", units.length)?;
    o.prior_angle = optional(identify.and_then(|i| i.prior_angle), "identify.prior_angle", units.angle)?;
    o.guards = identify.and_then(|i| i.guards).unwrap_or(true);
    if let Some(name) = method.and_then(|m| m.estimator.as_deref()) {
        o.estimator = registry::find(name).ok_or_else(|| {
            let names: Vec<String> = registry::all().iter().map(|e| format!("\"{}\"", e.name())).collect();
            Error::input(
                loc("method.estimator"),
                format!("unknown estimator `{name}` (expected {})", names.join(" or ")),
            )
        })?;
    }
    o.estimator
        .requirements(joint_sigma)
        .map_err(|why| Error::input(loc("method.estimator"), why))?;
    o.scale_covariance = match method.and_then(|m| m.covariance.as_deref()) {
        None | Some("a-posteriori") => true,
        Some("a-priori") => false,
        Some(other) => {
            return Err(Error::input(
                loc("method.covariance"),
                format!("unknown covariance `{other}` (expected \"a-posteriori\" or \"a-priori\")"),
            ))
        }
    };
    if let Some(n) = method.and_then(|m| m.max_iterations) {
        o.max_iterations = n;
    }
    if let Some(name) = method.and_then(|m| m.loss.as_deref()) {
        o.loss.loss = Loss::from_name(name).ok_or_else(|| {
            Error::input(
                loc("method.loss"),
                format!("unknown loss `{name}` (expected \"linear\", \"huber\" or \"cauchy\")"),
            )
        })?;
    }
    if let Some(k) = method.and_then(|m| m.loss_scale) {
        o.loss.scale = positive(path, "method.loss_scale", k)?;
    }
    if o.loss.loss != Loss::Linear && !o.estimator.refines() {
        return Err(Error::input(
            loc("method.loss"),
            format!(
                "a robust loss needs a least-squares estimator; `{}` derives its answer in closed form (use \"lm\", \"weighted\" or \"cpa+lm\")",
                o.estimator.name()
            ),
        ));
    }
    o.refit = method.and_then(|m| m.refit).unwrap_or(false);
    if o.refit && !o.estimator.refines() {
        return Err(Error::input(
            loc("method.refit"),
            format!(
                "a refit needs a least-squares estimator; `{}` derives its answer in closed form (use \"cpa+lm\" to refine it)",
                o.estimator.name()
            ),
        ));
    }
    Ok(o)
}
