//! A calibration campaign as the numerical layers see it: per pose, the joint readings and
//! the instrument's reading, in SI units. What the reading's values mean is up to the loop
//! kind of the pose's block (see [`crate::loops::LoopKind`]); `io` fills these from files.
//!
//! A campaign may hold millions of poses, so a pose keeps its numbers inline: joint
//! readings and reading values in small vectors (the `smallvec` crate) that allocate only
//! past [`INLINE_JOINTS`] and [`INLINE_VALUES`], and its id in a short string (the
//! `compact_str` crate) that allocates only past 24 bytes.

/// Joint readings a pose holds without a heap allocation.
pub const INLINE_JOINTS: usize = 6;
/// Reading values a pose holds without a heap allocation (a tool point).
pub const INLINE_VALUES: usize = 3;

/// A pose's joint readings (SI): a vector of `f64` inline up to [`INLINE_JOINTS`].
pub type Joints = smallvec::SmallVec<[f64; INLINE_JOINTS]>;
/// A reading's values (SI): a vector of `f64` inline up to [`INLINE_VALUES`].
pub type Values = smallvec::SmallVec<[f64; INLINE_VALUES]>;
/// A pose's id: a string inline up to 24 bytes.
pub type Label = compact_str::CompactString;

/// An instrument reading: the values of a loop kind's CSV columns, in SI units and in the
/// kind's own order (empty for a passive constraint).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Reading {
    /// The values.
    pub values: Values,
}

impl Reading {
    /// A reading of these values (held inline when they are few).
    pub fn new(values: Vec<f64>) -> Self {
        // `from_vec` would keep a short vector's heap buffer.
        Reading {
            values: if values.len() <= INLINE_VALUES {
                Values::from_slice(&values)
            } else {
                Values::from_vec(values)
            },
        }
    }
    /// No reading (a passive constraint).
    pub fn none() -> Self {
        Reading::default()
    }
}

/// One pose: joint readings and the instrument's reading.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseRecord {
    /// Identifier (the `id` column, or the 1-based row number).
    pub id: Label,
    /// 1-based line in the file (0 for poses not read from a file); [`PoseRecord::line`]
    /// as a `usize`.
    pub line: u32,
    /// Joint readings (SI).
    pub q: Joints,
    /// The instrument's reading.
    pub reading: Reading,
    /// Which tool (marker point) was measured: index into the setup's markers.
    pub tool: usize,
    /// Which block of a mixed campaign the pose belongs to (0 for a single-kind campaign).
    pub block: usize,
    /// The commanded target this pose visits (the `target` column): poses sharing one are
    /// repeated visits of the same command (ISO 9283 accuracy and repeatability).
    pub target: Option<Box<str>>,
    /// The joint (0-based) that moves alone in this pose's sweep (the `joint` column, 1-based
    /// in the file), for circle point analysis.
    pub joint: Option<u16>,
    /// The direction each joint last moved in (the `dir{i}` columns, for backlash terms;
    /// none known for other campaigns). Not a noisy reading: errors-in-variables
    /// estimators do not correct it.
    pub dirs: crate::model::Directions,
}

impl PoseRecord {
    /// A pose `id` at file line `line` (0: not read from a file), joint readings `q` and
    /// instrument reading `reading`: the first tool, the first block, no target, no sweep
    /// joint, no known directions.
    pub fn new(id: impl Into<Label>, line: u32, q: impl Into<Joints>, reading: Reading) -> Self {
        PoseRecord {
            id: id.into(),
            line,
            q: q.into(),
            reading,
            tool: 0,
            block: 0,
            target: None,
            joint: None,
            dirs: Default::default(),
        }
    }
    /// [`PoseRecord::line`] as a `usize`.
    pub fn line(&self) -> usize {
        self.line as usize
    }
    /// [`PoseRecord::joint`] as a `usize`.
    pub fn joint(&self) -> Option<usize> {
        self.joint.map(usize::from)
    }
}

/// The measurement rows of `poses`: runs of consecutive records of one row of the file
/// (the same `line`, `block`, `id` and joint reading; one record per marker, see
/// [`PoseRecord`]). A row has one joint reading, so its markers' records share its noise:
/// the estimators that model joint noise treat a row as one unit (an elimination unit of
/// [`crate::estimate::implicit_loop`], a whitening unit of
/// [`crate::problem::input_noise_weights`]). A record from no file (`line` 0) is a row of
/// its own.
pub fn measurement_rows(poses: &[PoseRecord]) -> Vec<std::ops::Range<usize>> {
    let same = |a: &PoseRecord, b: &PoseRecord| {
        a.line > 0
            && a.line == b.line
            && a.block == b.block
            && a.id == b.id
            && a.q.len() == b.q.len()
            && a.q.iter().zip(b.q.iter()).all(|(x, y)| x.to_bits() == y.to_bits())
    };
    let mut out = Vec::new();
    let mut start = 0;
    for i in 1..=poses.len() {
        if i == poses.len() || !same(&poses[start], &poses[i]) {
            out.push(start..i);
            start = i;
        }
    }
    out
}

/// How well the calibration frame's markers fit each row's measured points, when pose data
/// are given as marker points (rigid registration residuals, m).
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct MarkerFit {
    /// Rows registered.
    pub rows: usize,
    /// Markers per row.
    pub markers: usize,
    /// RMS over every marker of every row of the 3-D distance between the measured and the
    /// registered marker.
    pub rms: f64,
    /// The largest row RMS, and its line.
    pub max: f64,
    /// Line of the largest.
    pub max_line: usize,
}

/// A measurement file's poses.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Campaign {
    /// The poses in file order.
    pub poses: Vec<PoseRecord>,
    /// Warnings (unknown columns).
    pub warnings: Vec<String>,
    /// The marker registration's residuals, for pose data given as marker points.
    pub marker_fit: Option<MarkerFit>,
}

impl Campaign {
    /// A campaign of these poses, without warnings.
    pub fn of(poses: Vec<PoseRecord>) -> Self {
        Campaign {
            poses,
            warnings: vec![],
            marker_fit: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pose stays small: the backlash directions add 8 bytes (two bit sets) to the
    /// 152 bytes of the readings, id, line, tool, block, target and sweep joint.
    #[test]
    fn a_pose_record_is_at_most_160_bytes() {
        eprintln!("PoseRecord: {} bytes", std::mem::size_of::<PoseRecord>());
        assert!(std::mem::size_of::<PoseRecord>() <= 160);
        assert_eq!(std::mem::size_of::<crate::model::Directions>(), 8);
    }
}
