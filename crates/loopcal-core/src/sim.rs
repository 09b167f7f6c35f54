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
use crate::model::robot::Robot;
use crate::model::serial::JointType;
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
    /// The true robot.
    pub true_robot: Robot,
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
fn draw_poses(setup: &Setup, chain: &crate::model::Chain, truth: &[f64], n: usize, rng: &mut ChaCha8Rng) -> Vec<PoseRecord> {
    let mut out = Vec::new();
    for i in 0..n {
        let q: Vec<f64> = setup.limits.iter().map(|&(lo, hi)| rng.random_range(lo..hi)).collect();
        for tool in 0..chain.tools.len() {
            let mut rec = measure(setup, chain, truth, &q, tool, false, rng);
            rec.id = (i + 1).to_string();
            rec.line = i + 2;
            out.push(rec);
        }
    }
    out
}

/// Simulates a campaign for `setup` (module documentation). Deterministic for a seed.
///
/// Unless `perturb_only` names them, the perturbed parameters are those that `auto`
/// identifiability keeps for these poses at the nominal model, so that the true robot is
/// one the calibrated model can represent exactly (a perturbation of d3 beside d2 on
/// parallel axes would be invisible to first order, yet leave a second-order model error).
pub fn simulate(setup: &Setup, opts: &SimOptions) -> Simulated {
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let (chain, layout) = setup.robot.build();
    let base_truth = perturbed_truth(setup, &layout, &SimOptions { perturb_only: Some(vec![]), ..opts.clone() }, &mut rng);
    let calibration = draw_poses(setup, &chain, &base_truth, opts.poses, &mut rng);
    let validation = draw_poses(setup, &chain, &base_truth, opts.validation_poses, &mut rng);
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
    let true_robot = setup.robot.with_values(&layout, &truth);
    Simulated {
        layout,
        truth,
        true_robot,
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

/// Measures `poses` again (same true joint values) on the robot `truth`; the records of
/// one configuration (one per tool) share one noisy joint reading.
fn remeasure(setup: &Setup, chain: &crate::model::Chain, truth: &[f64], poses: Vec<PoseRecord>, noisy: bool, rng: &mut ChaCha8Rng) -> Vec<PoseRecord> {
    let unit = Normal::new(0.0, 1.0).expect("unit normal");
    let m = &setup.measurement;
    let mut out = Vec::with_capacity(poses.len());
    for group in poses.chunks(chain.tools.len().max(1)) {
        let q = group[0].q.clone();
        let mut q_read = q.clone();
        if noisy {
            for (j, qr) in q_read.iter_mut().enumerate() {
                *qr += m.joint_sigma[j] * unit.sample(rng);
            }
        }
        for p in group {
            let mut rec = measure(setup, chain, truth, &q, p.tool, noisy, rng);
            rec.id = p.id.clone();
            rec.line = p.line;
            rec.q = q_read.clone();
            out.push(rec);
        }
    }
    out
}

/// One measurement of tool `tool` of the robot `truth` at true joint values `q` (the
/// record holds the true readings; instrument noise when `noisy`).
fn measure(setup: &Setup, chain: &crate::model::Chain, truth: &[f64], q: &[f64], tool: usize, noisy: bool, rng: &mut ChaCha8Rng) -> PoseRecord {
    let unit = Normal::new(0.0, 1.0).expect("unit normal");
    let m = &setup.measurement;
    let frame = chain.tool_frame(truth, q, tool);
    let mut p = frame.translation.vector;
    let mut rot = frame.rotation;
    if noisy {
        p += Vector3::from_fn(|_, _| m.sigma * unit.sample(rng));
        if m.kind == Kind::Pose {
            let w = Vector3::from_fn(|_, _| m.sigma_angle * unit.sample(rng));
            rot = UnitQuaternion::from_scaled_axis(w) * rot;
        }
    }
    let measured = match m.kind {
        Kind::Position => Measured::Position(p),
        Kind::Pose => Measured::Pose(p, rot),
    };
    PoseRecord {
        id: String::new(),
        line: 0,
        q: q.to_vec(),
        measured,
        tool,
    }
}

/// CSV text of poses in the setup's units: one row per configuration, with the columns
/// of every marker (records of one configuration are consecutive, one per tool).
pub fn csv_text(setup: &Setup, poses: &[PoseRecord]) -> String {
    let columns = setup.robot.joint_columns();
    let types = setup.robot.joint_types();
    let markers = &setup.markers;
    let mut s = String::from("id");
    for c in &columns {
        s += &format!(",{c}");
    }
    for &k in markers {
        if markers.len() == 1 && k == 1 {
            s += ",x,y,z";
        } else {
            s += &format!(",x{k},y{k},z{k}");
        }
    }
    if setup.measurement.kind == Kind::Pose {
        s += ",qw,qx,qy,qz";
    }
    s.push('\n');
    let ls = setup.units.length;
    for row in poses.chunks(markers.len().max(1)) {
        let first = &row[0];
        s += &first.id;
        for (q, t) in first.q.iter().zip(&types) {
            let scale = match t {
                JointType::Revolute => setup.units.angle,
                JointType::Prismatic => ls,
            };
            s += &format!(",{}", q / scale);
        }
        for p in row {
            let x = p.measured.position() / ls;
            s += &format!(",{},{},{}", x[0], x[1], x[2]);
        }
        if let Measured::Pose(_, r) = &first.measured {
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
        &setup_toml(
            setup,
            Some((&sim.true_robot, Some("truth.urdf".into()))),
            "calibration.csv".into(),
            Some("validation.csv".into()),
            header,
        ),
    )?;
    if let (Robot::Urdf(u), Robot::Urdf(t)) = (&setup.robot, &sim.true_robot) {
        let origins: Vec<(String, [f64; 3], [f64; 3])> = t.chain.movable().map(|j| (j.name.clone(), j.xyz, j.rpy)).collect();
        let source = crate::io::setup::read_text(&u.path)?;
        write_file(&out.join("truth.urdf"), &crate::urdf::write_calibrated(&source, &u.path, &origins)?)?;
    }
    let map: serde_json::Map<String, serde_json::Value> = sim
        .layout
        .params
        .iter()
        .zip(&sim.truth)
        .map(|(p, v)| (p.name.clone(), serde_json::json!(v)))
        .collect();
    write_file(&out.join("truth.json"), &(serde_json::to_string_pretty(&map).expect("json") + "\n"))
}
