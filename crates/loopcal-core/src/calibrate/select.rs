//! Stage "identify": the candidate parameters of the selection, and which of them the data
//! can separate ([`crate::analysis::identifiability`]), each unidentifiable one named with
//! its reason.

use nalgebra::{DMatrix, DVector};

use super::base_motion;
use super::spec::{Options, Selection};
use crate::analysis::identifiability::{add_combinations, decide_sweep, Dropped, Why};
use crate::campaign::PoseRecord;
use crate::error::{Error, Location, Result, Source};
use crate::loops::Loops;
use crate::model::{Kinematics, RobotModel};
use crate::params::{Group, Layout, Quantity};
use crate::problem::{CalibrationProblem, Pass, GRAM_RANK_TOLERANCE};

/// An unidentifiable parameter with the reason, by name.
#[derive(Debug, Clone, PartialEq)]
pub struct Unidentifiable {
    /// Parameter index in the layout.
    pub index: usize,
    /// Human-readable reason, e.g. "d1 has no effect on the measurements" or
    /// "d1 = +1.000 base.z".
    pub reason: String,
    /// The combination of kept parameters (index, coefficient).
    pub combination: Vec<(usize, f64)>,
    /// Whether it is separable and was dropped only by the bound on standard errors.
    pub for_noise: bool,
}

/// Candidate parameters (layout indices, priority order) for the options' selection.
pub fn candidates(opts: &Options, robot: &dyn RobotModel, loops: &Loops, layout: &Layout) -> Result<Vec<usize>> {
    let loc = Location::of(Source::Setup).field("identify.parameters");
    let mut c: Vec<usize> = match &opts.selection {
        Selection::Auto => (0..layout.len()).filter(|&k| layout.params[k].group != Group::Extra).collect(),
        Selection::Offsets => (0..layout.len())
            .filter(|&k| {
                let p = &layout.params[k];
                match p.group {
                    Group::Block | Group::Base | Group::Tool(_) => true,
                    Group::Joint(i) => p.name == robot.offset_name(i),
                    Group::Extra => false,
                }
            })
            .collect(),
        Selection::List(names) => {
            let mut v = Vec::new();
            for n in names {
                match layout.index_of(n) {
                    Some(k) if !v.contains(&k) => v.push(k),
                    Some(_) => {}
                    None => {
                        return Err(Error::input(
                            loc.clone(),
                            format!("unknown parameter `{n}` (known: {})", layout.names().join(", ")),
                        ))
                    }
                }
            }
            v
        }
    };
    for e in &opts.extra {
        if let Some(k) = layout.index_of(e) {
            if !c.contains(&k) {
                c.push(k);
            }
        }
    }
    for n in &opts.fixed {
        let Some(k) = layout.index_of(n) else {
            return Err(Error::input(
                Location::of(Source::Setup).field("identify.fixed"),
                format!("unknown parameter `{n}` (known: {})", layout.names().join(", ")),
            ));
        };
        c.retain(|&f| f != k);
    }
    opts.priors.check_names(layout)?;
    for p in opts.priors.fixed(layout) {
        // A prior sigma of zero: held at its mean.
        c.retain(|&f| f != p.index);
    }
    let orientation = loops.blocks.iter().any(|b| b.kind.flags().orientation);
    if !orientation && !matches!(opts.selection, Selection::List(_)) {
        // Tool orientation cannot move a point: not a candidate of point loops only, unless
        // the user insists (then identifiability names it).
        c.retain(|&k| !(matches!(layout.params[k].group, Group::Tool(_)) && layout.params[k].quantity == Quantity::Angle));
    }
    // A parameter with a prior of its own is estimated whatever the selection (its
    // information comes from the prior at least).
    for p in &opts.priors.parameters {
        if let Some(k) = layout.index_of(&p.name).filter(|k| p.sigma > 0.0 && !c.contains(k)) {
            c.push(k);
        }
    }
    c.sort_by_key(|&k| layout.params[k].group);
    Ok(c)
}

/// Whether the loop has a length reference: a measured position or length, or a length of
/// the blocks' own geometry the user declared known (`[identify] fixed`, e.g. a calibrated
/// ball bar's length).
pub fn has_length_reference(opts: &Options, loops: &Loops, layout: &Layout) -> bool {
    loops.has_length_reference()
        || opts.fixed.iter().filter_map(|n| layout.index_of(n)).any(|k| {
            let p = &layout.params[k];
            p.group == Group::Block && p.quantity == Quantity::Length
        })
}

/// Formats "name = +1.000 other - 0.500 third".
fn combination_text(layout: &Layout, name: &str, combo: &[(usize, f64)]) -> String {
    let mut s = format!("{name} =");
    for (i, (k, c)) in combo.iter().take(4).enumerate() {
        let sign = if *c < 0.0 {
            "-"
        } else if i == 0 {
            ""
        } else {
            "+"
        };
        s += &format!(" {sign}{:.4} {}", c.abs(), layout.params[*k].name);
    }
    if combo.len() > 4 {
        s += &format!(" (+{} more)", combo.len() - 4);
    }
    s
}

/// Why a dropped candidate was dropped, in words.
fn reason(layout: &Layout, opts: &Options, index: usize, d: &Dropped, combination: &[(usize, f64)]) -> String {
    let p = &layout.params[index];
    let name = &p.name;
    match d.why {
        Why::NoEffect => format!("{name} has no effect on the measurements"),
        Why::Dependent if combination.is_empty() => format!("{name} is not separable from the other parameters"),
        Why::Dependent => combination_text(layout, name, combination),
        Why::Noise(bound) => {
            let nearest = if combination.is_empty() {
                String::new()
            } else {
                format!(
                    "; nearest combination of kept parameters: {}",
                    combination_text(layout, name, combination)
                )
            };
            format!(
                "{name} is dropped for noise, not for dependence: from the stated noise its standard error would be at least {bound:.3e} {}, above the limit {:.3e}{nearest}",
                p.quantity.unit(),
                opts.max_std.of(p.quantity)
            )
        }
    }
}

/// A split of the candidates: the free parameters, and the unidentifiable ones with their
/// reasons.
pub type Split = (Vec<usize>, Vec<Unidentifiable>);

/// The rank test alone (and, with `noise_bound`, the bound on standard errors from the
/// stated noise) on candidates `cand` (priority order) at values `phi`: the kept ones and
/// the dropped ones with their reasons.
#[allow(clippy::too_many_arguments)]
pub fn rank_select(
    opts: &Options,
    model: &dyn Kinematics,
    loops: &Loops,
    layout: &Layout,
    poses: &[PoseRecord],
    phi: &[f64],
    cand: &[usize],
    noise_bound: bool,
) -> (Vec<usize>, Vec<Unidentifiable>) {
    let scale = if noise_bound { 1.0 } else { f64::INFINITY };
    rank_select_at(opts, model, loops, layout, poses, phi, cand, &[scale])
        .0
        .pop()
        .expect("one scale")
}

/// [`rank_select`] for each of `scales`, the bounds on standard errors multiplied by it
/// (infinity: the rank test alone), from one factor of the Jacobian; with the pass over
/// the poses at `phi` it came from when that was the Gram's (for a fit starting there).
#[allow(clippy::too_many_arguments)]
fn rank_select_at(
    opts: &Options,
    model: &dyn Kinematics,
    loops: &Loops,
    layout: &Layout,
    poses: &[PoseRecord],
    phi: &[f64],
    cand: &[usize],
    scales: &[f64],
) -> (Vec<Split>, Option<Pass>) {
    let mut probe = CalibrationProblem::new(model, loops, poses, phi.to_vec(), cand.to_vec());
    // Identifiability from the triangular factor R of J: same inner products (J^T J =
    // R^T R), so the same decisions and combinations, at O(n^2) memory.
    // Only R is used (no residuals needed for Q^T r), or any S with S^T S = J^T J: the
    // Gram's square root when the tolerance is far above its rounding, else Householder
    // (not a Cholesky factor: the candidates are often rank-deficient together).
    let (r0, pass) = if opts.rank_tolerance >= GRAM_RANK_TOLERANCE {
        let (root, pass) = probe.gram_root_and_pass_at(phi);
        (root, Some(pass))
    } else {
        (probe.householder_factor_at(phi, &DVector::zeros(probe.pose_rows())).0, None)
    };
    // The user's priors are information too (seed 000, section 5): their rows below R make
    // a parameter with a prior identifiable, to its prior sigma, and exempt it from the
    // noise bound (a huge sigma adds nothing, and the rank test still drops it).
    probe.priors = opts.priors.soft(layout, cand);
    let jp = probe.prior_jacobian();
    let mut j0 = DMatrix::zeros(r0.nrows() + jp.nrows(), cand.len());
    j0.view_mut((0, 0), (r0.nrows(), cand.len())).copy_from(&r0);
    j0.view_mut((r0.nrows(), 0), (jp.nrows(), cand.len())).copy_from(&jp);
    // Many scales, few distinct outcomes: the combinations and reasons once per outcome.
    let mut outcomes: Vec<(Vec<usize>, Vec<Unidentifiable>)> = Vec::new();
    let mut which = Vec::with_capacity(scales.len());
    let bounds: Vec<Vec<f64>> = scales
        .iter()
        .map(|&scale| {
            cand.iter()
                .map(|&k| {
                    if probe.priors.iter().all(|p| p.index != k) {
                        opts.max_std.of(layout.params[k].quantity) * scale
                    } else {
                        f64::INFINITY
                    }
                })
                .collect()
        })
        .collect();
    for mut sel in decide_sweep(&j0, opts.rank_tolerance, &bounds) {
        let kept: Vec<usize> = sel.kept.iter().map(|&c| cand[c]).collect();
        if let Some(i) = outcomes.iter().position(|o| o.0 == kept) {
            which.push(i);
            continue;
        }
        add_combinations(&j0, &mut sel);
        let dropped = sel
            .dropped
            .iter()
            .map(|d| {
                let index = cand[d.candidate];
                let combination: Vec<(usize, f64)> = d.combination.iter().map(|&(c, v)| (cand[c], v)).collect();
                Unidentifiable {
                    index,
                    reason: reason(layout, opts, index, d, &combination),
                    combination,
                    for_noise: matches!(d.why, Why::Noise(_)),
                }
            })
            .collect();
        which.push(outcomes.len());
        outcomes.push((kept, dropped));
    }
    (which.into_iter().map(|i| outcomes[i].clone()).collect(), pass)
}

/// Splits the candidates into free and unidentifiable parameters at values `phi`
/// (see [`crate::analysis::identifiability`]); an explicit list with unidentifiable names
/// is an error.
pub fn identify(
    opts: &Options,
    model: &dyn Kinematics,
    loops: &Loops,
    layout: &Layout,
    poses: &[PoseRecord],
    phi: &[f64],
    cand: &[usize],
) -> Result<(Vec<usize>, Vec<Unidentifiable>)> {
    identify_with_pass(opts, model, loops, layout, poses, phi, cand).map(|(set, _)| set)
}

/// [`identify`], with the rank test's pass over the poses at `phi` when it has one (see
/// [`identify_at`]).
pub fn identify_with_pass(
    opts: &Options,
    model: &dyn Kinematics,
    loops: &Loops,
    layout: &Layout,
    poses: &[PoseRecord],
    phi: &[f64],
    cand: &[usize],
) -> Result<(Split, Option<Pass>)> {
    let (mut sets, pass) = identify_at(opts, model, loops, layout, poses, phi, cand, &[1.0])?;
    Ok((sets.pop().expect("one scale"), pass))
}

/// [`identify`] for each of `scales`, the bounds on standard errors from the stated noise
/// multiplied by it (infinity: the rank test alone): the sets the noise bound would keep
/// were the noise `1 / scale` times the stated one, from one factor of the Jacobian; with
/// the pass over the poses it came from, if any, for a fit that starts at `phi`
/// ([`CalibrationProblem::prime`]).
#[allow(clippy::too_many_arguments)]
pub fn identify_at(
    opts: &Options,
    model: &dyn Kinematics,
    loops: &Loops,
    layout: &Layout,
    poses: &[PoseRecord],
    phi: &[f64],
    cand: &[usize],
    scales: &[f64],
) -> Result<(Vec<Split>, Option<Pass>)> {
    // A constraint's own geometry (plane, line, pivot, fixture) is expressed in the robot
    // base frame, so the instrument-to-base pose cannot be separated from it; the residual
    // vector is not exactly invariant under the constraint's symmetries (only its norm is),
    // so the rank test alone would not catch every such direction.
    let base_inseparable = loops.has_own_geometry() && !loops.registers_base();
    let mut unidentifiable = Vec::new();
    let moves_base = if base_inseparable {
        base_motion::base_motions(model, phi, poses, cand)
    } else {
        vec![false; cand.len()]
    };
    let cand: Vec<usize> = cand
        .iter()
        .cloned()
        .zip(moves_base)
        .filter(|&(k, moves_base)| {
            if !base_inseparable {
                return true;
            }
            let reason = if layout.params[k].group == Group::Base {
                format!(
                    "{} is not separable from the `{}` constraint's own geometry, which is expressed in the robot base frame",
                    layout.params[k].name,
                    loops.kind_names()
                )
            } else if moves_base {
                format!(
                    "{} moves the whole arm as one rigid motion of the base, which is not separable from the `{}` constraint's own geometry (expressed in the robot base frame)",
                    layout.params[k].name,
                    loops.kind_names()
                )
            } else {
                return true;
            };
            unidentifiable.push(Unidentifiable {
                index: k,
                reason,
                combination: vec![],
                for_noise: false,
            });
            false
        })
        .map(|(k, _)| k)
        .collect();
    let held = unidentifiable;
    let (sets, pass) = rank_select_at(opts, model, loops, layout, poses, phi, &cand, scales);
    let sets = sets
        .into_iter()
        .map(|(kept, dropped)| {
            let mut unidentifiable = held.clone();
            unidentifiable.extend(dropped);
            scale_reference(opts, loops, layout, kept, unidentifiable)
        })
        .collect::<Result<Vec<_>>>()?;
    Ok((sets, pass))
}

/// Checks an explicit list, and holds a scale reference where the loop has no length
/// reference (see [`identify`]).
fn scale_reference(
    opts: &Options,
    loops: &Loops,
    layout: &Layout,
    kept: Vec<usize>,
    mut unidentifiable: Vec<Unidentifiable>,
) -> Result<(Vec<usize>, Vec<Unidentifiable>)> {
    if let Selection::List(_) = opts.selection {
        if !unidentifiable.is_empty() && (loops.has_length_reference() || !opts.guards) {
            let why: Vec<String> = unidentifiable.iter().map(|u| u.reason.clone()).collect();
            return Err(Error::unsolvable(
                Location::of(Source::Setup).field("identify.parameters"),
                format!(
                    "unobservable parameters in these data: {}; remove them or use \"auto\"",
                    why.join("; ")
                ),
            ));
        }
    }
    let mut kept = kept;
    // Without a length reference the loop cannot see the overall scale: hold the longest
    // identifiable robot length (the scale reference; for a URDF origin correction, the
    // longest origin coordinate it corrects) at nominal, so that the fit cannot
    // slide along the scale direction toward the zero-length solution.
    if !has_length_reference(opts, loops, layout) && opts.guards {
        let reference = kept
            .iter()
            .cloned()
            .filter(|&k| matches!(layout.params[k].group, Group::Joint(_)) && layout.params[k].quantity == Quantity::Length)
            // A length with a prior is held by it (every length with one: the priors hold
            // the scale).
            .filter(|&k| opts.priors.of(layout, k).is_none())
            .max_by(|&a, &b| {
                let carried = |k: usize| (layout.params[k].nominal + layout.params[k].length_offset).abs();
                carried(a).total_cmp(&carried(b))
            });
        if let Some(k) = reference {
            unidentifiable.push(Unidentifiable {
                index: k,
                reason: format!(
                    "{} is held at nominal as the scale reference: the `{}` loop has no length reference, so every length is estimated relative to it",
                    layout.params[k].name,
                    loops.kind_names()
                ),
                combination: vec![],
                for_noise: false,
            });
            kept.retain(|&c| c != k);
        }
    }
    Ok((kept, unidentifiable))
}
