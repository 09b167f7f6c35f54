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
    /// A tool point and the unit direction of the tool z axis.
    Pose5(Vector3<f64>, Vector3<f64>),
    /// A measured length (m).
    Distance(f64),
    /// A touch of plane `id`.
    Plane(usize),
    /// Pan and tilt angles (rad).
    Angles(f64, f64),
    /// A passive constraint: no reading.
    Constraint,
}

impl Measured {
    /// The measured position, for kinds that measure one.
    pub fn position(&self) -> Option<Vector3<f64>> {
        match self {
            Measured::Position(p) | Measured::Pose(p, _) | Measured::Pose5(p, _) => Some(*p),
            _ => None,
        }
    }
}

/// How far a measured unit direction's norm may stray from 1.
pub const DIRECTION_NORM_TOLERANCE: f64 = 1e-3;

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
    /// Which tool (marker point) was measured: index into the setup's markers.
    pub tool: usize,
    /// Which block of a mixed campaign the row belongs to (0 for a single-kind campaign).
    pub block: usize,
}

/// A measurement file.
#[derive(Debug, Clone, PartialEq)]
pub struct Campaign {
    /// The poses in file order.
    pub poses: Vec<PoseRecord>,
    /// Warnings (unknown columns).
    pub warnings: Vec<String>,
}

/// What a measurement file must hold.
#[derive(Debug, Clone, PartialEq)]
pub struct Columns {
    /// Measurement kind.
    pub kind: Kind,
    /// Joint reading columns (`q1..qn` or URDF joint names).
    pub joints: Vec<String>,
    /// Joint types, for units.
    pub joint_types: Vec<JointType>,
    /// Markers used (1-based); one record per marker per row.
    pub markers: Vec<usize>,
    /// Blocks of a mixed campaign (name, kind), chosen per row by the `block` column;
    /// empty for a single-kind campaign.
    pub blocks: Vec<(String, Kind)>,
}

impl Columns {
    /// The columns a setup's calibration and validation files must have.
    pub fn of(setup: &super::setup::Setup) -> Self {
        Columns {
            kind: setup.measurement.kind,
            joints: setup.robot.joint_columns(),
            joint_types: setup.robot.joint_types(),
            markers: setup.markers.clone(),
            blocks: setup.measurement.blocks.iter().map(|b| (b.name.clone(), b.kind)).collect(),
        }
    }
    /// Position columns of marker `k`: plain `x, y, z` for marker 1 when present.
    fn marker_columns(k: usize, headers: &csv::StringRecord) -> [String; 3] {
        let plain = headers.iter().any(|h| h == "x");
        if k == 1 && plain {
            ["x".into(), "y".into(), "z".into()]
        } else {
            [format!("x{k}"), format!("y{k}"), format!("z{k}")]
        }
    }
}

/// Reads a measurement CSV with the given columns.
pub fn load(path: &Path, cols: &Columns, units: &Units) -> Result<Campaign> {
    let text = super::setup::read_text(path)?;
    parse(&text, path, cols, units)
}

/// Parses measurement CSV text (see [`load`]). In a mixed campaign every row names its
/// block in the `block` column and carries that block's columns (others may be empty).
pub fn parse(text: &str, path: &Path, cols: &Columns, units: &Units) -> Result<Campaign> {
    if cols.blocks.is_empty() {
        return parse_single(text, path, cols, units, 0);
    }
    let mut rdr = csv::ReaderBuilder::new().trim(csv::Trim::All).from_reader(text.as_bytes());
    let headers = rdr
        .headers()
        .map_err(|e| Error::input(Location::file(path).line(1), format!("cannot read the header row: {e}")))?
        .clone();
    let Some(bcol) = headers.iter().position(|h| h == "block") else {
        return Err(Error::input(
            Location::file(path).line(1).field("block"),
            "missing column `block`: a mixed campaign names each row's block",
        ));
    };
    let names: Vec<&str> = cols.blocks.iter().map(|b| b.0.as_str()).collect();
    let mut rows: Vec<Vec<(usize, csv::StringRecord)>> = vec![Vec::new(); cols.blocks.len()];
    for (row, rec) in rdr.records().enumerate() {
        let rec = rec.map_err(|e| Error::input(Location::file(path).line(row + 2), format!("malformed CSV row: {e}")))?;
        let line = rec.position().map(|p| p.line() as usize).unwrap_or(row + 2);
        let name = rec.get(bcol).unwrap_or("");
        let Some(b) = names.iter().position(|n| *n == name) else {
            return Err(Error::input(
                Location::file(path).line(line).field("block"),
                format!("the row belongs to no block: `{name}` is not one of {}", names.join(", ")),
            ));
        };
        rows[b].push((line, rec));
    }
    let mut poses = Vec::new();
    let mut warnings = Vec::new();
    for (b, block_rows) in rows.iter().enumerate() {
        if block_rows.is_empty() {
            continue;
        }
        let mut w = csv::Writer::from_writer(Vec::new());
        w.write_record(&headers).expect("in-memory CSV");
        for (_, r) in block_rows {
            w.write_record(r).expect("in-memory CSV");
        }
        let sub_text = String::from_utf8(w.into_inner().expect("in-memory CSV")).expect("UTF-8 in, UTF-8 out");
        let sub_cols = Columns {
            kind: cols.blocks[b].1,
            blocks: vec![],
            ..cols.clone()
        };
        // Lines of the block's own text map back to the file's lines.
        let map = |l: usize| if l >= 2 { block_rows.get(l - 2).map_or(l, |r| r.0) } else { l };
        let c = parse_single(&sub_text, path, &sub_cols, units, b).map_err(|e| match e {
            Error::Input { mut location, message } => {
                location.line = location.line.map(map);
                Error::input(location, format!("{message} (block `{}`)", names[b]))
            }
            other => other,
        })?;
        poses.extend(c.poses.into_iter().map(|mut p| {
            p.line = map(p.line);
            p
        }));
        // Other blocks' reading columns are not unknown.
        let known = [
            "block", "x", "y", "z", "qw", "qx", "qy", "qz", "ux", "uy", "uz", "distance", "plane", "pan", "tilt",
        ];
        warnings.extend(
            c.warnings
                .into_iter()
                .filter(|w| !known.iter().any(|k| w.ends_with(&format!("`{k}`")))),
        );
    }
    poses.sort_by_key(|p| (p.line, p.tool));
    warnings.sort();
    warnings.dedup();
    Ok(Campaign { poses, warnings })
}

/// Parses the rows of one block (`block`) of kind `cols.kind`.
fn parse_single(text: &str, path: &Path, cols: &Columns, units: &Units, block: usize) -> Result<Campaign> {
    let kind = cols.kind;
    let joint_types = &cols.joint_types;
    if text.trim().is_empty() {
        return Err(Error::input(
            Location::file(path),
            "the file is empty (expected a header row and one row per pose)",
        ));
    }
    let mut rdr = csv::ReaderBuilder::new().trim(csv::Trim::All).from_reader(text.as_bytes());
    let headers = rdr
        .headers()
        .map_err(|e| Error::input(Location::file(path).line(1), format!("cannot read the header row: {e}")))?
        .clone();
    let col = |name: &str| headers.iter().position(|h| h == name);
    let n = joint_types.len();
    // Joint columns must all be present; for q1..qn tables, no q{k} with k > n.
    let mut q_cols = Vec::with_capacity(n);
    for name in &cols.joints {
        match col(name) {
            Some(c) => q_cols.push(c),
            None => {
                return Err(Error::input(
                    Location::file(path).line(1).field(name),
                    format!("missing joint column `{name}` (the setup has {n} joints)"),
                ))
            }
        }
    }
    let mut warnings = Vec::new();
    let q_style = cols.joints.iter().enumerate().all(|(i, c)| *c == format!("q{}", i + 1));
    for h in headers.iter() {
        if let Some(k) = h.strip_prefix('q').and_then(|s| s.parse::<usize>().ok()) {
            if q_style && (k > n || k == 0) {
                return Err(Error::input(
                    Location::file(path).line(1).field(h),
                    format!("joint column `{h}` does not match the setup, which has {n} joints"),
                ));
            }
        }
    }
    let need = |w: &str| -> Result<usize> {
        col(w).ok_or_else(|| {
            Error::input(
                Location::file(path).line(1).field(w),
                format!("missing column `{w}` needed by a `{}` measurement", kind.name()),
            )
        })
    };
    // Per marker: the three position columns (and, for poses, the quaternion); other kinds
    // have their own reading columns, or none.
    let mut m_cols: Vec<Vec<usize>> = Vec::new();
    let markers: &[usize] = if kind.measures_positions() { &cols.markers } else { &[1] };
    for &k in markers {
        if !kind.measures_positions() {
            let mut v = Vec::new();
            match kind {
                Kind::Distance => v.push(need("distance")?),
                Kind::Theodolite => {
                    v.push(need("pan")?);
                    v.push(need("tilt")?);
                }
                Kind::Plane => {
                    if let Some(c) = col("plane") {
                        v.push(c);
                    }
                }
                _ => {}
            }
            m_cols.push(v);
            continue;
        }
        let mut v = Vec::new();
        for c in Columns::marker_columns(k, &headers) {
            v.push(need(&c)?);
        }
        if kind == Kind::Pose {
            for c in ["qw", "qx", "qy", "qz"] {
                v.push(need(c)?);
            }
        }
        if kind == Kind::Pose5 {
            for c in ["ux", "uy", "uz"] {
                v.push(need(c)?);
            }
        }
        m_cols.push(v);
    }
    let id_col = col("id");
    let used: Vec<usize> = m_cols.iter().flatten().cloned().collect();
    for (c, h) in headers.iter().enumerate() {
        let other_marker = !markers_column(h).is_empty();
        if !q_cols.contains(&c) && !used.contains(&c) && Some(c) != id_col && !other_marker {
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
                return Err(Error::input(
                    Location::file(path).line(line).field(name),
                    format!("`{s}` is not a finite number"),
                ));
            }
            Ok(v)
        };
        let q = q_cols
            .iter()
            .zip(joint_types)
            .map(|(&c, &t)| cell(c).map(|v| v * units.joint(t)))
            .collect::<Result<Vec<f64>>>()?;
        let id = id_col
            .and_then(|c| rec.get(c))
            .map(str::to_string)
            .unwrap_or_else(|| (row + 1).to_string());
        for (tool, mc) in m_cols.iter().enumerate() {
            let p = || -> Result<Vector3<f64>> { Ok(Vector3::new(cell(mc[0])?, cell(mc[1])?, cell(mc[2])?) * units.length) };
            let measured = match kind {
                Kind::Position => Measured::Position(p()?),
                Kind::Pose5 => {
                    let u = Vector3::new(cell(mc[3])?, cell(mc[4])?, cell(mc[5])?);
                    let norm = u.norm();
                    if (norm - 1.0).abs() > DIRECTION_NORM_TOLERANCE {
                        return Err(Error::input(
                            Location::file(path).line(line).field("ux"),
                            format!("direction (ux, uy, uz) has norm {norm:.6}, not 1 (tolerance {DIRECTION_NORM_TOLERANCE})"),
                        ));
                    }
                    Measured::Pose5(p()?, u / norm)
                }
                Kind::Distance => Measured::Distance(cell(mc[0])? * units.length),
                Kind::Theodolite => Measured::Angles(cell(mc[0])? * units.angle, cell(mc[1])? * units.angle),
                Kind::Plane => {
                    let id = match mc.first() {
                        Some(&c) => {
                            let s = rec.get(c).unwrap_or("");
                            s.parse::<usize>().map_err(|_| {
                                Error::input(
                                    Location::file(path).line(line).field("plane"),
                                    format!("`{s}` is not a plane id (0, 1, 2, ...)"),
                                )
                            })?
                        }
                        None => 0,
                    };
                    Measured::Plane(id)
                }
                Kind::Ballbar | Kind::Line | Kind::Point | Kind::LineOrientation | Kind::Hinge | Kind::Rigid => Measured::Constraint,
                Kind::Pose => {
                    let quat = Quaternion::new(cell(mc[3])?, cell(mc[4])?, cell(mc[5])?, cell(mc[6])?);
                    let norm = quat.norm();
                    if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
                        return Err(Error::input(
                            Location::file(path).line(line).field("qw"),
                            format!("quaternion (qw, qx, qy, qz) has norm {norm:.6}, not 1 (tolerance {QUATERNION_NORM_TOLERANCE})"),
                        ));
                    }
                    Measured::Pose(p()?, UnitQuaternion::from_quaternion(quat))
                }
            };
            poses.push(PoseRecord {
                id: id.clone(),
                line,
                q: q.clone(),
                measured,
                tool,
                block,
            });
        }
    }
    if poses.is_empty() {
        return Err(Error::input(Location::file(path), "no data rows"));
    }
    Ok(Campaign { poses, warnings })
}

/// Marker-coordinate columns (`x3`, `y3`, `z3`, ...) are not "unknown": other markers.
fn markers_column(h: &str) -> String {
    let mut c = h.chars();
    match c.next() {
        Some('x' | 'y' | 'z') if !c.as_str().is_empty() && c.as_str().chars().all(|d| d.is_ascii_digit()) => h.to_string(),
        _ => String::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cols(kind: Kind, n: usize) -> Columns {
        Columns {
            kind,
            joints: (1..=n).map(|j| format!("q{j}")).collect(),
            joint_types: vec![JointType::Revolute; n],
            markers: vec![1],
            blocks: vec![],
        }
    }

    fn parse_pos(text: &str) -> Result<Campaign> {
        parse(text, Path::new("d.csv"), &cols(Kind::Position, 2), &Units::default())
    }

    #[test]
    fn columns_match_by_name_in_any_order() {
        let c = parse_pos("z,q2,x,id,q1,y\n3,0.2,1,a,0.1,2\n").unwrap();
        assert_eq!(c.poses[0].q, vec![0.1, 0.2]);
        assert_eq!(c.poses[0].measured.position(), Some(Vector3::new(1.0, 2.0, 3.0)));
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
    fn several_markers_give_one_record_each() {
        let mut c = cols(Kind::Position, 1);
        c.markers = vec![1, 2];
        let campaign = parse(
            "q1,x1,y1,z1,x2,y2,z2,x3,y3,z3\n0.5,1,2,3,4,5,6,7,8,9\n",
            Path::new("m.csv"),
            &c,
            &Units::default(),
        )
        .unwrap();
        assert_eq!(campaign.poses.len(), 2);
        assert_eq!(campaign.poses[1].tool, 1);
        assert_eq!(campaign.poses[1].measured.position(), Some(Vector3::new(4.0, 5.0, 6.0)));
        assert!(campaign.warnings.is_empty(), "{:?}", campaign.warnings);
    }

    #[test]
    fn quaternion_far_from_unit_is_rejected() {
        let j = cols(Kind::Pose, 1);
        let e = parse(
            "q1,x,y,z,qw,qx,qy,qz\n0,0,0,0,1.1,0,0,0\n",
            Path::new("p.csv"),
            &j,
            &Units::default(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("norm 1.1"), "{e}");
        assert!(parse(
            "q1,x,y,z,qw,qx,qy,qz\n0,0,0,0,1.0001,0,0,0\n",
            Path::new("p.csv"),
            &j,
            &Units::default()
        )
        .is_ok());
    }
}
