//! Calibration data given as arrays: checked for shape, then read through the same CSV
//! reader as the files (so units, checks and messages are the command's), with errors
//! naming the array, row and column instead of a file and line.

use std::path::Path;

use loopcal_core::campaign::Campaign;
use loopcal_core::io::{data, setup::Setup};
use loopcal_core::{Error, Location};
use pyo3::prelude::*;

use crate::InputError;

/// The name the rows are read under; errors at it are renamed to rows of the arrays.
const ARRAYS: &str = "<arrays>";

/// Joint readings and measurements, row by row, and the names of the two arrays.
pub struct Pair {
    q: Vec<Vec<f64>>,
    measured: Vec<Vec<f64>>,
    names: (&'static str, &'static str),
}

/// Rows of numbers from a numpy array (through `tolist`) or nested sequences.
fn rows_of(a: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<Vec<f64>>> {
    let list = if a.hasattr("tolist")? {
        a.call_method0("tolist")?
    } else {
        a.clone()
    };
    list.extract::<Vec<Vec<f64>>>()
        .map_err(|_| InputError::new_err(format!("{name}: give a 2-D array (or a list of rows) of numbers, one row per pose")))
}

impl Pair {
    /// The two arrays, as rows of numbers.
    pub fn extract(q: &Bound<'_, PyAny>, measured: &Bound<'_, PyAny>, qname: &'static str, mname: &'static str) -> PyResult<Pair> {
        Ok(Pair {
            q: rows_of(q, qname)?,
            measured: rows_of(measured, mname)?,
            names: (qname, mname),
        })
    }

    /// The campaign of setup `s` these rows hold (its validation data when `validation`),
    /// and the rows as the CSV text of the setup's data file.
    pub fn campaign(self, s: &Setup, validation: bool) -> Result<(Campaign, String), Error> {
        let arrays = |name: &str| Location::file(name);
        if s.spec.blocks.len() != 1 || s.frame_markers.is_some() || s.markers.len() > 1 {
            return Err(Error::input(
                arrays("measurement"),
                "calibrate_arrays takes one measurement block with one marker: give mixed, multi-marker or frame-marker campaigns as CSV files to `calibrate`",
            ));
        }
        if validation && s.validation_block().is_some() {
            return Err(Error::input(
                arrays("validation"),
                "validation arrays of `wrench` and `twist` setups are tool points of their own kind: give them as a CSV file to `calibrate`",
            ));
        }
        let (qname, mname) = self.names;
        let joints = s.spec.robot.joint_columns();
        let kind = s.spec.blocks[0].kind;
        let spec = kind.columns();
        let mut columns: Vec<String> = Vec::new();
        if spec.marker_point {
            columns.extend(["x", "y", "z"].map(String::from));
        }
        columns.extend(spec.extra.iter().map(|c| c.name.to_string()));
        for c in spec.per_joint {
            columns.extend((1..=joints.len()).map(|k| format!("{}{k}", c.name)));
        }
        if self.q.len() != self.measured.len() {
            return Err(Error::input(
                arrays(mname),
                format!(
                    "{} rows, but `{qname}` has {}: one row per pose in each",
                    self.measured.len(),
                    self.q.len()
                ),
            ));
        }
        let shape = |rows: &[Vec<f64>], name: &str, want: &[String], what: &str| -> Result<(), Error> {
            match rows.iter().position(|r| r.len() != want.len()) {
                None => Ok(()),
                Some(i) => Err(Error::input(
                    arrays(name),
                    format!(
                        "row {}: {} values, but {what} needs {} ({})",
                        i + 1,
                        rows[i].len(),
                        want.len(),
                        want.join(", ")
                    ),
                )),
            }
        };
        shape(&self.q, qname, &joints, "the setup's robot")?;
        shape(&self.measured, mname, &columns, &format!("a `{}` measurement", kind.name()))?;
        let mut text = format!("id,{},{}\n", joints.join(","), columns.join(","));
        for (i, (q, m)) in self.q.iter().zip(&self.measured).enumerate() {
            let cells: Vec<String> = q.iter().chain(m).map(|v| v.to_string()).collect();
            text += &format!("{},{}\n", i + 1, cells.join(","));
        }
        let cols = s.columns();
        let campaign = data::parse(&text, Path::new(ARRAYS), &cols, &s.units).map_err(|e| renamed(e, qname, mname, &joints))?;
        Ok((campaign, text))
    }
}

/// An error of the CSV reader at line L (row L - 1 of the arrays) and a column, renamed to
/// the array and its row and column.
fn renamed(e: Error, qname: &str, mname: &str, joints: &[String]) -> Error {
    let location = e.location().clone();
    if location.file.as_deref() != Some(Path::new(ARRAYS)) {
        return e;
    }
    let message = match &e {
        Error::Input { message, .. } | Error::Unsolvable { message, .. } => message.clone(),
    };
    let array = match &location.field {
        Some(f) if joints.contains(f) => qname,
        _ => mname,
    };
    let mut name = array.to_string();
    if let Some(l) = location.line.filter(|&l| l > 1) {
        name += &format!(", row {}", l - 1);
    }
    if let Some(f) = &location.field {
        name += &format!(", column `{f}`");
    }
    let at = Location::file(name);
    match e {
        Error::Input { .. } => Error::input(at, message),
        Error::Unsolvable { .. } => Error::unsolvable(at, message),
    }
}
