//! `cpa` and `cpa+lm`: circle point analysis (seed 003, section 3.3; Mooring, Roth and
//! Driels, ch. 4). Each joint is swept alone ([`super::sweeps`]); per sweep and marker, a
//! total-least-squares plane and a circle in it (a line for a prismatic joint) give the
//! joint's screw axis ([`crate::geometry::circle`]); the axes give the DH/MDH parameters
//! ([`crate::model::axes`]). The nominal model serves only for its topology and to choose
//! among equivalent parameter sets, so a wrong nominal does no harm.
//!
//! The axes are brought to one reference configuration q* (per joint, the median of its
//! readings over the sweeps in which it stands still) by the product of exponentials:
//! with the twists ξ_k at q*, a pose at readings q is exp(ξ_1 (q_1 - q*_1)) ⋯
//! exp(ξ_n (q_n - q*_n)) times the pose at q*, so the axis of joint j measured at the
//! sweep's readings s moves back by the inverse of the first j - 1 factors (the identity
//! when the sweeps start from q*). Several sweeps or markers of one joint are combined at
//! q* by inverse-variance weights. The tool points at q* are the mean over every pose of
//! the measured point moved back by the whole product.
//!
//! Uncertainty: each axis's line coordinates carry the fit's covariance (directions and
//! points perpendicular to the axis, isotropic); each tool point its scatter over the poses
//! divided by sqrt(N); these propagate linearly through the conversion
//! ([`crate::model::axes::parameter_jacobian`]) to the parameters' covariance. Joint-reading
//! noise enters only through the fits' residuals, and the proximal axes' errors are not
//! propagated into the transport of sweeps made away from q*.

use std::f64::consts::PI;

use nalgebra::{DMatrix, Isometry3, Matrix2, Matrix4, Translation3, Unit, UnitQuaternion, Vector3, Vector4};

use super::ols::OrdinaryLeastSquares;
use super::sweeps::{rows, sweeps, Row};
use super::{AxisEstimate, DeriveInput, Derived, Estimator, Input, Report};
use crate::error::{Error, Location, Result, Source};
use crate::geometry::circle::{fit_circle, fit_line, AxisFit, PLANARITY_FACTOR};
use crate::geometry::fit::median;
use crate::geometry::rotation::perpendicular_pair;
use crate::geometry::rotation::rpy_of;
use crate::model::axes::{JointAxis, DIFFERENCE_STEP};
use crate::model::rebuild::Rebuildable;
use crate::model::JointType;
use crate::params::{Layout, Quantity};

/// The `cpa` estimator: the parameters derived from the axes are the answer.
#[derive(Debug)]
pub struct CirclePointAnalysis;

/// The `cpa+lm` estimator: the derived parameters start `lm` on the same data.
#[derive(Debug)]
pub struct CirclePointAnalysisThenLm;

impl Estimator for CirclePointAnalysis {
    fn name(&self) -> &'static str {
        "cpa"
    }
    /// Not called by the pipeline (the derived values are the answer): the start values.
    fn estimate(&self, input: &Input) -> Report {
        Report::at_start(input.problem)
    }
    fn derive(&self, input: &DeriveInput) -> Result<Option<Derived>> {
        derive(input).map(Some)
    }
    fn refines(&self) -> bool {
        false
    }
    fn sweeps(&self) -> bool {
        true
    }
}

impl Estimator for CirclePointAnalysisThenLm {
    fn name(&self) -> &'static str {
        "cpa+lm"
    }
    fn estimate(&self, input: &Input) -> Report {
        OrdinaryLeastSquares.estimate(input)
    }
    fn derive(&self, input: &DeriveInput) -> Result<Option<Derived>> {
        derive(input).map(Some)
    }
    fn sweeps(&self) -> bool {
        true
    }
}

/// Screw motion about (revolute) or along (prismatic) `axis` by `value`.
pub(super) fn motion_about(axis: &JointAxis, value: f64) -> Isometry3<f64> {
    match axis.joint_type {
        JointType::Revolute => {
            let r = UnitQuaternion::from_axis_angle(&Unit::new_normalize(axis.direction), value);
            Isometry3::from_parts(Translation3::from(axis.point - r * axis.point), r)
        }
        JointType::Prismatic => Isometry3::from_parts(Translation3::from(axis.direction * value), UnitQuaternion::identity()),
    }
}

/// exp(ξ_1 (q_1 - q*_1)) ⋯ exp(ξ_m (q_m - q*_m)) over the first `m` axes at q*.
fn motion(axes: &[JointAxis], q: &[f64], qstar: &[f64], m: usize) -> Isometry3<f64> {
    (0..m).fold(Isometry3::identity(), |t, k| t * motion_about(&axes[k], q[k] - qstar[k]))
}

/// An axis moved by `t`.
fn moved(axis: &JointAxis, t: &Isometry3<f64>) -> JointAxis {
    JointAxis {
        direction: t.rotation * axis.direction,
        point: (t * nalgebra::Point3::from(axis.point)).coords,
        ..*axis
    }
    .normalised()
}

trait Normalised {
    fn normalised(self) -> Self;
}

impl Normalised for JointAxis {
    fn normalised(mut self) -> Self {
        self.direction = self.direction.normalize();
        self
    }
}

/// One fit of a joint's sweep with one marker.
struct Fitted {
    fit: AxisFit,
    /// The sweep's readings (the moving joint's value is irrelevant).
    at: Vec<f64>,
}

/// A joint axis with the covariance of its line coordinates in the basis
/// [`perpendicular_pair`] of its direction, at its point (as [`AxisFit::covariance`]).
#[derive(Debug, Clone)]
pub(super) struct Line {
    pub(super) axis: JointAxis,
    pub(super) covariance: Matrix4<f64>,
}

impl Line {
    /// The line moved by a rigid motion, its covariance turned into the new basis.
    pub(super) fn moved(&self, t: &Isometry3<f64>) -> Line {
        let axis = moved(&self.axis, t);
        let from = perpendicular_pair(&self.axis.direction).map(|e| t.rotation * e);
        let to = perpendicular_pair(&axis.direction);
        let q = Matrix2::from_fn(|i, j| to[i].dot(&from[j]));
        let mut b = Matrix4::zeros();
        b.fixed_view_mut::<2, 2>(0, 0).copy_from(&q);
        b.fixed_view_mut::<2, 2>(2, 2).copy_from(&q);
        Line {
            axis,
            covariance: b * self.covariance * b.transpose(),
        }
    }
    /// The axis perturbed by line coordinates `x` (module [`AxisFit::covariance`] order).
    pub(super) fn perturbed(axis: &JointAxis, x: &Vector4<f64>) -> JointAxis {
        let [e1, e2] = perpendicular_pair(&axis.direction);
        JointAxis {
            direction: (axis.direction + e1 * x[0] + e2 * x[1]).normalize(),
            point: axis.point + e1 * x[2] + e2 * x[3],
            joint_type: axis.joint_type,
        }
    }
}

/// The measured point of a record, if its kind measures one.
fn point_of(input: &DeriveInput, r: &crate::campaign::PoseRecord) -> Option<Vector3<f64>> {
    input.loops.block(r).kind.measured_point(&r.reading)
}

/// What the arm is assembled from: the data, q* and the nominal arm; once the centre's
/// axes are known, every row's motion from q* by them, kept as prefix and suffix products
/// so that a difference in one axis recomputes one factor.
struct Assembly<'a> {
    input: &'a DeriveInput<'a>,
    all: &'a [Row<'a>],
    qstar: &'a [f64],
    nominal: Rebuildable<'a>,
    /// The layout of the rebuilt values.
    layout: Layout,
    carry: Option<Carry>,
}

/// The centre's axes and, per row, the products M_1 ⋯ M_j (`prefix[j]`, j = 0..=n) and
/// M_j ⋯ M_n (`suffix[j]`) of its motions M_k = exp(ξ_k (q_k - q*_k)).
struct Carry {
    axes: Vec<JointAxis>,
    prefix: Vec<Vec<Isometry3<f64>>>,
    suffix: Vec<Vec<Isometry3<f64>>>,
}

impl Carry {
    fn new(axes: &[JointAxis], all: &[Row], qstar: &[f64]) -> Carry {
        let n = axes.len();
        let (mut prefix, mut suffix) = (Vec::with_capacity(all.len()), Vec::with_capacity(all.len()));
        for r in all {
            let m: Vec<Isometry3<f64>> = (0..n).map(|k| motion_about(&axes[k], r.q()[k] - qstar[k])).collect();
            let mut p = vec![Isometry3::identity(); n + 1];
            let mut s = vec![Isometry3::identity(); n + 1];
            for k in 0..n {
                p[k + 1] = p[k] * m[k];
                s[n - 1 - k] = m[n - 1 - k] * s[n - k];
            }
            prefix.push(p);
            suffix.push(s);
        }
        Carry {
            axes: axes.to_vec(),
            prefix,
            suffix,
        }
    }
}

impl Assembly<'_> {
    /// The motion of row `ri` (readings `q`) from q* by `axes`: from the carried products
    /// when `axes` differ from the centre's in at most one axis.
    fn motion(&self, ri: usize, axes: &[JointAxis], q: &[f64]) -> Isometry3<f64> {
        if let Some(c) = &self.carry {
            let mut changed = (0..axes.len()).filter(|&k| axes[k] != c.axes[k]);
            match (changed.next(), changed.next()) {
                (None, _) => return c.prefix[ri][axes.len()],
                (Some(j), None) => return c.prefix[ri][j] * motion_about(&axes[j], q[j] - self.qstar[j]) * c.suffix[ri][j + 1],
                _ => {}
            }
        }
        motion(axes, q, self.qstar, axes.len())
    }

    /// Per tool, the measured points moved back to q* by the axes: their mean and the
    /// standard error of each coordinate of the mean.
    fn tool_points(&self, axes: &[JointAxis]) -> Vec<(Vector3<f64>, f64)> {
        (0..self.nominal.tools())
            .map(|t| {
                let at: Vec<Vector3<f64>> = self
                    .all
                    .iter()
                    .enumerate()
                    .filter_map(|(ri, r)| r.records.iter().find(|x| x.tool == t).map(|x| (ri, x)))
                    .filter_map(|(ri, r)| point_of(self.input, r).map(|p| (ri, r, p)))
                    .map(|(ri, r, p)| (self.motion(ri, axes, &r.q).inverse() * nalgebra::Point3::from(p)).coords)
                    .collect();
                let count = at.len().max(1) as f64;
                let mean = at.iter().sum::<Vector3<f64>>() / count;
                let scatter = (at.iter().map(|p| (p - mean).norm_squared()).sum::<f64>() / (3.0 * (count - 1.0).max(1.0))).sqrt();
                (mean, scatter / count.sqrt())
            })
            .collect()
    }

    /// The values of the arm of axes `axes` at q*, with the tool points moved back by them
    /// and shifted by `shift` (per tool), and the tool orientations where the kind measures
    /// them; `verify` checks that it reproduces them (the centre; not its differences).
    fn arm(&self, axes: &[JointAxis], shift: &[Vector3<f64>], verify: bool) -> Result<(Vec<f64>, Vec<String>)> {
        let points: Vec<Vector3<f64>> = self.tool_points(axes).iter().zip(shift).map(|(p, s)| p.0 + s).collect();
        let (mut values, mut notes) = self
            .nominal
            .rebuild(axes, self.qstar, &points, verify)
            .map_err(|e| Error::unsolvable(Location::of(Source::Calibration), format!("the measured axes give no arm: {e}")))?;
        if let Some(orientations) = tool_orientations(self.input, self.all, &|ri, q| self.motion(ri, axes, q), self.nominal.tools()) {
            let flange = self.nominal.flange(&values, self.qstar);
            for (t, (mean, _)) in orientations.into_iter().enumerate() {
                let rpy = rpy_of(&(flange.rotation.inverse() * mean));
                let prefix = self.nominal.tool_prefix(t);
                for (a, v) in ["roll", "pitch", "yaw"].iter().zip(rpy) {
                    if let Some(k) = self.layout.index_of(&format!("{prefix}.{a}")) {
                        values[k] = v;
                    }
                }
            }
            notes.push("tool orientation: the measured orientations moved back to q* and averaged".into());
        }
        Ok((values, notes))
    }
}

/// The derived values in `layout` (nominal where the arm has no such parameter), the
/// parameters the inputs move (beyond rounding), and their covariance sum_c col_c col_c^T var_c from the
/// first-order `columns` (d arm values / d input, the input's variance) over `arm_layout`.
pub(super) fn propagated(
    layout: &Layout,
    arm_layout: &Layout,
    centre: &[f64],
    columns: &[(Vec<f64>, f64)],
) -> (Vec<f64>, Vec<usize>, DMatrix<f64>) {
    let mut values = layout.nominal();
    let mut params = Vec::new();
    let mut rows_of = Vec::new();
    // A parameter fixed by the construction moves only by rounding in the differences:
    // propagated standard deviations below 1e-8 of the largest are taken as fixed.
    let std: Vec<f64> = (0..arm_layout.len())
        .map(|k| columns.iter().map(|(col, var)| col[k] * col[k] * var.max(0.0)).sum::<f64>().sqrt())
        .collect();
    let floor = 1e-8 * std.iter().cloned().fold(0.0, f64::max);
    for (k, p) in arm_layout.params.iter().enumerate() {
        let Some(at) = layout.index_of(&p.name) else { continue };
        values[at] = centre[k];
        if std[k] > floor {
            params.push(at);
            rows_of.push(k);
        }
    }
    let g = DMatrix::from_fn(rows_of.len(), columns.len(), |a, c| {
        columns[c].0[rows_of[a]] * columns[c].1.max(0.0).sqrt()
    });
    let covariance = &g * g.transpose();
    (values, params, covariance)
}

/// The circle point analysis of `input` (module documentation).
pub fn derive(input: &DeriveInput) -> Result<Derived> {
    let setup = Location::of(Source::Setup);
    let data = Location::of(Source::Calibration);
    let Some(nominal) = Rebuildable::of(input.robot) else {
        return Err(Error::input(
            setup.field("method.estimator"),
            Rebuildable::refusal(input.robot, "circle point analysis"),
        ));
    };
    if input.loops.blocks.len() != 1 || input.poses.iter().any(|p| point_of(input, p).is_none()) {
        return Err(Error::input(
            setup.field("measurement.kind"),
            "circle point analysis needs one `position` or `pose` measurement (a measured tool point per pose)",
        ));
    }
    let types: Vec<JointType> = nominal.joint_types();
    let n = types.len();
    let tools = nominal.tools();
    let all = rows(input.poses);
    let found = sweeps(&all, input.joint_sigma)?;
    let sigma = input.loops.blocks[0].noise.sigma;
    let quiet_joints = input.joint_sigma.iter().all(|&s| s == 0.0);
    // q*: per joint, the median of its readings where it stands still.
    let qstar: Vec<f64> = (0..n)
        .map(|k| {
            let still: Vec<f64> = found
                .iter()
                .filter(|s| s.joint != k)
                .flat_map(|s| s.rows.iter().map(|&i| all[i].q()[k]))
                .collect();
            if still.is_empty() {
                median(all.iter().map(|r| r.q()[k]).collect())
            } else {
                median(still)
            }
        })
        .collect();
    let mut lines: Vec<Line> = Vec::with_capacity(n);
    let mut estimates = Vec::with_capacity(n);
    for (j, &joint_type) in types.iter().enumerate() {
        let mine: Vec<&super::sweeps::Sweep> = found.iter().filter(|s| s.joint == j).collect();
        if mine.is_empty() {
            return Err(Error::input(
                data.clone().field(format!("q{}", j + 1)),
                format!(
                    "joint {} never moves alone: circle point analysis needs a sweep of every joint with the others still (found sweeps of joints {})",
                    j + 1,
                    joint_list(&found)
                ),
            ));
        }
        let mut fits = Vec::new();
        for s in &mine {
            let mut idx = s.rows.clone();
            idx.sort_by(|&a, &b| all[a].q()[j].total_cmp(&all[b].q()[j]));
            let at: Vec<f64> = (0..n).map(|k| median(idx.iter().map(|&i| all[i].q()[k]).collect())).collect();
            for t in 0..tools {
                let points: Vec<Vector3<f64>> = idx
                    .iter()
                    .filter_map(|&i| all[i].records.iter().find(|r| r.tool == t))
                    .filter_map(|r| point_of(input, r))
                    .collect();
                let fit = fit_one(&points, joint_type, sigma, quiet_joints).map_err(|why| {
                    let (a, b) = line_span(&all, &idx);
                    Error::input(
                        data.clone().line(a).field(format!("q{}", j + 1)),
                        format!("the sweep of joint {} (lines {a}-{b}){}: {why}", j + 1, marker_suffix(t, tools)),
                    )
                })?;
                fits.push(Fitted { fit, at: at.clone() });
            }
        }
        // Each fit's line moved back to q* by the axes before it, then combined.
        let axes_so_far: Vec<JointAxis> = lines.iter().map(|l| l.axis).collect();
        let moved_lines: Vec<Line> = fits
            .iter()
            .map(|f| {
                let measured = Line {
                    axis: JointAxis {
                        direction: f.fit.direction,
                        point: f.fit.point,
                        joint_type,
                    },
                    covariance: f.fit.covariance,
                };
                measured.moved(&motion(&axes_so_far, &f.at, &qstar, j).inverse())
            })
            .collect();
        let line = combine(&moved_lines);
        let best = fits
            .iter()
            .min_by(|a, b| a.fit.std_point.total_cmp(&b.fit.std_point))
            .unwrap_or(&fits[0]);
        let c = &line.covariance;
        estimates.push(AxisEstimate {
            joint: j + 1,
            direction: line.axis.direction.into(),
            point: line.axis.point.into(),
            radius: best.fit.radius,
            rms: best.fit.rms,
            poses: fits.iter().map(|f| f.fit.points).sum(),
            std_direction: (c[(0, 0)] + c[(1, 1)]).max(0.0).sqrt(),
            std_point: (c[(2, 2)] + c[(3, 3)]).max(0.0).sqrt(),
        });
        lines.push(line);
    }
    let axes: Vec<JointAxis> = lines.iter().map(|l| l.axis).collect();
    let assembly = Assembly {
        input,
        all: &all,
        qstar: &qstar,
        nominal,
        layout: nominal.chain().1,
        carry: None,
    };
    let zero = vec![Vector3::zeros(); tools];
    let (centre, mut notes) = assembly.arm(&axes, &zero, true)?;
    let assembly = Assembly {
        carry: Some(Carry::new(&axes, &all, &qstar)),
        ..assembly
    };
    let arm_layout = assembly.layout.clone();
    // Linear propagation (module documentation): central differences of the whole
    // assembly in each axis's line coordinates and each tool point's coordinates.
    let h = DIFFERENCE_STEP;
    let mut columns: Vec<(Vec<f64>, f64)> = Vec::new(); // (d values / d input, input variance) per independent input
    let wrap = |k: usize, d: f64| {
        if arm_layout.params[k].quantity == Quantity::Angle {
            (d + PI).rem_euclid(2.0 * PI) - PI
        } else {
            d
        }
    };
    let difference =
        |plus: &[f64], minus: &[f64]| -> Vec<f64> { (0..plus.len()).map(|k| wrap(k, plus[k] - minus[k]) / (2.0 * h)).collect() };
    for (j, line) in lines.iter().enumerate() {
        // Whiten the line's covariance: inputs along its eigenvectors are independent.
        let eig = line.covariance.symmetric_eigen();
        for c in 0..4 {
            let v = eig.eigenvectors.column(c).into_owned();
            let var = eig.eigenvalues[c].max(0.0);
            if var == 0.0 {
                continue;
            }
            let (mut plus, mut minus) = (axes.clone(), axes.clone());
            plus[j] = Line::perturbed(&axes[j], &(v * h));
            minus[j] = Line::perturbed(&axes[j], &(-v * h));
            let dp = assembly.arm(&plus, &zero, false)?.0;
            let dm = assembly.arm(&minus, &zero, false)?.0;
            columns.push((difference(&dp, &dm), var));
        }
    }
    for (t, (_, std)) in assembly.tool_points(&axes).into_iter().enumerate() {
        for c in 0..3 {
            let (mut plus, mut minus) = (zero.clone(), zero.clone());
            plus[t][c] = h;
            minus[t][c] = -h;
            let dp = assembly.arm(&axes, &plus, false)?.0;
            let dm = assembly.arm(&axes, &minus, false)?.0;
            columns.push((difference(&dp, &dm), std * std));
        }
    }
    let (values, mut params, mut covariance) = propagated(input.layout, &arm_layout, &centre, &columns);
    let m = params.len();
    // Tool orientations: their own scatter (independent of the axes to first order).
    if let Some(orientations) = tool_orientations(input, &all, &|ri, q| assembly.motion(ri, &axes, q), tools) {
        let mut extra = Vec::new();
        for (t, (_, std)) in orientations.iter().enumerate() {
            let prefix = nominal.tool_prefix(t);
            for a in ["roll", "pitch", "yaw"] {
                if let Some(at) = input.layout.index_of(&format!("{prefix}.{a}")) {
                    if !params.contains(&at) {
                        params.push(at);
                        extra.push(*std);
                    }
                }
            }
        }
        let total = params.len();
        let mut full = DMatrix::zeros(total, total);
        full.view_mut((0, 0), (m, m)).copy_from(&covariance);
        for (i, s) in extra.iter().enumerate() {
            full[(m + i, m + i)] = s * s;
        }
        covariance = full;
    }
    notes.push(format!(
        "circle point analysis: {} sweeps, axes at the reference readings q* = [{}]",
        found.len(),
        qstar.iter().map(|v| format!("{v:.6}")).collect::<Vec<_>>().join(", ")
    ));
    if nominal.has_gains() {
        notes.push("circle point analysis does not measure joint gains: they are set to 0".into());
    }
    Ok(Derived {
        values,
        params,
        covariance,
        axes: estimates,
        jacobians: Vec::new(),
        notes,
    })
}

/// Per tool, the mean measured orientation moved back to q* and the standard error of each
/// of its angles (scatter over the poses / sqrt(N)); `None` unless every record measures one.
fn tool_orientations(
    input: &DeriveInput,
    all: &[Row],
    motion_of: &dyn Fn(usize, &[f64]) -> Isometry3<f64>,
    tools: usize,
) -> Option<Vec<(UnitQuaternion<f64>, f64)>> {
    let kind = input.loops.blocks[0].kind;
    let mut out = Vec::with_capacity(tools);
    for t in 0..tools {
        let at: Vec<UnitQuaternion<f64>> = all
            .iter()
            .enumerate()
            .filter_map(|(ri, r)| r.records.iter().find(|x| x.tool == t).map(|x| (ri, x)))
            .map(|(ri, r)| {
                kind.measured_orientation(&r.reading)
                    .map(|m| motion_of(ri, &r.q).inverse().rotation * m)
            })
            .collect::<Option<Vec<_>>>()?;
        let first = *at.first()?;
        let sum = at.iter().fold(nalgebra::Quaternion::new(0.0, 0.0, 0.0, 0.0), |acc, q| {
            let q = if q.coords.dot(&first.coords) < 0.0 {
                -q.into_inner()
            } else {
                q.into_inner()
            };
            acc + q
        });
        let mean = UnitQuaternion::from_quaternion(sum);
        let scatter = (at.iter().map(|q| (mean.inverse() * q).scaled_axis().norm_squared()).sum::<f64>()
            / (3.0 * (at.len().max(2) - 1) as f64))
            .sqrt();
        out.push((mean, scatter / (at.len() as f64).sqrt()));
    }
    Some(out)
}

/// Circle (revolute) or line (prismatic) fit of a sweep's points; the stated noise bounds
/// the points' distance from their plane when the joint readings are noise-free.
fn fit_one(points: &[Vector3<f64>], joint_type: JointType, sigma: f64, quiet_joints: bool) -> std::result::Result<AxisFit, String> {
    let fit = match joint_type {
        JointType::Revolute => fit_circle(points, None),
        JointType::Prismatic => fit_line(points, None),
    }
    .map_err(|e| e.to_string())?;
    let allowed = PLANARITY_FACTOR * sigma;
    if joint_type == JointType::Revolute && quiet_joints && sigma > 0.0 && fit.planarity > allowed {
        return Err(format!(
            "its points lie {:.3e} m RMS off their plane, more than {PLANARITY_FACTOR} times the stated sigma ({allowed:.1e} m): another joint moved, or the marker is not rigidly attached",
            fit.planarity
        ));
    }
    Ok(fit)
}

/// Information-weighted combination of lines of one joint at q*: each line's coordinates
/// relative to the first (the direction's tilt, and the shift where it crosses the plane
/// through the first line's point perpendicular to it, with its covariance carried there),
/// averaged with weights C_i^-1; the result has covariance (sum C_i^-1)^-1.
pub(super) fn combine(lines: &[Line]) -> Line {
    if lines.len() == 1 {
        return lines[0].clone();
    }
    let reference = lines[0].axis;
    let [e1, e2] = perpendicular_pair(&reference.direction);
    let mut info = Matrix4::zeros();
    let mut weighted = Vector4::zeros();
    for l in lines {
        let sign = if l.axis.direction.dot(&reference.direction) < 0.0 {
            -1.0
        } else {
            1.0
        };
        let d = l.axis.direction * sign;
        // Where the line crosses the reference plane, and how far along it that is.
        let along = (reference.point - l.axis.point).dot(&reference.direction) / d.dot(&reference.direction);
        let crossing = l.axis.point + d * along;
        let x = Vector4::new(
            d.dot(&e1),
            d.dot(&e2),
            (crossing - reference.point).dot(&e1),
            (crossing - reference.point).dot(&e2),
        );
        // Its covariance in the reference basis (tilts turn with the direction's sign,
        // shifts do not), the point moved `along` the line.
        let [f1, f2] = perpendicular_pair(&l.axis.direction);
        let q = Matrix2::from_fn(|i, j| [e1, e2][i].dot(&[f1, f2][j]));
        let mut b = Matrix4::zeros();
        b.fixed_view_mut::<2, 2>(0, 0).copy_from(&(q * sign));
        b.fixed_view_mut::<2, 2>(2, 2).copy_from(&q);
        b.fixed_view_mut::<2, 2>(2, 0).copy_from(&(q * (sign * along)));
        let c = b * l.covariance * b.transpose();
        let w = c.try_inverse().unwrap_or_else(Matrix4::zeros);
        info += w;
        weighted += w * x;
    }
    let covariance = info.try_inverse().unwrap_or_else(|| lines[0].covariance);
    let x = covariance * weighted;
    Line {
        axis: JointAxis {
            direction: (reference.direction + e1 * x[0] + e2 * x[1]).normalize(),
            point: reference.point + e1 * x[2] + e2 * x[3],
            joint_type: reference.joint_type,
        },
        covariance,
    }
}

/// First and last file lines of rows `idx`.
fn line_span(all: &[Row], idx: &[usize]) -> (usize, usize) {
    let lines: Vec<usize> = idx.iter().map(|&i| all[i].line()).collect();
    (lines.iter().copied().min().unwrap_or(0), lines.iter().copied().max().unwrap_or(0))
}

/// ", marker k" for several markers.
fn marker_suffix(t: usize, tools: usize) -> String {
    if tools > 1 {
        format!(", marker {}", t + 1)
    } else {
        String::new()
    }
}

/// The joints that have sweeps, as text.
fn joint_list(found: &[super::sweeps::Sweep]) -> String {
    let mut j: Vec<usize> = found.iter().map(|s| s.joint + 1).collect();
    j.sort_unstable();
    j.dedup();
    if j.is_empty() {
        "none".into()
    } else {
        j.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(", ")
    }
}
