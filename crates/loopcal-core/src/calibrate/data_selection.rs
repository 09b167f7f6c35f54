//! Stage "identify" by the data (`[identify] selection = "data"`, the default of `auto`):
//! the parameter set is chosen by k-fold cross-validation over poses
//! ([`super::cross_validation`]) among the sets the noise bound would keep for any noise
//! level, so that the answer does not hinge on the stated sigma.
//!
//! The candidates are the sets [`super::select::identify_at`] keeps with the noise bound's
//! limits scaled as if the first block's sigma were each of a fixed grid of levels (0.1 um
//! to 0.1 m, eight per decade, and zero: the rank test alone). The grid is fixed in metres,
//! not relative to the stated sigma, and the cross-validation's scores scale alike when
//! every sigma does, so the same data give the same set whatever sigma the user states.
//! Sets kept only for noise levels below the a posteriori sigma of the largest set's fit
//! (the noise the residuals show, again independent of the stated sigma) are not
//! candidates: they would estimate parameters whose standard error at that noise exceeds
//! the bound.
//!
//! The rule: the largest set whose held-out mean square is within one standard
//! error of the least. Every candidate is scored from one linearisation; the winner is then
//! fitted and the scores linearised about its own fit, until the winner is a set already
//! fitted (at most [`MAX_ROUNDS`] fits); the rule is applied last to the fitted sets' own
//! scores.

use std::cmp::Reverse;
use std::sync::Arc;

use rayon::prelude::*;

use super::cross_validation::{fold_of_each, Linearised, Score};
use super::select::{identify_at, Split, Unidentifiable};
use super::spec::{Options, Selection, SelectionMethod};
use super::{fit_priors, fit_set, held_start, prepare, Reuse, Solved, Spec};
use crate::campaign::PoseRecord;
use crate::error::Result;
use crate::problem::{CalibrationProblem, Folds, Pass};

/// Fits at most this many candidate sets.
pub const MAX_ROUNDS: usize = 4;

/// Noise levels of the candidates' grid (m): zero (the rank test alone), then 10^(e/8) for
/// e = -56 ..= -8.
pub fn noise_grid() -> Vec<f64> {
    std::iter::once(0.0).chain((-56..=-8).map(|e| 10f64.powf(e as f64 / 8.0))).collect()
}

/// Whether the data choose the parameter set: `auto` with `selection = "data"` and an
/// estimator that refines by derivatives.
pub fn applies(opts: &Options) -> bool {
    opts.selection == Selection::Auto
        && opts.selection_method == SelectionMethod::Data
        && opts.estimator.uses_derivatives()
        && opts.estimator.refines()
}

/// One candidate parameter set.
#[derive(Debug, Clone)]
pub struct CandidateSet {
    /// Its free parameters (layout indices).
    pub free: Vec<usize>,
    /// The candidates it leaves out, with the reasons.
    pub unidentifiable: Vec<Unidentifiable>,
    /// The noise levels of the grid (first block's sigma, m) at which the noise bound keeps
    /// exactly this set: lowest and highest.
    pub noise: (f64, f64),
    /// Cross-validated RMS residual (first block's units: the whitened RMS times its
    /// stated sigma), linearised about the chosen fit; `None` when a fold was singular.
    pub score: Option<f64>,
    /// Whether this set was fitted (its score then also came from its own fit).
    pub fitted: bool,
}

/// How the data chose the parameter set (`result.json` `selection`).
#[derive(Debug, Clone)]
pub struct SelectionReport {
    /// Folds of the cross-validation.
    pub folds: usize,
    /// The candidate sets, largest first.
    pub sets: Vec<CandidateSet>,
    /// Index of the chosen set.
    pub chosen: usize,
    /// Size of the set the noise bound keeps at the stated sigma.
    pub stated_size: usize,
}

impl SelectionReport {
    /// The parameters candidate `i` estimates that the next smaller candidate does not.
    pub fn differs_by(&self, i: usize) -> Vec<usize> {
        let next = self.sets.get(i + 1).map_or(&[][..], |n| &n.free[..]);
        self.sets[i].free.iter().cloned().filter(|k| !next.contains(k)).collect()
    }
}

/// The candidates at every noise level of the grid, one entry per distinct set (largest
/// first), the set of the stated noise, and the rank test's pass over the poses at `at`
/// (for the first fit, which starts there).
fn candidate_sets(
    spec: &Spec,
    prepared: &prepare::Prepared,
    poses: &[PoseRecord],
    at: &[f64],
    cand: &[usize],
) -> Result<(Vec<CandidateSet>, Split, Option<Pass>)> {
    let stated_sigma = prepared.loops.blocks[0].noise.sigma;
    let grid = noise_grid();
    // The noise bound's limits scale as 1 / sigma: at level g they are stated / g times
    // the stated ones.
    let scales: Vec<f64> = grid
        .iter()
        .map(|&g| if g == 0.0 { f64::INFINITY } else { stated_sigma / g })
        .chain([1.0])
        .collect();
    let (model, layout, loops) = (&*prepared.model, &prepared.layout, &prepared.loops);
    let (mut all, pass) = identify_at(&spec.options, model, loops, layout, poses, at, cand, &scales)?;
    let stated = all.pop().expect("the stated scale");
    let mut sets: Vec<CandidateSet> = Vec::new();
    for (&g, (free, unidentifiable)) in grid.iter().zip(all) {
        if free.is_empty() {
            continue;
        }
        // Every set keeps the candidates' order, so equal sets are equal vectors.
        match sets.iter_mut().find(|c| c.free == free) {
            Some(c) => c.noise = (c.noise.0.min(g), c.noise.1.max(g)),
            None => sets.push(CandidateSet {
                free,
                unidentifiable,
                noise: (g, g),
                score: None,
                fitted: false,
            }),
        }
    }
    sets.sort_by_key(|c| Reverse(c.free.len()));
    Ok((sets, stated, pass))
}

/// Chooses the parameter set by cross-validation (module docs) and fits it.
#[allow(clippy::too_many_arguments)]
pub(super) fn select_and_fit(
    spec: &Spec,
    prepared: &prepare::Prepared,
    poses: &[PoseRecord],
    judged_at: &[f64],
    cand: &[usize],
    start: &[f64],
    notes: Vec<String>,
) -> Result<Solved> {
    let (mut sets, stated, mut pass) = candidate_sets(spec, prepared, poses, judged_at, cand)?;
    let stated_size = stated.0.len();
    if sets.len() <= 1 {
        // Nothing to choose: every noise level keeps the same set.
        let (free, unidentifiable) = sets.first().map_or(stated, |c| (c.free.clone(), c.unidentifiable.clone()));
        let reuse = Reuse { pass, folds: None };
        let mut solved = fit_set(spec, prepared, poses, start, reuse, free, unidentifiable, notes)?;
        sets.iter_mut().for_each(|c| c.fitted = true);
        solved.selection = (!sets.is_empty()).then_some(SelectionReport {
            folds: 0,
            sets,
            chosen: 0,
            stated_size,
        });
        return Ok(solved);
    }
    let (model, layout, loops) = (&*prepared.model, &prepared.layout, &prepared.loops);
    let mut union: Vec<usize> = Vec::new();
    for c in &sets {
        for &k in &c.free {
            if !union.contains(&k) {
                union.push(k);
            }
        }
    }
    let (of_pose, folds) = fold_of_each(poses);
    let shared_folds = Arc::new(Folds { of_pose, count: folds });
    let held: Vec<Vec<f64>> = sets.iter().map(|c| held_start(spec, layout, start, &c.unidentifiable)).collect();
    let unit = prepared.loops.blocks[0].noise.sigma;
    let mut fits: Vec<Option<(Solved, Vec<Option<Score>>)>> = (0..sets.len()).map(|_| None).collect();
    let mut at = 0;
    let mut admissible = vec![true; sets.len()];
    spec.options.progress.stage(&format!(
        "choosing the parameters by {folds}-fold cross-validation ({} candidate sets)",
        sets.len()
    ));
    for _ in 0..MAX_ROUNDS {
        // Errors propagate: the largest set is fitted first, so too few poses for the
        // rank test's own set is reported as it is without a choice.
        // A set that is the union itself sums the folds in its solve's final pass (the
        // folds' normal equations about its fit, below).
        let reuse = Reuse {
            pass: pass.take(),
            folds: (sets[at].free == union).then(|| Arc::clone(&shared_folds)),
        };
        let mut solved = fit_set(
            spec,
            prepared,
            poses,
            start,
            reuse,
            sets[at].free.clone(),
            sets[at].unidentifiable.clone(),
            notes.clone(),
        )?;
        let mut probe = CalibrationProblem::new(model, loops, poses, solved.report.estimate.clone(), union.clone());
        // A robust fit's poses count with its final weights (an outlier would otherwise
        // decide the folds it falls in).
        probe.robust = solved.report.robust.as_ref().map(|r| r.weights.iter().map(|w| w.sqrt()).collect());
        probe.priors = fit_priors(spec, layout, &union, solved.guarded);
        // (Sums come back only from a fit of the union, asked for them above.)
        let lin = match solved.folds.take() {
            Some(sums) => Linearised::of_sums(&probe, &solved.report.estimate, sums),
            None => Linearised::about(&probe, &solved.report.estimate, &shared_folds.of_pose, folds),
        };
        let scores: Vec<Option<Score>> = sets.par_iter().zip(&held).map(|(c, h)| lin.score(&c.free, h)).collect();
        if fits.iter().all(Option::is_none) {
            // The noise the data show (the largest set's a posteriori sigma, whatever the
            // stated one): a set kept only for noise levels below it is not a candidate.
            let shown = unit * solved.cov.variance_factor.max(0.0).sqrt();
            admissible = sets.iter().map(|c| c.noise.1 >= shown || !shown.is_finite()).collect();
            admissible[0] = admissible[0] || !admissible.iter().any(|&a| a);
        }
        let winner = best(&only(&scores, &admissible)).unwrap_or(at);
        fits[at] = Some((solved, scores));
        if fits[winner].is_some() {
            break;
        }
        at = winner;
    }
    // The best fitted set by the score about its own fit.
    let own: Vec<Option<Score>> = fits.iter().enumerate().map(|(i, f)| f.as_ref().and_then(|(_, s)| s[i])).collect();
    let chosen = best(&only(&own, &admissible)).unwrap_or(0);
    let (mut solved, scores) = fits[chosen].take().expect("fitted");
    // A parameter the noise bound would keep at some level but the data leave out: the
    // reason is the cross-validation's, not the stated noise's.
    for u in solved.unidentifiable.iter_mut().filter(|u| u.for_noise) {
        u.reason = format!(
            "{} is left out by the data-driven selection (`selection = \"data\"`): the candidate sets that estimate it predict the held-out calibration poses worse ({folds}-fold cross-validation), or the noise bound keeps them only for noise below what the residuals show",
            layout.params[u.index].name
        );
    }
    for (i, c) in sets.iter_mut().enumerate() {
        c.score = scores[i].map(|s| s.rms() * unit);
        c.fitted = fits[i].is_some() || i == chosen;
    }
    solved.selection = Some(SelectionReport {
        folds,
        sets,
        chosen,
        stated_size,
    });
    Ok(solved)
}

/// The scores of the admissible sets (the others `None`).
fn only(scores: &[Option<Score>], admissible: &[bool]) -> Vec<Option<Score>> {
    scores.iter().zip(admissible).map(|(s, &a)| s.filter(|_| a)).collect()
}

/// The rule that picks a set from the scores (sets largest first): the largest set whose
/// held-out mean square is within one standard error of the smallest one's. A parameter is
/// left out only where the data show that estimating it makes predictions worse; one the
/// cross-validation cannot tell from zero is kept, as leaving out a real effect biases the
/// parameters that remain (the one-standard-error rule of Hastie, Tibshirani & Friedman,
/// section 7.10, turned towards the larger model).
fn best(scores: &[Option<Score>]) -> Option<usize> {
    let (_, least) = scores
        .iter()
        .enumerate()
        .filter_map(|(i, s)| s.filter(|v| v.mse.is_finite()).map(|v| (i, v)))
        .min_by(|a, b| a.1.mse.total_cmp(&b.1.mse))?;
    // Rounding of noise-free data: a millionth of the noise's square.
    let limit = least.mse + least.se + 1e-6;
    scores.iter().position(|s| s.is_some_and(|v| v.mse <= limit))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_spans_a_tenth_of_a_micrometre_to_a_decimetre_from_zero() {
        let g = noise_grid();
        assert_eq!(g[0], 0.0);
        assert!((g[1] - 1e-7).abs() < 1e-20 && (g.last().unwrap() - 0.1).abs() < 1e-15);
        assert!(g.windows(2).all(|w| w[1] > w[0]));
    }

    fn score(mse: f64, se: f64) -> Option<Score> {
        Some(Score { mse, se })
    }

    #[test]
    fn best_keeps_the_largest_set_within_one_standard_error_of_the_least() {
        // The least is the third (1.0 +- 0.5): the second is within, the first is not.
        assert_eq!(best(&[score(2.0, 0.1), score(1.4, 0.1), score(1.0, 0.5), None]), Some(1));
        assert_eq!(best(&[score(2.0, 0.1), None, score(1.0, 0.1), score(f64::NAN, 0.0)]), Some(2));
        assert_eq!(best(&[None, None]), None);
        assert_eq!(best(&[score(1.0, 0.0), score(1.0, 0.0)]), Some(0));
    }
}
