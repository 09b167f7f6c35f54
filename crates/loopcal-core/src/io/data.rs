//! Measurement CSV files: a header row, then one row per pose, columns matched by name.
//! Which columns a reading has, and how its values become a reading, is the loop kind's
//! ([`crate::loops::LoopKind::columns`], [`crate::loops::LoopKind::reading`]); values are
//! converted to SI with the setup's [`Units`].

use std::path::Path;

use compact_str::ToCompactString;

use super::toml_errors::{check_text, read_text};
use super::units::Units;
use crate::campaign::{Campaign, Joints, Label, PoseRecord, Reading};
use crate::error::{Error, Location, Result};
use crate::loops::{registry, ColumnUnit, LoopKind};
use crate::model::{Directions, JointType};

/// What a measurement file must hold.
#[derive(Clone)]
pub struct Columns {
    /// Joint reading columns (`q1..qn` or URDF joint names).
    pub joints: Vec<String>,
    /// Joint types, for units.
    pub joint_types: Vec<JointType>,
    /// Markers used (1-based); one record per marker per row for kinds that measure points.
    pub markers: Vec<usize>,
    /// The blocks (name, kind); a row's block is its `block` column in a mixed campaign.
    pub blocks: Vec<(String, &'static dyn LoopKind)>,
    /// Whether the campaign mixes blocks (rows name theirs in a `block` column).
    pub mixed: bool,
    /// Direction columns (joint, 0-based, and column: `dir{i}`, `dir.J`) of the robot's
    /// backlash terms: each row gives +1 or -1, the direction the joint last moved in.
    pub dirs: Vec<(usize, String)>,
}

impl Columns {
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

/// Reads a measurement CSV with the given columns. A single-block campaign is read as a
/// stream (checked first as [`read_text`] checks it), so that memory holds the poses but
/// never the whole text.
pub fn load(path: &Path, cols: &Columns, units: &Units) -> Result<Campaign> {
    if cols.mixed {
        let text = read_text(path)?;
        return parse(&text, path, cols, units);
    }
    let blank = check_text(path)?;
    let file = std::fs::File::open(path).map_err(|e| Error::input(Location::file(path), format!("cannot read file: {e}")))?;
    parse_block(std::io::BufReader::with_capacity(1 << 16, file), blank, path, cols, units, 0)
}

/// Parses measurement CSV text (see [`load`]). In a mixed campaign every row names its
/// block in the `block` column and carries that block's columns (others may be empty).
pub fn parse(text: &str, path: &Path, cols: &Columns, units: &Units) -> Result<Campaign> {
    if !cols.mixed {
        return parse_block(text.as_bytes(), text.trim().is_empty(), path, cols, units, 0);
    }
    let (mut rdr, headers) = open_csv(text, path)?;
    let Some(bcol) = headers.iter().position(|h| h == "block") else {
        return Err(Error::input(
            Location::file(path).line(1).field("block"),
            "missing column `block`: a mixed campaign names each row's block",
        ));
    };
    let names: Vec<&str> = cols.blocks.iter().map(|b| b.0.as_str()).collect();
    let mut rows: Vec<Vec<(usize, csv::StringRecord)>> = vec![Vec::new(); cols.blocks.len()];
    for (row, rec) in rdr.records().enumerate() {
        let rec = rec.map_err(|e| row_error(path, row, &e))?;
        let line = rec.position().map(|p| p.line() as usize).unwrap_or(row + 2);
        let name = rec.get(bcol).unwrap_or("");
        let Some(b) = names.iter().position(|n| *n == name) else {
            return Err(Error::input(
                Location::file(path).line(line).field("block"),
                format!("the row belongs to no block: {} is not one of {}", shown(name), names.join(", ")),
            ));
        };
        rows[b].push((line, rec));
    }
    // Other blocks' reading columns are not unknown.
    let known: Vec<String> = ["block", "target"]
        .map(String::from)
        .into_iter()
        .chain(["x", "y", "z"].map(String::from))
        .chain(
            registry::all()
                .iter()
                .flat_map(|k| k.columns().extra.iter().map(|c| c.name.to_string())),
        )
        .collect();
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
            blocks: vec![cols.blocks[b].clone()],
            mixed: false,
            ..cols.clone()
        };
        // Lines of the block's own text map back to the file's lines.
        let map = |l: usize| if l >= 2 { block_rows.get(l - 2).map_or(l, |r| r.0) } else { l };
        let c = parse_block(sub_text.as_bytes(), sub_text.trim().is_empty(), path, &sub_cols, units, b).map_err(|e| match e {
            Error::Input { mut location, message } => {
                location.line = location.line.map(map);
                Error::input(location, format!("{message} (block `{}`)", names[b]))
            }
            other => other,
        })?;
        poses.extend(c.poses.into_iter().map(|mut p| {
            p.line = to_line(map(p.line()));
            p
        }));
        warnings.extend(
            c.warnings
                .into_iter()
                .filter(|w| !known.iter().any(|k| w.ends_with(&format!("`{k}`")))),
        );
    }
    poses.sort_by_key(|p| (p.line, p.tool));
    warnings.sort();
    warnings.dedup();
    Ok(Campaign {
        poses,
        warnings,
        marker_fit: None,
    })
}

/// Where one record's reading comes from: per value, the column (or its default).
struct ReadingCells {
    /// (column index or default value, unit, name) per value of the reading.
    cells: Vec<(std::result::Result<usize, f64>, ColumnUnit, String)>,
}

/// Parses the rows of block `block` (the only block of `cols`) from `text`, `blank` when it
/// is empty or blank.
fn parse_block(text: impl std::io::Read, blank: bool, path: &Path, cols: &Columns, units: &Units, block: usize) -> Result<Campaign> {
    let kind = cols.blocks[0].1;
    let joint_types = &cols.joint_types;
    if blank {
        return Err(Error::input(
            Location::file(path).line(1),
            "the file is empty (expected a header row and one row per pose)",
        ));
    }
    let (mut rdr, headers) = open_csv_reader(text, path)?;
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
    // Per marker (kinds that measure tool points) or once per row: the reading's cells.
    let spec = kind.columns();
    let markers: &[usize] = if spec.marker_point { &cols.markers } else { &[1] };
    let mut records: Vec<ReadingCells> = Vec::new();
    for &k in markers {
        let mut cells = Vec::new();
        if spec.marker_point {
            for c in Columns::marker_columns(k, &headers) {
                cells.push((Ok(need(&c)?), ColumnUnit::Length, c));
            }
        }
        for c in spec.extra {
            let at = match (col(c.name), c.default) {
                (Some(i), _) => Ok(i),
                (None, Some(d)) => Err(d),
                (None, None) => Ok(need(c.name)?),
            };
            cells.push((at, c.unit, c.name.to_string()));
        }
        for c in spec.per_joint {
            for (j, t) in joint_types.iter().enumerate() {
                let name = format!("{}{}", c.name, j + 1);
                let unit = match (c.unit, t) {
                    (ColumnUnit::Joint, JointType::Revolute) => ColumnUnit::Angle,
                    (ColumnUnit::Joint, JointType::Prismatic) => ColumnUnit::Length,
                    (u, _) => u,
                };
                cells.push((Ok(need(&name)?), unit, name));
            }
        }
        records.push(ReadingCells { cells });
    }
    let mut dir_cols = Vec::with_capacity(cols.dirs.len());
    for (j, name) in &cols.dirs {
        let c = col(name).ok_or_else(|| {
            Error::input(
                Location::file(path).line(1).field(name),
                format!(
                    "missing column `{name}`: the backlash of joint {} needs the direction it last moved in (+1 or -1) per row",
                    j + 1
                ),
            )
        })?;
        dir_cols.push((*j, c));
    }
    let id_col = col("id");
    let target_col = col("target");
    let joint_col = col("joint");
    let used: Vec<usize> = records.iter().flat_map(|r| r.cells.iter().filter_map(|c| c.0.ok())).collect();
    for (c, h) in headers.iter().enumerate() {
        if !q_cols.contains(&c)
            && !used.contains(&c)
            && Some(c) != id_col
            && Some(c) != target_col
            && Some(c) != joint_col
            && !dir_cols.iter().any(|d| d.1 == c)
            && !is_marker_column(h)
        {
            warnings.push(format!("{}: ignoring unknown column `{h}`", path.display()));
        }
    }
    let mut poses = Vec::new();
    for (row, rec) in rdr.records().enumerate() {
        let rec = rec.map_err(|e| row_error(path, row, &e))?;
        let line = rec.position().map(|p| p.line() as usize).unwrap_or(row + 2);
        let at = |name: &str| Location::file(path).line(line).field(name);
        let cell = |c: usize, unit: ColumnUnit| -> Result<f64> {
            let name = &headers[c];
            let s = rec.get(c).unwrap_or("");
            if let ColumnUnit::Label(what) = unit {
                return s
                    .parse::<usize>()
                    .map(|v| v as f64)
                    .map_err(|_| Error::input(at(name), format!("{} is not a {what} (0, 1, 2, ...)", shown(s))));
            }
            let v: f64 = s
                .parse()
                .map_err(|_| Error::input(at(name), format!("{} is not a number", shown(s))))?;
            if !v.is_finite() {
                return Err(Error::input(at(name), format!("{} is not a finite number", shown(s))));
            }
            if v.abs() > super::MAX_MAGNITUDE {
                return Err(Error::input(
                    at(name),
                    format!("`{s}` is too large (at most {:e} in the file's units)", super::MAX_MAGNITUDE),
                ));
            }
            Ok(v * units.column(unit))
        };
        let q = q_cols
            .iter()
            .zip(joint_types)
            .map(|(&c, &t)| cell(c, ColumnUnit::Ratio).map(|v| v * units.joint(t)))
            .collect::<Result<Joints>>()?;
        let id = id_col
            .and_then(|c| rec.get(c))
            .map(Label::from)
            .unwrap_or_else(|| (row + 1).to_compact_string());
        let target = target_col.and_then(|c| rec.get(c)).filter(|s| !s.is_empty()).map(Box::from);
        let joint = match joint_col.and_then(|c| rec.get(c)).filter(|s| !s.is_empty()) {
            None => None,
            Some(s) => match s.parse::<usize>() {
                Ok(j) if (1..=q.len()).contains(&j) => u16::try_from(j - 1).ok(),
                _ => {
                    return Err(Error::input(
                        at("joint"),
                        format!("{} is not a joint number (1 to {})", shown(s), q.len()),
                    ))
                }
            },
        };
        let mut dirs = Directions::NONE;
        for &(j, c) in &dir_cols {
            let s = rec.get(c).unwrap_or("");
            match s.parse::<f64>() {
                Ok(v) if v == 1.0 || v == -1.0 => dirs.set(j, v),
                _ => {
                    return Err(Error::input(
                        at(&headers[c]),
                        format!("{} is not a direction (+1 or -1: the way joint {} last moved)", shown(s), j + 1),
                    ))
                }
            }
        }
        for (tool, r) in records.iter().enumerate() {
            let values = r
                .cells
                .iter()
                .map(|(c, unit, _)| match c {
                    Ok(c) => cell(*c, *unit),
                    Err(d) => Ok(*d),
                })
                .collect::<Result<Vec<f64>>>()?;
            let reading: Reading = kind.reading(values).map_err(|e| Error::input(at(e.column), e.message))?;
            poses.push(PoseRecord {
                id: id.clone(),
                line: to_line(line),
                q: q.clone(),
                reading,
                tool,
                block,
                target: target.clone(),
                joint,
                dirs,
            });
        }
    }
    if poses.is_empty() {
        return Err(Error::input(Location::file(path).line(2), "no data rows after the header row"));
    }
    poses.shrink_to_fit();
    Ok(Campaign {
        poses,
        warnings,
        marker_fit: None,
    })
}

/// A line number as a pose keeps it (saturating: no file loopcal reads has more lines).
fn to_line(line: usize) -> u32 {
    u32::try_from(line).unwrap_or(u32::MAX)
}

/// A CSV reader over `text` (cells trimmed) and its header row; `path` names the file in
/// the error when the header cannot be read.
pub(crate) fn open_csv<'a>(text: &'a str, path: &Path) -> Result<(csv::Reader<&'a [u8]>, csv::StringRecord)> {
    open_csv_reader(text.as_bytes(), path)
}

/// [`open_csv`] over any reader.
fn open_csv_reader<R: std::io::Read>(text: R, path: &Path) -> Result<(csv::Reader<R>, csv::StringRecord)> {
    let mut rdr = csv::ReaderBuilder::new().trim(csv::Trim::All).from_reader(text);
    let headers = rdr
        .headers()
        .map_err(|e| Error::input(Location::file(path).line(1), format!("cannot read the header row: {e}")))?
        .clone();
    check_header(&headers, path)?;
    Ok((rdr, headers))
}

/// The error of data row `row` (0-based) that the CSV reader could not read, at its line: a
/// row with another number of fields than the header says so (a file cut mid-row).
pub(crate) fn row_error(path: &Path, row: usize, e: &csv::Error) -> Error {
    let line = e.position().map_or(row + 2, |p| p.line() as usize);
    let message = match e.kind() {
        csv::ErrorKind::UnequalLengths { expected_len, len, .. } => format!(
            "the row has {len} field{} but the header row has {expected_len} (a row cut short, or a stray comma?)",
            if *len == 1 { "" } else { "s" }
        ),
        _ => format!("malformed CSV row: {e}"),
    };
    Error::input(Location::file(path).line(line), message)
}

/// A cell as a message quotes it: in backticks, control characters escaped, at most 40
/// characters; a cell over several lines is one that an unmatched `"` opened.
pub(crate) fn shown(cell: &str) -> String {
    let mut text: String = cell.chars().take(40).collect::<String>().escape_debug().to_string();
    if cell.chars().count() > 40 {
        text.push_str("...");
    }
    match cell.lines().count() {
        n if n > 1 => format!("`{text}` (a quoted cell over {n} lines: is a `\"` unmatched?)"),
        _ => format!("`{text}`"),
    }
}

/// A header row that cannot be the one loopcal reads: a comment, another separator, a
/// column named twice.
fn check_header(headers: &csv::StringRecord, path: &Path) -> Result<()> {
    let at = |field: &str| Location::file(path).line(1).field(field);
    let first = headers.get(0).unwrap_or("");
    if first.starts_with('#') {
        return Err(Error::input(
            Location::file(path).line(1),
            "the first line must be the header row (column names): comment lines are not read",
        ));
    }
    if headers.len() == 1 {
        if let Some(sep) = [';', '\t', ' '].into_iter().find(|c| first.contains(*c)) {
            let name = match sep {
                ';' => "`;`",
                '\t' => "tabs",
                _ => "spaces",
            };
            return Err(Error::input(
                Location::file(path).line(1),
                format!("the header row has one column: loopcal reads comma-separated values, and this file seems to use {name}"),
            ));
        }
    }
    if let Some(h) = headers.iter().find(|h| h.contains(['\n', '\r'])) {
        return Err(Error::input(
            Location::file(path).line(1),
            format!("a column name spans lines: {}", shown(h)),
        ));
    }
    for (i, h) in headers.iter().enumerate() {
        if h.is_empty() {
            continue;
        }
        if let Some(j) = headers.iter().skip(i + 1).position(|g| g == h) {
            return Err(Error::input(
                at(h),
                format!("column `{h}` appears twice (columns {} and {})", i + 1, i + j + 2),
            ));
        }
    }
    Ok(())
}

/// Marker-coordinate columns (`x3`, `y3`, `z3`, ...) are not "unknown": other markers.
fn is_marker_column(h: &str) -> bool {
    let mut c = h.chars();
    matches!(c.next(), Some('x' | 'y' | 'z')) && !c.as_str().is_empty() && c.as_str().chars().all(|d| d.is_ascii_digit())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::loops::{pose::Pose, position::Position};

    fn cols(kind: &'static dyn LoopKind, n: usize) -> Columns {
        Columns {
            joints: (1..=n).map(|j| format!("q{j}")).collect(),
            joint_types: vec![JointType::Revolute; n],
            markers: vec![1],
            blocks: vec![(kind.name().to_string(), kind)],
            mixed: false,
            dirs: Vec::new(),
        }
    }

    fn parse_pos(text: &str) -> Result<Campaign> {
        parse(text, Path::new("d.csv"), &cols(&Position, 2), &Units::default())
    }

    #[test]
    fn columns_match_by_name_in_any_order() {
        let c = parse_pos("z,q2,x,id,q1,y\n3,0.2,1,a,0.1,2\n").unwrap();
        assert_eq!(c.poses[0].q.as_slice(), [0.1, 0.2]);
        assert_eq!(c.poses[0].reading.values.as_slice(), [1.0, 2.0, 3.0]);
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
        let mut c = cols(&Position, 1);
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
        assert_eq!(campaign.poses[1].reading.values.as_slice(), [4.0, 5.0, 6.0]);
        assert!(campaign.warnings.is_empty(), "{:?}", campaign.warnings);
    }

    #[test]
    fn quaternion_far_from_unit_is_rejected() {
        let j = cols(&Pose, 1);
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
