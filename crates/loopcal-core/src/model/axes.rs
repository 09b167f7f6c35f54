//! From screw axes to parameters: the DH or MDH table of a serial arm from its measured
//! joint axes (Hollerbach et al. 1993, section 3; Mooring, Roth & Driels, ch. 4;
//! Sklar 1989; Stone's S-model).
//!
//! A serial arm's forward kinematics is fixed by its joint axes at one reading q* and its
//! tool points there: with ξ_i the screw of joint i at q*,
//! T(q) = exp(ξ_1 (q_1 − q*_1)) ⋯ exp(ξ_n (q_n − q*_n)) T(q*). A revolute screw is its axis
//! line with a direction, a prismatic screw only a direction. [`arm_from_axes`] therefore
//! places DH or MDH frames on the measured lines so that the returned arm's axes at q*
//! equal the given ones and its tool points at q* equal the measured points; its tool
//! points then equal the true arm's at every q (the key property; tool *orientations* are
//! not measured and keep the nominal rpy).
//!
//! # Frames on the lines
//!
//! Between axis i (unit z_i, 1-based) and axis i+1 the common normal runs from its foot
//! s_i on axis i to its foot e_i on axis i+1, along unit x_i = ±(z_i × z_{i+1}) / |…|:
//!
//! ```text
//!     DH:  frame i = (origin e_i, x_i, z along axis i+1)      i = 1 .. n-1
//!     MDH: frame i = (origin s_i, x_i, z along axis i)        i = 1 .. n-1
//! ```
//!
//! and each row is read off the relative transform of consecutive frames at q*:
//! a = signed length of the normal along x, alpha = twist of the next axis about x,
//! theta = angle between successive normals about the axis minus q* (revolute),
//! d = distance along the axis between successive normals' feet (minus q* if prismatic).
//!
//! # Choices where the axes leave freedom
//!
//! `nominal` gives the topology and picks among equivalent parameter sets:
//!
//! - **Sign of each normal** (x_i and −x_i are both normals; the flip turns
//!   (a, alpha, theta) into (−a, alpha + π, theta + π)): the sign whose
//!   (a, alpha, theta) is closest to nominal's, cost = Δalpha² + Δtheta² + (Δa / 1 m)²
//!   (angles wrapped; theta left out for the first normal, whose theta is fixed below); on
//!   a tie a ≥ 0 when nominal's a ≥ 0. a is signed. Every angle is returned within π of
//!   its nominal value.
//! - **Intersecting axes** (closest distance < [`INTERSECT_TOLERANCE`]): a = 0, the normal
//!   is ±(z_i × z_{i+1}) with the sign bringing alpha (and theta) closest to nominal.
//! - **Parallel axes** (sine of the angle < [`PARALLEL_TOLERANCE`]): the normal's position
//!   along axis i is free: it is put where d_i equals nominal's d_i (the next d takes up
//!   the rest). If the axes coincide, its direction is free too: theta_i is nominal and
//!   a = 0. This is where DH/MDH is ill-conditioned (a nearly parallel pair has a
//!   well-defined but far and unstable normal, noted below [`ILL_CONDITIONED_ANGLE`]);
//!   Hayati's beta would be needed for a well-conditioned parameterisation.
//! - **Prismatic joints**: the motion fixes only the direction; the axis line is taken
//!   through the given point (its position trades against the neighbouring a and d, never
//!   against the forward kinematics). [`axes_of`] gives the point at the frame origin, so
//!   the line of a true arm is recovered with its own parameters.
//! - **Base** (the arm's first frame has 2 free dof along and about axis 1):
//!   DH: frame 0 has z = axis 1 and origin on axis 1; theta_1 and d_1 are kept nominal
//!   and frame 0 (the base) takes up the rest. MDH: frame 1 is fixed by the normal to
//!   axis 2; row 1 (alpha_1, a_1, theta_1, d_1) is kept nominal and the base solved,
//!   base = frame 1 · T_1(q*)⁻¹. Where frame 1 itself is free (one joint, or axes 1 and 2
//!   parallel or coincident), the free part comes from the nominal base: the foot on axis 1
//!   of the nominal frame's origin (DH frame 0, MDH frame 1 at q*) and the projection of its
//!   x axis (its y axis if x is within 30° of the axis). Base rpy are the equivalent triple
//!   closest to nominal's.
//! - **Last frame** (no axis n+1): DH row n (a_n, alpha_n, d_n, theta_n) is kept nominal;
//!   MDH theta_n and d_n are kept nominal (a_n, alpha_n come from the normal to axis n−1).
//!   The tool points are placed in that frame (tool xyz solved, tool rpy nominal).
//! - Gains are not determined by the axes: the returned arm has gain 0 (same `gains` list).
//!
//! Every such case writes a note into [`FromAxes::notes`].
//!
//! # Determinable parameters
//!
//! For exact axes of a real arm in general position (no parallel pair), the returned
//! parameters equal the true ones except those fixed above: DH a_i, alpha_i (i < n),
//! d_i, theta_i (1 < i < n), frames 1 … n−1, base z axis and the line of its origin; MDH
//! a_i, alpha_i (i > 1), d_i, theta_i (1 < i < n), frames 1 … n−1.
//!
//! # Uncertainty
//!
//! [`parameter_jacobian`] differentiates [`arm_from_axes`] by central differences
//! (step [`DIFFERENCE_STEP`]) in each axis's 4 line coordinates at its given point: two
//! small rotations of the direction (towards e1 and e2 of
//! [`perpendicular_pair`]) about the point and two shifts of the point along e1, e2; and in
//! the 3 coordinates of each tool point. [`parameter_std`] propagates independent
//! errors through this linearisation: σ_k² = Σ_c J_kc² σ_c². The given point should be where
//! the line's direction and position errors are uncorrelated (the centroid of the data
//! the axis was fitted to); the result is first order, exact for errors small against the
//! conditioning (for nearly parallel axes, small against their angle).

use std::f64::consts::PI;
use std::fmt;

use nalgebra::{DMatrix, Isometry3, Matrix3, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3};

use super::serial::{read_row, Convention, DhRow, SerialArm};
use super::{Frame6, JointType};
use crate::geometry::rotation::{perpendicular_pair, rpy_of};
use crate::params::Quantity;

/// Consecutive axes whose directions differ by less than this (sine of the angle) are
/// treated as parallel.
///
/// Treating them as parallel drops their relative tilt, so the returned axis directions may
/// differ from the given ones by up to this angle (1 µm per metre of reach): below what a
/// joint-axis measurement resolves (1e-5 … 1e-4 rad). Above it, the exact common normal is
/// used; its distance is at most about offset / angle (≤ 1e6 × the axes' offset), which
/// f64 still represents to ~1e-10 m. Measured, nominally parallel axes (1e-4 rad apart)
/// thus take the exact, ill-conditioned branch with a note; exactly parallel model axes
/// (rounding ~1e-16) take this branch and keep their nominal d. It is 10 times
/// [`DIFFERENCE_STEP`], so that the central differences of [`parameter_jacobian`] stay on
/// one branch for exactly parallel axes.
pub const PARALLEL_TOLERANCE: f64 = 1e-6;

/// Axes closer than this (m) are treated as intersecting: a = 0. Far below any joint-axis
/// measurement (µm) and above the rounding of axes from forward kinematics (~1e-15 m at
/// arm scale); setting a = 0 moves the arm by at most this.
pub const INTERSECT_TOLERANCE: f64 = 1e-10;

/// Non-parallel consecutive axes closer in angle than this (rad) get a note: their common
/// normal exists but its position along the axis moves by about δ / angle for an axis error
/// δ (the near-parallel ill-conditioning of DH/MDH).
pub const ILL_CONDITIONED_ANGLE: f64 = 0.05;

/// Step of the central differences of [`parameter_jacobian`] (rad for directions, m for
/// points): truncation error ~1e-14 relative, rounding ~1e-9 absolute in the derivative.
pub const DIFFERENCE_STEP: f64 = 1e-7;

/// Length that weighs Δa against angles in the choice of a normal's sign (m).
const SIGN_LENGTH_SCALE: f64 = 1.0;

/// The returned arm must reproduce the axes and tool points to this (m, rad) or a note says
/// by how much it does not (only for nearly parallel axes within [`PARALLEL_TOLERANCE`]).
const REPRODUCE_TOLERANCE: f64 = 1e-9;

/// A joint axis: a line in the measurement frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointAxis {
    /// Unit vector along positive joint motion (right-hand rule for revolute joints).
    pub direction: Vector3<f64>,
    /// Any point on the line (for a prismatic joint, where its line is placed).
    pub point: Vector3<f64>,
    /// Joint type.
    pub joint_type: JointType,
}

/// The result of [`arm_from_axes`].
#[derive(Debug, Clone, PartialEq)]
pub struct FromAxes {
    /// The arm whose axes and tool points at the given readings are the given ones.
    pub arm: SerialArm,
    /// What was chosen where the axes leave freedom, and special geometry met.
    pub notes: Vec<String>,
}

/// Why [`arm_from_axes`] or [`parameter_std`] cannot convert.
#[derive(Debug, Clone, PartialEq)]
pub enum AxesError {
    /// The number of axes (or of readings, or of standard deviations: the wrong count is in
    /// `axes`) differs from the nominal arm's joint count.
    Count {
        /// The count given.
        axes: usize,
        /// The nominal arm's joints.
        joints: usize,
    },
    /// The number of tool points is neither 0 nor the nominal arm's number of tools.
    Tools {
        /// Tool points given.
        given: usize,
        /// Tools of the nominal arm.
        expected: usize,
    },
    /// An axis or the nominal arm cannot be used (zero direction, joint type differing from
    /// nominal, inconsistent nominal arm).
    Degenerate {
        /// Joint (1-based; 0 for the arm as a whole).
        joint: usize,
        /// What is wrong.
        why: String,
    },
    /// A NaN or infinite input (or result).
    NonFinite,
}

impl fmt::Display for AxesError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            AxesError::Count { axes, joints } => {
                write!(
                    f,
                    "{axes} joint axes (or readings, or standard deviations) given for an arm with {joints} joints"
                )
            }
            AxesError::Tools { given, expected } => {
                write!(
                    f,
                    "{given} tool points given; the nominal arm has {expected} tools (give all or none)"
                )
            }
            AxesError::Degenerate { joint: 0, why } => write!(f, "cannot convert the axes: {why}"),
            AxesError::Degenerate { joint, why } => write!(f, "cannot convert the axis of joint {joint}: {why}"),
            AxesError::NonFinite => write!(f, "a joint axis, reading, tool point or nominal parameter is not finite"),
        }
    }
}

impl std::error::Error for AxesError {}

fn wrap(v: f64) -> f64 {
    (v + PI).rem_euclid(2.0 * PI) - PI
}

/// `v` moved by a multiple of 2π to within π of `target`.
fn near(v: f64, target: f64) -> f64 {
    target + wrap(v - target)
}

fn rot(axis: &Vector3<f64>, angle: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Unit::new_normalize(*axis), angle)
}

/// The transform of one DH/MDH row at reading `q` (gain ignored).
fn link(row: &DhRow, convention: Convention, q: f64) -> Isometry3<f64> {
    let (qr, qp) = match row.joint_type {
        JointType::Revolute => (q, 0.0),
        JointType::Prismatic => (0.0, q),
    };
    let rz = Isometry3::from_parts(Translation3::identity(), rot(&Vector3::z(), row.theta + qr));
    let tz = Isometry3::translation(0.0, 0.0, row.d + qp);
    let tx = Isometry3::translation(row.a, 0.0, 0.0);
    let rx = Isometry3::from_parts(Translation3::identity(), rot(&Vector3::x(), row.alpha));
    match convention {
        Convention::Dh => rz * tz * tx * rx,
        Convention::Mdh => rx * tx * rz * tz,
    }
}

/// The frame with origin `o`, z axis `z` and x axis `x` made orthogonal to `z`.
fn frame(o: Vector3<f64>, x: Vector3<f64>, z: Vector3<f64>) -> Isometry3<f64> {
    let z = z.normalize();
    let x = perpendicular_to(&x, &z);
    let y = z.cross(&x);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Isometry3::from_parts(Translation3::from(o), UnitQuaternion::from_rotation_matrix(&r))
}

/// The unit projection of `x` on the plane normal to unit `z` (a fixed perpendicular if `x`
/// is nearly along `z`).
fn perpendicular_to(x: &Vector3<f64>, z: &Vector3<f64>) -> Vector3<f64> {
    let v = x - z * z.dot(x);
    if v.norm() > 1e-3 {
        v.normalize()
    } else {
        perpendicular_pair(z)[0]
    }
}

/// The unit projection on the plane normal to unit `z` of the x axis of `t`, or of its y
/// axis when x is within 30° of ±z.
fn projected_x(t: &Isometry3<f64>, z: &Vector3<f64>) -> Vector3<f64> {
    let (x, y) = (t.rotation * Vector3::x(), t.rotation * Vector3::y());
    let px = x - z * z.dot(&x);
    if px.norm() >= 0.5 {
        px.normalize()
    } else {
        perpendicular_to(&y, z)
    }
}

/// Joint axes of `arm` at readings `q` in the measurement frame, from its forward
/// kinematics: DH joint i turns about z of frame i−1, MDH joint i about z of frame i; the
/// point is that frame's origin. Gains listed in `arm.gains` scale the readings as in
/// [`SerialArm::chain`] (and flip the direction if 1 + gain < 0); missing readings are 0.
pub fn axes_of(arm: &SerialArm, q: &[f64]) -> Vec<JointAxis> {
    let mut f = arm.base.isometry();
    let mut out = Vec::with_capacity(arm.joints.len());
    for (i, row) in arm.joints.iter().enumerate() {
        let scale = if arm.gains.contains(&i) { 1.0 + row.gain } else { 1.0 };
        let qi = scale * q.get(i).copied().unwrap_or(0.0);
        let axis = |f: &Isometry3<f64>| JointAxis {
            direction: f.rotation * Vector3::z() * if scale < 0.0 { -1.0 } else { 1.0 },
            point: f.translation.vector,
            joint_type: row.joint_type,
        };
        match arm.convention {
            Convention::Dh => {
                out.push(axis(&f));
                f *= link(row, Convention::Dh, qi);
            }
            Convention::Mdh => {
                f *= link(row, Convention::Mdh, qi);
                out.push(axis(&f));
            }
        }
    }
    out
}

/// What kind of pair of consecutive axes a normal joins.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Pair {
    Skew,
    Intersecting,
    Parallel,
    Coincident,
}

/// A common normal from `s` on one axis to `e` on the next, along unit `x`.
#[derive(Debug, Clone, Copy)]
struct Normal {
    s: Vector3<f64>,
    e: Vector3<f64>,
    x: Vector3<f64>,
    pair: Pair,
    /// Sine of the angle between the axes.
    sin: f64,
    /// Cost of the rejected sign minus that of the chosen one (infinite if only one).
    margin: f64,
}

/// Nominal values a normal is matched to.
struct Target {
    /// Nominal a and alpha of the row the normal gives them to.
    a: f64,
    alpha: f64,
    /// Nominal theta of the row about the first axis, plus its revolute reading.
    theta: f64,
    /// Whether theta counts in the choice of sign (not for the first normal).
    use_theta: bool,
    /// Nominal d of that row plus its prismatic reading.
    d: f64,
}

/// (a, alpha, theta) of normal `x` from `s` on axis `za` to `e` on axis `zb`, theta measured
/// from `xr` about `za`.
fn normal_params(
    za: &Vector3<f64>,
    zb: &Vector3<f64>,
    s: &Vector3<f64>,
    e: &Vector3<f64>,
    xr: &Vector3<f64>,
    x: &Vector3<f64>,
) -> (f64, f64, f64) {
    let a = (e - s).dot(x);
    let alpha = za.cross(zb).dot(x).atan2(za.dot(zb));
    let theta = xr.cross(x).dot(za).atan2(xr.dot(x));
    (a, alpha, theta)
}

/// The common normal from axis (`za` through `r`) to axis (`zb` through `pb`); `r` is the
/// reference point on the first axis (the previous normal's foot) and `xr` the reference
/// direction (the previous normal) that theta is measured from.
fn common_normal(za: &Vector3<f64>, zb: &Vector3<f64>, pb: &Vector3<f64>, r: &Vector3<f64>, xr: &Vector3<f64>, t: &Target) -> Normal {
    let xr = perpendicular_to(xr, za);
    let cross = za.cross(zb);
    let sin = cross.norm();
    let (s, e, candidates, pair) = if sin >= PARALLEL_TOLERANCE {
        // Closest points r + ta za and pb + ub zb.
        let b = za.dot(zb);
        let w = r - pb;
        let (wa, wb) = (za.dot(&w), zb.dot(&w));
        let den = sin * sin;
        let ta = (b * wb - wa) / den;
        let ub = (wb - b * wa) / den;
        let (s, e) = (r + za * ta, pb + zb * ub);
        let c = cross / sin;
        let pair = if (e - s).norm() < INTERSECT_TOLERANCE {
            Pair::Intersecting
        } else {
            Pair::Skew
        };
        (s, e, vec![c, -c], pair)
    } else {
        let s = r + za * t.d;
        let e = pb + zb * zb.dot(&(s - pb));
        let v = (e - s) - za * za.dot(&(e - s));
        if v.norm() < INTERSECT_TOLERANCE {
            (s, e, vec![rot(za, t.theta) * xr], Pair::Coincident)
        } else {
            let x = v.normalize();
            (s, e, vec![x, -x], Pair::Parallel)
        }
    };
    let cost = |x: &Vector3<f64>| {
        let (a, alpha, theta) = normal_params(za, zb, &s, &e, &xr, x);
        let mut c = wrap(alpha - t.alpha).powi(2) + ((a - t.a) / SIGN_LENGTH_SCALE).powi(2);
        if t.use_theta {
            c += wrap(theta - t.theta).powi(2);
        }
        (c, a)
    };
    let (x, margin) = if candidates.len() == 1 {
        (candidates[0], f64::INFINITY)
    } else {
        let ((c0, a0), (c1, _)) = (cost(&candidates[0]), cost(&candidates[1]));
        let first = if (c0 - c1).abs() < 1e-12 {
            (a0 >= 0.0) == (t.a >= 0.0)
        } else {
            c0 < c1
        };
        if first {
            (candidates[0], c1 - c0)
        } else {
            (candidates[1], c0 - c1)
        }
    };
    Normal {
        s,
        e,
        x,
        pair,
        sin,
        margin,
    }
}

/// xyz + rpy of `t`, with the rpy triple (of the two equivalent ones, each angle wrapped)
/// closest to `nominal`'s.
fn frame6_near(t: &Isometry3<f64>, nominal: &Frame6) -> Frame6 {
    let [r, p, y] = rpy_of(&t.rotation);
    let candidates = [[r, p, y], [r + PI, PI - p, y + PI]];
    let mut best = ([0.0; 3], f64::INFINITY);
    for c in candidates {
        let c = [near(c[0], nominal.rpy[0]), near(c[1], nominal.rpy[1]), near(c[2], nominal.rpy[2])];
        let cost: f64 = (0..3).map(|k| (c[k] - nominal.rpy[k]).powi(2)).sum();
        if cost < best.1 {
            best = (c, cost);
        }
    }
    let v = t.translation.vector;
    Frame6 {
        xyz: [v.x, v.y, v.z],
        rpy: best.0,
    }
}

fn finite3(v: &Vector3<f64>) -> bool {
    v.iter().all(|c| c.is_finite())
}

fn frame_finite(f: &Frame6) -> bool {
    f.xyz.iter().chain(&f.rpy).all(|c| c.is_finite())
}

fn arm_finite(arm: &SerialArm) -> bool {
    arm.joints
        .iter()
        .all(|r| [r.a, r.alpha, r.d, r.theta].iter().all(|c| c.is_finite()))
        && frame_finite(&arm.base)
        && arm.tools.iter().all(frame_finite)
}

/// Checks the inputs of [`arm_from_axes`]; returns the unit directions.
fn validate(axes: &[JointAxis], q: &[f64], tools: &[Vector3<f64>], nominal: &SerialArm) -> Result<Vec<Vector3<f64>>, AxesError> {
    let n = nominal.joints.len();
    if axes.len() != n {
        return Err(AxesError::Count {
            axes: axes.len(),
            joints: n,
        });
    }
    if q.len() != n {
        return Err(AxesError::Count { axes: q.len(), joints: n });
    }
    if !tools.is_empty() && tools.len() != nominal.tools.len() {
        return Err(AxesError::Tools {
            given: tools.len(),
            expected: nominal.tools.len(),
        });
    }
    if n == 0 {
        return Err(AxesError::Degenerate {
            joint: 0,
            why: "the nominal arm has no joints".to_string(),
        });
    }
    if nominal.tool_ids.len() != nominal.tools.len() || nominal.tool_ids.contains(&0) {
        return Err(AxesError::Degenerate {
            joint: 0,
            why: format!(
                "the nominal arm has {} tools but tool ids {:?} (one 1-based id per tool)",
                nominal.tools.len(),
                nominal.tool_ids
            ),
        });
    }
    if let Some(&j) = nominal.gains.iter().find(|&&j| j >= n) {
        return Err(AxesError::Degenerate {
            joint: 0,
            why: format!("the nominal arm lists a gain for joint {} of {n}", j + 1),
        });
    }
    let inputs_finite = axes.iter().all(|a| finite3(&a.direction) && finite3(&a.point))
        && q.iter().all(|v| v.is_finite())
        && tools.iter().all(finite3)
        && arm_finite(nominal);
    if !inputs_finite {
        return Err(AxesError::NonFinite);
    }
    let mut z = Vec::with_capacity(n);
    for (i, (axis, row)) in axes.iter().zip(&nominal.joints).enumerate() {
        let norm = axis.direction.norm();
        if norm < 1e-9 {
            return Err(AxesError::Degenerate {
                joint: i + 1,
                why: format!("its direction has length {norm:.3e}"),
            });
        }
        if axis.joint_type != row.joint_type {
            return Err(AxesError::Degenerate {
                joint: i + 1,
                why: format!("the axis is {:?} but the nominal joint is {:?}", axis.joint_type, row.joint_type),
            });
        }
        z.push(axis.direction / norm);
    }
    Ok(z)
}

/// The DH/MDH arm (convention, joint types, tools and tool ids of `nominal`) whose joint
/// axes at readings `q` are `axes` and whose tool points at `q` are `tools` (one per tool
/// of `nominal`, or none: then the nominal tools are kept), with the choices of the module
/// documentation where the axes leave freedom. Its tool points then equal the measured
/// arm's at every reading. Axis directions need not be unit.
///
/// Errors: [`AxesError::Count`] for a number of axes or readings other than the joint
/// count, [`AxesError::Tools`] for a wrong number of tool points,
/// [`AxesError::Degenerate`] for a zero direction, a joint type differing from nominal's or
/// an inconsistent nominal arm, [`AxesError::NonFinite`] for NaN or infinite inputs.
pub fn arm_from_axes(axes: &[JointAxis], q: &[f64], tools: &[Vector3<f64>], nominal: &SerialArm) -> Result<FromAxes, AxesError> {
    assemble(axes, q, tools, nominal, true)
}

/// [`arm_from_axes`] without its final check that the arm reproduces the axes and tool
/// points (and that check's note): for the central differences about an arm that passed it.
pub fn arm_from_axes_unverified(axes: &[JointAxis], q: &[f64], tools: &[Vector3<f64>], nominal: &SerialArm) -> Result<FromAxes, AxesError> {
    assemble(axes, q, tools, nominal, false)
}

/// [`arm_from_axes`], its reproduction check when `verify`.
fn assemble(axes: &[JointAxis], q: &[f64], tools: &[Vector3<f64>], nominal: &SerialArm, verify: bool) -> Result<FromAxes, AxesError> {
    let z = validate(axes, q, tools, nominal)?;
    let conv = nominal.convention;
    let rows = &nominal.joints;
    let n = rows.len();
    let p: Vec<Vector3<f64>> = axes.iter().map(|a| a.point).collect();
    let qr = |j: usize| if rows[j].joint_type == JointType::Revolute { q[j] } else { 0.0 };
    let qp = |j: usize| if rows[j].joint_type == JointType::Prismatic { q[j] } else { 0.0 };
    let foot = |j: usize, v: &Vector3<f64>| p[j] + z[j] * z[j].dot(&(v - p[j]));
    let name = match conv {
        Convention::Dh => "DH",
        Convention::Mdh => "MDH",
    };
    let mut notes = Vec::new();

    // Reference on axis 1 (point r, direction xr) from the nominal base: for DH frame 0, for
    // MDH frame 1 moved back by the nominal d1 and theta1.
    let base_nominal = nominal.base.isometry();
    let (r0, xr0) = match conv {
        Convention::Dh => (foot(0, &base_nominal.translation.vector), projected_x(&base_nominal, &z[0])),
        Convention::Mdh => {
            let f1 = base_nominal * link(&rows[0], conv, q[0]);
            let o = foot(0, &f1.translation.vector) - z[0] * (rows[0].d + qp(0));
            (o, rot(&z[0], -(rows[0].theta + qr(0))) * projected_x(&f1, &z[0]))
        }
    };

    for (j, row) in rows.iter().enumerate() {
        if row.joint_type == JointType::Prismatic {
            notes.push(format!(
                "joint {} is prismatic: its motion fixes only the axis direction; the axis line was placed through the given point \
                 (its position trades against the neighbouring a and d, not against the forward kinematics)",
                j + 1
            ));
        }
    }

    let mut normals: Vec<Normal> = Vec::with_capacity(n.saturating_sub(1));
    let (mut r, mut xr) = (r0, xr0);
    for k in 0..n - 1 {
        let arow = match conv {
            Convention::Dh => k,
            Convention::Mdh => k + 1,
        };
        let target = Target {
            a: rows[arow].a,
            alpha: rows[arow].alpha,
            theta: rows[k].theta + qr(k),
            use_theta: k > 0,
            d: rows[k].d + qp(k),
        };
        let nm = common_normal(&z[k], &z[k + 1], &p[k + 1], &r, &xr, &target);
        let (i, i1, an) = (k + 1, k + 2, arow + 1);
        let (a, alpha, _) = normal_params(&z[k], &z[k + 1], &nm.s, &nm.e, &perpendicular_to(&xr, &z[k]), &nm.x);
        match nm.pair {
            Pair::Parallel => notes.push(format!(
                "axes {i} and {i1} are parallel (sine of their angle {:.1e} < PARALLEL_TOLERANCE = {PARALLEL_TOLERANCE:.0e}): the position \
                 of their common normal along axis {i} is free and was chosen so that d{i} = nominal {:.6} m (d{i1} takes up the rest); \
                 {name}'s d for parallel axes is arbitrary and the parameterisation is ill-conditioned here: Hayati's beta would be \
                 needed for a well-conditioned parameterisation",
                nm.sin, rows[k].d
            )),
            Pair::Coincident => notes.push(format!(
                "axes {i} and {i1} coincide (parallel and {:.1e} m apart): a{an} = 0 and the common normal's direction and position \
                 are free: theta{i} and d{i} kept nominal ({name} is ill-conditioned for parallel axes: Hayati's beta would be needed \
                 for a well-conditioned parameterisation)",
                (nm.e - nm.s).norm()
            )),
            Pair::Intersecting => notes.push(format!(
                "axes {i} and {i1} intersect ({:.1e} m apart < INTERSECT_TOLERANCE = {INTERSECT_TOLERANCE:.0e} m): a{an} = 0 and the \
                 common normal is ±(z{i} × z{i1}), with the sign bringing alpha{an} = {alpha:.6} closest to nominal {:.6}",
                (nm.e - nm.s).norm(),
                rows[arow].alpha
            )),
            Pair::Skew => {
                let angle = nm.sin.asin();
                let angle = if z[k].dot(&z[k + 1]) < 0.0 { PI - angle } else { angle };
                let off_parallel = angle.min(PI - angle);
                if off_parallel < ILL_CONDITIONED_ANGLE {
                    notes.push(format!(
                        "axes {i} and {i1} are nearly parallel ({off_parallel:.3e} rad from parallel): their common normal is defined \
                         but lies {:.4} m along axis {i} from the previous frame and its position (d{i}, d{i1}) is ill-conditioned \
                         (an axis error δ moves it by about δ / {off_parallel:.1e}); Hayati's beta would be needed for a \
                         well-conditioned parameterisation",
                        (nm.s - r).dot(&z[k])
                    ));
                }
                if a * rows[arow].a < 0.0 {
                    notes.push(format!(
                        "a{an} = {a:.6} m has the opposite sign of nominal {:.6} m: a is signed here (the other direction of the \
                         common normal would turn alpha{an} and theta by π)",
                        rows[arow].a
                    ));
                }
            }
        }
        if nm.margin < 1.0 {
            notes.push(format!(
                "the direction of the common normal of axes {i} and {i1} is ambiguous (both signs are far from nominal): chose a{an} = \
                 {a:.6} m, alpha{an} = {alpha:.6} rad"
            ));
        }
        r = nm.e;
        xr = nm.x;
        normals.push(nm);
    }

    // Frames 0 .. n at q.
    let mut frames = vec![Isometry3::identity(); n + 1];
    match conv {
        Convention::Dh => {
            for f in 1..n {
                frames[f] = frame(normals[f - 1].e, normals[f - 1].x, z[f]);
            }
            frames[0] = match normals.first() {
                Some(nm) => frame(nm.s - z[0] * (rows[0].d + qp(0)), rot(&z[0], -(rows[0].theta + qr(0))) * nm.x, z[0]),
                None => frame(r0, xr0, z[0]),
            };
            frames[n] = frames[n - 1] * link(&rows[n - 1], conv, q[n - 1]);
        }
        Convention::Mdh => {
            for f in 1..n {
                frames[f] = frame(normals[f - 1].s, normals[f - 1].x, z[f - 1]);
            }
            let last = n - 1;
            frames[n] = frame(
                r + z[last] * (rows[last].d + qp(last)),
                rot(&z[last], rows[last].theta + qr(last)) * xr,
                z[last],
            );
            frames[0] = frames[1] * link(&rows[0], conv, q[0]).inverse();
        }
    }

    // Rows off the relative transforms, angles near nominal, convention choices exact.
    let mut joints: Vec<DhRow> = (0..n)
        .map(|j| {
            let (a, alpha, d, theta) = read_row(&(frames[j].inverse() * frames[j + 1]), conv);
            let nom = rows[j];
            DhRow::new(nom.joint_type, a, near(alpha, nom.alpha), d - qp(j), near(theta - qr(j), nom.theta))
        })
        .collect();
    let keep = |row: &mut DhRow, nom: &DhRow, a: bool, alpha: bool, d: bool, theta: bool| {
        if a {
            row.a = nom.a;
        }
        if alpha {
            row.alpha = nom.alpha;
        }
        if d {
            row.d = nom.d;
        }
        if theta {
            row.theta = nom.theta;
        }
    };
    match conv {
        Convention::Dh => {
            keep(&mut joints[0], &rows[0], false, false, true, true);
            keep(&mut joints[n - 1], &rows[n - 1], true, true, true, true);
        }
        Convention::Mdh => {
            keep(&mut joints[0], &rows[0], true, true, true, true);
            keep(&mut joints[n - 1], &rows[n - 1], false, false, true, true);
        }
    }
    for (k, nm) in normals.iter().enumerate() {
        let arow = match conv {
            Convention::Dh => k,
            Convention::Mdh => k + 1,
        };
        if matches!(nm.pair, Pair::Parallel | Pair::Coincident) {
            joints[k].d = rows[k].d;
        }
        if nm.pair == Pair::Coincident {
            joints[k].theta = rows[k].theta;
        }
        if matches!(nm.pair, Pair::Intersecting | Pair::Coincident) {
            joints[arow].a = 0.0;
        }
    }

    let first_free = normals
        .first()
        .is_none_or(|nm| matches!(nm.pair, Pair::Parallel | Pair::Coincident));
    notes.push(match (conv, n) {
        (Convention::Dh, 1) => "base: z0 = axis 1, origin = the foot on axis 1 of the nominal base origin, x0 = the projected nominal \
                                base x axis; the single row kept nominal"
            .to_string(),
        (Convention::Dh, _) => format!(
            "base: z0 = axis 1 with origin on axis 1; theta1 and d1 kept nominal, the base's rotation about and shift along axis 1 \
             take up the rest{}",
            if first_free {
                " (normal 1 is free: its position along axis 1 from the foot of the nominal base origin)"
            } else {
                ""
            }
        ),
        (Convention::Mdh, _) => format!(
            "base: row 1 (alpha1, a1, theta1, d1) kept nominal and the base solved from frame 1{}",
            if first_free {
                " (frame 1 is not fixed by the axes: its origin is the foot on axis 1 of the nominal frame 1's origin, its x the \
                 projected nominal x)"
            } else {
                " (z on axis 1, x along the common normal to axis 2)"
            }
        ),
    });
    let tool_part = if tools.is_empty() {
        "no tool points given: nominal tools kept (the tool points are not reproduced)"
    } else {
        "the tool points were placed in that frame (tool xyz solved, tool rpy kept nominal)"
    };
    notes.push(match conv {
        Convention::Dh => format!(
            "last row {n} (a{n}, alpha{n}, d{n}, theta{n}) is not determined by the axes (there is no axis {}): kept nominal; {tool_part}",
            n + 1
        ),
        Convention::Mdh => format!(
            "frame {n}'s x direction and origin along axis {n} are not determined by the axes: theta{n} and d{n} kept nominal; {tool_part}"
        ),
    });
    if nominal.gains.iter().any(|&j| rows[j].gain != 0.0) {
        notes.push("gains set to 0 (the axes do not determine them)".to_string());
    }

    let base = frame6_near(&frames[0], &nominal.base);
    let mut arm = SerialArm {
        convention: conv,
        joints,
        base,
        tools: nominal.tools.clone(),
        tool_ids: nominal.tool_ids.clone(),
        gains: nominal.gains.clone(),
    };
    if !tools.is_empty() {
        let mut flange = arm.base.isometry();
        for (row, &qj) in arm.joints.iter().zip(q) {
            flange *= link(row, conv, qj);
        }
        for (tool, point) in arm.tools.iter_mut().zip(tools) {
            let v = flange.inverse_transform_point(&Point3::from(*point));
            tool.xyz = [v.x, v.y, v.z];
        }
    }
    if !arm_finite(&arm) {
        return Err(AxesError::NonFinite);
    }

    if !verify {
        return Ok(FromAxes { arm, notes });
    }
    // How well the result reproduces the inputs.
    let back = axes_of(&arm, q);
    let mut worst: f64 = 0.0;
    for ((b, zj), pj) in back.iter().zip(&z).zip(&p) {
        let off = b.point - pj;
        worst = worst.max(b.direction.cross(zj).norm()).max((off - zj * zj.dot(&off)).norm());
    }
    if !tools.is_empty() {
        let (chain, layout) = arm.chain();
        let phi = layout.nominal();
        for (k, t) in tools.iter().enumerate() {
            worst = worst.max((super::Kinematics::tool_frame(&chain, &phi, q, k).translation.vector - t).norm());
        }
    }
    if worst.is_nan() || worst > REPRODUCE_TOLERANCE {
        notes.push(format!(
            "the arm reproduces the axes and tool points only to {worst:.2e} (m or rad): nearly parallel axes within \
             PARALLEL_TOLERANCE were treated as parallel"
        ));
    }
    Ok(FromAxes { arm, notes })
}

/// The Jacobian of the parameters of [`arm_from_axes`] (rows in the layout order of
/// [`SerialArm::chain`]: `base.x` … `base.yaw`, `a1`, `alpha1`, `d1`, `theta1`, …, the
/// tools, the gains) with respect to each axis's 4 line coordinates and each tool point's
/// 3 coordinates (columns: for axis j, rotations of the direction by a small angle about
/// the given point towards e1 and towards e2, then shifts of the point along e1 and e2,
/// with (e1, e2) = [`perpendicular_pair`] of the direction; then x, y, z of each tool
/// point), by central differences with step [`DIFFERENCE_STEP`] (angle differences
/// wrapped). Parameters fixed by the convention choices have zero rows. Errors as for
/// [`arm_from_axes`].
pub fn parameter_jacobian(axes: &[JointAxis], q: &[f64], tools: &[Vector3<f64>], nominal: &SerialArm) -> Result<DMatrix<f64>, AxesError> {
    let center = arm_from_axes(axes, q, tools, nominal)?;
    let (_, layout) = center.arm.chain();
    let angle: Vec<bool> = layout.params.iter().map(|p| p.quantity == Quantity::Angle).collect();
    let h = DIFFERENCE_STEP;
    let cols = 4 * axes.len() + 3 * tools.len();
    let mut jac = DMatrix::zeros(layout.len(), cols);
    let values = |axes: &[JointAxis], tools: &[Vector3<f64>]| -> Result<Vec<f64>, AxesError> {
        Ok(arm_from_axes_unverified(axes, q, tools, nominal)?.arm.values())
    };
    let mut set = |col: usize, plus: Vec<f64>, minus: Vec<f64>| {
        for k in 0..plus.len() {
            let diff = plus[k] - minus[k];
            jac[(k, col)] = if angle[k] { wrap(diff) } else { diff } / (2.0 * h);
        }
    };
    for j in 0..axes.len() {
        let u = axes[j].direction.normalize();
        let pair = perpendicular_pair(&u);
        for (c, e) in pair.iter().enumerate() {
            let (mut plus, mut minus) = (axes.to_vec(), axes.to_vec());
            plus[j].direction = u * h.cos() + e * h.sin();
            minus[j].direction = u * h.cos() - e * h.sin();
            set(4 * j + c, values(&plus, tools)?, values(&minus, tools)?);
            let (mut plus, mut minus) = (axes.to_vec(), axes.to_vec());
            plus[j].point += e * h;
            minus[j].point -= e * h;
            set(4 * j + 2 + c, values(&plus, tools)?, values(&minus, tools)?);
        }
    }
    for t in 0..tools.len() {
        for c in 0..3 {
            let (mut plus, mut minus) = (tools.to_vec(), tools.to_vec());
            plus[t][c] += h;
            minus[t][c] -= h;
            set(4 * axes.len() + 3 * t + c, values(axes, &plus)?, values(axes, &minus)?);
        }
    }
    Ok(jac)
}

/// 1-sigma standard errors of the parameters of [`arm_from_axes`] (layout order of
/// [`SerialArm::chain`], as [`parameter_jacobian`]) for independent errors of the axes and
/// tool points: `std[j] = (std_direction, std_point)` of axis j (rad, isotropic in the two
/// directions perpendicular to the axis; m, isotropic perpendicular to the axis, at its
/// given point) and `tool_std` (m, each coordinate of each tool point). Linear propagation,
/// σ_k² = Σ_c J_kc² σ_c² with J of [`parameter_jacobian`]. Convention-fixed parameters get 0.
///
/// Errors as for [`arm_from_axes`]; [`AxesError::Count`] if `std` has not one entry per
/// axis, [`AxesError::NonFinite`] for NaN or infinite standard deviations.
pub fn parameter_std(
    axes: &[JointAxis],
    std: &[(f64, f64)],
    q: &[f64],
    tools: &[Vector3<f64>],
    tool_std: f64,
    nominal: &SerialArm,
) -> Result<Vec<f64>, AxesError> {
    if std.len() != axes.len() {
        return Err(AxesError::Count {
            axes: std.len(),
            joints: nominal.joints.len(),
        });
    }
    if !(tool_std.is_finite() && std.iter().all(|(a, b)| a.is_finite() && b.is_finite())) {
        return Err(AxesError::NonFinite);
    }
    let jac = parameter_jacobian(axes, q, tools, nominal)?;
    let sigma: Vec<f64> = std
        .iter()
        .flat_map(|&(sd, sp)| [sd, sd, sp, sp])
        .chain(std::iter::repeat_n(tool_std, 3 * tools.len()))
        .collect();
    Ok((0..jac.nrows())
        .map(|k| (0..jac.ncols()).map(|c| (jac[(k, c)] * sigma[c]).powi(2)).sum::<f64>().sqrt())
        .collect())
}

/// The parameters the axes and tool points determine (module documentation), those the
/// paper's Table 5 compares (seed 003, equation 16, leaving out the n/a terms that depend
/// on the base and end-effector fixtures): DH a_i, alpha_i (i < n), d_i, theta_i
/// (1 < i < n); MDH a_i, alpha_i (i > 1), d_i, theta_i (1 < i < n). Fixed by convention:
/// DH theta1, d1 and row n; MDH row 1, theta_n, d_n.
pub fn determined_by_axes(convention: Convention, n: usize) -> Vec<String> {
    let (lo, hi) = match convention {
        Convention::Dh => (1, n.saturating_sub(1)),
        Convention::Mdh => (2, n),
    };
    let mut names = Vec::new();
    for i in lo..=hi {
        names.push(format!("a{i}"));
        names.push(format!("alpha{i}"));
    }
    for i in 2..n {
        names.push(format!("d{i}"));
        names.push(format!("theta{i}"));
    }
    names
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{FrameDerivatives, Kinematics};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};
    use std::f64::consts::FRAC_PI_2;

    fn rev(a: f64, alpha: f64, d: f64, theta: f64) -> DhRow {
        DhRow::new(JointType::Revolute, a, alpha, d, theta)
    }

    /// A DH arm with a base off the measurement frame and two marker points.
    fn dh_arm(joints: Vec<DhRow>) -> SerialArm {
        SerialArm {
            convention: Convention::Dh,
            joints,
            base: Frame6 {
                xyz: [1.2, -0.4, 0.3],
                rpy: [0.02, -0.03, 0.8],
            },
            tools: vec![
                Frame6 {
                    xyz: [0.05, 0.0, 0.1],
                    rpy: [0.1, 0.2, -0.3],
                },
                Frame6 {
                    xyz: [-0.03, 0.06, 0.12],
                    rpy: [0.0, 0.0, 0.0],
                },
            ],
            tool_ids: vec![1, 2],
            gains: Vec::new(),
        }
    }

    /// PUMA 560 (axes 2 ∥ 3, wrist axes intersecting).
    fn puma() -> SerialArm {
        let a = [0.0, 0.4318, 0.0203, 0.0, 0.0, 0.0];
        let alpha = [FRAC_PI_2, 0.0, -FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, 0.0];
        let d = [0.672, 0.0, 0.15005, 0.4318, 0.0, 0.0];
        dh_arm((0..6).map(|i| rev(a[i], alpha[i], d[i], 0.0)).collect())
    }

    /// Stanford-like arm: joint 3 prismatic along the boom, axes 3 and 4 coincident.
    fn stanford() -> SerialArm {
        dh_arm(vec![
            rev(0.0, -FRAC_PI_2, 0.412, 0.0),
            rev(0.0, FRAC_PI_2, 0.154, 0.0),
            DhRow::new(JointType::Prismatic, 0.0, 0.0, 0.05, -FRAC_PI_2),
            rev(0.0, -FRAC_PI_2, 0.0, 0.0),
            rev(0.0, FRAC_PI_2, 0.0, 0.0),
            rev(0.0, 0.0, 0.263, 0.0),
        ])
    }

    /// Sarcos-like 5-DOF arm: shoulder roll-pitch-roll (intersecting), elbow, forearm roll.
    fn sarcos() -> SerialArm {
        dh_arm(vec![
            rev(0.0, -FRAC_PI_2, 0.3, 0.0),
            rev(0.0, FRAC_PI_2, 0.0, FRAC_PI_2),
            rev(0.0, -FRAC_PI_2, 0.30, 0.0),
            rev(0.0, FRAC_PI_2, 0.0, 0.0),
            rev(0.0, 0.0, 0.25, 0.0),
        ])
    }

    /// The same arm in MDH: alpha and a move down one row (the last DH row has a = alpha = 0).
    fn dh_to_mdh(arm: &SerialArm) -> SerialArm {
        let n = arm.joints.len();
        assert!(arm.joints[n - 1].a == 0.0 && arm.joints[n - 1].alpha == 0.0);
        let joints = (0..n)
            .map(|i| {
                let (a, alpha) = if i == 0 {
                    (0.0, 0.0)
                } else {
                    (arm.joints[i - 1].a, arm.joints[i - 1].alpha)
                };
                DhRow { a, alpha, ..arm.joints[i] }
            })
            .collect();
        SerialArm {
            convention: Convention::Mdh,
            joints,
            ..arm.clone()
        }
    }

    fn perturb(arm: &SerialArm, rng: &mut ChaCha8Rng) -> SerialArm {
        let mut t = arm.clone();
        for r in &mut t.joints {
            r.a += rng.random_range(-0.005..0.005);
            r.d += rng.random_range(-0.005..0.005);
            r.alpha += rng.random_range(-0.02..0.02);
            r.theta += rng.random_range(-0.02..0.02);
        }
        for k in 0..3 {
            t.base.xyz[k] += rng.random_range(-0.03..0.03);
            t.base.rpy[k] += rng.random_range(-0.05..0.05);
        }
        for tool in &mut t.tools {
            for k in 0..3 {
                tool.xyz[k] += rng.random_range(-0.005..0.005);
                tool.rpy[k] += rng.random_range(-0.02..0.02);
            }
        }
        t
    }

    fn random_q(arm: &SerialArm, rng: &mut ChaCha8Rng, range: f64) -> Vec<f64> {
        arm.joints
            .iter()
            .map(|r| match r.joint_type {
                JointType::Revolute => rng.random_range(-range..range),
                JointType::Prismatic => rng.random_range(0.1..0.5),
            })
            .collect()
    }

    fn tool_points(arm: &SerialArm, q: &[f64]) -> Vec<Vector3<f64>> {
        let (chain, layout) = arm.chain();
        let phi = layout.nominal();
        (0..arm.tools.len())
            .map(|k| chain.tool_frame(&phi, q, k).translation.vector)
            .collect()
    }

    /// Frames 0 .. n of `arm` at `q`.
    fn frames_at(arm: &SerialArm, q: &[f64]) -> Vec<Isometry3<f64>> {
        let mut f = vec![arm.base.isometry()];
        for (r, &qj) in arm.joints.iter().zip(q) {
            let next = f[f.len() - 1] * link(r, arm.convention, qj);
            f.push(next);
        }
        f
    }

    fn assert_same_lines(got: &[JointAxis], want: &[JointAxis], tol: f64) {
        assert_eq!(got.len(), want.len());
        for (j, (g, w)) in got.iter().zip(want).enumerate() {
            let (gd, wd) = (g.direction.normalize(), w.direction.normalize());
            assert!((gd - wd).norm() < tol, "axis {}: direction {gd} vs {wd}", j + 1);
            let off = g.point - w.point;
            let dist = (off - wd * wd.dot(&off)).norm();
            assert!(dist < tol, "axis {}: point {dist:.3e} m off the line", j + 1);
            assert_eq!(g.joint_type, w.joint_type);
        }
    }

    /// Converts the axes and tool points of `truth` at `qstar` with `nominal` and checks the
    /// key property: (b) the result's axes at q* are the given ones to 1e-10, (a) its tool
    /// points equal the true arm's at q* and at 50 random readings to 1e-9 m.
    fn convert_and_check(nominal: &SerialArm, truth: &SerialArm, qstar: &[f64], rng: &mut ChaCha8Rng) -> FromAxes {
        let axes = axes_of(truth, qstar);
        let tools = tool_points(truth, qstar);
        let out = arm_from_axes(&axes, qstar, &tools, nominal).unwrap();
        assert_eq!(out.arm.convention, nominal.convention);
        assert_same_lines(&axes_of(&out.arm, qstar), &axes, 1e-10);
        for (g, w) in tool_points(&out.arm, qstar).iter().zip(&tools) {
            assert!((g - w).norm() < 1e-10);
        }
        for _ in 0..50 {
            let q = random_q(truth, rng, PI);
            for (k, (g, w)) in tool_points(&out.arm, &q).iter().zip(&tool_points(truth, &q)).enumerate() {
                assert!((g - w).norm() < 1e-9, "tool {k} at q = {q:?}: {:.3e} m off", (g - w).norm());
            }
        }
        out
    }

    fn value(arm: &SerialArm, name: &str) -> f64 {
        let (_, layout) = arm.chain();
        layout.nominal()[layout.index_of(name).unwrap_or_else(|| panic!("no parameter {name}"))]
    }

    fn assert_params(got: &SerialArm, want: &SerialArm, names: &[String], tol: f64) {
        for name in names {
            let (g, w) = (value(got, name), value(want, name));
            let diff = if name.starts_with("alpha") || name.starts_with("theta") {
                wrap(g - w)
            } else {
                g - w
            };
            assert!(diff.abs() < tol, "{name}: {g} vs true {w}");
        }
    }

    fn determinable(conv: Convention, n: usize, except: &[&str]) -> Vec<String> {
        let mut names = determined_by_axes(conv, n);
        names.retain(|s| !except.contains(&s.as_str()));
        names
    }

    fn assert_frames(got: &SerialArm, want: &SerialArm, q: &[f64], which: &[usize]) {
        let (g, w) = (frames_at(got, q), frames_at(want, q));
        for &f in which {
            let dp = (g[f].translation.vector - w[f].translation.vector).norm();
            let dr = g[f].rotation.angle_to(&w[f].rotation);
            assert!(dp < 1e-9 && dr < 1e-9, "frame {f}: {dp:.3e} m, {dr:.3e} rad off");
        }
    }

    /// The convention choices: fixed values are nominal, the base is on axis 1 (DH).
    fn assert_convention_choices(out: &SerialArm, nominal: &SerialArm, truth: &SerialArm, q: &[f64]) {
        let n = nominal.joints.len();
        let nom = |name: &str| value(nominal, name);
        let fixed: Vec<String> = match nominal.convention {
            Convention::Dh => ["theta1", "d1"]
                .iter()
                .map(|s| s.to_string())
                .chain(["a", "alpha", "d", "theta"].iter().map(|p| format!("{p}{n}")))
                .collect(),
            Convention::Mdh => ["a1", "alpha1", "d1", "theta1"]
                .iter()
                .map(|s| s.to_string())
                .chain([format!("d{n}"), format!("theta{n}")])
                .collect(),
        };
        for name in &fixed {
            assert_eq!(value(out, name), nom(name), "{name} should be nominal");
        }
        for (t, tn) in out.tools.iter().zip(&nominal.tools) {
            assert_eq!(t.rpy, tn.rpy);
        }
        if nominal.convention == Convention::Dh {
            // Base z = axis 1 and base origin on axis 1 (the determinable part of the base).
            let (b, axis) = (out.base.isometry(), axes_of(truth, q)[0]);
            assert!((b.rotation * Vector3::z() - axis.direction).norm() < 1e-10);
            let off = b.translation.vector - axis.point;
            assert!((off - axis.direction * axis.direction.dot(&off)).norm() < 1e-10);
        }
    }

    fn recover_perturbed(nominal: &SerialArm, seed: u64) -> Vec<FromAxes> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = nominal.joints.len();
        let mut outs = Vec::new();
        for _ in 0..4 {
            let truth = perturb(nominal, &mut rng);
            let qstar = random_q(&truth, &mut rng, 1.5);
            let out = convert_and_check(nominal, &truth, &qstar, &mut rng);
            assert_params(&out.arm, &truth, &determinable(nominal.convention, n, &[]), 1e-9);
            assert_frames(&out.arm, &truth, &qstar, &(1..n).collect::<Vec<_>>());
            assert_convention_choices(&out.arm, nominal, &truth, &qstar);
            outs.push(out);
        }
        outs
    }

    fn has_note(out: &FromAxes, words: &[&str]) -> bool {
        out.notes.iter().any(|n| words.iter().all(|w| n.contains(w)))
    }

    #[test]
    fn mdh_test_arms_equal_their_dh_originals() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for arm in [puma(), stanford(), sarcos()] {
            let mdh = dh_to_mdh(&arm);
            for _ in 0..10 {
                let q = random_q(&arm, &mut rng, PI);
                for (a, b) in tool_points(&arm, &q).iter().zip(&tool_points(&mdh, &q)) {
                    assert!((a - b).norm() < 1e-12);
                }
            }
        }
    }

    /// axes_of against the chain's analytic Jacobian in the readings: a revolute joint moves
    /// the tool by dω = u, dp = u × (p − c); a prismatic one by dp = u.
    #[test]
    fn axes_of_matches_the_chain_screws() {
        let mut rng = ChaCha8Rng::seed_from_u64(17);
        for trial in 0..20 {
            let n = rng.random_range(1..7);
            let joints = (0..n)
                .map(|_| {
                    let t = if rng.random_bool(0.3) {
                        JointType::Prismatic
                    } else {
                        JointType::Revolute
                    };
                    DhRow::new(
                        t,
                        rng.random_range(-0.5..0.5),
                        rng.random_range(-3.0..3.0),
                        rng.random_range(-0.5..0.5),
                        rng.random_range(-3.0..3.0),
                    )
                })
                .collect();
            let mut arm = perturb(&dh_arm(joints), &mut rng);
            if trial % 2 == 1 {
                arm.convention = Convention::Mdh;
            }
            let q = random_q(&arm, &mut rng, PI);
            let (chain, layout) = arm.chain();
            let phi = layout.nominal();
            let axes = axes_of(&arm, &q);
            let mut d = FrameDerivatives::for_model(&chain);
            chain.tool_derivatives(&phi, &q, 0, &mut d);
            let p = d.frame.translation.vector;
            for (j, ax) in axes.iter().enumerate() {
                let (dp, dw) = match ax.joint_type {
                    JointType::Revolute => (ax.direction.cross(&(p - ax.point)), ax.direction),
                    JointType::Prismatic => (ax.direction, Vector3::zeros()),
                };
                assert!(
                    (dp - d.dp_dq[j]).norm() < 1e-12 && (dw - d.dw_dq[j]).norm() < 1e-12,
                    "trial {trial} joint {j}"
                );
            }
        }
    }

    #[test]
    fn puma_dh_from_axes_reproduces_the_true_arm() {
        for out in recover_perturbed(&puma(), 1) {
            // alpha2 = ±0.02 from parallel: exact but ill-conditioned.
            assert!(has_note(&out, &["axes 2 and 3 are nearly parallel", "Hayati"]), "{:?}", out.notes);
            assert!(has_note(&out, &["last row 6"]));
        }
    }

    #[test]
    fn puma_mdh_from_axes_reproduces_the_true_arm() {
        for out in recover_perturbed(&dh_to_mdh(&puma()), 2) {
            assert!(has_note(&out, &["axes 2 and 3 are nearly parallel"]));
            assert!(has_note(&out, &["row 1 (alpha1, a1, theta1, d1) kept nominal"]));
        }
    }

    #[test]
    fn stanford_prismatic_from_axes_reproduces_the_true_arm() {
        for nominal in [stanford(), dh_to_mdh(&stanford())] {
            for out in recover_perturbed(&nominal, 3) {
                assert!(has_note(&out, &["joint 3 is prismatic"]));
            }
        }
    }

    #[test]
    fn sarcos_5dof_from_axes_reproduces_the_true_arm() {
        for nominal in [sarcos(), dh_to_mdh(&sarcos())] {
            recover_perturbed(&nominal, 4);
        }
    }

    /// One-joint arms (revolute and prismatic, DH and MDH): everything but the line is a
    /// convention choice; the key property still holds.
    #[test]
    fn single_joint_arms() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for t in [JointType::Revolute, JointType::Prismatic] {
            for conv in [Convention::Dh, Convention::Mdh] {
                let mut nominal = dh_arm(vec![DhRow::new(t, 0.1, 0.4, 0.2, 0.3)]);
                nominal.convention = conv;
                let truth = perturb(&nominal, &mut rng);
                let qstar = random_q(&truth, &mut rng, 1.5);
                let out = convert_and_check(&nominal, &truth, &qstar, &mut rng);
                assert_eq!(out.arm.joints[0], nominal.joints[0]);
            }
        }
    }

    /// Exactly parallel axes 2 and 3: the normal is placed at the nominal d2, d3 takes up
    /// the rest (d2 + d3 is determined), with a note; everything else as before.
    #[test]
    fn parallel_axes_keep_nominal_d_and_are_noted() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        for conv in [Convention::Dh, Convention::Mdh] {
            let nominal = if conv == Convention::Dh { puma() } else { dh_to_mdh(&puma()) };
            for _ in 0..3 {
                let mut truth = perturb(&nominal, &mut rng);
                // The twist between axes 2 and 3: DH alpha2, MDH alpha3.
                let twist = if conv == Convention::Dh { 1 } else { 2 };
                truth.joints[twist].alpha = 0.0;
                let qstar = random_q(&truth, &mut rng, 1.5);
                let out = convert_and_check(&nominal, &truth, &qstar, &mut rng);
                assert!(
                    has_note(&out, &["axes 2 and 3 are parallel", "d2 = nominal", "Hayati"]),
                    "{:?}",
                    out.notes
                );
                assert!(!has_note(&out, &["nearly parallel"]));
                assert_eq!(out.arm.joints[1].d, nominal.joints[1].d);
                let sum = |a: &SerialArm| a.joints[1].d + a.joints[2].d;
                assert!((sum(&out.arm) - sum(&truth)).abs() < 1e-9);
                let n = nominal.joints.len();
                assert_params(&out.arm, &truth, &determinable(conv, n, &["d2", "d3"]), 1e-9);
                assert_frames(&out.arm, &truth, &qstar, &[1, 3, 4, 5]);
                assert_convention_choices(&out.arm, &nominal, &truth, &qstar);
            }
        }
    }

    /// Exactly intersecting wrist axes (a = 0 exactly, sign by alpha) and coincident axes
    /// 3 (prismatic) and 4 of the Stanford arm (theta3, d3 nominal).
    #[test]
    fn intersecting_and_coincident_axes_are_noted() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for conv in [Convention::Dh, Convention::Mdh] {
            let shift = usize::from(conv == Convention::Mdh);
            let to = |arm: SerialArm| if conv == Convention::Dh { arm } else { dh_to_mdh(&arm) };
            // PUMA wrist: axes 4, 5 and 5, 6 intersect (DH a4 = a5 = 0, MDH a5 = a6 = 0).
            let nominal = to(puma());
            let mut truth = perturb(&nominal, &mut rng);
            truth.joints[3 + shift].a = 0.0;
            truth.joints[4 + shift].a = 0.0;
            let qstar = random_q(&truth, &mut rng, 1.5);
            let out = convert_and_check(&nominal, &truth, &qstar, &mut rng);
            assert!(
                has_note(&out, &["axes 4 and 5 intersect"]) && has_note(&out, &["axes 5 and 6 intersect"]),
                "{:?}",
                out.notes
            );
            assert_eq!(out.arm.joints[3 + shift].a, 0.0);
            assert_eq!(out.arm.joints[4 + shift].a, 0.0);
            assert_params(&out.arm, &truth, &determinable(conv, 6, &[]), 1e-9);

            // Stanford boom: prismatic axis 3 and roll axis 4 coincide (DH a3 = alpha3 = 0).
            let nominal = to(stanford());
            let mut truth = perturb(&nominal, &mut rng);
            truth.joints[2 + shift].a = 0.0;
            truth.joints[2 + shift].alpha = 0.0;
            let qstar = random_q(&truth, &mut rng, 1.5);
            let out = convert_and_check(&nominal, &truth, &qstar, &mut rng);
            assert!(has_note(&out, &["axes 3 and 4 coincide"]), "{:?}", out.notes);
            assert_eq!(out.arm.joints[2].theta, nominal.joints[2].theta);
            assert_eq!(out.arm.joints[2].d, nominal.joints[2].d);
            assert_eq!(out.arm.joints[2 + shift].a, 0.0);
            let except = ["d3", "theta3", "d4", "theta4"];
            assert_params(&out.arm, &truth, &determinable(conv, 6, &except), 1e-9);
        }
    }

    /// Linear propagation against 400 Monte Carlo conversions of axes perturbed by their
    /// stated sigmas (PUMA, DH and MDH).
    #[test]
    fn parameter_std_matches_monte_carlo() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        for (nominal, names) in [
            (puma(), ["a2", "alpha1", "alpha2", "a3", "alpha3", "d4", "theta3"]),
            (dh_to_mdh(&puma()), ["a3", "alpha2", "alpha3", "a4", "alpha4", "d4", "theta3"]),
        ] {
            let mut truth = perturb(&nominal, &mut rng);
            // Axes 2 and 3 0.03 rad from parallel: the linearisation needs axis errors small
            // against that angle (a2 of nearly parallel axes is quadratic in the tilt).
            let twist = if nominal.convention == Convention::Dh { 1 } else { 2 };
            truth.joints[twist].alpha = 0.03;
            let qstar = random_q(&truth, &mut rng, 1.5);
            let axes = axes_of(&truth, &qstar);
            let tools = tool_points(&truth, &qstar);
            let (sd, sp, st) = (1e-4, 1e-4, 5e-5);
            let std = vec![(sd, sp); axes.len()];
            let pred = parameter_std(&axes, &std, &qstar, &tools, st, &nominal).unwrap();
            let (_, layout) = nominal.chain();
            assert_eq!(pred.len(), layout.len());
            // Convention-fixed parameters have no spread.
            assert_eq!(pred[layout.index_of("theta1").unwrap()], 0.0);
            assert_eq!(pred[layout.index_of("d1").unwrap()], 0.0);
            let runs = 400;
            let mut samples = vec![Vec::with_capacity(runs); layout.len()];
            let mut g = || -> f64 { StandardNormal.sample(&mut rng) };
            for _ in 0..runs {
                let noisy: Vec<JointAxis> = axes
                    .iter()
                    .map(|a| {
                        let [e1, e2] = perpendicular_pair(&a.direction);
                        JointAxis {
                            direction: (a.direction + (e1 * g() + e2 * g()) * sd).normalize(),
                            point: a.point + (e1 * g() + e2 * g()) * sp,
                            joint_type: a.joint_type,
                        }
                    })
                    .collect();
                let noisy_tools: Vec<Vector3<f64>> = tools.iter().map(|t| t + Vector3::new(g(), g(), g()) * st).collect();
                let phi = arm_from_axes(&noisy, &qstar, &noisy_tools, &nominal)
                    .unwrap()
                    .arm
                    .chain()
                    .1
                    .nominal();
                for (s, v) in samples.iter_mut().zip(phi) {
                    s.push(v);
                }
            }
            for name in names {
                let k = layout.index_of(name).unwrap();
                let s = &samples[k];
                let mean = s.iter().sum::<f64>() / runs as f64;
                let mc = (s.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (runs - 1) as f64).sqrt();
                let ratio = mc / pred[k];
                eprintln!(
                    "{:?} {name}: Monte Carlo {mc:.4e}, linear {:.4e}, ratio {ratio:.3}",
                    nominal.convention, pred[k]
                );
                assert!(
                    (0.85..1.15).contains(&ratio),
                    "{name}: Monte Carlo {mc:.3e} vs linear {:.3e}",
                    pred[k]
                );
            }
        }
    }

    #[test]
    fn wrong_counts_and_non_finite_inputs_are_errors() {
        let nominal = puma();
        let q = [0.1, -0.2, 0.3, 0.4, -0.5, 0.6];
        let axes = axes_of(&nominal, &q);
        let tools = tool_points(&nominal, &q);
        let std = vec![(1e-4, 1e-4); 6];
        let err = |r: Result<FromAxes, AxesError>| r.unwrap_err();
        assert_eq!(
            err(arm_from_axes(&axes[..5], &q, &tools, &nominal)),
            AxesError::Count { axes: 5, joints: 6 }
        );
        assert_eq!(
            err(arm_from_axes(&axes, &q[..4], &tools, &nominal)),
            AxesError::Count { axes: 4, joints: 6 }
        );
        assert_eq!(
            err(arm_from_axes(&axes, &q, &tools[..1], &nominal)),
            AxesError::Tools { given: 1, expected: 2 }
        );
        let mut bad = axes.clone();
        bad[2].direction.y = f64::NAN;
        assert_eq!(err(arm_from_axes(&bad, &q, &tools, &nominal)), AxesError::NonFinite);
        let mut bad = axes.clone();
        bad[0].point.x = f64::INFINITY;
        assert_eq!(err(arm_from_axes(&bad, &q, &tools, &nominal)), AxesError::NonFinite);
        let mut bad_q = q;
        bad_q[3] = f64::NAN;
        assert_eq!(err(arm_from_axes(&axes, &bad_q, &tools, &nominal)), AxesError::NonFinite);
        let bad_tools = vec![tools[0], Vector3::new(0.0, f64::NAN, 0.0)];
        assert_eq!(err(arm_from_axes(&axes, &q, &bad_tools, &nominal)), AxesError::NonFinite);
        let mut bad_nominal = nominal.clone();
        bad_nominal.joints[1].a = f64::NAN;
        assert_eq!(err(arm_from_axes(&axes, &q, &tools, &bad_nominal)), AxesError::NonFinite);
        let mut bad = axes.clone();
        bad[1].direction = Vector3::zeros();
        assert!(matches!(
            err(arm_from_axes(&bad, &q, &tools, &nominal)),
            AxesError::Degenerate { joint: 2, .. }
        ));
        let mut bad = axes.clone();
        bad[4].joint_type = JointType::Prismatic;
        assert!(matches!(
            err(arm_from_axes(&bad, &q, &tools, &nominal)),
            AxesError::Degenerate { joint: 5, .. }
        ));
        let empty = SerialArm {
            joints: Vec::new(),
            ..nominal.clone()
        };
        assert!(matches!(
            err(arm_from_axes(&[], &[], &[], &empty)),
            AxesError::Degenerate { joint: 0, .. }
        ));

        assert_eq!(
            parameter_std(&axes, &std[..3], &q, &tools, 1e-4, &nominal).unwrap_err(),
            AxesError::Count { axes: 3, joints: 6 }
        );
        let mut bad_std = std.clone();
        bad_std[0].1 = f64::NAN;
        assert_eq!(
            parameter_std(&axes, &bad_std, &q, &tools, 1e-4, &nominal).unwrap_err(),
            AxesError::NonFinite
        );
        assert_eq!(
            parameter_std(&axes, &std, &q, &tools, f64::NAN, &nominal).unwrap_err(),
            AxesError::NonFinite
        );
        let mut bad = axes.clone();
        bad[5].direction.z = f64::NAN;
        assert_eq!(
            parameter_std(&bad, &std, &q, &tools, 1e-4, &nominal).unwrap_err(),
            AxesError::NonFinite
        );

        for e in [
            AxesError::Count { axes: 5, joints: 6 },
            AxesError::Tools { given: 1, expected: 2 },
            AxesError::Degenerate {
                joint: 2,
                why: "zero".to_string(),
            },
            AxesError::NonFinite,
        ] {
            assert!(!e.to_string().is_empty());
        }
        assert!(AxesError::Count { axes: 5, joints: 6 }.to_string().contains('5'));

        // Gains are not determined: returned as 0, with a note.
        let mut with_gain = nominal.clone();
        with_gain.gains = vec![1];
        with_gain.joints[1].gain = 0.01;
        let out = arm_from_axes(&axes, &q, &tools, &with_gain).unwrap();
        assert_eq!(out.arm.gains, vec![1]);
        assert_eq!(out.arm.joints[1].gain, 0.0);
        assert!(has_note(&out, &["gains set to 0"]));

        // No tool points: nominal tools kept, with a note.
        let out = arm_from_axes(&axes, &q, &[], &nominal).unwrap();
        assert_eq!(out.arm.tools, nominal.tools);
        assert!(has_note(&out, &["no tool points given"]));
        assert_same_lines(&axes_of(&out.arm, &q), &axes, 1e-10);
    }
}
