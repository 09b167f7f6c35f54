//! Conversions between serial arms ([`SerialArm`], DH/MDH tables with base and tool frames)
//! and URDF chains ([`UrdfChain`]).
//!
//! Notation: `Rz`, `Rx` are rotations about the local z and x axes, `Tz`, `Tx` translations
//! along them, `B` the base frame and `E` the tool frame (`tools[0]`) of the arm, `q_i` the
//! reading of joint `i`, and `M_i(q) = Rz(q)` for a revolute, `Tz(q)` for a prismatic joint.
//! Since `Rz` and `Tz` commute, every DH/MDH link transform splits into a constant part and
//! a motion about or along a z axis:
//!
//! ```text
//!     DH:   A_i(q) = Rz(theta_i + q) Tz(d_i) Tx(a_i) Rx(alpha_i)  =  M_i(q) F_i,
//!           F_i    = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)
//!     MDH:  A_i(q) = Rx(alpha_i) Tx(a_i) Rz(theta_i + q) Tz(d_i)  =  G_i M_i(q),
//!           G_i    = Rx(alpha_i) Tx(a_i) Rz(theta_i) Tz(d_i)
//! ```
//!
//! (for a prismatic joint `q` is added to `d_i` instead of `theta_i`), and the arm's forward
//! kinematics `T(q) = B A_1(q_1) ... A_N(q_N) E` is a URDF chain
//! `O_1 M_1(q_1) O_2 M_2(q_2) ... O_N M_N(q_N) O_E` with z joint axes ([`serial_to_chain`];
//! its URDF text is `io::urdf::serial_to_urdf`).
//! The other way ([`urdf_to_serial`]) places DH/MDH frames on the joint axes of the URDF
//! at q = 0 by the classic line geometry (common normals of consecutive axes).

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

use super::serial::{read_row, Convention, DhRow, SerialArm};
use super::urdf_chain::{UrdfChain, UrdfJoint, UrdfJointKind};
use super::{Frame6, JointType, Kinematics};
use crate::error::{Error, Location, Result};
use crate::geometry::rotation::rpy_from_rotation;

/// Consecutive joint axes whose directions differ by less than this (sine of the angle)
/// are treated as parallel; the approximation moves the chain by at most this angle times
/// the lever arm.
pub const PARALLEL_TOLERANCE: f64 = 1e-10;

/// A common normal farther than this factor times the size of the chain (1 m plus the
/// lengths of all joint origins) from the joint frames is refused: the DH/MDH parameters of
/// such nearly parallel axes (huge, cancelling `d`) would lose the accuracy of `f64`.
pub const FAR_NORMAL_FACTOR: f64 = 1e5;

/// Relative accuracy that [`urdf_to_serial`] checks its result to (forward kinematics at
/// q = 0 and three other configurations, position relative to the size of the chain).
pub const CHECK_TOLERANCE: f64 = 1e-8;

fn rot(axis: Vector3<f64>, v: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_unchecked(axis), v),
    )
}

fn rz(v: f64) -> Isometry3<f64> {
    rot(Vector3::z(), v)
}

fn rx(v: f64) -> Isometry3<f64> {
    rot(Vector3::x(), v)
}

fn trans(x: f64, y: f64, z: f64) -> Isometry3<f64> {
    Isometry3::translation(x, y, z)
}

/// The constant part of a link transform: `F_i` (DH) or `G_i` (MDH) of the module
/// documentation.
fn constant_part(row: &DhRow, convention: Convention) -> Isometry3<f64> {
    match convention {
        Convention::Dh => rz(row.theta) * trans(row.a, 0.0, row.d) * rx(row.alpha),
        Convention::Mdh => rx(row.alpha) * trans(row.a, 0.0, row.d) * rz(row.theta),
    }
}

/// xyz + rpy of an isometry, with the rpy of [`rpy_from_rotation`] (accurate at and near
/// pitch = ±pi/2).
fn frame6(t: &Isometry3<f64>) -> Frame6 {
    let v = t.translation.vector;
    Frame6 {
        xyz: [v.x, v.y, v.z],
        rpy: rpy_from_rotation(&t.rotation.to_rotation_matrix()),
    }
}

/// The URDF chain `base_link -> link1 -> ... -> linkN -> tool0` of a serial arm (joints
/// `joint1 .. jointN` and the fixed joint `tool0_joint`); see [`serial_to_urdf`].
pub fn serial_to_chain(arm: &SerialArm, robot_name: &str) -> UrdfChain {
    let n = arm.joints.len();
    let base = arm.base.isometry();
    let tool = arm.tools.first().map_or_else(Isometry3::identity, Frame6::isometry);
    // origins[k]: origin of joint k+1 (k < n), origins[n]: origin of tool0_joint.
    let mut origins = Vec::with_capacity(n + 1);
    match arm.convention {
        Convention::Dh => {
            // O_1 = B, O_{i+1} = F_i, O_E = F_N E.
            origins.push(base);
            for row in &arm.joints {
                origins.push(constant_part(row, Convention::Dh));
            }
            let last = origins.len() - 1;
            origins[last] *= tool;
        }
        Convention::Mdh => {
            // O_1 = B G_1, O_i = G_i, O_E = E.
            for row in &arm.joints {
                origins.push(constant_part(row, Convention::Mdh));
            }
            match origins.first_mut() {
                Some(o) => *o = base * *o,
                None => origins.push(base),
            }
            if n > 0 {
                origins.push(tool);
            } else {
                origins[0] *= tool;
            }
        }
    }
    let link = |k: usize| {
        if k == 0 {
            "base_link".to_string()
        } else {
            format!("link{k}")
        }
    };
    let mut joints = Vec::with_capacity(n + 1);
    for (k, o) in origins.iter().enumerate() {
        let f = frame6(o);
        let (name, kind, child, limits) = if k < n {
            match arm.joints[k].joint_type {
                JointType::Revolute => (
                    format!("joint{}", k + 1),
                    UrdfJointKind::Revolute,
                    link(k + 1),
                    Some((-std::f64::consts::PI, std::f64::consts::PI)),
                ),
                JointType::Prismatic => (format!("joint{}", k + 1), UrdfJointKind::Prismatic, link(k + 1), Some((0.0, 1.0))),
            }
        } else {
            ("tool0_joint".to_string(), UrdfJointKind::Fixed, "tool0".to_string(), None)
        };
        joints.push(UrdfJoint {
            name,
            kind,
            parent: link(k),
            child,
            xyz: f.xyz,
            rpy: f.rpy,
            axis: if kind == UrdfJointKind::Fixed {
                [1.0, 0.0, 0.0]
            } else {
                [0.0, 0.0, 1.0]
            },
            limits,
        });
    }
    UrdfChain {
        robot_name: robot_name.to_string(),
        base_link: "base_link".to_string(),
        tip_link: "tool0".to_string(),
        joints,
    }
}
/// A joint axis at q = 0 in the base link frame: the line through `p` along unit `z`.
struct Axis<'a> {
    joint: &'a UrdfJoint,
    kind: JointType,
    p: Vector3<f64>,
    z: Vector3<f64>,
}

/// A common normal: from `s` on one axis to `e` on the next, along unit `x`.
#[derive(Clone, Copy)]
struct Normal {
    s: Vector3<f64>,
    e: Vector3<f64>,
    x: Vector3<f64>,
}

/// The unit projection of `v` on the plane normal to unit `z`, or of `w` if `v` is too
/// close to `z` (for orthonormal `v`, `w`, one of them has a projection of length >= 0.5).
fn perpendicular(v: Vector3<f64>, w: Vector3<f64>, z: Vector3<f64>) -> Vector3<f64> {
    let pv = v - z * z.dot(&v);
    if pv.norm() >= 0.5 {
        pv.normalize()
    } else {
        (w - z * z.dot(&w)).normalize()
    }
}

/// The frame with origin `o`, z axis `z` and x axis `x` (made orthogonal to `z`).
fn frame(o: Vector3<f64>, x: Vector3<f64>, z: Vector3<f64>) -> Isometry3<f64> {
    let z = z.normalize();
    let x = (x - z * z.dot(&x)).normalize();
    let y = z.cross(&x);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Isometry3::from_parts(Translation3::from(o), UnitQuaternion::from_rotation_matrix(&r))
}

/// Extracts the DH/MDH table of a URDF chain (its movable joints, base to tip), with the
/// base frame (`base_link` to frame 0) and one tool frame (last frame to `tip_link`).
/// The result's forward kinematics equals [`UrdfChain::forward_kinematics`] for every
/// reading (checked to [`CHECK_TOLERANCE`] before returning). Gains are zero.
///
/// Method (classic line geometry, at q = 0, in the `base_link` frame): joint i is the line
/// L_i through the origin p_i of its joint frame along its unit axis z_i (sign as in the
/// URDF, so that the table's q is the URDF reading). Between L_i and L_{i+1} the common
/// normal runs from s_i on L_i to e_i on L_{i+1} along unit x_i:
///
/// - skew or intersecting axes: with n = unit(z_{i+1} - (z_i . z_{i+1}) z_i) and
///   x_i = z_i × n, the feet are s_i = r + t z_i and e_i = p_{i+1} + u z_{i+1}, where
///   r = e_{i-1} is the point where the previous normal meets L_i,
///   u = ((r - p_{i+1}) . n) / (z_{i+1} . n) and t = u (z_i . z_{i+1}) - (r - p_{i+1}) . z_i;
/// - parallel axes (|z_i × z_{i+1}| < [`PARALLEL_TOLERANCE`]): the normal through r
///   (s_i = r, e_i its foot on L_{i+1}, so that the d between the two normals is 0), with
///   x_i = x_{i-1} when the axes coincide;
/// - x_i is negated when that makes x_i . x_{i-1} >= 0, so that a_i is signed and the
///   angle offsets stay within ±pi/2 where possible.
///
/// The ends, where the geometry leaves a choice: frame 0 has z_0 = z_1, origin e_0 = the
/// foot of the `base_link` origin on L_1, and x_0 = the projection of the `base_link` x
/// axis (its y axis if x is within 30 degrees of ±z_1); the last frame N has its z along
/// L_N, origin s_N = the foot on L_N of the flange's origin (the child link of the last
/// movable joint, so that fixed joints after it, such as a `tool0`, stay in the tool frame)
/// and x_N = the projection of the flange's x axis (or y). Frames are then
///
/// ```text
///     DH:   frame i  = (origin e_i, z_{i+1}, x_i)   i = 0 .. N-1;  frame N = (s_N, z_N, x_N)
///     MDH:  frame i  = (origin s_i, z_i,     x_i)   i = 1 .. N;    frame 0 as for DH
/// ```
///
/// and each row is read off the relative transform T = R|p of consecutive frames at q = 0
/// (theta_i and, for prismatic joints, d_i at q = 0 are the offsets):
///
/// ```text
///     DH  (T = Rz(theta) Tz(d) Tx(a) Rx(alpha)):  theta = atan2(R10, R00),
///         alpha = atan2(R21, R22), d = p_z, a = p_x cos theta + p_y sin theta
///     MDH (T = Rx(alpha) Tx(a) Rz(theta) Tz(d)):  alpha = atan2(-R12, R22),
///         theta = atan2(-R01, R00), a = p_x, d = p_z cos alpha - p_y sin alpha
/// ```
///
/// The last DH row has a_N = alpha_N = 0; the first MDH row has a_1 = alpha_1 = 0. Base
/// = frame 0, tool = frame N^-1 T_tip(0).
///
/// Errors: `Error::Input` for a chain without movable joints (field "link `tip`"), and for
/// two consecutive axes that are nearly but not exactly parallel, whose common normal lies
/// more than [`FAR_NORMAL_FACTOR`] chain sizes away (field "joint `name`" of the second
/// joint; the near-parallel singularity of DH and MDH: no table represents the chain
/// accurately in `f64`); `Error::Unsolvable` (field "link `tip`") if the table does not
/// reproduce the URDF forward kinematics.
pub fn urdf_to_serial(chain: &UrdfChain, convention: Convention) -> Result<SerialArm> {
    urdf_to_serial_at(chain, convention, None)
}

/// [`urdf_to_serial`] with the last frame N placed at the link `flange` (a link after the
/// last movable joint; `None`: that joint's child link), so that the fixed joints before it
/// fold into the last row's d and the ones after it stay in the tool. Published tables
/// differ in this choice (UR's d6 = 0.0922 puts frame 6 at `tool0`).
pub fn urdf_to_serial_at(chain: &UrdfChain, convention: Convention, flange_link: Option<&str>) -> Result<SerialArm> {
    let mut t = Isometry3::identity();
    let mut axes = Vec::new();
    // The flange frame at q = 0: the child link of the last movable joint, or `flange_link`.
    let mut flange = t;
    let mut flange_found = flange_link.is_none();
    for j in &chain.joints {
        t *= j.origin();
        if flange_link == Some(j.child.as_str()) {
            flange = t;
            flange_found = true;
        }
        let kind = match j.kind {
            UrdfJointKind::Revolute => JointType::Revolute,
            UrdfJointKind::Prismatic => JointType::Prismatic,
            UrdfJointKind::Fixed => continue,
        };
        if flange_link.is_none() {
            flange = t;
        } else if flange_found && flange_link != Some(j.child.as_str()) {
            return Err(Error::input(
                Location::default().field("--flange-link"),
                format!(
                    "link `{}` comes before the movable joint `{}`: the flange is a link after the chain's last movable joint",
                    flange_link.unwrap_or_default(),
                    j.name
                ),
            ));
        }
        axes.push(Axis {
            joint: j,
            kind,
            p: t.translation.vector,
            z: (t.rotation * Vector3::from(j.axis)).normalize(),
        });
    }
    let tip = t;
    if !flange_found {
        return Err(Error::input(
            Location::default().field("--flange-link"),
            format!(
                "link `{}` is not on the chain `{}` -> `{}`",
                flange_link.unwrap_or_default(),
                chain.base_link,
                chain.tip_link
            ),
        ));
    }
    let Some(first) = axes.first() else {
        return Err(Error::input(
            Location::default().field(format!("link `{}`", chain.tip_link)),
            format!(
                "the chain `{}` -> `{}` of robot `{}` has no movable joint; a DH/MDH table \
                 needs at least one",
                chain.base_link, chain.tip_link, chain.robot_name
            ),
        ));
    };
    let size = 1.0 + chain.joints.iter().map(|j| Vector3::from(j.xyz).norm()).sum::<f64>();
    let n = axes.len();

    // Normal 0 (base side) lands on L_1.
    let e0 = first.p + first.z * first.z.dot(&(-first.p));
    let mut normals = vec![Normal {
        s: e0,
        e: e0,
        x: perpendicular(Vector3::x(), Vector3::y(), first.z),
    }];
    for k in 1..n {
        let (a, c) = (&axes[k - 1], &axes[k]);
        let prev = normals[k - 1];
        let r = prev.e;
        let cross = a.z.cross(&c.z).norm();
        let (s, e, mut x) = if cross >= PARALLEL_TOLERANCE {
            let b = a.z.dot(&c.z);
            let nv = (c.z - a.z * b).normalize();
            let r0 = r - c.p;
            let u = r0.dot(&nv) / c.z.dot(&nv);
            let t = u * b - r0.dot(&a.z);
            let far = FAR_NORMAL_FACTOR * size;
            if t.abs() > far || u.abs() > far {
                return Err(Error::input(
                    Location::default().field(format!("joint `{}`", c.joint.name)),
                    format!(
                        "the axes of joints `{}` and `{}` are nearly parallel (angle {:.3e} \
                         rad) but not parallel: their common normal lies {:.3e} m away, \
                         beyond the {:.3e} m up to which DH/MDH parameters stay accurate (the \
                         near-parallel singularity of DH and MDH); make the axes exactly \
                         parallel in the URDF or use another parameterisation",
                        a.joint.name,
                        c.joint.name,
                        cross.asin(),
                        t.abs().max(u.abs()),
                        far
                    ),
                ));
            }
            (r + a.z * t, c.p + c.z * u, a.z.cross(&nv).normalize())
        } else {
            let e = c.p + c.z * c.z.dot(&(r - c.p));
            let v = e - r;
            let v = v - a.z * a.z.dot(&v);
            let x = if v.norm() > 1e-12 * size { v.normalize() } else { prev.x };
            (r, e, x)
        };
        if x.dot(&prev.x) < 0.0 {
            x = -x;
        }
        normals.push(Normal { s, e, x });
    }
    // Normal N starts on L_N, at the flange (the fixed joints after it, a tool, stay in
    // the tool frame).
    let last = &axes[n - 1];
    let sn = last.p + last.z * last.z.dot(&(flange.translation.vector - last.p));
    normals.push(Normal {
        s: sn,
        e: sn,
        x: perpendicular(flange.rotation * Vector3::x(), flange.rotation * Vector3::y(), last.z),
    });

    let frames: Vec<Isometry3<f64>> = (0..=n)
        .map(|i| {
            let nm = &normals[i];
            match (convention, i) {
                (_, 0) => frame(nm.e, nm.x, axes[0].z),
                (_, i) if i == n => frame(nm.s, nm.x, axes[n - 1].z),
                (Convention::Dh, i) => frame(nm.e, nm.x, axes[i].z),
                (Convention::Mdh, i) => frame(nm.s, nm.x, axes[i - 1].z),
            }
        })
        .collect();
    let joints = (1..=n)
        .map(|i| {
            let (a, alpha, d, theta) = read_row(&(frames[i - 1].inverse() * frames[i]), convention);
            DhRow::new(axes[i - 1].kind, a, alpha, d, theta)
        })
        .collect();
    let arm = SerialArm {
        convention,
        joints,
        base: frame6(&frames[0]),
        tools: vec![frame6(&(frames[n].inverse() * tip))],
        tool_ids: vec![1],
        gains: Vec::new(),
    };
    check(&arm, chain, &axes, size)?;
    Ok(arm)
}

/// Checks the arm's forward kinematics against the chain's at q = 0 and three other
/// readings.
fn check(arm: &SerialArm, chain: &UrdfChain, axes: &[Axis], size: f64) -> Result<()> {
    let (model, layout) = arm.chain();
    let phi = layout.nominal();
    let n = axes.len();
    for k in 0..4 {
        let q: Vec<f64> = (0..n)
            .map(|j| {
                let s = if k == 0 {
                    0.0
                } else {
                    (1.7 * (j + 1) as f64 + 2.3 * k as f64).sin()
                };
                match axes[j].kind {
                    JointType::Revolute => 2.0 * s,
                    JointType::Prismatic => 0.3 * s,
                }
            })
            .collect();
        let want = chain.forward_kinematics(&q);
        let got = model.tool_frame(&phi, &q, 0);
        let dp = (want.translation.vector - got.translation.vector).norm();
        let dr = want.rotation.angle_to(&got.rotation);
        if dp > CHECK_TOLERANCE * (size + 1.0) || dr > CHECK_TOLERANCE {
            return Err(Error::unsolvable(
                Location::default().field(format!("link `{}`", chain.tip_link)),
                format!(
                    "the {:?} table extracted from the chain `{}` -> `{}` does not reproduce \
                     its forward kinematics (off by {dp:.3e} m, {dr:.3e} rad at q = {q:?})",
                    arm.convention, chain.base_link, chain.tip_link
                ),
            ));
        }
    }
    Ok(())
}

/// The same arm in another convention: the table of [`urdf_to_serial`] of
/// [`serial_to_chain`] (with the flange, i.e. no tool, as the tip), with every tool frame
/// `E_k` re-expressed in the new last frame (`E_k' = F_N'^-1 F_N E_k` at q = 0) and the
/// gains kept (joint by joint). Errors as for [`urdf_to_serial`].
pub fn change_convention(arm: &SerialArm, convention: Convention) -> Result<SerialArm> {
    let flange = SerialArm {
        tools: Vec::new(),
        ..arm.clone()
    };
    let mut out = urdf_to_serial(&serial_to_chain(&flange, "arm"), convention)?;
    // New body * tools[0] = old flange, so old flange * E_k = new body * tools[0] * E_k.
    let to_old_flange = out.tools[0].isometry();
    out.tools = arm.tools.iter().map(|e| frame6(&(to_old_flange * e.isometry()))).collect();
    for (new, old) in out.joints.iter_mut().zip(&arm.joints) {
        new.gain = old.gain;
    }
    out.gains = arm.gains.clone();
    out.tool_ids = arm.tool_ids.clone();
    Ok(out)
}
