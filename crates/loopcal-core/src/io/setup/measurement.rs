//! The `[measurement]` table: the loop kind (or a mixed campaign's
//! `[[measurement.blocks]]`), its noise, the joint readings' noise, the markers, the data
//! file and initial guesses of the blocks' own geometry (`pivot.x = ...`).

use std::path::Path;

use serde::Deserialize;

use super::{finite, positive, Units};
use crate::calibrate::BlockSpec;
use crate::error::{Error, Location, Result};
use crate::io::toml_errors::key_line;
use crate::loops::{registry, ColumnUnit, LoopKind, Noise};
use crate::model::JointType;

#[derive(Deserialize)]
pub(super) struct RawMeasurement {
    kind: Option<String>,
    sigma: Option<f64>,
    #[serde(default)]
    blocks: Vec<RawBlock>,
    sigma_angle: Option<f64>,
    joint_sigma: Option<f64>,
    /// The calibration data file; needed by the commands that read data (`calibrate`), not
    /// by those that only use the robot (`pattern`, `plan`).
    #[serde(default)]
    pub(super) data: String,
    markers: Option<Vec<usize>>,
    /// Marker coordinates on a calibration frame (file length unit), for `pose` data given
    /// as marker points.
    frame_markers: Option<Vec<Vec<f64>>>,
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

/// The measurement of a setup.
pub(super) struct Measurement {
    /// The blocks (one for a single-kind campaign, named after its kind).
    pub(super) blocks: Vec<BlockSpec>,
    /// Whether the campaign mixes blocks.
    pub(super) mixed: bool,
    /// Initial guesses, by full name, SI.
    pub(super) guesses: Vec<(String, f64)>,
    /// Std dev of each joint reading (SI), per joint.
    pub(super) joint_sigma: Vec<f64>,
    /// The kind's further noise keys (SI; joint-unit keys also as `{key}_prismatic`).
    pub(super) instrument_sigmas: Vec<(String, f64)>,
    /// Marker coordinates on the calibration frame (SI), if the pose data are marker points.
    pub(super) frame_markers: Option<Vec<nalgebra::Vector3<f64>>>,
}

/// Default sigma of the measured tool points of a kind whose own data are not points (its
/// validation data), when `sigma` is not given (m).
pub const VALIDATION_SIGMA: f64 = 1e-4;

/// `[measurement] markers` (default: marker 1).
pub(super) fn markers(m: &RawMeasurement, path: &Path) -> Result<Vec<usize>> {
    match &m.markers {
        Some(k) if k.is_empty() || k.contains(&0) => Err(Error::input(
            Location::file(path).field("measurement.markers"),
            "give marker numbers 1, 2, ... (at least one)",
        )),
        Some(k) => Ok(k.clone()),
        None => Ok(vec![1]),
    }
}

fn kind_of(name: &str, field: &str, path: &Path) -> Result<&'static dyn LoopKind> {
    registry::find(name).ok_or_else(|| {
        Error::input(
            Location::file(path).field(field),
            format!(
                "unknown measurement kind `{name}` (expected one of {})",
                registry::names().join(", ")
            ),
        )
    })
}

/// `[[measurement.blocks]]`.
fn blocks(m: &RawMeasurement, units: &Units, path: &Path) -> Result<Vec<BlockSpec>> {
    let mut blocks: Vec<BlockSpec> = Vec::new();
    for (i, b) in m.blocks.iter().enumerate() {
        let f = |n: &str| format!("measurement.blocks[{}].{n}", i + 1);
        let loc = |n: &str| Location::file(path).field(f(n));
        let kind = kind_of(&b.kind, &f("kind"), path)?;
        if blocks.iter().any(|o| o.name == b.name) {
            return Err(Error::input(loc("name"), format!("two blocks are named `{}`", b.name)));
        }
        if kind.flags().own_geometry && blocks.iter().any(|o| o.kind.name() == kind.name()) {
            return Err(Error::input(
                loc("kind"),
                format!(
                    "a second `{}` block: its geometry would share the first one's parameter names (use one block; planes take a `plane` id column)",
                    kind.name()
                ),
            ));
        }
        let sigma = positive(path, &f("sigma"), b.sigma)? * units.length;
        let sigma_angle = match b.sigma_angle {
            Some(v) => positive(path, &f("sigma_angle"), v)? * units.angle,
            None if kind.flags().angular_rows => {
                return Err(Error::input(
                    loc("sigma_angle"),
                    format!("missing: a `{}` block needs the std dev of its angular equations", kind.name()),
                ))
            }
            None => 0.0,
        };
        blocks.push(BlockSpec {
            name: b.name.clone(),
            kind,
            noise: Noise { sigma, sigma_angle },
        });
    }
    Ok(blocks)
}

/// Initial guesses of the blocks' own parameters (`[measurement.pivot] x = ...`), in SI.
fn guesses(m: &RawMeasurement, text: &str, kinds: &[&'static dyn LoopKind], units: &Units, path: &Path) -> Result<Vec<(String, f64)>> {
    let loc = |field: &str| Location::file(path).field(field);
    let mut out = Vec::new();
    for (prefix, v) in &m.guesses {
        if kinds.iter().any(|k| k.extra_sigmas().iter().any(|(n, _)| n == prefix)) {
            continue;
        }
        let toml::Value::Table(t) = v else {
            let mut l = loc(&format!("measurement.{prefix}"));
            if let Some(n) = key_line(text, prefix) {
                l = l.line(n);
            }
            return Err(Error::input(l, format!("unknown field `{prefix}` in [measurement]")));
        };
        for (k, val) in t {
            let name = format!("{prefix}.{k}");
            let Some(q) = kinds.iter().find_map(|kind| kind.guess_quantity(&name)) else {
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
            out.push((name, x * units.scale(q)));
        }
    }
    Ok(out)
}

/// Parses `[measurement]` for a robot with joints of `joint_types`.
pub(super) fn parse(
    m: &RawMeasurement,
    text: &str,
    units: &Units,
    markers: &[usize],
    joint_types: &[JointType],
    path: &Path,
) -> Result<Measurement> {
    let loc = |field: &str| Location::file(path).field(field);
    let mut blocks = blocks(m, units, path)?;
    let mixed = !blocks.is_empty();
    let kind = match (&m.kind, blocks.first()) {
        (Some(k), _) if k != "mixed" => kind_of(k, "measurement.kind", path)?,
        (_, Some(b)) => b.kind,
        (Some(_), None) => {
            return Err(Error::input(
                loc("measurement.kind"),
                "a `mixed` measurement needs [[measurement.blocks]]",
            ))
        }
        (None, None) => return Err(Error::input(loc("measurement.kind"), "missing: give the measurement kind")),
    };
    let kinds: Vec<&'static dyn LoopKind> = if mixed {
        blocks.iter().map(|b| b.kind).collect()
    } else {
        vec![kind]
    };
    let guesses = guesses(m, text, &kinds, units, path)?;
    let mut instrument_sigmas = Vec::new();
    for k in &kinds {
        for &(name, unit) in k.extra_sigmas() {
            let field = format!("measurement.{name}");
            let v = m
                .guesses
                .get(name)
                .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
                .ok_or_else(|| {
                    Error::input(
                        loc(&field),
                        format!("missing: a `{}` measurement needs `{name}` (a positive number)", k.name()),
                    )
                })?;
            let v = positive(path, &field, v)?;
            match unit {
                ColumnUnit::Joint => {
                    instrument_sigmas.push((name.to_string(), v * units.angle));
                    instrument_sigmas.push((format!("{name}_prismatic"), v * units.length));
                }
                u => instrument_sigmas.push((name.to_string(), v * units.column(u))),
            }
        }
    }
    if !mixed {
        let sigma = match m.sigma {
            Some(v) => positive(path, "measurement.sigma", v)? * units.length,
            None if kind.validation_kind().is_some() => VALIDATION_SIGMA,
            None => {
                return Err(Error::input(
                    loc("measurement.sigma"),
                    "missing: the std dev of each measured coordinate or constraint equation",
                ))
            }
        };
        let sigma_angle = match m.sigma_angle {
            Some(s) => positive(path, "measurement.sigma_angle", s)? * units.angle,
            None if kind.flags().angular_rows => {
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
        blocks.push(BlockSpec {
            name: kind.name().to_string(),
            kind,
            noise: Noise { sigma, sigma_angle },
        });
        // The validation data of a kind that measures no tool point: their own block.
        if let Some(v) = kind.validation_kind() {
            blocks.push(BlockSpec {
                name: "validation".into(),
                kind: kind_of(v, "measurement.kind", path)?,
                noise: Noise { sigma, sigma_angle: 0.0 },
            });
        }
    } else {
        for (name, v) in [("sigma", m.sigma), ("sigma_angle", m.sigma_angle)] {
            if let Some(v) = v {
                positive(path, &format!("measurement.{name}"), v)?;
            }
        }
    }
    let js = m.joint_sigma.unwrap_or(0.0);
    if !(js.is_finite() && js >= 0.0) {
        return Err(Error::input(
            loc("measurement.joint_sigma"),
            format!("must be a non-negative number, got {js}"),
        ));
    }
    if let Some(b) = blocks.iter().find(|b| b.kind.flags().one_marker) {
        if markers.len() > 1 {
            return Err(Error::input(
                loc("measurement.markers"),
                format!("a `{}` measurement has one tool frame: give one marker", b.kind.name()),
            ));
        }
    }
    let frame_markers = match &m.frame_markers {
        None => None,
        Some(list) => {
            let field = "measurement.frame_markers";
            if mixed || kind.name() != "pose" {
                return Err(Error::input(
                    loc(field),
                    "frame markers give `pose` data: use them with `kind = \"pose\"`",
                ));
            }
            let mut pts = Vec::with_capacity(list.len());
            for (i, p) in list.iter().enumerate() {
                if p.len() != 3 || p.iter().any(|v| !v.is_finite()) {
                    return Err(Error::input(
                        loc(&format!("{field}[{}]", i + 1)),
                        "give each marker as three finite numbers [x, y, z] in the calibration frame",
                    ));
                }
                pts.push(nalgebra::Vector3::new(p[0], p[1], p[2]) * units.length);
            }
            if crate::geometry::register::register(&pts, &pts).is_err() {
                return Err(Error::input(
                    loc(field),
                    format!(
                        "{} markers do not fix a frame: give at least three that are not on one line",
                        pts.len()
                    ),
                ));
            }
            Some(pts)
        }
    };
    Ok(Measurement {
        frame_markers,
        blocks,
        mixed,
        guesses,
        joint_sigma: joint_types.iter().map(|&t| js * units.joint(t)).collect(),
        instrument_sigmas,
    })
}
