//! The setup file (TOML) of exchange format v1: robot, identification, measurement,
//! validation and method. Raw text becomes a validated [`Setup`]: the typed
//! [`Spec`](crate::calibrate::Spec) the numerical layers need, in SI units, and the files
//! it refers to. Every error names the file and the line or field at fault. One section
//! parser per table: [`robot`], [`measurement`], [`options`] (`[identify]` and `[method]`),
//! [`priors`].

pub mod measurement;
pub mod options;
pub mod priors;
pub mod robot;

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::data::{self, Columns};
use super::toml_errors::{located_toml_error, read_text};
use super::units::{Units, ANGLE_UNITS, LENGTH_UNITS};
use crate::calibrate::Spec;
use crate::campaign::Campaign;
use crate::error::{Error, Location, Result, Source};

/// A validated setup.
#[derive(Debug, Clone)]
pub struct Setup {
    /// The setup file.
    pub path: PathBuf,
    /// Units of the files.
    pub units: Units,
    /// Robot name.
    pub name: String,
    /// Markers (1-based marker numbers of the CSV) used, one tool point each.
    pub markers: Vec<usize>,
    /// The URDF file of a URDF robot (for writing its calibrated copy).
    pub urdf: Option<PathBuf>,
    /// Whether the campaign mixes blocks (`[[measurement.blocks]]`, a `block` column).
    pub mixed: bool,
    /// Calibration data file (resolved against the setup's folder).
    pub data: PathBuf,
    /// Validation data file, if any.
    pub validation: Option<PathBuf>,
    /// Marker coordinates on the calibration frame (SI) when the pose data are given as
    /// marker points (`[measurement] frame_markers`).
    pub frame_markers: Option<Vec<nalgebra::Vector3<f64>>>,
    /// What the numerical layers need.
    pub spec: Spec,
    /// The file as parsed, for writing `calibrated.toml`.
    pub raw: toml::Table,
}

impl Setup {
    /// `e` with the input it names by role replaced by this setup's file.
    pub fn locate(&self, e: Error) -> Error {
        e.resolve(|s| match s {
            Source::Setup => Some(self.path.clone()),
            Source::Calibration => Some(self.data.clone()),
            Source::Validation => self.validation.clone(),
        })
    }
    /// The columns its calibration and validation files must have.
    pub fn columns(&self) -> Columns {
        Columns {
            joints: self.spec.robot.joint_columns(),
            joint_types: self.spec.robot.joint_types(),
            markers: self.markers.clone(),
            blocks: self.spec.blocks.iter().map(|b| (b.name.clone(), b.kind)).collect(),
            mixed: self.mixed,
            dirs: self.spec.robot.direction_columns(),
        }
    }
    /// Reads the calibration data and, when the setup has it, the validation data.
    pub fn load_data(&self) -> Result<(Campaign, Option<Campaign>)> {
        let named = self.raw.get("measurement").and_then(|m| m.get("data")).and_then(|d| d.as_str());
        if named.is_none_or(|d| d.trim().is_empty()) {
            return Err(Error::input(
                Location::file(&self.path).field("measurement.data"),
                "the setup names no calibration data file: give `data = \"FILE.csv\"` in [measurement]",
            ));
        }
        // A data file that is not there: name the setup's field as well as the resolved path.
        for (file, field) in std::iter::once((&self.data, "measurement.data")).chain(self.validation.iter().map(|v| (v, "validation.data")))
        {
            if let Err(e) = std::fs::metadata(file) {
                return Err(Error::input(
                    Location::file(file).field(field),
                    format!("cannot read the data file that `{field}` of {} names: {e}", self.path.display()),
                ));
            }
        }
        if let Some(frame) = &self.frame_markers {
            // Pose data given as the calibration frame's marker points.
            let position = crate::loops::registry::find("position").expect("a built-in kind");
            let cols = Columns {
                markers: (1..=frame.len()).collect(),
                blocks: vec![("position".into(), position)],
                ..self.columns()
            };
            let pose = self.spec.blocks[0].kind;
            let read =
                |f: &std::path::Path| -> Result<Campaign> { super::frames::poses_of(data::load(f, &cols, &self.units)?, frame, pose, f) };
            let valid = match &self.validation {
                Some(v) => Some(read(v)?),
                None => None,
            };
            return Ok((read(&self.data)?, valid));
        }
        let cols = self.columns();
        let calib = data::load(&self.data, &cols, &self.units)?;
        let valid = match &self.validation {
            Some(v) => Some(match self.validation_block() {
                // Validation data of their own kind (the Jacobian method's tool points).
                Some(b) => {
                    let mut vc = cols.clone();
                    vc.blocks = vec![vc.blocks[b].clone()];
                    let mut c = data::load(v, &vc, &self.units)?;
                    c.poses.iter_mut().for_each(|p| p.block = b);
                    c
                }
                None => data::load(v, &cols, &self.units)?,
            }),
            None => None,
        };
        Ok((calib, valid))
    }
    /// The block of the validation data when their kind differs from the calibration's.
    pub fn validation_block(&self) -> Option<usize> {
        let blocks = &self.spec.blocks;
        (!self.mixed && blocks.len() == 2 && blocks[0].kind.validation_kind().is_some()).then_some(1)
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSetup {
    units: Option<RawUnits>,
    robot: robot::RawRobot,
    identify: Option<options::RawIdentify>,
    measurement: measurement::RawMeasurement,
    validation: Option<RawValidation>,
    method: Option<options::RawMethod>,
    priors: Option<priors::RawPriors>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawUnits {
    length: Option<String>,
    angle: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawValidation {
    data: String,
}

/// Checks that `v` is finite and at most [`super::MAX_MAGNITUDE`] in magnitude.
pub(crate) fn finite(path: &Path, field: &str, v: f64) -> Result<f64> {
    if !v.is_finite() {
        return Err(Error::input(
            Location::file(path).field(field),
            format!("must be a finite number, got {v}"),
        ));
    }
    if v.abs() > super::MAX_MAGNITUDE {
        return Err(Error::input(
            Location::file(path).field(field),
            format!("{v:e} is too large (at most {:e} in the file's units)", super::MAX_MAGNITUDE),
        ));
    }
    Ok(v)
}

/// Checks that `v` is a positive number.
pub(crate) fn positive(path: &Path, field: &str, v: f64) -> Result<f64> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(Error::input(
            Location::file(path).field(field),
            format!("must be a positive number, got {v}"),
        ))
    }
}

/// Loads and validates a setup file.
///
/// Without `[measurement] markers`, every marker whose columns (`x{k}, y{k}, z{k}`, or
/// plain `x, y, z` for marker 1) the calibration CSV has is used.
pub fn load(path: &Path) -> Result<Setup> {
    let text = read_text(path)?;
    let mut s = parse(&text, path)?;
    if !explicit_markers(&s.raw) && s.frame_markers.is_none() {
        if let Some(first) = first_line(&s.data) {
            let header: Vec<String> = first.split(',').map(|h| h.trim().to_string()).collect();
            let found = markers_in_header(&header);
            if !found.is_empty() && found != s.markers {
                s.markers = found;
                s = with_markers(s, path)?;
            }
        }
    }
    Ok(s)
}

/// The first line of a regular file (at most 64 KiB of it), if it can be read.
fn first_line(path: &Path) -> Option<String> {
    use std::io::{BufRead, Read};
    if !std::fs::metadata(path).ok()?.is_file() {
        return None;
    }
    let file = std::fs::File::open(path).ok()?;
    let mut line = String::new();
    std::io::BufReader::new(file.take(64 << 10)).read_line(&mut line).ok()?;
    Some(line)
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

/// The `[units]` table.
fn units(raw: &Option<RawUnits>, path: &Path) -> Result<Units> {
    let mut units = Units::default();
    let Some(u) = raw else { return Ok(units) };
    let pick = |table: &[(&'static str, f64)], name: &str| table.iter().find(|(n, _)| *n == name).copied();
    if let Some(l) = &u.length {
        let (name, scale) = pick(&LENGTH_UNITS, l).ok_or_else(|| {
            Error::input(
                Location::file(path).field("units.length"),
                format!("unknown length unit `{l}` (expected m, cm, mm or um)"),
            )
        })?;
        (units.length, units.length_name) = (scale, name);
    }
    if let Some(a) = &u.angle {
        let (name, scale) = pick(&ANGLE_UNITS, a).ok_or_else(|| {
            Error::input(
                Location::file(path).field("units.angle"),
                format!("unknown angle unit `{a}` (expected rad or deg)"),
            )
        })?;
        (units.angle, units.angle_name) = (scale, name);
    }
    Ok(units)
}

/// A planar arm measures `position` in its plane (columns x, y): the planar kind replaces
/// the spatial one; other kinds are refused.
fn planar_blocks(robot: &dyn crate::model::RobotModel, blocks: &mut [crate::calibrate::BlockSpec], path: &Path) -> Result<()> {
    if robot.as_any().downcast_ref::<crate::model::planar3::Planar3Arm>().is_none() {
        return Ok(());
    }
    for b in blocks.iter_mut() {
        if b.kind.name() != "position" {
            return Err(Error::input(
                Location::file(path).field("measurement.kind"),
                format!("a planar3 arm takes `position` measurements (x, y), not `{}`", b.kind.name()),
            ));
        }
        b.kind = &crate::loops::planar_position::PLANAR_POSITION;
    }
    Ok(())
}

/// Parses and validates setup text (`path` is used for messages and relative paths).
pub fn parse(text: &str, path: &Path) -> Result<Setup> {
    let no_hint = |_: &str| None;
    let raw_table: toml::Table = toml::from_str(text).map_err(|e| located_toml_error(text, path, &e, &no_hint))?;
    let raw: RawSetup = toml::from_str(text).map_err(|e| located_toml_error(text, path, &e, &no_hint))?;
    let dir = path.parent().unwrap_or_else(|| Path::new("."));
    let units = units(&raw.units, path)?;
    let markers = measurement::markers(&raw.measurement, path)?;
    let extra = options::extra(raw.identify.as_ref());
    let robot = robot::parse(&raw.robot, &units, &markers, &extra, dir, path)?;
    let mut meas = measurement::parse(&raw.measurement, text, &units, &markers, &robot.model.joint_types(), path)?;
    planar_blocks(&*robot.model, &mut meas.blocks, path)?;
    let mut opts = options::parse(raw.identify.as_ref(), raw.method.as_ref(), &units, &meas.joint_sigma, path)?;
    let kinds: Vec<&'static dyn crate::loops::LoopKind> = meas.blocks.iter().map(|b| b.kind).collect();
    opts.priors = priors::parse(
        raw.priors.as_ref(),
        text,
        &units,
        &robot.model.build().1,
        &kinds,
        opts.estimator,
        path,
    )?;
    Ok(Setup {
        path: path.to_path_buf(),
        units,
        name: raw.robot.name.clone().unwrap_or_else(|| "robot".into()),
        markers,
        urdf: robot.urdf,
        mixed: meas.mixed,
        data: dir.join(&raw.measurement.data),
        validation: raw.validation.as_ref().map(|v| dir.join(&v.data)),
        frame_markers: meas.frame_markers,
        spec: Spec {
            robot: robot.model,
            base_known: raw.robot.base.is_some(),
            blocks: meas.blocks,
            guesses: meas.guesses,
            joint_sigma: meas.joint_sigma,
            limits: robot.limits,
            options: opts,
            instrument_sigmas: meas.instrument_sigmas,
        },
        raw: raw_table,
    })
}
