//! The campaigns of `loopcal study screw-axis` (seed 003, section 3 and Table 5): one true
//! Sarcos-like arm per run, calibrated by open-loop least squares (an optical tracker on a
//! six-marker frame, 250 poses, 200 samples each), circle point analysis (a magnetic
//! tracker, each joint swept alone, 25 samples per point) and the Jacobian measurement
//! method (joint torques and a wrist force/torque sensor, three configurations), and scored
//! by equation 16 against the truth.

use std::f64::consts::PI;
use std::path::Path;

use loopcal_core::calibrate::{calibrate, Outcome};
use loopcal_core::campaign::Campaign;
use loopcal_core::io::setup::{self, Setup};
use loopcal_core::loops::Noise;
use loopcal_core::model::axes::determined_by_axes;
use loopcal_core::model::serial::{Convention, SerialArm};
use loopcal_core::params::{Group, Quantity};
use loopcal_core::sim::statics::sensor_jacobian;
use loopcal_core::sim::{simulate, SimOptions, Simulated, StaticsLoad};
use loopcal_core::Error;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::sensors::{frame_noise, Sensors, FRAME_MARKERS, FT_FULL_SCALE, JOINT_TORQUE_FULL_SCALE};

/// The arms: name and `[robot]` table.
pub const ARMS: [(&str, &str); 2] = [
    ("Sarcos-like 5-DOF", include_str!("sarcos5.toml")),
    ("Sarcos-like 7-DOF", include_str!("sarcos7.toml")),
];

/// Open loop: poses and samples per pose (section 3.1).
const OPEN_LOOP: (usize, usize) = (250, 200);
/// Circle point analysis: points per joint sweep and samples per point (section 3.2).
const CPA: (usize, usize) = (25, 25);
/// Jacobian measurement: configurations.
const JACOBIAN_CONFIGURATIONS: usize = 3;
/// Applied joint torques as a share of the torque sensors' full scale, and applied
/// wrenches (redundant arms) as a share of the wrist sensor's.
const LOAD_SHARE: (f64, f64) = (0.5, 0.15);
/// Candidate configurations searched for well-conditioned Jacobian measurements, and the
/// length that makes J's linear rows comparable with its angular ones (m, the reach).
const JACOBIAN_CANDIDATES: usize = 400;
const REACH: f64 = 0.5;
/// Validation poses per campaign (noise-free, random in the joint limits).
const VALIDATION_POSES: usize = 50;
/// The truth's departure from the nominal table (std dev of lengths, m, and angles, rad).
const TRUTH_SPREAD: (f64, f64) = (1e-3, 2e-3);

/// A calibration method of the comparison.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    OpenLoop,
    Cpa,
    Jacobian,
}

impl Method {
    /// All, in the paper's table order.
    pub const ALL: [Method; 3] = [Method::OpenLoop, Method::Jacobian, Method::Cpa];

    /// Name in tables.
    pub fn name(self) -> &'static str {
        match self {
            Method::OpenLoop => "open loop",
            Method::Cpa => "CPA",
            Method::Jacobian => "Jacobian",
        }
    }

    /// What it measures with, and how.
    pub fn protocol(self) -> String {
        match self {
            Method::OpenLoop => format!(
                "optical tracker on a 6-marker frame, pose loop, {} poses x {} samples, lm",
                OPEN_LOOP.0, OPEN_LOOP.1
            ),
            Method::Cpa => format!(
                "magnetic tracker (position and orientation), {} points per joint sweep x {} samples, cpa",
                CPA.0, CPA.1
            ),
            Method::Jacobian => format!(
                "joint torque sensors and a wrist force/torque sensor, {JACOBIAN_CONFIGURATIONS} configurations, \u{b1} torques, jacobian"
            ),
        }
    }
}

/// Equation 16's two figures and the validation error of one calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Score {
    /// RMS error of the length parameters against the truth (m).
    pub length: f64,
    /// RMS error of the angle parameters (rad).
    pub angle: f64,
    /// Position RMS on the campaign's noise-free validation poses (m).
    pub validation: f64,
}

/// The setup of `arm` measured as `method` does; `per_sample` states the instrument noise
/// of one sample (for the simulator) rather than the sigma whose average over a pose's
/// samples is that pose's error (for the calibration).
pub fn setup_for(arm: &str, method: Method, sensors: &Sensors, per_sample: bool) -> Result<Setup, Error> {
    // The calibration weighs an averaged pose with the stated per-sample sigma / sqrt(k):
    // state the sigma whose average is the pose's error (accuracy and averaged noise).
    let stated = |accuracy: f64, noise: f64, k: usize| {
        if per_sample {
            noise
        } else {
            (accuracy.powi(2) * k as f64 + noise.powi(2)).sqrt()
        }
    };
    let measurement = match method {
        Method::OpenLoop => {
            let (acc, noise) = sensors.optical;
            let n = frame_noise(&FRAME_MARKERS, stated(acc, noise, OPEN_LOOP.1));
            format!("kind = \"pose\"\nsigma = {:e}\nsigma_angle = {:e}\n", n.sigma, n.sigma_angle)
        }
        Method::Cpa => {
            let (p, a) = sensors.magnetic;
            let (sp, sa) = (stated(p, 0.5 * p, CPA.1), stated(a, 0.5 * a, CPA.1));
            format!("kind = \"pose\"\nsigma = {sp:e}\nsigma_angle = {sa:e}\n[method]\nestimator = \"cpa\"\n")
        }
        Method::Jacobian => format!(
            "kind = \"wrench\"\nsigma_torque = {:e}\nsigma_force = {:e}\nsigma_moment = {:e}\n[method]\nestimator = \"jacobian\"\n",
            sensors.torque * JOINT_TORQUE_FULL_SCALE,
            sensors.ft.1 * FT_FULL_SCALE.0,
            sensors.ft.1 * FT_FULL_SCALE.1
        ),
    };
    let text = format!("{arm}\n[measurement]\ndata = \"unused.csv\"\n{measurement}");
    let mut s = setup::parse(&text, Path::new("study-screw-axis.toml"))?;
    // Joint readings: the converter's counts of noise per sample.
    s.spec.joint_sigma = s.spec.limits.iter().map(|&l| sensors.joint_sigma(l)).collect();
    Ok(s)
}

/// The true values of `arm`'s joint geometry for `seed`: nominal plus seeded normal
/// perturbations ([`TRUTH_SPREAD`]), by parameter name.
pub fn truth_for(arm: &str, seed: u64) -> Result<Vec<(String, f64)>, Error> {
    let s = setup_for(arm, Method::OpenLoop, &Sensors::paper(), true)?;
    let (_, layout) = s.spec.robot.build();
    let nominal = layout.nominal();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Ok(layout
        .params
        .iter()
        .zip(nominal)
        .filter(|(p, _)| matches!(p.group, Group::Joint(_)))
        .map(|(p, v)| {
            let spread = if p.quantity == Quantity::Angle {
                TRUTH_SPREAD.1
            } else {
                TRUTH_SPREAD.0
            };
            let z: f64 = StandardNormal.sample(&mut rng);
            (p.name.clone(), v + spread * z)
        })
        .collect())
}

/// The simulation options of `method` on the arm of `setup`.
fn sim_options(method: Method, sensors: &Sensors, setup: &Setup, truth: &[(String, f64)], seed: u64) -> SimOptions {
    let joints = setup.spec.limits.len();
    let base = SimOptions {
        validation_poses: VALIDATION_POSES,
        seed,
        truth: truth.to_vec(),
        encoder: Some(sensors.encoder),
        perturb_only: Some(Vec::new()),
        ..Default::default()
    };
    match method {
        Method::OpenLoop => SimOptions {
            poses: OPEN_LOOP.0,
            samples: OPEN_LOOP.1,
            accuracy: Some(frame_noise(&FRAME_MARKERS, sensors.optical.0)),
            ..base
        },
        Method::Cpa => SimOptions {
            poses: CPA.0 * joints,
            samples: CPA.1,
            accuracy: Some(Noise {
                sigma: sensors.magnetic.0,
                sigma_angle: sensors.magnetic.1,
            }),
            ..base
        },
        Method::Jacobian => SimOptions {
            poses: JACOBIAN_CONFIGURATIONS * 2 * joints.min(6),
            configurations: Some(jacobian_configurations(setup, seed)),
            statics: StaticsLoad {
                torque: LOAD_SHARE.0 * JOINT_TORQUE_FULL_SCALE,
                force: LOAD_SHARE.1 * FT_FULL_SCALE.0,
                moment: LOAD_SHARE.1 * FT_FULL_SCALE.1,
                full_scale: FT_FULL_SCALE,
                coupling: sensors.ft.0,
            },
            ..base
        },
    }
}

/// The Jacobian measurement's configurations, found by simulation on the nominal arm as the
/// paper did (section 3.3): of [`JACOBIAN_CANDIDATES`] seeded random configurations away
/// from the limits, the [`JACOBIAN_CONFIGURATIONS`] whose sensor Jacobian (linear rows over
/// [`REACH`]) has the smallest condition number, so that the applied torques give
/// well-spread wrenches.
pub fn jacobian_configurations(setup: &Setup, seed: u64) -> Vec<(usize, Vec<f64>)> {
    let (model, layout) = setup.spec.robot.build();
    let phi = layout.nominal();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut scored: Vec<(f64, Vec<f64>)> = (0..JACOBIAN_CANDIDATES)
        .map(|_| {
            let q: Vec<f64> = setup
                .spec
                .limits
                .iter()
                .map(|&(lo, hi)| {
                    let m = 0.5 * (lo + hi);
                    m + 0.6 * (rng.random_range(lo..hi) - m)
                })
                .collect();
            let (mut j, _) = sensor_jacobian(&*model, &phi, &q);
            for r in 0..3 {
                j.row_mut(r).scale_mut(1.0 / REACH);
            }
            let sv = j.singular_values();
            let (hi, lo) = (sv.max(), sv.min());
            (if lo > 0.0 { hi / lo } else { f64::INFINITY }, q)
        })
        .collect();
    scored.sort_by(|a, b| a.0.total_cmp(&b.0));
    scored.into_iter().take(JACOBIAN_CONFIGURATIONS).map(|(_, q)| (0, q)).collect()
}

/// Angle difference wrapped into (-pi, pi].
fn wrapped(d: f64) -> f64 {
    let w = (d + PI).rem_euclid(2.0 * PI) - PI;
    if w <= -PI {
        w + 2.0 * PI
    } else {
        w
    }
}

/// Equation 16 over the parameters the axes determine: RMS of the length and of the angle
/// errors of `values` (by name) against `truth`.
pub fn equation_16(convention: Convention, joints: usize, value: &dyn Fn(&str) -> Option<f64>, truth: &[(String, f64)]) -> (f64, f64) {
    let (mut lengths, mut angles) = (Vec::new(), Vec::new());
    for name in determined_by_axes(convention, joints) {
        let (Some(v), Some((_, t))) = (value(&name), truth.iter().find(|(n, _)| *n == name)) else {
            continue;
        };
        if name.starts_with("alpha") || name.starts_with("theta") {
            angles.push(wrapped(v - t));
        } else {
            lengths.push(v - t);
        }
    }
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt();
    (rms(&lengths), rms(&angles))
}

/// The convention and joint count of a setup's serial arm.
fn arm_shape(s: &Setup) -> (Convention, usize) {
    let conv = s
        .spec
        .robot
        .as_any()
        .downcast_ref::<SerialArm>()
        .map_or(Convention::Dh, |a| a.convention);
    (conv, s.spec.limits.len())
}

/// One campaign of `method` on the true arm `truth`, calibrated and scored.
pub fn run(arm: &str, method: Method, sensors: &Sensors, truth: &[(String, f64)], seed: u64) -> Result<Score, Error> {
    let sim_setup = setup_for(arm, method, sensors, true)?;
    let cal_setup = setup_for(arm, method, sensors, false)?;
    let (convention, joints) = arm_shape(&cal_setup);
    let sim: Simulated = simulate(&sim_setup.spec, &sim_options(method, sensors, &sim_setup, truth, seed));
    let o: Outcome = calibrate(&cal_setup.spec, &Campaign::of(sim.calibration), Some(&Campaign::of(sim.validation)))?;
    let value = |name: &str| o.layout.index_of(name).map(|k| o.estimate[k]);
    let (length, angle) = equation_16(convention, joints, &value, truth);
    Ok(Score {
        length,
        angle,
        validation: o.validation.as_ref().map_or(f64::NAN, |v| v.1.rms),
    })
}

/// Equation 16 for the nominal table itself (how far the truth is from the drawing).
pub fn nominal_score(arm: &str, truth: &[(String, f64)]) -> Result<(f64, f64), Error> {
    let s = setup_for(arm, Method::OpenLoop, &Sensors::paper(), true)?;
    let (convention, joints) = arm_shape(&s);
    let (_, layout) = s.spec.robot.build();
    let nominal = layout.nominal();
    let value = |name: &str| layout.index_of(name).map(|k| nominal[k]);
    Ok(equation_16(convention, joints, &value, truth))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Equation 16 by hand: lengths off by 3 and 4 mm give sqrt(12.5) mm; angle errors
    /// wrap (2 pi - 0.01 is 0.01 off).
    #[test]
    fn equation_16_is_the_rms_over_determined_parameters() {
        let truth: Vec<(String, f64)> = [("a1", 0.0), ("a2", 0.0), ("alpha1", 0.0), ("d2", 0.0), ("theta2", 0.0)]
            .iter()
            .map(|(n, v)| (n.to_string(), *v))
            .collect();
        let value = |name: &str| match name {
            "a1" => Some(0.003),
            "d2" => Some(0.004),
            "theta2" => Some(2.0 * PI - 0.01),
            "alpha1" => Some(0.0),
            _ => Some(0.0),
        };
        // DH, 3 joints: a1, alpha1, a2, alpha2, d2, theta2 determined; alpha2 has no truth.
        let (l, a) = equation_16(Convention::Dh, 3, &value, &truth);
        assert!((l - (25e-6f64 / 3.0).sqrt()).abs() < 1e-12, "{l}");
        assert!((a - (1e-4f64 / 2.0).sqrt()).abs() < 1e-12, "{a}");
    }

    /// Noise-free campaigns with the paper's protocol: every method recovers the shared
    /// true 5-DOF and 7-DOF arms (equation 16 below 1e-7), so what the study reports is the
    /// sensors' and the methods' error, not the set-up's.
    #[test]
    fn noise_free_campaigns_recover_the_shared_truth() {
        for (name, arm) in ARMS {
            recovers(name, arm);
        }
    }

    fn recovers(name: &str, arm: &str) {
        let truth = truth_for(arm, 3).unwrap();
        let exact = Sensors {
            label: "exact",
            optical: (0.0, 1e-9),
            magnetic: (1e-9, 1e-9),
            ft: (0.0, 1e-9),
            torque: 1e-9,
            encoder: loopcal_core::sim::Encoder { bits: 40, linearity: 0.0 },
            encoder_noise_counts: 0.0,
        };
        for method in Method::ALL {
            let s = run(arm, method, &exact, &truth, 11).unwrap();
            assert!(s.length < 1e-7 && s.angle < 1e-7, "{name} {}: {s:?}", method.name());
            assert!(s.validation < 1e-7, "{name} {}: {s:?}", method.name());
        }
    }
}
