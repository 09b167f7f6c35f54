//! Loop-closure blocks: for one pose, the residual f(x_i, phi) of the loop through the
//! robot and the instrument, its Jacobian in the parameters (df/dphi) and in the joint
//! readings (df/dq). Residuals are whitened by the instrument's standard deviations, so
//! a correct model leaves unit-variance residuals.
//!
//! - `position` (C = 3): f = p(q, phi) - p_meas, divided by sigma;
//! - `pose` (C = 6): the position part as above, and the rotation-error vector
//!   s(R(q, phi) R_meas^T) (see [`crate::model::rotation_error`]) divided by sigma_angle.

pub mod kinds;
pub mod start;

use nalgebra::{DMatrix, Vector3};

use crate::io::data::{Measured, PoseRecord};
use crate::io::setup::{Kind, Measurement};
use crate::model::{Chain, Prepared, ToolDerivatives};
use kinds::{BlockGeometry, Local};

/// Raw (unwhitened) loop-closure error of one pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseError {
    /// Norm of the loop-closure error in metres: |p_pred - p_meas| for measured points;
    /// for constraints the norm of the residual, angular rows converted to metres at the
    /// tool length (theodolite: at the instrument distance).
    pub position: f64,
    /// Rotation error angle (rad), pose and pose5 measurements only.
    pub angle: Option<f64>,
}

/// The loops of a campaign: one block per instrument or constraint; each pose belongs to
/// one (`PoseRecord::block`). A campaign may mix kinds (seed 000 notes that existing
/// methods never do).
#[derive(Debug, Clone, PartialEq)]
pub struct Loops {
    /// The blocks.
    pub blocks: Vec<Block>,
}

impl Loops {
    /// The block of a pose.
    pub fn block(&self, pose: &PoseRecord) -> &Block {
        &self.blocks[pose.block.min(self.blocks.len() - 1)]
    }
    /// Whether some block carries a length reference.
    pub fn has_length_reference(&self) -> bool {
        self.blocks.iter().any(|b| b.kind.has_length_reference())
    }
    /// Whether some block measures positions in the instrument frame.
    pub fn measures_positions(&self) -> bool {
        self.blocks.iter().any(|b| b.kind.measures_positions())
    }
    /// Whether some block has geometry of its own (a pivot, plane, line, fixture).
    pub fn has_own_geometry(&self) -> bool {
        self.blocks.iter().any(|b| !b.geometry.own.is_empty())
    }
    /// Names of the kinds, joined.
    pub fn kind_names(&self) -> String {
        self.blocks.iter().map(|b| b.kind.name()).collect::<Vec<_>>().join("+")
    }
    /// Whitened df/dq of one pose (see [`Block::joint_jacobian`]).
    pub fn joint_jacobian(&self, phi: &[f64], pose: &PoseRecord, derivs: &ToolDerivatives) -> DMatrix<f64> {
        self.block(pose).joint_jacobian(phi, pose, derivs)
    }
    /// Raw loop-closure errors of poses (see [`Block::pose_error_at`]).
    pub fn pose_errors(&self, chain: &Chain, phi: &[f64], poses: &[PoseRecord]) -> Vec<PoseError> {
        let models: Vec<Prepared> = (0..chain.tools.len()).map(|t| Prepared::new(chain, phi, t)).collect();
        poses
            .iter()
            .map(|p| self.block(p).pose_error_at(phi, &models[p.tool].tool_frame(&p.q), p))
            .collect()
    }
}

/// A measurement block: the kind, its noise and its own geometry.
#[derive(Debug, Clone, PartialEq)]
pub struct Block {
    /// Kind of the loop.
    pub kind: Kind,
    /// Std dev of each length equation (m).
    pub sigma: f64,
    /// Std dev of each angular equation (rad).
    pub sigma_angle: f64,
    /// The block's own parameters and fixed geometry.
    pub geometry: BlockGeometry,
}

impl Block {
    /// The blocks of a setup's `[measurement]` (own parameters are attached by the caller).
    pub fn from_measurement(m: &Measurement) -> Loops {
        Loops {
            blocks: m.block_specs().iter().map(|b| Block::new(b.kind, b.sigma, b.sigma_angle)).collect(),
        }
    }

    /// A block of `kind` with its noise (own parameters are attached by the caller).
    pub fn new(kind: Kind, sigma: f64, sigma_angle: f64) -> Self {
        Block {
            kind,
            sigma,
            sigma_angle,
            geometry: BlockGeometry {
                own: vec![],
                planes: vec![],
                basis: [Vector3::x(), Vector3::y()],
                tool_length: 0.1,
            },
        }
    }

    /// Equations per pose.
    pub fn equations(&self) -> usize {
        self.kind.equations()
    }

    fn local(&self, phi: &[f64], frame: &nalgebra::Isometry3<f64>, pose: &PoseRecord) -> Local {
        kinds::evaluate(self.kind, &self.geometry, phi, frame, pose)
    }

    fn weight(&self, l: &Local, i: usize) -> f64 {
        1.0 / if l.angular[i] { self.sigma_angle } else { self.sigma }
    }

    /// Whitened residual of one pose (`models`: the chain prepared at the parameters, one
    /// per tool) into `r` (length [`Self::equations`]); when `jac` is given, `derivs` are
    /// evaluated and the whitened df/dphi rows for the parameters `free` are written into
    /// `jac` at row `row0`.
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
        let phi = model.phi();
        let l = self.local(phi, &frame, pose);
        for (i, ri) in r.iter_mut().enumerate().take(l.rows) {
            *ri = l.r[i] * self.weight(&l, i);
        }
        if let Some((jac, row0, free)) = jac {
            let nrobot = derivs.dp_dphi.len();
            for (c, &k) in free.iter().enumerate() {
                for i in 0..l.rows {
                    let w = self.weight(&l, i);
                    let v = if k < nrobot {
                        l.dp[i].dot(&derivs.dp_dphi[k]) + l.dw[i].dot(&derivs.dw_dphi[k])
                    } else {
                        (0..l.ntheta).find(|&j| l.theta[j] == k).map_or(0.0, |j| l.dtheta[i][j])
                    };
                    jac[(row0 + i, c)] = v * w;
                }
            }
        }
    }

    /// Whitened df/dq of one pose (equations x joints), from derivatives already evaluated
    /// for this pose by [`Self::evaluate`] with a Jacobian.
    pub fn joint_jacobian(&self, phi: &[f64], pose: &PoseRecord, derivs: &ToolDerivatives) -> DMatrix<f64> {
        let n = derivs.dp_dq.len();
        let l = self.local(phi, &derivs.frame, pose);
        DMatrix::from_fn(l.rows, n, |i, j| {
            (l.dp[i].dot(&derivs.dp_dq[j]) + l.dw[i].dot(&derivs.dw_dq[j])) * self.weight(&l, i)
        })
    }

    /// Raw loop-closure error (see [`PoseError`]) of one pose whose tool frame is `frame`.
    pub fn pose_error_at(&self, phi: &[f64], frame: &nalgebra::Isometry3<f64>, pose: &PoseRecord) -> PoseError {
        let frame = *frame;
        match &pose.measured {
            Measured::Position(pm) => PoseError {
                position: (frame.translation.vector - pm).norm(),
                angle: None,
            },
            Measured::Pose(pm, qm) => PoseError {
                position: (frame.translation.vector - pm).norm(),
                angle: Some(frame.rotation.angle_to(qm)),
            },
            Measured::Pose5(pm, um) => PoseError {
                position: (frame.translation.vector - pm).norm(),
                angle: Some((frame.rotation * Vector3::z()).angle(um)),
            },
            _ => {
                let l = self.local(phi, &frame, pose);
                let sq: f64 = (0..l.rows)
                    .map(|i| if l.angular[i] { (l.r[i] * l.lever).powi(2) } else { l.r[i].powi(2) })
                    .sum();
                PoseError {
                    position: sq.sqrt(),
                    angle: None,
                }
            }
        }
    }
}
