//! A simulated heavy-load arm (the paper's arm is not available): what the study of seed
//! 002 runs on. Seeded; every random draw comes from a `ChaCha8Rng`.
//!
//! The arm executes commanded joint angles as follows:
//! 1. servo rounding: each move from one command to the next is sent as a whole number of
//!    pulses per joint, rounded per move ([`super::servo::Rounding::PerInterval`], the
//!    paper's servo), starting from the reference command where the arm is exactly;
//! 2. a repeatable, configuration-dependent joint-driving error added to each realised
//!    angle (gear transmission error and load-dependent deflection):
//!    d_i(q) = a_i sin(q_i + p_i) + b_i sin(2 q_i + r_i), plus on joint 2 a term
//!    c sin(q_2 - q_1) that follows the elbow's load; amplitudes a_i, b_i, c of a few
//!    1e-4 rad, phases drawn once per arm;
//! 3. the geometric error sources of equation 2 (the true arm: links of about 1 mm,
//!    joints of 0.005-0.02 rad, drawn once per arm);
//! 4. a random run-to-run joint error (normal, per point and joint) and the laser
//!    tracker's noise (normal, per coordinate, for the averaged reading of a point).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::arm::Arm;
use super::servo::Servo;

/// The simulated arm.
#[derive(Debug, Clone, PartialEq)]
pub struct HeavyArm {
    /// The true arm: nominal lengths and the true six error sources.
    pub truth: Arm,
    /// The joint drives (rounding of each move).
    pub servo: Servo,
    /// Per joint, (a, p, b, r) of the driving error a sin(q + p) + b sin(2 q + r).
    pub drive: [[f64; 4]; 3],
    /// Amplitude c of joint 2's load term c sin(q2 - q1) (rad).
    pub elbow_load: f64,
    /// Standard deviation of the random run-to-run joint error (rad).
    pub run_noise: f64,
    /// Standard deviation of the tracker's averaged reading per coordinate (m).
    pub tracker_noise: f64,
}

/// Magnitudes the simulated arm draws its errors from.
pub const LINK_ERROR: (f64, f64) = (0.5e-3, 1.5e-3);
/// Range of the joint offsets' magnitudes (rad).
pub const JOINT_ERROR: (f64, f64) = (0.005, 0.02);

impl HeavyArm {
    /// The arm with nominal `lengths` (the paper's: 0.3, 0.3, 0 m), its errors drawn from
    /// `seed`: |dl_i| uniform in [`LINK_ERROR`], |dth_i| in [`JOINT_ERROR`] with random
    /// signs; driving error amplitudes a_i in 2-5e-4 rad, b_i in 1-2e-4 rad, c 3e-4 rad;
    /// run-to-run joint noise 2e-5 rad, tracker noise 2e-5 m, the paper's servo.
    pub fn new(lengths: [f64; 3], seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let sign = |rng: &mut ChaCha8Rng| if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let mut errors = [0.0; 6];
        for e in errors.iter_mut().take(3) {
            *e = sign(&mut rng) * rng.random_range(LINK_ERROR.0..LINK_ERROR.1);
        }
        for e in errors.iter_mut().skip(3) {
            *e = sign(&mut rng) * rng.random_range(JOINT_ERROR.0..JOINT_ERROR.1);
        }
        // The reflector's offset is a length: keep l3 + dl3 >= 0.
        errors[2] = errors[2].abs().max(-lengths[2]);
        let tau = std::f64::consts::TAU;
        let drive = [0, 1, 2].map(|_| {
            [
                rng.random_range(2e-4..5e-4),
                rng.random_range(0.0..tau),
                rng.random_range(1e-4..2e-4),
                rng.random_range(0.0..tau),
            ]
        });
        HeavyArm {
            truth: Arm::with_errors(lengths, errors),
            servo: Servo::paper(),
            drive,
            elbow_load: 3e-4,
            run_noise: 2e-5,
            tracker_noise: 2e-5,
        }
    }

    /// The repeatable driving error of each joint at realised angles `q`.
    pub fn driving_error(&self, q: [f64; 3]) -> [f64; 3] {
        let mut d = [0, 1, 2].map(|i| {
            let [a, p, b, r] = self.drive[i];
            a * (q[i] + p).sin() + b * (2.0 * q[i] + r).sin()
        });
        d[1] += self.elbow_load * (q[1] - q[0]).sin();
        d
    }

    /// The angles the drives realise for `commands`, moving from `reference` (where the
    /// arm is exactly) with each move rounded to whole pulses.
    pub fn realised(&self, reference: [f64; 3], commands: &[[f64; 3]]) -> Vec<[f64; 3]> {
        let res = self.servo.resolution;
        let (mut cmd, mut at) = (reference, reference);
        commands
            .iter()
            .map(|c| {
                for i in 0..3 {
                    at[i] += ((c[i] - cmd[i]) / res).round() * res;
                }
                cmd = *c;
                at
            })
            .collect()
    }

    /// The true end points (no random error, no tracker noise) for `commands` from
    /// `reference`: servo rounding, driving error and the geometric errors.
    pub fn systematic(&self, reference: [f64; 3], commands: &[[f64; 3]]) -> Vec<[f64; 2]> {
        self.realised(reference, commands)
            .into_iter()
            .map(|q| {
                let d = self.driving_error(q);
                self.truth.position([q[0] + d[0], q[1] + d[1], q[2] + d[2]])
            })
            .collect()
    }

    /// One run: the tracker's readings of the end point for `commands` from `reference`,
    /// with the run's random joint error and the tracker noise drawn from `rng`.
    pub fn run(&self, reference: [f64; 3], commands: &[[f64; 3]], rng: &mut ChaCha8Rng) -> Vec<[f64; 2]> {
        let joint = Normal::new(0.0, self.run_noise).expect("finite sigma");
        let tracker = Normal::new(0.0, self.tracker_noise).expect("finite sigma");
        self.realised(reference, commands)
            .into_iter()
            .map(|q| {
                let d = self.driving_error(q);
                let qa = [0, 1, 2].map(|i| q[i] + d[i] + joint.sample(rng));
                let p = self.truth.position(qa);
                [p[0] + tracker.sample(rng), p[1] + tracker.sample(rng)]
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planar::arm::Elbow;

    #[test]
    fn seeded_and_of_the_papers_magnitude() {
        let a = HeavyArm::new([0.3, 0.3, 0.0], 3);
        assert_eq!(a, HeavyArm::new([0.3, 0.3, 0.0], 3));
        assert_ne!(a.truth, HeavyArm::new([0.3, 0.3, 0.0], 4).truth);
        for i in 0..3 {
            assert!((LINK_ERROR.0..LINK_ERROR.1).contains(&a.truth.errors[i].abs()));
            assert!((JOINT_ERROR.0..JOINT_ERROR.1).contains(&a.truth.errors[3 + i].abs()));
        }
        let mut r1 = ChaCha8Rng::seed_from_u64(9);
        let mut r2 = ChaCha8Rng::seed_from_u64(9);
        let cmds = [[0.1, 1.0, 0.0], [0.2, 1.2, 0.1]];
        assert_eq!(a.run([0.0; 3], &cmds, &mut r1), a.run([0.0; 3], &cmds, &mut r2));
    }

    #[test]
    fn returning_to_the_reference_cancels_the_rounding() {
        let a = HeavyArm::new([0.3, 0.3, 0.0], 1);
        let nominal = Arm::nominal([0.3, 0.3, 0.0]);
        let o = nominal.ik([0.0, 0.1], Elbow::Positive, 0.0).unwrap();
        let p = nominal.ik([0.4, 0.2], Elbow::Positive, 0.0).unwrap();
        let q = nominal.ik([-0.3, 0.1], Elbow::Positive, 0.0).unwrap();
        let r = a.realised(o, &[p, o, q, o]);
        assert_eq!(r[1], o);
        assert_eq!(r[3], o);
        let res = a.servo.resolution;
        assert!((0..3).all(|i| (r[0][i] - p[i]).abs() <= res / 2.0 + 1e-15));
    }
}
