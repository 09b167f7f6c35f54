//! What a calibration needs, validated and typed: the robot description, the measurement
//! blocks, the initial guesses, the joint-reading noise and the options. `io` builds it
//! from a setup file; code can build it directly.

use std::sync::Arc;

use crate::analysis::identifiability::DEFAULT_TOLERANCE;
use crate::estimate::robust::RobustLoss;
use crate::estimate::{registry, Estimator};
use crate::loops::{LoopKind, Noise};
use crate::model::RobotModel;
use crate::params::PerQuantity;

/// Default bounds of [`Options::max_std`]: 10 mm, 0.01 rad (0.57 degrees), 0.05, and
/// 1e-3 rad per N m.
pub const DEFAULT_MAX_STD: PerQuantity = PerQuantity {
    length: 0.01,
    angle: 0.01,
    ratio: 0.05,
    compliance: 1e-3,
};

/// Which parameters to estimate.
#[derive(Debug, Clone, PartialEq)]
pub enum Selection {
    /// Every geometric candidate; loopcal finds and fixes the unidentifiable ones.
    Auto,
    /// Joint offsets plus base and tools.
    Offsets,
    /// Exactly these names.
    List(Vec<String>),
}

/// How `auto` chooses among the parameter sets the rank test and the noise bound allow
/// (exchange format, `[identify] selection`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SelectionMethod {
    /// From the calibration data alone: k-fold cross-validation over the sets the noise
    /// bound keeps for any noise level ([`super::data_selection`]), so that the answer does
    /// not hinge on the stated sigma.
    #[default]
    Data,
    /// The bound on standard errors from the stated noise.
    NoiseBound,
}

/// One measurement block: a loop kind with its noise (a single-kind campaign has one).
#[derive(Clone)]
pub struct BlockSpec {
    /// Name (the `block` column of a mixed campaign).
    pub name: String,
    /// Kind of loop.
    pub kind: &'static dyn LoopKind,
    /// Its noise.
    pub noise: Noise,
}

impl std::fmt::Debug for BlockSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BlockSpec")
            .field("name", &self.name)
            .field("kind", &self.kind.name())
            .field("noise", &self.noise)
            .finish()
    }
}

/// An observer of a calibration's stages, for progress displays: called with a short
/// description as each stage begins ("identifying", "solving", "covariance", ...) and with
/// the solve's iteration count when it ends. The default observes nothing.
#[derive(Clone, Default)]
pub struct Progress(Option<Arc<Observer>>);

/// What [`Progress`] calls.
type Observer = dyn Fn(&str) + Send + Sync;

impl Progress {
    /// An observer calling `f` with each stage's description.
    pub fn new(f: impl Fn(&str) + Send + Sync + 'static) -> Self {
        Progress(Some(Arc::new(f)))
    }

    /// Tells the observer, if any, that `stage` begins.
    pub fn stage(&self, stage: &str) {
        if let Some(f) = &self.0 {
            f(stage);
        }
    }
}

impl std::fmt::Debug for Progress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(if self.0.is_some() { "Progress(observer)" } else { "Progress(none)" })
    }
}

/// Options of the identification and the solve.
#[derive(Debug, Clone)]
pub struct Options {
    /// Parameter selection.
    pub selection: Selection,
    /// How `auto` chooses its parameter set.
    pub selection_method: SelectionMethod,
    /// Extra (non-geometric) parameters to estimate.
    pub extra: Vec<String>,
    /// Parameters held at their given value (nominal or `[measurement]` guess) whatever the
    /// selection: known values, e.g. a calibrated ball bar's `ballbar.length`, which then
    /// is the loop's length reference.
    pub fixed: Vec<String>,
    /// Relative tolerance of the identifiability test.
    pub rank_tolerance: f64,
    /// Largest standard error a parameter of `auto` may have, from the stated noise, before
    /// it counts as unidentifiable.
    pub max_std: PerQuantity,
    /// Guard for loops without a length reference (scale reference and a priori sigmas).
    pub guards: bool,
    /// A priori sigma of the robot's lengths (m), as pseudo-observations about nominal.
    pub prior_length: Option<f64>,
    /// A priori sigma of the robot's angles (rad).
    pub prior_angle: Option<f64>,
    /// The estimator.
    pub estimator: &'static dyn Estimator,
    /// Iteration limit of the estimator.
    pub max_iterations: usize,
    /// Scale the covariance by the a posteriori variance factor.
    pub scale_covariance: bool,
    /// The loss on each pose's residual (linear: plain least squares).
    pub loss: RobustLoss,
    /// Refit without the poses flagged as outliers (reported, never silent).
    pub refit: bool,
    /// Observer of the stages (none by default).
    pub progress: Progress,
    /// Options of `estimator = "aco"`.
    pub aco: crate::estimate::aco::AcoOptions,
    /// The user's a priori estimates of the parameters (`[priors]`; seed 000, section 5).
    pub priors: super::priors::Priors,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            selection: Selection::Auto,
            selection_method: SelectionMethod::Data,
            extra: Vec::new(),
            fixed: Vec::new(),
            rank_tolerance: DEFAULT_TOLERANCE,
            max_std: DEFAULT_MAX_STD,
            guards: true,
            prior_length: None,
            prior_angle: None,
            estimator: registry::default_estimator(),
            max_iterations: 200,
            scale_covariance: true,
            loss: RobustLoss::default(),
            refit: false,
            progress: Progress::default(),
            aco: crate::estimate::aco::AcoOptions::default(),
            priors: super::priors::Priors::default(),
        }
    }
}

/// Everything [`super::calibrate`] needs besides the data.
#[derive(Debug, Clone)]
pub struct Spec {
    /// The robot (nominal values; base is the given one, or identity when unknown).
    pub robot: Box<dyn RobotModel>,
    /// Whether the instrument's pose (the base frame) was given; otherwise it is
    /// registered from the data where a block measures tool points.
    pub base_known: bool,
    /// The measurement blocks (rows choose theirs by `PoseRecord::block`).
    pub blocks: Vec<BlockSpec>,
    /// Initial guesses of the blocks' own parameters, by full name, SI.
    pub guesses: Vec<(String, f64)>,
    /// Std dev of each joint reading (rad or m), one per joint.
    pub joint_sigma: Vec<f64>,
    /// Joint limits (SI), per joint.
    pub limits: Vec<(f64, f64)>,
    /// Options.
    pub options: Options,
    /// Further noise of the instrument by `[measurement]` key (SI), for kinds that need it
    /// (`sigma_torque`, ...).
    pub instrument_sigmas: Vec<(String, f64)>,
}
