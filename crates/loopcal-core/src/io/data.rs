//! Measurement CSV files: a header row, then one row per pose, columns matched by name.
//! Values are converted to SI with the setup's [`Units`].

use std::path::Path;

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use super::setup::{Kind, Units};
use crate::error::{Error, Location, Result};
use crate::model::serial::JointType;

/// How far a pose quaternion's norm may stray from 1 before the row is rejected.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// What the instrument measured at one pose.
#[derive(Debug, Clone, PartialEq)]
pub enum Measured {
    /// A tool point (m).
    Position(Vector3<f64>),
    /// A tool frame: position (m) and orientation.
    Pose(Vector3<f64>, UnitQuaternion<f64>),
}

impl Measured {
    /// The measured position.
    pub fn position(&self) -> Vector3<f64> {
        match self {
            Measured::Position(p) | Measured::Pose(p, _) => *p,
        }
    }
}

/// One pose: joint readings and the measurement.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseRecord {
    /// Identifier (the `id` column, or the 1-based row number).
    pub id: String,
    /// 1-based line in the file.
    pub line: usize,
    /// Joint readings (SI).
    pub q: Vec<f64>,
    /// The measurement.
    pub measured: Measured,
}

/// A measurement file.
#[derive(Debug, Clone, PartialEq)]
pub struct Campaign {
    /// The poses in file order.
    pub poses: Vec<PoseRecord>,
    /// Warnings (unknown columns).
    pub warnings: Vec<String>,
}

/// Reads a measurement CSV for an arm with joints `joint_types` and measurement `kind`.
pub fn load(path: &Path, kind: Kind, joint_types: &[JointType], units: &Units) -> Result<Campaign> {
    let text = super::setup::read_text(path)?;
    parse(&text, path, kind, joint_types, units)
}

/// Parses measurement CSV text (see [`load`]).
pub fn parse(text: &str, path: &Path, kind: Kind, joint_types: &[JointType], units: &Units) -> Result<Campaign> {
    if text.trim().is_empty() {
        return Err(Error::input(Location::file(path), "the file is empty (expected a header row and one row per pose)"));
    }
    let mut rdr = csv::ReaderBuilder::new().trim(csv::Trim::All).from_reader(text.as_bytes());
    let headers = rdr
        .headers()
        .map_err(|e| Error::input(Location::file(path).line(1), format!("cannot read the header row: {e}")))?
        .clone();
    let col = |name: &str| headers.iter().position(|h| h == name);
    let n = joint_types.len();
    // Joint columns: q1..qn must all be present, and no q{k} with k > n.
    let mut q_cols = Vec::with_capacity(n);
    for j in 1..=n {
        match col(&format!("q{j}")) {
            Some(c) => q_cols.push(c),
            None => {
                return Err(Error::input(
                    Location::file(path).line(1).field(format!("q{j}")),
                    format!("missing joint column `q{j}` (the setup has {n} joints)"),
                ))
            }
        }
    }
    let mut warnings = Vec::new();
    for h in headers.iter() {
        if let Some(k) = h.strip_prefix('q').and_then(|s| s.parse::<usize>().ok()) {
            if k > n || k == 0 {
                return Err(Error::input(
                    Location::file(path).line(1).field(h),
                    format!("joint column `{h}` does not match the setup, which has {n} joints"),
                ));
            }
        }
    }
    let wanted: &[&str] = match kind {
        Kind::Position => &["x", "y", "z"],
        Kind::Pose => &["x", "y", "z", "qw", "qx", "qy", "qz"],
    };
    let mut m_cols = Vec::new();
    for w in wanted {
        match col(w) {
            Some(c) => m_cols.push(c),
            None => {
                return Err(Error::input(
                    Location::file(path).line(1).field(*w),
                    format!("missing column `{w}` needed by a `{}` measurement", kind.name()),
                ))
            }
        }
    }
    let id_col = col("id");
    for (c, h) in headers.iter().enumerate() {
        if !q_cols.contains(&c) && !m_cols.contains(&c) && Some(c) != id_col {
            warnings.push(format!("{}: ignoring unknown column `{h}`", path.display()));
        }
    }
    let mut poses = Vec::new();
    for (row, rec) in rdr.records().enumerate() {
        let rec = rec.map_err(|e| {
            let line = e.position().map(|p| p.line() as usize).unwrap_or(row + 2);
            Error::input(Location::file(path).line(line), format!("malformed CSV row: {e}"))
        })?;
        let line = rec.position().map(|p| p.line() as usize).unwrap_or(row + 2);
        let cell = |c: usize| -> Result<f64> {
            let name = &headers[c];
            let s = rec.get(c).unwrap_or("");
            let v: f64 = s
                .parse()
                .map_err(|_| Error::input(Location::file(path).line(line).field(name), format!("`{s}` is not a number")))?;
            if !v.is_finite() {
                return Err(Error::input(Location::file(path).line(line).field(name), format!("`{s}` is not a finite number")));
            }
            Ok(v)
        };
        let q = q_cols
            .iter()
            .zip(joint_types)
            .map(|(&c, &t)| cell(c).map(|v| v * units.joint(t)))
            .collect::<Result<Vec<f64>>>()?;
        let p = Vector3::new(cell(m_cols[0])?, cell(m_cols[1])?, cell(m_cols[2])?) * units.length;
        let measured = match kind {
            Kind::Position => Measured::Position(p),
            Kind::Pose => {
                let quat = Quaternion::new(cell(m_cols[3])?, cell(m_cols[4])?, cell(m_cols[5])?, cell(m_cols[6])?);
                let norm = quat.norm();
                if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
                    return Err(Error::input(
                        Location::file(path).line(line).field("qw"),
                        format!("quaternion (qw, qx, qy, qz) has norm {norm:.6}, not 1 (tolerance {QUATERNION_NORM_TOLERANCE})"),
                    ));
                }
                Measured::Pose(p, UnitQuaternion::from_quaternion(quat))
            }
        };
        let id = id_col.and_then(|c| rec.get(c)).map(str::to_string).unwrap_or_else(|| (row + 1).to_string());
        poses.push(PoseRecord { id, line, q, measured });
    }
    if poses.is_empty() {
        return Err(Error::input(Location::file(path), "no data rows"));
    }
    Ok(Campaign { poses, warnings })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse_pos(text: &str) -> Result<Campaign> {
        parse(text, Path::new("d.csv"), Kind::Position, &[JointType::Revolute; 2], &Units::default())
    }

    #[test]
    fn columns_match_by_name_in_any_order() {
        let c = parse_pos("z,q2,x,id,q1,y\n3,0.2,1,a,0.1,2\n").unwrap();
        assert_eq!(c.poses[0].q, vec![0.1, 0.2]);
        assert_eq!(c.poses[0].measured.position(), Vector3::new(1.0, 2.0, 3.0));
        assert_eq!(c.poses[0].id, "a");
    }

    #[test]
    fn errors_name_line_and_column() {
        let e = parse_pos("q1,q2,x,y,z\n0,0,1,2,3\n0,nan,1,2,3\n").unwrap_err().to_string();
        assert!(e.contains("line 3") && e.contains("`q2`"), "{e}");
        let e = parse_pos("q1,q2,x,y\n0,0,1,2\n").unwrap_err().to_string();
        assert!(e.contains("missing column `z`"), "{e}");
        let e = parse_pos("q1,q2,q3,x,y,z\n0,0,0,1,2,3\n").unwrap_err().to_string();
        assert!(e.contains("q3") && e.contains("2 joints"), "{e}");
        let e = parse_pos("q1,x,y,z\n0,1,2,3\n").unwrap_err().to_string();
        assert!(e.contains("missing joint column `q2`"), "{e}");
        let e = parse_pos("q1,q2,x,y,z\n0,0,1,abc,3\n").unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("`abc` is not a number"), "{e}");
    }

    #[test]
    fn quaternion_far_from_unit_is_rejected() {
        let j = [JointType::Revolute];
        let e = parse("q1,x,y,z,qw,qx,qy,qz\n0,0,0,0,1.1,0,0,0\n", Path::new("p.csv"), Kind::Pose, &j, &Units::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("norm 1.1"), "{e}");
        assert!(parse("q1,x,y,z,qw,qx,qy,qz\n0,0,0,0,1.0001,0,0,0\n", Path::new("p.csv"), Kind::Pose, &j, &Units::default()).is_ok());
    }
}
