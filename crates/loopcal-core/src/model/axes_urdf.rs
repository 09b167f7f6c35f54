//! A URDF arm's joint origins from measured joint axes (seed 003's axes-to-parameters step
//! for URDF chains).
//!
//! A URDF joint frame J_i turns about (or slides along) its `axis` a_i through its origin,
//! so a measured axis line (point c_i, direction u_i) at readings q fixes 4 of J_i's 6
//! degrees of freedom: its origin on the line and R_i a_i = u_i (a prismatic axis fixes the
//! direction only). The other two (the origin's place along the line and the rotation about
//! the axis) are taken from the nominal chain, base to tip: with P the frame before joint
//! i's origin (the previous joints moved by their readings, fixed joints nominal) and
//! N = P O_i the nominal joint frame, J_i is N turned by the least rotation taking R_N a_i
//! to u_i, its origin projected onto the line, then turned about and slid along its axis so
//! that the next measured axis lies, seen from the joint's child frame, in its nominal
//! direction about the axis (the perpendicular part of the next direction; of the offset to
//! it for parallel axes) and meets their common normal at the nominal place along it (no
//! slide between parallel axes, where that place is not defined; a prismatic joint, whose
//! axis has no line, is moved across so that the next axis's line passes its nominal
//! place). The last joint stays as projected: the tool points take the rest. The new
//! origin is P^-1 J_i (its
//! correction `J.x` ... `J.yaw`, with `J.offset` 0). The base is chosen so that the first
//! movable joint keeps its nominal origin, and the tool points are the measured ones
//! carried into the tip link. The result
//! reproduces the axes and tool points exactly, hence the arm's kinematics at every
//! reading.

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};

use super::axes::{AxesError, JointAxis};
use super::serial::tool_prefix;
use super::urdf_arm::UrdfArm;
use super::urdf_chain::UrdfJointKind;
use super::{Frame6, FrameDerivatives, JointType, Kinematics};
use crate::geometry::register::register;
use crate::geometry::rotation::rotation_from_rpy;

/// Largest disagreement (m or rad) of the rebuilt arm's axes and tool points with the
/// inputs before a note says so.
const REPRODUCE_TOLERANCE: f64 = 1e-9;

/// Length of a direction's (or offset's) part across an axis below which it gives no turn
/// about that axis (m or unit vector).
const PARALLEL: f64 = 1e-6;

/// The values (in `nominal.chain()`'s layout) of the URDF arm whose joint axes at readings
/// `q` are `axes` and whose tool points at `q` are `tools` (one per tool of `nominal`, or
/// none: the nominal tools are kept), and notes on the choices made (module
/// documentation). `verify` checks that the result reproduces its inputs.
pub fn urdf_from_axes(
    axes: &[JointAxis],
    q: &[f64],
    tools: &[Vector3<f64>],
    nominal: &UrdfArm,
    verify: bool,
) -> Result<(Vec<f64>, Vec<String>), AxesError> {
    let types = nominal.joint_types();
    let n = types.len();
    if axes.len() != n || q.len() != n {
        return Err(AxesError::Count {
            axes: axes.len().min(q.len()),
            joints: n,
        });
    }
    if !tools.is_empty() && tools.len() != nominal.tools.len() {
        return Err(AxesError::Tools {
            given: tools.len(),
            expected: nominal.tools.len(),
        });
    }
    let finite = |v: &Vector3<f64>| v.iter().all(|x| x.is_finite());
    if axes.iter().any(|a| !finite(&a.direction) || !finite(&a.point)) || q.iter().any(|v| !v.is_finite()) || !tools.iter().all(finite) {
        return Err(AxesError::NonFinite);
    }
    for (k, (a, t)) in axes.iter().zip(&types).enumerate() {
        if a.direction.norm() == 0.0 || a.joint_type != *t {
            return Err(AxesError::Degenerate {
                joint: k + 1,
                why: "a zero direction, or a joint type other than the nominal arm's".into(),
            });
        }
    }
    // The nominal arm moved rigidly onto the measurements first, so that an instrument
    // frame far from the nominal base leaves the joints' corrections small.
    let registered = registered(nominal, axes, q, tools);
    let nominal = &registered;
    let (_, layout) = nominal.chain();
    let mut values = layout.nominal();
    let mut set = |name: &str, v: f64| {
        if let Some(k) = layout.index_of(name) {
            values[k] = v;
        }
    };
    let mut notes = Vec::new();
    // Per movable joint: the nominal transform from its child frame to the next movable
    // joint's frame (after its origin), or to the tip link after the last.
    let mut onward: Vec<Isometry3<f64>> = Vec::with_capacity(n);
    for j in &nominal.chain.joints {
        if let Some(t) = onward.last_mut() {
            *t *= j.origin();
        }
        if j.is_movable() {
            onward.push(Isometry3::identity());
        }
    }
    let next_axes: Vec<Option<Vector3<f64>>> = nominal
        .chain
        .joints
        .iter()
        .filter(|j| j.is_movable())
        .skip(1)
        .map(|j| Some(Vector3::from(j.axis).normalize()))
        .chain(std::iter::once(None))
        .collect();
    // The frame before each joint's origin, walking from the base.
    let mut world = nominal.base.isometry();
    let mut before_first = Isometry3::identity(); // base_link to the first movable joint's parent frame
    let mut i = 0;
    for j in &nominal.chain.joints {
        if !j.is_movable() {
            world *= j.origin();
            if i == 0 {
                before_first *= j.origin();
            }
            continue;
        }
        let axis = Unit::new_normalize(Vector3::from(j.axis));
        let nominal_frame = world * j.origin();
        let measured = &axes[i];
        let u = measured.direction.normalize();
        let from = nominal_frame.rotation * axis.into_inner();
        let turn = UnitQuaternion::rotation_between(&from, &u).unwrap_or_else(|| {
            // Opposite directions: half a turn about any perpendicular.
            let [e1, _] = crate::geometry::rotation::perpendicular_pair(&u);
            UnitQuaternion::from_axis_angle(&Unit::new_normalize(e1), std::f64::consts::PI)
        });
        let o = nominal_frame.translation.vector;
        let origin = match types[i] {
            JointType::Revolute => measured.point + u * u.dot(&(o - measured.point)),
            JointType::Prismatic => o,
        };
        let mut joint_frame = Isometry3::from_parts(Translation3::from(origin), turn * nominal_frame.rotation);
        // Turned about and slid along its axis: the next axis in its nominal direction and
        // place, seen from the joint's child frame (the last joint stays: its tool points
        // take the rest).
        let a = axis.into_inner();
        let perp = |v: Vector3<f64>| v - a * a.dot(&v);
        if let (Some(next), Some(m)) = (next_axes[i], axes.get(i + 1)) {
            let seen_from = |frame: &Isometry3<f64>| {
                let child = frame * j.motion(q[i]);
                (
                    child.rotation.inverse() * m.direction.normalize(),
                    child.inverse_transform_point(&Point3::from(m.point)).coords,
                )
            };
            let (d_n, p_n) = (onward[i].rotation * next, onward[i].translation.vector);
            let (d_m, p_m) = seen_from(&joint_frame);
            let (seen, wanted) = if perp(d_m).norm() > PARALLEL && perp(d_n).norm() > PARALLEL {
                (perp(d_m), perp(d_n))
            } else {
                // Parallel axes: the offset to the next axis, across both.
                let across = |p: Vector3<f64>, d: Vector3<f64>| perp(p - d * d.dot(&p));
                (across(p_m, d_m), across(p_n, d_n))
            };
            if seen.norm() > PARALLEL && wanted.norm() > PARALLEL {
                let phi = a.dot(&wanted.cross(&seen)).atan2(wanted.dot(&seen));
                joint_frame *= UnitQuaternion::from_axis_angle(&axis, phi);
            }
            let (d_m, p_m) = seen_from(&joint_frame);
            let slide = match (types[i], m.joint_type) {
                // Where the common normal meets this axis (not defined for parallel axes).
                (JointType::Revolute, JointType::Revolute) => {
                    let foot = |p: Vector3<f64>, d: Vector3<f64>| {
                        let c = a.dot(&d);
                        (a.cross(&d).norm() > PARALLEL).then(|| (a.dot(&p) - c * d.dot(&p)) / (1.0 - c * c))
                    };
                    match (foot(p_m, d_m), foot(p_n, d_n)) {
                        (Some(fm), Some(fnom)) => a * (fm - fnom),
                        _ => Vector3::zeros(),
                    }
                }
                // A prismatic joint's frame has no line to lie on: the next axis's line
                // through its nominal place.
                (JointType::Prismatic, JointType::Revolute) => {
                    let across = |p: Vector3<f64>| p - d_m * d_m.dot(&p);
                    across(p_m) - across(p_n)
                }
                _ => Vector3::zeros(),
            };
            joint_frame *= Translation3::from(slide);
        }
        if i == 0 {
            // The base takes the first joint's frame; its origin stays nominal.
            let base = joint_frame * (before_first * j.origin()).inverse();
            let f = Frame6::from_isometry(&base);
            for (k, c) in ["x", "y", "z"].iter().enumerate() {
                set(&format!("base.{c}"), f.xyz[k]);
            }
            for (k, c) in ["roll", "pitch", "yaw"].iter().enumerate() {
                set(&format!("base.{c}"), f.rpy[k]);
            }
        } else {
            let new_origin = world.inverse() * joint_frame;
            let t = new_origin.translation.vector;
            let correction = new_origin.rotation * rotation_from_rpy(j.rpy).inverse();
            let (roll, pitch, yaw) = correction.euler_angles();
            for (k, c) in ["x", "y", "z"].iter().enumerate() {
                set(&format!("{}.{c}", j.name), t[k] - j.xyz[k]);
            }
            set(&format!("{}.roll", j.name), roll);
            set(&format!("{}.pitch", j.name), pitch);
            set(&format!("{}.yaw", j.name), yaw);
        }
        world = joint_frame * j.motion(q[i]);
        i += 1;
    }
    notes.push(format!(
        "URDF origins from the axes: each joint frame is its nominal frame turned onto the measured axis, then turned about and \
         slid along it until the next axis lies in its nominal direction and place (no slide between parallel axes, where the \
         place along them is not determined; the last joint as projected, the tool points taking the rest); offsets 0; the base \
         keeps the first joint's nominal origin ({})",
        nominal
            .chain
            .joints
            .iter()
            .find(|j| j.is_movable())
            .map_or("-", |j| j.name.as_str())
    ));
    // The tool points in the tip link (`world` is now the tip's frame at q).
    let ntools = nominal.tools.len();
    for (t, p) in tools.iter().enumerate() {
        let v = world.inverse_transform_point(&Point3::from(*p));
        let prefix = tool_prefix(nominal.tool_ids[t] - 1, ntools);
        for (k, c) in ["x", "y", "z"].iter().enumerate() {
            set(&format!("{prefix}.{c}"), v[k]);
        }
    }
    if values.iter().any(|v| !v.is_finite()) {
        return Err(AxesError::NonFinite);
    }
    if verify {
        let worst = disagreement(nominal, &values, axes, q, tools);
        if worst.is_nan() || worst > REPRODUCE_TOLERANCE {
            notes.push(format!(
                "the URDF arm reproduces the axes and tool points only to {worst:.2e} (m or rad)"
            ));
        }
    }
    Ok((values, notes))
}

/// `nominal` with its base moved by the rigid motion that best carries its intrinsic
/// points at readings `q` onto the measured ones (least squares, [`register`]): the feet of
/// the common normals of consecutive revolute axes, a point 0.1 m along each axis from its
/// feet, and the tool points. Unchanged when they do not fix a motion.
fn registered(nominal: &UrdfArm, axes: &[JointAxis], q: &[f64], tools: &[Vector3<f64>]) -> UrdfArm {
    let points = |lines: &[JointAxis], tool_points: &[Vector3<f64>]| {
        let mut out = Vec::new();
        for k in 0..lines.len().saturating_sub(1) {
            let (l1, l2) = (&lines[k], &lines[k + 1]);
            if l1.joint_type != JointType::Revolute || l2.joint_type != JointType::Revolute {
                continue;
            }
            let (u1, u2) = (l1.direction.normalize(), l2.direction.normalize());
            let w = l1.point - l2.point;
            let (b, d, e) = (u1.dot(&u2), u1.dot(&w), u2.dot(&w));
            let denom = 1.0 - b * b;
            if denom < PARALLEL {
                continue;
            }
            let (f1, f2) = (l1.point + u1 * ((b * e - d) / denom), l2.point + u2 * ((e - b * d) / denom));
            out.extend([f1, f1 + u1 * 0.1, f2, f2 + u2 * 0.1]);
        }
        out.extend_from_slice(tool_points);
        out
    };
    let nominal_points = {
        let (chain, layout) = nominal.chain();
        let phi = layout.nominal();
        let tp: Vec<Vector3<f64>> = (0..tools.len()).map(|t| chain.tool_frame(&phi, q, t).translation.vector).collect();
        points(&urdf_axes(nominal, q), &tp)
    };
    let measured_points = points(axes, tools);
    let mut out = nominal.clone();
    if nominal_points.len() == measured_points.len() {
        if let Ok(t) = register(&nominal_points, &measured_points) {
            out.base = Frame6::from_isometry(&(t * nominal.base.isometry()));
        }
    }
    out
}

/// The largest disagreement of the arm `nominal` with `values` at readings `q` with
/// `axes` (direction and line) and `tools` (points).
fn disagreement(nominal: &UrdfArm, values: &[f64], axes: &[JointAxis], q: &[f64], tools: &[Vector3<f64>]) -> f64 {
    let (chain, _) = nominal.chain();
    let ws = chain.workspace(values);
    let mut d = FrameDerivatives::for_model(&chain);
    ws.derivatives(q, 0, &mut d);
    let p = d.frame.translation.vector;
    let mut worst: f64 = 0.0;
    for (k, a) in axes.iter().enumerate() {
        let u = a.direction.normalize();
        match a.joint_type {
            JointType::Revolute => {
                let w = d.dw_dq[k];
                // dp = w x (p - c): the axis point nearest p is p + w x dp / |w|^2.
                let c = p + w.cross(&d.dp_dq[k]) / w.norm_squared();
                let off = c - a.point;
                worst = worst.max(w.normalize().cross(&u).norm()).max((off - u * u.dot(&off)).norm());
            }
            JointType::Prismatic => worst = worst.max(d.dp_dq[k].normalize().cross(&u).norm()),
        }
    }
    for (t, point) in tools.iter().enumerate() {
        worst = worst.max((chain.tool_frame(values, q, t).translation.vector - point).norm());
    }
    worst
}

/// The measured axes of a URDF arm: each movable joint's line at readings `q` in the
/// measurement frame (its frame's origin and R a), for tests and simulation.
pub fn urdf_axes(arm: &UrdfArm, q: &[f64]) -> Vec<JointAxis> {
    let mut world = arm.base.isometry();
    let mut out = Vec::new();
    let mut i = 0;
    for j in &arm.chain.joints {
        let frame = world * j.origin();
        if j.is_movable() {
            let direction = frame.rotation * Vector3::from(j.axis).normalize();
            out.push(JointAxis {
                direction,
                point: frame.translation.vector,
                joint_type: if j.kind == UrdfJointKind::Prismatic {
                    JointType::Prismatic
                } else {
                    JointType::Revolute
                },
            });
            world = frame * j.motion(q[i]);
            i += 1;
        } else {
            world = frame;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::urdf::load_chain;
    use crate::model::RobotModel;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn arm(file: &str, base: &str, tip: &str) -> UrdfArm {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data/models")
            .join(file);
        UrdfArm {
            chain: load_chain(&path, base, tip).unwrap(),
            base: Frame6 {
                xyz: [1.2, -0.3, 0.4],
                rpy: [0.1, -0.2, 2.0],
            },
            tools: vec![
                Frame6 {
                    xyz: [0.03, 0.05, 0.08],
                    rpy: [0.0; 3],
                },
                Frame6 {
                    xyz: [-0.04, 0.02, 0.06],
                    rpy: [0.0; 3],
                },
            ],
            tool_ids: vec![1, 2],
        }
    }

    /// A true URDF arm (UR5, Panda, TIAGo with fixed joints between its movable ones) with
    /// random origin corrections and offsets: the arm rebuilt from its axes and tool points
    /// at one reading, starting from the nominal chain, puts both tools where the true arm
    /// does at random readings (1e-9 m), so the kinematics are the true ones; started from a
    /// nominal base far from the true one, the joints' corrections stay small.
    #[test]
    fn rebuilt_urdf_arms_reproduce_the_true_kinematics() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for (file, base, tip) in [
            ("ur5_robot.urdf", "base_link", "tool0"),
            ("panda.urdf", "panda_link0", "panda_link8"),
            ("tiago.urdf", "base_link", "wrist_ft_tool_link"),
        ] {
            let nominal = arm(file, base, tip);
            let (_, layout) = nominal.chain();
            let truth_values: Vec<f64> = layout
                .params
                .iter()
                .zip(layout.nominal())
                .map(|(p, v)| {
                    let s = if p.quantity == crate::params::Quantity::Length {
                        0.003
                    } else {
                        0.01
                    };
                    v + s * rng.random_range(-1.0..1.0)
                })
                .collect();
            let truth = nominal.with_values(&layout, &truth_values);
            let truth = truth.as_any().downcast_ref::<UrdfArm>().unwrap().clone();
            let n = nominal.joint_types().len();
            let q: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
            let axes = urdf_axes(&truth, &q);
            let (tchain, tlayout) = truth.chain();
            let tphi = tlayout.nominal();
            let points: Vec<Vector3<f64>> = (0..2).map(|t| tchain.tool_frame(&tphi, &q, t).translation.vector).collect();
            let (values, notes) = urdf_from_axes(&axes, &q, &points, &nominal, true).unwrap();
            assert!(!notes.iter().any(|s| s.contains("only to")), "{file}: {notes:?}");
            let (chain, _) = nominal.chain();
            for _ in 0..20 {
                let qr: Vec<f64> = (0..n).map(|_| rng.random_range(-2.0..2.0)).collect();
                for t in 0..2 {
                    let a = chain.tool_frame(&values, &qr, t).translation.vector;
                    let b = tchain.tool_frame(&tphi, &qr, t).translation.vector;
                    assert!((a - b).norm() < 1e-9, "{file} tool {t}: {:.3e} m", (a - b).norm());
                }
            }
            // From a nominal base far from the truth (the instrument's pose unknown), the
            // base takes the difference and the joints' corrections stay of the truth's size.
            let elsewhere = UrdfArm {
                base: Frame6::default(),
                ..nominal.clone()
            };
            let (far, _) = urdf_from_axes(&axes, &q, &points, &elsewhere, true).unwrap();
            for (p, v) in layout.params.iter().zip(&far) {
                if matches!(p.group, crate::params::Group::Joint(_)) {
                    // The truth's corrections are 3 mm and 0.01 rad; a tool point a few cm
                    // from the last axis turns that joint's frame by a few of them.
                    assert!(v.abs() < 0.1, "{file}: {} = {v}", p.name);
                }
            }
            // The first movable joint keeps its nominal origin.
            let first = &nominal.chain.joints.iter().find(|j| j.is_movable()).unwrap().name;
            for c in ["x", "y", "z", "roll", "pitch", "yaw", "offset"] {
                let k = layout.index_of(&format!("{first}.{c}")).unwrap();
                assert_eq!(values[k], 0.0, "{file}: {first}.{c}");
            }
        }
    }

    /// Wrong counts and non-finite inputs are named, not panicked on.
    #[test]
    fn bad_inputs_are_refused() {
        let nominal = arm("ur5_robot.urdf", "base_link", "tool0");
        let q = vec![0.1; 6];
        let axes = urdf_axes(&nominal, &q);
        assert!(matches!(
            urdf_from_axes(&axes[..5], &q, &[], &nominal, true),
            Err(AxesError::Count { .. })
        ));
        assert!(matches!(
            urdf_from_axes(&axes, &q, &[Vector3::zeros()], &nominal, true),
            Err(AxesError::Tools { .. })
        ));
        let mut bad = axes.clone();
        bad[2].point.x = f64::NAN;
        assert!(matches!(urdf_from_axes(&bad, &q, &[], &nominal, true), Err(AxesError::NonFinite)));
    }
}
