//! Using a calibrated model: the joint commands that reach target tool positions or poses
//! (inverse kinematics of the model at its calibrated parameters), as RoboDK's "filter
//! program" does for a robot program.
//!
//! Each target is solved by Levenberg–Marquardt ([`crate::lm`]) on the joint values from one
//! or more starts: the residual is the tool point's miss p(q) - p_t (m) and, for a pose
//! target, the rotation error s(R R_t^T) at a lever of [`ORIENTATION_LEVER`] metres, plus
//! rows 1e-6 (q - q_start) that pick the solution branch nearest the start and make
//! redundant arms well posed (they move the tool point by far less than a nanometre). A
//! given seed configuration is the start (the branch the robot program already uses);
//! without one, the middle of the joint limits and [`RANDOM_STARTS`] seeded random
//! configurations are tried and the best solution within the limits is kept.

use nalgebra::{DMatrix, DVector, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::geometry::rotation::rotation_error;
use crate::lm::{levenberg_marquardt, LeastSquares, LmOptions};
use crate::model::planar3::{wrap, Elbow, Planar3, Unreachable};
use crate::model::{FrameDerivatives, Kinematics};

/// Metres per radian of orientation error in a pose target's residual.
pub const ORIENTATION_LEVER: f64 = 0.1;

/// Random starts tried for a target without a seed.
pub const RANDOM_STARTS: usize = 24;

/// Weight of the rows that keep the solution near its start.
const NEAR_START: f64 = 1e-6;

/// A target of the tool.
#[derive(Debug, Clone, PartialEq)]
pub struct Target {
    /// Tool point in the measurement frame (m).
    pub position: Vector3<f64>,
    /// Tool orientation in the measurement frame, for pose targets.
    pub orientation: Option<UnitQuaternion<f64>>,
    /// A start configuration (the robot program's joint values).
    pub seed: Option<Vec<f64>>,
}

/// The joint command for a target.
#[derive(Debug, Clone, PartialEq)]
pub struct Command {
    /// Joint values (rad or m).
    pub q: Vec<f64>,
    /// Remaining miss of the tool point (m).
    pub residual: f64,
    /// Remaining orientation error (rad), for pose targets.
    pub angle: Option<f64>,
    /// Whether every joint value is within its limits.
    pub within_limits: bool,
}

/// The inverse-kinematics problem of one target from one start.
struct Ik<'a> {
    model: &'a dyn Kinematics,
    phi: &'a [f64],
    tool: usize,
    target: &'a Target,
    start: Vec<f64>,
}

impl Ik<'_> {
    fn rows(&self) -> usize {
        if self.target.orientation.is_some() {
            6
        } else {
            3
        }
    }
}

impl LeastSquares for Ik<'_> {
    fn num_residuals(&self) -> usize {
        self.rows() + self.start.len()
    }
    fn num_params(&self) -> usize {
        self.start.len()
    }
    fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) -> bool {
        let q = x.as_slice();
        let f = self.model.tool_frame(self.phi, q, self.tool);
        let e = f.translation.vector - self.target.position;
        r.rows_mut(0, 3).copy_from(&e);
        if let Some(t) = &self.target.orientation {
            let (s, _) = rotation_error(&f.rotation, t);
            r.rows_mut(3, 3).copy_from(&(s * ORIENTATION_LEVER));
        }
        let m = self.rows();
        for (j, (a, b)) in q.iter().zip(&self.start).enumerate() {
            r[m + j] = NEAR_START * (a - b);
        }
        r.iter().all(|v| v.is_finite())
    }
    fn jacobian(&self, x: &DVector<f64>, jac: &mut DMatrix<f64>) {
        let q = x.as_slice();
        let ws = self.model.workspace(self.phi);
        let mut d = FrameDerivatives::for_model(self.model);
        ws.derivatives(q, self.tool, &mut d);
        let n = q.len();
        jac.fill(0.0);
        for j in 0..n {
            for i in 0..3 {
                jac[(i, j)] = d.dp_dq[j][i];
            }
        }
        if let Some(t) = &self.target.orientation {
            let (_, ds) = rotation_error(&d.frame.rotation, t);
            for j in 0..n {
                let c = ds * d.dw_dq[j] * ORIENTATION_LEVER;
                for i in 0..3 {
                    jac[(3 + i, j)] = c[i];
                }
            }
        }
        let m = self.rows();
        for j in 0..n {
            jac[(m + j, j)] = NEAR_START;
        }
    }
}

/// The command for `target` of tool `tool` of `model` at parameters `phi` (module
/// documentation); `seed` draws the random starts.
pub fn command(model: &dyn Kinematics, phi: &[f64], tool: usize, target: &Target, limits: &[(f64, f64)], seed: u64) -> Command {
    let mut starts: Vec<Vec<f64>> = Vec::new();
    match &target.seed {
        Some(q) => starts.push(q.clone()),
        None => {
            starts.push(limits.iter().map(|&(lo, hi)| 0.5 * (lo + hi)).collect());
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            for _ in 0..RANDOM_STARTS {
                starts.push(limits.iter().map(|&(lo, hi)| rng.random_range(lo..hi)).collect());
            }
        }
    }
    command_from(model, phi, tool, target, limits, starts)
}

/// The best command for `target` from each of `starts` in turn (within the limits first,
/// then the smallest miss), stopping at the first exact solution; `target.seed` is not used.
pub fn command_from(
    model: &dyn Kinematics,
    phi: &[f64],
    tool: usize,
    target: &Target,
    limits: &[(f64, f64)],
    starts: Vec<Vec<f64>>,
) -> Command {
    let opts = LmOptions {
        max_iterations: 100,
        ..LmOptions::default()
    };
    let mut best: Option<(f64, Command)> = None;
    for start in starts {
        let ik = Ik {
            model,
            phi,
            tool,
            target,
            start: start.clone(),
        };
        let sol = levenberg_marquardt(&ik, &DVector::from_vec(start), &opts);
        let q: Vec<f64> = sol.x.iter().cloned().collect();
        let f = model.tool_frame(phi, &q, tool);
        let residual = (f.translation.vector - target.position).norm();
        let angle = target.orientation.map(|t| f.rotation.angle_to(&t));
        let within_limits = q.iter().zip(limits).all(|(v, &(lo, hi))| *v >= lo && *v <= hi);
        // Within the limits first, then the smallest miss (orientation at its lever).
        let score = residual + angle.unwrap_or(0.0) * ORIENTATION_LEVER + if within_limits { 0.0 } else { 1e3 };
        let better = best.as_ref().is_none_or(|(s, _)| score < *s);
        if better {
            best = Some((
                score,
                Command {
                    q,
                    residual,
                    angle,
                    within_limits,
                },
            ));
        }
        if within_limits && residual < 1e-12 && angle.is_none_or(|a| a < 1e-12) {
            break;
        }
    }
    best.map(|b| b.1).expect("at least one start")
}

/// The planar arm's command for `target` by its closed-form inverse kinematics
/// ([`Planar3::inverse`], seed 002 section 3) at parameters `phi` (nominal or calibrated):
/// th3 and the elbow from the target's seed configuration when it has one (the branch the
/// robot program uses), else th3 = 0 and [`Elbow::Up`]. A target outside the reachable
/// annulus is refused.
pub fn planar3_command(model: &Planar3, phi: &[f64], target: &Target, limits: &[(f64, f64)]) -> Result<Command, Unreachable> {
    let (theta3, elbow) = match &target.seed {
        Some(q) => {
            let bend = wrap((q[1] + model.offsets[1] + phi[7]) - (q[0] + model.offsets[0] + phi[6]));
            (q[2], if bend >= 0.0 { Elbow::Up } else { Elbow::Down })
        }
        None => (0.0, Elbow::Up),
    };
    let t = [target.position.x, target.position.y];
    let q = model.inverse(phi, t, theta3, elbow)?;
    let p = model.point(phi, &q);
    let residual = ((p[0] - t[0]).powi(2) + (p[1] - t[1]).powi(2) + target.position.z.powi(2)).sqrt();
    let within_limits = q.iter().zip(limits).all(|(v, &(lo, hi))| *v >= lo && *v <= hi);
    Ok(Command {
        q: q.to_vec(),
        residual,
        angle: None,
        within_limits,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::serial::{Convention, DhRow, SerialArm};
    use crate::model::{Frame6, JointType};

    fn puma() -> SerialArm {
        let row = |a: f64, alpha: f64, d: f64| DhRow::new(JointType::Revolute, a, alpha, d, 0.0);
        use std::f64::consts::FRAC_PI_2 as H;
        SerialArm {
            convention: Convention::Dh,
            joints: vec![
                row(0.0, H, 0.672),
                row(0.4318, 0.0, 0.0),
                row(0.0203, -H, 0.15),
                row(0.0, H, 0.4318),
                row(0.0, -H, 0.0),
                row(0.0, 0.0, 0.0),
            ],
            base: Frame6::default(),
            tools: vec![Frame6 {
                xyz: [0.03, -0.02, 0.12],
                rpy: [0.0, 0.0, 0.0],
            }],
            tool_ids: vec![1],
            gains: vec![],
        }
    }

    /// Targets made by the forward kinematics are reached: from a nearby seed on that
    /// branch, and without a seed from the multi-start.
    #[test]
    fn reaches_targets_of_its_own_forward_kinematics() {
        let (chain, layout) = puma().chain();
        let phi = layout.nominal();
        let limits = vec![(-2.5, 2.5); 6];
        let q = vec![0.3, 0.8, -0.6, 0.4, 0.9, -0.2];
        let f = chain.tool_frame(&phi, &q, 0);
        for orientation in [None, Some(f.rotation)] {
            let near = Target {
                position: f.translation.vector,
                orientation,
                seed: Some(q.iter().map(|v| v + 0.05).collect()),
            };
            let c = command(&chain, &phi, 0, &near, &limits, 1);
            assert!(c.residual < 1e-10 && c.within_limits, "{c:?}");
            if orientation.is_some() {
                assert!(c.angle.unwrap() < 1e-10);
                assert!(c.q.iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-6), "the seed's branch: {c:?}");
            }
            let free = Target { seed: None, ..near };
            let c = command(&chain, &phi, 0, &free, &limits, 1);
            assert!(c.residual < 1e-10 && c.within_limits, "{c:?}");
        }
        // Out of reach: the best miss, reported.
        let far = Target {
            position: Vector3::new(5.0, 0.0, 0.0),
            orientation: None,
            seed: None,
        };
        let c = command(&chain, &phi, 0, &far, &limits, 1);
        assert!(c.residual > 3.0, "{c:?}");
    }
}
