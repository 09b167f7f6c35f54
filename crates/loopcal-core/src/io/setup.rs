//! The setup file (TOML) of exchange format v1: robot, identification, measurement,
//! validation and method. Raw text becomes a validated [`Setup`] in SI units; every error
//! names the file and the line or field at fault.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::error::{Error, Location, Result};
use crate::model::serial::{Convention, DhRow, Frame6, JointType, SerialArm};

/// Units of the setup file and its CSV files (`[units]`); values are multiplied by these
/// scales to get SI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Units {
    /// Metres per file length unit.
    pub length: f64,
    /// Radians per file angle unit.
    pub angle: f64,
    /// Name of the file length unit.
    pub length_name: &'static str,
    /// Name of the file angle unit.
    pub angle_name: &'static str,
}

impl Default for Units {
    fn default() -> Self {
        Units {
            length: 1.0,
            angle: 1.0,
            length_name: "m",
            angle_name: "rad",
        }
    }
}

impl Units {
    /// Scale of a joint reading of `kind` (angle for revolute, length for prismatic).
    pub fn joint(&self, kind: JointType) -> f64 {
        match kind {
            JointType::Revolute => self.angle,
            JointType::Prismatic => self.length,
        }
    }
}

/// Which parameters to estimate.
#[derive(Debug, Clone, PartialEq)]
pub enum Selection {
    /// Every geometric candidate; loopcal finds and fixes the unidentifiable ones.
    Auto,
    /// Joint offsets plus base and tools (URDF robots).
    Offsets,
    /// Exactly these names.
    List(Vec<String>),
}

/// Measurement kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Tool point positions (laser tracker, CMM): 3 equations per pose.
    Position,
    /// Full tool poses (optical tracker): 6 equations per pose.
    Pose,
}

impl Kind {
    /// Equations per pose (the calibration index C of the loop).
    pub fn equations(self) -> usize {
        match self {
            Kind::Position => 3,
            Kind::Pose => 6,
        }
    }
    /// Name in the exchange format.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Position => "position",
            Kind::Pose => "pose",
        }
    }
}

/// `[measurement]`, in SI.
#[derive(Debug, Clone, PartialEq)]
pub struct Measurement {
    /// Kind of measurement.
    pub kind: Kind,
    /// Std dev of each measured coordinate (m).
    pub sigma: f64,
    /// Std dev of each orientation component (rad), pose only.
    pub sigma_angle: f64,
    /// Std dev of each joint reading, one per joint (rad or m).
    pub joint_sigma: Vec<f64>,
    /// Calibration data file (resolved against the setup's folder).
    pub data: PathBuf,
}

/// `[method]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Method {
    /// Estimator name (`lm`).
    pub estimator: String,
    /// Iteration limit of the estimator.
    pub max_iterations: usize,
    /// Scale the covariance by the a posteriori variance factor (default true).
    pub scale_covariance: bool,
}

/// A validated setup.
#[derive(Debug, Clone)]
pub struct Setup {
    /// The setup file.
    pub path: PathBuf,
    /// Units of the files.
    pub units: Units,
    /// Robot name.
    pub name: String,
    /// The arm, in SI (base is the given one, or identity when unknown).
    pub arm: SerialArm,
    /// Whether `[robot.base]` was given (otherwise it is registered from the data).
    pub base_known: bool,
    /// Joint limits (SI) used by `simulate`, per joint.
    pub limits: Vec<(f64, f64)>,
    /// Parameter selection.
    pub selection: Selection,
    /// Extra (non-geometric) parameters to estimate.
    pub extra: Vec<String>,
    /// Relative tolerance of the identifiability test.
    pub rank_tolerance: f64,
    /// The measurement.
    pub measurement: Measurement,
    /// Validation data file, if any.
    pub validation: Option<PathBuf>,
    /// Estimation method.
    pub method: Method,
    /// The file as parsed, for writing `calibrated.toml`.
    pub raw: toml::Table,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSetup {
    units: Option<RawUnits>,
    robot: RawRobot,
    identify: Option<RawIdentify>,
    measurement: RawMeasurement,
    validation: Option<RawValidation>,
    method: Option<RawMethod>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawUnits {
    length: Option<String>,
    angle: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRobot {
    name: Option<String>,
    convention: Option<String>,
    #[serde(default)]
    joints: Vec<RawJoint>,
    base: Option<RawFrame>,
    tool: Option<RawFrame>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawJoint {
    #[serde(rename = "type")]
    kind: String,
    #[serde(default)]
    a: f64,
    #[serde(default)]
    alpha: f64,
    #[serde(default)]
    d: f64,
    #[serde(default)]
    theta: f64,
    #[serde(default)]
    gain: f64,
    limits: Option<[f64; 2]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFrame {
    xyz: Option<[f64; 3]>,
    rpy: Option<[f64; 3]>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum RawSelection {
    Word(String),
    List(Vec<String>),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawIdentify {
    parameters: Option<RawSelection>,
    #[serde(default)]
    extra: Vec<String>,
    rank_tolerance: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMeasurement {
    kind: String,
    sigma: f64,
    sigma_angle: Option<f64>,
    joint_sigma: Option<f64>,
    data: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawValidation {
    data: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMethod {
    estimator: Option<String>,
    max_iterations: Option<usize>,
    covariance: Option<String>,
}

/// 1-based line of byte offset `offset` in `text`.
pub fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].bytes().filter(|&b| b == b'\n').count() + 1
}

/// Converts a toml error into one line naming the file and line.
fn toml_error(path: &Path, text: &str, e: &toml::de::Error) -> Error {
    let mut loc = Location::file(path);
    if let Some(span) = e.span() {
        loc = loc.line(line_of(text, span.start));
    }
    Error::input(loc, e.message().trim().replace('\n', " "))
}

/// Reads a file, naming it when it cannot be read.
pub fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| Error::input(Location::file(path), format!("cannot read file: {e}")))
}

/// Loads and validates a setup file.
pub fn load(path: &Path) -> Result<Setup> {
    let text = read_text(path)?;
    parse(&text, path)
}

fn finite(path: &Path, field: &str, v: f64) -> Result<f64> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(Error::input(Location::file(path).field(field), format!("must be a finite number, got {v}")))
    }
}

fn positive(path: &Path, field: &str, v: f64) -> Result<f64> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(Error::input(Location::file(path).field(field), format!("must be a positive number, got {v}")))
    }
}

/// Parses and validates setup text (`path` is used for messages and relative paths).
pub fn parse(text: &str, path: &Path) -> Result<Setup> {
    let raw_table: toml::Table = toml::from_str(text).map_err(|e| toml_error(path, text, &e))?;
    let raw: RawSetup = toml::from_str(text).map_err(|e| toml_error(path, text, &e))?;
    let dir = path.parent().unwrap_or_else(|| Path::new("."));
    let loc = |field: &str| Location::file(path).field(field);

    let mut units = Units::default();
    if let Some(u) = &raw.units {
        if let Some(l) = &u.length {
            (units.length, units.length_name) = match l.as_str() {
                "m" => (1.0, "m"),
                "mm" => (1e-3, "mm"),
                "cm" => (1e-2, "cm"),
                "um" => (1e-6, "um"),
                other => return Err(Error::input(loc("units.length"), format!("unknown length unit `{other}` (expected m, cm, mm or um)"))),
            };
        }
        if let Some(a) = &u.angle {
            (units.angle, units.angle_name) = match a.as_str() {
                "rad" => (1.0, "rad"),
                "deg" => (std::f64::consts::PI / 180.0, "deg"),
                other => return Err(Error::input(loc("units.angle"), format!("unknown angle unit `{other}` (expected rad or deg)"))),
            };
        }
    }
    let (ls, an) = (units.length, units.angle);

    let convention = match raw.robot.convention.as_deref() {
        Some("dh") => Convention::Dh,
        Some("mdh") => Convention::Mdh,
        Some(other) => return Err(Error::input(loc("robot.convention"), format!("unknown convention `{other}` (expected \"dh\" or \"mdh\")"))),
        None => return Err(Error::input(loc("robot.convention"), "missing: give \"dh\" or \"mdh\"")),
    };
    if raw.robot.joints.is_empty() {
        return Err(Error::input(loc("robot.joints"), "the robot has no joints"));
    }
    let mut joints = Vec::new();
    let mut limits = Vec::new();
    let mut gains = Vec::new();
    for (i, j) in raw.robot.joints.iter().enumerate() {
        let f = |name: &str| format!("robot.joints[{}].{name}", i + 1);
        let joint_type = match j.kind.as_str() {
            "revolute" => JointType::Revolute,
            "prismatic" => JointType::Prismatic,
            other => return Err(Error::input(loc(&f("type")), format!("unknown joint type `{other}` (expected \"revolute\" or \"prismatic\")"))),
        };
        let row = DhRow {
            joint_type,
            a: finite(path, &f("a"), j.a)? * ls,
            alpha: finite(path, &f("alpha"), j.alpha)? * an,
            d: finite(path, &f("d"), j.d)? * ls,
            theta: finite(path, &f("theta"), j.theta)? * an,
            gain: finite(path, &f("gain"), j.gain)?,
        };
        if row.gain != 0.0 {
            gains.push(i);
        }
        let js = units.joint(joint_type);
        let lim = match j.limits {
            Some([lo, hi]) => {
                if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                    return Err(Error::input(loc(&f("limits")), "must be [low, high] with low < high"));
                }
                (lo * js, hi * js)
            }
            None => match joint_type {
                JointType::Revolute => (-std::f64::consts::PI, std::f64::consts::PI),
                JointType::Prismatic => (0.0, 0.3),
            },
        };
        joints.push(row);
        limits.push(lim);
    }
    let frame = |f: &Option<RawFrame>, name: &str| -> Result<Frame6> {
        let mut out = Frame6::default();
        if let Some(f) = f {
            if let Some(xyz) = f.xyz {
                for (o, x) in out.xyz.iter_mut().zip(xyz) {
                    *o = finite(path, &format!("robot.{name}.xyz"), x)? * ls;
                }
            }
            if let Some(rpy) = f.rpy {
                for (o, x) in out.rpy.iter_mut().zip(rpy) {
                    *o = finite(path, &format!("robot.{name}.rpy"), x)? * an;
                }
            }
        }
        Ok(out)
    };
    let base = frame(&raw.robot.base, "base")?;
    let tool = frame(&raw.robot.tool, "tool")?;

    let identify = raw.identify.as_ref();
    let selection = match identify.and_then(|i| i.parameters.as_ref()) {
        None => Selection::Auto,
        Some(RawSelection::Word(w)) if w == "auto" => Selection::Auto,
        Some(RawSelection::Word(w)) if w == "offsets" => Selection::Offsets,
        Some(RawSelection::Word(w)) => return Err(Error::input(loc("identify.parameters"), format!("`{w}` is not \"auto\", \"offsets\" or a list of parameter names"))),
        Some(RawSelection::List(l)) => Selection::List(l.clone()),
    };
    let extra = identify.map(|i| i.extra.clone()).unwrap_or_default();
    for (k, e) in extra.iter().enumerate() {
        let j = e.strip_prefix("gain").and_then(|s| s.parse::<usize>().ok());
        match j {
            Some(j) if j >= 1 && j <= joints.len() => {
                if !gains.contains(&(j - 1)) {
                    gains.push(j - 1);
                }
            }
            _ => return Err(Error::input(loc(&format!("identify.extra[{}]", k + 1)), format!("unknown extra parameter `{e}` (expected gain1 ... gain{})", joints.len()))),
        }
    }
    gains.sort_unstable();
    let rank_tolerance = match identify.and_then(|i| i.rank_tolerance) {
        Some(t) => positive(path, "identify.rank_tolerance", t)?,
        None => crate::analysis::identifiability::DEFAULT_TOLERANCE,
    };

    let m = &raw.measurement;
    let kind = match m.kind.as_str() {
        "position" => Kind::Position,
        "pose" => Kind::Pose,
        other => return Err(Error::input(loc("measurement.kind"), format!("unknown measurement kind `{other}` (expected \"position\" or \"pose\")"))),
    };
    let sigma = positive(path, "measurement.sigma", m.sigma)? * ls;
    let sigma_angle = match (kind, m.sigma_angle) {
        (_, Some(s)) => positive(path, "measurement.sigma_angle", s)? * an,
        (Kind::Pose, None) => return Err(Error::input(loc("measurement.sigma_angle"), "missing: a pose measurement needs the std dev of its orientation")),
        (Kind::Position, None) => 0.0,
    };
    let js = m.joint_sigma.unwrap_or(0.0);
    if !(js.is_finite() && js >= 0.0) {
        return Err(Error::input(loc("measurement.joint_sigma"), format!("must be a non-negative number, got {js}")));
    }
    let joint_sigma = joints.iter().map(|j| js * units.joint(j.joint_type)).collect();
    let measurement = Measurement {
        kind,
        sigma,
        sigma_angle,
        joint_sigma,
        data: dir.join(&m.data),
    };
    let validation = raw.validation.as_ref().map(|v| dir.join(&v.data));
    let rm = raw.method.as_ref();
    let estimator = rm.and_then(|m| m.estimator.clone()).unwrap_or_else(|| "lm".into());
    if estimator != "lm" {
        return Err(Error::input(loc("method.estimator"), format!("unknown estimator `{estimator}` (expected \"lm\")")));
    }
    let scale_covariance = match rm.and_then(|m| m.covariance.as_deref()) {
        None | Some("a-posteriori") => true,
        Some("a-priori") => false,
        Some(o) => return Err(Error::input(loc("method.covariance"), format!("unknown covariance `{o}` (expected \"a-posteriori\" or \"a-priori\")"))),
    };
    let method = Method {
        estimator,
        max_iterations: rm.and_then(|m| m.max_iterations).unwrap_or(200),
        scale_covariance,
    };
    Ok(Setup {
        path: path.to_path_buf(),
        units,
        name: raw.robot.name.clone().unwrap_or_else(|| "robot".into()),
        arm: SerialArm {
            convention,
            joints,
            base,
            tools: vec![tool],
            gains,
        },
        base_known: raw.robot.base.is_some(),
        limits,
        selection,
        extra,
        rank_tolerance,
        measurement,
        validation,
        method,
        raw: raw_table,
    })
}
