//! A measurement block (a loop kind with its noise and own geometry) and the campaign's
//! blocks, with the chain rule from the local derivatives of [`super::Local`] through the
//! robot's Jacobian to the whitened rows of df/dphi, df/dq and df/dx.

use std::sync::Arc;

use nalgebra::{DMatrix, Isometry3};

use super::{Closure, Local, LoopKind, Noise};
use crate::campaign::PoseRecord;
use crate::model::{FrameDerivatives, Kinematics, Workspace};

/// Raw (unwhitened) loop-closure error of one pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseError {
    /// Norm of the loop-closure error in metres: |p_pred - p_meas| for measured points;
    /// for constraints the norm of the residual, angular rows converted to metres at the
    /// tool length (theodolite: at the instrument distance).
    pub position: f64,
    /// Rotation error angle (rad), pose and pose5 measurements only.
    pub angle: Option<f64>,
    /// Predicted minus measured tool point (m), for kinds that measure one.
    pub delta: Option<nalgebra::Vector3<f64>>,
}

/// A measurement block: a loop kind with its noise and its own geometry in place.
#[derive(Clone)]
pub struct Block {
    /// Name (the `block` column of a mixed campaign; the kind's name otherwise).
    pub name: String,
    /// Kind of the loop.
    pub kind: &'static dyn LoopKind,
    /// Its noise.
    pub noise: Noise,
    /// Indices of the block's own parameters in the full vector.
    pub own: Vec<usize>,
    /// Tool length used to express angular rows in metres.
    pub tool_length: f64,
    /// The kind's closure with this block's geometry.
    pub closure: Arc<dyn Closure>,
}

impl std::fmt::Debug for Block {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Block")
            .field("name", &self.name)
            .field("kind", &self.kind.name())
            .field("noise", &self.noise)
            .field("own", &self.own)
            .field("tool_length", &self.tool_length)
            .finish()
    }
}

impl Block {
    /// Equations per pose.
    pub fn equations(&self) -> usize {
        self.kind.equations()
    }

    /// Local rows of one pose whose tool frame is `frame`.
    pub fn local(&self, phi: &[f64], frame: &Isometry3<f64>, pose: &PoseRecord) -> Local {
        self.closure.evaluate(phi, frame, &pose.reading, self.tool_length)
    }

    fn weight(&self, l: &Local, i: usize) -> f64 {
        1.0 / if l.angular[i] { self.noise.sigma_angle } else { self.noise.sigma }
    }

    /// Whitened residual of one pose (`ws`: the model at the parameters) into `r` (length
    /// [`Self::equations`]); when `jac` is given, `derivs` are evaluated and the whitened
    /// df/dphi rows for the parameters `free` are written into `jac` at row `row0`.
    pub fn evaluate(
        &self,
        ws: &dyn Workspace,
        pose: &PoseRecord,
        derivs: &mut FrameDerivatives,
        r: &mut [f64],
        jac: Option<(&mut DMatrix<f64>, usize, &[usize])>,
    ) {
        let frame = if jac.is_some() {
            ws.derivatives_dirs(&pose.q, pose.dirs, pose.tool, derivs);
            derivs.frame
        } else {
            ws.frame_dirs(&pose.q, pose.dirs, pose.tool)
        };
        let phi = ws.phi();
        let l = self.local(phi, &frame, pose);
        for (i, ri) in r.iter_mut().enumerate().take(l.rows) {
            *ri = l.r[i] * self.weight(&l, i);
        }
        if let Some((jac, row0, free)) = jac {
            let nrobot = derivs.dp_dphi.len();
            let rows = l.rows;
            // Per row: its weight and the whitened (d r / d p, d r / d ω) as one 6-vector,
            // so that each robot column is a 6-term dot product per row.
            let mut weights = [0.0; super::local::MAX_ROWS];
            let mut dense = [[0.0f64; 6]; super::local::MAX_ROWS];
            for i in 0..rows {
                weights[i] = self.weight(&l, i);
                for a in 0..3 {
                    dense[i][a] = l.dp[i][a] * weights[i];
                    dense[i][a + 3] = l.dw[i][a] * weights[i];
                }
            }
            // Rows that do not depend on the tool's orientation (points) need half the terms.
            let turns = dense[..rows].iter().any(|d| d[3] != 0.0 || d[4] != 0.0 || d[5] != 0.0);
            let nrows = jac.nrows();
            let storage = jac.as_mut_slice();
            for (c, &k) in free.iter().enumerate() {
                let col = &mut storage[c * nrows + row0..c * nrows + row0 + rows];
                if k < nrobot {
                    let (dp, dw) = (&derivs.dp_dphi[k], &derivs.dw_dphi[k]);
                    for (v, d) in col.iter_mut().zip(&dense) {
                        let point = d[0] * dp.x + d[1] * dp.y + d[2] * dp.z;
                        *v = if turns {
                            point + d[3] * dw.x + d[4] * dw.y + d[5] * dw.z
                        } else {
                            point
                        };
                    }
                } else {
                    let own = (0..l.ntheta).find(|&j| l.theta[j] == k);
                    for (i, v) in col.iter_mut().enumerate() {
                        *v = own.map_or(0.0, |j| l.dtheta[i][j]) * weights[i];
                    }
                }
            }
        }
    }

    /// Whitened df/dq of one pose (equations x joints), from derivatives already evaluated
    /// for this pose.
    pub fn joint_jacobian(&self, phi: &[f64], pose: &PoseRecord, derivs: &FrameDerivatives) -> DMatrix<f64> {
        let n = derivs.dp_dq.len();
        let l = self.local(phi, &derivs.frame, pose);
        DMatrix::from_fn(l.rows, n, |i, j| {
            (l.dp[i].dot(&derivs.dp_dq[j]) + l.dw[i].dot(&derivs.dw_dq[j])) * self.weight(&l, i)
        })
    }

    /// Whitened df/dx of one pose in the reading's tangent coordinates, each scaled by its
    /// own standard deviation (equations x coordinates): the instrument noise's share of
    /// the whitened residual's covariance is this matrix times its transpose.
    pub fn reading_jacobian(&self, phi: &[f64], frame: &Isometry3<f64>, pose: &PoseRecord) -> DMatrix<f64> {
        let l = self.local(phi, frame, pose);
        let noise = self.kind.reading_noise();
        DMatrix::from_fn(l.rows, l.nx, |i, j| l.dx[i][j] * self.noise.of(noise[j]) * self.weight(&l, i))
    }

    /// The rows of df/dphi (for the parameters `free`) in metres that make up this pose's
    /// [`PoseError::position`]: length rows, and angular rows at the lever for kinds that
    /// fold angles into the position error (pose kinds report angles apart).
    pub fn metres_jacobian(&self, ws: &dyn Workspace, pose: &PoseRecord, derivs: &mut FrameDerivatives, free: &[usize]) -> DMatrix<f64> {
        let c = self.equations();
        let mut j = DMatrix::zeros(c, free.len());
        let mut r = vec![0.0; c];
        self.evaluate(ws, pose, derivs, &mut r, Some((&mut j, 0, free)));
        let phi = ws.phi();
        let l = self.local(phi, &derivs.frame, pose);
        let angles_apart = self.pose_error_at(phi, &derivs.frame, pose).angle.is_some();
        for i in 0..l.rows {
            let scale = match (l.angular[i], angles_apart) {
                (false, _) => self.noise.sigma,
                (true, false) => self.noise.sigma_angle * l.lever,
                (true, true) => 0.0,
            };
            j.row_mut(i).scale_mut(scale);
        }
        j
    }

    /// Raw loop-closure error (see [`PoseError`]) of one pose whose tool frame is `frame`.
    pub fn pose_error_at(&self, phi: &[f64], frame: &Isometry3<f64>, pose: &PoseRecord) -> PoseError {
        self.closure.pose_error(phi, frame, &pose.reading, self.tool_length)
    }
}

/// The loops of a campaign: one block per instrument or constraint; each pose belongs to
/// one (`PoseRecord::block`, which must index `blocks`). A campaign may mix kinds (seed
/// 000 notes that existing methods never do).
#[derive(Debug, Clone)]
pub struct Loops {
    /// The blocks.
    pub blocks: Vec<Block>,
}

impl Loops {
    /// The block of a pose.
    pub fn block(&self, pose: &PoseRecord) -> &Block {
        &self.blocks[pose.block]
    }
    /// Whether some block carries a length reference.
    pub fn has_length_reference(&self) -> bool {
        self.blocks.iter().any(|b| b.kind.flags().length_reference)
    }
    /// Whether some block measures positions in the instrument frame.
    pub fn registers_base(&self) -> bool {
        self.blocks.iter().any(|b| b.kind.flags().registers_base)
    }
    /// Whether some block has geometry of its own (a pivot, plane, line, fixture).
    pub fn has_own_geometry(&self) -> bool {
        self.blocks.iter().any(|b| !b.own.is_empty())
    }
    /// Names of the kinds, joined.
    pub fn kind_names(&self) -> String {
        self.blocks.iter().map(|b| b.kind.name()).collect::<Vec<_>>().join("+")
    }
    /// Whitened df/dq of one pose (see [`Block::joint_jacobian`]).
    pub fn joint_jacobian(&self, phi: &[f64], pose: &PoseRecord, derivs: &FrameDerivatives) -> DMatrix<f64> {
        self.block(pose).joint_jacobian(phi, pose, derivs)
    }
    /// Raw loop-closure errors of poses (see [`Block::pose_error_at`]).
    pub fn pose_errors(&self, model: &dyn Kinematics, phi: &[f64], poses: &[PoseRecord]) -> Vec<PoseError> {
        use rayon::prelude::*;
        let ws = model.workspace(phi);
        poses
            .par_iter()
            .with_min_len(512)
            .map(|p| self.block(p).pose_error_at(phi, &ws.frame_dirs(&p.q, p.dirs, p.tool), p))
            .collect()
    }
    /// Checks that every pose names an existing block and a reading that block can
    /// evaluate: the first pose that does not, with why.
    pub fn check(&self, poses: &[PoseRecord]) -> Result<(), (usize, String, Option<&'static str>)> {
        for (i, p) in poses.iter().enumerate() {
            let Some(b) = self.blocks.get(p.block) else {
                return Err((
                    i,
                    format!(
                        "pose `{}` belongs to block {}, but there are {} blocks",
                        p.id,
                        p.block,
                        self.blocks.len()
                    ),
                    None,
                ));
            };
            if let Err(e) = b.closure.check(&p.reading) {
                return Err((i, e.message, Some(e.column)));
            }
        }
        Ok(())
    }
}
