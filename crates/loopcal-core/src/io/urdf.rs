//! URDF files: reading the serial chain between two links ([`UrdfChain`]), a text-level
//! rewrite of joint origins for writing a calibrated URDF, and the URDF text of a DH/MDH arm.
//!
//! The chain from `base_link` to `tip_link` is found by walking from the tip up through
//! parent joints. Joint conventions follow the URDF specification
//! (<http://wiki.ros.org/urdf/XML/joint>):
//!
//! - the origin of a joint is `Trans(xyz) * Rz(yaw) * Ry(pitch) * Rx(roll)`, from the parent
//!   link frame to the joint frame; a missing `<origin>` is the identity;
//! - the axis is expressed in the joint frame; a missing `<axis>` is `(1, 0, 0)`; it is
//!   normalised, and a zero axis is an error (except on fixed joints, where it is ignored);
//! - `continuous` joints are revolute joints without limits.
//!
//! Inside the chain, `floating`, `planar` and `spherical` joints are errors, and so is a
//! movable joint with `<mimic>` (its reading is not a free coordinate). A `<mimic>` tag on a
//! fixed joint is ignored (the joint never moves), and joints outside the chain are not
//! checked at all.
//!
//! Parsing uses `urdf-rs`; a small quote- and comment-aware tag scanner of this module adds
//! line numbers to error messages and does the byte-preserving rewrite in
//! [`write_calibrated`].

use std::collections::{HashMap, HashSet};
use std::path::Path;

use nalgebra::{Isometry3, Translation3, Vector3};

use super::text::{escape_markup, shortest, LineIndex};
use super::toml_errors::read_text;
use crate::error::{Error, Location, Result};
use crate::geometry::rotation::rotation_from_rpy;
use crate::model::convert::serial_to_chain;
use crate::model::gravity::PointMass;
use crate::model::serial::SerialArm;
use crate::model::urdf_chain::{UrdfChain, UrdfJoint, UrdfJointKind};

/// Reads the URDF file at `path` and extracts the chain from `base_link` to `tip_link`
/// (see [`parse_chain`]).
pub fn load_chain(path: &Path, base_link: &str, tip_link: &str) -> Result<UrdfChain> {
    parse_chain(&read_text(path)?, path, base_link, tip_link)
}

/// Parses URDF text (`path` names it in error messages) and extracts the chain from
/// `base_link` to `tip_link`.
///
/// Errors: malformed XML or URDF; a base or tip link that does not exist; a tip that is
/// not below the base; a link that is the child of two joints, or a cycle; inside the
/// chain, a floating, planar or spherical joint, a movable joint with `<mimic>`, a zero or
/// non-finite axis, non-finite origin values, or `upper < lower`.
pub fn parse_chain(xml: &str, path: &Path, base_link: &str, tip_link: &str) -> Result<UrdfChain> {
    let doc = Document::scan(xml, path)?;
    doc.check_joints(path)?;
    let robot = doc.read_urdf(xml, path)?;
    let joint_loc = |name: &str| doc.location(path, "joint", name);
    let link_loc = |name: &str| doc.location(path, "link", name);

    // Links and the joint each link hangs from.
    let mut links = HashSet::new();
    for l in &robot.links {
        if !links.insert(l.name.as_str()) {
            return Err(Error::input(
                link_loc(&l.name),
                format!("link `{}` is declared more than once", l.name),
            ));
        }
    }
    let mut joint_names = HashSet::new();
    let mut parent_joint: HashMap<&str, &urdf_rs::Joint> = HashMap::new();
    for j in &robot.joints {
        if !joint_names.insert(j.name.as_str()) {
            return Err(Error::input(
                joint_loc(&j.name),
                format!("joint `{}` is declared more than once", j.name),
            ));
        }
        for (role, link) in [("parent", &j.parent.link), ("child", &j.child.link)] {
            if !links.contains(link.as_str()) {
                return Err(Error::input(
                    joint_loc(&j.name),
                    format!("the {role} link `{link}` of joint `{}` is not a <link> of the robot", j.name),
                ));
            }
        }
        if let Some(other) = parent_joint.insert(j.child.link.as_str(), j) {
            return Err(Error::input(
                joint_loc(&j.name),
                format!(
                    "link `{}` is the child of two joints, `{}` and `{}`; a URDF must be a tree",
                    j.child.link, other.name, j.name
                ),
            ));
        }
    }
    for (role, link) in [("base", base_link), ("tip", tip_link)] {
        if !links.contains(link) {
            return Err(Error::input(
                Location::file(path).field(format!("link `{link}`")),
                format!("the {role} link `{link}` is not a link of robot `{}`", robot.name),
            ));
        }
    }
    if base_link == tip_link {
        return Err(Error::input(
            link_loc(tip_link),
            format!("base link and tip link are the same link `{tip_link}`; the chain would be empty"),
        ));
    }

    // Walk up from the tip.
    let mut chain_rev = Vec::new();
    let mut link = tip_link;
    while link != base_link {
        let Some(j) = parent_joint.get(link) else {
            return Err(Error::input(
                link_loc(tip_link),
                format!(
                    "tip link `{tip_link}` is not below base link `{base_link}`: walking up \
                     through parent joints from `{tip_link}` ends at the root link `{link}`"
                ),
            ));
        };
        if chain_rev.len() > robot.joints.len() {
            return Err(Error::input(
                joint_loc(&j.name),
                format!("the joints above link `{tip_link}` form a cycle through joint `{}`", j.name),
            ));
        }
        chain_rev.push(*j);
        link = j.parent.link.as_str();
    }

    let joints = chain_rev
        .iter()
        .rev()
        .map(|j| convert_joint(j, joint_loc(&j.name)))
        .collect::<Result<Vec<_>>>()?;
    Ok(UrdfChain {
        robot_name: robot.name.clone(),
        base_link: base_link.to_string(),
        tip_link: tip_link.to_string(),
        joints,
    })
}

/// The point masses of a URDF robot's `<inertial>` elements that load the movable joints of
/// `chain` (as [`parse_chain`] read it from the same text): every link below `base_link`
/// along the chain and everything hanging off it (joints off the chain at their zero
/// reading), each as a [`PointMass`] of its `<mass>` at its `<origin xyz>` in the frame of
/// its segment (0: `base_link`, k: the child link of the chain's k-th movable joint, see
/// [`crate::model::gravity::urdf_axes_and_links`]). Links without mass are left out.
pub fn chain_masses(xml: &str, path: &Path, chain: &UrdfChain) -> Result<Vec<PointMass>> {
    let robot =
        urdf_rs::read_from_string(xml).map_err(|e| Error::input(Location::file(path), format!("not a valid URDF document: {e}")))?;
    let iso = |xyz: [f64; 3], rpy: [f64; 3]| Isometry3::from_parts(Translation3::from(Vector3::from(xyz)), rotation_from_rpy(rpy));
    let movable: Vec<&str> = chain.movable().map(|j| j.name.as_str()).collect();
    let mut out = Vec::new();
    // (link, segment, link frame in the segment's frame)
    let mut stack = vec![(chain.base_link.as_str(), 0usize, Isometry3::identity())];
    let mut seen = HashSet::new();
    while let Some((link, seg, t)) = stack.pop() {
        if !seen.insert(link) {
            continue;
        }
        if let Some(l) = robot.links.iter().find(|l| l.name == link) {
            let m = &l.inertial;
            let xyz = m.origin.xyz.0;
            if m.mass.value.is_finite() && m.mass.value > 0.0 && xyz.iter().all(|v| v.is_finite()) {
                out.push(PointMass {
                    link: seg,
                    mass: m.mass.value,
                    com: t * nalgebra::Point3::from(Vector3::from(xyz)).coords,
                });
            }
        }
        for j in robot.joints.iter().filter(|j| j.parent.link == link) {
            let child = if let Some(k) = movable.iter().position(|n| *n == j.name) {
                (k + 1, Isometry3::identity())
            } else {
                (seg, t * iso(j.origin.xyz.0, j.origin.rpy.0))
            };
            stack.push((j.child.link.as_str(), child.0, child.1));
        }
    }
    out.sort_by_key(|m| m.link);
    Ok(out)
}

fn convert_joint(j: &urdf_rs::Joint, loc: Location) -> Result<UrdfJoint> {
    use urdf_rs::JointType as T;
    let err = |message: String| Err(Error::input(loc.clone(), message));
    let kind = match j.joint_type {
        T::Revolute | T::Continuous => UrdfJointKind::Revolute,
        T::Prismatic => UrdfJointKind::Prismatic,
        T::Fixed => UrdfJointKind::Fixed,
        T::Floating | T::Planar | T::Spherical => {
            let t = format!("{:?}", j.joint_type).to_lowercase();
            return err(format!(
                "joint `{}` is a {t} joint; only revolute, continuous, prismatic and fixed \
                 joints are supported between the base and tip links",
                j.name
            ));
        }
    };
    if kind != UrdfJointKind::Fixed {
        if let Some(m) = &j.mimic {
            return err(format!(
                "joint `{}` mimics joint `{}`; mimic joints are not supported between the \
                 base and tip links",
                j.name, m.joint
            ));
        }
    }
    let xyz = j.origin.xyz.0;
    let rpy = j.origin.rpy.0;
    if xyz.iter().chain(&rpy).any(|v| !v.is_finite()) {
        return err(format!("joint `{}` has a non-finite <origin> (xyz {xyz:?}, rpy {rpy:?})", j.name));
    }
    let a = Vector3::from(j.axis.xyz.0);
    let norm = a.norm();
    let axis = if norm.is_finite() && norm >= 1e-12 {
        (a / norm).into()
    } else if kind == UrdfJointKind::Fixed {
        // The axis of a fixed joint means nothing (models often write "0 0 0").
        [1.0, 0.0, 0.0]
    } else {
        return err(format!(
            "joint `{}` has an unusable <axis xyz> {:?}: it must be a non-zero finite vector",
            j.name, j.axis.xyz.0
        ));
    };
    let limits = match j.joint_type {
        T::Revolute | T::Prismatic => {
            let (lo, hi) = (j.limit.lower, j.limit.upper);
            if lo.is_finite() && hi.is_finite() && hi < lo {
                return err(format!("joint `{}` has an upper limit ({hi}) below its lower limit ({lo})", j.name));
            }
            (lo.is_finite() && hi.is_finite() && lo < hi).then_some((lo, hi))
        }
        _ => None,
    };
    Ok(UrdfJoint {
        name: j.name.clone(),
        kind,
        parent: j.parent.link.clone(),
        child: j.child.link.clone(),
        xyz,
        rpy,
        axis,
        limits,
    })
}

/// Rewrites URDF text with new origins `(joint name, xyz, rpy)` for the named joints.
///
/// Works on the text: for each named `<joint>` (a child of `<robot>`; the `<joint>`
/// references inside `<transmission>` and the like are not touched), its `<origin>` child
/// is replaced by `<origin xyz="..." rpy="..."/>`, or one is inserted right after the
/// `<joint ...>` start tag (with the indentation of the joint's first child) if it had
/// none. Every other byte is unchanged: links, meshes, comments, formatting. Numbers are
/// written in Rust's shortest round-trip form, so re-parsing gives back the same `f64`s;
/// the result is re-parsed and checked before it is returned.
///
/// `path` names the source in error messages. Errors: malformed source, an unknown or
/// duplicated joint name, a joint with several `<origin>` children, non-finite values.
pub fn write_calibrated(source_xml: &str, path: &Path, new_origins: &[(String, [f64; 3], [f64; 3])]) -> Result<String> {
    let doc = Document::scan(source_xml, path)?;
    doc.check_joints(path)?;
    doc.read_urdf(source_xml, path)?;

    // (start, end, replacement) edits of the source, non-overlapping.
    let mut edits: Vec<(usize, usize, String)> = Vec::new();
    let mut seen = HashSet::new();
    for (name, xyz, rpy) in new_origins {
        let field = Location::file(path).field(format!("joint `{name}`"));
        if !seen.insert(name.as_str()) {
            return Err(Error::input(field, format!("joint `{name}` is given more than one new origin")));
        }
        if xyz.iter().chain(rpy).any(|v| !v.is_finite()) {
            return Err(Error::input(
                field,
                format!("new origin of joint `{name}` is not finite (xyz {xyz:?}, rpy {rpy:?})"),
            ));
        }
        let joints: Vec<usize> = doc.top_level("joint", name).collect();
        let ji = match joints.as_slice() {
            [] => return Err(Error::input(field, format!("there is no joint `{name}` in the URDF"))),
            [ji] => *ji,
            _ => return Err(Error::input(field, format!("joint `{name}` is declared more than once"))),
        };
        let joint = &doc.elements[ji];
        let loc = Location::file(path)
            .line(doc.line_of(joint.open.0))
            .field(format!("joint `{name}`"));
        if joint.self_closing {
            return Err(Error::input(
                loc,
                format!("joint `{name}` is an empty element; it needs <parent> and <child>"),
            ));
        }
        let tag = format!("<origin xyz=\"{}\" rpy=\"{}\"/>", fmt3(xyz), fmt3(rpy));
        let origins: Vec<&Element> = doc.children(ji).filter(|e| e.name == "origin").collect();
        match origins.as_slice() {
            [] => {
                let after = joint.open.1;
                let indent = doc
                    .children(ji)
                    .map(|e| e.open.0)
                    .min()
                    .map(|first| &source_xml[after..first])
                    .filter(|ws| ws.chars().all(char::is_whitespace))
                    .unwrap_or("");
                edits.push((after, after, format!("{indent}{tag}")));
            }
            [o] => edits.push((o.open.0, o.end, tag)),
            _ => return Err(Error::input(loc, format!("joint `{name}` has more than one <origin>"))),
        }
    }

    edits.sort_by_key(|e| e.0);
    let mut out = String::with_capacity(source_xml.len() + 64 * edits.len());
    let mut pos = 0;
    for (start, end, text) in &edits {
        out.push_str(&source_xml[pos..*start]);
        out.push_str(text);
        pos = *end;
    }
    out.push_str(&source_xml[pos..]);

    // Check: the result parses and carries exactly the new values.
    let robot = urdf_rs::read_from_string(&out).map_err(|e| {
        Error::input(
            Location::file(path),
            format!("internal error: the rewritten URDF does not parse: {e}"),
        )
    })?;
    for (name, xyz, rpy) in new_origins {
        let ok = robot
            .joints
            .iter()
            .find(|j| &j.name == name)
            .is_some_and(|j| j.origin.xyz.0 == *xyz && j.origin.rpy.0 == *rpy);
        if !ok {
            return Err(Error::input(
                Location::file(path).field(format!("joint `{name}`")),
                format!("internal error: the rewritten origin of joint `{name}` does not read back"),
            ));
        }
    }
    Ok(out)
}

/// Three numbers separated by spaces, each in the shortest form that parses back exactly.
fn fmt3(v: &[f64; 3]) -> String {
    format!("{} {} {}", shortest(v[0]), shortest(v[1]), shortest(v[2]))
}

/// A URDF document for a serial arm, such that the URDF forward kinematics
/// `base_link -> tool0` equals the arm's chain forward kinematics [`SerialArm::build`]
/// including base and tool (`tools[0]`; the identity when there is none; further tools are
/// not written).
///
/// Links `base_link`, `link1` .. `linkN`, `tool0`; joints `joint1` .. `jointN` with axis z
/// (`revolute` with limits ±pi, or `prismatic` with limits 0 .. 1 m; effort and velocity
/// limits are written as 0, i.e. unknown), and the fixed joint `tool0_joint` from `linkN`
/// to `tool0`. The joint origins (module documentation for `F_i`, `G_i`):
///
/// ```text
///     DH:   O_1 = B,      O_{i+1} = F_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i),  O_E = F_N E
///     MDH:  O_1 = B G_1,  O_i     = G_i = Rx(alpha_i) Tx(a_i) Rz(theta_i) Tz(d_i),  O_E = E
/// ```
///
/// so the frame of `joint{i}` (= `link{i}`) at q = 0 is DH frame i-1 (the frame whose z is
/// the axis of joint i), or MDH frame i (at every q). The joint offsets theta_i (and the
/// d_i of prismatic joints) are folded into these origins: a URDF reading of 0 is the
/// table's zero. URDF joints have no gain: with gains, the URDF reading of joint i is
/// `(1 + gain_i) q_i`. Joint limits are not part of a [`SerialArm`]; the ones written are
/// placeholders. Origins are written as xyz and rpy (`R = Rz(yaw) Ry(pitch) Rx(roll)`) in
/// Rust's shortest round-trip form of each `f64`.
pub fn serial_to_urdf(arm: &SerialArm, robot_name: &str) -> String {
    write_chain(&serial_to_chain(arm, robot_name))
}

/// [`serial_to_urdf`] with the table's joint limits (SI, one per joint, in table readings)
/// written as the URDF joints' limits (scaled by 1 + gain, as the readings are).
pub fn serial_to_urdf_with_limits(arm: &SerialArm, robot_name: &str, limits: &[(f64, f64)]) -> String {
    let mut chain = serial_to_chain(arm, robot_name);
    for (k, (j, &(lo, hi))) in chain.joints.iter_mut().filter(|j| j.is_movable()).zip(limits).enumerate() {
        let g = 1.0 + arm.joints.get(k).map_or(0.0, |r| r.gain);
        let (a, b) = (lo * g, hi * g);
        j.limits = Some((a.min(b), a.max(b)));
    }
    write_chain(&chain)
}

/// The URDF text of a chain (links named by the joints' parents and children).
fn write_chain(chain: &UrdfChain) -> String {
    let mut s = String::new();
    s.push_str("<?xml version=\"1.0\"?>\n");
    s.push_str("<!-- Written by loopcal from a DH/MDH table (io::urdf::serial_to_urdf). -->\n");
    s.push_str(&format!("<robot name=\"{}\">\n", escape_markup(&chain.robot_name)));
    s.push_str(&format!("  <link name=\"{}\"/>\n", escape_markup(&chain.base_link)));
    for j in &chain.joints {
        s.push_str(&format!("  <link name=\"{}\"/>\n", escape_markup(&j.child)));
    }
    for j in &chain.joints {
        let kind = match (j.kind, j.limits) {
            (UrdfJointKind::Revolute, None) => "continuous",
            (UrdfJointKind::Revolute, Some(_)) => "revolute",
            (UrdfJointKind::Prismatic, _) => "prismatic",
            (UrdfJointKind::Fixed, _) => "fixed",
        };
        s.push_str(&format!("  <joint name=\"{}\" type=\"{kind}\">\n", escape_markup(&j.name)));
        s.push_str(&format!(
            "    <parent link=\"{}\"/>\n    <child link=\"{}\"/>\n",
            escape_markup(&j.parent),
            escape_markup(&j.child)
        ));
        s.push_str(&format!(
            "    <origin xyz=\"{} {} {}\" rpy=\"{} {} {}\"/>\n",
            shortest(j.xyz[0]),
            shortest(j.xyz[1]),
            shortest(j.xyz[2]),
            shortest(j.rpy[0]),
            shortest(j.rpy[1]),
            shortest(j.rpy[2])
        ));
        if j.is_movable() {
            s.push_str(&format!(
                "    <axis xyz=\"{} {} {}\"/>\n",
                shortest(j.axis[0]),
                shortest(j.axis[1]),
                shortest(j.axis[2])
            ));
            let (lo, hi) = j.limits.unwrap_or((0.0, 0.0));
            if kind != "continuous" {
                s.push_str(&format!(
                    "    <limit lower=\"{}\" upper=\"{}\" effort=\"0\" velocity=\"0\"/>\n",
                    shortest(lo),
                    shortest(hi)
                ));
            }
        }
        s.push_str("  </joint>\n");
    }
    s.push_str("</robot>\n");
    s
}

// ---------------------------------------------------------------------------------------
// A minimal XML tag scanner: element names, attributes and byte spans, nothing else.

/// One element of the scanned document.
#[derive(Debug)]
struct Element {
    name: String,
    attrs: Vec<(String, String)>,
    /// Byte span of the start tag (`<` to after `>`).
    open: (usize, usize),
    /// Byte offset after the end of the whole element (end tag, or the start tag itself if
    /// self-closing).
    end: usize,
    self_closing: bool,
    parent: Option<usize>,
}

impl Element {
    fn attr(&self, name: &str) -> Option<&str> {
        self.attrs.iter().find(|(k, _)| k == name).map(|(_, v)| v.as_str())
    }
}

#[derive(Debug)]
struct Document {
    elements: Vec<Element>,
    /// Line numbers of byte offsets.
    lines: LineIndex,
}

impl Document {
    /// Scans `xml`; malformed markup is an error naming `path` and the line.
    fn scan(xml: &str, path: &Path) -> Result<Document> {
        let mut doc = Document {
            elements: Vec::new(),
            lines: LineIndex::new(xml),
        };
        let b = xml.as_bytes();
        let bad = |doc: &Document, at: usize, msg: String| {
            Error::input(Location::file(path).line(doc.line_of(at)), format!("malformed XML: {msg}"))
        };
        let mut stack: Vec<usize> = Vec::new();
        let mut roots = 0usize;
        let mut i = 0;
        while let Some(off) = xml[i..].find('<') {
            let start = i + off;
            let rest = &xml[start..];
            let skip_to = |end_pat: &str, what: &str| -> Result<usize> {
                match rest.find(end_pat) {
                    Some(k) => Ok(start + k + end_pat.len()),
                    None => Err(bad(&doc, start, format!("unterminated {what}"))),
                }
            };
            if rest.starts_with("<!--") {
                i = skip_to("-->", "comment")?;
            } else if rest.starts_with("<![CDATA[") {
                i = skip_to("]]>", "CDATA section")?;
            } else if rest.starts_with("<?") {
                i = skip_to("?>", "processing instruction")?;
            } else if rest.starts_with("<!") {
                // DOCTYPE, possibly with an internal subset in brackets.
                let mut depth = 0i32;
                let mut k = start + 2;
                loop {
                    match b.get(k) {
                        None => return Err(bad(&doc, start, "unterminated <!...> declaration".into())),
                        Some(b'[') => depth += 1,
                        Some(b']') => depth -= 1,
                        Some(b'>') if depth <= 0 => break,
                        _ => {}
                    }
                    k += 1;
                }
                i = k + 1;
            } else if let Some(after) = rest.strip_prefix("</") {
                let name_len = after.find(|c: char| c.is_whitespace() || c == '>').unwrap_or(after.len());
                let name = &after[..name_len];
                let Some(gt) = after.find('>') else {
                    return Err(bad(&doc, start, format!("unterminated end tag </{name}")));
                };
                if !after[name_len..gt].trim().is_empty() {
                    return Err(bad(&doc, start, format!("unexpected text in end tag </{name}>")));
                }
                let Some(open) = stack.pop() else {
                    return Err(bad(&doc, start, format!("end tag </{name}> without a start tag")));
                };
                if doc.elements[open].name != name {
                    let open_name = doc.elements[open].name.clone();
                    let open_line = doc.line_of(doc.elements[open].open.0);
                    return Err(bad(
                        &doc,
                        start,
                        format!("end tag </{name}> does not match <{open_name}> of line {open_line}"),
                    ));
                }
                i = start + 2 + gt + 1;
                doc.elements[open].end = i;
            } else {
                let (elem, next) = match parse_start_tag(xml, start) {
                    Ok(v) => v,
                    Err(msg) => return Err(bad(&doc, start, msg)),
                };
                let parent = stack.last().copied();
                if parent.is_none() {
                    roots += 1;
                    if roots > 1 {
                        return Err(bad(&doc, start, "more than one root element".into()));
                    }
                }
                let self_closing = elem.1;
                doc.elements.push(Element {
                    name: elem.0,
                    attrs: elem.2,
                    open: (start, next),
                    end: next,
                    self_closing,
                    parent,
                });
                if !self_closing {
                    stack.push(doc.elements.len() - 1);
                }
                i = next;
            }
        }
        if let Some(&open) = stack.last() {
            let e = &doc.elements[open];
            return Err(bad(&doc, e.open.0, format!("<{}> is never closed", e.name)));
        }
        if roots == 0 {
            return Err(bad(&doc, 0, "no root element".into()));
        }
        Ok(doc)
    }

    /// Checks what `urdf-rs` would report without naming the joint: the root is
    /// `<robot>`; every `<link>` and `<joint>` child of it has a name; each joint has a
    /// known type, one `<parent link>` and one `<child link>`, at most one of its other
    /// elements, and numbers where the kinematics reads them.
    fn check_joints(&self, path: &Path) -> Result<()> {
        let root = self.elements.iter().position(|e| e.parent.is_none());
        let Some(root) = root else {
            return Err(Error::input(Location::file(path), "no root element"));
        };
        if self.elements[root].name != "robot" {
            return Err(Error::input(
                Location::file(path).line(self.line_of(self.elements[root].open.0)),
                format!("the root element is <{}>, but a URDF has <robot>", self.elements[root].name),
            ));
        }
        for (i, e) in self.elements.iter().enumerate() {
            if e.parent != Some(root) || !(e.name == "joint" || e.name == "link") {
                continue;
            }
            let line = self.line_of(e.open.0);
            let Some(name) = e.attr("name") else {
                return Err(Error::input(
                    Location::file(path).line(line),
                    format!("<{}> without a name attribute", e.name),
                ));
            };
            if e.name == "link" {
                continue;
            }
            let loc = || Location::file(path).line(line).field(format!("joint `{name}`"));
            const TYPES: [&str; 7] = ["revolute", "continuous", "prismatic", "fixed", "floating", "planar", "spherical"];
            match e.attr("type") {
                Some(t) if TYPES.contains(&t) => {}
                Some(t) => {
                    return Err(Error::input(
                        loc(),
                        format!("joint `{name}` has an unknown type \"{t}\" (expected one of {})", TYPES.join(", ")),
                    ))
                }
                None => return Err(Error::input(loc(), format!("joint `{name}` has no type attribute"))),
            }
            for tag in [
                "parent",
                "child",
                "origin",
                "axis",
                "limit",
                "mimic",
                "calibration",
                "dynamics",
                "safety_controller",
            ] {
                let found: Vec<&Element> = self.children(i).filter(|c| c.name == tag).collect();
                let required = matches!(tag, "parent" | "child");
                if found.len() > 1 || (required && found.is_empty()) {
                    return Err(Error::input(
                        loc(),
                        format!(
                            "joint `{name}` has {} <{tag}> elements; it needs {}",
                            found.len(),
                            if required { "exactly one" } else { "at most one" }
                        ),
                    ));
                }
                let numbers: &[(&str, usize)] = match tag {
                    "parent" | "child" => {
                        if found[0].attr("link").is_none() {
                            return Err(Error::input(loc(), format!("the <{tag}> of joint `{name}` has no link attribute")));
                        }
                        &[]
                    }
                    "origin" => &[("xyz", 3), ("rpy", 3)],
                    "axis" => &[("xyz", 3)],
                    "limit" => &[("lower", 1), ("upper", 1)],
                    _ => &[],
                };
                for el in &found {
                    for &(attr, n) in numbers {
                        let Some(v) = el.attr(attr) else { continue };
                        let parsed: Vec<f64> = v.split_whitespace().filter_map(|x| x.parse::<f64>().ok()).collect();
                        if parsed.len() != n || v.split_whitespace().count() != n {
                            let what = if n == 1 { "a number" } else { "three numbers" };
                            return Err(Error::input(
                                loc(),
                                format!("<{tag} {attr}=\"{v}\"> of joint `{name}` is not {what}"),
                            ));
                        }
                    }
                }
            }
        }
        Ok(())
    }

    /// The document `xml` (of which this is the scan) read by `urdf-rs`. Its refusal is
    /// located at the first child of `<robot>` that it refuses on its own (the field names
    /// that element), or else at `<robot>`: the positions in its messages are those of a
    /// document it rewrites first, not lines of the file.
    fn read_urdf(&self, xml: &str, path: &Path) -> Result<urdf_rs::Robot> {
        let e = match urdf_rs::read_from_string(xml) {
            Ok(robot) => return Ok(robot),
            Err(e) => e,
        };
        let message = format!("not a valid URDF document: {}", e.to_string().replace('\n', " "));
        let root = self.elements.iter().position(|e| e.parent.is_none());
        let refused = self.elements.iter().filter(|e| e.parent.is_some() && e.parent == root).find(|e| {
            let alone = format!("<robot name=\"probe\">{}</robot>", &xml[e.open.0..e.end]);
            urdf_rs::read_from_string(&alone).is_err()
        });
        let loc = match (refused, root) {
            (Some(e), _) => {
                let name = e.attr("name").unwrap_or("");
                Location::file(path)
                    .line(self.line_of(e.open.0))
                    .field(format!("{} `{name}`", e.name))
            }
            (None, Some(r)) => Location::file(path).line(self.line_of(self.elements[r].open.0)).field("robot"),
            (None, None) => Location::file(path),
        };
        Err(Error::input(loc, message))
    }

    /// 1-based line of byte offset `at`.
    fn line_of(&self, at: usize) -> usize {
        self.lines.line(at)
    }

    /// Indices of the children of the root element named `tag` with `name="name"`.
    fn top_level<'a>(&'a self, tag: &'a str, name: &'a str) -> impl Iterator<Item = usize> + 'a {
        self.elements.iter().enumerate().filter_map(move |(i, e)| {
            (e.name == tag && e.attr("name") == Some(name) && e.parent.is_some_and(|p| self.elements[p].parent.is_none())).then_some(i)
        })
    }

    /// Direct children of element `i`.
    fn children(&self, i: usize) -> impl Iterator<Item = &Element> + '_ {
        self.elements.iter().filter(move |e| e.parent == Some(i))
    }

    /// Error location for the `<tag name="name">` child of the root: file, line if found,
    /// and field "tag `name`".
    fn location(&self, path: &Path, tag: &str, name: &str) -> Location {
        let loc = Location::file(path);
        let loc = match self.top_level(tag, name).next() {
            Some(i) => loc.line(self.line_of(self.elements[i].open.0)),
            None => loc,
        };
        loc.field(format!("{tag} `{name}`"))
    }
}

/// Parsed start tag: name, self-closing flag, attributes.
type StartTag = (String, bool, Vec<(String, String)>);

/// Parses the start tag at byte `start` (which holds `<`); returns it and the offset after
/// its `>`.
fn parse_start_tag(xml: &str, start: usize) -> std::result::Result<(StartTag, usize), String> {
    let b = xml.as_bytes();
    let is_delim = |c: u8| c.is_ascii_whitespace() || matches!(c, b'/' | b'>' | b'=');
    let mut k = start + 1;
    while k < b.len() && !is_delim(b[k]) {
        k += 1;
    }
    let name = xml[start + 1..k].to_string();
    if name.is_empty() {
        return Err("a `<` that does not start a tag".into());
    }
    let mut attrs = Vec::new();
    loop {
        while k < b.len() && b[k].is_ascii_whitespace() {
            k += 1;
        }
        match b.get(k) {
            None => return Err(format!("unterminated start tag <{name}")),
            Some(b'>') => return Ok(((name, false, attrs), k + 1)),
            Some(b'/') => {
                return if b.get(k + 1) == Some(&b'>') {
                    Ok(((name, true, attrs), k + 2))
                } else {
                    Err(format!("stray `/` in start tag <{name}>"))
                }
            }
            Some(_) => {}
        }
        let a0 = k;
        while k < b.len() && !is_delim(b[k]) {
            k += 1;
        }
        let attr = xml[a0..k].to_string();
        if attr.is_empty() {
            return Err(format!("unexpected `=` in start tag <{name}>"));
        }
        while k < b.len() && b[k].is_ascii_whitespace() {
            k += 1;
        }
        if b.get(k) != Some(&b'=') {
            return Err(format!("attribute `{attr}` of <{name}> has no value"));
        }
        k += 1;
        while k < b.len() && b[k].is_ascii_whitespace() {
            k += 1;
        }
        let quote = match b.get(k) {
            Some(&q @ (b'"' | b'\'')) => q,
            _ => return Err(format!("attribute `{attr}` of <{name}> is not quoted")),
        };
        let v0 = k + 1;
        let Some(len) = xml[v0..].find(quote as char) else {
            return Err(format!("unterminated value of attribute `{attr}` of <{name}>"));
        };
        attrs.push((attr, decode_entities(&xml[v0..v0 + len])));
        k = v0 + len + 1;
    }
}

/// Replaces the predefined and numeric character references of XML.
fn decode_entities(s: &str) -> String {
    if !s.contains('&') {
        return s.to_string();
    }
    let mut out = String::with_capacity(s.len());
    let mut rest = s;
    while let Some(amp) = rest.find('&') {
        out.push_str(&rest[..amp]);
        rest = &rest[amp..];
        let decoded = rest.find(';').and_then(|semi| {
            let ent = &rest[1..semi];
            let c = match ent {
                "amp" => Some('&'),
                "lt" => Some('<'),
                "gt" => Some('>'),
                "quot" => Some('"'),
                "apos" => Some('\''),
                _ => ent
                    .strip_prefix("#x")
                    .map(|h| u32::from_str_radix(h, 16))
                    .or_else(|| ent.strip_prefix('#').map(|d| d.parse::<u32>()))
                    .and_then(|v| v.ok())
                    .and_then(char::from_u32),
            }?;
            Some((c, semi + 1))
        });
        match decoded {
            Some((c, len)) => {
                out.push(c);
                rest = &rest[len..];
            }
            None => {
                out.push('&');
                rest = &rest[1..];
            }
        }
    }
    out.push_str(rest);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entities() {
        assert_eq!(decode_entities("a&amp;b&lt;&#65;&#x42;&bogus;"), "a&b<AB&bogus;");
    }

    #[test]
    fn scanner_spans_and_lines() {
        let xml = "<?xml version=\"1.0\"?>\n<!-- <joint name=\"x\"> -->\n<robot name='r'>\n  <a k=\"1 > 0\"/>\n  <b><![CDATA[</c>]]></b>\n</robot>\n";
        let doc = Document::scan(xml, Path::new("t.urdf")).unwrap();
        assert_eq!(doc.elements.len(), 3);
        assert_eq!(doc.elements[1].attr("k"), Some("1 > 0"));
        assert_eq!(doc.line_of(doc.elements[1].open.0), 4);
        assert_eq!(&xml[doc.elements[2].open.0..doc.elements[2].end], "<b><![CDATA[</c>]]></b>");
        for bad in ["<robot>", "<robot></robat>", "<robot a=1/>", "<a/><b/>", "", "<r><!-- </r>"] {
            assert!(Document::scan(bad, Path::new("t.urdf")).is_err(), "{bad}");
        }
    }
}
