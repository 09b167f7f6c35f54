//! Files of planning: a plan's joint targets for the robot controller, and a CSV of
//! candidate configurations (joint columns of the setup, optional `block` of a mixed
//! campaign), in the setup's units.

use std::path::Path;

use super::data::{open_csv, row_error, shown};
use super::setup::Setup;
use super::toml_errors::read_text;
use crate::error::{Error, Location, Result};

/// The joint targets `configs` (block, joint values, SI) as CSV: the joint columns in the
/// setup's units, then `block` for a mixed campaign.
pub fn targets_csv(setup: &Setup, configs: &[(usize, Vec<f64>)]) -> String {
    let types = setup.spec.robot.joint_types();
    let mut header = setup.spec.robot.joint_columns();
    if setup.mixed {
        header.push("block".into());
    }
    let mut s = header.join(",") + "\n";
    for (b, q) in configs {
        let mut cells: Vec<String> = q.iter().zip(&types).map(|(v, t)| (v / setup.units.joint(*t)).to_string()).collect();
        if setup.mixed {
            cells.push(setup.spec.blocks[*b].name.clone());
        }
        s += &(cells.join(",") + "\n");
    }
    s
}

/// Reads candidate configurations (block, joint values in SI) from a CSV with the setup's
/// joint columns; other columns are ignored.
pub fn read_candidates(path: &Path, setup: &Setup) -> Result<Vec<(usize, Vec<f64>)>> {
    let text = read_text(path)?;
    let (mut rdr, headers) = open_csv(&text, path)?;
    let columns = setup.spec.robot.joint_columns();
    let types = setup.spec.robot.joint_types();
    let n = columns.len();
    let mut idx = Vec::new();
    for c in &columns {
        let Some(i) = headers.iter().position(|h| h == c) else {
            return Err(Error::input(
                Location::file(path).line(1).field(c),
                format!("missing joint column `{c}` (the setup has {n} joints)"),
            ));
        };
        idx.push(i);
    }
    let q_style = columns.iter().enumerate().all(|(i, c)| *c == format!("q{}", i + 1));
    if let Some(h) = headers.iter().find(|h| {
        q_style
            && h.strip_prefix('q')
                .and_then(|s| s.parse::<usize>().ok())
                .is_some_and(|k| k == 0 || k > n)
    }) {
        return Err(Error::input(
            Location::file(path).line(1).field(h),
            format!("joint column `{h}` does not match the setup, which has {n} joints"),
        ));
    }
    let block_col = headers.iter().position(|h| h == "block");
    let mut out = Vec::new();
    for (row, rec) in rdr.records().enumerate() {
        let rec = rec.map_err(|e| row_error(path, row, &e))?;
        let line = rec.position().map_or(row + 2, |p| p.line() as usize);
        let mut q = Vec::with_capacity(n);
        for ((&i, c), t) in idx.iter().zip(&columns).zip(&types) {
            let s = rec.get(i).unwrap_or("");
            let v: f64 = s.parse().ok().filter(|v: &f64| v.is_finite()).ok_or_else(|| {
                Error::input(
                    Location::file(path).line(line).field(c),
                    format!("{} is not a finite number", shown(s)),
                )
            })?;
            q.push(v * setup.units.joint(*t));
        }
        let block = match block_col.map(|b| rec.get(b).unwrap_or("")) {
            Some(name) => setup.spec.blocks.iter().position(|b| b.name == name).ok_or_else(|| {
                Error::input(
                    Location::file(path).line(line).field("block"),
                    format!("{} is not a block of the setup", shown(name)),
                )
            })?,
            None => out.len() % setup.spec.blocks.len(),
        };
        out.push((block, q));
    }
    if out.is_empty() {
        return Err(Error::input(Location::file(path).line(2), "no candidate rows after the header row"));
    }
    Ok(out)
}
