//! Kinematic chains as sequences of elementary transforms, with forward kinematics and the
//! analytic identification Jacobian: the [`Kinematics`] of DH, MDH and URDF arms.
//!
//! Every model loopcal knows (DH, MDH, URDF joints, base and tool frames) is written as a
//! product of elementary transforms T = E_1 E_2 ... E_k, each a rotation about or a
//! translation along a fixed unit axis of the frame before it, or a constant transform.
//! The amount of an elementary transform is affine in the parameters and the readings:
//!
//! ```text
//!     v_e = c_e + sum_{p in P_e} phi_p + (1 + phi_g) q_j
//! ```
//!
//! (the joint term and its gain g only on joint elements; seed 000 eq. for joint gains,
//! exchange format `gain{i}`). A chain is a *description*: parameter values phi and
//! readings q are passed in, never stored.
//!
//! Derivatives (the screw form of the Jacobian): with T_{<e} the product before element e,
//! w = R_{<e} a its axis in the world frame and o = t_{<e} its origin, the tool point p and
//! orientation R of the whole product move, per unit of v_e, by
//!
//! ```text
//!     rotation:     dp = w x (p - o),   dω = w
//!     translation:  dp = w,             dω = 0
//! ```
//!
//! and d/dphi, d/dq follow by the chain rule through v_e.

use nalgebra::Isometry3;

use super::chain_pass::CompiledChain;
pub use super::element::{unit_axis, Element, Motion};
use super::{FrameDerivatives, Kinematics, Workspace};

/// A kinematic chain: the body (base frame and joints, up to the last link) and one or more
/// tools (marker points or tool frames in the last link).
#[derive(Debug, Clone, PartialEq)]
pub struct Chain {
    /// Elements from the measurement frame to the last link.
    pub body: Vec<Element>,
    /// For each tool, elements from the last link to the tool frame.
    pub tools: Vec<Vec<Element>>,
    /// Number of joint readings.
    pub num_joints: usize,
    /// Number of parameters the elements refer to.
    pub num_params: usize,
}

/// A chain evaluated at one parameter vector: every tool's chain compiled by
/// [`CompiledChain`], so that the per-pose work is only what depends on the readings (an
/// optimisation for stacked problems).
#[derive(Debug, Clone)]
pub struct ChainWorkspace<'a> {
    phi: &'a [f64],
    /// Per tool, the chain with that tool compiled.
    tools: Vec<CompiledChain<'a>>,
}

impl<'a> ChainWorkspace<'a> {
    /// Prepares `chain` (every tool) at parameter values `phi`.
    pub fn new(chain: &'a Chain, phi: &'a [f64]) -> Self {
        ChainWorkspace {
            phi,
            tools: (0..chain.tools.len()).map(|t| CompiledChain::new(chain.elements(t), phi)).collect(),
        }
    }
}

impl Workspace for ChainWorkspace<'_> {
    fn phi(&self) -> &[f64] {
        self.phi
    }

    fn frame(&self, q: &[f64], tool: usize) -> Isometry3<f64> {
        self.tools[tool].frame(q)
    }

    fn derivatives(&self, q: &[f64], tool: usize, out: &mut FrameDerivatives) {
        self.tools[tool].derivatives(q, out);
    }
}

impl Kinematics for Chain {
    fn num_joints(&self) -> usize {
        self.num_joints
    }
    fn num_params(&self) -> usize {
        self.num_params
    }
    fn num_tools(&self) -> usize {
        self.tools.len()
    }
    fn workspace<'a>(&'a self, phi: &'a [f64]) -> Box<dyn Workspace + 'a> {
        Box::new(ChainWorkspace::new(self, phi))
    }
    fn flange_frame(&self, phi: &[f64], q: &[f64]) -> Isometry3<f64> {
        let mut t = Isometry3::identity();
        for e in &self.body {
            t *= e.transform(e.amount(phi, q));
        }
        t
    }
    fn tool_frame(&self, phi: &[f64], q: &[f64], tool: usize) -> Isometry3<f64> {
        let mut t = Isometry3::identity();
        for e in self.elements(tool) {
            t *= e.transform(e.amount(phi, q));
        }
        t
    }
}

impl Chain {
    /// The elements of the chain with tool `tool`: the body, then the tool's.
    pub(super) fn elements(&self, tool: usize) -> impl Iterator<Item = &Element> {
        self.body.iter().chain(self.tools[tool].iter())
    }

    /// Forward kinematics with the analytic derivatives of the tool point and orientation
    /// with respect to every parameter and every reading (module documentation).
    pub fn tool_derivatives(&self, phi: &[f64], q: &[f64], tool: usize, out: &mut FrameDerivatives) {
        CompiledChain::new(self.elements(tool), phi).derivatives(q, out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Unit, Vector3};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A random chain mixing every element type, joints with gains.
    fn random_chain(rng: &mut ChaCha8Rng) -> (Chain, Vec<f64>, Vec<f64>) {
        let nj = 5;
        let mut body = Vec::new();
        let mut np = 0;
        for j in 0..nj {
            for _ in 0..3 {
                let axis = rng.random_range(0..3);
                let e = if rng.random_bool(0.5) {
                    Element::rot(axis, vec![np])
                } else {
                    Element::trans(axis, vec![np])
                };
                np += 1;
                body.push(e);
            }
            let dir = Unit::new_normalize(Vector3::new(rng.random(), rng.random(), rng.random::<f64>() + 0.1));
            body.push(Element {
                motion: Motion::Fixed(Isometry3::new(Vector3::new(0.1, 0.0, 0.2), Vector3::new(0.3, -0.2, 0.1))),
                constant: 0.0,
                params: vec![],
                joint: None,
                gain: None,
            });
            let mut e = Element {
                motion: if j % 2 == 0 { Motion::Rotate(dir) } else { Motion::Translate(dir) },
                constant: 0.05,
                params: vec![np],
                joint: None,
                gain: None,
            };
            np += 1;
            e = e.with_joint(j, Some(np));
            np += 1;
            body.push(e);
        }
        let tool = vec![
            Element::trans(0, vec![np]),
            Element::trans(2, vec![np + 1]),
            Element::rot(1, vec![np + 2]),
        ];
        np += 3;
        let chain = Chain {
            body,
            tools: vec![tool],
            num_joints: nj,
            num_params: np,
        };
        let phi: Vec<f64> = (0..np).map(|_| rng.random_range(-1.0..1.0)).collect();
        let q: Vec<f64> = (0..nj).map(|_| rng.random_range(-2.0..2.0)).collect();
        (chain, phi, q)
    }

    fn rot_delta(a: &Isometry3<f64>, b: &Isometry3<f64>) -> Vector3<f64> {
        (a.rotation * b.rotation.inverse()).scaled_axis()
    }

    #[test]
    fn analytic_derivatives_match_central_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..20 {
            let (chain, phi, q) = random_chain(&mut rng);
            let mut d = FrameDerivatives::for_model(&chain);
            chain.tool_derivatives(&phi, &q, 0, &mut d);
            let h = 1e-6;
            for k in 0..chain.num_params {
                let (mut a, mut b) = (phi.clone(), phi.clone());
                a[k] += h;
                b[k] -= h;
                let (ta, tb) = (chain.tool_frame(&a, &q, 0), chain.tool_frame(&b, &q, 0));
                let dp = (ta.translation.vector - tb.translation.vector) / (2.0 * h);
                let dw = rot_delta(&ta, &tb) / (2.0 * h);
                assert!((dp - d.dp_dphi[k]).norm() < 1e-7, "param {k}: {dp} vs {}", d.dp_dphi[k]);
                assert!((dw - d.dw_dphi[k]).norm() < 1e-7, "param {k} rot");
            }
            for j in 0..chain.num_joints {
                let (mut a, mut b) = (q.clone(), q.clone());
                a[j] += h;
                b[j] -= h;
                let (ta, tb) = (chain.tool_frame(&phi, &a, 0), chain.tool_frame(&phi, &b, 0));
                let dp = (ta.translation.vector - tb.translation.vector) / (2.0 * h);
                let dw = rot_delta(&ta, &tb) / (2.0 * h);
                assert!((dp - d.dp_dq[j]).norm() < 1e-7, "joint {j}");
                assert!((dw - d.dw_dq[j]).norm() < 1e-7, "joint {j} rot");
            }
            assert!((d.frame.to_homogeneous() - chain.tool_frame(&phi, &q, 0).to_homogeneous()).norm() < 1e-12);
            // The workspace (constant elements folded) gives the same frame and derivatives.
            let ws = chain.workspace(&phi);
            let mut d2 = FrameDerivatives::for_model(&chain);
            ws.derivatives(&q, 0, &mut d2);
            assert!((ws.frame(&q, 0).to_homogeneous() - d.frame.to_homogeneous()).norm() < 1e-12);
            for k in 0..chain.num_params {
                assert!((d2.dp_dphi[k] - d.dp_dphi[k]).norm() < 1e-12 && (d2.dw_dphi[k] - d.dw_dphi[k]).norm() < 1e-12);
            }
            for j in 0..chain.num_joints {
                assert!((d2.dp_dq[j] - d.dp_dq[j]).norm() < 1e-12 && (d2.dw_dq[j] - d.dw_dq[j]).norm() < 1e-12);
            }
        }
    }
}
