//! Identification of the six error sources of [`super::Arm`] from measured end points by
//! [`crate::lm`] (seed 002, section 4: the paper uses an ant colony on the sum of
//! distances, equation 11; this is the least-squares counterpart).
//!
//! With the nominal l3 = 0, dth3 has no first-order effect at dl3 = 0 (the column
//! d/d dth3 = (l3 + dl3)(cos a3, -sin a3) vanishes), so a Gauss–Newton method started at
//! zero never moves it. The reflector link is therefore estimated as a 2-vector
//! (u, v) = (l3 + dl3)(sin dth3, cos dth3) in the third link's frame, which enters the end
//! point linearly, (x, y) += (u cos th3 + v sin th3, -u sin th3 + v cos th3), and dl3, dth3
//! are reported from it: l3 + dl3 = |(u, v)| and dth3 = atan2(u, v) (dl3 + l3 >= 0; for a
//! zero-length offset dth3 is 0, undefined).

use nalgebra::{DMatrix, DVector};

use super::arm::Arm;
use crate::error::{Error, Location, Result, Source};
use crate::lm::{levenberg_marquardt, LeastSquares, LmOptions};

/// One calibration pose: the commanded angles and the measured end point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Commanded theta1, theta2, theta3 (rad).
    pub theta: [f64; 3],
    /// Measured (x, y) (m).
    pub measured: [f64; 2],
}

/// The least-squares problem in x = (dl1, dl2, dth1, dth2, u, v).
struct Problem<'a> {
    lengths: [f64; 3],
    poses: &'a [Pose],
}

impl Problem<'_> {
    fn predict(&self, x: &DVector<f64>, th: [f64; 3]) -> [f64; 2] {
        let (l1, l2) = (self.lengths[0] + x[0], self.lengths[1] + x[1]);
        let (a1, a2) = (th[0] + x[2], th[1] + x[3]);
        let (s3, c3) = th[2].sin_cos();
        [
            l1 * a1.sin() + l2 * a2.sin() + x[4] * c3 + x[5] * s3,
            l1 * a1.cos() + l2 * a2.cos() - x[4] * s3 + x[5] * c3,
        ]
    }
}

impl LeastSquares for Problem<'_> {
    fn num_residuals(&self) -> usize {
        2 * self.poses.len()
    }
    fn num_params(&self) -> usize {
        6
    }
    fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) -> bool {
        for (i, p) in self.poses.iter().enumerate() {
            let q = self.predict(x, p.theta);
            r[2 * i] = q[0] - p.measured[0];
            r[2 * i + 1] = q[1] - p.measured[1];
        }
        r.iter().all(|v| v.is_finite())
    }
    fn jacobian(&self, x: &DVector<f64>, j: &mut DMatrix<f64>) {
        let (l1, l2) = (self.lengths[0] + x[0], self.lengths[1] + x[1]);
        for (i, p) in self.poses.iter().enumerate() {
            let (a1, a2) = (p.theta[0] + x[2], p.theta[1] + x[3]);
            let (s3, c3) = p.theta[2].sin_cos();
            let rows = [
                [a1.sin(), a2.sin(), l1 * a1.cos(), l2 * a2.cos(), c3, s3],
                [a1.cos(), a2.cos(), -l1 * a1.sin(), -l2 * a2.sin(), -s3, c3],
            ];
            for (k, row) in rows.iter().enumerate() {
                for (c, v) in row.iter().enumerate() {
                    j[(2 * i + k, c)] = *v;
                }
            }
        }
    }
}

/// What [`identify_lm`] found.
#[derive(Debug, Clone)]
pub struct Identified {
    /// dl1, dl2, dl3, dth1, dth2, dth3 ([`super::ERROR_NAMES`] order).
    pub errors: [f64; 6],
    /// The reflector offset (u, v) (m) in the third link's frame.
    pub reflector: [f64; 2],
    /// Sum of squared position errors at the estimate (m^2).
    pub cost: f64,
    /// Jacobian evaluations.
    pub iterations: usize,
}

/// Identifies the six error sources of the arm with nominal `lengths` from `poses` by
/// Levenberg–Marquardt from zero errors (the reflector as a 2-vector: see the module
/// documentation). Fewer than 3 poses (6 equations), or a non-converged fit, is an error.
pub fn identify_lm(lengths: [f64; 3], poses: &[Pose]) -> Result<Identified> {
    if poses.len() < 3 {
        return Err(Error::unsolvable(
            Location::of(Source::Calibration),
            format!(
                "{} poses give {} equations: the six error sources need at least 3 poses",
                poses.len(),
                2 * poses.len()
            ),
        ));
    }
    let problem = Problem { lengths, poses };
    let x0 = DVector::from_column_slice(&[0.0, 0.0, 0.0, 0.0, 0.0, lengths[2]]);
    let rep = levenberg_marquardt(&problem, &x0, &LmOptions::default());
    if !rep.converged() {
        return Err(Error::unsolvable(
            Location::of(Source::Calibration),
            format!("Levenberg–Marquardt did not converge: {}", rep.termination.describe()),
        ));
    }
    let x = &rep.x;
    let (u, v) = (x[4], x[5]);
    let l3 = u.hypot(v);
    let dth3 = if l3 > 0.0 { u.atan2(v) } else { 0.0 };
    Ok(Identified {
        errors: [x[0], x[1], l3 - lengths[2], x[2], x[3], dth3],
        reflector: [u, v],
        cost: rep.cost,
        iterations: rep.iterations,
    })
}

/// The paper's objective (equation 11): the sum of Euclidean position errors (m) of the
/// arm with `errors` over `poses`.
pub fn sum_of_distances(lengths: [f64; 3], errors: [f64; 6], poses: &[Pose]) -> f64 {
    let arm = Arm::with_errors(lengths, errors);
    poses
        .iter()
        .map(|p| {
            let q = arm.position(p.theta);
            (q[0] - p.measured[0]).hypot(q[1] - p.measured[1])
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    #[allow(clippy::needless_range_loop)]
    fn recovers_the_six_sources_from_exact_data() {
        let lengths = [0.3, 0.3, 0.0];
        let truth = [1.0e-3, -0.8e-3, 0.6e-3, 0.008, -0.012, 0.015];
        let arm = Arm::with_errors(lengths, truth);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let poses: Vec<Pose> = (0..40)
            .map(|_| {
                let th = [
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-3.0..3.0),
                ];
                Pose {
                    theta: th,
                    measured: arm.position(th),
                }
            })
            .collect();
        let id = identify_lm(lengths, &poses).unwrap();
        for i in 0..6 {
            assert!((id.errors[i] - truth[i]).abs() < 1e-10, "{i}: {} vs {}", id.errors[i], truth[i]);
        }
        assert!(sum_of_distances(lengths, id.errors, &poses) < 1e-9);
        assert!(sum_of_distances(lengths, [0.0; 6], &poses) > 1e-2);
    }

    #[test]
    fn too_few_poses_is_an_error() {
        let p = Pose {
            theta: [0.0; 3],
            measured: [0.0, 0.6],
        };
        let e = identify_lm([0.3, 0.3, 0.0], &[p, p]).unwrap_err().to_string();
        assert!(e.contains("at least 3 poses"), "{e}");
    }
}
