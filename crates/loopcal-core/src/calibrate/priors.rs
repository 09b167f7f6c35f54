//! The user's a priori estimates of the parameters (`[priors]`): the deviation of the
//! parameters from their a priori estimates is part of the implicit loop method's objective
//! (seed 000, section 5), here as pseudo-observations (phi_k - mean) / sigma below the
//! poses' rows of every least-squares estimator. A prior per class (every robot length,
//! angle or ratio, about its nominal) and per parameter (mean, default nominal, and sigma);
//! a per-parameter prior replaces its class prior, and a user prior on a parameter replaces
//! the guard's ([`super::guards`]). Sigma zero holds the parameter at its mean (a fixed
//! parameter). A prior makes a parameter identifiable ([`super::select::identify`]): with
//! no information from the data its estimate stays at the mean and its standard error is
//! the prior sigma.

use serde::Serialize;

use crate::error::{Error, Location, Result, Source};
use crate::params::{Group, Layout, Quantity};
use crate::problem::Prior;

/// A prior on one named parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct ParameterPrior {
    /// Parameter name (as in `result.json`).
    pub name: String,
    /// A priori value (SI); `None`: the parameter's nominal (start) value.
    pub mean: Option<f64>,
    /// A priori standard deviation (SI); zero holds the parameter at its mean.
    pub sigma: f64,
}

/// The `[priors]` of a setup (SI). Empty by default.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Priors {
    /// Sigma of every robot length parameter about its nominal (m).
    pub sigma_length: Option<f64>,
    /// Sigma of every robot angle parameter about its nominal (rad).
    pub sigma_angle: Option<f64>,
    /// Sigma of every robot ratio parameter (joint gains) about its nominal.
    pub sigma_ratio: Option<f64>,
    /// Per-parameter priors (replace the class sigmas).
    pub parameters: Vec<ParameterPrior>,
}

impl Priors {
    /// Whether there is no prior at all.
    pub fn is_empty(&self) -> bool {
        self.sigma_length.is_none() && self.sigma_angle.is_none() && self.sigma_ratio.is_none() && self.parameters.is_empty()
    }

    /// The class sigma of a quantity.
    fn class(&self, q: Quantity) -> Option<f64> {
        match q {
            Quantity::Length => self.sigma_length,
            Quantity::Angle => self.sigma_angle,
            Quantity::Ratio => self.sigma_ratio,
            // No class sigma: a compliance takes a per-parameter prior only.
            Quantity::Compliance | Quantity::LinearCompliance => None,
        }
    }

    /// The prior of parameter `k` of `layout`, if any: its own, else its class's (robot
    /// joints, tools and non-geometric terms only; the base and the blocks' own geometry
    /// take per-parameter priors only).
    pub fn of(&self, layout: &Layout, k: usize) -> Option<Prior> {
        let p = &layout.params[k];
        if let Some(own) = self.parameters.iter().find(|q| q.name == p.name) {
            return Some(Prior {
                index: k,
                centre: own.mean.unwrap_or(p.nominal),
                sigma: own.sigma,
            });
        }
        let robot = matches!(p.group, Group::Joint(_) | Group::Tool(_) | Group::Extra);
        robot.then(|| self.class(p.quantity)).flatten().map(|sigma| Prior {
            index: k,
            centre: p.nominal,
            sigma,
        })
    }

    /// The priors with a positive sigma on the parameters `among` (pseudo-observations).
    pub fn soft(&self, layout: &Layout, among: &[usize]) -> Vec<Prior> {
        among.iter().filter_map(|&k| self.of(layout, k)).filter(|p| p.sigma > 0.0).collect()
    }

    /// The parameters a zero sigma holds fixed, with their means.
    pub fn fixed(&self, layout: &Layout) -> Vec<Prior> {
        (0..layout.len())
            .filter_map(|k| self.of(layout, k))
            .filter(|p| p.sigma == 0.0)
            .collect()
    }

    /// Checks that every per-parameter prior names a parameter of `layout`.
    pub fn check_names(&self, layout: &Layout) -> Result<()> {
        match self.parameters.iter().find(|p| layout.index_of(&p.name).is_none()) {
            Some(p) => Err(Error::input(
                Location::of(Source::Setup).field(format!("priors.parameters.{}", p.name)),
                format!("a prior on unknown parameter `{}` (known: {})", p.name, layout.names().join(", ")),
            )),
            None => Ok(()),
        }
    }
}

/// The guard's priors with the user's soft priors `user`: a user prior on a parameter
/// replaces its guard prior.
pub fn combine(guard: Vec<Prior>, user: &[Prior]) -> Vec<Prior> {
    let mut out: Vec<Prior> = guard.into_iter().filter(|g| user.iter().all(|u| u.index != g.index)).collect();
    out.extend_from_slice(user);
    out
}

/// A prior and how the estimate moved against it (`result.json` `priors`, the report's
/// "Priors" table).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PriorRow {
    /// Parameter name.
    pub name: String,
    /// A priori value (SI).
    pub mean: f64,
    /// A priori standard deviation (SI; 0: held fixed at the mean).
    pub sigma: f64,
    /// Estimate (SI).
    pub estimate: f64,
    /// A posteriori standard error (0 when fixed or not estimated).
    pub std: f64,
    /// (estimate - mean) / sigma (0 for a fixed parameter).
    pub moved_sigmas: f64,
    /// Whether the posterior std exceeds 0.9 of the prior sigma: the parameter is
    /// determined by the prior, not by the data.
    pub prior_dominated: bool,
    /// `m`, `rad` or `1`.
    pub unit: &'static str,
}

/// Share of the prior sigma above which a posterior std means "determined by the prior".
pub const PRIOR_DOMINATED: f64 = 0.9;

/// The rows of the user's priors on the estimated parameters `free` and on those a zero
/// sigma fixed.
pub fn rows(priors: &Priors, layout: &Layout, free: &[usize], estimate: &[f64], std: &[f64]) -> Vec<PriorRow> {
    let soft = priors.soft(layout, free);
    soft.iter()
        .chain(priors.fixed(layout).iter())
        .map(|p| {
            let k = p.index;
            let moved = if p.sigma > 0.0 { (estimate[k] - p.centre) / p.sigma } else { 0.0 };
            PriorRow {
                name: layout.params[k].name.clone(),
                mean: p.centre,
                sigma: p.sigma,
                estimate: estimate[k],
                std: std[k],
                moved_sigmas: moved,
                prior_dominated: p.sigma > 0.0 && std[k] > PRIOR_DOMINATED * p.sigma,
                unit: layout.params[k].quantity.unit(),
            }
        })
        .collect()
}

/// The note on the parameters a zero prior sigma holds fixed, if any.
pub fn fixed_note(priors: &Priors, layout: &Layout) -> Option<String> {
    let fixed = priors.fixed(layout);
    (!fixed.is_empty()).then(|| {
        let named: Vec<String> = fixed
            .iter()
            .map(|p| {
                format!(
                    "{} = {:.6e} {}",
                    layout.params[p.index].name,
                    p.centre,
                    layout.params[p.index].quantity.unit()
                )
            })
            .collect();
        format!(
            "a prior sigma of zero fixes a parameter: {} held at the prior mean, not estimated",
            named.join(", ")
        )
    })
}
