//! Non-geometric joint terms as a decorator of a kinematic model: gear eccentricity and
//! joint compliance map the readings q to the true joint values before the inner model
//! (exchange format "Errors in variables, priors and non-geometric terms"):
//!
//! ```text
//!     q_true_i = q_i + ecc_i.s sin(N_i q_i) + ecc_i.c cos(N_i q_i) + compliance_i tau_i(q)
//!                    + backlash_i / 2 dir_i
//! ```
//!
//! N_i the joint's gear ratio, tau_i the gravity torque about joint i's axis
//! ([`super::gravity`], nominal geometry) and dir_i the direction (+1 or -1) joint i last
//! moved in before the pose ([`Directions`], the `dir{i}` CSV column; 0 when unknown). The
//! inner model then applies (1 + gain_i) q_true_i + theta_i. Derivatives follow by the
//! chain rule: dp/d ecc.s = dp/dq_true_i sin(N q_i), dp/d compliance_i = dp/dq_true_i
//! tau_i, dp/d backlash_i = dp/dq_true_i dir_i / 2, and dp/dq_j = sum_i dp/dq_true_i
//! d q_true_i / d q_j (the directions are exact inputs, not readings: no derivative).

use std::sync::Arc;

use nalgebra::{DMatrix, Isometry3};

use super::gravity::{torques, urdf_torques, PointMass};
use super::serial::SerialArm;
use super::urdf_chain::UrdfChain;
use super::{Directions, FrameDerivatives, Kinematics, Workspace};

/// Gear eccentricity of one joint: parameters `ecc{i}.s`, `ecc{i}.c`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Eccentricity {
    /// Joint (0-based).
    pub joint: usize,
    /// Gear ratio N (harmonic of the reading).
    pub ratio: f64,
    /// Parameter index of the sine amplitude (rad).
    pub s: usize,
    /// Parameter index of the cosine amplitude (rad).
    pub c: usize,
}

/// Compliance of one joint: parameter `compliance{i}` (rad per N m; m per N on a prismatic
/// joint, under the gravity force along its axis).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Compliance {
    /// Joint (0-based).
    pub joint: usize,
    /// Parameter index.
    pub index: usize,
}

/// Backlash of one joint: parameter `backlash{i}` (rad, or m for a prismatic joint), the
/// width of the dead band; the joint stands half of it beyond the reading in the direction
/// it last moved.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Backlash {
    /// Joint (0-based).
    pub joint: usize,
    /// Parameter index.
    pub index: usize,
}

/// A model whose readings pass through eccentricity, compliance and backlash terms (module
/// docs).
#[derive(Debug, Clone)]
pub struct JointTermsModel {
    /// The geometric model (it ignores the term parameters).
    pub inner: Arc<dyn Kinematics>,
    /// Eccentricity terms.
    pub ecc: Vec<Eccentricity>,
    /// Compliance terms.
    pub compliance: Vec<Compliance>,
    /// Backlash terms.
    pub backlash: Vec<Backlash>,
    /// The arm whose nominal geometry gives the gravity torques, and its masses.
    pub gravity: Option<Gravity>,
}

/// Where the gravity torques of compliance terms come from: an arm's nominal geometry and
/// the point masses on its links.
#[derive(Debug, Clone, PartialEq)]
pub enum Gravity {
    /// A DH/MDH arm (masses on its links 0 ... n).
    Serial(SerialArm, Vec<PointMass>),
    /// A URDF chain (masses on its segments, [`super::gravity::urdf_axes_and_links`]).
    Urdf(UrdfChain, Vec<PointMass>),
}

impl Gravity {
    /// The torques (forces along prismatic axes) at readings `q` and d tau / d q.
    pub fn torques(&self, q: &[f64]) -> (Vec<f64>, DMatrix<f64>) {
        match self {
            Gravity::Serial(arm, masses) => torques(arm, masses, q),
            Gravity::Urdf(chain, masses) => urdf_torques(chain, masses, q),
        }
    }
}

/// True joint values and d q_true / d q at one reading vector.
struct Mapped {
    qt: Vec<f64>,
    jac: DMatrix<f64>,
    tau: Vec<f64>,
}

impl JointTermsModel {
    /// q_true at `phi`, `q`, `dirs`, with d q_true / d q and the gravity torques (zero
    /// without masses).
    fn map(&self, phi: &[f64], q: &[f64], dirs: Directions) -> Mapped {
        let n = q.len();
        let mut qt = q.to_vec();
        let mut jac = DMatrix::identity(n, n);
        for e in &self.ecc {
            let (s, c) = (e.ratio * q[e.joint]).sin_cos();
            qt[e.joint] += phi[e.s] * s + phi[e.c] * c;
            jac[(e.joint, e.joint)] += e.ratio * (phi[e.s] * c - phi[e.c] * s);
        }
        let (tau, dtau) = match (&self.gravity, self.compliance.is_empty()) {
            (Some(g), false) => g.torques(q),
            _ => (vec![0.0; n], DMatrix::zeros(n, n)),
        };
        for k in &self.compliance {
            let i = k.joint;
            qt[i] += phi[k.index] * tau[i];
            for j in 0..n {
                jac[(i, j)] += phi[k.index] * dtau[(i, j)];
            }
        }
        for b in &self.backlash {
            qt[b.joint] += 0.5 * phi[b.index] * dirs.get(b.joint);
        }
        Mapped { qt, jac, tau }
    }

    /// The true joint values that the inner model receives at parameters `phi`, readings `q`
    /// (directions unknown).
    pub fn true_joints(&self, phi: &[f64], q: &[f64]) -> Vec<f64> {
        self.map(phi, q, Directions::NONE).qt
    }

    /// The true joint values at parameters `phi`, readings `q` and directions `dirs`.
    pub fn true_joints_dirs(&self, phi: &[f64], q: &[f64], dirs: Directions) -> Vec<f64> {
        self.map(phi, q, dirs).qt
    }
}

/// [`JointTermsModel`] at one parameter vector.
struct TermsWorkspace<'a> {
    model: &'a JointTermsModel,
    phi: &'a [f64],
    inner: Box<dyn Workspace + 'a>,
}

impl Workspace for TermsWorkspace<'_> {
    fn phi(&self) -> &[f64] {
        self.phi
    }
    fn frame(&self, q: &[f64], tool: usize) -> Isometry3<f64> {
        self.frame_dirs(q, Directions::NONE, tool)
    }
    fn derivatives(&self, q: &[f64], tool: usize, out: &mut FrameDerivatives) {
        self.derivatives_dirs(q, Directions::NONE, tool, out)
    }
    fn frame_dirs(&self, q: &[f64], dirs: Directions, tool: usize) -> Isometry3<f64> {
        self.inner.frame(&self.model.true_joints_dirs(self.phi, q, dirs), tool)
    }
    fn derivatives_dirs(&self, q: &[f64], dirs: Directions, tool: usize, out: &mut FrameDerivatives) {
        let m = self.model.map(self.phi, q, dirs);
        self.inner.derivatives(&m.qt, tool, out);
        let (dp, dw) = (out.dp_dq.clone(), out.dw_dq.clone());
        for e in &self.model.ecc {
            let (s, c) = (e.ratio * q[e.joint]).sin_cos();
            out.dp_dphi[e.s] += dp[e.joint] * s;
            out.dw_dphi[e.s] += dw[e.joint] * s;
            out.dp_dphi[e.c] += dp[e.joint] * c;
            out.dw_dphi[e.c] += dw[e.joint] * c;
        }
        for k in &self.model.compliance {
            out.dp_dphi[k.index] += dp[k.joint] * m.tau[k.joint];
            out.dw_dphi[k.index] += dw[k.joint] * m.tau[k.joint];
        }
        for b in &self.model.backlash {
            let half = 0.5 * dirs.get(b.joint);
            out.dp_dphi[b.index] += dp[b.joint] * half;
            out.dw_dphi[b.index] += dw[b.joint] * half;
        }
        for j in 0..q.len() {
            out.dp_dq[j] = (0..q.len()).map(|i| dp[i] * m.jac[(i, j)]).sum();
            out.dw_dq[j] = (0..q.len()).map(|i| dw[i] * m.jac[(i, j)]).sum();
        }
    }
}

impl Kinematics for JointTermsModel {
    fn num_joints(&self) -> usize {
        self.inner.num_joints()
    }
    fn num_params(&self) -> usize {
        self.inner.num_params()
    }
    fn num_tools(&self) -> usize {
        self.inner.num_tools()
    }
    fn workspace<'a>(&'a self, phi: &'a [f64]) -> Box<dyn Workspace + 'a> {
        Box::new(TermsWorkspace {
            model: self,
            phi,
            inner: self.inner.workspace(phi),
        })
    }
    fn flange_frame(&self, phi: &[f64], q: &[f64]) -> Isometry3<f64> {
        self.inner.flange_frame(phi, &self.true_joints(phi, q))
    }
}
