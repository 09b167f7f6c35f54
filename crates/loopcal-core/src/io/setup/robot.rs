//! The `[robot]` table: a DH/MDH table (`convention`, `[[robot.joints]]`) or a URDF chain
//! (`urdf`, `base_link`, `tip_link`), with base and tool frames (`tool`, or `tool1`,
//! `tool2`, ... per marker) and joint limits.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::{finite, Units};
use crate::error::{Error, Location, Result};
use crate::io::toml_errors::read_text;
use crate::io::urdf::parse_chain;
use crate::model::gravity::PointMass;
use crate::model::serial::{Convention, DhRow, SerialArm};
use crate::model::termed_arm::{term_names, JointTerms, TermedArm, TERMS};
use crate::model::termed_urdf::{urdf_term_names, TermedUrdfArm};
use crate::model::urdf_arm::UrdfArm;
use crate::model::urdf_chain::UrdfJointKind;
use crate::model::{Frame6, JointType, RobotModel};

#[derive(Deserialize)]
pub(super) struct RawRobot {
    pub(super) name: Option<String>,
    convention: Option<String>,
    #[serde(default)]
    joints: Vec<RawJoint>,
    pub(super) base: Option<RawFrame>,
    tool: Option<RawFrame>,
    urdf: Option<String>,
    base_link: Option<String>,
    tip_link: Option<String>,
    /// `planar3` for the planar arm of seed 002 (else a DH table or a URDF chain).
    model: Option<String>,
    /// The planar arm's nominal l1, l2, l3.
    lengths: Option<Vec<f64>>,
    /// The planar arm's angle offsets (a calibrated setup's dth folded in).
    offsets: Option<Vec<f64>>,
    /// The planar arm's limits per angle.
    limits: Option<Vec<Vec<f64>>>,
    /// Point masses for joint compliance (`[[robot.masses]]`).
    #[serde(default)]
    masses: Vec<RawMass>,
    /// A URDF robot's joint terms by joint name (`[robot.joint_terms.J]`: `gear_ratio`,
    /// `ecc`, `compliance`, `backlash`, as a DH row has them).
    joint_terms: Option<toml::Table>,
    /// `tool1`, `tool2`, ... (checked by name after parsing).
    #[serde(flatten)]
    other: toml::Table,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawJoint {
    #[serde(rename = "type")]
    kind: String,
    #[serde(default)]
    a: f64,
    #[serde(default)]
    alpha: f64,
    #[serde(default)]
    d: f64,
    #[serde(default)]
    theta: f64,
    #[serde(default)]
    gain: f64,
    limits: Option<[f64; 2]>,
    /// Gear ratio N of the eccentricity harmonic (default 1).
    gear_ratio: Option<f64>,
    /// Eccentricity amplitudes [s, c] (setup angle unit), as a calibrated setup writes them.
    ecc: Option<[f64; 2]>,
    /// Compliance (rad per N m; m per N on a prismatic joint), as a calibrated setup
    /// writes it.
    compliance: Option<f64>,
    /// Backlash (setup angle unit; length unit on a prismatic joint), as a calibrated
    /// setup writes it.
    backlash: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMass {
    link: i64,
    mass: f64,
    com: [f64; 3],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawFrame {
    xyz: Option<[f64; 3]>,
    rpy: Option<[f64; 3]>,
}

/// The robot of a setup.
pub(super) struct Robot {
    /// Its description.
    pub(super) model: Box<dyn RobotModel>,
    /// Joint limits (SI), per joint.
    pub(super) limits: Vec<(f64, f64)>,
    /// The URDF file, for a URDF robot.
    pub(super) urdf: Option<PathBuf>,
}

/// Default limits of a joint without any: a full turn, or 0.3 m of travel.
fn default_limits(t: JointType) -> (f64, f64) {
    match t {
        JointType::Revolute => (-std::f64::consts::PI, std::f64::consts::PI),
        JointType::Prismatic => (0.0, 0.3),
    }
}

fn frame(f: &Option<RawFrame>, name: &str, units: &Units, path: &Path) -> Result<Frame6> {
    let mut out = Frame6::default();
    if let Some(f) = f {
        if let Some(xyz) = f.xyz {
            for (o, x) in out.xyz.iter_mut().zip(xyz) {
                *o = finite(path, &format!("robot.{name}.xyz"), x)? * units.length;
            }
        }
        if let Some(rpy) = f.rpy {
            for (o, x) in out.rpy.iter_mut().zip(rpy) {
                *o = finite(path, &format!("robot.{name}.rpy"), x)? * units.angle;
            }
        }
    }
    Ok(out)
}

/// Checks the `[identify] extra` names against what the robot can add.
fn check_extra(extra: &[String], allowed: &[String], path: &Path) -> Result<()> {
    for (k, e) in extra.iter().enumerate() {
        if !allowed.contains(e) {
            let expected = match allowed {
                [] => "this robot has no extra parameters".to_string(),
                [one] => format!("expected {one}"),
                [first, .., last] => format!("expected {first} ... {last}"),
            };
            return Err(Error::input(
                Location::file(path).field(format!("identify.extra[{}]", k + 1)),
                format!("unknown extra parameter `{e}` ({expected})"),
            ));
        }
    }
    Ok(())
}

/// Parses `[robot]` (`extra`: the `[identify] extra` names, which add joint gains).
pub(super) fn parse(raw: &RawRobot, units: &Units, markers: &[usize], extra: &[String], dir: &Path, path: &Path) -> Result<Robot> {
    let loc = |field: &str| Location::file(path).field(field);
    for key in raw.other.keys() {
        let ok = key
            .strip_prefix("tool")
            .and_then(|k| k.parse::<usize>().ok())
            .is_some_and(|k| k >= 1);
        if !ok {
            return Err(Error::input(
                loc(&format!("robot.{key}")),
                format!("unknown field `{key}` in [robot]"),
            ));
        }
    }
    let base = frame(&raw.base, "base", units, path)?;
    if !raw.masses.is_empty() && raw.model.is_some() {
        return Err(Error::input(
            loc("robot.masses"),
            "point masses (for `compliance{i}`) are supported on DH/MDH tables and URDF chains only",
        ));
    }
    if raw.joint_terms.is_some() && raw.urdf.is_none() {
        return Err(Error::input(
            loc("robot.joint_terms"),
            "`[robot.joint_terms]` belongs to a URDF robot (a DH table gives `gear_ratio`, `ecc`, `compliance` and `backlash` in its joint rows)",
        ));
    }
    match raw.model.as_deref() {
        Some("planar3") => return planar3(raw, base, units, markers, extra, path),
        Some(other) => {
            return Err(Error::input(
                loc("robot.model"),
                format!("unknown robot model `{other}` (expected \"planar3\", or a DH table or URDF chain without `model`)"),
            ))
        }
        None => {}
    }
    for (field, given) in [
        ("lengths", raw.lengths.is_some()),
        ("offsets", raw.offsets.is_some()),
        ("limits", raw.limits.is_some()),
    ] {
        if given {
            return Err(Error::input(
                loc(&format!("robot.{field}")),
                format!("`{field}` belongs to `model = \"planar3\"` (a DH joint gives its own `limits`)"),
            ));
        }
    }
    let tool = frame(&raw.tool, "tool", units, path)?;
    let mut tools = Vec::new();
    for &k in markers {
        let f = match raw.other.get(&format!("tool{k}")) {
            Some(v) => {
                let rf: RawFrame = v
                    .clone()
                    .try_into()
                    .map_err(|e: toml::de::Error| Error::input(loc(&format!("robot.tool{k}")), e.message().to_string()))?;
                frame(&Some(rf), &format!("tool{k}"), units, path)?
            }
            None => tool,
        };
        tools.push(f);
    }
    if let Some(u) = &raw.urdf {
        if !raw.joints.is_empty() || raw.convention.is_some() {
            return Err(Error::input(
                loc("robot.urdf"),
                "give either `urdf` or a DH table (`convention` and `joints`), not both",
            ));
        }
        let base_link = raw
            .base_link
            .as_deref()
            .ok_or_else(|| Error::input(loc("robot.base_link"), "missing: a URDF robot needs `base_link`"))?;
        let tip_link = raw
            .tip_link
            .as_deref()
            .ok_or_else(|| Error::input(loc("robot.tip_link"), "missing: a URDF robot needs `tip_link`"))?;
        let file = dir.join(u);
        // A URDF that cannot be read as text: the setup's field names it.
        let xml = read_text(&file)
            .map_err(|e| Error::input(loc("robot.urdf"), format!("cannot read the URDF file that `robot.urdf` names: {e}")))?;
        let chain = parse_chain(&xml, &file, base_link, tip_link)?;
        if chain.num_movable() == 0 {
            return Err(Error::input(
                loc("robot.tip_link"),
                "the chain from base_link to tip_link has no movable joint",
            ));
        }
        let limits = chain
            .movable()
            .map(|j| {
                j.limits.unwrap_or(default_limits(match j.kind {
                    UrdfJointKind::Prismatic => JointType::Prismatic,
                    _ => JointType::Revolute,
                }))
            })
            .collect();
        let arm = UrdfArm {
            chain,
            base,
            tools,
            tool_ids: markers.to_vec(),
        };
        let mut allowed = arm.extra_parameter_names();
        allowed.extend(urdf_term_names(&arm));
        check_extra(extra, &allowed, path)?;
        let model = urdf_terms(raw, arm, &xml, &file, units, extra, path)?;
        return Ok(Robot {
            model,
            limits,
            urdf: Some(file),
        });
    }
    let convention = match raw.convention.as_deref() {
        Some("dh") => Convention::Dh,
        Some("mdh") => Convention::Mdh,
        Some(other) => {
            return Err(Error::input(
                loc("robot.convention"),
                format!("unknown convention `{other}` (expected \"dh\" or \"mdh\")"),
            ))
        }
        None => {
            return Err(Error::input(
                loc("robot.convention"),
                "missing: give \"dh\" or \"mdh\" (or `urdf` with `base_link` and `tip_link`)",
            ))
        }
    };
    if raw.joints.is_empty() {
        return Err(Error::input(loc("robot.joints"), "the robot has no joints"));
    }
    let (ls, an) = (units.length, units.angle);
    let mut joints = Vec::new();
    let mut limits = Vec::new();
    let mut gains = Vec::new();
    let mut terms = Vec::new();
    for (i, j) in raw.joints.iter().enumerate() {
        let f = |name: &str| format!("robot.joints[{}].{name}", i + 1);
        let joint_type = match j.kind.as_str() {
            "revolute" => JointType::Revolute,
            "prismatic" => JointType::Prismatic,
            other => {
                return Err(Error::input(
                    loc(&f("type")),
                    format!("unknown joint type `{other}` (expected \"revolute\" or \"prismatic\")"),
                ))
            }
        };
        let row = DhRow {
            joint_type,
            a: finite(path, &f("a"), j.a)? * ls,
            alpha: finite(path, &f("alpha"), j.alpha)? * an,
            d: finite(path, &f("d"), j.d)? * ls,
            theta: finite(path, &f("theta"), j.theta)? * an,
            gain: finite(path, &f("gain"), j.gain)?,
        };
        if row.gain != 0.0 {
            gains.push(i);
        }
        let js = units.joint(joint_type);
        let lim = match j.limits {
            Some([lo, hi]) => {
                if !(lo.is_finite() && hi.is_finite() && lo < hi && lo.abs().max(hi.abs()) <= crate::io::MAX_MAGNITUDE) {
                    return Err(Error::input(
                        loc(&f("limits")),
                        "must be [low, high] with low < high, both finite and at most 1e9 in magnitude",
                    ));
                }
                (lo * js, hi * js)
            }
            None => default_limits(joint_type),
        };
        terms.push(joint_terms(j, i, joint_type, units, path)?);
        joints.push(row);
        limits.push(lim);
    }
    let mut arm = SerialArm {
        convention,
        joints,
        base,
        tools,
        tool_ids: markers.to_vec(),
        gains: Vec::new(),
    };
    let mut allowed = arm.extra_parameter_names();
    allowed.extend(term_names(arm.joints.len()));
    check_extra(extra, &allowed, path)?;
    for e in extra {
        if let Some(j) = e.strip_prefix("gain").and_then(|s| s.parse::<usize>().ok()) {
            if !gains.contains(&(j - 1)) {
                gains.push(j - 1);
            }
        }
    }
    gains.sort_unstable();
    arm.gains = gains;
    let masses = masses(&raw.masses, arm.joints.len(), units, path)?;
    for (k, e) in extra.iter().enumerate() {
        let field = loc(&format!("identify.extra[{}]", k + 1));
        let Some((term, j)) = term_joint(e) else {
            continue;
        };
        // The name was checked against the allowed ones: j is 1 ... n.
        let Some(j) = j.parse::<usize>().ok().and_then(|j| j.checked_sub(1)) else {
            continue;
        };
        if term == Term::Ecc && arm.joints[j].joint_type == JointType::Prismatic {
            return Err(Error::input(
                field,
                format!(
                    "`{e}`: joint {} is prismatic; gear eccentricity is modelled for revolute joints only \
                     (a prismatic joint takes `compliance{}` and `backlash{}`)",
                    j + 1,
                    j + 1,
                    j + 1
                ),
            ));
        }
        match term {
            Term::Ecc => {
                terms[j].ecc.get_or_insert([0.0; 2]);
            }
            Term::Compliance => {
                if masses.is_empty() {
                    return Err(Error::input(
                        field,
                        format!("`{e}` needs the gravity torques of point masses: give `[[robot.masses]]` (robot.masses is empty)"),
                    ));
                }
                terms[j].compliance.get_or_insert(0.0);
            }
            Term::Backlash => {
                check_direction_joint(j, field)?;
                terms[j].backlash.get_or_insert(0.0);
            }
        }
    }
    for (j, t) in terms.iter().enumerate() {
        if t.backlash.is_some() {
            check_direction_joint(j, loc(&format!("robot.joints[{}].backlash", j + 1)))?;
        }
    }
    if terms.iter().any(|t| t.compliance.is_some()) && masses.is_empty() {
        return Err(Error::input(
            loc("robot.masses"),
            "a joint has a `compliance` but [[robot.masses]] is empty (its gravity torques need the masses)",
        ));
    }
    let model: Box<dyn RobotModel> = if terms.iter().any(JointTerms::any) {
        Box::new(TermedArm { arm, terms, masses })
    } else {
        Box::new(arm)
    };
    Ok(Robot { model, limits, urdf: None })
}

/// A URDF joint's `[robot.joint_terms.J]` table.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawUrdfTerms {
    gear_ratio: Option<f64>,
    ecc: Option<[f64; 2]>,
    compliance: Option<f64>,
    backlash: Option<f64>,
}

/// The URDF arm `arm` with the joint terms of `[robot.joint_terms]` and `[identify] extra`
/// (`J.ecc.s`, `J.ecc.c`, `J.compliance`, `J.backlash`), checked; the arm itself without any.
fn urdf_terms(
    raw: &RawRobot,
    arm: UrdfArm,
    xml: &str,
    file: &Path,
    units: &Units,
    extra: &[String],
    path: &Path,
) -> Result<Box<dyn RobotModel>> {
    let loc = |field: &str| Location::file(path).field(field);
    let names = arm.joint_names();
    let types = arm.joint_types();
    let n = names.len();
    let mut terms = vec![JointTerms::default(); n];
    for (name, v) in raw.joint_terms.iter().flatten() {
        let field = format!("robot.joint_terms.{name}");
        let Some(j) = names.iter().position(|m| m == name) else {
            return Err(Error::input(
                loc(&field),
                format!(
                    "`{name}` is not a movable joint of the chain (expected one of {})",
                    names.join(", ")
                ),
            ));
        };
        let r: RawUrdfTerms = v
            .clone()
            .try_into()
            .map_err(|e: toml::de::Error| Error::input(loc(&field), e.message().to_string()))?;
        let row = RawJoint {
            kind: String::new(),
            a: 0.0,
            alpha: 0.0,
            d: 0.0,
            theta: 0.0,
            gain: 0.0,
            limits: None,
            gear_ratio: r.gear_ratio,
            ecc: r.ecc,
            compliance: r.compliance,
            backlash: r.backlash,
        };
        terms[j] = joint_terms_at(&row, &|key| format!("{field}.{key}"), types[j], units, path)?;
    }
    for (k, e) in extra.iter().enumerate() {
        let field = loc(&format!("identify.extra[{}]", k + 1));
        // The name was checked against the allowed ones: `J.term` for a joint J.
        let Some((j, term)) = names.iter().enumerate().find_map(|(j, m)| {
            let t = e.strip_prefix(m.as_str())?.strip_prefix('.')?;
            // (A joint name may itself hold dots: the rest must be a term.)
            TERMS.contains(&t).then_some((j, t))
        }) else {
            continue;
        };
        match term {
            "ecc.s" | "ecc.c" => {
                if types[j] == JointType::Prismatic {
                    return Err(Error::input(
                        field,
                        format!(
                            "`{e}`: joint `{}` is prismatic; gear eccentricity is modelled for revolute joints only \
                             (a prismatic joint takes `{}.compliance` and `{}.backlash`)",
                            names[j], names[j], names[j]
                        ),
                    ));
                }
                terms[j].ecc.get_or_insert([0.0; 2]);
            }
            "compliance" => {
                terms[j].compliance.get_or_insert(0.0);
            }
            "backlash" => {
                check_direction_joint(j, field)?;
                terms[j].backlash.get_or_insert(0.0);
            }
            _ => {}
        }
    }
    for (j, t) in terms.iter().enumerate() {
        if t.backlash.is_some() {
            check_direction_joint(j, loc(&format!("robot.joint_terms.{}.backlash", names[j])))?;
        }
    }
    if !terms.iter().any(JointTerms::any) {
        if !raw.masses.is_empty() {
            return Err(Error::input(
                loc("robot.masses"),
                "point masses serve the compliance terms, and this robot has none (name `J.compliance` in [identify] extra)",
            ));
        }
        return Ok(Box::new(arm));
    }
    let masses_given = !raw.masses.is_empty();
    let masses = if masses_given {
        masses(&raw.masses, n, units, path)?
    } else if terms.iter().any(|t| t.compliance.is_some()) {
        let m = crate::io::urdf::chain_masses(xml, file, &arm.chain)?;
        if m.iter().all(|m| m.link == 0) {
            return Err(Error::input(
                loc("robot.masses"),
                format!(
                    "a compliance term needs gravity torques, and the URDF gives no <inertial> mass beyond `{}`: give `[[robot.masses]]`",
                    arm.chain.base_link
                ),
            ));
        }
        m
    } else {
        Vec::new()
    };
    Ok(Box::new(TermedUrdfArm {
        arm,
        terms,
        masses,
        masses_given,
    }))
}

/// A joint term of `[identify] extra`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Term {
    Ecc,
    Compliance,
    Backlash,
}

/// The term an `extra` name adds and its joint (the rest of the name: `3` of `ecc3.s`),
/// `None` for names that are not joint terms (gains).
fn term_joint(e: &str) -> Option<(Term, &str)> {
    if let Some(j) = e.strip_prefix("ecc").and_then(|s| s.split_once('.')) {
        Some((Term::Ecc, j.0))
    } else if let Some(j) = e.strip_prefix("compliance") {
        Some((Term::Compliance, j))
    } else {
        e.strip_prefix("backlash").map(|j| (Term::Backlash, j))
    }
}

/// A backlash on joint `j` (0-based) needs its direction in a pose's
/// [`crate::model::Directions`].
fn check_direction_joint(j: usize, field: Location) -> Result<()> {
    if j >= crate::model::Directions::MAX_JOINTS {
        return Err(Error::input(
            field,
            format!(
                "backlash is supported on the first {} joints only (joint {})",
                crate::model::Directions::MAX_JOINTS,
                j + 1
            ),
        ));
    }
    Ok(())
}

/// A joint's `gear_ratio`, `ecc`, `compliance` and `backlash` keys (row `i`, 0-based),
/// checked.
fn joint_terms(j: &RawJoint, i: usize, joint_type: JointType, units: &Units, path: &Path) -> Result<JointTerms> {
    joint_terms_at(j, &|name| format!("robot.joints[{}].{name}", i + 1), joint_type, units, path)
}

/// A joint's term keys (`f`: the field of each key), checked.
fn joint_terms_at(j: &RawJoint, f: &dyn Fn(&str) -> String, joint_type: JointType, units: &Units, path: &Path) -> Result<JointTerms> {
    let mut t = JointTerms::default();
    if let Some(n) = j.gear_ratio {
        if !(n.is_finite() && n > 0.0) {
            return Err(Error::input(
                Location::file(path).field(f("gear_ratio")),
                format!("must be a finite number > 0, got {n}"),
            ));
        }
        t.gear_ratio = n;
    }
    if let Some([s, c]) = j.ecc {
        t.ecc = Some([finite(path, &f("ecc"), s)? * units.angle, finite(path, &f("ecc"), c)? * units.angle]);
    }
    if let Some(k) = j.compliance {
        t.compliance = Some(finite(path, &f("compliance"), k)?);
    }
    if let Some(b) = j.backlash {
        t.backlash = Some(finite(path, &f("backlash"), b)? * units.joint(joint_type));
    }
    if joint_type == JointType::Prismatic && t.ecc.is_some() {
        return Err(Error::input(
            Location::file(path).field(f("ecc")),
            "gear eccentricity is modelled for revolute joints only (a prismatic joint takes `compliance` and `backlash`)",
        ));
    }
    Ok(t)
}

/// `[[robot.masses]]` of an arm of `n` joints, checked (`com` in the setup's length unit).
fn masses(raw: &[RawMass], n: usize, units: &Units, path: &Path) -> Result<Vec<PointMass>> {
    let mut out = Vec::new();
    for (k, m) in raw.iter().enumerate() {
        let f = |name: &str| format!("robot.masses[{}].{name}", k + 1);
        if m.link < 0 || m.link as usize > n {
            return Err(Error::input(
                Location::file(path).field(f("link")),
                format!("link {} does not exist (0 = base, 1 ... {n})", m.link),
            ));
        }
        let mass = finite(path, &f("mass"), m.mass)?;
        if mass < 0.0 {
            return Err(Error::input(
                Location::file(path).field(f("mass")),
                format!("must be at least 0 kg, got {mass}"),
            ));
        }
        let mut com = [0.0; 3];
        for (o, &x) in com.iter_mut().zip(&m.com) {
            *o = finite(path, &f("com"), x)? * units.length;
        }
        out.push(PointMass {
            link: m.link as usize,
            mass,
            com: com.into(),
        });
    }
    Ok(out)
}

/// Three numbers of a planar arm's list field, in the unit `scale`, checked.
fn three(v: &[f64], field: &str, scale: f64, path: &Path) -> Result<[f64; 3]> {
    if v.len() != 3 {
        return Err(Error::input(
            Location::file(path).field(field),
            format!(
                "a planar3 arm needs 3 values (links 1, 2 and the reflector link 3), got {}",
                v.len()
            ),
        ));
    }
    let mut out = [0.0; 3];
    for (o, &x) in out.iter_mut().zip(v) {
        *o = finite(path, field, x)? * scale;
    }
    Ok(out)
}

/// `[robot] model = "planar3"`: the planar arm of seed 002 (exchange format "Heavy-load
/// planar arm").
fn planar3(raw: &RawRobot, base: Frame6, units: &Units, markers: &[usize], extra: &[String], path: &Path) -> Result<Robot> {
    let loc = |field: &str| Location::file(path).field(field);
    if !raw.joints.is_empty() || raw.convention.is_some() || raw.urdf.is_some() {
        return Err(Error::input(
            loc("robot.model"),
            "a planar3 arm is described by `lengths` (no `convention`, `joints` or `urdf`)",
        ));
    }
    if raw.tool.is_some() || !raw.other.is_empty() {
        return Err(Error::input(
            loc("robot.tool"),
            "a planar3 arm has no tool frame (its end point is the reflector)",
        ));
    }
    if markers != [1] {
        return Err(Error::input(
            loc("measurement.markers"),
            "a planar3 arm has one measured point (marker 1)",
        ));
    }
    if base.xyz[2] != 0.0 || base.rpy[0] != 0.0 || base.rpy[1] != 0.0 {
        return Err(Error::input(
            loc("robot.base"),
            "a planar3 base is in the plane: give only x, y (xyz = [x, y, 0]) and yaw (rpy = [0, 0, yaw])",
        ));
    }
    let lengths = raw
        .lengths
        .as_deref()
        .ok_or_else(|| Error::input(loc("robot.lengths"), "missing: a planar3 arm needs `lengths = [l1, l2, l3]`"))?;
    let lengths = three(lengths, "robot.lengths", units.length, path)?;
    if lengths[0] <= 0.0 || lengths[1] <= 0.0 || lengths[2] < 0.0 {
        return Err(Error::input(loc("robot.lengths"), "l1 and l2 must be positive and l3 at least 0"));
    }
    let offsets = match &raw.offsets {
        Some(o) => three(o, "robot.offsets", units.angle, path)?,
        None => [0.0; 3],
    };
    let limits = match &raw.limits {
        None => vec![default_limits(JointType::Revolute); 3],
        Some(l) => {
            if l.len() != 3 {
                return Err(Error::input(
                    loc("robot.limits"),
                    format!("a planar3 arm needs 3 limits [low, high], one per angle, got {}", l.len()),
                ));
            }
            let mut out = Vec::new();
            for (i, pair) in l.iter().enumerate() {
                let ok = pair.len() == 2 && pair.iter().all(|v| v.is_finite() && v.abs() <= crate::io::MAX_MAGNITUDE) && pair[0] < pair[1];
                if !ok {
                    return Err(Error::input(
                        loc(&format!("robot.limits[{}]", i + 1)),
                        "must be [low, high] with low < high, both finite and at most 1e9 in magnitude",
                    ));
                }
                out.push((pair[0] * units.angle, pair[1] * units.angle));
            }
            out
        }
    };
    let arm = crate::model::planar3::Planar3Arm::new(lengths, offsets, base);
    check_extra(extra, &arm.extra_parameter_names(), path)?;
    Ok(Robot {
        model: Box::new(arm),
        limits,
        urdf: None,
    })
}
