//! Writing a campaign in the setup's units: the CSV of `loopcal simulate` (one row per
//! configuration, the columns of every marker and every kind's reading columns; a mixed
//! campaign adds the `block` column and leaves the cells a row's kind does not use empty),
//! and the simulated campaign's folder.

use std::path::Path;

use super::output::{setup_toml, write_file};
use super::setup::Setup;
use super::toml_errors::read_text;
use crate::campaign::PoseRecord;
use crate::loops::{Column, ColumnUnit, LoopKind};
use crate::sim::Simulated;

/// A value of a column in the file's units.
fn cell(setup: &Setup, c: &Column, v: f64) -> String {
    match c.unit {
        ColumnUnit::Label(_) => (v as usize).to_string(),
        u => (v / setup.units.column(u)).to_string(),
    }
}

/// CSV text of poses in the setup's units (module documentation).
pub fn csv_text(setup: &Setup, poses: &[PoseRecord]) -> String {
    let columns = setup.spec.robot.joint_columns();
    let types = setup.spec.robot.joint_types();
    let blocks = &setup.spec.blocks;
    // The kinds of the blocks these poses belong to (a kind's validation data may be of
    // another kind than its calibration data).
    let kinds: Vec<&'static dyn LoopKind> = blocks
        .iter()
        .enumerate()
        .filter(|(b, _)| poses.iter().any(|p| p.block == *b))
        .map(|(_, b)| b.kind)
        .collect();
    let positions = kinds.iter().any(|k| k.columns().marker_point);
    let markers: Vec<usize> = if positions { setup.markers.clone() } else { vec![1] };
    // The reading columns of every kind present, once each, in registry order.
    let mut extra: Vec<Column> = Vec::new();
    // (The kinds themselves, not the registry's: a planar `position` shares its name.)
    for k in crate::loops::registry::all() {
        for k in kinds.iter().filter(|p| p.name() == k.name()) {
            for c in k.columns().extra {
                if !extra.iter().any(|e| e.name == c.name) {
                    extra.push(*c);
                }
            }
        }
    }
    let joints = poses.iter().any(|p| p.joint.is_some());
    let mut s = String::from("id");
    if setup.mixed {
        s += ",block";
    }
    if joints {
        s += ",joint";
    }
    for c in &columns {
        s += &format!(",{c}");
    }
    // The direction columns of backlash terms, after the joints.
    let dirs = setup.spec.robot.direction_columns();
    for (_, c) in &dirs {
        s += &format!(",{c}");
    }
    if positions {
        for &k in &markers {
            if markers.len() == 1 && k == 1 {
                s += ",x,y,z";
            } else {
                s += &format!(",x{k},y{k},z{k}");
            }
        }
    }
    for c in &extra {
        s += &format!(",{}", c.name);
    }
    // Per-joint columns (one block: the kinds that have them are not mixed).
    let per_joint = kinds.first().map_or(&[][..], |k| k.columns().per_joint);
    for c in per_joint {
        for j in 1..=columns.len() {
            s += &format!(",{}{j}", c.name);
        }
    }
    s.push('\n');
    let tools = markers.len().max(1);
    for row in poses.chunks(tools) {
        let first = &row[0];
        let kind = blocks[first.block].kind;
        let spec = kind.columns();
        s += &first.id;
        if setup.mixed {
            s += &format!(",{}", blocks[first.block].name);
        }
        if joints {
            s += &first.joint.map_or(",".to_string(), |j| format!(",{}", j + 1));
        }
        for (q, t) in first.q.iter().zip(&types) {
            s += &format!(",{}", q / setup.units.joint(*t));
        }
        for (j, _) in &dirs {
            s += match first.dirs.get(*j) {
                d if d > 0.0 => ",1",
                d if d < 0.0 => ",-1",
                _ => ",",
            };
        }
        if positions {
            for k in 0..tools {
                match row.get(k).filter(|_| spec.marker_point) {
                    Some(p) => {
                        let l = setup.units.length;
                        let v = &p.reading.values;
                        s += &format!(",{},{},{}", v[0] / l, v[1] / l, v[2] / l);
                    }
                    None => s += ",,,",
                }
            }
        }
        let skip = if spec.marker_point { 3 } else { 0 };
        for c in &extra {
            match spec.extra.iter().position(|e| e.name == c.name) {
                Some(i) => s += &format!(",{}", cell(setup, c, first.reading.values[skip + i])),
                None => s.push(','),
            }
        }
        let n = types.len();
        for (p, c) in spec.per_joint.iter().enumerate() {
            for (j, t) in types.iter().enumerate() {
                let v = first.reading.values[skip + spec.extra.len() + p * n + j];
                let unit = match c.unit {
                    ColumnUnit::Joint => setup.units.joint(*t),
                    u => setup.units.column(u),
                };
                s += &format!(",{}", v / unit);
            }
        }
        s.push('\n');
    }
    s
}

/// Writes the campaign into `out`: `calibration.csv`, `validation.csv`, `setup.toml` (the
/// input setup pointing at them, which `calibrate` accepts), `truth.toml` (the true robot
/// in the same format, and `truth.urdf` for a URDF robot) and `truth.json` (true value of
/// every parameter, SI).
pub fn write(setup: &Setup, sim: &Simulated, out: &Path) -> crate::Result<()> {
    write_file(&out.join("calibration.csv"), &csv_text(setup, &sim.calibration))?;
    write_file(&out.join("validation.csv"), &csv_text(setup, &sim.validation))?;
    let header = format!(
        "# Synthetic campaign written by `loopcal simulate` from {}.\n",
        setup.path.display()
    );
    // A URDF robot's file, as seen from the output folder.
    let mut nominal = setup.clone();
    if let (Some(path), Some(toml::Value::Table(rt))) = (&setup.urdf, nominal.raw.get_mut("robot")) {
        rt.insert("urdf".into(), toml::Value::String(super::output::relative_to(path, out)));
    }
    write_file(
        &out.join("setup.toml"),
        &setup_toml(&nominal, None, "calibration.csv".into(), Some("validation.csv".into()), &header),
    )?;
    let header = "# The true robot of this synthetic campaign (not for fitting).\n";
    write_file(
        &out.join("truth.toml"),
        &setup_toml(
            setup,
            Some((&*sim.true_robot, Some("truth.urdf".into()))),
            "calibration.csv".into(),
            Some("validation.csv".into()),
            header,
        ),
    )?;
    if let (Some(path), Some(t)) = (&setup.urdf, super::output::urdf_arm(&*sim.true_robot)) {
        let origins: Vec<(String, [f64; 3], [f64; 3])> = t.chain.movable().map(|j| (j.name.clone(), j.xyz, j.rpy)).collect();
        let source = read_text(path)?;
        write_file(&out.join("truth.urdf"), &super::urdf::write_calibrated(&source, path, &origins)?)?;
    }
    let map: serde_json::Map<String, serde_json::Value> = sim
        .layout
        .params
        .iter()
        .zip(&sim.truth)
        .map(|(p, v)| (p.name.clone(), serde_json::json!(v)))
        .collect();
    write_file(&out.join("truth.json"), &(serde_json::to_string_pretty(&map).expect("json") + "\n"))
}
