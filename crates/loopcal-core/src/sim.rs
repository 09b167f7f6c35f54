//! Synthetic calibration campaigns: a perturbed "true" robot, random poses within the
//! joint limits, measurements with the setup's noise (instrument and joint readings), and
//! noise-free validation measurements (so that validation error measures model accuracy).
//! Every loop kind supplies its own true geometry, readings and admissible poses; writing
//! a campaign to files is `io::campaign`.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::calibrate::prepare::tool_length;
use crate::calibrate::spec::{BlockSpec, Options, Selection, Spec};
use crate::calibrate::{candidates, identify};
use crate::campaign::{PoseRecord, Reading};
use crate::loops::{Block, Loops, OwnSlot};
use crate::model::{FrameDerivatives, Kinematics, RobotModel};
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
    /// Names of the parameters to perturb (`None`: those `auto` identifies for these poses
    /// at the nominal model).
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
}

fn unit(rng: &mut dyn RngCore) -> f64 {
    StandardNormal.sample(rng)
}

fn perturbed_truth(spec: &Spec, layout: &Layout, opts: &SimOptions, rng: &mut dyn RngCore) -> Vec<f64> {
    let mut truth = layout.nominal();
    let unknown_base = !spec.base_known;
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
            Quantity::Angle => opts.perturb_angle,
            Quantity::Ratio => opts.perturb_gain,
        };
        truth[k] += s * unit(rng);
    }
    truth
}

/// Draws a configuration uniformly within the joint limits.
fn random_q(limits: &[(f64, f64)], rng: &mut dyn RngCore) -> Vec<f64> {
    limits.iter().map(|&(lo, hi)| rng.random_range(lo..hi)).collect()
}

/// The true geometry of a block, chosen by its kind around the tool frame of the robot
/// `phi` at a random configuration near the middle of the limits, appended to `layout`
/// and `phi`.
#[allow(clippy::too_many_arguments)]
fn true_block(
    spec: &Spec,
    block: &BlockSpec,
    model: &dyn Kinematics,
    layout: &mut Layout,
    phi: &mut Vec<f64>,
    opts: &SimOptions,
    rng: &mut dyn RngCore,
) -> Block {
    let q0: Vec<f64> = spec
        .limits
        .iter()
        .map(|&(lo, hi)| 0.5 * (lo + hi) + 0.25 * (hi - lo) * rng.random_range(-1.0..1.0))
        .collect();
    let f0 = model.tool_frame(phi, &q0, 0);
    let mut own = Vec::new();
    for p in block.kind.simulated(&f0, opts.planes, rng) {
        own.push(OwnSlot {
            index: layout.push(p.name.clone(), p.value, p.quantity, Group::Block),
            name: p.name,
        });
        phi.push(p.value);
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
/// q <- q - J_q^+ (f(q) - eps), to whitened loop residual `eps` (the constraint's noise).
/// Returns `None` when it does not converge (the constraint is out of reach from q).
fn project(model: &dyn Kinematics, block: &Block, phi: &[f64], q: &[f64], reading: &Reading, eps: &[f64]) -> Option<Vec<f64>> {
    let mut q = q.to_vec();
    let mut d = FrameDerivatives::for_model(model);
    let pose = |q: &[f64]| PoseRecord {
        id: String::new(),
        line: 0,
        q: q.to_vec(),
        reading: reading.clone(),
        tool: 0,
        block: 0,
    };
    let ws = model.workspace(phi);
    let c = block.equations();
    let mut r = vec![0.0; c];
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
        let scale = (1.0f64).min(0.3 / step.norm().max(1e-300));
        for (qi, s) in q.iter_mut().zip(step.iter()) {
            *qi -= scale * s;
        }
    }
    None
}

/// Draws `n` configurations (with their noise-free readings, or projected onto the
/// constraint with whitened noise `noisy`) of the true model `phi`, shared out between the
/// blocks in turn.
fn draw(spec: &Spec, model: &dyn Kinematics, loops: &Loops, phi: &[f64], n: usize, noisy: bool, rng: &mut dyn RngCore) -> Vec<PoseRecord> {
    let nb = loops.blocks.len();
    let mut out = Vec::new();
    for (b, block) in loops.blocks.iter().enumerate() {
        let share = n / nb + usize::from(b < n % nb);
        let mut recs = draw_block(spec, model, block, phi, share, noisy, rng);
        for r in &mut recs {
            r.block = b;
        }
        out.extend(recs);
    }
    // Renumber rows in file order.
    let tools = model.num_tools().max(1);
    for (i, r) in out.iter_mut().enumerate() {
        r.id = (i / tools + 1).to_string();
        r.line = i / tools + 2;
    }
    out
}

/// Draws `n` poses of one block (see [`draw`]).
fn draw_block(
    spec: &Spec,
    model: &dyn Kinematics,
    block: &Block,
    phi: &[f64],
    n: usize,
    noisy_data: bool,
    rng: &mut dyn RngCore,
) -> Vec<PoseRecord> {
    let passive = block.kind.end_joint().sensed == 0;
    let mut out = Vec::new();
    let mut i = 0;
    let mut tries = 0;
    // For constraints, start near a configuration that satisfies them.
    let mut seeds: Vec<Vec<f64>> = Vec::new();
    while i < n && tries < 200 * n.max(1) {
        tries += 1;
        let mut q = random_q(&spec.limits, rng);
        let mut reading = Reading::none();
        if passive {
            reading = block.closure.constraint_reading(i);
            let c = block.equations();
            let eps: Vec<f64> = (0..c).map(|_| if noisy_data { unit(rng) } else { 0.0 }).collect();
            // Mostly from random configurations (poses spread over the constraint); from a
            // configuration already on it when random starts keep failing.
            let start = match seeds.last() {
                Some(s) if tries % 4 == 0 => s.iter().zip(&q).map(|(a, b)| a + 0.3 * (b - a)).collect(),
                _ => q.clone(),
            };
            match project(model, block, phi, &start, &reading, &eps) {
                Some(qp) => q = qp,
                None => continue,
            }
            if !block.closure.admissible(phi, &model.tool_frame(phi, &q, 0)) {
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
                let r = block.closure.reading(phi, &model.tool_frame(phi, &q, tool));
                if noisy_data {
                    noisy(block, &r, rng)
                } else {
                    r
                }
            };
            out.push(PoseRecord {
                id: (i + 1).to_string(),
                line: i + 2,
                q: q_read.clone(),
                reading: rec,
                tool,
                block: 0,
            });
        }
        i += 1;
    }
    out
}

/// Simulates a campaign for `spec` (module documentation). Deterministic for a seed.
///
/// Unless `perturb_only` names them, the perturbed parameters are those that `auto`
/// identifiability keeps for these poses at the nominal model, so that the true robot is
/// one the calibrated model can represent exactly (a perturbation of d3 beside d2 on
/// parallel axes would be invisible to first order, yet leave a second-order model error).
/// Passive constraints are met by moving random configurations onto them (Gauss–Newton on
/// the joint readings), with the constraint's noise (sigma) as the residual left.
pub fn simulate(spec: &Spec, opts: &SimOptions) -> Simulated {
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let (model, mut layout) = spec.robot.build();
    let model = &*model;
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
            .map(|b| true_block(spec, b, model, &mut layout, &mut truth, opts, &mut rng))
            .collect(),
    };
    let mut chosen = opts.clone();
    if chosen.perturb_only.is_none() {
        let probe = draw(spec, model, &loops, &truth, opts.poses.clamp(10, 300), false, &mut rng);
        chosen.perturb_only = identifiable_names(spec, model, &loops, &layout, &truth, &probe);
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
    let calibration = draw(spec, model, &loops, &truth, opts.poses, !opts.noise_free, &mut rng);
    let validation = draw(spec, model, &loops, &truth, opts.validation_poses, opts.validation_noise, &mut rng);
    let true_robot = spec.robot.with_values(&robot_only, &truth[..model.num_params()]);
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
