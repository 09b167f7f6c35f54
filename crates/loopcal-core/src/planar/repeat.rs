//! Repeatability and feedforward compensation (seed 002, sections 5.3-5.5).
//!
//! - Equation 20: the correlation coefficient r_XY of two runs' error sequences along the
//!   same trajectory; near 1 when the error is systematic (repeats run to run), near 0 when
//!   it is random.
//! - Equations 21-22: feedforward from earlier runs. With the averaged measured points of
//!   the earlier runs, the model (nominal or calibrated) gives the joint angles
//!   theta_m(i) that would put its end point there (its inverse kinematics, the solution
//!   nearest the command, found by damped Newton steps from the command: at the folded
//!   origin of an arm with l1 = l2 every theta1 reaches the point, and the closed-form
//!   inverse would turn the arm by an arbitrary angle); the joint input error is e(i) = theta_m(i) - theta_c(i) for
//!   the commanded theta_c(i) (the paper writes it with the opposite sign and subtracts).
//!   Its increment e1(i) = e(i) - e(i-1) (equation 21; e(0) = 0 at the start, where the arm
//!   is referenced) corrects each commanded increment, so that the corrected command is
//!   theta'(i) = theta'(i-1) + (theta_c(i) - theta_c(i-1)) - k e1(i) (equation 22 in the
//!   increments the servos receive), i.e. theta'(i) = theta_c(i) - k e(i). k = 0: none,
//!   k = 1: full compensation, k > 1: overcompensation.

use super::arm::Arm;

/// Equation 20: Pearson's correlation of `x` and `y` (None when they differ in length, are
/// shorter than 2 or one of them is constant).
pub fn correlation(x: &[f64], y: &[f64]) -> Option<f64> {
    if x.len() != y.len() || x.len() < 2 {
        return None;
    }
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx).powi(2);
        syy += (b - my).powi(2);
    }
    let r = sxy / (sxx.sqrt() * syy.sqrt());
    r.is_finite().then_some(r)
}

/// The point-by-point mean of several runs' measured points (the runs must have equal
/// lengths; extra points of longer runs are ignored).
pub fn mean_points(runs: &[Vec<[f64; 2]>]) -> Vec<[f64; 2]> {
    let n = runs.iter().map(|r| r.len()).min().unwrap_or(0);
    let k = runs.len().max(1) as f64;
    (0..n)
        .map(|i| {
            let s = runs.iter().fold([0.0, 0.0], |s, r| [s[0] + r[i][0], s[1] + r[i][1]]);
            [s[0] / k, s[1] / k]
        })
        .collect()
}

/// Distance (m) within which the model reaches a measured point.
const REACHED: f64 = 1e-6;

/// The angles theta1, theta2 (theta3 kept) nearest `start` at which `model` puts its end
/// point on `target`: Levenberg steps (J^T J + lambda I) d = J^T r with lambda = 1e-4 m^2
/// per rad^2 (small against the squared singular values of a regular pose, about 0.01-0.3
/// m^2, so the damping only limits the steps near a singular pose), at most 50. Returns
/// the angles and the remaining distance.
fn local_inverse(model: &Arm, target: [f64; 2], start: [f64; 3]) -> ([f64; 3], f64) {
    const LAMBDA: f64 = 1e-4;
    let mut q = start;
    let miss = |q: [f64; 3]| {
        let p = model.position(q);
        [target[0] - p[0], target[1] - p[1]]
    };
    let mut r = miss(q);
    for _ in 0..50 {
        if r[0].hypot(r[1]) < 1e-13 {
            break;
        }
        let j = model.angle_jacobian(q);
        // 2 x 2 normal equations in (theta1, theta2).
        let a = j[0][0] * j[0][0] + j[1][0] * j[1][0] + LAMBDA;
        let b = j[0][0] * j[0][1] + j[1][0] * j[1][1];
        let d = j[0][1] * j[0][1] + j[1][1] * j[1][1] + LAMBDA;
        let g = [j[0][0] * r[0] + j[1][0] * r[1], j[0][1] * r[0] + j[1][1] * r[1]];
        let det = a * d - b * b;
        let step = [(d * g[0] - b * g[1]) / det, (a * g[1] - b * g[0]) / det];
        let next = [q[0] + step[0], q[1] + step[1], q[2]];
        let rn = miss(next);
        if rn[0].hypot(rn[1]) >= r[0].hypot(r[1]) {
            break;
        }
        q = next;
        r = rn;
    }
    (q, r[0].hypot(r[1]))
}

/// Feedforward commands of equations 21-22.
#[derive(Debug, Clone, PartialEq)]
pub struct Feedforward {
    /// Corrected commands theta'(i).
    pub commands: Vec<[f64; 3]>,
    /// The joint input errors e(i) (joints 1 and 2; joint 3 only orients the reflector).
    pub errors: Vec<[f64; 2]>,
    /// Points whose measured position the model does not reach within 1 um (the nearest
    /// point it reaches is used).
    pub unreachable: usize,
}

/// Equations 21-22 for the commands `commands` (computed by `model`'s inverse kinematics),
/// the averaged measured points `measured` of earlier runs and the coefficient `k`.
pub fn feedforward(model: &Arm, commands: &[[f64; 3]], measured: &[[f64; 2]], k: f64) -> Feedforward {
    let mut errors = Vec::with_capacity(commands.len());
    let mut unreachable = 0;
    for (c, m) in commands.iter().zip(measured) {
        let (q, miss) = local_inverse(model, *m, *c);
        if miss > REACHED {
            unreachable += 1;
        }
        errors.push([q[0] - c[0], q[1] - c[1]]);
    }
    let mut out: Vec<[f64; 3]> = Vec::with_capacity(errors.len());
    let (mut prev_e, mut prev_c, mut prev_out) = ([0.0; 2], None::<[f64; 3]>, [0.0; 3]);
    for (c, e) in commands.iter().zip(&errors) {
        let e1 = [e[0] - prev_e[0], e[1] - prev_e[1]]; // equation 21
        let next = match prev_c {
            None => [c[0] - k * e1[0], c[1] - k * e1[1], c[2]],
            Some(p) => [
                prev_out[0] + (c[0] - p[0]) - k * e1[0], // equation 22
                prev_out[1] + (c[1] - p[1]) - k * e1[1],
                c[2],
            ],
        };
        out.push(next);
        prev_e = *e;
        prev_c = Some(*c);
        prev_out = next;
    }
    Feedforward {
        commands: out,
        errors,
        unreachable,
    }
}

#[cfg(test)]
mod tests {
    use super::super::arm::Elbow;
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn correlation_closed_forms() {
        let x = [1.0, 2.0, 3.0, 4.0];
        assert!((correlation(&x, &[2.0, 4.0, 6.0, 8.0]).unwrap() - 1.0).abs() < 1e-15);
        assert!((correlation(&x, &[-1.0, -2.0, -3.0, -4.0]).unwrap() + 1.0).abs() < 1e-15);
        // Orthogonal centred sequences.
        assert!(correlation(&[1.0, -1.0, 1.0, -1.0], &[1.0, 1.0, -1.0, -1.0]).unwrap().abs() < 1e-15);
        assert_eq!(correlation(&x, &[1.0; 4]), None);
        assert_eq!(correlation(&x, &[1.0; 3]), None);
    }

    #[test]
    fn full_feedforward_cancels_a_joint_offset_and_half_halves_it() {
        let model = Arm::nominal([0.3, 0.3, 0.0]);
        // The real arm lags its commands by a constant joint offset.
        let real = Arm::with_errors([0.3, 0.3, 0.0], [0.0, 0.0, 0.0, 0.004, -0.006, 0.0]);
        let targets: Vec<[f64; 2]> = (0..50)
            .map(|i| [0.3 + 0.2 * (i as f64 * 0.12).cos(), 0.2 * (i as f64 * 0.12).sin()])
            .collect();
        let commands: Vec<[f64; 3]> = targets.iter().map(|t| model.ik(*t, Elbow::Positive, 0.0).unwrap()).collect();
        let measured: Vec<[f64; 2]> = commands.iter().map(|c| real.position(*c)).collect();
        let miss = |cmds: &[[f64; 3]]| -> f64 {
            cmds.iter()
                .zip(&targets)
                .map(|(c, t)| {
                    let p = real.position(*c);
                    (p[0] - t[0]).hypot(p[1] - t[1])
                })
                .fold(0.0, f64::max)
        };
        let before = miss(&commands);
        let full = feedforward(&model, &commands, &measured, 1.0);
        assert_eq!(full.unreachable, 0);
        assert!((full.errors[7][0] - 0.004).abs() < 1e-12 && (full.errors[7][1] + 0.006).abs() < 1e-12);
        assert!(miss(&full.commands) < 1e-12, "{}", miss(&full.commands));
        let half = miss(&feedforward(&model, &commands, &measured, 0.5).commands);
        assert!((half / before - 0.5).abs() < 0.01, "{half} {before}");
        let none = feedforward(&model, &commands, &measured, 0.0);
        let same = none
            .commands
            .iter()
            .zip(&commands)
            .all(|(a, b)| (0..3).all(|i| (a[i] - b[i]).abs() < 1e-12));
        assert!(same);
        // The increments of equation 22 add up to theta_c - k e.
        let k = 0.7;
        let ff = feedforward(&model, &commands, &measured, k);
        for (i, c) in ff.commands.iter().enumerate() {
            for j in 0..2 {
                assert!((c[j] - (commands[i][j] - k * ff.errors[i][j])).abs() < 1e-12);
            }
        }
        // Overcompensation: k = 2 misses as much as none.
        let over = miss(&feedforward(&model, &commands, &measured, 2.0).commands);
        assert!((over / before - 1.0).abs() < 0.01);
        // At the folded origin the correction stays of the size of the miss.
        let origin = [0.0, PI, 0.0];
        let at = real.position(origin);
        let ff = feedforward(&model, &[origin], &[at], 1.0);
        assert!(ff.errors[0].iter().all(|e| e.abs() < 0.05), "{:?}", ff.errors);
        let p = real.position(ff.commands[0]);
        assert!(p[0].hypot(p[1]) < at[0].hypot(at[1]), "{p:?} {at:?}");
    }

    #[test]
    fn mean_points_averages() {
        let m = mean_points(&[vec![[1.0, 2.0], [3.0, 4.0]], vec![[3.0, 4.0], [5.0, 6.0]]]);
        assert_eq!(m, vec![[2.0, 3.0], [4.0, 5.0]]);
    }
}
