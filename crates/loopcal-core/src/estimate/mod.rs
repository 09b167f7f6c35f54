//! Estimators behind one interface: each gets the stacked problem at its start values
//! ([`Input`]) and returns one estimator-neutral [`Report`] (estimates, whitened residuals,
//! the triangular factor of the data rows for the covariance, iterations, termination and
//! history), which the pipeline's covariance and diagnostics stages, the output files and
//! the report read. An estimator is a file of its own found by name through the
//! [`registry`]; [`crate::lm`] is the Levenberg–Marquardt core they build on.
//!
//! - `lm` ([`ols`]): ordinary least squares on the whitened loop residuals;
//! - `weighted` ([`weighted`]): weighted least squares with input noise (seed 000,
//!   section 5): the joint readings' noise enters each pose's covariance;
//! - `implicit-loop` ([`implicit_loop`]): the maximum-likelihood implicit loop method
//!   (seed 000, section 5.2): corrections to every reading estimated with the parameters;
//! - `cpa` and `cpa+lm` ([`cpa`]): circle point analysis (seed 003): screw axes from
//!   single-joint sweeps, then the parameters from the axes.
//!
//! Any of the iterative ones runs under a robust loss ([`robust`]: Huber, Cauchy) by
//! iteratively reweighted least squares around it.
//!
//! An estimator may instead (or first) derive every parameter from the data in closed form
//! ([`Estimator::derive`], the screw-axis methods of seed 003): the pipeline then skips the
//! pre-fit, and either takes the derived values and their covariance as the answer or, when
//! the estimator [`refines`](Estimator::refines), starts its iterative solve from them.

pub mod aco;
pub mod cpa;
pub mod implicit_loop;
pub mod jacobian;
pub mod jacobian_measure;
pub mod ols;
pub mod registry;
pub mod robust;
pub mod sweeps;
pub mod weighted;

use nalgebra::{DMatrix, DVector};

use crate::campaign::PoseRecord;
use crate::error::Result as LoopcalResult;
use crate::lm::{LmOptions, LmReport};
use crate::loops::Loops;
use crate::model::{Kinematics, RobotModel};
use crate::params::Layout;
use crate::problem::CalibrationProblem;

/// What [`Estimator::derive`] gets: the data and the robot's topology.
pub struct DeriveInput<'a> {
    /// The kinematic model (nominal values only choose among equivalent parameter sets).
    pub model: &'a dyn Kinematics,
    /// The robot description (convention, joint types).
    pub robot: &'a dyn RobotModel,
    /// Parameter layout, nominal values included.
    pub layout: &'a Layout,
    /// The loops.
    pub loops: &'a Loops,
    /// The calibration poses.
    pub poses: &'a [PoseRecord],
    /// Std dev of each joint reading (rad or m).
    pub joint_sigma: &'a [f64],
    /// The instrument's further noise by key (SI), e.g. `sigma_torque`.
    pub instrument_sigmas: &'a [(String, f64)],
}

/// A joint's screw axis measured by a screw-axis method, in the measurement frame
/// (exchange format "Screw-axis measurement").
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct AxisEstimate {
    /// Joint number (1-based).
    pub joint: usize,
    /// Unit vector along positive joint motion.
    pub direction: [f64; 3],
    /// The fitted circle's centre (revolute) or the sweep's centroid (prismatic), m.
    pub point: [f64; 3],
    /// Circle radius (m; 0 for prismatic joints).
    pub radius: f64,
    /// RMS distance of the points from the fitted circle or line (m).
    pub rms: f64,
    /// Points fitted.
    pub poses: usize,
    /// 1-sigma uncertainty of the direction (rad).
    pub std_direction: f64,
    /// 1-sigma uncertainty of the point, perpendicular to the axis (m).
    pub std_point: f64,
}

/// A Jacobian measured at one configuration (exchange format "Jacobian measurement").
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct JacobianEstimate {
    /// The configuration's `config` value.
    pub config: i64,
    /// J (6 x n): rows vx, vy, vz, wx, wy, wz.
    pub matrix: Vec<Vec<f64>>,
    /// 1-sigma standard error of each element.
    pub std: Vec<Vec<f64>>,
}

impl Derived {
    /// The same with `values` and `params` moved from layout `from` to layout `to` by name
    /// (parameters `to` adds keep their nominal values).
    pub fn into_layout(self, from: &Layout, to: &Layout) -> Derived {
        let mut values = to.nominal();
        for (k, p) in from.params.iter().enumerate() {
            if let Some(at) = to.index_of(&p.name) {
                values[at] = self.values[k];
            }
        }
        let params = self.params.iter().filter_map(|&k| to.index_of(&from.params[k].name)).collect();
        Derived { values, params, ..self }
    }
}

/// Parameters derived from the data in closed form (module documentation).
#[derive(Debug, Clone)]
pub struct Derived {
    /// Values of every parameter (layout order).
    pub values: Vec<f64>,
    /// The parameters the data determined (layout indices); the others keep their nominal.
    pub params: Vec<usize>,
    /// Covariance of `params` (same order).
    pub covariance: DMatrix<f64>,
    /// The measured screw axes.
    pub axes: Vec<AxisEstimate>,
    /// The measured Jacobians.
    pub jacobians: Vec<JacobianEstimate>,
    /// What the derivation chose or found (conventions, degenerate geometry).
    pub notes: Vec<String>,
}

/// What every estimator gets.
pub struct Input<'a> {
    /// The stacked problem at the start values: free parameters, priors.
    pub problem: &'a CalibrationProblem<'a>,
    /// Std dev of each joint reading (rad or m).
    pub joint_sigma: &'a [f64],
    /// Iteration limit.
    pub max_iterations: usize,
    /// The parameters' names and quantities (layout order).
    pub layout: &'a Layout,
    /// Options of the ant colony ([`aco`]).
    pub aco: &'a aco::AcoOptions,
    /// Told how a long solve goes (the ant colony's iterations), for progress bars.
    pub progress: &'a (dyn Fn(&str) + Sync),
}

/// A derivative-free estimator's convergence history (seed 002, Figures 12 and 16).
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    /// Best objective after each iteration (sum of Euclidean position errors, m).
    pub objective: Vec<f64>,
    /// Best free parameter values after each iteration (the problem's free order).
    pub params: Vec<Vec<f64>>,
}

/// What every estimator returns.
#[derive(Debug, Clone)]
pub struct Report {
    /// Values of all parameters (fixed ones as given).
    pub estimate: Vec<f64>,
    /// Whitened (and weighted) residuals at the estimate: the poses' rows, then the priors'.
    pub residuals: DVector<f64>,
    /// Number of the poses' rows.
    pub data_rows: usize,
    /// Triangular factor R (free x free) of the whitened Jacobian of the poses' rows at the
    /// estimate, with the weights the estimator used: the covariance is built from it.
    pub data_factor: DMatrix<f64>,
    /// Outer iterations (Jacobian evaluations).
    pub iterations: usize,
    /// Residual evaluations.
    pub evaluations: usize,
    /// Whether the estimator reached a minimum.
    pub converged: bool,
    /// Why it stopped.
    pub termination: String,
    /// Objective (sum of squared whitened residuals) at the start and after each step.
    pub history: Vec<f64>,
    /// Things the estimator wants the user to know.
    pub warnings: Vec<String>,
    /// The robust loss's final weights, when a robust loss was used ([`robust`]).
    pub robust: Option<robust::RobustFit>,
    /// Convergence history of a derivative-free estimator (`aco`).
    pub trace: Option<Trace>,
    /// The poses with their readings replaced by the estimated true values (joints and
    /// instrument, SI), for an errors-in-variables estimator (`implicit-loop`).
    pub corrected: Option<Vec<PoseRecord>>,
}

/// How an estimator's run went, for [`Report::at`].
#[derive(Debug, Clone, PartialEq)]
pub struct Run {
    /// Outer iterations.
    pub iterations: usize,
    /// Residual evaluations.
    pub evaluations: usize,
    /// Whether it reached a minimum.
    pub converged: bool,
    /// Why it stopped.
    pub termination: String,
    /// Objective at the start and after each step.
    pub history: Vec<f64>,
}

impl Report {
    /// The report of a solution `x` (free values) of `problem`, whose weights are the ones
    /// the estimator used: `residuals` at `x` (all rows), the data factor evaluated there.
    pub fn at(problem: &CalibrationProblem, x: &DVector<f64>, residuals: DVector<f64>, run: Run) -> Report {
        let estimate = problem.full(x);
        let data_rows = problem.pose_rows();
        let (data_factor, _) = problem.data_factor_at(&estimate, &residuals.rows(0, data_rows).into_owned());
        Report {
            estimate,
            residuals,
            data_rows,
            data_factor,
            iterations: run.iterations,
            evaluations: run.evaluations,
            converged: run.converged,
            termination: run.termination,
            history: run.history,
            warnings: Vec::new(),
            robust: None,
            trace: None,
            corrected: None,
        }
    }

    /// The report at `problem`'s start values, no step taken: what a derived estimator
    /// (whose derived values are the answer) returns if asked to solve.
    pub fn at_start(problem: &CalibrationProblem) -> Report {
        let r = problem.residuals_at(&problem.phi);
        let run = Run {
            iterations: 0,
            evaluations: 1,
            converged: true,
            termination: "start values".into(),
            history: vec![r.norm_squared()],
        };
        Report::at(problem, &problem.start(), r, run)
    }

    /// The report of a Levenberg–Marquardt run on `problem` (see [`Report::at`]).
    pub fn from_lm(problem: &CalibrationProblem, lm: LmReport) -> Report {
        let run = Run {
            iterations: lm.iterations,
            evaluations: lm.evaluations,
            converged: lm.termination.converged(),
            termination: lm.termination.describe().to_string(),
            history: lm.history,
        };
        Report::at(problem, &lm.x, lm.residuals, run)
    }
    /// Sum of squares of the poses' whitened residuals.
    pub fn data_cost(&self) -> f64 {
        self.residuals.rows(0, self.data_rows).norm_squared()
    }
}

/// An estimator (module documentation).
pub trait Estimator: Send + Sync + std::fmt::Debug {
    /// Name in the setup's `[method] estimator`.
    fn name(&self) -> &'static str;
    /// Whether the setup gives what this estimator needs (checked when the setup is read):
    /// why not, otherwise.
    fn requirements(&self, _joint_sigma: &[f64]) -> Result<(), String> {
        Ok(())
    }
    /// Whether the data at the start values suit this estimator (run before
    /// [`Estimator::estimate`]): the error names the pose at fault.
    fn check(&self, _input: &Input) -> LoopcalResult<()> {
        Ok(())
    }
    /// Estimates the free parameters of `input.problem` from its start values.
    fn estimate(&self, input: &Input) -> Report;
    /// Every parameter from the data in closed form, before the rank test (`None`: this
    /// estimator only iterates from the start values).
    fn derive(&self, _input: &DeriveInput) -> LoopcalResult<Option<Derived>> {
        Ok(None)
    }
    /// With derived values: whether [`Estimator::estimate`] refines them (`cpa+lm`) or they
    /// are the answer (`cpa`, `jacobian`).
    fn refines(&self) -> bool {
        true
    }
    /// Whether it steps by the model's derivatives (Gauss-Newton, Levenberg–Marquardt):
    /// such an estimator gets a start lifted off a singular point of the parametrisation
    /// ([`crate::model::Kinematics::lift_start`]); a derivative-free one (`aco`) starts from
    /// the nominal, as its paper does.
    fn uses_derivatives(&self) -> bool {
        true
    }
    /// Whether its data are sweeps of one joint at a time (circle point analysis): the
    /// simulator then sweeps each joint alone.
    fn sweeps(&self) -> bool {
        false
    }
}

/// Levenberg–Marquardt options of a full solve.
pub fn solve_options(max_iterations: usize) -> LmOptions {
    LmOptions {
        max_iterations,
        ftol: 1e-12,
        xtol: 1e-10,
        ..LmOptions::default()
    }
}
