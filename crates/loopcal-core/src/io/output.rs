//! Outputs of exchange format v1: `result.json` and `calibrated.toml`.

use std::path::Path;

use serde::Serialize;

use super::setup::Setup;
use super::toml_errors::read_text;
use crate::analysis::stats::ErrorStats;
use crate::calibrate::{Outcome, Status};
use crate::error::{Error, Location, Result};
use crate::model::serial::SerialArm;
use crate::model::termed_arm::TermedArm;
use crate::model::termed_urdf::TermedUrdfArm;
use crate::model::urdf_arm::UrdfArm;
use crate::model::{Frame6, JointType, RobotModel};
use crate::params::Group;

/// One parameter row of `result.json`.
#[derive(Debug, Clone, Serialize)]
pub struct ParameterRow {
    /// Name.
    pub name: String,
    /// Nominal (start) value, SI.
    pub nominal: f64,
    /// Estimate, SI.
    pub estimate: f64,
    /// 1-sigma standard error (0 when fixed).
    pub std: f64,
    /// `identified` or `fixed`.
    pub status: &'static str,
    /// `m`, `rad` or `1` (extension).
    pub unit: &'static str,
}

/// An unidentifiable parameter and why (extension).
#[derive(Debug, Clone, Serialize)]
pub struct UnidentifiableRow {
    /// Name.
    pub name: String,
    /// Why, e.g. "d1 = +1.0000 base.z".
    pub reason: String,
}

/// `observability` of `result.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Observability {
    /// Rank of the column-scaled identification Jacobian of the free parameters.
    pub rank: usize,
    /// Its condition number.
    pub condition_number: f64,
    /// Its singular values, largest first (extension).
    pub singular_values: Vec<f64>,
    /// Observability index O1 of Borm & Menq (extension).
    pub o1: f64,
    /// O3, the minimum singular value (Planning).
    pub o3: f64,
    /// O4, the noise amplification index (Planning).
    pub o4: f64,
    /// O5, the inverse condition number (Planning).
    pub o5: f64,
    /// D-optimality det(J^T J)^(1/n) (Planning).
    pub d_optimality: f64,
}

/// Error summary of one data set.
#[derive(Debug, Clone, Serialize)]
pub struct ErrorSummary {
    /// Number of poses.
    pub poses: usize,
    /// RMS error of the nominal model (base registered when unknown), m.
    pub rms_before: f64,
    /// RMS error of the calibrated model, m.
    pub rms_after: f64,
    /// Largest error of the nominal model, m (extension).
    pub max_before: f64,
    /// Largest error of the calibrated model, m.
    pub max_after: f64,
    /// RMS orientation error before (pose only), rad.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rms_angle_before: Option<f64>,
    /// RMS orientation error after (pose only), rad.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rms_angle_after: Option<f64>,
    /// The RMS after calibration that the covariance predicts (validation only, extension).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub predicted_rms_after: Option<f64>,
}

impl ErrorSummary {
    fn new(before: &ErrorStats, after: &ErrorStats) -> Self {
        ErrorSummary {
            poses: before.positions.len(),
            rms_before: before.rms,
            rms_after: after.rms,
            max_before: before.max,
            max_after: after.max,
            rms_angle_before: before.rms_angle,
            rms_angle_after: after.rms_angle,
            predicted_rms_after: None,
        }
    }
}

/// Equations per pose (extension of `result.json`).
#[derive(Debug, Clone, Serialize)]
pub struct EquationsPerPose {
    /// The calibration index C = S - M of the loop (seed 000, eq. 7).
    pub index: usize,
    /// Independent equations per pose measured from the Jacobian rank of these data.
    pub measured: usize,
    /// The same for every block of a mixed campaign.
    pub blocks: Vec<BlockEquations>,
}

/// Equations per pose of one block.
#[derive(Debug, Clone, Serialize)]
pub struct BlockEquations {
    /// Block name.
    pub name: String,
    /// Kind.
    pub kind: String,
    /// Calibration index C.
    pub index: usize,
    /// Measured from the Jacobian rank.
    pub measured: usize,
}

/// The whole `result.json`.
#[derive(Debug, Clone, Serialize)]
pub struct ResultJson {
    /// Whether the estimator reached a minimum.
    pub converged: bool,
    /// Estimator iterations (Jacobian evaluations).
    pub iterations: usize,
    /// Estimator name.
    pub estimator: String,
    /// Why the estimator stopped (extension).
    pub termination: String,
    /// Every parameter.
    pub parameters: Vec<ParameterRow>,
    /// Names of the parameters kept at nominal because the data cannot separate them.
    pub unidentifiable: Vec<String>,
    /// The same with reasons (extension).
    pub unidentifiable_reasons: Vec<UnidentifiableRow>,
    /// Observability at the solution.
    pub observability: Observability,
    /// A posteriori variance factor |r|^2 / (m - n) of the whitened residuals (extension).
    pub variance_factor: f64,
    /// Degrees of freedom m - n (extension).
    pub degrees_of_freedom: usize,
    /// Whether the standard errors are scaled by the variance factor (extension).
    pub std_scaled_by_variance_factor: bool,
    /// Whether the base was registered from the data (extension).
    pub base_registered: bool,
    /// Measurement kind (extension).
    pub kind: String,
    /// Equations per pose: the calibration index C of the loop and the number of
    /// independent loop equations measured from the Jacobian rank (extension).
    pub equations_per_pose: EquationsPerPose,
    /// Whether the data fix the overall scale of lengths (extension).
    pub scale_observable: bool,
    /// Whether the solution is a suspected degenerate exact fit (extension).
    pub degenerate: bool,
    /// Things to look at: degenerate fits, no length reference, index not reached
    /// (extension).
    pub warnings: Vec<String>,
    /// Errors on the calibration data.
    pub calibration: ErrorSummary,
    /// Errors on the validation data.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub validation: Option<ErrorSummary>,
    /// ISO 9283 pose accuracy and repeatability where poses share a `target` (extension):
    /// `calibration` and `validation`.
    #[serde(skip_serializing_if = "Iso::is_empty")]
    pub iso9283: Iso,
    /// The screw axes of a screw-axis method (exchange format "Screw-axis measurement").
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub axes: Vec<crate::estimate::AxisEstimate>,
    /// The measured Jacobians of the Jacobian measurement method.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub jacobians: Vec<crate::estimate::JacobianEstimate>,
    /// What a derived estimator chose or found (extension).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub notes: Vec<String>,
    /// Repeated samples averaged (rows sharing an id), with their scatter (extension).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub repeated_samples: Option<crate::calibrate::samples::RepeatedSamples>,
    /// Registration residuals of the calibration frame's markers (extension).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub marker_frames: Option<crate::campaign::MarkerFit>,
    /// The calibration poses whose standardised residual exceeds `outlier_threshold`
    /// ([`crate::calibrate::outliers`]), flagged whatever the loss.
    pub outliers: Vec<crate::calibrate::outliers::Outlier>,
    /// The standardised residual above which a pose is flagged (extension).
    pub outlier_threshold: f64,
    /// The residuals' robust scale in units of the stated noise (extension).
    pub residual_scale: f64,
    /// The loss the fit on every calibration pose used (before any refit) and its scale
    /// (extension).
    pub loss: LossRow,
    /// The refit without the flagged poses, when one was made (extension).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refit: Option<crate::calibrate::outliers::Refit>,
    /// The sum of Euclidean position errors over the calibration poses at the estimate (m),
    /// for every estimator on campaigns that measure tool points (exchange format
    /// "Heavy-load planar arm").
    #[serde(skip_serializing_if = "Option::is_none")]
    pub objective: Option<f64>,
    /// `aco`: the best objective after each iteration (m).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub history: Option<Vec<f64>>,
    /// The user's priors (`[priors]`) on the estimated and the prior-fixed parameters:
    /// mean, sigma, estimate, std and moved_sigmas = (estimate - mean) / sigma (SI).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub priors: Vec<crate::calibrate::priors::PriorRow>,
    /// How `auto` chose its parameter set (exchange format `[identify] selection`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub selection: Option<SelectionJson>,
}

/// The loss of `result.json` (extension).
#[derive(Debug, Clone, Serialize)]
pub struct LossRow {
    /// `linear`, `huber` or `cauchy`.
    pub name: &'static str,
    /// Its scale, in units of the stated noise.
    pub scale: f64,
    /// Reweighting rounds (0 for the linear loss).
    pub rounds: usize,
    /// Poses the loss down-weighted below half weight.
    pub downweighted: usize,
}

/// ISO 9283 figures of the calibration and validation data (extension).
#[derive(Debug, Clone, Serialize)]
pub struct Iso {
    /// Of the calibration data.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub calibration: Option<crate::analysis::iso9283::Iso9283>,
    /// Of the validation data.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub validation: Option<crate::analysis::iso9283::Iso9283>,
}

impl Iso {
    fn is_empty(&self) -> bool {
        self.calibration.is_none() && self.validation.is_none()
    }
}

/// Builds `result.json` from an outcome.
pub fn result_json(o: &Outcome) -> ResultJson {
    let parameters = o
        .layout
        .params
        .iter()
        .enumerate()
        .map(|(k, p)| ParameterRow {
            name: p.name.clone(),
            nominal: p.nominal,
            estimate: o.estimate[k],
            std: o.std[k],
            status: match o.status[k] {
                Status::Identified => "identified",
                Status::Fixed => "fixed",
            },
            unit: p.quantity.unit(),
        })
        .collect();
    ResultJson {
        converged: o.solve.converged,
        iterations: o.solve.iterations,
        estimator: o.estimator.to_string(),
        termination: o.solve.termination.clone(),
        parameters,
        unidentifiable: o.unidentifiable.iter().map(|u| o.layout.params[u.index].name.clone()).collect(),
        unidentifiable_reasons: o
            .unidentifiable
            .iter()
            .map(|u| UnidentifiableRow {
                name: o.layout.params[u.index].name.clone(),
                reason: u.reason.clone(),
            })
            .collect(),
        observability: Observability {
            rank: o.covariance.rank,
            condition_number: o.covariance.condition_number,
            singular_values: o.covariance.singular_values.clone(),
            o1: o.covariance.o1,
            o3: o.covariance.indices.o3,
            o4: o.covariance.indices.o4,
            o5: o.covariance.indices.o5,
            d_optimality: o.covariance.indices.d_optimality,
        },
        variance_factor: o.covariance.variance_factor,
        degrees_of_freedom: o.covariance.dof,
        std_scaled_by_variance_factor: o.covariance_scaled,
        base_registered: o.base_registered,
        kind: o.loops.kind_names(),
        equations_per_pose: EquationsPerPose {
            index: o.equations[0].index,
            measured: o.equations[0].measured,
            blocks: o
                .loops
                .blocks
                .iter()
                .zip(&o.equations)
                .map(|(b, e)| BlockEquations {
                    name: b.name.clone(),
                    kind: b.kind.name().to_string(),
                    index: e.index,
                    measured: e.measured,
                })
                .collect(),
        },
        scale_observable: o.scale_observable,
        degenerate: o.degenerate,
        warnings: o.warnings.clone(),
        calibration: ErrorSummary::new(&o.calibration.0, &o.calibration.1),
        validation: o.validation.as_ref().map(|(b, a)| ErrorSummary {
            predicted_rms_after: o.predicted_validation,
            ..ErrorSummary::new(b, a)
        }),
        iso9283: Iso {
            calibration: o.iso9283.0.clone(),
            validation: o.iso9283.1.clone(),
        },
        axes: o.axes.clone(),
        jacobians: o.jacobians.clone(),
        notes: o.notes.clone(),
        repeated_samples: o.repeated.clone(),
        marker_frames: o.marker_fit.clone(),
        outliers: o.outliers.flagged.clone(),
        outlier_threshold: o.outliers.threshold,
        residual_scale: o.outliers.scale,
        loss: LossRow {
            name: o.robust.as_ref().map_or("linear", |r| r.loss.loss.name()),
            scale: o.robust.as_ref().map_or(0.0, |r| r.loss.scale),
            rounds: o.robust.as_ref().map_or(0, |r| r.rounds),
            downweighted: o.robust.as_ref().map_or(0, |r| r.weights.iter().filter(|&&w| w < 0.5).count()),
        },
        refit: o.refit.clone(),
        objective: o.objective,
        history: o.solve.trace.as_ref().map(|t| t.objective.clone()),
        priors: o.priors.clone(),
        selection: SelectionJson::of(o),
    }
}

/// `result.json` `selection`: the method and, per candidate set, its size and
/// cross-validated score.
#[derive(Debug, Clone, Serialize)]
pub struct SelectionJson {
    /// "data" (cross-validation) or "noise-bound".
    pub method: &'static str,
    /// Folds of the cross-validation ("data").
    #[serde(skip_serializing_if = "Option::is_none")]
    pub folds: Option<usize>,
    /// Number of parameters chosen.
    pub chosen: usize,
    /// Number the noise bound keeps at the stated sigma.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub noise_bound: Option<usize>,
    /// Per candidate set, largest first.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub candidates: Vec<CandidateJson>,
}

/// One candidate set of `selection`.
#[derive(Debug, Clone, Serialize)]
pub struct CandidateJson {
    /// Its number of parameters.
    pub parameters: usize,
    /// Cross-validated RMS residual per equation (the first block's units, m or rad).
    pub score: Option<f64>,
    /// Whether it was fitted (else its score is linearised about the chosen fit).
    pub fitted: bool,
    /// Whether it is the chosen set.
    pub chosen: bool,
    /// The noise levels (m) at which the noise bound keeps this set: lowest, highest.
    pub noise: [f64; 2],
    /// The parameters it estimates that the next smaller set does not.
    pub differs_by: Vec<String>,
}

impl SelectionJson {
    /// For `auto`: how the set was chosen.
    fn of(o: &Outcome) -> Option<Self> {
        if let Some(s) = &o.selection {
            let names = |v: &[usize]| -> Vec<String> { v.iter().map(|&k| o.layout.params[k].name.clone()).collect() };
            let candidates = s
                .sets
                .iter()
                .enumerate()
                .map(|(i, c)| {
                    let diff = s.differs_by(i);
                    CandidateJson {
                        parameters: c.free.len(),
                        score: c.score,
                        fitted: c.fitted,
                        chosen: i == s.chosen,
                        noise: [c.noise.0, c.noise.1],
                        differs_by: names(&diff),
                    }
                })
                .collect();
            return Some(SelectionJson {
                method: "data",
                folds: Some(s.folds),
                chosen: s.sets[s.chosen].free.len(),
                noise_bound: Some(s.stated_size),
                candidates,
            });
        }
        o.selection_method.map(|method| SelectionJson {
            method,
            folds: None,
            chosen: o.free.len(),
            noise_bound: None,
            candidates: Vec::new(),
        })
    }
}

/// Writes `text` to `path`, naming the file on failure.
pub fn write_file(path: &Path, text: &str) -> Result<()> {
    use std::io::Write;
    let fail = |e: std::io::Error| Error::input(Location::file(path), format!("cannot write file: {e}"));
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(fail)?;
    }
    create_afresh(path).and_then(|mut f| f.write_all(text.as_bytes())).map_err(fail)
}

/// Creates the file `path` afresh: a file already there is removed, not truncated. On ext4
/// (its default `auto_da_alloc`), closing a file that was truncated and written again waits
/// for the new data's blocks to be allocated and their write-back started, about a
/// millisecond a file when a run writes over the last one's results; a new file is written
/// back later, as any other. (A symbolic link there is replaced, not followed.)
pub fn create_afresh(path: &Path) -> std::io::Result<std::fs::File> {
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e),
        _ => {}
    }
    std::fs::File::create(path)
}

/// Writes `result.json` into `out`.
pub fn write_result_json(out: &Path, r: &ResultJson) -> Result<()> {
    let text = serde_json::to_string_pretty(r).expect("result serialises");
    write_file(&out.join("result.json"), &(text + "\n"))
}

/// `path` relative to folder `from` where both can be made absolute, else absolute.
pub(crate) fn relative_to(path: &Path, from: &Path) -> String {
    let abs = |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
    let (p, f) = (abs(path), abs(from));
    pathdiff::diff_paths(&p, &f).unwrap_or(p).to_string_lossy().into_owned()
}

fn float_array(v: &[f64]) -> toml::Value {
    toml::Value::Array(v.iter().map(|&x| toml::Value::Float(x)).collect())
}

/// Writes `robot`'s values into the `[robot]` table `rt` in the setup's units (a DH
/// table's rows; a URDF robot refers to `urdf_file`), with its base and tools.
fn write_robot(rt: &mut toml::Table, robot: &dyn RobotModel, urdf_file: Option<String>, ls: f64, an: f64) {
    let frame = |f: &Frame6| {
        let mut tb = toml::Table::new();
        tb.insert("xyz".into(), float_array(&f.xyz.map(|v| v / ls)));
        tb.insert("rpy".into(), float_array(&f.rpy.map(|v| v / an)));
        toml::Value::Table(tb)
    };
    let any = robot.as_any();
    if let Some(t) = any.downcast_ref::<TermedArm>() {
        // The joint terms beside each row's geometry, then the arm itself.
        if let Some(toml::Value::Array(joints)) = rt.get_mut("joints") {
            for ((term, row), j) in t.terms.iter().zip(&t.arm.joints).zip(joints.iter_mut()) {
                if let toml::Value::Table(j) = j {
                    if let Some([s, c]) = term.ecc {
                        j.insert("ecc".into(), float_array(&[s / an, c / an]));
                    }
                    if let Some(k) = term.compliance {
                        j.insert("compliance".into(), toml::Value::Float(k));
                    }
                    if let Some(b) = term.backlash {
                        let unit = if row.joint_type == JointType::Prismatic { ls } else { an };
                        j.insert("backlash".into(), toml::Value::Float(b / unit));
                    }
                }
            }
        }
        return write_robot(rt, &t.arm, urdf_file, ls, an);
    }
    if let Some(t) = any.downcast_ref::<TermedUrdfArm>() {
        // The joint terms by joint name (`[robot.joint_terms.J]`), then the arm itself.
        let mut table = match rt.remove("joint_terms") {
            Some(toml::Value::Table(old)) => old,
            _ => toml::Table::new(),
        };
        for ((term, name), jt) in t.terms.iter().zip(t.arm.joint_names()).zip(t.arm.joint_types()) {
            if !term.any() {
                continue;
            }
            let j = table.entry(name).or_insert_with(|| toml::Value::Table(toml::Table::new()));
            if let toml::Value::Table(j) = j {
                if term.gear_ratio != 1.0 {
                    j.insert("gear_ratio".into(), toml::Value::Float(term.gear_ratio));
                }
                if let Some([s, c]) = term.ecc {
                    j.insert("ecc".into(), float_array(&[s / an, c / an]));
                }
                if let Some(k) = term.compliance {
                    j.insert("compliance".into(), toml::Value::Float(k));
                }
                if let Some(b) = term.backlash {
                    let unit = if jt == JointType::Prismatic { ls } else { an };
                    j.insert("backlash".into(), toml::Value::Float(b / unit));
                }
            }
        }
        rt.insert("joint_terms".into(), toml::Value::Table(table));
        return write_robot(rt, &t.arm, urdf_file, ls, an);
    }
    let (base, tools, ids) = if let Some(arm) = any.downcast_ref::<SerialArm>() {
        if let Some(toml::Value::Array(joints)) = rt.get_mut("joints") {
            for (row, j) in arm.joints.iter().zip(joints.iter_mut()) {
                if let toml::Value::Table(j) = j {
                    j.insert("a".into(), toml::Value::Float(row.a / ls));
                    j.insert("alpha".into(), toml::Value::Float(row.alpha / an));
                    j.insert("d".into(), toml::Value::Float(row.d / ls));
                    j.insert("theta".into(), toml::Value::Float(row.theta / an));
                    if row.gain != 0.0 || j.contains_key("gain") {
                        j.insert("gain".into(), toml::Value::Float(row.gain));
                    }
                }
            }
        }
        (arm.base, &arm.tools, &arm.tool_ids)
    } else if let Some(u) = any.downcast_ref::<UrdfArm>() {
        if let Some(f) = urdf_file {
            rt.insert("urdf".into(), toml::Value::String(f));
        }
        (u.base, &u.tools, &u.tool_ids)
    } else if let Some(p) = any.downcast_ref::<crate::model::planar3::Planar3Arm>() {
        // The errors folded into the nominal lengths and angle offsets.
        let (lengths, offsets) = p.folded();
        rt.insert("lengths".into(), float_array(&lengths.map(|v| v / ls)));
        rt.insert("offsets".into(), float_array(&offsets.map(|v| v / an)));
        rt.insert("base".into(), frame(&p.base));
        return;
    } else {
        return;
    };
    rt.insert("base".into(), frame(&base));
    if tools.len() == 1 {
        rt.insert("tool".into(), frame(&tools[0]));
    } else {
        for (f, k) in tools.iter().zip(ids) {
            rt.insert(format!("tool{k}"), frame(f));
        }
    }
}

/// The setup text with the robot replaced by `robot` (when given: in the setup's units,
/// base and tools written out; a URDF robot refers to `urdf_file`) and the data paths
/// replaced by `data` and `validation`.
pub fn setup_toml(
    setup: &Setup,
    robot: Option<(&dyn RobotModel, Option<String>)>,
    data: String,
    validation: Option<String>,
    header: &str,
) -> String {
    let (ls, an) = (setup.units.length, setup.units.angle);
    let mut t = setup.raw.clone();
    if let (Some((robot, urdf_file)), Some(toml::Value::Table(rt))) = (robot, t.get_mut("robot")) {
        write_robot(rt, robot, urdf_file, ls, an);
    }
    if let Some(toml::Value::Table(m)) = t.get_mut("measurement") {
        m.insert("data".into(), toml::Value::String(data));
    }
    match validation {
        Some(v) => {
            let mut vt = toml::Table::new();
            vt.insert("data".into(), toml::Value::String(v));
            t.insert("validation".into(), toml::Value::Table(vt));
        }
        None => {
            t.remove("validation");
        }
    }
    let body = toml::to_string(&t).expect("toml serialises");
    format!("{header}{body}")
}

/// The setup with robot, base and tool replaced by the estimates, in the setup's units,
/// data paths made relative to `out`, so that it can be fed back in. A URDF robot's
/// calibrated model is `calibrated.urdf` beside it; the blocks' own geometry goes back as
/// start values.
pub fn calibrated_toml(setup: &Setup, o: &Outcome, out: &Path) -> String {
    let header = format!(
        "# Calibrated by loopcal {} from {}.\n# Robot, base and tool hold the estimates; feed this file back to `loopcal calibrate`.\n",
        env!("CARGO_PKG_VERSION"),
        setup.path.display()
    );
    let urdf = setup.urdf.is_some().then(|| "calibrated.urdf".to_string());
    let mut with_guesses = setup.clone();
    if let Some(toml::Value::Table(m)) = with_guesses.raw.get_mut("measurement") {
        for (k, p) in o.layout.params.iter().enumerate() {
            let (Group::Block, Some((prefix, key))) = (p.group, p.name.split_once('.')) else {
                continue;
            };
            let entry = m
                .entry(prefix.to_string())
                .or_insert_with(|| toml::Value::Table(Default::default()));
            if let toml::Value::Table(t) = entry {
                t.insert(key.to_string(), toml::Value::Float(o.estimate[k] / setup.units.scale(p.quantity)));
            }
        }
    }
    let setup = &with_guesses;
    setup_toml(
        setup,
        Some((&*o.robot, urdf)),
        relative_to(&setup.data, out),
        setup.validation.as_ref().map(|v| relative_to(v, out)),
        &header,
    )
}

/// The URDF arm of `robot` (itself, or the arm under its joint terms), if it is one.
pub fn urdf_arm(robot: &dyn RobotModel) -> Option<&UrdfArm> {
    let any = robot.as_any();
    any.downcast_ref::<UrdfArm>()
        .or_else(|| any.downcast_ref::<TermedUrdfArm>().map(|t| &t.arm))
}

/// The calibrated URDF text (corrections and offsets folded into the joint origins;
/// everything else byte for byte), for a URDF robot.
pub fn calibrated_urdf(setup: &Setup, o: &Outcome) -> Result<Option<String>> {
    let (Some(path), Some(u)) = (&setup.urdf, urdf_arm(&*setup.spec.robot)) else {
        return Ok(None);
    };
    let origins = u.calibrated_origins(&o.layout, &o.estimate);
    let source = read_text(path)?;
    super::urdf::write_calibrated(&source, path, &origins).map(Some)
}

/// Writes `calibrated.toml` (and `calibrated.urdf` for a URDF robot) into `out`.
pub fn write_calibrated_toml(setup: &Setup, o: &Outcome, out: &Path) -> Result<()> {
    if let Some(urdf) = calibrated_urdf(setup, o)? {
        write_file(&out.join("calibrated.urdf"), &urdf)?;
    }
    write_file(&out.join("calibrated.toml"), &calibrated_toml(setup, o, out))
}
