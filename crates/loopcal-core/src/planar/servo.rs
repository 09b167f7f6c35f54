//! Servo discretisation and pulse rounding of a trajectory (seed 002, sections 5.1-5.2).
//!
//! The desired path p(t), t in [0, T], is commanded at the nodes t_n = n dT through the
//! joint angles theta(t_n) of the nominal inverse kinematics; between nodes the servos move
//! every joint linearly (equation 15), so the arm follows f(theta_s(t)) instead of p(t) and
//! misses it by e(t) = |f(theta_s(t)) - f(theta(t))| (equation 16, f the arm's forward
//! kinematics). Each joint receives an integer number of pulses per interval: the
//! theoretical count CD_L(n) = (theta(t_n) - theta(t_{n-1})) / Res (equation 18) is
//! rounded, CD_S(n) = round(CD_L(n)) (equation 19). Rounding each interval on its own (the
//! paper's case, [`Rounding::PerInterval`]) lets the remainders add up along the path;
//! carrying the remainder over ([`Rounding::CarriedOver`]: round the cumulative count and
//! send the difference) keeps every node within half a pulse of its angle.
//!
//! Resolution (rad of joint per pulse): Res = 2 pi G / (2^b N), with G the electronic gear
//! ratio read as encoder counts per command pulse, b the encoder's bits and N the reduction
//! ratio. The paper's 24-bit encoder, G = 20,000 and N = 30 give Res = 2.50e-4 rad (75 um
//! at 0.3 m), the reading under which its rounding error (0.06 -> 0.2 mm, Table V) is
//! reproduced in size; the paper does not spell the formula out.

use std::f64::consts::PI;

use rayon::prelude::*;

use super::arm::{wrap, Arm, Elbow};
use crate::error::{Error, Location, Result};

/// A joint drive: angle per command pulse.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Servo {
    /// Joint angle per pulse, Res (rad).
    pub resolution: f64,
}

impl Servo {
    /// Res = 2 pi G / (2^bits N) (see the module documentation).
    pub fn from_drive(encoder_bits: u32, gear_ratio: f64, reduction: f64) -> Self {
        Servo {
            resolution: 2.0 * PI * gear_ratio / (2f64.powi(encoder_bits as i32) * reduction),
        }
    }

    /// The paper's drive (section 5.2): 24-bit encoder, electronic gear ratio 20,000,
    /// reduction ratio 30.
    pub fn paper() -> Self {
        Servo::from_drive(24, 20_000.0, 30.0)
    }
}

/// How the pulse counts are rounded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rounding {
    /// No rounding (fractional pulses): the discretisation error alone.
    None,
    /// Each interval's count rounded on its own (equation 19, the paper).
    PerInterval,
    /// The cumulative count rounded, the remainder carried to the next interval.
    CarriedOver,
}

/// Equations 18-19 for one joint: the pulses sent in each interval for the node angles
/// `nodes` (the first is the start), and the angles they realise at the nodes.
pub fn pulses(nodes: &[f64], servo: &Servo, rounding: Rounding) -> (Vec<f64>, Vec<f64>) {
    let res = servo.resolution;
    let Some(&start) = nodes.first() else {
        return (Vec::new(), Vec::new());
    };
    let mut sent = Vec::with_capacity(nodes.len().saturating_sub(1));
    let mut realised = vec![start];
    let mut total = 0.0;
    for w in nodes.windows(2) {
        let ideal = (w[1] - w[0]) / res; // CD_L (equation 18)
        let count = match rounding {
            Rounding::None => ideal,
            Rounding::PerInterval => ideal.round(), // CD_S (equation 19)
            Rounding::CarriedOver => ((w[1] - start) / res).round() - total,
        };
        total += count;
        sent.push(count);
        realised.push(start + total * res);
    }
    (sent, realised)
}

/// A circular trajectory traversed at constant speed: centre, radius (m), revolutions per
/// minute, starting at the +x side of the circle, counter-clockwise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Circle {
    /// Centre (m).
    pub centre: [f64; 2],
    /// Radius (m).
    pub radius: f64,
    /// Speed (revolutions per minute).
    pub rpm: f64,
}

impl Circle {
    /// The paper's example of section 5.2: centre (0.3, 0) m, radius 0.2 m, 6 rpm.
    pub fn paper() -> Self {
        Circle {
            centre: [0.3, 0.0],
            radius: 0.2,
            rpm: 6.0,
        }
    }
    /// Time of one revolution (s).
    pub fn period(&self) -> f64 {
        60.0 / self.rpm
    }
    /// The point at time t.
    pub fn at(&self, t: f64) -> [f64; 2] {
        let a = 2.0 * PI * t / self.period();
        [self.centre[0] + self.radius * a.cos(), self.centre[1] + self.radius * a.sin()]
    }
}

/// Joint angles along `path` at ascending `times`, by the inverse kinematics of `arm` on
/// `elbow` (theta3 = 0), unwrapped so that each angle moves continuously.
pub fn joint_path(arm: &Arm, path: &dyn Fn(f64) -> [f64; 2], times: &[f64], elbow: Elbow) -> Result<Vec<[f64; 3]>> {
    let mut out: Vec<[f64; 3]> = Vec::with_capacity(times.len());
    for (k, &t) in times.iter().enumerate() {
        let q = arm.ik(path(t), elbow, 0.0).map_err(|e| match e {
            Error::Input { message, .. } => Error::input(Location::default().field("trajectory"), format!("at t = {t} s: {message}")),
            other => other,
        })?;
        let q = match out.last() {
            Some(p) if k > 0 => [0, 1, 2].map(|i| p[i] + wrap(q[i] - p[i])),
            _ => q,
        };
        out.push(q);
    }
    Ok(out)
}

/// Statistics of the trajectory error e(t) (m) over the evaluation samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorStats {
    /// Mean (m).
    pub mean: f64,
    /// Standard deviation (m).
    pub std: f64,
    /// Largest (m).
    pub max: f64,
}

/// Mean, standard deviation (n - 1) and maximum of `v`.
pub fn stats(v: &[f64]) -> ErrorStats {
    let n = v.len().max(1) as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    ErrorStats {
        mean,
        std: var.sqrt(),
        max: v.iter().cloned().fold(0.0, f64::max),
    }
}

/// Equations 15-16 with the pulses of 18-19: the trajectory error e(t) of one revolution of
/// `circle` commanded at `intervals` nodes (dT = period / intervals) to the arm `arm`
/// (whose inverse kinematics computes the commands and whose forward kinematics is f),
/// evaluated at `samples` evenly spaced times of the revolution (the end included).
pub fn trajectory_error(
    arm: &Arm,
    circle: &Circle,
    intervals: usize,
    samples: usize,
    servo: &Servo,
    rounding: Rounding,
) -> Result<Vec<f64>> {
    let exact = Exact::new(arm, circle, samples)?;
    let nodes = exact.nodes(intervals)?;
    Ok(exact.errors(&nodes, servo, rounding))
}

/// The exact joint path of one revolution at the evaluation samples.
struct Exact<'a> {
    arm: &'a Arm,
    circle: &'a Circle,
    times: Vec<f64>,
    angles: Vec<[f64; 3]>,
}

impl<'a> Exact<'a> {
    fn new(arm: &'a Arm, circle: &'a Circle, samples: usize) -> Result<Self> {
        if samples < 2 {
            return Err(Error::input(Location::default().field("samples"), "at least two samples"));
        }
        let period = circle.period();
        let times: Vec<f64> = (0..samples).map(|k| period * k as f64 / (samples - 1) as f64).collect();
        let angles = joint_path(arm, &|t| circle.at(t), &times, Elbow::Positive)?;
        Ok(Exact {
            arm,
            circle,
            times,
            angles,
        })
    }

    /// The commanded node angles for `intervals` intervals.
    fn nodes(&self, intervals: usize) -> Result<Vec<[f64; 3]>> {
        if intervals == 0 {
            return Err(Error::input(Location::default().field("intervals"), "at least one interval"));
        }
        let dt = self.circle.period() / intervals as f64;
        let node_times: Vec<f64> = (0..=intervals).map(|n| n as f64 * dt).collect();
        joint_path(self.arm, &|t| self.circle.at(t), &node_times, Elbow::Positive)
    }

    /// e(t) at the samples for the node angles `nodes` sent with `rounding`.
    fn errors(&self, nodes: &[[f64; 3]], servo: &Servo, rounding: Rounding) -> Vec<f64> {
        let intervals = nodes.len() - 1;
        let dt = self.circle.period() / intervals as f64;
        // Realised node angles, joint by joint.
        let mut realised = vec![[0.0; 3]; nodes.len()];
        for j in 0..3 {
            let column: Vec<f64> = nodes.iter().map(|q| q[j]).collect();
            let (_, r) = pulses(&column, servo, rounding);
            for (n, v) in r.into_iter().enumerate() {
                realised[n][j] = v;
            }
        }
        self.times
            .iter()
            .zip(&self.angles)
            .map(|(&t, q)| {
                let n = ((t / dt).floor() as usize).min(intervals - 1);
                let s = (t - n as f64 * dt) / dt; // equation 15
                let qs = [0, 1, 2].map(|i| realised[n][i] + s * (realised[n + 1][i] - realised[n][i]));
                let (a, b) = (self.arm.position(qs), self.arm.position(*q));
                (a[0] - b[0]).hypot(a[1] - b[1]) // equation 16
            })
            .collect()
    }
}

/// One row of the dT sweep (Figure 20): dT and the mean trajectory error without rounding,
/// with per-interval rounding and with the rounding carried over.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SweepRow {
    /// dT (s).
    pub dt: f64,
    /// Mean error without rounding (m).
    pub exact: f64,
    /// Mean error with each interval rounded (m).
    pub rounded: f64,
    /// Mean error with the rounding carried over (m).
    pub carried: f64,
}

/// The sweep of dT = period / n for every n in `intervals` (the paper: dT from 0.01 to 1 s),
/// in parallel.
pub fn sweep(arm: &Arm, circle: &Circle, intervals: &[usize], samples: usize, servo: &Servo) -> Result<Vec<SweepRow>> {
    let exact = Exact::new(arm, circle, samples)?;
    intervals
        .par_iter()
        .map(|&n| {
            let nodes = exact.nodes(n)?;
            let mean = |r| stats(&exact.errors(&nodes, servo, r)).mean;
            Ok(SweepRow {
                dt: circle.period() / n as f64,
                exact: mean(Rounding::None),
                rounded: mean(Rounding::PerInterval),
                carried: mean(Rounding::CarriedOver),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_resolution() {
        let s = Servo::paper();
        assert!((s.resolution - 2.0 * PI * 20_000.0 / (16_777_216.0 * 30.0)).abs() < 1e-18);
    }

    #[test]
    fn rounding_bounds() {
        let servo = Servo { resolution: 1e-3 };
        // A smooth joint path of 2000 nodes whose increments have fractional parts.
        let nodes: Vec<f64> = (0..2000).map(|k| 0.3 * (k as f64 * 0.0123).sin() + 1e-4 * k as f64).collect();
        let (ideal, _) = pulses(&nodes, &servo, Rounding::None);
        let (per, real_per) = pulses(&nodes, &servo, Rounding::PerInterval);
        let (_, real_car) = pulses(&nodes, &servo, Rounding::CarriedOver);
        assert!(per.iter().zip(&ideal).all(|(a, b)| (a - b).abs() <= 0.5 + 1e-9));
        assert!(per.iter().all(|c| c.fract() == 0.0));
        let drift = |r: &[f64]| {
            r.iter()
                .zip(&nodes)
                .map(|(a, b)| (a - b).abs() / servo.resolution)
                .fold(0.0, f64::max)
        };
        assert!(drift(&real_car) <= 0.5 + 1e-6, "carried drift {}", drift(&real_car));
        // Without carry-over the remainders add up beyond a pulse on this path.
        assert!(drift(&real_per) > 1.0, "per-interval drift {}", drift(&real_per));
    }

    #[test]
    fn base_centred_circle_has_no_interpolation_error() {
        // Centred on the base, both absolute angles turn at a constant rate: equation 15's
        // linear interpolation is exact.
        let arm = Arm::nominal([0.3, 0.3, 0.0]);
        let c = Circle {
            centre: [0.0, 0.0],
            radius: 0.4,
            rpm: 6.0,
        };
        let e = trajectory_error(&arm, &c, 20, 2001, &Servo::paper(), Rounding::None).unwrap();
        assert!(stats(&e).max < 1e-12, "{}", stats(&e).max);
    }

    #[test]
    fn interpolation_error_scales_as_dt_squared() {
        let arm = Arm::nominal([0.3, 0.3, 0.0]);
        let c = Circle::paper();
        let servo = Servo::paper();
        let e1 = stats(&trajectory_error(&arm, &c, 100, 20_001, &servo, Rounding::None).unwrap()).mean;
        let e2 = stats(&trajectory_error(&arm, &c, 200, 20_001, &servo, Rounding::None).unwrap()).mean;
        assert!((e1 / e2 - 4.0).abs() < 0.1, "{e1} / {e2} = {}", e1 / e2);
        // Rounding adds error; carrying it over removes most of the drift.
        let r = stats(&trajectory_error(&arm, &c, 100, 20_001, &servo, Rounding::PerInterval).unwrap()).mean;
        // The sweep gives the same figures.
        let row = sweep(&arm, &c, &[100], 20_001, &servo).unwrap()[0];
        assert_eq!((row.exact, row.rounded), (e1, r));
        let k = stats(&trajectory_error(&arm, &c, 100, 20_001, &servo, Rounding::CarriedOver).unwrap()).mean;
        assert!(r > e1 && k < r, "{e1} {r} {k}");
    }
}
