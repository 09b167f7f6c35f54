//! Synthetic calibration campaigns: a perturbed "true" robot, random poses within the
//! joint limits, measurements with the setup's noise (instrument and joint readings), and
//! noise-free validation measurements (so that validation error measures model accuracy).

use std::path::Path;

use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::error::Result;
use crate::io::data::{Measured, PoseRecord};
use crate::io::output::{setup_toml, write_file};
use crate::io::setup::{Kind, Setup};
use crate::model::serial::{Frame6, JointType, SerialArm};
use crate::params::{Group, Layout, Quantity};

/// Options of [`simulate`].
#[derive(Debug, Clone, PartialEq)]
pub struct SimOptions {
    /// Calibration poses.
    pub poses: usize,
    /// Validation poses.
    pub validation_poses: usize,
    /// Seed of every random draw.
    pub seed: u64,
    /// Std dev of the perturbation of lengths (m).
    pub perturb_length: f64,
    /// Std dev of the perturbation of angles (rad).
    pub perturb_angle: f64,
    /// Std dev of the perturbation of gains.
    pub perturb_gain: f64,
    /// Names of the parameters to perturb (`None`: every geometric parameter and the
    /// setup's extra parameters).
    pub perturb_only: Option<Vec<String>>,
    /// Add instrument noise to the validation measurements too.
    pub validation_noise: bool,
    /// Write the calibration measurements without noise (for exact-recovery checks).
    pub noise_free: bool,
}

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions {
            poses: 100,
            validation_poses: 50,
            seed: 1,
            perturb_length: 1e-3,
            perturb_angle: 2e-3,
            perturb_gain: 1e-3,
            perturb_only: None,
            validation_noise: false,
            noise_free: false,
        }
    }
}

/// A simulated campaign.
#[derive(Debug, Clone)]
pub struct Simulated {
    /// Parameter layout of the setup's model.
    pub layout: Layout,
    /// True values of every parameter.
    pub truth: Vec<f64>,
    /// The true arm.
    pub true_arm: SerialArm,
    /// Calibration poses (noisy readings and measurements).
    pub calibration: Vec<PoseRecord>,
    /// Validation poses.
    pub validation: Vec<PoseRecord>,
}

fn perturbed_truth(setup: &Setup, layout: &Layout, opts: &SimOptions, rng: &mut ChaCha8Rng) -> Vec<f64> {
    let mut truth = layout.nominal();
    let unknown_base = !setup.base_known;
    for (k, p) in layout.params.iter().enumerate() {
        let wanted = match &opts.perturb_only {
            Some(names) => names.iter().any(|n| n == &p.name),
            None => match p.group {
                Group::Extra => setup.extra.iter().any(|e| e == &p.name),
                Group::Tool(_) => p.quantity == Quantity::Length || setup.measurement.kind == Kind::Pose,
                _ => true,
            },
        };
        if p.group == Group::Base && unknown_base {
            // An instrument standing somewhere in front of the robot.
            truth[k] = match p.name.as_str() {
                "base.x" => rng.random_range(1.0..2.0),
                "base.y" => rng.random_range(-1.0..1.0),
                "base.z" => rng.random_range(-0.5..0.5),
                "base.yaw" => rng.random_range(-3.0..3.0),
                _ => rng.random_range(-0.2..0.2),
            };
            continue;
        }
        if !wanted {
            continue;
        }
        let s = match p.quantity {
            Quantity::Length => opts.perturb_length,
            Quantity::Angle => opts.perturb_angle,
            Quantity::Ratio => opts.perturb_gain,
        };
        truth[k] += s * Normal::new(0.0, 1.0).expect("unit normal").sample(rng);
    }
    truth
}

/// Draws `n` joint configurations uniformly within the limits, measured without noise.
fn draw_poses(setup: &Setup, chain: &crate::model::Chain, truth: &[f64], n: usize, _noisy: bool, rng: &mut ChaCha8Rng) -> Vec<PoseRecord> {
    (0..n)
        .map(|i| {
            let q: Vec<f64> = setup.limits.iter().map(|&(lo, hi)| rng.random_range(lo..hi)).collect();
            measure(setup, chain, truth, q, (i + 1).to_string(), i + 2, false, rng)
        })
        .collect()
}

/// Simulates a campaign for `setup` (module documentation). Deterministic for a seed.
///
/// Unless `perturb_only` names them, the perturbed parameters are those that `auto`
/// identifiability keeps for these poses at the nominal model, so that the true robot is
/// one the calibrated model can represent exactly (a perturbation of d3 beside d2 on
/// parallel axes would be invisible to first order, yet leave a second-order model error).
pub fn simulate(setup: &Setup, opts: &SimOptions) -> Simulated {
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let (chain, layout) = setup.arm.build();
    let base_truth = perturbed_truth(setup, &layout, &SimOptions { perturb_only: Some(vec![]), ..opts.clone() }, &mut rng);
    let calibration = draw_poses(setup, &chain, &base_truth, opts.poses, !opts.noise_free, &mut rng);
    let validation = draw_poses(setup, &chain, &base_truth, opts.validation_poses, opts.validation_noise, &mut rng);
    let mut chosen = opts.clone();
    if chosen.perturb_only.is_none() {
        chosen.perturb_only = identifiable_names(setup, &chain, &layout, &base_truth, &calibration);
    }
    let mut truth = perturbed_truth(setup, &layout, &chosen, &mut rng);
    for (k, p) in layout.params.iter().enumerate() {
        if p.group == Group::Base && !setup.base_known {
            truth[k] = base_truth[k];
        }
    }
    let calibration = remeasure(setup, &chain, &truth, calibration, !opts.noise_free, &mut rng);
    let validation = remeasure(setup, &chain, &truth, validation, opts.validation_noise, &mut rng);
    let true_arm = arm_from_values(&setup.arm, &layout, &truth);
    Simulated {
        layout,
        truth,
        true_arm,
        calibration,
        validation,
    }
}

/// Names of the parameters `auto` keeps at `phi` for the poses' joint readings.
fn identifiable_names(setup: &Setup, chain: &crate::model::Chain, layout: &Layout, phi: &[f64], poses: &[PoseRecord]) -> Option<Vec<String>> {
    let cand = crate::calibrate::candidates(setup, layout).ok()?;
    let block = crate::loops::Block::from_measurement(&setup.measurement);
    let auto = Setup {
        selection: crate::io::setup::Selection::Auto,
        ..setup.clone()
    };
    let (free, _) = crate::calibrate::identify(&auto, chain, &block, layout, poses, phi, &cand).ok()?;
    Some(free.iter().map(|&k| layout.params[k].name.clone()).collect())
}

/// Measures `poses` again (same true joint values) on the robot `truth`.
fn remeasure(setup: &Setup, chain: &crate::model::Chain, truth: &[f64], poses: Vec<PoseRecord>, noisy: bool, rng: &mut ChaCha8Rng) -> Vec<PoseRecord> {
    poses
        .into_iter()
        .map(|p| {
            let q_true = p.q;
            measure(setup, chain, truth, q_true, p.id, p.line, noisy, rng)
        })
        .collect()
}

/// One measurement of the robot `truth` at true joint values `q`.
#[allow(clippy::too_many_arguments)]
fn measure(setup: &Setup, chain: &crate::model::Chain, truth: &[f64], q: Vec<f64>, id: String, line: usize, noisy: bool, rng: &mut ChaCha8Rng) -> PoseRecord {
    let unit = Normal::new(0.0, 1.0).expect("unit normal");
    let m = &setup.measurement;
    let frame = chain.tool_frame(truth, &q, 0);
    let mut p = frame.translation.vector;
    let mut rot = frame.rotation;
    let mut q_read = q;
    if noisy {
        p += Vector3::from_fn(|_, _| m.sigma * unit.sample(rng));
        if m.kind == Kind::Pose {
            let w = Vector3::from_fn(|_, _| m.sigma_angle * unit.sample(rng));
            rot = UnitQuaternion::from_scaled_axis(w) * rot;
        }
        for (j, qr) in q_read.iter_mut().enumerate() {
            *qr += m.joint_sigma[j] * unit.sample(rng);
        }
    }
    let measured = match m.kind {
        Kind::Position => Measured::Position(p),
        Kind::Pose => Measured::Pose(p, rot),
    };
    PoseRecord { id, line, q: q_read, measured }
}

/// The arm `arm` with every parameter set from `values` (in `layout` order).
pub fn arm_from_values(arm: &SerialArm, layout: &Layout, values: &[f64]) -> SerialArm {
    let v = |name: &str, default: f64| layout.index_of(name).map_or(default, |k| values[k]);
    let frame = |prefix: &str| Frame6 {
        xyz: [v(&format!("{prefix}.x"), 0.0), v(&format!("{prefix}.y"), 0.0), v(&format!("{prefix}.z"), 0.0)],
        rpy: [v(&format!("{prefix}.roll"), 0.0), v(&format!("{prefix}.pitch"), 0.0), v(&format!("{prefix}.yaw"), 0.0)],
    };
    let mut out = arm.clone();
    out.base = frame("base");
    let nt = out.tools.len();
    for k in 0..nt {
        out.tools[k] = frame(&crate::model::serial::tool_prefix(k, nt));
    }
    for (i, row) in out.joints.iter_mut().enumerate() {
        let n = i + 1;
        row.a = v(&format!("a{n}"), row.a);
        row.alpha = v(&format!("alpha{n}"), row.alpha);
        row.d = v(&format!("d{n}"), row.d);
        row.theta = v(&format!("theta{n}"), row.theta);
        row.gain = v(&format!("gain{n}"), row.gain);
    }
    out
}

/// CSV text of poses in the setup's units.
pub fn csv_text(setup: &Setup, poses: &[PoseRecord]) -> String {
    let n = setup.arm.joints.len();
    let mut s = String::from("id");
    for j in 1..=n {
        s += &format!(",q{j}");
    }
    s += ",x,y,z";
    if setup.measurement.kind == Kind::Pose {
        s += ",qw,qx,qy,qz";
    }
    s.push('\n');
    let ls = setup.units.length;
    for p in poses {
        s += &p.id;
        for (j, q) in p.q.iter().enumerate() {
            let scale = match setup.arm.joints[j].joint_type {
                JointType::Revolute => setup.units.angle,
                JointType::Prismatic => ls,
            };
            s += &format!(",{}", q / scale);
        }
        let x = p.measured.position() / ls;
        s += &format!(",{},{},{}", x[0], x[1], x[2]);
        if let Measured::Pose(_, r) = &p.measured {
            let q = r.quaternion();
            s += &format!(",{},{},{},{}", q.w, q.i, q.j, q.k);
        }
        s.push('\n');
    }
    s
}

/// Writes the campaign into `out`: `calibration.csv`, `validation.csv`, `setup.toml` (the
/// input setup pointing at them, which `calibrate` accepts), `truth.toml` (the true robot
/// in the same format) and `truth.json` (true value of every parameter, SI).
pub fn write(setup: &Setup, sim: &Simulated, out: &Path) -> Result<()> {
    write_file(&out.join("calibration.csv"), &csv_text(setup, &sim.calibration))?;
    write_file(&out.join("validation.csv"), &csv_text(setup, &sim.validation))?;
    let header = format!("# Synthetic campaign written by `loopcal simulate` from {}.\n", setup.path.display());
    write_file(
        &out.join("setup.toml"),
        &setup_toml(setup, None, "calibration.csv".into(), Some("validation.csv".into()), &header),
    )?;
    let header = "# The true robot of this synthetic campaign (not for fitting).\n";
    write_file(
        &out.join("truth.toml"),
        &setup_toml(setup, Some(&sim.true_arm), "calibration.csv".into(), Some("validation.csv".into()), header),
    )?;
    let map: serde_json::Map<String, serde_json::Value> = sim
        .layout
        .params
        .iter()
        .zip(&sim.truth)
        .map(|(p, v)| (p.name.clone(), serde_json::json!(v)))
        .collect();
    write_file(&out.join("truth.json"), &(serde_json::to_string_pretty(&map).expect("json") + "\n"))
}
