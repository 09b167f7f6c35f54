//! The arm of seed 002, section 3.1, equations 1-4: three links in the x-y plane whose
//! angles theta1..theta3 are absolute, measured from the y axis, so that a link of length l
//! at angle a contributes l (sin a, cos a). Nominal lengths l1, l2, l3 (l3 = 0: the third
//! link carries the tracker's reflector); six error sources dl1..dl3 (m) and dth1..dth3
//! (rad), in [`ERROR_NAMES`] order. The erroneous (true or calibrated) end point is
//! equation 2 with l3 + dl3 in place of dl3 (identical for l3 = 0):
//!
//! ```text
//! x = (l1 + dl1) sin(th1 + dth1) + (l2 + dl2) sin(th2 + dth2) + (l3 + dl3) sin(th3 + dth3)
//! y = (l1 + dl1) cos(th1 + dth1) + (l2 + dl2) cos(th2 + dth2) + (l3 + dl3) cos(th3 + dth3)
//! ```

use std::f64::consts::PI;

use crate::error::{Error, Location, Result};

/// Names of the six error sources, in the order of every `[f64; 6]` of this module.
pub const ERROR_NAMES: [&str; 6] = ["dl1", "dl2", "dl3", "dth1", "dth2", "dth3"];

/// Relative slack on the reachable annulus (a target on its edge within rounding is reached).
const EDGE: f64 = 1e-12;

/// Which of the two inverse kinematics solutions: the sign of the elbow angle
/// theta2 - theta1 (after the joint errors), in (0, pi] for `Positive`, (-pi, 0] for
/// `Negative`. On the annulus' edges the two coincide.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Elbow {
    /// theta2 + dth2 - (theta1 + dth1) in [0, pi].
    Positive,
    /// theta2 + dth2 - (theta1 + dth1) in [-pi, 0].
    Negative,
}

/// The planar arm of equations 1-4: nominal lengths and six error sources (zero for the
/// nominal arm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arm {
    /// Nominal l1, l2, l3 (m).
    pub lengths: [f64; 3],
    /// dl1, dl2, dl3 (m), dth1, dth2, dth3 (rad).
    pub errors: [f64; 6],
}

/// (sin a, cos a): the unit vector of a link at absolute angle a from the y axis.
fn dir(a: f64) -> [f64; 2] {
    [a.sin(), a.cos()]
}

impl Arm {
    /// The nominal arm (equation 1).
    pub fn nominal(lengths: [f64; 3]) -> Self {
        Arm { lengths, errors: [0.0; 6] }
    }

    /// The arm with error sources (equation 2).
    pub fn with_errors(lengths: [f64; 3], errors: [f64; 6]) -> Self {
        Arm { lengths, errors }
    }

    /// Actual link lengths l_i + dl_i.
    pub fn actual_lengths(&self) -> [f64; 3] {
        [0, 1, 2].map(|i| self.lengths[i] + self.errors[i])
    }

    /// Actual absolute link angles theta_i + dth_i.
    fn angles(&self, th: [f64; 3]) -> [f64; 3] {
        [0, 1, 2].map(|i| th[i] + self.errors[3 + i])
    }

    /// End point (x, y) at the commanded angles (equation 2; equation 1 for the nominal arm).
    pub fn position(&self, th: [f64; 3]) -> [f64; 2] {
        let l = self.actual_lengths();
        let a = self.angles(th);
        let mut p = [0.0; 2];
        for i in 0..3 {
            let d = dir(a[i]);
            p[0] += l[i] * d[0];
            p[1] += l[i] * d[1];
        }
        p
    }

    /// Position error against the nominal arm at the same angles (equation 3).
    pub fn error(&self, th: [f64; 3]) -> [f64; 2] {
        let p = self.position(th);
        let q = Arm::nominal(self.lengths).position(th);
        [p[0] - q[0], p[1] - q[1]]
    }

    /// d(x, y)/d(theta1, theta2, theta3): row k holds the derivatives of coordinate k.
    pub fn angle_jacobian(&self, th: [f64; 3]) -> [[f64; 3]; 2] {
        let l = self.actual_lengths();
        let a = self.angles(th);
        let mut j = [[0.0; 3]; 2];
        for i in 0..3 {
            j[0][i] = l[i] * a[i].cos();
            j[1][i] = -l[i] * a[i].sin();
        }
        j
    }

    /// d(x, y)/d(dl1, dl2, dl3, dth1, dth2, dth3) at the arm's errors (the linearisation of
    /// equation 4): d/d dl_i = (sin a_i, cos a_i), d/d dth_i = L_i (cos a_i, -sin a_i).
    pub fn error_jacobian(&self, th: [f64; 3]) -> [[f64; 6]; 2] {
        let l = self.actual_lengths();
        let a = self.angles(th);
        let mut j = [[0.0; 6]; 2];
        for i in 0..3 {
            j[0][i] = a[i].sin();
            j[1][i] = a[i].cos();
            j[0][3 + i] = l[i] * a[i].cos();
            j[1][3 + i] = -l[i] * a[i].sin();
        }
        j
    }

    /// Smallest and largest distance from the base the two first links reach.
    pub fn annulus(&self) -> (f64, f64) {
        let l = self.actual_lengths();
        ((l[0] - l[1]).abs(), l[0] + l[1])
    }

    /// Inverse kinematics: the commanded angles (theta1, theta2) that put the end point on
    /// `target` with the third link at the given absolute angle `theta3`, on the chosen
    /// `elbow`. A target outside the reachable annulus is an error naming the target.
    /// Angles are returned in (-pi, pi].
    pub fn ik(&self, target: [f64; 2], elbow: Elbow, theta3: f64) -> Result<[f64; 3]> {
        let l = self.actual_lengths();
        let a3 = theta3 + self.errors[5];
        let d3 = dir(a3);
        let p = [target[0] - l[2] * d3[0], target[1] - l[2] * d3[1]];
        let r = p[0].hypot(p[1]);
        let (lo, hi) = self.annulus();
        let slack = EDGE * (l[0] + l[1]).max(1.0);
        if !r.is_finite() || r > hi + slack || r < lo - slack {
            return Err(Error::input(
                Location::default().field("target"),
                format!(
                    "target ({}, {}) m is outside the reachable annulus {:.6} m <= r <= {:.6} m of the arm (its distance from the base, after the reflector link, is {:.6} m)",
                    target[0], target[1], lo, hi, r
                ),
            ));
        }
        Ok(self.solve(p, r, l, elbow, theta3))
    }

    /// As [`Arm::ik`], but a target outside the annulus is replaced by the nearest point the
    /// arm reaches (on the same ray from the base): what a controller clamping its commands
    /// does at the workspace edge. Returns the angles and whether the target was moved.
    pub fn ik_nearest(&self, target: [f64; 2], elbow: Elbow, theta3: f64) -> ([f64; 3], bool) {
        let l = self.actual_lengths();
        let a3 = theta3 + self.errors[5];
        let d3 = dir(a3);
        let mut p = [target[0] - l[2] * d3[0], target[1] - l[2] * d3[1]];
        let r = p[0].hypot(p[1]);
        let (lo, hi) = self.annulus();
        let clamped = r.clamp(lo, hi);
        let moved = (clamped - r).abs() > EDGE * (l[0] + l[1]).max(1.0);
        if r > 0.0 {
            p = [p[0] * clamped / r, p[1] * clamped / r];
        } else if lo > 0.0 {
            p = [0.0, lo];
        }
        (self.solve(p, clamped, l, elbow, theta3), moved)
    }

    /// The two-link solution for the point `p` at distance r (inside the annulus to
    /// rounding). With l1 (sin a1, cos a1) + l2 (sin a2, cos a2) = p and a2 = a1 + d:
    /// cos d = (r^2 - l1^2 - l2^2) / (2 l1 l2), and a1 = phi - beta with phi the angle of p
    /// from the y axis and beta = atan2(l2 sin d, l1 + l2 cos d).
    fn solve(&self, p: [f64; 2], r: f64, l: [f64; 3], elbow: Elbow, theta3: f64) -> [f64; 3] {
        let c = ((r * r - l[0] * l[0] - l[1] * l[1]) / (2.0 * l[0] * l[1])).clamp(-1.0, 1.0);
        let d = match elbow {
            Elbow::Positive => c.acos(),
            Elbow::Negative => -c.acos(),
        };
        let phi = p[0].atan2(p[1]);
        let beta = (l[1] * d.sin()).atan2(l[0] + l[1] * d.cos());
        let a1 = phi - beta;
        let a2 = a1 + d;
        [wrap(a1 - self.errors[3]), wrap(a2 - self.errors[4]), wrap(theta3)]
    }

    /// The solution of `target` nearest to the previous commanded angles `previous`, by the
    /// rule of seed 002, section 4.3: the least sum of absolute joint increments (1),
    /// ties broken by the least increment of the first joint, then the second (2). The
    /// angles are unwrapped to the turn nearest `previous` (the arm rotates without limit).
    pub fn ik_from(&self, target: [f64; 2], previous: [f64; 3], theta3: f64) -> Result<[f64; 3]> {
        let mut best: Option<([f64; 3], [f64; 3])> = None;
        for elbow in [Elbow::Positive, Elbow::Negative] {
            let q = self.ik(target, elbow, theta3)?;
            let q = [0, 1, 2].map(|i| previous[i] + wrap(q[i] - previous[i]));
            let inc = [0, 1, 2].map(|i| (q[i] - previous[i]).abs());
            let better = match &best {
                None => true,
                Some((_, b)) => {
                    let (s, sb) = (inc.iter().sum::<f64>(), b.iter().sum::<f64>());
                    s < sb - 1e-12 || ((s - sb).abs() <= 1e-12 && (inc[0], inc[1]) < (b[0], b[1]))
                }
            };
            if better {
                best = Some((q, inc));
            }
        }
        Ok(best.map(|b| b.0).unwrap_or(previous))
    }

    /// As [`Arm::ik_from`], but a target the arm cannot reach is replaced by the nearest
    /// point it reaches ([`Arm::ik_nearest`]); returns the angles and whether the target
    /// was moved. This is how the study commands trajectories that touch the workspace edge.
    pub fn ik_from_clamped(&self, target: [f64; 2], previous: [f64; 3], theta3: f64) -> ([f64; 3], bool) {
        if let Ok(q) = self.ik_from(target, previous, theta3) {
            return (q, false);
        }
        let (reach, _) = self.ik_nearest(target, Elbow::Positive, theta3);
        let p = self.position(reach);
        let q = self.ik_from(p, previous, theta3).unwrap_or(reach);
        (q, true)
    }
}

/// An angle wrapped into (-pi, pi].
pub fn wrap(a: f64) -> f64 {
    let w = a.rem_euclid(2.0 * PI);
    if w > PI {
        w - 2.0 * PI
    } else {
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arm() -> Arm {
        Arm::with_errors([0.3, 0.3, 0.0], [1.0e-3, -0.8e-3, 0.5e-3, 0.01, -0.015, 0.02])
    }

    #[test]
    fn nominal_position_is_equation_1() {
        let a = Arm::nominal([0.3, 0.2, 0.0]);
        let p = a.position([0.0, PI / 2.0, 1.0]);
        assert!((p[0] - 0.2).abs() < 1e-15 && (p[1] - 0.3).abs() < 1e-15, "{p:?}");
        // Equation 3 at zero errors is zero; with only dl1 it is dl1 (sin th1, cos th1).
        let e = Arm::with_errors([0.3, 0.2, 0.0], [1e-3, 0.0, 0.0, 0.0, 0.0, 0.0]).error([0.7, 0.1, 0.0]);
        assert!((e[0] - 1e-3 * 0.7f64.sin()).abs() < 1e-15 && (e[1] - 1e-3 * 0.7f64.cos()).abs() < 1e-15);
    }

    #[test]
    #[allow(clippy::needless_range_loop)]
    fn jacobians_match_finite_differences() {
        let a = arm();
        let th = [0.4, 1.9, -0.7];
        let h = 1e-6;
        let ja = a.angle_jacobian(th);
        for i in 0..3 {
            let (mut p, mut m) = (th, th);
            p[i] += h;
            m[i] -= h;
            let (pp, pm) = (a.position(p), a.position(m));
            for k in 0..2 {
                let fd = (pp[k] - pm[k]) / (2.0 * h);
                assert!((fd - ja[k][i]).abs() < 1e-8, "angle {i} coord {k}: {fd} vs {}", ja[k][i]);
            }
        }
        let je = a.error_jacobian(th);
        for i in 0..6 {
            let (mut p, mut m) = (a, a);
            p.errors[i] += h;
            m.errors[i] -= h;
            let (pp, pm) = (p.position(th), m.position(th));
            for k in 0..2 {
                let fd = (pp[k] - pm[k]) / (2.0 * h);
                assert!((fd - je[k][i]).abs() < 1e-8, "error {i} coord {k}: {fd} vs {}", je[k][i]);
            }
        }
        // dth3 has no effect when l3 + dl3 = 0.
        let bare = Arm::with_errors([0.3, 0.3, 0.0], [0.0, 0.0, 0.0, 0.01, 0.0, 0.3]);
        assert_eq!(bare.error_jacobian(th)[0][5], 0.0);
    }

    #[test]
    fn inverse_kinematics_reaches_the_target_on_both_elbows() {
        for a in [
            Arm::nominal([0.3, 0.3, 0.0]),
            arm(),
            Arm::with_errors([0.4, 0.25, 0.05], [0.0, 0.0, 0.0, 0.1, -0.2, 0.05]),
        ] {
            for target in [[0.3, 0.0], [-0.2, 0.35], [0.05, -0.4], [0.5, 0.1]] {
                for elbow in [Elbow::Positive, Elbow::Negative] {
                    let q = a.ik(target, elbow, 0.3).unwrap();
                    let p = a.position(q);
                    assert!((p[0] - target[0]).hypot(p[1] - target[1]) < 1e-12, "{target:?} {elbow:?}: {p:?}");
                    let d = wrap(q[1] + a.errors[4] - q[0] - a.errors[3]);
                    assert!(if elbow == Elbow::Positive { d >= 0.0 } else { d <= 0.0 }, "{d}");
                    assert_eq!(q[2], 0.3);
                }
            }
        }
    }

    #[test]
    fn unreachable_target_is_an_error_naming_it() {
        let a = Arm::nominal([0.3, 0.2, 0.0]);
        for t in [[0.7, 0.0], [0.05, 0.0], [f64::NAN, 0.0]] {
            let e = a.ik(t, Elbow::Positive, 0.0).unwrap_err().to_string();
            assert!(
                e.contains("outside the reachable annulus") && e.contains(&format!("{}", t[0])),
                "{e}"
            );
        }
        // The edges are reached.
        assert!(a.ik([0.5, 0.0], Elbow::Positive, 0.0).is_ok() && a.ik([0.0, -0.1], Elbow::Negative, 0.0).is_ok());
        let (q, moved) = a.ik_nearest([0.8, 0.0], Elbow::Positive, 0.0);
        let p = a.position(q);
        assert!(moved && (p[0] - 0.5).abs() < 1e-9 && p[1].abs() < 1e-9, "{p:?}");
    }

    #[test]
    fn nearest_solution_follows_the_previous_angles() {
        let a = arm();
        let prev = a.ik([0.3, 0.2], Elbow::Negative, 0.0).unwrap();
        let prev = [prev[0] + 2.0 * PI, prev[1] + 2.0 * PI, 0.0];
        let q = a.ik_from([0.31, 0.2], prev, 0.0).unwrap();
        assert!((0..2).all(|i| (q[i] - prev[i]).abs() < 0.1), "{q:?} {prev:?}");
        let p = a.position(q);
        assert!((p[0] - 0.31).hypot(p[1] - 0.2) < 1e-12);
    }
}
