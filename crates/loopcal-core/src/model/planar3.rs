//! The heavy-load planar arm of seed 002 (Wang et al. 2024), section 3, equations 1-4:
//! three links in a plane, every angle *absolute* (measured from the y axis of the arm's
//! base frame, positive towards +x), and the end point (the laser tracker's reflector)
//!
//! x = (l1 + dl1) sin(th1 + dth1) + (l2 + dl2) sin(th2 + dth2) + (l3 + dl3) sin(th3 + dth3)
//! y = (l1 + dl1) cos(th1 + dth1) + (l2 + dl2) cos(th2 + dth2) + (l3 + dl3) cos(th3 + dth3)
//!
//! (equation 2; the paper's l3 is 0, the third link only carries the reflector). The
//! readings are th1, th2, th3 (columns `q1..q3`, rad) plus a constant angle offset per
//! joint (`offsets`, 0 unless a calibrated setup writes them). The measurement frame is the
//! arm's base frame moved by `base.x`, `base.y` and `base.yaw` (a rotation about z): p =
//! b + Rz(yaw) p_arm, z = 0.
//!
//! Parameters, in layout order: `base.x`, `base.y`, `base.yaw`, `dl1`, `dl2`, `dl3` (m),
//! `dth1`, `dth2`, `dth3` (rad); nominal 0.
//!
//! **The dth3 problem.** At l3 + dl3 = 0 the point does not depend on dth3 (its derivative
//! is (l3 + dl3) (cos, -sin)), so Gauss-Newton from the nominal cannot see it. The
//! reflector offset is linear in the 2-vector (u, v) = (l3 + dl3) (cos dth3, sin dth3):
//! (l3 + dl3) u(th3 + dth3) = u u(th3) + v u'(th3), with u(a) = (sin a, cos a) and u'(a) =
//! (cos a, -sin a). [`Kinematics::lift_start`] does one Gauss-Newton step of every free
//! parameter with the dth3 column replaced by the v column, and starts the fit at
//! dl3 = sign |(u, v)| - l3, dth3 = the angle of (u, v) (|dth3| <= pi/2, the sign of the
//! radius carrying the rest). The polar parameters are then regular, and the covariance
//! at the estimate is the (u, v) covariance propagated through the polar map, to first
//! order (a re-parametrisation does not change the Gauss-Newton covariance of the model's
//! predictions).
//!
//! Inverse kinematics ([`Planar3::inverse`]) solves the two-link triangle for th1, th2
//! given th3 and an explicit elbow.

use std::any::Any;
use std::sync::Arc;

use nalgebra::{DMatrix, DVector, Isometry3, Translation3, UnitQuaternion, Vector3};

use super::{DistanceSum, Frame6, FrameDerivatives, JointType, Kinematics, MeasuredPoint, RobotModel, Workspace};
use crate::params::{Group, Layout, Quantity};

/// Parameter names in layout order.
pub const NAMES: [&str; 9] = ["base.x", "base.y", "base.yaw", "dl1", "dl2", "dl3", "dth1", "dth2", "dth3"];
const YAW: usize = 2;
const DL: usize = 3;
const DTH: usize = 6;

/// Elbow of the two-link triangle: the sign of (th2 + dth2) - (th1 + dth1) in (-pi, pi).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Elbow {
    /// The second link turned positively (towards +x from the y axis) from the first:
    /// (th2 + dth2) - (th1 + dth1) in [0, pi].
    Up,
    /// (th2 + dth2) - (th1 + dth1) in [-pi, 0].
    Down,
}

/// A target the arm cannot reach: outside the annulus |l1' - l2'| <= r <= l1' + l2' of the
/// two-link triangle (after removing the reflector's offset).
#[derive(Debug, Clone, PartialEq)]
pub struct Unreachable {
    /// The target (measurement frame, m).
    pub target: [f64; 2],
    /// Distance of the wrist point from the arm's base (m).
    pub radius: f64,
    /// Inner and outer radius of the annulus (m).
    pub annulus: (f64, f64),
}

impl std::fmt::Display for Unreachable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "target ({:.6}, {:.6}) m is outside the reachable annulus: its wrist point is {:.6} m from the base, the arm reaches {:.6} to {:.6} m",
            self.target[0], self.target[1], self.radius, self.annulus.0, self.annulus.1
        )
    }
}

/// The planar arm's kinematics (module documentation): nominal lengths and angle offsets.
#[derive(Debug, Clone, PartialEq)]
pub struct Planar3 {
    /// Nominal l1, l2, l3 (m).
    pub lengths: [f64; 3],
    /// Constant angle offsets added to the readings th1..th3 (rad).
    pub offsets: [f64; 3],
}

/// (sin, cos) of an angle.
#[inline]
fn sc(a: f64) -> (f64, f64) {
    a.sin_cos()
}

/// The arm evaluated at phi: effective lengths, offsets and the base rotation.
struct At<'a> {
    phi: &'a [f64],
    len: [f64; 3],
    off: [f64; 3],
    yaw: (f64, f64),
}

impl<'a> At<'a> {
    fn new(m: &Planar3, phi: &'a [f64]) -> Self {
        At {
            phi,
            len: [0, 1, 2].map(|i| m.lengths[i] + phi[DL + i]),
            off: [0, 1, 2].map(|i| m.offsets[i] + phi[DTH + i]),
            yaw: sc(phi[YAW]),
        }
    }
    /// Rotates an arm-frame vector into the measurement frame.
    #[inline]
    fn rot(&self, v: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.yaw;
        [c * v[0] - s * v[1], s * v[0] + c * v[1]]
    }
    /// Absolute link angles a_i = th_i + offset_i + dth_i.
    fn angles(&self, q: &[f64]) -> [f64; 3] {
        [0, 1, 2].map(|i| q[i] + self.off[i])
    }
    /// End point in the measurement frame (equation 2 with the base).
    fn point(&self, q: &[f64]) -> [f64; 2] {
        let mut p = [0.0; 2];
        for (i, a) in self.angles(q).into_iter().enumerate() {
            let (s, c) = sc(a);
            p[0] += self.len[i] * s;
            p[1] += self.len[i] * c;
        }
        let r = self.rot(p);
        [self.phi[0] + r[0], self.phi[1] + r[1]]
    }
    fn frame(&self, q: &[f64]) -> Isometry3<f64> {
        let p = self.point(q);
        let a3 = q[2] + self.off[2];
        Isometry3::from_parts(
            Translation3::new(p[0], p[1], 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.phi[YAW] - a3),
        )
    }
}

impl Planar3 {
    /// The layout of the parameters with values `values` (see [`NAMES`]).
    pub fn layout(values: &[f64; 9]) -> Layout {
        let mut l = Layout::default();
        for (k, name) in NAMES.iter().enumerate() {
            let (q, g) = match k {
                0 | 1 => (Quantity::Length, Group::Base),
                2 => (Quantity::Angle, Group::Base),
                3..=5 => (Quantity::Length, Group::Joint(k - DL)),
                _ => (Quantity::Angle, Group::Joint(k - DTH)),
            };
            l.push(*name, values[k], q, g);
        }
        l
    }

    /// End point (x, y) in the measurement frame at parameters `phi` and readings `q`
    /// (equation 2).
    pub fn point(&self, phi: &[f64], q: &[f64]) -> [f64; 2] {
        At::new(self, phi).point(q)
    }

    /// Inverse kinematics at parameters `phi` (the nominal, or a calibrated model's
    /// estimate): the readings th1, th2 that put the end point on `target` (measurement
    /// frame) with the third joint at `theta3` and the given `elbow`; th1, th2 wrapped into
    /// (-pi, pi]. The reflector's offset (l3 + dl3) u(th3 + dth3) is removed first, then the
    /// two-link triangle solved by the law of cosines. A target outside the reachable
    /// annulus is refused ([`Unreachable`]); one on its boundary (within 1e-12 of the
    /// squared-cosine bound) gets the stretched or folded arm.
    pub fn inverse(&self, phi: &[f64], target: [f64; 2], theta3: f64, elbow: Elbow) -> Result<[f64; 3], Unreachable> {
        let at = At::new(self, phi);
        let a3 = theta3 + at.off[2];
        let (s3, c3) = sc(a3);
        // Into the arm frame: w = Rz(-yaw) (target - b) - L3 u(a3).
        let d = [target[0] - phi[0], target[1] - phi[1]];
        let (s, c) = at.yaw;
        let arm = [c * d[0] + s * d[1], -s * d[0] + c * d[1]];
        let w = [arm[0] - at.len[2] * s3, arm[1] - at.len[2] * c3];
        let (l1, l2) = (at.len[0], at.len[1]);
        let r2 = w[0] * w[0] + w[1] * w[1];
        let cos_g = (r2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2);
        let unreachable = || Unreachable {
            target,
            radius: r2.sqrt(),
            annulus: ((l1 - l2).abs(), l1 + l2),
        };
        if !cos_g.is_finite() || cos_g.abs() > 1.0 + 1e-12 {
            return Err(unreachable());
        }
        let g = cos_g.clamp(-1.0, 1.0).acos() * if elbow == Elbow::Up { 1.0 } else { -1.0 };
        // w = l1 u(a1) + l2 u(a1 + g): its angle from the y axis is a1 + beta.
        let psi = w[0].atan2(w[1]);
        let beta = (l2 * g.sin()).atan2(l1 + l2 * g.cos());
        let a1 = psi - beta;
        let a2 = a1 + g;
        Ok([wrap(a1 - at.off[0]), wrap(a2 - at.off[1]), theta3])
    }
}

/// An angle wrapped into (-pi, pi].
pub fn wrap(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let w = a - t * (a / t).round();
    if w <= -std::f64::consts::PI {
        w + t
    } else {
        w
    }
}

/// [`Planar3`] at fixed parameters.
struct PlanarWorkspace<'a> {
    model: &'a Planar3,
    phi: &'a [f64],
}

impl Workspace for PlanarWorkspace<'_> {
    fn phi(&self) -> &[f64] {
        self.phi
    }
    fn frame(&self, q: &[f64], _tool: usize) -> Isometry3<f64> {
        At::new(self.model, self.phi).frame(q)
    }
    fn derivatives(&self, q: &[f64], _tool: usize, out: &mut FrameDerivatives) {
        let at = At::new(self.model, self.phi);
        out.clear();
        out.frame = at.frame(q);
        let p = out.frame.translation.vector;
        let v3 = |v: [f64; 2]| Vector3::new(v[0], v[1], 0.0);
        out.dp_dphi[0] = Vector3::x();
        out.dp_dphi[1] = Vector3::y();
        out.dp_dphi[YAW] = Vector3::new(-(p.y - self.phi[1]), p.x - self.phi[0], 0.0);
        out.dw_dphi[YAW] = Vector3::z();
        for (i, a) in at.angles(q).into_iter().enumerate() {
            let (s, c) = sc(a);
            out.dp_dphi[DL + i] = v3(at.rot([s, c]));
            let dth = v3(at.rot([at.len[i] * c, -at.len[i] * s]));
            out.dp_dphi[DTH + i] = dth;
            out.dp_dq[i] = dth;
        }
        out.dw_dphi[DTH + 2] = -Vector3::z();
        out.dw_dq[2] = -Vector3::z();
    }
}

/// The paper's objective (equation 11) over fixed readings and measured points, with the
/// readings' sines and cosines computed once: no trigonometry per pose per evaluation.
/// Stored by column, and summed four poses at a time (independent lanes the compiler can
/// vectorise).
struct PlanarDistances {
    lengths: [f64; 3],
    /// sin and cos of th_i + offset_i, per link i, per pose.
    sin: [Vec<f64>; 3],
    cos: [Vec<f64>; 3],
    /// The measured points.
    mx: Vec<f64>,
    my: Vec<f64>,
}

/// Lanes of [`PlanarDistances::distance_sum`].
const LANES: usize = 4;

impl DistanceSum for PlanarDistances {
    fn distance_sum(&self, phi: &[f64]) -> f64 {
        // sin(a + d) = s cos d + c sin d, cos(a + d) = c cos d - s sin d, times the length.
        let mut a = [0.0; 3];
        let mut b = [0.0; 3];
        for i in 0..3 {
            let (sd, cd) = sc(phi[DTH + i]);
            let l = self.lengths[i] + phi[DL + i];
            a[i] = l * cd;
            b[i] = l * sd;
        }
        let (sy, cy) = sc(phi[YAW]);
        let (bx, by) = (phi[0], phi[1]);
        let one = |j: usize| {
            let mut x = 0.0;
            let mut y = 0.0;
            for i in 0..3 {
                let (s0, c0) = (self.sin[i][j], self.cos[i][j]);
                x += s0 * a[i] + c0 * b[i];
                y += c0 * a[i] - s0 * b[i];
            }
            let ex = bx + cy * x - sy * y - self.mx[j];
            let ey = by + sy * x + cy * y - self.my[j];
            (ex * ex + ey * ey).sqrt()
        };
        let n = self.mx.len();
        let full = n / LANES * LANES;
        let mut acc = [0.0; LANES];
        for j0 in (0..full).step_by(LANES) {
            for (l, v) in acc.iter_mut().enumerate() {
                *v += one(j0 + l);
            }
        }
        acc.iter().sum::<f64>() + (full..n).map(one).sum::<f64>()
    }
}

impl Kinematics for Planar3 {
    fn num_joints(&self) -> usize {
        3
    }
    fn num_params(&self) -> usize {
        NAMES.len()
    }
    fn num_tools(&self) -> usize {
        1
    }
    fn workspace<'a>(&'a self, phi: &'a [f64]) -> Box<dyn Workspace + 'a> {
        Box::new(PlanarWorkspace { model: self, phi })
    }
    fn flange_frame(&self, phi: &[f64], q: &[f64]) -> Isometry3<f64> {
        At::new(self, phi).frame(q)
    }
    fn distance_sum<'a>(&'a self, data: &[MeasuredPoint]) -> Option<Box<dyn DistanceSum + 'a>> {
        let angle = |i: usize| data.iter().map(move |(q, _, _)| q[i] + self.offsets[i]);
        Some(Box::new(PlanarDistances {
            lengths: self.lengths,
            sin: [0, 1, 2].map(|i| angle(i).map(f64::sin).collect()),
            cos: [0, 1, 2].map(|i| angle(i).map(f64::cos).collect()),
            mx: data.iter().map(|d| d.2.x).collect(),
            my: data.iter().map(|d| d.2.y).collect(),
        }))
    }
    fn regular_point(&self, phi: &[f64]) -> Vec<f64> {
        let mut p = phi.to_vec();
        if (self.lengths[2] + p[DL + 2]).abs() < SINGULAR {
            p[DL + 2] = LIFT_RADIUS - self.lengths[2];
        }
        p
    }
    fn lift_start(&self, phi: &[f64], free: &[usize], data: &[(&[f64], Vector3<f64>)]) -> Option<Vec<f64>> {
        let at = At::new(self, phi);
        if at.len[2].abs() >= SINGULAR || !free.contains(&(DTH + 2)) || !free.contains(&(DL + 2)) || data.len() < 2 {
            return None;
        }
        // One Gauss-Newton step in (u, v) for the reflector: the dth3 column replaced by
        // d/dv = Rz(yaw) u'(a3).
        let ws = self.workspace(phi);
        let mut d = FrameDerivatives::for_model(self);
        let mut j = DMatrix::zeros(2 * data.len(), free.len());
        let mut r = DVector::zeros(2 * data.len());
        for (i, (q, m)) in data.iter().enumerate() {
            ws.derivatives(q, 0, &mut d);
            let p = d.frame.translation.vector;
            r[2 * i] = m.x - p.x;
            r[2 * i + 1] = m.y - p.y;
            let (s3, c3) = sc(q[2] + at.off[2]);
            let v_col = at.rot([c3, -s3]);
            for (c, &k) in free.iter().enumerate() {
                let col = if k == DTH + 2 {
                    [v_col[0], v_col[1]]
                } else {
                    [d.dp_dphi[k].x, d.dp_dphi[k].y]
                };
                j[(2 * i, c)] = col[0];
                j[(2 * i + 1, c)] = col[1];
            }
        }
        let svd = j.svd(true, true);
        let tol = 1e-10 * svd.singular_values.max();
        let step = svd.solve(&r, tol).ok()?;
        if !step.iter().all(|v| v.is_finite()) {
            return None;
        }
        let mut out = phi.to_vec();
        let (mut u, mut v) = (at.len[2], 0.0);
        for (c, &k) in free.iter().enumerate() {
            match k {
                k if k == DTH + 2 => v += step[c],
                k if k == DL + 2 => u += step[c],
                k => out[k] += step[c],
            }
        }
        let (radius, angle) = if u >= 0.0 {
            ((u * u + v * v).sqrt(), v.atan2(u))
        } else {
            (-(u * u + v * v).sqrt(), (-v).atan2(-u))
        };
        out[DL + 2] = radius - self.lengths[2];
        out[DTH + 2] = phi[DTH + 2] + angle;
        Some(out)
    }
}

/// Reflector radius below which the start is lifted ([`Kinematics::lift_start`]).
const SINGULAR: f64 = 1e-9;
/// Reflector radius of [`Kinematics::regular_point`] on the singular point (1 mm, the
/// paper's order of dl3).
const LIFT_RADIUS: f64 = 1e-3;

/// The planar arm as the user described it: `[robot] model = "planar3"`.
#[derive(Debug, Clone, PartialEq)]
pub struct Planar3Arm {
    /// Nominal lengths and offsets.
    pub model: Planar3,
    /// Measurement frame to arm base: only x, y and yaw are used.
    pub base: Frame6,
    /// Values of dl1, dl2, dl3, dth1, dth2, dth3 (0 for a setup's nominal).
    pub errors: [f64; 6],
}

impl Planar3Arm {
    /// A nominal arm with lengths l1, l2, l3 and base `base`.
    pub fn new(lengths: [f64; 3], offsets: [f64; 3], base: Frame6) -> Self {
        Planar3Arm {
            model: Planar3 { lengths, offsets },
            base,
            errors: [0.0; 6],
        }
    }
    /// The parameter values in layout order.
    pub fn values(&self) -> [f64; 9] {
        let mut v = [0.0; 9];
        v[0] = self.base.xyz[0];
        v[1] = self.base.xyz[1];
        v[2] = self.base.rpy[2];
        v[3..].copy_from_slice(&self.errors);
        v
    }
    /// Calibrated lengths l_i + dl_i and offsets offset_i + dth_i (what `calibrated.toml`
    /// writes: the errors folded into the nominal, so that it loads back with errors 0).
    /// A negative length (the signed reflector radius) is written positive with its angle
    /// turned by pi: the same point.
    pub fn folded(&self) -> ([f64; 3], [f64; 3]) {
        let mut l = [0, 1, 2].map(|i| self.model.lengths[i] + self.errors[i]);
        let mut o = [0, 1, 2].map(|i| self.model.offsets[i] + self.errors[3 + i]);
        for i in 0..3 {
            if l[i] < 0.0 {
                l[i] = -l[i];
                o[i] = wrap(o[i] + std::f64::consts::PI);
            }
        }
        (l, o)
    }
}

impl RobotModel for Planar3Arm {
    fn build(&self) -> (Arc<dyn Kinematics>, Layout) {
        (Arc::new(self.model.clone()), Planar3::layout(&self.values()))
    }
    fn joint_types(&self) -> Vec<JointType> {
        vec![JointType::Revolute; 3]
    }
    fn joint_columns(&self) -> Vec<String> {
        (1..=3).map(|i| format!("q{i}")).collect()
    }
    fn offset_name(&self, joint: usize) -> String {
        format!("dth{}", joint + 1)
    }
    fn extra_parameter_names(&self) -> Vec<String> {
        Vec::new()
    }
    fn with_values(&self, layout: &Layout, values: &[f64]) -> Box<dyn RobotModel> {
        let mut out = self.clone();
        let v = |name: &str, old: f64| layout.index_of(name).map_or(old, |k| values[k]);
        out.base.xyz[0] = v("base.x", out.base.xyz[0]);
        out.base.xyz[1] = v("base.y", out.base.xyz[1]);
        out.base.rpy[2] = v("base.yaw", out.base.rpy[2]);
        for (i, name) in NAMES[3..].iter().enumerate() {
            out.errors[i] = v(name, out.errors[i]);
        }
        Box::new(out)
    }
    fn clone_box(&self) -> Box<dyn RobotModel> {
        Box::new(self.clone())
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;

    fn arm() -> (Planar3, Vec<f64>) {
        let m = Planar3 {
            lengths: [0.35, 0.3, 0.0],
            offsets: [0.01, -0.02, 0.03],
        };
        let phi = vec![0.4, -0.2, 0.3, 1e-3, -2e-3, 1.5e-3, 0.01, -0.015, 0.02];
        (m, phi)
    }

    /// Analytic derivatives in every parameter and reading against central differences.
    #[test]
    fn derivatives_match_central_differences() {
        let (m, phi) = arm();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let h = 1e-6;
        for _ in 0..20 {
            let q: Vec<f64> = (0..3).map(|_| rng.random_range(-3.0..3.0)).collect();
            let mut d = FrameDerivatives::for_model(&m);
            m.workspace(&phi).derivatives(&q, 0, &mut d);
            let f0 = m.tool_frame(&phi, &q, 0);
            for k in 0..9 {
                let (mut a, mut b) = (phi.clone(), phi.clone());
                a[k] += h;
                b[k] -= h;
                let (fa, fb) = (m.tool_frame(&a, &q, 0), m.tool_frame(&b, &q, 0));
                let dp = (fa.translation.vector - fb.translation.vector) / (2.0 * h);
                assert!((dp - d.dp_dphi[k]).norm() < 1e-8, "dp/d{}: {dp} vs {}", NAMES[k], d.dp_dphi[k]);
                let dw = (fa.rotation * fb.rotation.inverse()).scaled_axis() / (2.0 * h);
                assert!((dw - d.dw_dphi[k]).norm() < 1e-8, "dw/d{}", NAMES[k]);
            }
            for j in 0..3 {
                let (mut a, mut b) = (q.clone(), q.clone());
                a[j] += h;
                b[j] -= h;
                let (fa, fb) = (m.tool_frame(&phi, &a, 0), m.tool_frame(&phi, &b, 0));
                let dp = (fa.translation.vector - fb.translation.vector) / (2.0 * h);
                assert!((dp - d.dp_dq[j]).norm() < 1e-8, "dp/dq{j}");
                let dw = (fa.rotation * fb.rotation.inverse()).scaled_axis() / (2.0 * h);
                assert!((dw - d.dw_dq[j]).norm() < 1e-8, "dw/dq{j}");
            }
            assert!((d.frame.translation.vector - f0.translation.vector).norm() < 1e-15);
        }
    }

    /// Equation 2 written out by hand at one configuration, and z = 0.
    #[test]
    fn point_is_equation_two() {
        let m = Planar3 {
            lengths: [0.3, 0.3, 0.0],
            offsets: [0.0; 3],
        };
        let e = [1e-3, -1e-3, 2e-3, 0.01, 0.02, -0.03];
        let phi = [0.0, 0.0, 0.0, e[0], e[1], e[2], e[3], e[4], e[5]];
        let q = [0.3, 1.1, -0.7];
        let x = 0.301 * (0.31f64).sin() + 0.299 * (1.12f64).sin() + 0.002 * (-0.73f64).sin();
        let y = 0.301 * (0.31f64).cos() + 0.299 * (1.12f64).cos() + 0.002 * (-0.73f64).cos();
        let p = m.point(&phi, &q);
        assert!((p[0] - x).abs() < 1e-15 && (p[1] - y).abs() < 1e-15);
        assert_eq!(m.tool_frame(&phi, &q, 0).translation.z, 0.0);
    }

    /// The closed-form objective equals the sum of |p - m| by the workspace.
    #[test]
    fn distance_sum_matches_forward_kinematics() {
        let (m, phi) = arm();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let qs: Vec<Vec<f64>> = (0..50).map(|_| (0..3).map(|_| rng.random_range(-3.0..3.0)).collect()).collect();
        let pts: Vec<Vector3<f64>> = (0..50)
            .map(|_| Vector3::new(rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5), 0.0))
            .collect();
        let data: Vec<MeasuredPoint> = qs.iter().zip(&pts).map(|(q, p)| (q.as_slice(), 0, *p)).collect();
        let batch = m.distance_sum(&data).unwrap();
        let direct: f64 = qs
            .iter()
            .zip(&pts)
            .map(|(q, p)| (m.tool_frame(&phi, q, 0).translation.vector - p).norm())
            .sum();
        assert!((batch.distance_sum(&phi) - direct).abs() < 1e-12 * direct);
    }

    /// Inverse kinematics round trip for both elbows, through the forward kinematics, at a
    /// calibrated phi; the elbow sign is the one asked for.
    #[test]
    fn inverse_round_trip_both_elbows() {
        let (m, phi) = arm();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for _ in 0..200 {
            let q: Vec<f64> = (0..3).map(|_| rng.random_range(-3.1..3.1)).collect();
            let t = m.point(&phi, &q);
            for elbow in [Elbow::Up, Elbow::Down] {
                let s = m.inverse(&phi, t, q[2], elbow).unwrap();
                let p = m.point(&phi, &s);
                assert!((p[0] - t[0]).abs() < 1e-12 && (p[1] - t[1]).abs() < 1e-12, "{elbow:?}");
                let g = wrap((s[1] + m.offsets[1] + phi[7]) - (s[0] + m.offsets[0] + phi[6]));
                assert!(if elbow == Elbow::Up { g >= -1e-12 } else { g <= 1e-12 }, "{elbow:?} {g}");
            }
            // One of the two elbows gives back the readings themselves.
            let back: Vec<[f64; 3]> = [Elbow::Up, Elbow::Down]
                .iter()
                .map(|&e| m.inverse(&phi, t, q[2], e).unwrap())
                .collect();
            assert!(back
                .iter()
                .any(|b| (wrap(b[0] - q[0])).abs() < 1e-9 && (wrap(b[1] - q[1])).abs() < 1e-9));
        }
    }

    /// Targets beyond l1 + l2 or inside |l1 - l2| are refused, naming the target.
    #[test]
    fn unreachable_targets_are_refused() {
        let m = Planar3 {
            lengths: [0.35, 0.25, 0.0],
            offsets: [0.0; 3],
        };
        let phi = [0.0; 9];
        let e = m.inverse(&phi, [0.7, 0.1], 0.0, Elbow::Up).unwrap_err();
        assert!(e.to_string().contains("(0.700000, 0.100000)"), "{e}");
        assert!(m.inverse(&phi, [0.05, 0.0], 0.0, Elbow::Up).is_err());
        assert!(m.inverse(&phi, [0.6, 0.0], 0.0, Elbow::Up).is_ok());
    }

    /// calibrated.toml's folding: the same points with errors 0, a negative reflector radius
    /// written positive with its angle turned by pi.
    #[test]
    fn folded_values_predict_the_same_points() {
        let mut arm = Planar3Arm::new([0.35, 0.3, 0.0], [0.0; 3], Frame6::default());
        arm.errors = [1e-3, -2e-3, -1.5e-3, 0.01, -0.02, 0.1];
        let (lengths, offsets) = arm.folded();
        assert!(lengths[2] > 0.0);
        let back = Planar3Arm::new(lengths, offsets, Frame6::default());
        let (m0, l0) = arm.build();
        let (m1, l1) = back.build();
        for q in [[0.1, 0.5, -2.0], [2.0, -1.0, 3.0], [-3.0, 0.0, 0.7]] {
            let (a, b) = (m0.tool_frame(&l0.nominal(), &q, 0), m1.tool_frame(&l1.nominal(), &q, 0));
            assert!((a.translation.vector - b.translation.vector).norm() < 1e-15);
        }
    }

    /// The lifted start recovers a reflector offset (dl3, dth3) that the nominal cannot see.
    #[test]
    fn lift_start_sees_dth3() {
        let m = Planar3 {
            lengths: [0.3, 0.3, 0.0],
            offsets: [0.0; 3],
        };
        let truth = [0.0, 0.0, 0.0, 1e-3, -1e-3, 1.2e-3, 0.01, -0.005, 0.4];
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let qs: Vec<Vec<f64>> = (0..60).map(|_| (0..3).map(|_| rng.random_range(-3.0..3.0)).collect()).collect();
        let pts: Vec<Vector3<f64>> = qs.iter().map(|q| m.tool_frame(&truth, q, 0).translation.vector).collect();
        let data: Vec<(&[f64], Vector3<f64>)> = qs.iter().zip(&pts).map(|(q, p)| (q.as_slice(), *p)).collect();
        let free: Vec<usize> = (3..9).collect();
        let start = m.lift_start(&[0.0; 9], &free, &data).unwrap();
        // The reflector part is linear in (u, v): exact up to the other parameters' curvature.
        assert!((start[5] - truth[5]).abs() < 2e-5, "dl3 {}", start[5]);
        assert!((start[8] - truth[8]).abs() < 2e-2, "dth3 {}", start[8]);
        // Not singular any more: no lift.
        assert!(m.lift_start(&start, &free, &data).is_none());
    }
}
