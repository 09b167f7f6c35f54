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

/// Reads a measurement CSV with the given columns. A single-block campaign is read once,
/// in blocks of whole lines (UTF-8 checked as [`read_text`] checks it, the errors the
/// same), each block's lines parsed in parallel pieces, so that memory holds the poses but
/// never the whole text. Files whose records a split after each `\n` may not keep (quoted
/// cells, `\r` in line ends, whose line numbers the CSV reader counts its own way; a blank
/// start) are checked first and read as one stream.
pub fn load(path: &Path, cols: &Columns, units: &Units) -> Result<Campaign> {
    if cols.mixed {
        let text = read_text(path)?;
        return parse(&text, path, cols, units);
    }
    if let Some(campaign) = load_in_blocks(path, cols, units)? {
        return Ok(campaign);
    }
    let blank = check_text(path)?;
    let file = std::fs::File::open(path).map_err(|e| Error::input(Location::file(path), format!("cannot read file: {e}")))?;
    parse_block(std::io::BufReader::with_capacity(1 << 16, file), blank, path, cols, units, 0)
}

/// Whether the CSV records of `text` are its lines (no quoted cell spans a line end or
/// holds a comma) and the CSV reader numbers them as the text's lines (no `\r`).
fn splits_at_line_ends(text: &str) -> bool {
    memchr::memchr2(b'"', b'\r', text.as_bytes()).is_none()
}

/// Most bytes of a block parsed as one parallel work item.
const PIECE_BYTES: usize = 256 << 10;
/// Fewest bytes of a parallel work item: below them, handing a piece to another thread
/// costs more than sharing its rows saves.
const MIN_PIECE_BYTES: usize = 16 << 10;

/// The piece size for `len` bytes of rows: two pieces per thread where the text is short
/// (a thousand-pose file is parsed by every core), [`PIECE_BYTES`] at most.
fn piece_bytes(len: usize) -> usize {
    (len / (2 * rayon::current_num_threads().max(1))).clamp(MIN_PIECE_BYTES, PIECE_BYTES)
}

/// [`load`]'s reading in blocks; `None` when the file must be read as one stream. Any
/// error waits for the check of the rest of the file: a byte that is not UTF-8 anywhere
/// is the error told, as when the whole file is checked first.
fn load_in_blocks(path: &Path, cols: &Columns, units: &Units) -> Result<Option<Campaign>> {
    use super::line_blocks::{Block, LineBlocks, Next};
    let mut blocks = LineBlocks::open(path)?;
    let mut block = match blocks.next_block()? {
        Next::Lines(b) if !b.text.trim().is_empty() && splits_at_line_ends(&b.text) => b,
        _ => return Ok(None),
    };
    let read = (|| {
        let (rdr, headers) = open_csv(&block.text, path)?;
        let mut from = rdr.position().byte() as usize;
        drop(rdr);
        let (schema, warnings) = RowSchema::new(headers, path, cols, units, 0)?;
        let (mut poses, mut rows) = (Vec::new(), 0);
        loop {
            let text = &block.text[from..];
            let first_line = block.first_line + memchr::memchr_iter(b'\n', &block.text.as_bytes()[..from]).count();
            // The next block is read (and checked to be UTF-8) while this one is parsed.
            let (parsed, next) = rayon::join(
                || schema.parse_pieces(text, piece_bytes(text.len()), first_line, rows, &mut poses),
                || blocks.next_block(),
            );
            // A block that cannot be read or is not UTF-8 is told before a parse error in
            // this one (as when the whole file is checked first).
            let next = next?;
            rows += parsed?;
            blocks.recycle(std::mem::replace(
                &mut block,
                Block {
                    text: String::new(),
                    first_line: 0,
                },
            ));
            block = match next {
                Next::Lines(b) if splits_at_line_ends(&b.text) => b,
                Next::End => break,
                _ => return Ok(None),
            };
            from = 0;
        }
        finish(poses, warnings, path).map(Some)
    })();
    match read {
        Err(e) => Err(blocks.error_in_rest().unwrap_or(e)),
        ok => ok,
    }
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
    if blank {
        return Err(Error::input(
            Location::file(path).line(1),
            "the file is empty (expected a header row and one row per pose)",
        ));
    }
    let (mut rdr, headers) = open_csv_reader(text, path)?;
    let (schema, warnings) = RowSchema::new(headers, path, cols, units, block)?;
    let mut poses = Vec::new();
    let mut rec = csv::StringRecord::new();
    for row in 0.. {
        match rdr.read_record(&mut rec) {
            Ok(true) => {}
            Ok(false) => break,
            Err(e) => return Err(row_error(path, row, &e)),
        }
        let line = rec.position().map(|p| p.line() as usize).unwrap_or(row + 2);
        schema.push_poses(&rec, row, line, &mut poses)?;
    }
    finish(poses, warnings, path)
}

/// The campaign of the poses read (an error if there are none).
fn finish(mut poses: Vec<PoseRecord>, warnings: Vec<String>, path: &Path) -> Result<Campaign> {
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

/// A header row resolved against the setup: which cells of a row give the joint readings
/// and each record's reading (columns looked up by name), and the units they are in.
struct RowSchema<'a> {
    headers: csv::StringRecord,
    path: &'a Path,
    kind: &'static dyn LoopKind,
    joint_types: &'a [JointType],
    units: &'a Units,
    block: usize,
    q_cols: Vec<usize>,
    /// One per record a row gives (a marker, or the row).
    records: Vec<ReadingCells>,
    id_col: Option<usize>,
    target_col: Option<usize>,
    joint_col: Option<usize>,
    /// Backlash direction columns (joint, column).
    dir_cols: Vec<(usize, usize)>,
}

impl<'a> RowSchema<'a> {
    /// The schema of `headers` for the only block of `cols` (numbered `block`), and the
    /// warnings about columns it does not read.
    fn new(headers: csv::StringRecord, path: &'a Path, cols: &'a Columns, units: &'a Units, block: usize) -> Result<(Self, Vec<String>)> {
        let kind = cols.blocks[0].1;
        let joint_types = &cols.joint_types;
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
        Ok((
            RowSchema {
                headers,
                path,
                kind,
                joint_types,
                units,
                block,
                q_cols,
                records,
                id_col,
                target_col,
                joint_col,
                dir_cols,
            },
            warnings,
        ))
    }

    /// Appends the pose records of data row `row` (0-based; its number is the default
    /// id), `rec`, at `line`.
    fn push_poses(&self, rec: &(impl Cells + ?Sized), row: usize, line: usize, poses: &mut Vec<PoseRecord>) -> Result<()> {
        let (headers, path, units, kind, joint_types) = (&self.headers, self.path, self.units, self.kind, self.joint_types);
        let (q_cols, records, id_col, target_col, joint_col, block) = (
            &self.q_cols,
            &self.records,
            self.id_col,
            self.target_col,
            self.joint_col,
            self.block,
        );
        let at = |name: &str| Location::file(path).line(line).field(name);
        // Cells trimmed (the parallel reader leaves that to here).
        let rec = |c: usize| rec.cell(c).map(str::trim);
        let cell = |c: usize, unit: ColumnUnit| -> Result<f64> {
            let name = &headers[c];
            let s = rec(c).unwrap_or("");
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
            .and_then(rec)
            .map(Label::from)
            .unwrap_or_else(|| (row + 1).to_compact_string());
        let target = target_col.and_then(rec).filter(|s| !s.is_empty()).map(Box::from);
        let joint = match joint_col.and_then(rec).filter(|s| !s.is_empty()) {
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
        for &(j, c) in &self.dir_cols {
            let s = rec(c).unwrap_or("");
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
        Ok(())
    }

    /// Parses data rows `text` (whole lines, the first at `first_line`; `first_row` rows
    /// before them) in parallel pieces of about `piece_bytes`, appending their poses in file order; returns the
    /// rows read. The first error in the file's order is the one returned.
    fn parse_pieces(
        &self,
        text: &str,
        piece_bytes: usize,
        first_line: usize,
        first_row: usize,
        poses: &mut Vec<PoseRecord>,
    ) -> Result<usize> {
        use rayon::prelude::*;
        let pieces = super::line_blocks::pieces(text, piece_bytes);
        let mut lines: Vec<usize> = pieces
            .par_iter()
            .map(|p| memchr::memchr_iter(b'\n', p.as_bytes()).count())
            .collect();
        let mut line = first_line;
        for n in lines.iter_mut() {
            (*n, line) = (line, line + *n);
        }
        let parsed: Vec<Result<(Vec<PoseRecord>, usize)>> = pieces
            .par_iter()
            .zip(&lines)
            .map(|(piece, &line)| self.parse_piece(piece, line))
            .collect();
        let mut rows = 0;
        for piece in parsed {
            let (mut piece_poses, piece_rows) = piece?;
            if self.id_col.is_none() && first_row + rows > 0 {
                // Default ids count the file's rows, not the piece's.
                let per_row = self.records.len().max(1);
                for (k, p) in piece_poses.iter_mut().enumerate() {
                    p.id = (first_row + rows + k / per_row + 1).to_compact_string();
                }
            }
            poses.append(&mut piece_poses);
            rows += piece_rows;
        }
        Ok(rows)
    }

    /// The poses and row count of data rows `piece` (whole lines, the first at `line`).
    /// Pieces come from blocks in which no cell is quoted and no line ends in `\r`
    /// ([`splits_at_line_ends`]), so the records are the lines that are not empty and their
    /// cells the text between commas: split here directly, as the `csv` crate's reader
    /// would (its byte-wise state machine, made for quotes, took a fifth of the reading).
    /// A record is numbered as that reader numbers it: by the line after the previous
    /// record's (a record after empty lines by the first of them).
    fn parse_piece(&self, piece: &str, line: usize) -> Result<(Vec<PoseRecord>, usize)> {
        let mut poses = Vec::with_capacity(piece.len() / 64);
        let mut cells: Vec<&str> = Vec::with_capacity(self.headers.len());
        let (mut rows, mut after_previous) = (0, line);
        let text = piece.strip_suffix('\n').unwrap_or(piece);
        for (k, record) in text.split('\n').enumerate() {
            if record.is_empty() {
                continue;
            }
            cells.clear();
            split_cells(record, &mut cells);
            let at = after_previous;
            after_previous = line + k + 1;
            if cells.len() != self.headers.len() {
                return Err(unequal_lengths(self.path, at, cells.len(), self.headers.len()));
            }
            self.push_poses(&cells[..], rows, at, &mut poses)?;
            rows += 1;
        }
        poses.shrink_to_fit();
        Ok((poses, rows))
    }
}

/// Appends the comma-separated cells of `record` to `cells`. One loop over the bytes: a
/// cell is about twenty, where `str::split`'s memchr set-up per cell cost five times as
/// many instructions.
fn split_cells<'t>(record: &'t str, cells: &mut Vec<&'t str>) {
    let mut start = 0;
    for (i, &b) in record.as_bytes().iter().enumerate() {
        if b == b',' {
            cells.push(&record[start..i]);
            start = i + 1;
        }
    }
    cells.push(&record[start..]);
}

/// A row's cells by column (a `csv` record, or cells split by [`RowSchema::parse_piece`]).
trait Cells {
    fn cell(&self, c: usize) -> Option<&str>;
}

impl Cells for csv::StringRecord {
    fn cell(&self, c: usize) -> Option<&str> {
        self.get(c)
    }
}

impl Cells for [&str] {
    fn cell(&self, c: usize) -> Option<&str> {
        self.get(c).copied()
    }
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
    match e.kind() {
        csv::ErrorKind::UnequalLengths { expected_len, len, .. } => unequal_lengths(path, line, *len as usize, *expected_len as usize),
        _ => Error::input(Location::file(path).line(line), format!("malformed CSV row: {e}")),
    }
}

/// The error of a row at `line` with `len` fields where the header row has `expected`.
fn unequal_lengths(path: &Path, line: usize, len: usize, expected: usize) -> Error {
    Error::input(
        Location::file(path).line(line),
        format!(
            "the row has {len} field{} but the header row has {expected} (a row cut short, or a stray comma?)",
            if len == 1 { "" } else { "s" }
        ),
    )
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

    /// The text's poses (or error) read in pieces of `size` bytes, as [`load_in_blocks`]
    /// reads one block.
    fn parse_in_pieces(text: &str, size: usize, c: &Columns) -> Result<Vec<PoseRecord>> {
        let path = Path::new("d.csv");
        let units = Units::default();
        let (rdr, headers) = open_csv(text, path)?;
        let from = rdr.position().byte() as usize;
        let (schema, _) = RowSchema::new(headers, path, c, &units, 0)?;
        let mut poses = Vec::new();
        let line = 1 + text[..from].matches('\n').count();
        // Two calls, as two blocks: rows and lines carry over.
        let half = super::super::line_blocks::record_end_after(text.as_bytes(), from).unwrap_or(text.len());
        let rows = schema.parse_pieces(&text[from..half], size, line, 0, &mut poses)?;
        schema.parse_pieces(&text[half..], size, 1 + text[..half].matches('\n').count(), rows, &mut poses)?;
        finish(poses, Vec::new(), path).map(|c| c.poses)
    }

    /// Pieces cut anywhere give the poses, lines, default ids and first error of one
    /// reader over the whole text: blank lines, cells with
    /// spaces, short rows, bad numbers.
    #[test]
    fn pieces_read_as_one_stream() {
        let texts = [
            "q1,q2,x,y,z\n0,0,1,2,3\n0.1,0.2,1,2,3\n\n0.3 , 0.4,1,2,3\n0,0,4,5,6",
            "id,q1,q2,x,y,z\n\n\na,0,0,1,2,3\nb,0,0,1,2,3\n\nc,0.5,0.5,1,2,3\n",
            "q1,q2,x,y,z\n0,0,1,2,3\n0,0,1,2\n0,0,1,2,3\n",
            "q1,q2,x,y,z\n0,0,1,2,3\n\n0,0,1,2,3,4\n",
            "q1,q2,x,y,z\n0,0,1,2,3\n0,0,1,2,inf\n0,0,1,2,3\n",
            "q1,q2,x,y,z\n0,0,1,2,3\n  \n0,0,1,2,3\n",
            "q1,q2,x,y,z\n0,0,1,2,3\n0,0,1,2,3,\n",
            "q1,q2,x,y,z\n0,0,1,2,3\n\n\n0,0,1,,3\n",
        ];
        let c = cols(&Position, 2);
        for text in texts {
            let whole = parse(text, Path::new("d.csv"), &c, &Units::default()).map(|c| c.poses);
            for size in [1, 2, 3, 5, 8, 13, 1000] {
                let pieces = parse_in_pieces(text, size, &c);
                match (&whole, &pieces) {
                    (Ok(a), Ok(b)) => assert_eq!(a, b, "{text:?} in pieces of {size}"),
                    (Err(a), Err(b)) => assert_eq!(a.to_string(), b.to_string(), "{text:?} in pieces of {size}"),
                    _ => panic!("{text:?} in pieces of {size}: {whole:?} against {pieces:?}"),
                }
            }
        }
    }

    /// A file over several blocks reads as its text does; a byte that is not UTF-8 is the
    /// error told even after a bad cell earlier in the file, as when the file is checked
    /// first.
    #[test]
    fn files_read_in_blocks_as_their_text() {
        let dir = std::env::temp_dir().join(format!("loopcal-blocks-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("d.csv");
        let c = cols(&Position, 2);
        let mut text = String::from("q1,q2,x,y,z\n");
        let mut k = 0u64;
        while text.len() < 2 * super::super::line_blocks::BLOCK_BYTES + 1000 {
            k += 1;
            text.push_str(&format!("{},{},{},2,3\n", k % 7, k as f64 * 1e-3, k));
        }
        std::fs::write(&path, &text).unwrap();
        let read = load(&path, &c, &Units::default()).unwrap();
        assert_eq!(read.poses.len() as u64, k);
        assert_eq!(read.poses, parse(&text, &path, &c, &Units::default()).unwrap().poses);
        assert_eq!(read.poses.last().unwrap().id, k.to_string());
        assert_eq!(read.poses.last().unwrap().line(), k as usize + 1);
        // A bad cell in the first block, a byte that is not UTF-8 in the third.
        let mut bytes = text.clone().into_bytes();
        bytes[20] = b'#';
        bytes.extend_from_slice(b"0,0,1,\xff,3\n");
        std::fs::write(&path, &bytes).unwrap();
        let e = load(&path, &c, &Units::default()).unwrap_err().to_string();
        assert!(
            e.contains(&format!("line {}", k + 2)) && e.contains("not UTF-8") && e.contains("column 7"),
            "{e}"
        );
        bytes.truncate(text.len());
        std::fs::write(&path, &bytes).unwrap();
        let e = load(&path, &c, &Units::default()).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("is not a number"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
