//! Synthetic calibration campaigns: a perturbed "true" robot, random poses within the
//! joint limits, measurements with the setup's noise (instrument and joint readings), and
//! noise-free validation measurements (so that validation error measures model accuracy).
//! Every loop kind supplies its own true geometry, readings and admissible poses; writing
//! a campaign to files is `io::campaign`.

pub mod statics;

use compact_str::ToCompactString;
use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

use crate::calibrate::prepare::tool_length;
use crate::calibrate::spec::{BlockSpec, Options, Selection, Spec};
use crate::calibrate::{candidates, identify};
use crate::campaign::{Label, PoseRecord, Reading};
use crate::loops::{Block, Loops, Noise, OwnSlot};
use crate::model::{Directions, FrameDerivatives, Kinematics, RobotModel};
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
    /// Std dev of the perturbation of joint compliances (rad per N m).
    pub perturb_compliance: f64,
    /// Scale of the drawn backlash of revolute joints (rad): the true backlash is the
    /// nominal plus |N(0, this)| (a dead band's width is not negative); a prismatic
    /// joint's backlash (m) is drawn with `perturb_length` likewise.
    pub perturb_backlash: f64,
    /// Names of the parameters to perturb (`None`: those `auto` identifies for these poses
    /// at the nominal model).
    pub perturb_only: Option<Vec<String>>,
    /// Add instrument noise to the validation measurements too.
    pub validation_noise: bool,
    /// Write the calibration measurements without noise (for exact-recovery checks).
    pub noise_free: bool,
    /// Number of planes for a `plane` campaign (touches alternate between them).
    pub planes: usize,
    /// The calibration poses' configurations (block, joint values), instead of random ones
    /// (a plan); on a passive constraint each is the start of the move onto it.
    pub configurations: Option<Vec<(usize, Vec<f64>)>>,
    /// True values of blocks' own parameters (by name) instead of drawn ones (the geometry a
    /// plan was made for).
    pub geometry: Vec<(String, f64)>,
    /// Samples per calibration pose (rows sharing an id, each with its own instrument and
    /// joint-reading noise; averaged by the calibration).
    pub samples: usize,
    /// True values by name that replace the drawn ones (one true robot for several
    /// campaigns).
    pub truth: Vec<(String, f64)>,
    /// Joint encoders of the joint readings (quantisation and nonlinearity), beyond the
    /// setup's random joint noise: calibration and validation poses read through them.
    pub encoder: Option<Encoder>,
    /// The instrument's accuracy: an error drawn once per calibration pose and shared by
    /// all its samples (averaging does not remove it), beside the setup's per-sample noise.
    pub accuracy: Option<Noise>,
    /// Loads and wrist-sensor errors of a Jacobian-measurement campaign.
    pub statics: StaticsLoad,
    /// Gross errors planted in the calibration poses (outliers), if any.
    pub outliers: Option<GrossErrors>,
}

/// Gross errors planted in a share of the calibration poses ([`plant_outliers`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GrossErrors {
    /// Share of the calibration poses spoiled (0..1).
    pub fraction: f64,
    /// Size of each error (m): the measured point moved this far in a random direction.
    pub size: f64,
}

/// Loads of a simulated Jacobian-measurement campaign, and the wrist force/torque sensor's
/// systematic error (seed 003, section 5: 1 % accuracy, from nonlinear coupling between
/// force directions).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StaticsLoad {
    /// Magnitude of an applied joint torque (N m, or N for a prismatic joint).
    pub torque: f64,
    /// Magnitude of an applied force (N) and moment (N m) for redundant arms.
    pub force: f64,
    /// See `force`.
    pub moment: f64,
    /// The sensor's full scales (N, N m), the unit of its coupling errors.
    pub full_scale: (f64, f64),
    /// Std dev of each entry of the coupling matrix E (in full-scale units): the sensor
    /// reads w + S E S^-1 w, S = diag(full scales), one E per campaign. 0: none.
    pub coupling: f64,
}

impl Default for StaticsLoad {
    fn default() -> Self {
        StaticsLoad {
            torque: 20.0,
            force: 50.0,
            moment: 10.0,
            full_scale: (1000.0, 100.0),
            coupling: 0.0,
        }
    }
}

/// Joint encoders (seed 003, section 3.1: 12-bit converters, 2 % linearity): a reading q
/// over a joint range [lo, hi] of width R reads q + A sin(2π (q - lo) / R) (the deviation
/// from the best straight line, amplitude A = `linearity` R / 2), rounded to steps of
/// R / 2^`bits`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Encoder {
    /// Converter bits.
    pub bits: u32,
    /// Peak-to-peak deviation from linear, as a fraction of the range.
    pub linearity: f64,
}

impl Encoder {
    /// The reading of true value `q` over the range `(lo, hi)`.
    pub fn read(&self, q: f64, (lo, hi): (f64, f64)) -> f64 {
        let range = hi - lo;
        let bent = q + 0.5 * self.linearity * range * (2.0 * std::f64::consts::PI * (q - lo) / range).sin();
        let step = range / 2f64.powi(self.bits as i32);
        lo + ((bent - lo) / step).round() * step
    }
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
            perturb_compliance: 1e-5,
            perturb_backlash: 1e-3,
            perturb_only: None,
            validation_noise: false,
            noise_free: false,
            planes: 1,
            configurations: None,
            geometry: Vec::new(),
            samples: 1,
            truth: Vec::new(),
            encoder: None,
            accuracy: None,
            statics: StaticsLoad::default(),
            outliers: None,
        }
    }
}

/// A simulated campaign.
#[derive(Debug, Clone)]
pub struct Simulated {
    /// Parameter layout of the setup's model with the blocks' true geometry.
    pub layout: Layout,
    /// True values of every parameter.
    pub truth: Vec<f64>,
    /// The true robot.
    pub true_robot: Box<dyn RobotModel>,
    /// Calibration poses (noisy readings and measurements).
    pub calibration: Vec<PoseRecord>,
    /// Validation poses.
    pub validation: Vec<PoseRecord>,
    /// Ids of the calibration poses given gross errors ([`SimOptions::outliers`]).
    pub planted_outliers: Vec<String>,
}

fn unit(rng: &mut dyn RngCore) -> f64 {
    StandardNormal.sample(rng)
}

fn perturbed_truth(spec: &Spec, layout: &Layout, opts: &SimOptions, rng: &mut dyn RngCore) -> Vec<f64> {
    let mut truth = layout.nominal();
    // An unknown instrument pose is drawn where the data can register it; on passive
    // constraints alone (no reading registers it) the base is unobservable, and the true
    // base is the robot's own: the constraint geometry of truth.json and result.json is
    // then in the same frame, the robot's base frame.
    let unknown_base = !spec.base_known
        && spec
            .blocks
            .iter()
            .any(|b| b.kind.equations() == 0 || b.kind.flags().registers_base || b.kind.flags().needs_base);
    let orientation = spec.blocks.iter().any(|b| b.kind.flags().orientation);
    for (k, p) in layout.params.iter().enumerate() {
        let wanted = match &opts.perturb_only {
            Some(names) => names.iter().any(|n| n == &p.name),
            None => match p.group {
                Group::Extra => spec.options.extra.iter().any(|e| e == &p.name),
                Group::Tool(_) => p.quantity == Quantity::Length || orientation,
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
            Quantity::Angle if is_backlash(&p.name) => opts.perturb_backlash,
            Quantity::Angle => opts.perturb_angle,
            Quantity::Ratio => opts.perturb_gain,
            Quantity::Compliance | Quantity::LinearCompliance => opts.perturb_compliance,
        };
        let e = s * unit(rng);
        truth[k] += if p.group == Group::Extra && is_backlash(&p.name) {
            e.abs()
        } else {
            e
        };
    }
    truth
}

/// Whether `name` is a backlash parameter (`backlash{i}`, or `J.backlash` of URDF joint J).
fn is_backlash(name: &str) -> bool {
    name.starts_with("backlash") || name.ends_with(".backlash")
}

/// Draws a configuration uniformly within the joint limits.
fn random_q(limits: &[(f64, f64)], rng: &mut dyn RngCore) -> Vec<f64> {
    limits.iter().map(|&(lo, hi)| rng.random_range(lo..hi)).collect()
}

/// The true geometry of a block, chosen by its kind around the tool frame of the robot
/// `phi` at a random configuration near the middle of the limits (values named in `fixed`
/// replace the drawn ones), appended to `layout` and `phi`.
#[allow(clippy::too_many_arguments)]
fn true_block(
    spec: &Spec,
    block: &BlockSpec,
    model: &dyn Kinematics,
    layout: &mut Layout,
    phi: &mut Vec<f64>,
    planes: usize,
    fixed: &[(String, f64)],
    rng: &mut dyn RngCore,
) -> Block {
    let q0: Vec<f64> = spec
        .limits
        .iter()
        .map(|&(lo, hi)| 0.5 * (lo + hi) + 0.25 * (hi - lo) * rng.random_range(-1.0..1.0))
        .collect();
    let f0 = model.tool_frame(phi, &q0, 0);
    let mut own = Vec::new();
    for p in block.kind.simulated(&f0, planes, rng) {
        let value = fixed.iter().find(|g| g.0 == p.name).map_or(p.value, |g| g.1);
        own.push(OwnSlot {
            index: layout.push(p.name.clone(), value, p.quantity, Group::Block),
            name: p.name,
        });
        phi.push(value);
    }
    Block {
        name: block.name.clone(),
        kind: block.kind,
        noise: block.noise,
        own: own.iter().map(|s| s.index).collect(),
        tool_length: tool_length(model, phi),
        closure: Arc::from(block.kind.closure(&own, phi)),
    }
}

/// Adds the block's instrument noise to a reading: N(0, sigma_j) in each tangent
/// coordinate.
fn noisy(block: &Block, reading: &Reading, rng: &mut dyn RngCore) -> Reading {
    let dx: Vec<f64> = block.kind.reading_noise().iter().map(|&q| block.noise.of(q) * unit(rng)).collect();
    block.kind.perturb(reading, &dx)
}

/// Moves configuration `q` onto a passive constraint: Gauss–Newton on the joint readings,
/// q <- q - J_q^+ (f(q) - eps), to whitened loop residual `eps` (the constraint's noise),
/// until |f - eps| < 1e-11 (for sigmas below 1e-5, below 1e-9 once the step is at rounding).
/// Returns `None` when it does not
/// converge (the constraint is out of reach from q).
fn project(
    model: &dyn Kinematics,
    block: &Block,
    phi: &[f64],
    (q, dirs): (&[f64], Directions),
    reading: &Reading,
    eps: &[f64],
) -> Option<Vec<f64>> {
    let mut q = q.to_vec();
    let mut d = FrameDerivatives::for_model(model);
    let pose = |q: &[f64]| PoseRecord {
        dirs,
        ..PoseRecord::new(Label::default(), 0, q, reading.clone())
    };
    let ws = model.workspace(phi);
    let c = block.equations();
    let mut r = vec![0.0; c];
    // Below 1e-5 (m or rad), 1e-11 of sigma is under the resolution of f64 coordinates.
    let tight = block.noise.sigma < 1e-5 || (block.kind.flags().angular_rows && block.noise.sigma_angle < 1e-5);
    for _ in 0..60 {
        let rec = pose(&q);
        let mut dummy = DMatrix::zeros(c, 0);
        block.evaluate(&*ws, &rec, &mut d, &mut r, Some((&mut dummy, 0, &[])));
        let f = DVector::from_iterator(c, r.iter().zip(eps).map(|(a, b)| a - b));
        if f.norm() < 1e-11 {
            return Some(q);
        }
        let jq = block.joint_jacobian(phi, &rec, &d);
        let step = jq.svd(true, true).solve(&f, 1e-12).ok()?;
        if tight && step.norm() < 1e-14 && f.norm() < 1e-9 {
            // Converged to rounding: a tight constraint (a micrometre ball bar) cannot be
            // met to 1e-11 of its sigma in f64; 1e-9 of it is far below its noise.
            return Some(q);
        }
        let scale = (1.0f64).min(0.3 / step.norm().max(1e-300));
        for (qi, s) in q.iter_mut().zip(step.iter()) {
            *qi -= scale * s;
        }
    }
    None
}

/// Which configurations a campaign's poses start from.
#[derive(Debug, Clone, Copy)]
pub enum Configurations<'a> {
    /// This many, drawn uniformly within the joint limits and shared out between the blocks
    /// in turn.
    Random(usize),
    /// These (block, joint values).
    Given(&'a [(usize, Vec<f64>)]),
}

/// Draws the poses of a campaign of the model `phi`: configurations (moved onto passive
/// constraints, with whitened noise when `noisy`), their readings (with the instruments'
/// and the joint readings' noise when `noisy`), several records per configuration for
/// several tools.
pub fn draw(
    spec: &Spec,
    model: &dyn Kinematics,
    loops: &Loops,
    phi: &[f64],
    configs: Configurations,
    noisy: bool,
    rng: &mut dyn RngCore,
) -> Vec<PoseRecord> {
    let nb = loops.blocks.len();
    let mut out = Vec::new();
    for (b, block) in loops.blocks.iter().enumerate() {
        let given: Vec<Vec<f64>>;
        let source = match configs {
            Configurations::Random(n) => BlockConfigurations::Random(n / nb + usize::from(b < n % nb)),
            Configurations::Given(list) => {
                given = list.iter().filter(|c| c.0 == b).map(|c| c.1.clone()).collect();
                BlockConfigurations::Given(&given)
            }
        };
        let mut recs = draw_block(spec, model, block, phi, source, noisy, rng);
        for r in &mut recs {
            r.block = b;
        }
        out.extend(recs);
    }
    // Renumber rows in file order.
    let tools = model.num_tools().max(1);
    for (i, r) in out.iter_mut().enumerate() {
        r.id = (i / tools + 1).to_compact_string();
        r.line = (i / tools + 2) as u32;
    }
    out
}

/// The configurations of one block's poses.
enum BlockConfigurations<'a> {
    Random(usize),
    Given(&'a [Vec<f64>]),
}

/// Draws the poses of one block (see [`draw`]): a given configuration that cannot be moved
/// onto its constraint is left out.
fn draw_block(
    spec: &Spec,
    model: &dyn Kinematics,
    block: &Block,
    phi: &[f64],
    configs: BlockConfigurations,
    noisy_data: bool,
    rng: &mut dyn RngCore,
) -> Vec<PoseRecord> {
    let passive = block.kind.end_joint().sensed == 0;
    let (n, given) = match configs {
        BlockConfigurations::Random(n) => (n, None),
        BlockConfigurations::Given(list) => (list.len(), Some(list)),
    };
    let mut out = Vec::new();
    let mut i = 0;
    let mut tries = 0;
    // For constraints, start near a configuration that satisfies them.
    let mut seeds: Vec<Vec<f64>> = Vec::new();
    let dir_joints = spec.robot.direction_columns();
    let ws = model.workspace(phi);
    while i < n && tries < 200 * n.max(1) {
        tries += 1;
        let mut q = match given {
            Some(list) if tries > list.len() => break,
            Some(list) => list[tries - 1].clone(),
            None => random_q(&spec.limits, rng),
        };
        // The way each joint with backlash last moved: +1 or -1 at random (drawn only for
        // such robots, so that other campaigns' draws stay as they were).
        let mut dirs = Directions::NONE;
        for (j, _) in &dir_joints {
            dirs.set(*j, if rng.next_u32() % 2 == 0 { 1.0 } else { -1.0 });
        }
        let mut reading = Reading::none();
        if passive {
            reading = block.closure.constraint_reading(i);
            let c = block.equations();
            let eps: Vec<f64> = (0..c).map(|_| if noisy_data { unit(rng) } else { 0.0 }).collect();
            // Mostly from random configurations (poses spread over the constraint); from a
            // configuration already on it when random starts keep failing.
            let start = match seeds.last() {
                Some(s) if tries % 4 == 0 && given.is_none() => s.iter().zip(&q).map(|(a, b)| a + 0.3 * (b - a)).collect(),
                _ => q.clone(),
            };
            match project(model, block, phi, (&start, dirs), &reading, &eps) {
                Some(qp) => q = qp,
                None => continue,
            }
            if !block.closure.admissible(phi, &ws.frame_dirs(&q, dirs, 0)) {
                continue;
            }
            if seeds.len() < 50 {
                seeds.push(q.clone());
            }
        }
        let mut q_read = q.clone();
        if noisy_data {
            for (j, qr) in q_read.iter_mut().enumerate() {
                *qr += spec.joint_sigma[j] * unit(rng);
            }
        }
        for tool in 0..model.num_tools() {
            let rec = if passive {
                reading.clone()
            } else {
                let r = block.closure.reading(phi, &ws.frame_dirs(&q, dirs, tool));
                if noisy_data {
                    noisy(block, &r, rng)
                } else {
                    r
                }
            };
            out.push(PoseRecord {
                tool,
                dirs,
                ..PoseRecord::new((i + 1).to_compact_string(), (i + 2) as u32, q_read.as_slice(), rec)
            });
        }
        i += 1;
    }
    out
}

/// The blocks of `spec` with geometry placed as [`simulate`] places it around the nominal
/// robot `phi` (or as the setup guesses it), appended to `layout` and `phi`: the
/// constraints a plan's candidates are moved onto.
pub fn nominal_loops(
    spec: &Spec,
    model: &dyn Kinematics,
    layout: &mut Layout,
    phi: &mut Vec<f64>,
    planes: usize,
    rng: &mut dyn RngCore,
) -> Loops {
    Loops {
        blocks: spec
            .blocks
            .iter()
            .map(|b| true_block(spec, b, model, layout, phi, planes, &spec.guesses, rng))
            .collect(),
    }
}

/// Simulates a campaign for `spec` (module documentation). Deterministic for a seed.
///
/// Unless `perturb_only` names them, the perturbed parameters are those that `auto`
/// identifiability keeps for these poses at the nominal model, so that the true robot is
/// one the calibrated model can represent exactly (a perturbation of d3 beside d2 on
/// parallel axes would be invisible to first order, yet leave a second-order model error).
/// Passive constraints are met by moving random configurations onto them (Gauss–Newton on
/// the joint readings), with the constraint's noise (sigma) as the residual left. With
/// `opts.encoder`, every joint reading (calibration and validation) goes through it.
pub fn simulate(spec: &Spec, opts: &SimOptions) -> Simulated {
    let mut sim = true_readings(spec, opts);
    if let Some(e) = &opts.encoder {
        encode(&mut sim.calibration, e, &spec.limits);
        encode(&mut sim.validation, e, &spec.limits);
    }
    if let Some(g) = &opts.outliers {
        let mut rng = ChaCha8Rng::seed_from_u64(opts.seed ^ 0x6f75_746c_6965_7273);
        sim.planted_outliers = plant_outliers(spec, &mut sim.calibration, g, &mut rng);
    }
    sim
}

/// Gives `round(fraction x poses)` calibration poses, drawn at random, a gross error (a
/// broken beam, a marker swap, a pose recorded before the robot settled): where the
/// instrument reads lengths, those readings move by `size` in a random direction; on a
/// passive constraint (no reading), one joint reading moves by `size` / 1 m (rad or m).
/// Every row of a pose (its markers, its samples) gets the same error. Returns their ids.
pub fn plant_outliers(spec: &Spec, poses: &mut [PoseRecord], g: &GrossErrors, rng: &mut dyn RngCore) -> Vec<String> {
    let (mut ids, mut blocks): (Vec<String>, Vec<usize>) = (Vec::new(), Vec::new());
    let mut seen = std::collections::HashSet::new();
    for p in poses.iter() {
        if seen.insert(p.id.clone()) {
            ids.push(p.id.to_string());
            blocks.push(p.block);
        }
    }
    let count = ((g.fraction.clamp(0.0, 1.0) * ids.len() as f64).round() as usize).min(ids.len());
    let mut chosen: Vec<usize> = rand::seq::index::sample(rng, ids.len(), count).into_vec();
    chosen.sort_unstable();
    let joints = poses.first().map_or(1, |p| p.q.len().max(1));
    // One error per chosen pose: reading moves (length components) or one joint's move.
    let mut errors = std::collections::HashMap::new();
    for &i in &chosen {
        let block = &spec.blocks[blocks[i]];
        let kinds = block.kind.reading_noise();
        let lengths: Vec<usize> = (0..kinds.len()).filter(|&j| kinds[j] == Quantity::Length).collect();
        let error = if lengths.is_empty() {
            let sign = if rng.next_u32() % 2 == 0 { 1.0 } else { -1.0 };
            (Vec::new(), Some(((rng.next_u32() as usize) % joints, sign * g.size)))
        } else {
            let dir: Vec<f64> = lengths.iter().map(|_| unit(rng)).collect();
            let norm = dir.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-12);
            let mut dx = vec![0.0; kinds.len()];
            for (&j, d) in lengths.iter().zip(&dir) {
                dx[j] = g.size * d / norm;
            }
            (dx, None)
        };
        errors.insert(ids[i].clone(), error);
    }
    for p in poses.iter_mut() {
        if let Some((dx, joint)) = errors.get(p.id.as_str()) {
            match joint {
                Some((j, v)) => p.q[*j] += v,
                None => p.reading = spec.blocks[p.block].kind.perturb(&p.reading, dx),
            }
        }
    }
    chosen.into_iter().map(|i| ids[i].clone()).collect()
}

/// [`simulate`] before the encoders.
fn true_readings(spec: &Spec, opts: &SimOptions) -> Simulated {
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let (model, mut layout) = spec.robot.build();
    let model = &*model;
    if spec.blocks.first().is_some_and(|b| b.kind.equations() == 0) {
        // The Jacobian method's data: every robot parameter perturbed (the method derives
        // them all), the tool's orientation aside.
        let names = layout
            .params
            .iter()
            .filter(|p| !matches!(p.group, Group::Tool(_)) || p.quantity == Quantity::Length)
            .filter(|p| p.group != Group::Extra)
            .map(|p| p.name.clone())
            .collect();
        let truth = perturbed_truth(
            spec,
            &layout,
            &SimOptions {
                perturb_only: Some(names),
                ..opts.clone()
            },
            &mut rng,
        );
        let truth = with_overrides(&layout, truth, &opts.truth);
        return statics::campaign(spec, opts, layout, truth, &mut rng);
    }
    let mut truth = perturbed_truth(
        spec,
        &layout,
        &SimOptions {
            perturb_only: Some(vec![]),
            ..opts.clone()
        },
        &mut rng,
    );
    let loops = Loops {
        blocks: spec
            .blocks
            .iter()
            .map(|b| true_block(spec, b, model, &mut layout, &mut truth, opts.planes, &opts.geometry, &mut rng))
            .collect(),
    };
    let mut chosen = opts.clone();
    if chosen.perturb_only.is_none() {
        let probe = draw(
            spec,
            model,
            &loops,
            &truth,
            Configurations::Random(opts.poses.clamp(10, 300)),
            false,
            &mut rng,
        );
        // Judged off any singular point of the parametrisation (a zero reflector radius
        // would hide the planar arm's dth3 from the perturbation).
        chosen.perturb_only = identifiable_names(spec, model, &loops, &layout, &model.regular_point(&truth), &probe);
    }
    let robot_only = Layout {
        params: layout.params[..model.num_params()].to_vec(),
    };
    let perturbed = perturbed_truth(spec, &robot_only, &chosen, &mut rng);
    for (k, p) in robot_only.params.iter().enumerate() {
        if p.group != Group::Base || spec.base_known {
            truth[k] = perturbed[k];
        }
    }
    let truth = with_overrides(&layout, truth, &opts.truth);
    let swept = (opts.configurations.is_none() && spec.options.estimator.sweeps()).then(|| sweep_configurations(&spec.limits, opts.poses));
    let configs = match (&opts.configurations, &swept) {
        (Some(list), _) => Configurations::Given(list),
        (None, Some((list, _))) => Configurations::Given(list),
        (None, None) => Configurations::Random(opts.poses),
    };
    // Repeated samples of instrument readings (constraints have none to repeat).
    let repeat = opts.samples > 1 && !opts.noise_free && loops.blocks.iter().all(|b| b.kind.end_joint().sensed > 0);
    let mut calibration = draw(spec, model, &loops, &truth, configs, !opts.noise_free && !repeat, &mut rng);
    if let (Some(a), false) = (&opts.accuracy, opts.noise_free) {
        with_accuracy(&loops, &mut calibration, a, &mut rng);
    }
    if repeat {
        calibration = repeated_samples(spec, &loops, &calibration, opts.samples, &mut rng);
    }
    if let Some((_, joints)) = &swept {
        for p in &mut calibration {
            p.joint =
                p.id.parse::<usize>()
                    .ok()
                    .and_then(|i| joints.get(i.wrapping_sub(1)).map(|&j| j as u16));
        }
    }
    let validation = draw(
        spec,
        model,
        &loops,
        &truth,
        Configurations::Random(opts.validation_poses),
        opts.validation_noise,
        &mut rng,
    );
    let true_robot = spec.robot.with_values(&robot_only, &truth[..model.num_params()]);
    Simulated {
        layout,
        truth,
        true_robot,
        calibration,
        validation,
        planted_outliers: Vec::new(),
    }
}

/// `k` noisy samples of each noise-free pose of `records` (instrument readings and joint
/// readings), sharing its id, in order.
fn repeated_samples(spec: &Spec, loops: &Loops, records: &[PoseRecord], k: usize, rng: &mut dyn RngCore) -> Vec<PoseRecord> {
    let mut out = Vec::with_capacity(records.len() * k);
    let mut start = 0;
    while start < records.len() {
        let end = (start..records.len())
            .find(|&i| records[i].id != records[start].id)
            .unwrap_or(records.len());
        let group = &records[start..end];
        let block = &loops.blocks[group[0].block];
        for _ in 0..k {
            let q: Vec<f64> = group[0].q.iter().zip(&spec.joint_sigma).map(|(v, s)| v + s * unit(rng)).collect();
            let line = out.len() / group.len() + 2;
            for r in group {
                out.push(PoseRecord {
                    q: q.as_slice().into(),
                    reading: noisy(block, &r.reading, rng),
                    line: line as u32,
                    ..r.clone()
                });
            }
        }
        start = end;
    }
    out
}

/// Each record's reading moved by one draw of the instrument's accuracy `noise`.
fn with_accuracy(loops: &Loops, records: &mut [PoseRecord], noise: &Noise, rng: &mut dyn RngCore) {
    for r in records {
        let block = &loops.blocks[r.block];
        if block.kind.end_joint().sensed == 0 {
            continue;
        }
        let dx: Vec<f64> = block.kind.reading_noise().iter().map(|&q| noise.of(q) * unit(rng)).collect();
        r.reading = block.kind.perturb(&r.reading, &dx);
    }
}

/// `truth` with the named values of `overrides` in place.
fn with_overrides(layout: &Layout, mut truth: Vec<f64>, overrides: &[(String, f64)]) -> Vec<f64> {
    for (name, v) in overrides {
        if let Some(k) = layout.index_of(name) {
            truth[k] = *v;
        }
    }
    truth
}

/// The joint readings of `records` through `encoder`.
fn encode(records: &mut [PoseRecord], encoder: &Encoder, limits: &[(f64, f64)]) {
    for r in records {
        for (q, &l) in r.q.iter_mut().zip(limits) {
            *q = encoder.read(*q, l);
        }
    }
}

/// Share of each joint's range that a simulated sweep covers (centred in the range).
pub const SWEEP_RANGE: f64 = 0.8;

/// Configurations of a circle point analysis: each joint in turn sweeps [`SWEEP_RANGE`] of
/// its range in `total / n` steps (at least 5) while the others stay at mid-range. Returns
/// the configurations (block 0) and each one's moving joint.
pub fn sweep_configurations(limits: &[(f64, f64)], total: usize) -> (Vec<(usize, Vec<f64>)>, Vec<usize>) {
    let n = limits.len();
    let per = (total / n.max(1)).max(5);
    let home: Vec<f64> = limits.iter().map(|&(lo, hi)| 0.5 * (lo + hi)).collect();
    let (mut configs, mut joints) = (Vec::new(), Vec::new());
    for (j, &(lo, hi)) in limits.iter().enumerate() {
        let half = 0.5 * SWEEP_RANGE * (hi - lo);
        for k in 0..per {
            let mut q = home.clone();
            q[j] = home[j] - half + 2.0 * half * k as f64 / (per - 1) as f64;
            configs.push((0, q));
            joints.push(j);
        }
    }
    (configs, joints)
}

/// Names of the parameters `auto` keeps at `phi` for the poses' joint readings.
fn identifiable_names(
    spec: &Spec,
    model: &dyn Kinematics,
    loops: &Loops,
    layout: &Layout,
    phi: &[f64],
    poses: &[PoseRecord],
) -> Option<Vec<String>> {
    let cand = candidates(&spec.options, &*spec.robot, loops, layout).ok()?;
    let auto = Options {
        selection: Selection::Auto,
        ..spec.options.clone()
    };
    let (free, _) = identify(&auto, model, loops, layout, poses, phi, &cand).ok()?;
    Some(free.iter().map(|&k| layout.params[k].name.clone()).collect())
}

/// Configurations over which a Monte Carlo measures the calibrated model's accuracy.
pub const ACCURACY_CONFIGURATIONS: usize = 200;

/// One parameter's scatter over a Monte Carlo.
#[derive(Debug, Clone, PartialEq)]
pub struct Scatter {
    /// Parameter name.
    pub name: String,
    /// RMS over runs of estimate - truth (SI).
    pub observed: f64,
    /// Mean over runs of the reported standard error (SI).
    pub reported: f64,
    /// Runs in which the parameter was identified.
    pub runs: usize,
}

/// The result of [`monte_carlo`].
#[derive(Debug, Clone, PartialEq)]
pub struct MonteCarlo {
    /// Runs that calibrated.
    pub runs: usize,
    /// Runs whose calibration failed (bad data, not converged).
    pub failed: usize,
    /// Per identified parameter, in the first run's order.
    pub parameters: Vec<Scatter>,
    /// RMS over runs of the validation error after calibration (m).
    pub validation_rms: f64,
    /// RMS over runs and over [`ACCURACY_CONFIGURATIONS`] configurations within the joint
    /// limits of the calibrated model's tool-point error against the true robot (m), in the
    /// measurement frame where the loop sees the base, in the robot's frame where it does not.
    pub position_rms: f64,
    /// Mean over runs of the variance factor.
    pub variance_factor: f64,
}

/// One Monte Carlo run: (name, estimate - truth, reported std) per identified parameter,
/// the validation error, the variance factor and the mean squared tool-point error.
struct Run {
    errors: Vec<(String, f64, f64)>,
    validation: f64,
    variance_factor: f64,
    position_sq: f64,
}

/// Repeats the campaign of `opts` `runs` times (seeds `opts.seed`, `opts.seed + 1`, ...,
/// in parallel; the result does not depend on the number of threads) and calibrates each:
/// the observed scatter of every identified parameter against its truth and reported
/// standard error, and the validation error. `tick` is called after each run.
pub fn monte_carlo(spec: &Spec, opts: &SimOptions, runs: usize, tick: &(dyn Fn() + Sync)) -> MonteCarlo {
    use crate::calibrate::calibrate;
    use crate::campaign::Campaign;
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed ^ 0xacc);
    let configs: Vec<Vec<f64>> = (0..ACCURACY_CONFIGURATIONS).map(|_| random_q(&spec.limits, &mut rng)).collect();
    let outcomes: Vec<Option<Run>> = (0..runs)
        .into_par_iter()
        .map(|r| {
            let o = SimOptions {
                seed: opts.seed.wrapping_add(r as u64),
                ..opts.clone()
            };
            let sim = simulate(spec, &o);
            let out = calibrate(spec, &Campaign::of(sim.calibration), Some(&Campaign::of(sim.validation)))
                .ok()
                .filter(|c| c.solve.converged)
                .map(|c| {
                    let errs = c
                        .free
                        .iter()
                        .map(|&k| (c.layout.params[k].name.clone(), c.estimate[k] - sim.truth[k], c.std[k]))
                        .collect();
                    let v = c.validation.as_ref().map_or(f64::NAN, |v| v.1.rms);
                    let n = c.model.num_params();
                    // A base the loop cannot see (a constraint's) is compared in the robot's frame.
                    let mut est = c.estimate[..n].to_vec();
                    for (k, p) in c.layout.params[..n].iter().enumerate() {
                        if p.group == Group::Base && !c.free.contains(&k) {
                            est[k] = sim.truth[k];
                        }
                    }
                    let sq: f64 = configs
                        .iter()
                        .map(|q| {
                            let a = c.model.tool_frame(&est, q, 0).translation.vector;
                            let b = c.model.tool_frame(&sim.truth[..n], q, 0).translation.vector;
                            (a - b).norm_squared()
                        })
                        .sum();
                    Run {
                        errors: errs,
                        validation: v,
                        variance_factor: c.covariance.variance_factor,
                        position_sq: sq / configs.len().max(1) as f64,
                    }
                });
            tick();
            out
        })
        .collect();
    let ok: Vec<&Run> = outcomes.iter().flatten().collect();
    let names: Vec<String> = ok
        .first()
        .map(|o| o.errors.iter().map(|e| e.0.clone()).collect())
        .unwrap_or_default();
    let parameters = names
        .iter()
        .map(|n| {
            let vals: Vec<(f64, f64)> = ok
                .iter()
                .filter_map(|o| o.errors.iter().find(|e| &e.0 == n).map(|e| (e.1, e.2)))
                .collect();
            let m = vals.len().max(1) as f64;
            Scatter {
                name: n.clone(),
                observed: (vals.iter().map(|v| v.0 * v.0).sum::<f64>() / m).sqrt(),
                reported: vals.iter().map(|v| v.1).sum::<f64>() / m,
                runs: vals.len(),
            }
        })
        .collect();
    let m = ok.len().max(1) as f64;
    MonteCarlo {
        runs: ok.len(),
        failed: runs - ok.len(),
        parameters,
        validation_rms: (ok.iter().map(|o| o.validation * o.validation).sum::<f64>() / m).sqrt(),
        position_rms: (ok.iter().map(|o| o.position_sq).sum::<f64>() / m).sqrt(),
        variance_factor: ok.iter().map(|o| o.variance_factor).sum::<f64>() / m,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 12-bit encoder with 2 % linearity over [-1.5, 1.5]: readings lie on the converter's
    /// grid, within the nonlinearity's amplitude plus half a step of the truth, and follow
    /// the sine exactly at its quarter points.
    #[test]
    fn encoder_readings_are_bent_and_quantised() {
        let e = Encoder { bits: 12, linearity: 0.02 };
        let (lo, hi) = (-1.5, 1.5);
        let step = 3.0 / 4096.0;
        let amplitude = 0.01 * 3.0;
        for i in 0..=300 {
            let q = lo + 3.0 * i as f64 / 300.0;
            let r = e.read(q, (lo, hi));
            let k = (r - lo) / step;
            assert!((k - k.round()).abs() < 1e-9, "{q}: {r} off the grid");
            assert!((r - q).abs() <= amplitude + 0.5 * step + 1e-12, "{q}: {r}");
        }
        // A quarter of the range in: the full amplitude.
        let q = lo + 0.75;
        assert!((e.read(q, (lo, hi)) - (q + amplitude)).abs() <= 0.5 * step + 1e-12);
    }
}
