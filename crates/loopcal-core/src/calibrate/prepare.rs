//! Stage "prepare": the model and its parameter layout, the registration of an unknown
//! instrument pose (Kabsch, from the nominal predictions), and every block's own geometry
//! with start values (user guesses, else fitted to the nominal predictions); the poses are
//! checked against their blocks.

use std::sync::Arc;

use nalgebra::{Isometry3, Vector3};

use super::spec::{BlockSpec, Spec};
use crate::campaign::{Campaign, PoseRecord};
use crate::error::{Error, Location, Result, Source};
use crate::geometry::register::{register, weakest_rotation, RegistrationError};
use crate::loops::{Block, Closure, Local, Loops, OwnSlot, Reading};
use crate::model::{Frame6, Kinematics};
use crate::params::{Group, Layout};

/// The model, layout and loops of a campaign, with start values.
pub struct Prepared {
    /// The kinematic model.
    pub model: Arc<dyn Kinematics>,
    /// Parameter layout; `nominal` holds the start values (registered base when unknown).
    pub layout: Layout,
    /// The blocks with their own geometry.
    pub loops: Loops,
    /// Whether the base was registered from the data.
    pub base_registered: bool,
}

/// A block without calibration poses: its geometry is unknown, and it is never evaluated
/// (poses that would need it are refused).
#[derive(Debug)]
struct Unattached(usize);

impl Closure for Unattached {
    fn evaluate(&self, _phi: &[f64], _frame: &Isometry3<f64>, _r: &Reading, lever: f64) -> Local {
        let mut l = Local::new(self.0, lever);
        l.r[..self.0].fill(f64::NAN);
        l
    }
}

/// Registers the nominal model's tool points onto the measured ones and returns the base
/// frame (measurement frame -> robot base). Degenerate data are refused by
/// [`registration_degeneracy`].
pub fn register_base(spec: &Spec, model: &dyn Kinematics, loops: &Loops, layout: &Layout, poses: &[PoseRecord]) -> Result<Frame6> {
    // Model points with an identity base.
    let mut phi0 = layout.nominal();
    for (k, p) in layout.params.iter().enumerate() {
        if p.group == Group::Base {
            phi0[k] = 0.0;
        }
    }
    let (mut a, mut b) = (Vec::with_capacity(poses.len()), Vec::with_capacity(poses.len()));
    let mut sigma = f64::INFINITY;
    let ws = model.workspace(&phi0);
    let measures = |p: &PoseRecord| loops.block(p).kind.measured_point(&p.reading);
    for p in poses {
        if let Some(m) = measures(p) {
            a.push(ws.frame_dirs(&p.q, p.dirs, p.tool).translation.vector);
            b.push(m);
            sigma = sigma.min(loops.block(p).noise.sigma);
        }
    }
    let data = Location::of(Source::Calibration);
    let refuse = |shape: String| {
        // The poses registered, copied for the message only.
        let used: Vec<PoseRecord> = poses.iter().filter(|p| measures(p).is_some()).cloned().collect();
        let moving = super::hazards::still::moving_text(&used, &spec.joint_sigma, &spec.robot.joint_columns());
        Error::unsolvable(
            data.clone(),
            format!(
                "degenerate data: the nominal tool points of the {} poses {shape} ({moving}), so the unknown instrument pose cannot be registered: give it in [robot.base], or add poses that spread the tool points off a line",
                a.len()
            ),
        )
    };
    let t = match register(&a, &b) {
        Ok(t) => t,
        Err(RegistrationError::TooFewPoints(n)) => {
            return Err(Error::unsolvable(
                data,
                format!("{n} poses are too few to register the unknown instrument pose (need at least 3)"),
            ))
        }
        Err(RegistrationError::Collinear) => return Err(refuse("lie on one line or coincide".to_string())),
    };
    if let Some(shape) = registration_degeneracy(&a, &b, sigma, spec.options.max_std.angle) {
        return Err(refuse(shape));
    }
    Ok(Frame6::from_isometry(&t))
}

/// A direction component as printed to four decimals, without "-0.0000".
fn tidy(v: f64) -> f64 {
    if v.abs() < 5e-5 {
        0.0
    } else {
        v
    }
}

/// Points whose weakest rotational inertia is below this share of their largest are
/// elongated: their RMS distance from their line is below a tenth of their RMS spread.
pub const ELONGATED: f64 = 1e-2;

/// Whether the model points `a` leave a rotation of the registration undetermined because
/// of their shape: with the stated noise `sigma` per coordinate of the measured points `b`
/// (at least the round-off of their coordinates), the rotation about the axis of the
/// weakest rotational inertia λ of `a` ([`weakest_rotation`]) is determined at best to
/// sigma / sqrt(λ) (the Cramér–Rao bound). The points are refused when that exceeds
/// `max_angle` (`auto`'s bound on the standard error of an angle, 0.01 rad by default) and
/// either they coincide within the noise or they are elongated ([`ELONGATED`]): then the
/// geometry, not the noise alone, is at fault (a few noisy poses spread in space are the
/// identification's business). The stated noise, not the registration's residuals, sets
/// the scale, so gross errors in readings do not pass for degenerate geometry. Returns how
/// the points lie.
pub fn registration_degeneracy(a: &[Vector3<f64>], b: &[Vector3<f64>], sigma: f64, max_angle: f64) -> Option<String> {
    let n = a.len();
    let magnitude = b.iter().map(|m| m.amax()).fold(0.0, f64::max);
    let s = (if sigma.is_finite() { sigma } else { 0.0 }).max(4.0 * f64::EPSILON * magnitude);
    let (inertia, axis, top) = weakest_rotation(a);
    // The line's direction, signed so that its largest component is positive.
    let axis = if axis[axis.iamax()] < 0.0 { -axis } else { axis };
    let uncertainty = s / inertia.sqrt();
    let centre = a.iter().sum::<Vector3<f64>>() / n.max(1) as f64;
    let spread = (a.iter().map(|p| (p - centre).norm_squared()).sum::<f64>() / n.max(1) as f64).sqrt();
    if uncertainty <= max_angle || (spread > s && inertia > ELONGATED * top) {
        return None;
    }
    let off = (inertia / n.max(1) as f64).sqrt();
    Some(if spread <= s {
        format!("coincide (RMS spread {spread:.2e} m, against a noise of {s:.2e} m)")
    } else {
        format!(
            "lie nearly on one line (direction [{:.4}, {:.4}, {:.4}] in the robot base frame, RMS distance {off:.2e} m from it), which determines a rotation about it only to {uncertainty:.2e} rad (above the {max_angle:.2e} rad `auto` allows an angle)",
            tidy(axis.x),
            tidy(axis.y),
            tidy(axis.z)
        )
    })
}

/// The blocks of `specs` without own geometry yet (closures that are never evaluated).
pub fn unattached(specs: &[BlockSpec]) -> Loops {
    Loops {
        blocks: specs
            .iter()
            .map(|s| Block {
                name: s.name.clone(),
                kind: s.kind,
                noise: s.noise,
                own: Vec::new(),
                tool_length: 0.1,
                closure: Arc::new(Unattached(s.kind.equations())),
            })
            .collect(),
    }
}

/// Appends a block's own parameters to the layout (guesses, else start values fitted to
/// the predictions of `phi`) and builds its closure.
fn attach(spec: &Spec, model: &dyn Kinematics, layout: &mut Layout, block: &mut Block, poses: &[&PoseRecord]) -> Result<()> {
    let phi = layout.nominal();
    let ws = model.workspace(&phi);
    let data: Vec<(Isometry3<f64>, &Reading)> = poses.iter().map(|p| (ws.frame_dirs(&p.q, p.dirs, p.tool), &p.reading)).collect();
    let mut own = Vec::new();
    for p in block.kind.start(&data) {
        if layout.index_of(&p.name).is_some() {
            return Err(Error::input(
                Location::of(Source::Setup).field("measurement.blocks"),
                format!(
                    "two blocks define the parameter `{}`: give each kind of constraint one block",
                    p.name
                ),
            ));
        }
        let v = spec.guesses.iter().find(|g| g.0 == p.name).map_or(p.value, |g| g.1);
        let name = p.name.clone();
        let index = layout.push(p.name, v, p.quantity, Group::Block);
        own.push(OwnSlot { index, name });
    }
    block.closure = Arc::from(block.kind.closure(&own, &layout.nominal()));
    block.own = own.into_iter().map(|s| s.index).collect();
    Ok(())
}

/// Length of the first tool (from the flange, at q = 0), at least 5 cm: the lever of
/// angular rows.
pub fn tool_length(model: &dyn Kinematics, phi: &[f64]) -> f64 {
    let q0 = vec![0.0; model.num_joints()];
    let t: Vector3<f64> = model.tool_frame(phi, &q0, 0).translation.vector - model.flange_frame(phi, &q0).translation.vector;
    t.norm().max(0.05)
}

/// Checks every pose of `poses` against the loops (`source` names the data at fault).
pub fn check_poses(loops: &Loops, poses: &[PoseRecord], source: Source) -> Result<()> {
    loops.check(poses).map_err(|(i, message, column)| {
        let mut loc = Location::of(source);
        if poses[i].line > 0 {
            loc = loc.line(poses[i].line());
        }
        if let Some(c) = column {
            loc = loc.field(c);
        }
        Error::input(loc, message)
    })
}

/// Stage "prepare" (module documentation).
pub fn prepare(spec: &Spec, calib: &Campaign, valid: Option<&Campaign>) -> Result<Prepared> {
    prepare_with(spec, calib, valid, true)
}

/// [`prepare`], registering an unknown instrument pose only when `register` (an estimator
/// that derives the base itself does not need it).
pub fn prepare_with(spec: &Spec, calib: &Campaign, valid: Option<&Campaign>, register: bool) -> Result<Prepared> {
    let (model, mut layout) = spec.robot.build();
    let mut loops = unattached(&spec.blocks);
    let registers = loops.registers_base() && register;
    let base_registered = !spec.base_known && registers;
    if let Some(b) = spec.blocks.iter().find(|b| b.kind.flags().needs_base) {
        if !spec.base_known && !registers {
            return Err(Error::input(
                Location::of(Source::Setup).field("robot.base"),
                format!(
                    "a `{}` measurement needs the instrument's approximate pose in [robot.base] (it cannot be registered from its readings)",
                    b.kind.name()
                ),
            ));
        }
    }
    // Block indices first (the blocks have no geometry yet to check readings against).
    for (set, source) in std::iter::once((calib, Source::Calibration)).chain(valid.map(|v| (v, Source::Validation))) {
        check_poses(&loops, &set.poses, source)?;
    }
    if base_registered {
        let f = register_base(spec, &*model, &loops, &layout, &calib.poses)?;
        for (name, v) in ["base.x", "base.y", "base.z", "base.roll", "base.pitch", "base.yaw"]
            .iter()
            .zip(f.xyz.iter().chain(f.rpy.iter()))
        {
            if let Some(k) = layout.index_of(name) {
                layout.params[k].nominal = *v;
            }
        }
    }
    let lever = tool_length(&*model, &layout.nominal());
    for (b, block) in loops.blocks.iter_mut().enumerate() {
        block.tool_length = lever;
        let own_poses: Vec<&PoseRecord> = calib.poses.iter().filter(|p| p.block == b).collect();
        if !block.kind.flags().own_geometry {
            block.closure = Arc::from(block.kind.closure(&[], &layout.nominal()));
            continue;
        }
        if own_poses.is_empty() {
            if valid.is_some_and(|v| v.poses.iter().any(|p| p.block == b)) {
                return Err(Error::unsolvable(
                    Location::of(Source::Validation),
                    format!(
                        "the `{}` block has validation poses but no calibration poses, so its own geometry cannot be estimated",
                        block.name
                    ),
                ));
            }
            continue;
        }
        attach(spec, &*model, &mut layout, block, &own_poses)?;
        let m = own_poses.len() * block.equations();
        let own_count = block.own.len();
        if own_count > 0 && m <= own_count {
            return Err(Error::unsolvable(
                Location::of(Source::Calibration),
                format!(
                    "too few poses for the `{}` block's own geometry: {} poses give {m} equations for its {own_count} parameters",
                    block.kind.name(),
                    own_poses.len()
                ),
            ));
        }
    }
    check_poses(&loops, &calib.poses, Source::Calibration)?;
    if let Some(v) = valid {
        check_poses(&loops, &v.poses, Source::Validation)?;
    }
    Ok(Prepared {
        model,
        layout,
        loops,
        base_registered,
    })
}
