//! Files of `loopcal compensate`: target tool positions (`x, y, z`, and `qw, qx, qy, qz` for
//! poses) in the measurement frame with optional seed joint values and `id`, and the joint
//! commands that reach them (the joint columns, `residual` in m, and `angle` in rad for pose
//! targets, in the setup's units; `id` first when the targets have one).

use std::path::Path;

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use super::data::{open_csv, row_error, shown};
use super::setup::Setup;
use super::toml_errors::read_text;
use crate::control::{Command, Target};
use crate::error::{Error, Location, Result};

/// How far a target quaternion's norm may stray from 1.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// Reads targets from a CSV, each with its `id` when the file has that column.
pub fn read_targets(path: &Path, setup: &Setup) -> Result<Vec<(Option<String>, Target)>> {
    let text = read_text(path)?;
    let (mut rdr, headers) = open_csv(&text, path)?;
    let col = |n: &str| headers.iter().position(|h| h == n);
    // A planar arm's targets are in its plane: `z` may be left out (0).
    let planar = setup.spec.robot.as_any().is::<crate::model::planar3::Planar3Arm>();
    let mut xyz = Vec::new();
    for c in ["x", "y", "z"] {
        if c == "z" && planar && col(c).is_none() {
            xyz.push(usize::MAX);
            continue;
        }
        xyz.push(col(c).ok_or_else(|| {
            Error::input(
                Location::file(path).line(1).field(c),
                format!("missing column `{c}` of the target tool point"),
            )
        })?);
    }
    let quat: Vec<Option<usize>> = ["qw", "qx", "qy", "qz"].iter().map(|c| col(c)).collect();
    let pose = match quat.iter().filter(|c| c.is_some()).count() {
        0 => false,
        4 => true,
        _ => {
            return Err(Error::input(
                Location::file(path).line(1).field("qw"),
                "a pose target needs all of qw, qx, qy, qz",
            ))
        }
    };
    let joints = setup.spec.robot.joint_columns();
    let types = setup.spec.robot.joint_types();
    let seeds: Vec<Option<usize>> = joints.iter().map(|c| col(c)).collect();
    let seeded = seeds.iter().all(|c| c.is_some());
    if !seeded && seeds.iter().any(|c| c.is_some()) {
        let missing = joints
            .iter()
            .zip(&seeds)
            .find(|(_, c)| c.is_none())
            .map(|(n, _)| n.clone())
            .unwrap_or_default();
        return Err(Error::input(
            Location::file(path).line(1).field(&missing),
            format!("seed joint column `{missing}` missing (give all of the setup's joint columns, or none)"),
        ));
    }
    let id_col = col("id");
    let mut out = Vec::new();
    for (row, rec) in rdr.records().enumerate() {
        let rec = rec.map_err(|e| row_error(path, row, &e))?;
        let line = rec.position().map_or(row + 2, |p| p.line() as usize);
        let cell = |c: usize| -> Result<f64> {
            let s = rec.get(c).unwrap_or("");
            s.parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(|| {
                Error::input(
                    Location::file(path).line(line).field(&headers[c]),
                    format!("{} is not a finite number", shown(s)),
                )
            })
        };
        let l = setup.units.length;
        let z = if xyz[2] == usize::MAX { 0.0 } else { cell(xyz[2])? * l };
        let position = Vector3::new(cell(xyz[0])? * l, cell(xyz[1])? * l, z);
        let orientation = if pose {
            let q = Quaternion::new(
                cell(quat[0].unwrap_or(0))?,
                cell(quat[1].unwrap_or(0))?,
                cell(quat[2].unwrap_or(0))?,
                cell(quat[3].unwrap_or(0))?,
            );
            let norm = q.norm();
            if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
                return Err(Error::input(
                    Location::file(path).line(line).field("qw"),
                    format!("quaternion (qw, qx, qy, qz) has norm {norm:.6}, not 1 (tolerance {QUATERNION_NORM_TOLERANCE})"),
                ));
            }
            Some(UnitQuaternion::from_quaternion(q))
        } else {
            None
        };
        let seed = if seeded {
            Some(
                seeds
                    .iter()
                    .zip(&types)
                    .map(|(c, t)| cell(c.unwrap_or(0)).map(|v| v * setup.units.joint(*t)))
                    .collect::<Result<Vec<f64>>>()?,
            )
        } else {
            None
        };
        let id = id_col.map(|c| rec.get(c).unwrap_or("").to_string());
        out.push((
            id,
            Target {
                position,
                orientation,
                seed,
            },
        ));
    }
    if out.is_empty() {
        return Err(Error::input(Location::file(path).line(2), "no target rows after the header row"));
    }
    Ok(out)
}

/// The commands as CSV (module documentation).
pub fn commands_csv(setup: &Setup, rows: &[(Option<String>, Command)]) -> String {
    let types = setup.spec.robot.joint_types();
    let pose = rows.iter().any(|r| r.1.angle.is_some());
    let ids = rows.iter().any(|r| r.0.is_some());
    let joints = setup.spec.robot.joint_columns().join(",");
    let mut s = if ids {
        format!("id,{joints},residual")
    } else {
        format!("{joints},residual")
    };
    if pose {
        s += ",angle";
    }
    s.push('\n');
    for (id, c) in rows {
        let mut cells: Vec<String> = id.iter().cloned().collect();
        cells.extend(c.q.iter().zip(&types).map(|(v, t)| (v / setup.units.joint(*t)).to_string()));
        cells.push(c.residual.to_string());
        s += &cells.join(",");
        if let Some(a) = c.angle {
            s += &format!(",{a}");
        }
        s.push('\n');
    }
    s
}
