//! The setup file (TOML) of exchange format v1: robot, identification, measurement,
//! validation and method. Raw text becomes a validated [`Setup`] in SI units; every error
//! names the file and the line or field at fault.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::error::{Error, Location, Result};
use crate::model::robot::Robot;
use crate::model::serial::{Convention, DhRow, Frame6, JointType, SerialArm};
use crate::model::urdf_arm::UrdfArm;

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

/// Default bounds of [`Setup::max_std`]: 10 mm, 0.01 rad (0.57 degrees), 0.05.
pub const DEFAULT_MAX_STD: (f64, f64, f64) = (0.01, 0.01, 0.05);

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

/// Measurement kinds: the instrument or passive constraint that closes the loop
/// (seed 000, section 4.1.1), with its calibration index C (equations per pose).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Tool point positions (laser tracker, CMM): C = 3.
    Position,
    /// Full tool poses (optical tracker): C = 6.
    Pose,
    /// Position and the pointing direction of the tool z axis: C = 5.
    Pose5,
    /// Length from an unknown pivot to the tool point (LVDT, wire potentiometer): C = 1.
    Distance,
    /// Fixed unknown length from an unknown pivot (ball bar): C = 1.
    Ballbar,
    /// Tool point on an unknown plane (touch probe): C = 1.
    Plane,
    /// Tool point on an unknown line: C = 2.
    Line,
    /// Tool point at an unknown fixed point: C = 3.
    Point,
    /// Tool z axis along an unknown line (peg in hole): C = 4.
    LineOrientation,
    /// Tool attached to an unsensed passive hinge: C = 5.
    Hinge,
    /// Tool rigidly fixed to an unknown fixture: C = 6.
    Rigid,
    /// Pan and tilt angles from an instrument at the base frame: C = 2.
    Theodolite,
}

impl Kind {
    /// Every kind.
    pub const ALL: [Kind; 12] = [
        Kind::Position,
        Kind::Pose,
        Kind::Pose5,
        Kind::Distance,
        Kind::Ballbar,
        Kind::Plane,
        Kind::Line,
        Kind::Point,
        Kind::LineOrientation,
        Kind::Hinge,
        Kind::Rigid,
        Kind::Theodolite,
    ];
    /// Equations per pose (the calibration index C of the loop).
    pub fn equations(self) -> usize {
        match self {
            Kind::Position | Kind::Point => 3,
            Kind::Pose | Kind::Rigid => 6,
            Kind::Pose5 | Kind::Hinge => 5,
            Kind::Distance | Kind::Ballbar | Kind::Plane => 1,
            Kind::Line | Kind::Theodolite => 2,
            Kind::LineOrientation => 4,
        }
    }
    /// Name in the exchange format.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Position => "position",
            Kind::Pose => "pose",
            Kind::Pose5 => "pose5",
            Kind::Distance => "distance",
            Kind::Ballbar => "ballbar",
            Kind::Plane => "plane",
            Kind::Line => "line",
            Kind::Point => "point",
            Kind::LineOrientation => "line-orientation",
            Kind::Hinge => "hinge",
            Kind::Rigid => "rigid",
            Kind::Theodolite => "theodolite",
        }
    }
    /// The kind called `name`.
    pub fn from_name(name: &str) -> Option<Kind> {
        Kind::ALL.into_iter().find(|k| k.name() == name)
    }
    /// Whether the tool's orientation enters the loop (tool roll/pitch/yaw are candidates).
    pub fn uses_orientation(self) -> bool {
        matches!(self, Kind::Pose | Kind::Pose5 | Kind::LineOrientation | Kind::Hinge | Kind::Rigid)
    }
    /// Whether the instrument's pose relative to the robot can be registered from the data
    /// (the kind measures positions in the instrument frame).
    pub fn measures_positions(self) -> bool {
        matches!(self, Kind::Position | Kind::Pose | Kind::Pose5)
    }
    /// Whether the loop carries a length reference; without one, scaling every length of
    /// arm and constraint together leaves every residual zero (seed 000, section 4.1.1).
    pub fn has_length_reference(self) -> bool {
        matches!(self, Kind::Position | Kind::Pose | Kind::Pose5 | Kind::Distance)
    }
    /// Sensed instrument readings per pose (S_J of the end joint, seed 000 eq. 7).
    pub fn readings(self) -> usize {
        match self {
            Kind::Position => 3,
            Kind::Pose => 6,
            Kind::Pose5 => 5,
            Kind::Distance => 1,
            Kind::Theodolite => 2,
            _ => 0,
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
    /// Initial guesses of the block's own parameters, by full name (`pivot.x`), SI.
    pub guesses: Vec<(String, f64)>,
    /// The blocks of a mixed campaign (`[[measurement.blocks]]`, rows assigned by the CSV's
    /// `block` column); empty for a single-kind campaign, whose block is this table itself.
    pub blocks: Vec<BlockSpec>,
}

/// One block of a mixed campaign.
#[derive(Debug, Clone, PartialEq)]
pub struct BlockSpec {
    /// Name used in the CSV's `block` column.
    pub name: String,
    /// Kind of loop.
    pub kind: Kind,
    /// Std dev of each length equation (m).
    pub sigma: f64,
    /// Std dev of each angular equation (rad).
    pub sigma_angle: f64,
}

impl Measurement {
    /// The blocks: the mixed campaign's, or the single block of `[measurement]`.
    pub fn block_specs(&self) -> Vec<BlockSpec> {
        if self.blocks.is_empty() {
            vec![BlockSpec {
                name: self.kind.name().to_string(),
                kind: self.kind,
                sigma: self.sigma,
                sigma_angle: self.sigma_angle,
            }]
        } else {
            self.blocks.clone()
        }
    }
    /// Kinds of all blocks.
    pub fn kinds(&self) -> Vec<Kind> {
        self.block_specs().iter().map(|b| b.kind).collect()
    }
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
    /// The robot, in SI (base is the given one, or identity when unknown).
    pub robot: Robot,
    /// Markers (1-based marker numbers of the CSV) used, one tool point each.
    pub markers: Vec<usize>,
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
    /// Guard for loops without a length reference: hold the longest robot length at
    /// nominal as the scale reference; on by default, `[identify] guards = false` turns it
    /// off.
    pub guards: bool,
    /// Optional a priori sigmas (length m, angle rad) on the robot's geometry
    /// (`[identify] prior_length`, `prior_angle`), as pseudo-observations.
    pub priors: Option<(f64, f64)>,
    /// Largest standard error (length m, angle rad, ratio) a parameter of `auto` may
    /// have, from the stated noise, before it counts as unidentifiable.
    pub max_std: (f64, f64, f64),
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
struct RawRobot {
    name: Option<String>,
    convention: Option<String>,
    #[serde(default)]
    joints: Vec<RawJoint>,
    base: Option<RawFrame>,
    tool: Option<RawFrame>,
    urdf: Option<String>,
    base_link: Option<String>,
    tip_link: Option<String>,
    /// `tool1`, `tool2`, ... (checked by name after parsing).
    #[serde(flatten)]
    other: toml::Table,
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
    max_std_length: Option<f64>,
    guards: Option<bool>,
    prior_length: Option<f64>,
    prior_angle: Option<f64>,
    max_std_angle: Option<f64>,
}

#[derive(Deserialize)]
struct RawMeasurement {
    kind: Option<String>,
    sigma: Option<f64>,
    #[serde(default)]
    blocks: Vec<RawBlock>,
    sigma_angle: Option<f64>,
    joint_sigma: Option<f64>,
    data: String,
    markers: Option<Vec<usize>>,
    /// Initial guesses of the block's own geometry (`pivot.x = ...`), checked by name.
    #[serde(flatten)]
    guesses: toml::Table,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBlock {
    name: String,
    kind: String,
    sigma: f64,
    sigma_angle: Option<f64>,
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

/// 1-based line of the first line of `text` that assigns `key` (`key = ...`).
pub fn key_line(text: &str, key: &str) -> Option<usize> {
    text.lines()
        .position(|l| {
            let t = l.trim_start();
            t.strip_prefix(key).is_some_and(|rest| rest.trim_start().starts_with('='))
        })
        .map(|i| i + 1)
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
///
/// Without `[measurement] markers`, every marker whose columns (`x{k}, y{k}, z{k}`, or
/// plain `x, y, z` for marker 1) the calibration CSV has is used.
pub fn load(path: &Path) -> Result<Setup> {
    let text = read_text(path)?;
    let mut s = parse(&text, path)?;
    if !explicit_markers(&s.raw) {
        if let Ok(data) = std::fs::read_to_string(&s.measurement.data) {
            let header: Vec<String> = data.lines().next().unwrap_or("").split(',').map(|h| h.trim().to_string()).collect();
            let found = markers_in_header(&header);
            if !found.is_empty() && found != s.markers {
                s.markers = found;
                s = with_markers(s, path)?;
            }
        }
    }
    Ok(s)
}

fn explicit_markers(raw: &toml::Table) -> bool {
    raw.get("measurement").and_then(|m| m.get("markers")).is_some()
}

/// Marker numbers whose three coordinate columns are all in `header`.
pub fn markers_in_header(header: &[String]) -> Vec<usize> {
    let has = |c: &str| header.iter().any(|h| h == c);
    let mut out = Vec::new();
    if has("x") && has("y") && has("z") {
        out.push(1);
    }
    for k in 1..=64 {
        if has(&format!("x{k}")) && has(&format!("y{k}")) && has(&format!("z{k}")) && !out.contains(&k) {
            out.push(k);
        }
    }
    out.sort_unstable();
    out
}

/// Re-parses the setup with an explicit marker list (the tools depend on it).
fn with_markers(s: Setup, path: &Path) -> Result<Setup> {
    let mut raw = s.raw.clone();
    if let Some(toml::Value::Table(m)) = raw.get_mut("measurement") {
        m.insert(
            "markers".into(),
            toml::Value::Array(s.markers.iter().map(|&k| toml::Value::Integer(k as i64)).collect()),
        );
    }
    let text = toml::to_string(&raw).map_err(|e| Error::input(Location::file(path), e.to_string()))?;
    let mut out = parse(&text, path)?;
    out.raw = s.raw;
    Ok(out)
}

fn finite(path: &Path, field: &str, v: f64) -> Result<f64> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(Error::input(
            Location::file(path).field(field),
            format!("must be a finite number, got {v}"),
        ))
    }
}

fn positive(path: &Path, field: &str, v: f64) -> Result<f64> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(Error::input(
            Location::file(path).field(field),
            format!("must be a positive number, got {v}"),
        ))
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
                other => {
                    return Err(Error::input(
                        loc("units.length"),
                        format!("unknown length unit `{other}` (expected m, cm, mm or um)"),
                    ))
                }
            };
        }
        if let Some(a) = &u.angle {
            (units.angle, units.angle_name) = match a.as_str() {
                "rad" => (1.0, "rad"),
                "deg" => (std::f64::consts::PI / 180.0, "deg"),
                other => {
                    return Err(Error::input(
                        loc("units.angle"),
                        format!("unknown angle unit `{other}` (expected rad or deg)"),
                    ))
                }
            };
        }
    }
    let (ls, an) = (units.length, units.angle);

    let dir_for_urdf = dir.to_path_buf();
    let markers: Vec<usize> = match &raw.measurement.markers {
        Some(m) if m.is_empty() || m.contains(&0) => {
            return Err(Error::input(
                loc("measurement.markers"),
                "give marker numbers 1, 2, ... (at least one)",
            ))
        }
        Some(m) => m.clone(),
        None => vec![1],
    };
    for key in raw.robot.other.keys() {
        let ok = key
            .strip_prefix("tool")
            .and_then(|k| k.parse::<usize>().ok())
            .is_some_and(|k| k >= 1);
        if !ok {
            return Err(Error::input(
                loc(&format!("robot.{key}")),
                format!("unknown field `{key}` in [robot]"),
            ));
        }
    }
    let urdf_chain = match &raw.robot.urdf {
        Some(u) => {
            if !raw.robot.joints.is_empty() || raw.robot.convention.is_some() {
                return Err(Error::input(
                    loc("robot.urdf"),
                    "give either `urdf` or a DH table (`convention` and `joints`), not both",
                ));
            }
            let base_link = raw
                .robot
                .base_link
                .as_deref()
                .ok_or_else(|| Error::input(loc("robot.base_link"), "missing: a URDF robot needs `base_link`"))?;
            let tip_link = raw
                .robot
                .tip_link
                .as_deref()
                .ok_or_else(|| Error::input(loc("robot.tip_link"), "missing: a URDF robot needs `tip_link`"))?;
            let chain = crate::urdf::load_chain(&dir_for_urdf.join(u), base_link, tip_link)?;
            if chain.num_movable() == 0 {
                return Err(Error::input(
                    loc("robot.tip_link"),
                    "the chain from base_link to tip_link has no movable joint",
                ));
            }
            Some(chain)
        }
        None => None,
    };
    let convention = match (raw.robot.convention.as_deref(), &urdf_chain) {
        (_, Some(_)) => Convention::Dh,
        (Some("dh"), None) => Convention::Dh,
        (Some("mdh"), None) => Convention::Mdh,
        (Some(other), None) => {
            return Err(Error::input(
                loc("robot.convention"),
                format!("unknown convention `{other}` (expected \"dh\" or \"mdh\")"),
            ))
        }
        (None, None) => {
            return Err(Error::input(
                loc("robot.convention"),
                "missing: give \"dh\" or \"mdh\" (or `urdf` with `base_link` and `tip_link`)",
            ))
        }
    };
    if raw.robot.joints.is_empty() && urdf_chain.is_none() {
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
            other => {
                return Err(Error::input(
                    loc(&f("type")),
                    format!("unknown joint type `{other}` (expected \"revolute\" or \"prismatic\")"),
                ))
            }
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
    let mut tools = Vec::new();
    for &k in &markers {
        let own = raw.robot.other.get(&format!("tool{k}"));
        let f = match own {
            Some(v) => {
                let rf: RawFrame = v
                    .clone()
                    .try_into()
                    .map_err(|e: toml::de::Error| Error::input(loc(&format!("robot.tool{k}")), e.message().to_string()))?;
                frame(&Some(rf), &format!("tool{k}"))?
            }
            None => tool,
        };
        tools.push(f);
    }
    if let Some(chain) = &urdf_chain {
        limits = chain
            .movable()
            .map(|j| {
                j.limits.unwrap_or(match j.kind {
                    crate::urdf::UrdfJointKind::Prismatic => (0.0, 0.3),
                    _ => (-std::f64::consts::PI, std::f64::consts::PI),
                })
            })
            .collect();
    }

    let identify = raw.identify.as_ref();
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
    let extra = identify.map(|i| i.extra.clone()).unwrap_or_default();
    for (k, e) in extra.iter().enumerate() {
        let j = e.strip_prefix("gain").and_then(|s| s.parse::<usize>().ok());
        match j {
            Some(j) if j >= 1 && j <= joints.len() && urdf_chain.is_none() => {
                if !gains.contains(&(j - 1)) {
                    gains.push(j - 1);
                }
            }
            _ => {
                return Err(Error::input(
                    loc(&format!("identify.extra[{}]", k + 1)),
                    format!("unknown extra parameter `{e}` (expected gain1 ... gain{})", joints.len()),
                ))
            }
        }
    }
    gains.sort_unstable();
    let rank_tolerance = match identify.and_then(|i| i.rank_tolerance) {
        Some(t) => positive(path, "identify.rank_tolerance", t)?,
        None => crate::analysis::identifiability::DEFAULT_TOLERANCE,
    };

    let max_std = (
        match identify.and_then(|i| i.max_std_length) {
            Some(v) => positive(path, "identify.max_std_length", v)? * ls,
            None => DEFAULT_MAX_STD.0,
        },
        match identify.and_then(|i| i.max_std_angle) {
            Some(v) => positive(path, "identify.max_std_angle", v)? * an,
            None => DEFAULT_MAX_STD.1,
        },
        DEFAULT_MAX_STD.2,
    );
    let priors = match (identify.and_then(|i| i.prior_length), identify.and_then(|i| i.prior_angle)) {
        (None, None) => None,
        (l, a) => Some((
            positive(path, "identify.prior_length", l.unwrap_or(f64::INFINITY))? * ls,
            positive(path, "identify.prior_angle", a.unwrap_or(f64::INFINITY))? * an,
        )),
    };
    let m = &raw.measurement;
    let kind_of = |name: &str, field: &str| -> Result<Kind> {
        Kind::from_name(name).ok_or_else(|| {
            let names: Vec<&str> = Kind::ALL.iter().map(|k| k.name()).collect();
            Error::input(
                loc(field),
                format!("unknown measurement kind `{name}` (expected one of {})", names.join(", ")),
            )
        })
    };
    let mut blocks = Vec::new();
    for (i, b) in m.blocks.iter().enumerate() {
        let f = |n: &str| format!("measurement.blocks[{}].{n}", i + 1);
        let kind = kind_of(&b.kind, &f("kind"))?;
        if blocks.iter().any(|o: &BlockSpec| o.name == b.name) {
            return Err(Error::input(loc(&f("name")), format!("two blocks are named `{}`", b.name)));
        }
        if kind != Kind::Position && kind != Kind::Pose && blocks.iter().any(|o: &BlockSpec| o.kind == kind) {
            return Err(Error::input(
                loc(&f("kind")),
                format!("a second `{}` block: its geometry would share the first one's parameter names (use one block; planes take a `plane` id column)", kind.name()),
            ));
        }
        let sigma = positive(path, &f("sigma"), b.sigma)? * ls;
        let sigma_angle = match b.sigma_angle {
            Some(v) => positive(path, &f("sigma_angle"), v)? * an,
            None => 0.0,
        };
        blocks.push(BlockSpec {
            name: b.name.clone(),
            kind,
            sigma,
            sigma_angle,
        });
    }
    let kind = match (&m.kind, blocks.first()) {
        (Some(k), _) if k != "mixed" => kind_of(k, "measurement.kind")?,
        (_, Some(b)) => b.kind,
        (Some(_), None) => {
            return Err(Error::input(
                loc("measurement.kind"),
                "a `mixed` measurement needs [[measurement.blocks]]",
            ))
        }
        (None, None) => return Err(Error::input(loc("measurement.kind"), "missing: give the measurement kind")),
    };
    let mut guesses = Vec::new();
    for (prefix, v) in &m.guesses {
        let toml::Value::Table(t) = v else {
            let mut l = loc(&format!("measurement.{prefix}"));
            if let Some(n) = key_line(text, prefix) {
                l = l.line(n);
            }
            return Err(Error::input(l, format!("unknown field `{prefix}` in [measurement]")));
        };
        for (k, val) in t {
            let name = format!("{prefix}.{k}");
            let kinds: Vec<Kind> = if blocks.is_empty() {
                vec![kind]
            } else {
                blocks.iter().map(|b| b.kind).collect()
            };
            let Some(q) = kinds.iter().find_map(|&k| crate::loops::start::guess_quantity(k, &name)) else {
                let names: Vec<&str> = kinds.iter().map(|k| k.name()).collect();
                return Err(Error::input(
                    loc(&format!("measurement.{name}")),
                    format!("`{name}` is not a parameter of a `{}` measurement", names.join("` or `")),
                ));
            };
            let x = val
                .as_float()
                .or_else(|| val.as_integer().map(|i| i as f64))
                .ok_or_else(|| Error::input(loc(&format!("measurement.{name}")), "must be a number"))?;
            let x = finite(path, &format!("measurement.{name}"), x)?;
            let scale = match q {
                crate::params::Quantity::Length => ls,
                crate::params::Quantity::Angle => an,
                crate::params::Quantity::Ratio => 1.0,
            };
            guesses.push((name, x * scale));
        }
    }
    let sigma = match (m.sigma, blocks.first()) {
        (Some(v), _) => positive(path, "measurement.sigma", v)? * ls,
        (None, Some(b)) => b.sigma,
        (None, None) => {
            return Err(Error::input(
                loc("measurement.sigma"),
                "missing: the std dev of each measured coordinate or constraint equation",
            ))
        }
    };
    let needs_angle = |k: Kind| {
        matches!(
            k,
            Kind::Pose | Kind::Pose5 | Kind::Theodolite | Kind::LineOrientation | Kind::Hinge | Kind::Rigid
        )
    };
    for (i, b) in blocks.iter().enumerate() {
        if needs_angle(b.kind) && b.sigma_angle == 0.0 {
            return Err(Error::input(
                loc(&format!("measurement.blocks[{}].sigma_angle", i + 1)),
                format!("missing: a `{}` block needs the std dev of its angular equations", b.kind.name()),
            ));
        }
    }
    let sigma_angle = match m.sigma_angle {
        Some(s) => positive(path, "measurement.sigma_angle", s)? * an,
        None if !blocks.is_empty() => blocks[0].sigma_angle,
        None if needs_angle(kind) => {
            return Err(Error::input(
                loc("measurement.sigma_angle"),
                format!(
                    "missing: a `{}` measurement needs the std dev of its angular equations",
                    kind.name()
                ),
            ))
        }
        None => 0.0,
    };
    let js = m.joint_sigma.unwrap_or(0.0);
    if !(js.is_finite() && js >= 0.0) {
        return Err(Error::input(
            loc("measurement.joint_sigma"),
            format!("must be a non-negative number, got {js}"),
        ));
    }
    let joint_types: Vec<JointType> = match &urdf_chain {
        Some(c) => c
            .movable()
            .map(|j| {
                if j.kind == crate::urdf::UrdfJointKind::Prismatic {
                    JointType::Prismatic
                } else {
                    JointType::Revolute
                }
            })
            .collect(),
        None => joints.iter().map(|j| j.joint_type).collect(),
    };
    let joint_sigma = joint_types.iter().map(|&t| js * units.joint(t)).collect();
    if kind == Kind::Pose && markers.len() > 1 {
        return Err(Error::input(
            loc("measurement.markers"),
            "a pose measurement has one tool frame: give one marker",
        ));
    }
    let measurement = Measurement {
        guesses,
        blocks,
        kind,
        sigma,
        sigma_angle,
        joint_sigma,
        data: dir.join(&m.data),
    };
    let validation = raw.validation.as_ref().map(|v| dir.join(&v.data));
    let rm = raw.method.as_ref();
    let estimator = rm.and_then(|m| m.estimator.clone()).unwrap_or_else(|| "lm".into());
    if estimator != "lm" && estimator != "weighted" {
        return Err(Error::input(
            loc("method.estimator"),
            format!("unknown estimator `{estimator}` (expected \"lm\" or \"weighted\")"),
        ));
    }
    let scale_covariance = match rm.and_then(|m| m.covariance.as_deref()) {
        None | Some("a-posteriori") => true,
        Some("a-priori") => false,
        Some(o) => {
            return Err(Error::input(
                loc("method.covariance"),
                format!("unknown covariance `{o}` (expected \"a-posteriori\" or \"a-priori\")"),
            ))
        }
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
        robot: match urdf_chain {
            Some(chain) => Robot::Urdf(UrdfArm {
                path: dir.join(raw.robot.urdf.as_deref().unwrap_or_default()),
                chain,
                base,
                tools,
                tool_ids: markers.clone(),
            }),
            None => Robot::Serial(SerialArm {
                convention,
                joints,
                base,
                tools,
                tool_ids: markers.clone(),
                gains,
            }),
        },
        markers,
        base_known: raw.robot.base.is_some(),
        limits,
        selection,
        extra,
        rank_tolerance,
        guards: identify.and_then(|i| i.guards).unwrap_or(true),
        priors,
        max_std,
        measurement,
        validation,
        method,
        raw: raw_table,
    })
}
