//! Loop-closure blocks: for one pose, the residual f(x_i, phi) of the loop through the
//! robot and the instrument, its Jacobian in the parameters (df/dphi) and in the joint
//! readings (df/dq). Residuals are whitened by the instrument's standard deviations, so
//! a correct model leaves unit-variance residuals.
//!
//! - `position` (C = 3): f = p(q, phi) - p_meas, divided by sigma;
//! - `pose` (C = 6): the position part as above, and the rotation-error vector
//!   s(R(q, phi) R_meas^T) (see [`crate::model::rotation_error`]) divided by sigma_angle.

use nalgebra::DMatrix;

use crate::io::data::{Measured, PoseRecord};
use crate::io::setup::{Kind, Measurement};
use crate::model::{rotation_error, Chain, Prepared, ToolDerivatives};

/// Raw (unwhitened) loop-closure error of one pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseError {
    /// |p_pred - p_meas| (m).
    pub position: f64,
    /// Rotation error angle (rad), pose measurements only.
    pub angle: Option<f64>,
}

/// A measurement block: the kind and its noise.
#[derive(Debug, Clone, PartialEq)]
pub struct Block {
    /// Kind of the loop.
    pub kind: Kind,
    /// Std dev of each position coordinate (m).
    pub sigma: f64,
    /// Std dev of each orientation component (rad).
    pub sigma_angle: f64,
}

impl Block {
    /// The block of a setup's `[measurement]`.
    pub fn from_measurement(m: &Measurement) -> Self {
        Block {
            kind: m.kind,
            sigma: m.sigma,
            sigma_angle: m.sigma_angle,
        }
    }

    /// Equations per pose.
    pub fn equations(&self) -> usize {
        self.kind.equations()
    }

    /// Whitened residual of one pose (`models`: the chain prepared at the parameters, one
    /// per tool) into `r` (length
    /// [`Self::equations`]); when `jac` is
    /// given, `derivs` are evaluated and the whitened df/dphi rows for the parameters
    /// `free` are written into `jac` at row `row0`.
    pub fn evaluate(
        &self,
        models: &[Prepared],
        pose: &PoseRecord,
        derivs: &mut ToolDerivatives,
        r: &mut [f64],
        jac: Option<(&mut DMatrix<f64>, usize, &[usize])>,
    ) {
        let model = &models[pose.tool];
        let frame = if jac.is_some() {
            model.tool_derivatives(&pose.q, derivs);
            derivs.frame
        } else {
            model.tool_frame(&pose.q)
        };
        let dp = frame.translation.vector - pose.measured.position();
        let ws = 1.0 / self.sigma;
        for k in 0..3 {
            r[k] = dp[k] * ws;
        }
        let mut rot_d = None;
        if let Measured::Pose(_, qm) = &pose.measured {
            let (s, d) = rotation_error(&frame.rotation, qm);
            let wa = 1.0 / self.sigma_angle;
            for k in 0..3 {
                r[3 + k] = s[k] * wa;
            }
            rot_d = Some((d, wa));
        }
        if let Some((jac, row0, free)) = jac {
            for (c, &k) in free.iter().enumerate() {
                let v = derivs.dp_dphi[k] * ws;
                for i in 0..3 {
                    jac[(row0 + i, c)] = v[i];
                }
                if let Some((d, wa)) = &rot_d {
                    let v = d * derivs.dw_dphi[k] * *wa;
                    for i in 0..3 {
                        jac[(row0 + 3 + i, c)] = v[i];
                    }
                }
            }
        }
    }

    /// Whitened df/dq of one pose (equations x joints), from derivatives already evaluated
    /// for this pose by [`Self::evaluate`] with a Jacobian.
    pub fn joint_jacobian(&self, pose: &PoseRecord, derivs: &ToolDerivatives) -> DMatrix<f64> {
        let n = derivs.dp_dq.len();
        let mut jq = DMatrix::zeros(self.equations(), n);
        for j in 0..n {
            let v = derivs.dp_dq[j] / self.sigma;
            for i in 0..3 {
                jq[(i, j)] = v[i];
            }
        }
        if let Measured::Pose(_, qm) = &pose.measured {
            let (_, d) = rotation_error(&derivs.frame.rotation, qm);
            for j in 0..n {
                let v = d * derivs.dw_dq[j] / self.sigma_angle;
                for i in 0..3 {
                    jq[(3 + i, j)] = v[i];
                }
            }
        }
        jq
    }

    /// Raw loop-closure error of one pose.
    pub fn pose_error(&self, chain: &Chain, phi: &[f64], pose: &PoseRecord) -> PoseError {
        let frame = chain.tool_frame(phi, &pose.q, pose.tool);
        let position = (frame.translation.vector - pose.measured.position()).norm();
        let angle = match &pose.measured {
            Measured::Pose(_, qm) => Some(frame.rotation.angle_to(qm)),
            Measured::Position(_) => None,
        };
        PoseError { position, angle }
    }
}
