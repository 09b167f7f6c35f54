//! Serial arms described by DH or MDH tables, with base and tool frames, as [`Chain`]s.
//!
//! Joint transforms (exchange format v1), q the reading:
//! - `dh`:  T_i = Rz(theta_i + q) Tz(d_i) Tx(a_i) Rx(alpha_i); prismatic: q added to d_i;
//! - `mdh`: T_i = Rx(alpha_i) Tx(a_i) Rz(theta_i + q) Tz(d_i) (Craig's a_{i-1}, alpha_{i-1}).
//!
//! Base and tool frames are xyz + rpy with R = Rz(yaw) Ry(pitch) Rx(roll):
//! T = Tx(x) Ty(y) Tz(z) Rz(yaw) Ry(pitch) Rx(roll). Joint gains enter as
//! (1 + gain_i) q + theta_i.

use std::sync::Arc;

use nalgebra::Isometry3;

use super::robot::frame_with_values;
use super::{Chain, Element, Frame6, JointType, Kinematics, RobotModel};
use crate::params::{Group, Layout, Quantity};

/// DH convention.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Convention {
    /// Standard (distal) Denavit–Hartenberg.
    Dh,
    /// Craig's modified (proximal) Denavit–Hartenberg.
    Mdh,
}

/// One row of a DH/MDH table (SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DhRow {
    /// Joint type.
    pub joint_type: JointType,
    /// Link length a (m).
    pub a: f64,
    /// Link twist alpha (rad).
    pub alpha: f64,
    /// Link offset d (m).
    pub d: f64,
    /// Joint angle offset theta (rad).
    pub theta: f64,
    /// Joint gain (dimensionless); the reading enters as (1 + gain) q.
    pub gain: f64,
}

impl DhRow {
    /// A row of joint type `joint_type` with `a`, `alpha`, `d` and `theta`, without gain.
    pub fn new(joint_type: JointType, a: f64, alpha: f64, d: f64, theta: f64) -> Self {
        DhRow {
            joint_type,
            a,
            alpha,
            d,
            theta,
            gain: 0.0,
        }
    }
}

/// A serial arm: DH/MDH table, base frame and tool frames.
#[derive(Debug, Clone, PartialEq)]
pub struct SerialArm {
    /// Convention of the table.
    pub convention: Convention,
    /// Rows base to tip.
    pub joints: Vec<DhRow>,
    /// Measurement frame to robot base.
    pub base: Frame6,
    /// Tool frames (marker points) in the last link.
    pub tools: Vec<Frame6>,
    /// Marker numbers (1-based, as in the CSV columns) of the tools.
    pub tool_ids: Vec<usize>,
    /// Joints (0-based) that get a gain parameter.
    pub gains: Vec<usize>,
}

/// Pushes the six parameters of a frame (`prefix.x` ... `prefix.yaw`) and returns the
/// elements Tx Ty Tz Rz Ry Rx that realise it.
pub fn frame_elements(layout: &mut Layout, prefix: &str, f: &Frame6, group: Group) -> Vec<Element> {
    let mut idx = [0usize; 6];
    for (k, name) in ["x", "y", "z"].iter().enumerate() {
        idx[k] = layout.push(format!("{prefix}.{name}"), f.xyz[k], Quantity::Length, group);
    }
    for (k, name) in ["roll", "pitch", "yaw"].iter().enumerate() {
        idx[3 + k] = layout.push(format!("{prefix}.{name}"), f.rpy[k], Quantity::Angle, group);
    }
    vec![
        Element::trans(0, vec![idx[0]]),
        Element::trans(1, vec![idx[1]]),
        Element::trans(2, vec![idx[2]]),
        Element::rot(2, vec![idx[5]]),
        Element::rot(1, vec![idx[4]]),
        Element::rot(0, vec![idx[3]]),
    ]
}

/// Name prefix of tool `k` of `n` tools: `tool` when there is one, `tool{k+1}` otherwise.
pub fn tool_prefix(k: usize, n: usize) -> String {
    if n == 1 {
        "tool".to_string()
    } else {
        format!("tool{}", k + 1)
    }
}

/// (a, alpha, d, theta) of the relative transform `t` of consecutive DH or MDH frames (the
/// joint reading included in theta, or d for a prismatic joint).
pub fn read_row(t: &Isometry3<f64>, convention: Convention) -> (f64, f64, f64, f64) {
    let r = t.rotation.to_rotation_matrix().into_inner();
    let p = t.translation.vector;
    match convention {
        Convention::Dh => {
            let theta = r[(1, 0)].atan2(r[(0, 0)]);
            let alpha = r[(2, 1)].atan2(r[(2, 2)]);
            (p.x * theta.cos() + p.y * theta.sin(), alpha, p.z, theta)
        }
        Convention::Mdh => {
            let alpha = (-r[(1, 2)]).atan2(r[(2, 2)]);
            let theta = (-r[(0, 1)]).atan2(r[(0, 0)]);
            (p.x, alpha, p.z * alpha.cos() - p.y * alpha.sin(), theta)
        }
    }
}

impl SerialArm {
    /// The values of [`SerialArm::chain`]'s layout in its order (base, each row's a, alpha,
    /// d, theta, the tools, the gains), without building the chain.
    pub fn values(&self) -> Vec<f64> {
        let frame = |f: &Frame6| f.xyz.into_iter().chain(f.rpy);
        let mut v: Vec<f64> = frame(&self.base).collect();
        for row in &self.joints {
            v.extend([row.a, row.alpha, row.d, row.theta]);
        }
        for t in &self.tools {
            v.extend(frame(t));
        }
        v.extend(self.gains.iter().map(|&j| self.joints[j].gain));
        v
    }

    /// The chain and its parameter layout: `base.*`, then `a{i}`, `alpha{i}`, `d{i}`,
    /// `theta{i}` per joint, then `tool.*` (or `tool{k}.*`), then `gain{i}`.
    pub fn chain(&self) -> (Chain, Layout) {
        let mut layout = Layout::default();
        let mut body = frame_elements(&mut layout, "base", &self.base, Group::Base);
        let mut joint_params = Vec::new();
        for (i, row) in self.joints.iter().enumerate() {
            let n = i + 1;
            let g = Group::Joint(i);
            let a = layout.push(format!("a{n}"), row.a, Quantity::Length, g);
            let alpha = layout.push(format!("alpha{n}"), row.alpha, Quantity::Angle, g);
            let d = layout.push(format!("d{n}"), row.d, Quantity::Length, g);
            let theta = layout.push(format!("theta{n}"), row.theta, Quantity::Angle, g);
            joint_params.push((a, alpha, d, theta));
        }
        let mut tools = Vec::new();
        for (k, f) in self.tools.iter().enumerate() {
            tools.push(frame_elements(
                &mut layout,
                &tool_prefix(self.tool_ids[k] - 1, self.tools.len()),
                f,
                Group::Tool(k),
            ));
        }
        let mut gain_of = vec![None; self.joints.len()];
        for &j in &self.gains {
            gain_of[j] = Some(layout.push(format!("gain{}", j + 1), self.joints[j].gain, Quantity::Ratio, Group::Extra));
        }
        for (i, (row, &(a, alpha, d, theta))) in self.joints.iter().zip(&joint_params).enumerate() {
            let (mut rz, mut tz) = (Element::rot(2, vec![theta]), Element::trans(2, vec![d]));
            match row.joint_type {
                JointType::Revolute => rz = rz.with_joint(i, gain_of[i]),
                JointType::Prismatic => tz = tz.with_joint(i, gain_of[i]),
            }
            let (tx, rx) = (Element::trans(0, vec![a]), Element::rot(0, vec![alpha]));
            match self.convention {
                Convention::Dh => body.extend([rz, tz, tx, rx]),
                Convention::Mdh => body.extend([rx, tx, rz, tz]),
            }
        }
        let chain = Chain {
            body,
            tools,
            num_joints: self.joints.len(),
            num_params: layout.len(),
        };
        (chain, layout)
    }
}

impl RobotModel for SerialArm {
    fn build(&self) -> (Arc<dyn Kinematics>, Layout) {
        let (chain, layout) = self.chain();
        (Arc::new(chain), layout)
    }
    fn joint_types(&self) -> Vec<JointType> {
        self.joints.iter().map(|j| j.joint_type).collect()
    }
    fn joint_columns(&self) -> Vec<String> {
        (1..=self.joints.len()).map(|j| format!("q{j}")).collect()
    }
    fn offset_name(&self, i: usize) -> String {
        match self.joints[i].joint_type {
            JointType::Revolute => format!("theta{}", i + 1),
            JointType::Prismatic => format!("d{}", i + 1),
        }
    }
    fn extra_parameter_names(&self) -> Vec<String> {
        (1..=self.joints.len()).map(|j| format!("gain{j}")).collect()
    }
    fn with_values(&self, layout: &Layout, values: &[f64]) -> Box<dyn RobotModel> {
        let v = |name: String, old: f64| layout.index_of(&name).map_or(old, |k| values[k]);
        let mut out = self.clone();
        out.base = frame_with_values("base", &self.base, layout, values);
        let n = out.tools.len();
        for k in 0..n {
            out.tools[k] = frame_with_values(&tool_prefix(self.tool_ids[k] - 1, n), &self.tools[k], layout, values);
        }
        for (i, row) in out.joints.iter_mut().enumerate() {
            let n = i + 1;
            row.a = v(format!("a{n}"), row.a);
            row.alpha = v(format!("alpha{n}"), row.alpha);
            row.d = v(format!("d{n}"), row.d);
            row.theta = v(format!("theta{n}"), row.theta);
            row.gain = v(format!("gain{n}"), row.gain);
        }
        Box::new(out)
    }
    fn clone_box(&self) -> Box<dyn RobotModel> {
        Box::new(self.clone())
    }
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::FrameDerivatives;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Random DH and MDH arms with revolute and prismatic joints, gains, base and two tools:
    /// the analytic Jacobian in the parameters and in the readings against central
    /// differences; `values` lists the chain's layout values in order.
    #[test]
    fn dh_and_mdh_jacobians_match_central_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(31);
        for trial in 0..40 {
            let n = rng.random_range(1..8);
            let joints = (0..n)
                .map(|_| DhRow {
                    joint_type: if rng.random_bool(0.25) {
                        JointType::Prismatic
                    } else {
                        JointType::Revolute
                    },
                    a: rng.random_range(-0.5..0.5),
                    alpha: rng.random_range(-3.0..3.0),
                    d: rng.random_range(-0.5..0.5),
                    theta: rng.random_range(-3.0..3.0),
                    gain: rng.random_range(-0.01..0.01),
                })
                .collect();
            let frame = |rng: &mut ChaCha8Rng| Frame6 {
                xyz: [
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                ],
                rpy: [
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-1.5..1.5),
                    rng.random_range(-3.0..3.0),
                ],
            };
            let arm = SerialArm {
                convention: if trial % 2 == 0 { Convention::Dh } else { Convention::Mdh },
                joints,
                base: frame(&mut rng),
                tools: vec![frame(&mut rng), frame(&mut rng)],
                tool_ids: vec![1, 2],
                gains: (0..n).filter(|j| j % 2 == 0).collect(),
            };
            let (chain, layout) = arm.chain();
            let phi = layout.nominal();
            assert_eq!(arm.values(), phi);
            let q: Vec<f64> = (0..n).map(|_| rng.random_range(-2.0..2.0)).collect();
            for tool in 0..2 {
                let mut d = FrameDerivatives::for_model(&chain);
                chain.tool_derivatives(&phi, &q, tool, &mut d);
                let h = 1e-6;
                let fd = |a: &[f64], b: &[f64], qa: &[f64], qb: &[f64]| {
                    let (ta, tb) = (chain.tool_frame(a, qa, tool), chain.tool_frame(b, qb, tool));
                    (
                        (ta.translation.vector - tb.translation.vector) / (2.0 * h),
                        (ta.rotation * tb.rotation.inverse()).scaled_axis() / (2.0 * h),
                    )
                };
                for k in 0..layout.len() {
                    let (mut a, mut b) = (phi.clone(), phi.clone());
                    a[k] += h;
                    b[k] -= h;
                    let (dp, dw) = fd(&a, &b, &q, &q);
                    assert!(
                        (dp - d.dp_dphi[k]).norm() < 1e-7,
                        "{}: {dp} vs {}",
                        layout.params[k].name,
                        d.dp_dphi[k]
                    );
                    assert!((dw - d.dw_dphi[k]).norm() < 1e-7, "{} rotation", layout.params[k].name);
                }
                for j in 0..n {
                    let (mut a, mut b) = (q.clone(), q.clone());
                    a[j] += h;
                    b[j] -= h;
                    let (dp, dw) = fd(&phi, &phi, &a, &b);
                    assert!((dp - d.dp_dq[j]).norm() < 1e-7 && (dw - d.dw_dq[j]).norm() < 1e-7, "q{}", j + 1);
                }
            }
        }
    }
}
