//! `aco`: the ant colony optimisation of seed 002 (Wang et al. 2024), section 4.2,
//! equations 11-13, as a derivative-free estimator of the free parameters.
//!
//! - Objective (equation 11): fit = sum over the poses of the Euclidean position error
//!   |p(q_i, phi) - p_i| (m), not a sum of squares.
//! - Search box: each free parameter within a half-width of its start value (the nominal,
//!   or the registered base): `bounds.dl` for lengths, `bounds.dth` for angles,
//!   `bounds.ratio` for dimensionless parameters (gains, unit-vector components), so that
//!   the planar arm's names generalise to any model by the parameter's unit.
//! - Ants: J points x_j drawn uniformly in the box, each with pheromone tau_j = fit(x_j).
//! - State transition probability (equation 12): p_j = (tau_j - min_k tau_k) / tau_j.
//!   An ant with p_j < p0 is one of the better ones and searches locally,
//!   x_j + lambda w (2u - 1) with lambda = 1/t at iteration t; the others search
//!   globally, x_j + w (2u - 1); a move is clipped to the box and kept only if it lowers
//!   the ant's fit (the MATLAB formulation of the continuous ant colony the paper cites).
//! - Pheromone (equation 13): tau_j(t + 1) = (1 - rho) tau_j(t) + fit(x_j).
//!
//! Every random draw of ant j at iteration t comes from its own ChaCha8 stream seeded by
//! (seed, t, j), so the answer is the same for any number of threads; the ants of an
//! iteration run in parallel (rayon). The objective is evaluated in closed form where the
//! model provides it ([`crate::model::Kinematics::distance_sum`]: the planar arm, with the
//! readings' sines and cosines precomputed), else through the model's workspace. The
//! history is the best fit and the best parameters after each iteration. The standard
//! errors the pipeline reports for `aco` are the Gauss-Newton covariance at the ant
//! colony's estimate (the data factor of [`Report::at`]).

use nalgebra::DVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::{Estimator, Input, Report, Run, Trace};
use crate::campaign::PoseRecord;
use crate::loops::Loops;
use crate::model::{DistanceSum, Kinematics, MeasuredPoint};
use crate::params::{Layout, PerQuantity};
use crate::problem::CalibrationProblem;

/// Options of `estimator = "aco"` (`[method]` keys of the same names).
#[derive(Debug, Clone, PartialEq)]
pub struct AcoOptions {
    /// Colony size J (`ants`, the paper's 10,000).
    pub ants: usize,
    /// Iterations T (`iterations`, the paper's 1,000).
    pub iterations: usize,
    /// Pheromone evaporation rho (`rho`, 0.9).
    pub rho: f64,
    /// Transfer probability constant p0 (`p0`, 0.15).
    pub p0: f64,
    /// Seed of every draw (`seed`).
    pub seed: u64,
    /// Half-widths of the search box by quantity (`bounds = { dl, dth, ratio }`: 5 mm,
    /// 0.05 rad, 0.01; compliances 1e-4 rad per N m).
    pub bounds: PerQuantity,
}

impl Default for AcoOptions {
    fn default() -> Self {
        AcoOptions {
            ants: 10_000,
            iterations: 1_000,
            rho: 0.9,
            p0: 0.15,
            seed: 1,
            bounds: PerQuantity {
                length: 0.005,
                angle: 0.05,
                ratio: 0.01,
                compliance: 1e-4,
            },
        }
    }
}

/// The sum of Euclidean position errors over `poses` at `phi` (equation 11, m), when every
/// pose's loop measures a tool point (`None` otherwise): the objective `result.json`
/// reports for every estimator.
pub fn objective(model: &dyn Kinematics, loops: &Loops, poses: &[PoseRecord], phi: &[f64]) -> Option<f64> {
    let ws = model.workspace(phi);
    let mut sum = 0.0;
    for p in poses {
        let block = loops.block(p);
        block.kind.measured_point(&p.reading)?;
        let frame = ws.frame_dirs(&p.q, p.dirs, p.tool);
        sum += block.closure.pose_error(phi, &frame, &p.reading, block.tool_length).position;
    }
    Some(sum)
}

/// The objective as a function of the full parameter vector.
enum Fit<'a> {
    /// The model's closed form.
    Closed(Box<dyn DistanceSum + 'a>),
    /// Through the workspace and the loops.
    Generic(&'a CalibrationProblem<'a>),
}

impl Fit<'_> {
    fn of<'a>(problem: &'a CalibrationProblem<'a>) -> Fit<'a> {
        let data: Option<Vec<MeasuredPoint>> = problem
            .poses
            .iter()
            .map(|p| {
                problem
                    .loops
                    .block(p)
                    .kind
                    .measured_point(&p.reading)
                    .map(|m| (p.q.as_slice(), p.tool, m))
            })
            .collect();
        match data.and_then(|d| problem.model.distance_sum(&d)) {
            Some(c) => Fit::Closed(c),
            None => Fit::Generic(problem),
        }
    }
    fn value(&self, phi: &[f64]) -> f64 {
        let v = match self {
            Fit::Closed(c) => c.distance_sum(phi),
            Fit::Generic(p) => objective(p.model, p.loops, p.poses, phi).unwrap_or_else(|| {
                // Loops without tool points: the norm of each pose's raw rows.
                let ws = p.model.workspace(phi);
                p.poses
                    .iter()
                    .map(|r| {
                        let b = p.loops.block(r);
                        b.closure
                            .pose_error(phi, &ws.frame_dirs(&r.q, r.dirs, r.tool), &r.reading, b.tool_length)
                            .position
                    })
                    .sum()
            }),
        };
        if v.is_finite() {
            v
        } else {
            f64::INFINITY
        }
    }
}

/// The random stream of ant `ant` at iteration `iteration`.
fn stream(seed: u64, iteration: usize, ant: usize) -> ChaCha8Rng {
    let mut key = [0u8; 32];
    key[..8].copy_from_slice(&seed.to_le_bytes());
    key[8..16].copy_from_slice(&(iteration as u64).to_le_bytes());
    key[16..24].copy_from_slice(&(ant as u64).to_le_bytes());
    ChaCha8Rng::from_seed(key)
}

/// A text bar of `done` out of `total` for the progress hook.
fn bar(done: usize, total: usize) -> String {
    let w = 20;
    let k = (done * w).checked_div(total).unwrap_or(w);
    format!("[{}{}]", "#".repeat(k), "-".repeat(w - k))
}

/// What one run of the colony found.
#[derive(Debug, Clone)]
pub struct Colony {
    /// Best free values.
    pub best: Vec<f64>,
    /// Its fit (m).
    pub fit: f64,
    /// The fit at the start values (m).
    pub start_fit: f64,
    /// Best fit after each iteration.
    pub history: Vec<f64>,
    /// Best free values after each iteration.
    pub params: Vec<Vec<f64>>,
    /// Objective evaluations.
    pub evaluations: usize,
}

/// Runs the colony (module documentation) on the free parameters of `problem` from its
/// start values (`layout`: the parameters' quantities); `progress` is told each iteration's bar.
pub fn colony(problem: &CalibrationProblem, layout: &Layout, o: &AcoOptions, progress: &(dyn Fn(&str) + Sync)) -> Colony {
    let fit = Fit::of(problem);
    let free = &problem.free;
    let n = free.len();
    let centre: Vec<f64> = free.iter().map(|&k| problem.phi[k]).collect();
    let width: Vec<f64> = free.iter().map(|&k| o.bounds.of(layout.params[k].quantity)).collect();
    let (lo, hi): (Vec<f64>, Vec<f64>) = centre.iter().zip(&width).map(|(c, w)| (c - w, c + w)).unzip();
    let value = |phi: &mut Vec<f64>, x: &[f64]| {
        for (&k, &v) in free.iter().zip(x) {
            phi[k] = v;
        }
        fit.value(phi)
    };
    let start_fit = fit.value(&problem.phi);
    // Ants drawn uniformly in the box (iteration 0's streams).
    let mut ants: Vec<(Vec<f64>, f64)> = (0..o.ants)
        .into_par_iter()
        .map_init(
            || problem.phi.clone(),
            |phi, j| {
                let mut rng = stream(o.seed, 0, j);
                let x: Vec<f64> = (0..n).map(|i| centre[i] + width[i] * (2.0 * rng.random::<f64>() - 1.0)).collect();
                let f = value(phi, &x);
                (x, f)
            },
        )
        .collect();
    let mut tau: Vec<f64> = ants.iter().map(|a| a.1).collect();
    let best_of = |ants: &[(Vec<f64>, f64)]| {
        ants.iter()
            .enumerate()
            .fold((0, f64::INFINITY), |b, (j, a)| if a.1 < b.1 { (j, a.1) } else { b })
    };
    let (j0, f0) = best_of(&ants);
    let (mut best, mut best_fit) = if f0 < start_fit {
        (ants[j0].0.clone(), f0)
    } else {
        (centre.clone(), start_fit)
    };
    let mut history = Vec::with_capacity(o.iterations);
    let mut params = Vec::with_capacity(o.iterations);
    for t in 1..=o.iterations {
        let tau_min = tau.iter().cloned().fold(f64::INFINITY, f64::min);
        let lambda = 1.0 / t as f64;
        ants = ants
            .into_par_iter()
            .zip(tau.par_iter())
            .enumerate()
            .map_init(
                || (problem.phi.clone(), vec![0.0; n]),
                |(phi, cand), (j, ((x, f), &tau_j))| {
                    let mut rng = stream(o.seed, t, j);
                    // Equation 12: the better ants (small p) search locally.
                    let p = if tau_j > 0.0 { (tau_j - tau_min) / tau_j } else { 0.0 };
                    let step = if p < o.p0 { lambda } else { 1.0 };
                    for i in 0..n {
                        let v = x[i] + step * width[i] * (2.0 * rng.random::<f64>() - 1.0);
                        cand[i] = v.clamp(lo[i], hi[i]);
                    }
                    let fc = value(phi, cand);
                    if fc < f {
                        (cand.clone(), fc)
                    } else {
                        (x, f)
                    }
                },
            )
            .collect();
        // Equation 13.
        for (tj, a) in tau.iter_mut().zip(&ants) {
            *tj = (1.0 - o.rho) * *tj + a.1;
        }
        let (jb, fb) = best_of(&ants);
        if fb < best_fit {
            best_fit = fb;
            best = ants[jb].0.clone();
        }
        history.push(best_fit);
        params.push(best.clone());
        progress(&format!(
            "aco {} iteration {t}/{}, best fit {:.4e} m",
            bar(t, o.iterations),
            o.iterations,
            best_fit
        ));
    }
    Colony {
        best,
        fit: best_fit,
        start_fit,
        history,
        params,
        evaluations: o.ants * (o.iterations + 1) + 1,
    }
}

/// The `aco` estimator.
#[derive(Debug)]
pub struct AntColony;

impl Estimator for AntColony {
    fn name(&self) -> &'static str {
        "aco"
    }
    fn uses_derivatives(&self) -> bool {
        false
    }
    fn estimate(&self, input: &Input) -> Report {
        let p = input.problem;
        let o = input.aco;
        let c = colony(p, input.layout, o, input.progress);
        let x = DVector::from_vec(c.best.clone());
        let full = p.full(&x);
        let start_cost = p.residuals_at(&p.phi).norm_squared();
        let r = p.residuals_at(&full);
        let run = Run {
            iterations: o.iterations,
            evaluations: c.evaluations,
            converged: true,
            termination: format!(
                "ant colony: {} iterations of {} ants (fit {:.6e} m -> {:.6e} m)",
                o.iterations, o.ants, c.start_fit, c.fit
            ),
            history: vec![start_cost, r.norm_squared()],
        };
        let mut report = Report::at(p, &x, r, run);
        let at_bound: Vec<String> = p
            .free
            .iter()
            .zip(&c.best)
            .filter(|(&k, &v)| {
                let w = o.bounds.of(input.layout.params[k].quantity);
                (v - p.phi[k]).abs() > w * (1.0 - 1e-6)
            })
            .map(|(&k, _)| input.layout.params[k].name.clone())
            .collect();
        if !at_bound.is_empty() {
            report.warnings.push(format!(
                "aco: {} ended on the edge of the search box (method.bounds): widen the bounds",
                at_bound.join(", ")
            ));
        }
        report.trace = Some(Trace {
            objective: c.history,
            params: c.params,
        });
        report
    }
}
