//! Outlier diagnostics after every fit, whatever the loss (exchange format "Outliers,
//! batches").
//!
//! Each pose's whitened residual r_i (c_i rows, the estimator's weights, any robust weight
//! taken out) gives s_i = |r_i|^2, which for a good pose is sigma^2 chi^2(c_i). The scale
//! sigma is estimated robustly, so that neither the outliers nor a misstated noise decide
//! it: sigma^2 = median_i(s_i / m(c_i)) * rows / (rows - n), m(c) the median of chi^2(c)
//! and the last factor the residuals' loss of freedom to the n fitted parameters; it is
//! floored at 1e-3 (of the stated noise) so that an exact fit's round-off flags nothing.
//! The pose's standardised residual is the normal score of its chi-square tail
//! probability, z_i = -Phi^-1(Q_chi2(c_i)(s_i / sigma^2)), N(0, 1) for a good pose of any
//! c_i (for c_i = 1 a residual of 3 sigmas has z = 2.78).
//!
//! A pose is flagged when z_i > Phi^-1(1 - 0.05 / N) over the N poses (Bonferroni): a clean
//! campaign has a 5 % chance of one false flag, whatever its size. Flag after a robust fit:
//! under plain least squares the outliers' pull spreads onto good poses.

use rayon::prelude::*;
use statrs::distribution::{ChiSquared, ContinuousCDF, Normal};

use crate::campaign::PoseRecord;
use crate::estimate::{robust, Report};
use crate::geometry::fit::median;
use crate::problem::CalibrationProblem;

/// Family-wise probability of a false flag in a clean campaign.
pub const FALSE_FLAG_PROBABILITY: f64 = 0.05;

/// Smallest robust scale (in units of the stated noise) residuals are standardised by.
pub const MIN_SCALE: f64 = 1e-3;

/// A flagged pose, as `result.json`'s `outliers` lists it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Outlier {
    /// The pose's id.
    pub id: String,
    /// Its data row: 1-based, the header excluded (for poses not read from a file, its
    /// position in the campaign, 1-based).
    pub row: usize,
    /// Its standardised residual z (module documentation).
    pub standardized: f64,
}

/// The outlier diagnostics of one fit.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Outliers {
    /// z above which a pose is flagged.
    pub threshold: f64,
    /// The residuals' robust scale, in units of the stated noise.
    pub scale: f64,
    /// Standardised residual of every pose (campaign order; NaN for poses without rows).
    pub standardized: Vec<f64>,
    /// The flagged poses, campaign order.
    pub flagged: Vec<Outlier>,
    /// Their indices in the campaign.
    pub flagged_index: Vec<usize>,
}

/// Median of chi^2(c): the Wilson–Hilferty approximation c (1 - 2 / (9c))^3 refined by
/// Newton steps on the distribution function.
fn chi2_median(c: usize) -> f64 {
    let d = ChiSquared::new(c as f64).expect("positive degrees of freedom");
    let k = c as f64;
    let mut x = k * (1.0 - 2.0 / (9.0 * k)).powi(3);
    for _ in 0..4 {
        let f = d.cdf(x) - 0.5;
        let pdf = statrs::distribution::Continuous::pdf(&d, x);
        if pdf <= 0.0 {
            break;
        }
        x -= f / pdf;
    }
    x
}

/// The normal score of an upper-tail probability of chi^2(c) at t (module documentation);
/// where the tail underflows, the Wilson–Hilferty approximation.
fn normal_score(t: f64, c: usize) -> f64 {
    let k = c as f64;
    let q = ChiSquared::new(k).expect("positive degrees of freedom").sf(t);
    if q > 1e-300 {
        let n = Normal::standard();
        -n.inverse_cdf(q.min(1.0 - 1e-16))
    } else {
        let v = 2.0 / (9.0 * k);
        ((t / k).cbrt() - (1.0 - v)) / v.sqrt()
    }
}

/// The flagging threshold for `n` poses.
pub fn threshold(n: usize) -> f64 {
    -Normal::standard().inverse_cdf(FALSE_FLAG_PROBABILITY / n.max(1) as f64)
}

/// Each pose's squared whitened residual and its rows, robust weights taken out.
pub fn pose_squares(problem: &CalibrationProblem, report: &Report) -> Vec<(f64, usize)> {
    let weights = report.robust.as_ref().map(|r| &r.weights);
    robust::pose_squares(problem, &report.residuals, |i| weights.map_or(1.0, |w| w[i]))
}

/// The outlier diagnostics of the fit `report` of `problem` with `n` free parameters.
pub fn find(problem: &CalibrationProblem, report: &Report, n: usize) -> Outliers {
    let squares = pose_squares(problem, report);
    let rows: usize = squares.iter().map(|s| s.1).sum();
    // chi^2 medians once per row count (a campaign has a few).
    let mut medians: Vec<(usize, f64)> = Vec::new();
    let mut median_of = |c: usize| match medians.iter().find(|m| m.0 == c) {
        Some(m) => m.1,
        None => {
            let m = chi2_median(c);
            medians.push((c, m));
            m
        }
    };
    let with_rows: Vec<f64> = squares.iter().filter(|s| s.1 > 0).map(|&(s, c)| s / median_of(c)).collect();
    if rows <= n || with_rows.is_empty() || !with_rows.iter().all(|v| v.is_finite()) {
        return Outliers {
            standardized: vec![f64::NAN; squares.len()],
            ..Outliers::default()
        };
    }
    let scale2 = (median(with_rows) * rows as f64 / (rows - n) as f64).max(MIN_SCALE * MIN_SCALE);
    let standardized: Vec<f64> = squares
        .par_iter()
        .with_min_len(1024)
        .map(|&(s, c)| if c == 0 { f64::NAN } else { normal_score(s / scale2, c) })
        .collect();
    let counted = squares.iter().filter(|s| s.1 > 0).count();
    let threshold = threshold(counted);
    let flagged_index: Vec<usize> = (0..standardized.len()).filter(|&i| standardized[i] > threshold).collect();
    let flagged = flagged_index
        .iter()
        .map(|&i| outlier(&problem.poses[i], i, standardized[i]))
        .collect();
    Outliers {
        threshold,
        scale: scale2.sqrt(),
        standardized,
        flagged,
        flagged_index,
    }
}

/// The refit without the flagged poses (`[method] refit = true`).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Refit {
    /// The poses left out: those the first fit flagged.
    pub dropped: Vec<Outlier>,
    /// Poses the refit used.
    pub poses: usize,
    /// Poses the refit flags in turn (reported, not dropped again).
    pub flagged_after: Vec<Outlier>,
}

/// The warning that names the flagged poses (none when nothing was flagged).
pub fn describe(o: &Outliers, refit: Option<&Refit>, loss: crate::estimate::robust::Loss) -> Option<String> {
    if o.flagged.is_empty() {
        return None;
    }
    const SHOWN: usize = 10;
    let mut ids: Vec<String> = o
        .flagged
        .iter()
        .take(SHOWN)
        .map(|f| format!("{} (z {:.1})", f.id, f.standardized))
        .collect();
    if o.flagged.len() > SHOWN {
        ids.push(format!("and {} more", o.flagged.len() - SHOWN));
    }
    let mut text = format!(
        "{} pose(s) look like outliers (standardised residual above {:.2}; see `outliers` in result.json): {}",
        o.flagged.len(),
        o.threshold,
        ids.join(", ")
    );
    match refit {
        Some(r) => text += &format!("; the estimates are from a refit without them on {} poses", r.poses),
        None if loss == crate::estimate::robust::Loss::Linear => {
            text += "; they pull the plain least-squares fit: consider `[method] loss = \"huber\"` (or \"cauchy\") and `refit = true`"
        }
        None => text += "; the robust loss down-weighted them (`[method] refit = true` refits without them)",
    }
    Some(text)
}

/// `result.json`'s row of pose `p` (campaign position `i`).
fn outlier(p: &PoseRecord, i: usize, z: f64) -> Outlier {
    Outlier {
        id: p.id.to_string(),
        row: if p.line > 1 { p.line() - 1 } else { i + 1 },
        standardized: z,
    }
}

/// The sum of squares and the rows of the poses not flagged: the a posteriori variance
/// factor of a robust fit comes from them ([`crate::estimate::robust`]).
pub fn inlier_cost(problem: &CalibrationProblem, report: &Report, outliers: &Outliers) -> (f64, usize) {
    pose_squares(problem, report)
        .iter()
        .enumerate()
        .filter(|(i, _)| !outliers.flagged_index.contains(i))
        .fold((0.0, 0), |(s, r), (_, &(si, c))| (s + si, r + c))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chi2_medians_match_tables() {
        // Tabulated medians of chi^2(1), chi^2(3), chi^2(6).
        for (c, m) in [(1, 0.454_936), (3, 2.365_974), (6, 5.348_121)] {
            assert!((chi2_median(c) - m).abs() < 1e-5, "chi2({c}) median {}", chi2_median(c));
        }
    }

    #[test]
    fn normal_scores_are_the_tail_quantiles() {
        // c = 1: |r| = 3 sigmas has two-sided tail 0.0026998, normal score 2.7821.
        assert!((normal_score(9.0, 1) - 2.78215).abs() < 1e-4, "{}", normal_score(9.0, 1));
        // c = 2: chi^2(2) tail is exp(-t/2); t = 2 ln(1/0.001) gives z = 3.0902.
        let t = 2.0 * 1000f64.ln();
        assert!((normal_score(t, 2) - 3.090_232).abs() < 1e-5);
        // Far tails stay finite and increasing.
        assert!(normal_score(1e6, 3) > normal_score(1e4, 3) && normal_score(1e6, 3).is_finite());
        // Bonferroni threshold for 200 poses: Phi^-1(1 - 2.5e-4) = 3.4808.
        assert!((threshold(200) - 3.480_756).abs() < 1e-5);
    }
}
