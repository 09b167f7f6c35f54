//! The `[identify]` and `[method]` tables: which parameters to estimate and how.

use std::path::Path;

use serde::Deserialize;

use super::{positive, Units};
use crate::calibrate::spec::SelectionMethod;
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
    selection: Option<String>,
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
    ants: Option<i64>,
    iterations: Option<i64>,
    rho: Option<f64>,
    p0: Option<f64>,
    seed: Option<u64>,
    bounds: Option<RawBounds>,
}

/// `[method] bounds` of `aco` (search-box half-widths by unit).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBounds {
    dl: Option<f64>,
    dth: Option<f64>,
    ratio: Option<f64>,
}

/// The `aco` keys of `[method]` (refused for other estimators).
fn aco(method: Option<&RawMethod>, estimator: &str, units: &Units, path: &Path) -> Result<crate::estimate::aco::AcoOptions> {
    let mut o = crate::estimate::aco::AcoOptions::default();
    let Some(m) = method else { return Ok(o) };
    let loc = |field: &str| Location::file(path).field(field);
    let given = [
        ("ants", m.ants.is_some()),
        ("iterations", m.iterations.is_some()),
        ("rho", m.rho.is_some()),
        ("p0", m.p0.is_some()),
        ("seed", m.seed.is_some()),
        ("bounds", m.bounds.is_some()),
    ];
    if estimator != "aco" {
        if let Some((k, _)) = given.iter().find(|g| g.1) {
            return Err(Error::input(
                loc(&format!("method.{k}")),
                format!("`{k}` is an option of estimator = \"aco\" (the estimator is `{estimator}`)"),
            ));
        }
        return Ok(o);
    }
    let count = |v: Option<i64>, field: &str, default: usize| -> Result<usize> {
        match v {
            None => Ok(default),
            Some(n) if n >= 1 => Ok(n as usize),
            Some(n) => Err(Error::input(loc(field), format!("must be a positive whole number, got {n}"))),
        }
    };
    o.ants = count(m.ants, "method.ants", o.ants)?;
    o.iterations = count(m.iterations, "method.iterations", o.iterations)?;
    if let Some(r) = m.rho {
        if !(r > 0.0 && r <= 1.0) {
            return Err(Error::input(
                loc("method.rho"),
                format!("the evaporation rho must be in (0, 1], got {r}"),
            ));
        }
        o.rho = r;
    }
    if let Some(p) = m.p0 {
        if !(0.0..=1.0).contains(&p) {
            return Err(Error::input(
                loc("method.p0"),
                format!("the transfer constant p0 must be in [0, 1], got {p}"),
            ));
        }
        o.p0 = p;
    }
    if let Some(s) = m.seed {
        o.seed = s;
    }
    if let Some(b) = &m.bounds {
        if let Some(v) = b.dl {
            o.bounds.length = positive(path, "method.bounds.dl", v)? * units.length;
        }
        if let Some(v) = b.dth {
            o.bounds.angle = positive(path, "method.bounds.dth", v)? * units.angle;
        }
        if let Some(v) = b.ratio {
            o.bounds.ratio = positive(path, "method.bounds.ratio", v)?;
        }
    }
    Ok(o)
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
        compliance: DEFAULT_MAX_STD.compliance,
    };
    o.prior_length = optional(identify.and_then(|i| i.prior_length), "identify.prior_length", units.length)?;
    o.prior_angle = optional(identify.and_then(|i| i.prior_angle), "identify.prior_angle", units.angle)?;
    o.guards = identify.and_then(|i| i.guards).unwrap_or(true);
    o.selection_method = match identify.and_then(|i| i.selection.as_deref()) {
        None | Some("data") => SelectionMethod::Data,
        Some("noise-bound") => SelectionMethod::NoiseBound,
        Some(other) => {
            return Err(Error::input(
                loc("identify.selection"),
                format!("unknown selection `{other}` (expected \"data\" or \"noise-bound\")"),
            ))
        }
    };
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
                format!("unknown loss `{name}` (expected \"linear\", \"huber\", \"cauchy\" or \"distance\")"),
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
    o.aco = aco(method, o.estimator.name(), units, path)?;
    if !o.estimator.uses_derivatives() && o.loss.loss != Loss::Linear {
        return Err(Error::input(
            loc("method.loss"),
            format!(
                "`{}` minimises its own objective without derivatives (the sum of Euclidean position errors for `aco`): no robust loss around it",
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
