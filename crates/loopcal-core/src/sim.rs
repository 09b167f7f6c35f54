//! Synthetic calibration campaigns: a perturbed "true" robot, random poses within the
//! joint limits, measurements with the setup's noise (instrument and joint readings), and
//! noise-free validation measurements (so that validation error measures model accuracy).

use std::path::Path;

use nalgebra::{DMatrix, DVector, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::error::Result;
use crate::io::data::{Measured, PoseRecord};
use crate::io::output::{setup_toml, write_file};
use crate::io::setup::{Kind, Setup};
use crate::loops::kinds::perpendicular_pair;
use crate::loops::{Block, Loops};
use crate::model::robot::Robot;
use crate::model::serial::JointType;
use crate::model::{Chain, Prepared, ToolDerivatives};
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
    /// Number of planes for a `plane` campaign (touches alternate between them).
    pub planes: usize,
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
            planes: 1,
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

/// Draws a configuration uniformly within the joint limits.
fn random_q(setup: &Setup, rng: &mut ChaCha8Rng) -> Vec<f64> {
    setup.limits.iter().map(|&(lo, hi)| rng.random_range(lo..hi)).collect()
}

/// The true geometry of a constraint or instrument block, chosen around the tool frame
/// of the robot `phi` at configuration `q0`, appended to `layout` and `phi`.
fn true_block(
    setup: &Setup,
    spec: &crate::io::setup::BlockSpec,
    chain: &Chain,
    layout: &mut Layout,
    phi: &mut Vec<f64>,
    opts: &SimOptions,
    rng: &mut ChaCha8Rng,
) -> Block {
    let kind = spec.kind;
    let mut block = Block::new(kind, spec.sigma, spec.sigma_angle);
    let q0: Vec<f64> = setup
        .limits
        .iter()
        .map(|&(lo, hi)| 0.5 * (lo + hi) + 0.25 * (hi - lo) * rng.random_range(-1.0..1.0))
        .collect();
    let f0 = chain.tool_frame(phi, &q0, 0);
    let p0 = f0.translation.vector;
    let z0 = f0.rotation * Vector3::z();
    let unit = Normal::new(0.0, 1.0).expect("unit normal");
    let random_dir = |rng: &mut ChaCha8Rng| Vector3::from_fn(|_, _| unit.sample(rng)).normalize();
    let planes: Vec<usize> = (0..opts.planes.max(1)).collect();
    let values: Vec<f64> = match kind {
        Kind::Plane => planes
            .iter()
            .flat_map(|_| {
                let n = random_dir(rng);
                let c = p0 + Vector3::from_fn(|_, _| 0.05 * unit.sample(rng));
                [n.x, n.y, n.z, n.dot(&c)]
            })
            .collect(),
        Kind::Line => {
            let u = random_dir(rng);
            vec![p0.x, p0.y, p0.z, u.x, u.y, u.z]
        }
        Kind::LineOrientation | Kind::Hinge => vec![p0.x, p0.y, p0.z, z0.x, z0.y, z0.z],
        Kind::Point => vec![p0.x, p0.y, p0.z],
        Kind::Ballbar => {
            let c = p0 + random_dir(rng) * 0.25;
            vec![c.x, c.y, c.z, 0.25]
        }
        Kind::Distance => {
            let c = p0 + random_dir(rng) * 0.4;
            vec![c.x, c.y, c.z, 0.1]
        }
        Kind::Rigid => {
            let (r, pch, y) = f0.rotation.euler_angles();
            vec![p0.x, p0.y, p0.z, r, pch, y]
        }
        _ => vec![],
    };
    let names = crate::loops::start::parameter_names(kind, &planes);
    for ((name, q), v) in names.into_iter().zip(values) {
        block.geometry.own.push(layout.push(name, v, q, Group::Block));
        phi.push(v);
    }
    block.geometry.planes = planes;
    if matches!(kind, Kind::Line | Kind::LineOrientation | Kind::Hinge) {
        let u = Vector3::new(phi[block.geometry.own[3]], phi[block.geometry.own[4]], phi[block.geometry.own[5]]);
        block.geometry.basis = perpendicular_pair(&u);
    }
    block
}

/// What the instrument reads at true configuration `q` (noise-free), for measured kinds.
fn reading(kind: Kind, chain: &Chain, block: &Block, phi: &[f64], q: &[f64], tool: usize) -> Measured {
    let f = chain.tool_frame(phi, q, tool);
    let p = f.translation.vector;
    match kind {
        Kind::Position => Measured::Position(p),
        Kind::Pose => Measured::Pose(p, f.rotation),
        Kind::Pose5 => Measured::Pose5(p, f.rotation * Vector3::z()),
        Kind::Distance => {
            let o = &block.geometry.own;
            let c = Vector3::new(phi[o[0]], phi[o[1]], phi[o[2]]);
            Measured::Distance((p - c).norm() - phi[o[3]])
        }
        Kind::Theodolite => Measured::Angles(p.y.atan2(p.x), p.z.atan2((p.x * p.x + p.y * p.y).sqrt())),
        _ => Measured::Constraint,
    }
}

/// Adds instrument noise to a reading.
fn noisy_reading(m: Measured, sigma: f64, sigma_angle: f64, rng: &mut ChaCha8Rng) -> Measured {
    let unit = Normal::new(0.0, 1.0).expect("unit normal");
    let n3 = |s: f64, rng: &mut ChaCha8Rng| Vector3::from_fn(|_, _| s * unit.sample(rng));
    match m {
        Measured::Position(p) => Measured::Position(p + n3(sigma, rng)),
        Measured::Pose(p, r) => {
            let p = p + n3(sigma, rng);
            Measured::Pose(p, UnitQuaternion::from_scaled_axis(n3(sigma_angle, rng)) * r)
        }
        Measured::Pose5(p, u) => {
            let p = p + n3(sigma, rng);
            let [e1, e2] = perpendicular_pair(&u);
            let w = e1 * sigma_angle * unit.sample(rng) + e2 * sigma_angle * unit.sample(rng);
            Measured::Pose5(p, (u + w).normalize())
        }
        Measured::Distance(d) => Measured::Distance(d + sigma * unit.sample(rng)),
        Measured::Angles(a, b) => Measured::Angles(a + sigma_angle * unit.sample(rng), b + sigma_angle * unit.sample(rng)),
        other => other,
    }
}

/// Moves configuration `q` onto a passive constraint: Gauss–Newton on the joint readings,
/// q <- q - J_q^+ (f(q) - eps), to whitened loop residual `eps` (the constraint's noise).
/// Returns `None` when it does not converge (the constraint is out of reach from q).
fn project(chain: &Chain, block: &Block, phi: &[f64], q: &[f64], measured: &Measured, eps: &[f64]) -> Option<Vec<f64>> {
    let mut q = q.to_vec();
    let mut d = ToolDerivatives::new(chain);
    let pose = |q: &[f64]| PoseRecord {
        id: String::new(),
        line: 0,
        q: q.to_vec(),
        measured: measured.clone(),
        tool: 0,
        block: 0,
    };
    let models = [Prepared::new(chain, phi, 0)];
    let c = block.equations();
    let mut r = vec![0.0; c];
    for _ in 0..60 {
        let rec = pose(&q);
        let mut dummy = DMatrix::zeros(c, 0);
        block.evaluate(&models, &rec, &mut d, &mut r, Some((&mut dummy, 0, &[])));
        let f = DVector::from_iterator(c, r.iter().zip(eps).map(|(a, b)| a - b));
        if f.norm() < 1e-11 {
            return Some(q);
        }
        let jq = block.joint_jacobian(phi, &rec, &d);
        let step = jq.svd(true, true).solve(&f, 1e-12).ok()?;
        let scale = (1.0f64).min(0.3 / step.norm().max(1e-300));
        for (qi, s) in q.iter_mut().zip(step.iter()) {
            *qi -= scale * s;
        }
    }
    None
}

/// Draws `n` configurations (with their noise-free readings, or projected onto the
/// constraint with whitened noise `noisy`) of the true model `phi`.
#[allow(clippy::too_many_arguments)]
fn draw(setup: &Setup, chain: &Chain, loops: &Loops, phi: &[f64], n: usize, noisy: bool, rng: &mut ChaCha8Rng) -> Vec<PoseRecord> {
    // Poses are shared out between the blocks in turn.
    let nb = loops.blocks.len();
    let mut out = Vec::new();
    for (b, block) in loops.blocks.iter().enumerate() {
        let share = n / nb + usize::from(b < n % nb);
        let mut recs = draw_block(setup, chain, block, phi, share, noisy, rng);
        for r in &mut recs {
            r.block = b;
        }
        out.extend(recs);
    }
    // Renumber rows in file order.
    let tools = chain.tools.len().max(1);
    for (i, r) in out.iter_mut().enumerate() {
        r.id = (i / tools + 1).to_string();
        r.line = i / tools + 2;
    }
    out
}

/// Draws `n` poses of one block (see [`draw`]).
#[allow(clippy::too_many_arguments)]
fn draw_block(setup: &Setup, chain: &Chain, block: &Block, phi: &[f64], n: usize, noisy: bool, rng: &mut ChaCha8Rng) -> Vec<PoseRecord> {
    let kind = block.kind;
    let m = &setup.measurement;
    let unit = Normal::new(0.0, 1.0).expect("unit normal");
    let passive = kind.readings() == 0;
    let mut out = Vec::new();
    let mut i = 0;
    let mut tries = 0;
    // For constraints, start near a configuration that satisfies them.
    let mut seeds: Vec<Vec<f64>> = Vec::new();
    while i < n && tries < 200 * n.max(1) {
        tries += 1;
        let mut q = random_q(setup, rng);
        let mut measured = Measured::Constraint;
        if passive {
            if kind == Kind::Plane {
                let planes = &block.geometry.planes;
                measured = Measured::Plane(planes[i % planes.len()]);
            }
            let c = block.equations();
            let eps: Vec<f64> = (0..c).map(|_| if noisy { unit.sample(rng) } else { 0.0 }).collect();
            // Mostly from random configurations (poses spread over the constraint); from a
            // configuration already on it when random starts keep failing.
            let start = match seeds.last() {
                Some(s) if tries % 4 == 0 => s.iter().zip(&q).map(|(a, b)| a + 0.3 * (b - a)).collect(),
                _ => q.clone(),
            };
            match project(chain, block, phi, &start, &measured, &eps) {
                Some(qp) => q = qp,
                None => continue,
            }
            // Two direction equations are also met by the antipodal axis (z = -u): a peg
            // inserted the wrong way round is not a real pose.
            if matches!(kind, Kind::LineOrientation | Kind::Hinge) {
                let o = &block.geometry.own;
                let u = Vector3::new(phi[o[3]], phi[o[4]], phi[o[5]]);
                if (chain.tool_frame(phi, &q, 0).rotation * Vector3::z()).dot(&u) <= 0.0 {
                    continue;
                }
            }
            // Likewise the rotation-error vector vanishes for a half-turn about any axis.
            if kind == Kind::Rigid {
                let o = &block.geometry.own;
                let rf = UnitQuaternion::from_euler_angles(phi[o[3]], phi[o[4]], phi[o[5]]);
                if chain.tool_frame(phi, &q, 0).rotation.angle_to(&rf) > std::f64::consts::FRAC_PI_2 {
                    continue;
                }
            }
            if seeds.len() < 50 {
                seeds.push(q.clone());
            }
        }
        let mut q_read = q.clone();
        if noisy {
            for (j, qr) in q_read.iter_mut().enumerate() {
                *qr += m.joint_sigma[j] * unit.sample(rng);
            }
        }
        for tool in 0..chain.tools.len() {
            let mut rec_m = if passive {
                measured.clone()
            } else {
                reading(kind, chain, block, phi, &q, tool)
            };
            if noisy && !passive {
                rec_m = noisy_reading(rec_m, block.sigma, block.sigma_angle, rng);
            }
            out.push(PoseRecord {
                id: (i + 1).to_string(),
                line: i + 2,
                q: q_read.clone(),
                measured: rec_m,
                tool,
                block: 0,
            });
        }
        i += 1;
    }
    out
}

/// Simulates a campaign for `setup` (module documentation). Deterministic for a seed.
///
/// Unless `perturb_only` names them, the perturbed parameters are those that `auto`
/// identifiability keeps for these poses at the nominal model, so that the true robot is
/// one the calibrated model can represent exactly (a perturbation of d3 beside d2 on
/// parallel axes would be invisible to first order, yet leave a second-order model error).
/// Passive constraints are met by moving random configurations onto them (Gauss–Newton on
/// the joint readings), with the constraint's noise (sigma) as the residual left.
pub fn simulate(setup: &Setup, opts: &SimOptions) -> Simulated {
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let (chain, mut layout) = setup.robot.build();
    let mut truth = perturbed_truth(
        setup,
        &layout,
        &SimOptions {
            perturb_only: Some(vec![]),
            ..opts.clone()
        },
        &mut rng,
    );
    let loops = Loops {
        blocks: setup
            .measurement
            .block_specs()
            .iter()
            .map(|spec| true_block(setup, spec, &chain, &mut layout, &mut truth, opts, &mut rng))
            .collect(),
    };
    let mut chosen = opts.clone();
    if chosen.perturb_only.is_none() {
        let probe = draw(setup, &chain, &loops, &truth, opts.poses.clamp(10, 300), false, &mut rng);
        chosen.perturb_only = identifiable_names(setup, &chain, &loops, &layout, &truth, &probe);
    }
    let robot_only = Layout {
        params: layout.params[..chain.num_params].to_vec(),
    };
    let perturbed = perturbed_truth(setup, &robot_only, &chosen, &mut rng);
    for (k, p) in robot_only.params.iter().enumerate() {
        if p.group != Group::Base || setup.base_known {
            truth[k] = perturbed[k];
        }
    }
    let calibration = draw(setup, &chain, &loops, &truth, opts.poses, !opts.noise_free, &mut rng);
    let validation = draw(
        setup,
        &chain,
        &loops,
        &truth,
        opts.validation_poses,
        opts.validation_noise,
        &mut rng,
    );
    let true_robot = setup.robot.with_values(&robot_only, &truth[..chain.num_params]);
    Simulated {
        layout,
        truth,
        true_robot,
        calibration,
        validation,
    }
}

/// Names of the parameters `auto` keeps at `phi` for the poses' joint readings.
fn identifiable_names(
    setup: &Setup,
    chain: &Chain,
    loops: &Loops,
    layout: &Layout,
    phi: &[f64],
    poses: &[PoseRecord],
) -> Option<Vec<String>> {
    let cand = crate::calibrate::candidates(setup, layout).ok()?;
    let auto = Setup {
        selection: crate::io::setup::Selection::Auto,
        ..setup.clone()
    };
    let (free, _) = crate::calibrate::identify(&auto, chain, loops, layout, poses, phi, &cand).ok()?;
    Some(free.iter().map(|&k| layout.params[k].name.clone()).collect())
}

/// CSV text of poses in the setup's units: one row per configuration, with the columns
/// of every marker (records of one configuration are consecutive, one per tool) and the
/// kinds' own reading columns; a mixed campaign adds the `block` column, and leaves the
/// cells a row's kind does not use empty.
pub fn csv_text(setup: &Setup, poses: &[PoseRecord]) -> String {
    let columns = setup.robot.joint_columns();
    let types = setup.robot.joint_types();
    let specs = setup.measurement.block_specs();
    let mixed = !setup.measurement.blocks.is_empty();
    let kinds: Vec<Kind> = specs.iter().map(|b| b.kind).collect();
    let positions = kinds.iter().any(|k| k.measures_positions());
    let markers: Vec<usize> = if positions { setup.markers.clone() } else { vec![1] };
    let extra: Vec<(Kind, &[&str])> = [
        (Kind::Pose, &["qw", "qx", "qy", "qz"][..]),
        (Kind::Pose5, &["ux", "uy", "uz"][..]),
        (Kind::Distance, &["distance"][..]),
        (Kind::Plane, &["plane"][..]),
        (Kind::Theodolite, &["pan", "tilt"][..]),
    ]
    .into_iter()
    .filter(|(k, _)| kinds.contains(k))
    .collect();
    let mut s = String::from("id");
    if mixed {
        s += ",block";
    }
    for c in &columns {
        s += &format!(",{c}");
    }
    if positions {
        for &k in &markers {
            if markers.len() == 1 && k == 1 {
                s += ",x,y,z";
            } else {
                s += &format!(",x{k},y{k},z{k}");
            }
        }
    }
    for (_, cols) in &extra {
        for c in *cols {
            s += &format!(",{c}");
        }
    }
    s.push('\n');
    let (ls, an) = (setup.units.length, setup.units.angle);
    let tools = markers.len().max(1);
    for row in poses.chunks(tools) {
        let first = &row[0];
        s += &first.id;
        if mixed {
            s += &format!(",{}", specs[first.block].name);
        }
        for (q, t) in first.q.iter().zip(&types) {
            let scale = match t {
                JointType::Revolute => an,
                JointType::Prismatic => ls,
            };
            s += &format!(",{}", q / scale);
        }
        if positions {
            for k in 0..tools {
                match row.get(k).and_then(|p| p.measured.position()) {
                    Some(x) => {
                        let x = x / ls;
                        s += &format!(",{},{},{}", x[0], x[1], x[2]);
                    }
                    None => s += ",,,",
                }
            }
        }
        for (k, cols) in &extra {
            let cells: Vec<String> = match (&first.measured, k) {
                (Measured::Pose(_, r), Kind::Pose) => {
                    let q = r.quaternion();
                    vec![q.w.to_string(), q.i.to_string(), q.j.to_string(), q.k.to_string()]
                }
                (Measured::Pose5(_, u), Kind::Pose5) => vec![u.x.to_string(), u.y.to_string(), u.z.to_string()],
                (Measured::Distance(d), Kind::Distance) => vec![(d / ls).to_string()],
                (Measured::Plane(id), Kind::Plane) => vec![id.to_string()],
                (Measured::Angles(a, b), Kind::Theodolite) => vec![(a / an).to_string(), (b / an).to_string()],
                _ => vec![String::new(); cols.len()],
            };
            for c in cells {
                s += &format!(",{c}");
            }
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
    let header = format!(
        "# Synthetic campaign written by `loopcal simulate` from {}.\n",
        setup.path.display()
    );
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
