//! Gravity torques about the joint axes of a DH/MDH arm or a URDF chain, for joint
//! compliance (exchange format "Errors in variables, priors and non-geometric terms",
//! `compliance{i}`, `J.compliance`); along a prismatic axis, the gravity force
//! f_i = w_i . sum_{b: l_b >= i} m_b g.
//!
//! With point masses m_b at points c_b (link l_b, robot base frame), gravity
//! g = (0, 0, -9.80665) m/s^2 along -z of the robot base, and joint i's axis w_i through
//! o_i, the torque gravity exerts about the axis (positive about w_i) is
//!
//! ```text
//!     tau_i = w_i . sum_{b: l_b >= i} (c_b - o_i) x (m_b g)
//! ```
//!
//! Its derivative in reading q_j: for j < i the whole subtree turns about (w_j, o_j), so
//! dw_i = w_j x w_i and d(c_b - o_i) = w_j x (c_b - o_i); for j >= i only the masses
//! beyond joint j move, by dc_b = w_j x (c_b - o_j) (revolute) or w_j (prismatic).
//! The geometry is the arm's own (its nominal table), not the parameters being fitted.

use nalgebra::{DMatrix, Isometry3, Translation3, UnitQuaternion, Vector3};

use super::serial::{Convention, SerialArm};
use super::urdf_chain::{UrdfChain, UrdfJointKind};
use super::JointType;

/// Standard gravity (m/s^2).
pub const STANDARD_GRAVITY: f64 = 9.80665;

/// A point mass on a link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointMass {
    /// Link (1-based; 0 is the robot base).
    pub link: usize,
    /// Mass (kg).
    pub mass: f64,
    /// Centre of mass in the link's frame (m).
    pub com: Vector3<f64>,
}

/// A joint axis: unit direction w and a point o on it.
pub type Axis = (Vector3<f64>, Vector3<f64>);

/// The joint axes (w_i, o_i) and link frames of `arm` at readings `q`, in the robot base
/// frame (DH: joint i turns about z of frame i-1; MDH: about z of Rx(alpha) Tx(a) after it).
pub fn axes_and_links(arm: &SerialArm, q: &[f64]) -> (Vec<Axis>, Vec<Isometry3<f64>>) {
    let rot = |axis: Vector3<f64>, v: f64| Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_scaled_axis(axis * v));
    let tr = |axis: Vector3<f64>, v: f64| Isometry3::from_parts(Translation3::from(axis * v), UnitQuaternion::identity());
    let (x, z) = (Vector3::x(), Vector3::z());
    let mut t = Isometry3::identity();
    let mut links = vec![t];
    let mut axes = Vec::new();
    for (row, &qi) in arm.joints.iter().zip(q) {
        let v = (1.0 + row.gain) * qi;
        let (theta, d) = match row.joint_type {
            JointType::Revolute => (row.theta + v, row.d),
            JointType::Prismatic => (row.theta, row.d + v),
        };
        if arm.convention == Convention::Mdh {
            t = t * rot(x, row.alpha) * tr(x, row.a);
        }
        axes.push((t.rotation * z, t.translation.vector));
        t = t * rot(z, theta) * tr(z, d);
        if arm.convention == Convention::Dh {
            t = t * tr(x, row.a) * rot(x, row.alpha);
        }
        links.push(t);
    }
    (axes, links)
}

/// Gravity torques tau (one per joint; the generalised force along a prismatic axis, N) of
/// `masses` on `arm` at readings `q`, and d tau_i / d q_j (module documentation).
pub fn torques(arm: &SerialArm, masses: &[PointMass], q: &[f64]) -> (Vec<f64>, DMatrix<f64>) {
    let (axes, links) = axes_and_links(arm, q);
    let revolute: Vec<bool> = arm.joints.iter().map(|j| j.joint_type == JointType::Revolute).collect();
    let scale: Vec<f64> = arm.joints.iter().map(|j| 1.0 + j.gain).collect();
    torques_at(&axes, &links, &revolute, &scale, masses)
}

/// The movable joints' axes (w_k, o_k) and the segment frames of a URDF chain at readings
/// `q`, in the `base_link` frame: segment 0 is `base_link`, segment k the child link of the
/// k-th movable joint (links after it through fixed joints are constant offsets within
/// the segment).
pub fn urdf_axes_and_links(chain: &UrdfChain, q: &[f64]) -> (Vec<Axis>, Vec<Isometry3<f64>>) {
    let mut t = Isometry3::identity();
    let mut links = vec![t];
    let mut axes = Vec::new();
    let mut k = 0;
    for j in &chain.joints {
        t *= j.origin();
        if j.is_movable() {
            axes.push((t.rotation * Vector3::from(j.axis).normalize(), t.translation.vector));
            t *= j.motion(q[k]);
            k += 1;
            links.push(t);
        }
    }
    (axes, links)
}

/// Gravity torques of `masses` (`link`: a segment of [`urdf_axes_and_links`], `com` in its
/// frame) on the URDF chain at readings `q`, and d tau_i / d q_j (as [`torques`]).
pub fn urdf_torques(chain: &UrdfChain, masses: &[PointMass], q: &[f64]) -> (Vec<f64>, DMatrix<f64>) {
    let (axes, links) = urdf_axes_and_links(chain, q);
    let revolute: Vec<bool> = chain.movable().map(|j| j.kind == UrdfJointKind::Revolute).collect();
    let scale = vec![1.0; revolute.len()];
    torques_at(&axes, &links, &revolute, &scale, masses)
}

/// Gravity torques and their derivatives from the joints' axes `axes` (base frame), the
/// link frames `links` (0: the base; l: after joint l), which joints are revolute, and
/// each joint's d(joint value) / d(reading) `scale` (its 1 + gain).
pub fn torques_at(
    axes: &[Axis],
    links: &[Isometry3<f64>],
    revolute: &[bool],
    scale: &[f64],
    masses: &[PointMass],
) -> (Vec<f64>, DMatrix<f64>) {
    let n = axes.len();
    let g = Vector3::new(0.0, 0.0, -STANDARD_GRAVITY);
    let bodies: Vec<(usize, Vector3<f64>, Vector3<f64>)> = masses
        .iter()
        .map(|m| (m.link, links[m.link] * nalgebra::Point3::from(m.com), m.mass * g))
        .map(|(l, c, f)| (l, c.coords, f))
        .collect();
    let revolute = |i: usize| revolute[i];
    let mut tau = vec![0.0; n];
    let mut d = DMatrix::zeros(n, n);
    for i in 0..n {
        let (wi, oi) = axes[i];
        for &(l, c, f) in bodies.iter().filter(|b| b.0 > i) {
            tau[i] += if revolute(i) { wi.dot(&(c - oi).cross(&f)) } else { wi.dot(&f) };
            for (j, &(wj, oj)) in axes.iter().enumerate() {
                let dtau = if j < i {
                    if !revolute(j) {
                        0.0
                    } else if revolute(i) {
                        let r = c - oi;
                        wj.cross(&wi).dot(&r.cross(&f)) + wi.dot(&wj.cross(&r).cross(&f))
                    } else {
                        wj.cross(&wi).dot(&f)
                    }
                } else if l > j && revolute(i) {
                    let dc = if revolute(j) { wj.cross(&(c - oj)) } else { wj };
                    wi.dot(&dc.cross(&f))
                } else {
                    0.0
                };
                d[(i, j)] += scale[j] * dtau;
            }
        }
    }
    (tau, d)
}
