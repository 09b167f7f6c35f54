//! Robust losses for every least-squares estimator (exchange format "Outliers, batches"):
//! `[method] loss = "huber" | "cauchy"`, `loss_scale = k` in units of the stated noise.
//!
//! A pose is the unit an outlier spoils (a broken beam, a marker swap), so the loss acts on
//! each pose's whitened residual r_i (c_i rows) through its size per equation,
//! u_i = |r_i| / sqrt(c_i), in sigmas. The objective is sum_i c_i rho(u_i) with
//!
//! - Huber: rho(u) = u^2 for u <= k, 2 k u - k^2 beyond (convex; bounded influence);
//! - Cauchy: rho(u) = k^2 ln(1 + u^2 / k^2) (redescending: gross errors lose all pull);
//! - Distance: rho(u) = 2 k u, so that the objective is proportional to the sum of the
//!   poses' residual norms: for position data with one sigma, the sum of Euclidean position
//!   errors of seed 002 (equation 11), minimised by IRLS with weights k / u_i ∝ 1 / |e_i|.
//!
//! It is minimised by iteratively reweighted least squares around the chosen estimator:
//! each round multiplies pose i's rows by sqrt(w_i), w_i = rho'(u_i) / (2 u_i) (Huber
//! min(1, k / u_i), Cauchy 1 / (1 + u_i^2 / k^2)), and lets the estimator solve from the
//! current estimate; at the fixed point J^T W r = 0, the stationarity condition of the
//! robust objective. The non-convex Cauchy loss starts from the Huber solution.
//!
//! The covariance (the pipeline's covariance stage) is (J^T W J)^-1 with the final weights,
//! i.e. the information of the poses the loss kept, and its a posteriori variance factor
//! comes from the poses not flagged as outliers ([`crate::calibrate::outliers`]), so that
//! the outliers neither add information nor inflate the scatter.

use nalgebra::DVector;

use super::{Estimator, Input, Report};
use crate::problem::CalibrationProblem;

/// Most reweighting rounds per loss.
pub const MAX_ROUNDS: usize = 50;

/// Smallest residual (sigmas per equation) the distance loss divides by.
const DISTANCE_FLOOR: f64 = 1e-6;

/// Weights change below which the reweighting has settled.
const SETTLED: f64 = 1e-6;

/// The loss on each pose's residual.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Loss {
    /// Plain least squares.
    Linear,
    /// Huber's loss.
    Huber,
    /// The Cauchy (Lorentzian) loss.
    Cauchy,
    /// The sum of residual norms (seed 002's objective).
    Distance,
}

impl Loss {
    /// Name in `[method] loss`.
    pub fn name(self) -> &'static str {
        match self {
            Loss::Linear => "linear",
            Loss::Huber => "huber",
            Loss::Cauchy => "cauchy",
            Loss::Distance => "distance",
        }
    }

    /// The loss called `name`.
    pub fn from_name(name: &str) -> Option<Loss> {
        [Loss::Linear, Loss::Huber, Loss::Cauchy, Loss::Distance]
            .into_iter()
            .find(|l| l.name() == name)
    }
}

/// A loss and its scale k (in sigmas of the stated noise).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobustLoss {
    /// The loss.
    pub loss: Loss,
    /// Its scale k, in units of the stated noise.
    pub scale: f64,
}

/// Default `loss_scale`: 3 sigmas (a clean pose is hardly ever down-weighted).
pub const DEFAULT_SCALE: f64 = 3.0;

impl Default for RobustLoss {
    fn default() -> Self {
        RobustLoss {
            loss: Loss::Linear,
            scale: DEFAULT_SCALE,
        }
    }
}

impl RobustLoss {
    /// The reweighting weight w(u) = rho'(u) / (2 u) of a pose whose residual is `u` sigmas
    /// per equation (module documentation).
    pub fn weight(&self, u: f64) -> f64 {
        let k = self.scale;
        match self.loss {
            Loss::Linear => 1.0,
            Loss::Huber if u <= k => 1.0,
            Loss::Huber => k / u,
            Loss::Cauchy => 1.0 / (1.0 + (u / k).powi(2)),
            // Floored so that a pose fitted exactly keeps a finite weight.
            Loss::Distance => k / u.max(DISTANCE_FLOOR),
        }
    }

    /// The loss of one pose, c rho(u), for its squared whitened norm `s` over `c` rows.
    pub fn rho(&self, s: f64, c: usize) -> f64 {
        let (k, c) = (self.scale, c.max(1) as f64);
        let u = (s / c).sqrt();
        c * match self.loss {
            Loss::Linear => u * u,
            Loss::Huber if u <= k => u * u,
            Loss::Huber => 2.0 * k * u - k * k,
            Loss::Cauchy => k * k * (u * u / (k * k)).ln_1p(),
            Loss::Distance => 2.0 * k * u,
        }
    }
}

/// The robust weights a fit ended with, for the covariance and the report.
#[derive(Debug, Clone, PartialEq)]
pub struct RobustFit {
    /// The loss.
    pub loss: RobustLoss,
    /// Final weight w_i of each pose (1: full weight).
    pub weights: Vec<f64>,
    /// Reweighting rounds.
    pub rounds: usize,
    /// The robust objective sum_i c_i rho(u_i) at the solution.
    pub objective: f64,
}

/// Each pose's squared whitened residual among `residuals` (the rows of `problem`, as the
/// estimator weighted them) with its robust weight `weight(i)` taken out again, and its
/// number of rows.
pub fn pose_squares(problem: &CalibrationProblem, residuals: &DVector<f64>, weight: impl Fn(usize) -> f64) -> Vec<(f64, usize)> {
    (0..problem.poses.len())
        .map(|i| {
            let rows = problem.rows_of(i);
            let c = rows.len();
            let s = residuals.rows(rows.start, c).norm_squared();
            let w = weight(i);
            (if w > 0.0 { s / w } else { s }, c)
        })
        .collect()
}

/// [`pose_squares`] of a round solved with sqrt-weights `sqrt_w`.
fn round_squares(input: &Input, report: &Report, sqrt_w: Option<&[f64]>) -> Vec<(f64, usize)> {
    pose_squares(input.problem, &report.residuals, |i| sqrt_w.map_or(1.0, |w| w[i] * w[i]))
}

/// Runs `estimator` under `loss` (module documentation): the plain fit first, then
/// reweighting rounds until the weights settle.
pub fn solve(estimator: &dyn Estimator, input: &Input, loss: RobustLoss) -> Report {
    let mut report = estimator.estimate(input);
    if loss.loss == Loss::Linear || !report.converged {
        return report;
    }
    let stages: &[Loss] = match loss.loss {
        Loss::Cauchy => &[Loss::Huber, Loss::Cauchy],
        Loss::Distance => &[Loss::Distance],
        _ => &[Loss::Huber],
    };
    let p = input.problem;
    let mut sqrt_w: Option<Vec<f64>> = None;
    let (mut iterations, mut evaluations, mut history) = (report.iterations, report.evaluations, report.history.clone());
    let mut rounds = 0;
    let mut settled = false;
    for &stage in stages {
        let stage = RobustLoss { loss: stage, ..loss };
        settled = false;
        for _ in 0..MAX_ROUNDS {
            let squares = round_squares(input, &report, sqrt_w.as_deref());
            let next: Vec<f64> = squares
                .iter()
                .map(|&(s, c)| stage.weight((s / c.max(1) as f64).sqrt()).sqrt())
                .collect();
            let change = match &sqrt_w {
                Some(w) => w.iter().zip(&next).map(|(a, b)| (a * a - b * b).abs()).fold(0.0, f64::max),
                None => next.iter().map(|b| (1.0 - b * b).abs()).fold(0.0, f64::max),
            };
            if change < SETTLED {
                settled = true;
                break;
            }
            let mut weighted = p.with(report.estimate.clone(), p.free.clone());
            weighted.robust = Some(next.clone());
            let round = estimator.estimate(&Input {
                problem: &weighted,
                ..*input
            });
            rounds += 1;
            iterations += round.iterations;
            evaluations += round.evaluations;
            history.extend(round.history.iter().skip(1));
            sqrt_w = Some(next);
            report = round;
            if !report.converged {
                break;
            }
        }
    }
    let squares = round_squares(input, &report, sqrt_w.as_deref());
    let weights: Vec<f64> = sqrt_w.map_or_else(|| vec![1.0; squares.len()], |w| w.iter().map(|v| v * v).collect());
    let objective = squares.iter().map(|&(s, c)| loss.rho(s, c)).sum();
    if report.converged && !settled {
        report.warnings.push(format!(
            "the {} loss's weights did not settle in {MAX_ROUNDS} reweighting rounds: the estimate and its standard errors are approximate",
            loss.loss.name()
        ));
    }
    report.iterations = iterations;
    report.evaluations = evaluations;
    report.history = history;
    report.robust = Some(RobustFit {
        loss,
        weights,
        rounds,
        objective,
    });
    report
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The weights are rho'(u) / (2 u), checked by central differences of rho.
    #[test]
    fn weights_are_the_derivative_of_the_loss() {
        for loss in [Loss::Linear, Loss::Huber, Loss::Cauchy, Loss::Distance] {
            let l = RobustLoss { loss, scale: 2.5 };
            for &u in &[0.3, 1.0, 2.4, 2.6, 7.0, 40.0] {
                let c = 3;
                let rho = |u: f64| l.rho(u * u * c as f64, c) / c as f64;
                let h = 1e-6 * u;
                let d = (rho(u + h) - rho(u - h)) / (2.0 * h);
                assert!(
                    (d / (2.0 * u) - l.weight(u)).abs() < 1e-6,
                    "{loss:?} at {u}: {} vs {}",
                    d / (2.0 * u),
                    l.weight(u)
                );
            }
        }
    }

    #[test]
    fn names_round_trip() {
        for loss in [Loss::Linear, Loss::Huber, Loss::Cauchy, Loss::Distance] {
            assert_eq!(Loss::from_name(loss.name()), Some(loss));
        }
        assert_eq!(Loss::from_name("tukey"), None);
    }
}
