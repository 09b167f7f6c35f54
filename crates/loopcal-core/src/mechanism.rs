//! Mechanism topology and the calibration index (Hollerbach & Wampler, seed 000, sections 2-4).
//!
//! Every calibration method is a closed loop (seed section 2): an external measuring system
//! is one more joint (sensed in as many degrees of freedom as it measures), a passive
//! constraint of the end point is a joint that is sensed in none. Counting the loop's links
//! and joints then characterises the method:
//!
//! ```text
//!     M = lambda (L - 1) - sum_{i=1..J} D_i     mobility index           (seed eq. 4)
//!     S = sum_{i=1..J} S_i                      sensor index             (seed eq. 5)
//!     C = S - M                                 calibration index        (seed eq. 6)
//! ```
//!
//! with L links (ground, the robot's links and every link added to constrain or measure it),
//! J joints, D_i = lambda - f_i constraints and S_i <= f_i sensed degrees of freedom at joint i,
//! and lambda = 6 in space, 3 for planar and spherical mechanisms (seed section 3.1, after
//! McCarthy 1990). C is the number of equations each pose gives for calibration, so P poses
//! give C P equations; a single loop of sensed lower pairs closed by an end-point joint
//! (S_J, D_J) has C = S_J + D_J (seed eq. 7): measuring and constraining the end point are
//! equivalent.
//!
//! Eq. 4 holds for generic mechanisms; special geometry (parallel axes, an immobile elbow)
//! can change the true mobility, which only the rank of the identification Jacobian reveals
//! (seed section 3.1).
//!
//! # Mechanism file (`loopcal index`, see `exchange-format.md`)
//!
//! ```toml
//! [mechanism]
//! space = "spatial"           # "spatial" (lambda = 6) | "planar" | "spherical" (lambda = 3)
//! links = 8                   # every rigid body, ground and measurement links included
//! name = "6R arm, full pose"  # optional
//! parameters = 30             # optional: number of parameters, to report the least poses
//!
//! [[mechanism.joints]]
//! type = "revolute"           # or `freedom = k` instead of `type`
//! between = [0, 1]            # link indices, 0-based
//! sensed = 1                  # sensed degrees of freedom of this joint (default 0)
//! name = "shoulder"           # optional
//! ```
//!
//! # Joint freedoms in planar and spherical mechanisms
//!
//! In space (lambda = 6) the freedoms are those of the format: rigid 0, revolute 1,
//! prismatic 1, helical 1, cylindrical 2, universal 2, spherical 3, planar 3, point-line 4,
//! point-plane 5, free 6. A planar or spherical mechanism only has the motions of its
//! subgroup (planar: two translations in the plane and the turn about its normal; spherical:
//! the three rotations about the common centre), so a joint's freedom there is what is left
//! of its motion within that subgroup. Joint types are never silently capped at lambda:
//!
//! | type        | planar | spherical |
//! | ----------- | ------ | --------- |
//! | rigid       | 0      | 0         |
//! | revolute    | 1      | 1         |
//! | prismatic   | 1      | rejected  |
//! | helical     | rejected | rejected |
//! | cylindrical | rejected | rejected |
//! | universal   | rejected | 2       |
//! | spherical   | rejected | 3       |
//! | planar      | 3      | rejected  |
//! | point-line  | 2 (pin in slot) | rejected |
//! | point-plane | rejected | rejected |
//! | free        | 3      | 3         |
//!
//! "Rejected" joints either cannot exist in that space (a slide in a spherical mechanism, a
//! screw in a plane) or degenerate to another type depending on how they are set up (a
//! cylindrical joint in a plane only turns or only slides); the error says which type to use
//! instead, or to give `freedom = k`. An explicit `freedom` must lie in 0..=lambda.

use std::fmt;
use std::ops::Range;
use std::path::Path;

use serde::{Deserialize, Serialize};
use toml::{Spanned, Value};

use crate::error::{Error, Location, Result};

/// The space a mechanism moves in, which fixes lambda, the freedom of an unconstrained body
/// (seed section 3.1: 6 in space, 3 for planar and spherical mechanisms).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Space {
    /// General motion in space, lambda = 6.
    Spatial,
    /// Motion in a plane, lambda = 3.
    Planar,
    /// Rotation about a common centre, lambda = 3.
    Spherical,
}

impl Space {
    /// All spaces, in the order the format lists them.
    pub const ALL: [Space; 3] = [Space::Spatial, Space::Planar, Space::Spherical];

    /// lambda: 6 for spatial, 3 for planar and spherical mechanisms (seed eq. 4).
    pub fn lambda(self) -> usize {
        match self {
            Space::Spatial => 6,
            Space::Planar | Space::Spherical => 3,
        }
    }

    /// The name used in mechanism files.
    pub fn name(self) -> &'static str {
        match self {
            Space::Spatial => "spatial",
            Space::Planar => "planar",
            Space::Spherical => "spherical",
        }
    }

    /// The space of a name used in mechanism files (exact, lower case).
    pub fn from_name(name: &str) -> Option<Space> {
        Space::ALL.into_iter().find(|s| s.name() == name)
    }
}

impl fmt::Display for Space {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The kinematic pairs of the mechanism format, with their freedoms f (constraints
/// D = lambda - f, seed section 3.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum JointType {
    /// Rigid attachment, f = 0 (seed section 4.1.1, C = 6 with D = 6).
    Rigid,
    /// Revolute (hinge), f = 1.
    Revolute,
    /// Prismatic (slider), f = 1.
    Prismatic,
    /// Helical (screw), f = 1.
    Helical,
    /// Cylindrical, f = 2 (turn about and slide along one axis).
    Cylindrical,
    /// Universal (Hooke) joint, f = 2.
    Universal,
    /// Spherical (ball) joint, f = 3.
    Spherical,
    /// Planar contact, f = 3.
    Planar,
    /// A point held on a line, f = 4 (seed section 4.1.1, C = 2 with D = 2).
    PointLine,
    /// A point held on a plane, f = 5 (seed section 4.1.1, C = 1 with D = 1).
    PointPlane,
    /// No constraint, f = lambda (an external measuring system, seed section 2).
    Free,
}

impl JointType {
    /// All joint types, in the order the format lists them.
    pub const ALL: [JointType; 11] = [
        JointType::Rigid,
        JointType::Revolute,
        JointType::Prismatic,
        JointType::Helical,
        JointType::Cylindrical,
        JointType::Universal,
        JointType::Spherical,
        JointType::Planar,
        JointType::PointLine,
        JointType::PointPlane,
        JointType::Free,
    ];

    /// The name used in mechanism files.
    pub fn name(self) -> &'static str {
        match self {
            JointType::Rigid => "rigid",
            JointType::Revolute => "revolute",
            JointType::Prismatic => "prismatic",
            JointType::Helical => "helical",
            JointType::Cylindrical => "cylindrical",
            JointType::Universal => "universal",
            JointType::Spherical => "spherical",
            JointType::Planar => "planar",
            JointType::PointLine => "point-line",
            JointType::PointPlane => "point-plane",
            JointType::Free => "free",
        }
    }

    /// The joint type of a name used in mechanism files (exact, lower case).
    pub fn from_name(name: &str) -> Option<JointType> {
        JointType::ALL.into_iter().find(|t| t.name() == name)
    }

    /// The freedom f of this joint in `space`, or `None` when the joint cannot exist there
    /// or its freedom depends on how it is set up (see the table in the module docs).
    pub fn freedom(self, space: Space) -> Option<usize> {
        self.freedom_or_reason(space).ok()
    }

    /// The freedom in `space`, or why the joint is not accepted there.
    fn freedom_or_reason(self, space: Space) -> std::result::Result<usize, &'static str> {
        use JointType::*;
        match space {
            Space::Spatial => Ok(match self {
                Rigid => 0,
                Revolute | Prismatic | Helical => 1,
                Cylindrical | Universal => 2,
                Spherical | Planar => 3,
                PointLine => 4,
                PointPlane => 5,
                Free => 6,
            }),
            Space::Planar => match self {
                Rigid => Ok(0),
                Revolute | Prismatic => Ok(1),
                PointLine => Ok(2),
                Planar | Free => Ok(3),
                Helical => Err("a screw motion always leaves the plane (a helical joint of \
                     zero pitch is `revolute`)"),
                Cylindrical => Err("in a plane it can only turn (axis normal to the plane) or \
                     only slide (axis in the plane): use `revolute` or `prismatic`"),
                Universal | Spherical => Err("in a plane it can only turn about the plane's \
                     normal: use `revolute`"),
                PointPlane => Err("in a plane it acts as `point-line` (contact plane across \
                     the plane of motion) or `free` (contact plane parallel to it): use one \
                     of those"),
            },
            Space::Spherical => match self {
                Rigid => Ok(0),
                Revolute => Ok(1),
                Universal => Ok(2),
                Spherical | Free => Ok(3),
                Prismatic | Helical => Err("a spherical mechanism only rotates about its \
                     centre, so a slide cannot exist in it"),
                Cylindrical | Planar => Err("about the centre only its rotation remains: use \
                     `revolute`"),
                PointLine | PointPlane => Err("what a point contact leaves about the centre \
                     depends on its geometry: state it as `freedom = k`"),
            },
        }
    }
}

impl fmt::Display for JointType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// What a joint allows: a named type, or a bare number of degrees of freedom.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum JointKind {
    /// A joint type of the format (`type = "..."`).
    Type(JointType),
    /// A joint given by its freedom (`freedom = k`).
    Freedom(usize),
}

/// One joint i of the loop, with its sensed degrees of freedom S_i (seed section 3.2).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Joint {
    /// Optional name, for messages.
    pub name: Option<String>,
    /// Its type or freedom.
    pub kind: JointKind,
    /// The two links it connects (0-based indices).
    pub between: [usize; 2],
    /// Sensed degrees of freedom S_i, at most its freedom.
    pub sensed: usize,
}

impl Joint {
    /// A joint of type `kind` between two links with `sensed` sensed degrees of freedom.
    pub fn new(kind: JointType, between: [usize; 2], sensed: usize) -> Joint {
        Joint {
            name: None,
            kind: JointKind::Type(kind),
            between,
            sensed,
        }
    }

    /// A joint given by its freedom.
    pub fn with_freedom(freedom: usize, between: [usize; 2], sensed: usize) -> Joint {
        Joint {
            name: None,
            kind: JointKind::Freedom(freedom),
            between,
            sensed,
        }
    }

    /// The same joint, named.
    pub fn named(mut self, name: impl Into<String>) -> Joint {
        self.name = Some(name.into());
        self
    }

    /// Its freedom f_i in `space`; `None` when its type cannot exist there. A bare freedom
    /// is returned as given (the checks of [`Mechanism::new`] bound it by lambda).
    pub fn freedom(&self, space: Space) -> Option<usize> {
        match self.kind {
            JointKind::Type(t) => t.freedom(space),
            JointKind::Freedom(f) => Some(f),
        }
    }
}

/// A checked mechanism: its space, its L links and its J joints, forming a connected graph
/// rooted at the ground link 0 (seed section 3.1: L counts the base link and every link added
/// to constrain or measure the robot, J every joint, measurement "joints" included).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Mechanism {
    name: Option<String>,
    space: Space,
    links: usize,
    joints: Vec<Joint>,
    freedoms: Vec<usize>,
    parameters: Option<usize>,
}

/// Where in a mechanism a semantic check failed.
#[derive(Debug, Clone, Copy)]
enum Site {
    Links,
    Joint(usize, JointField),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum JointField {
    Kind,
    Between,
    Sensed,
}

impl Site {
    fn field(self, joints: &[Joint]) -> String {
        match self {
            Site::Links => "mechanism.links".into(),
            Site::Joint(k, f) => {
                let base = format!("mechanism.joints[{k}]");
                match f {
                    JointField::Kind => match joints[k].kind {
                        JointKind::Type(_) => format!("{base}.type"),
                        JointKind::Freedom(_) => format!("{base}.freedom"),
                    },
                    JointField::Between => format!("{base}.between"),
                    JointField::Sensed => format!("{base}.sensed"),
                }
            }
        }
    }
}

impl Mechanism {
    /// Checks a mechanism built in code (the same checks as [`parse`]; errors name the field
    /// as in a mechanism file, without a file or line).
    pub fn new(space: Space, links: usize, joints: Vec<Joint>) -> Result<Mechanism> {
        let freedoms = check(space, links, &joints, &|site| Location::default().field(site.field(&joints)))?;
        Ok(Mechanism {
            name: None,
            space,
            links,
            joints,
            freedoms,
            parameters: None,
        })
    }

    /// The same mechanism with a name.
    pub fn named(mut self, name: impl Into<String>) -> Mechanism {
        self.name = Some(name.into());
        self
    }

    /// The same mechanism with a number of parameters to calibrate, so that its index reports
    /// the least number of poses ([`CalibrationIndex::min_poses`]).
    pub fn with_parameters(mut self, parameters: usize) -> Mechanism {
        self.parameters = Some(parameters);
        self
    }

    /// Its name, if given.
    pub fn name(&self) -> Option<&str> {
        self.name.as_deref()
    }
    /// The space it moves in.
    pub fn space(&self) -> Space {
        self.space
    }
    /// Number of links L, ground included.
    pub fn links(&self) -> usize {
        self.links
    }
    /// Its joints.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }
    /// The freedom f_i of joint `i` in this mechanism's space (panics if `i` is not a joint
    /// index, like slice indexing).
    pub fn freedom(&self, i: usize) -> usize {
        self.freedoms[i]
    }
    /// The number of parameters to calibrate, if given (`[mechanism] parameters`).
    pub fn parameters(&self) -> Option<usize> {
        self.parameters
    }

    /// The mobility, sensor and calibration indices (seed eqs. 4-6):
    /// M = lambda (L - 1) - sum D_i, S = sum S_i, C = S - M.
    pub fn index(&self) -> CalibrationIndex {
        let lambda = self.space.lambda();
        let joint_constraints: Vec<usize> = self.freedoms.iter().map(|f| lambda - f).collect();
        let joint_sensors: Vec<usize> = self.joints.iter().map(|j| j.sensed).collect();
        let constraints: usize = joint_constraints.iter().sum();
        let sensors: usize = joint_sensors.iter().sum();
        let mobility = (lambda * (self.links - 1)) as i64 - constraints as i64;
        let calibration_index = sensors as i64 - mobility;
        let mut index = CalibrationIndex {
            name: self.name.clone(),
            space: self.space,
            lambda,
            links: self.links,
            joints: self.joints.len(),
            loops: self.joints.len() + 1 - self.links,
            freedom: self.freedoms.iter().sum(),
            constraints,
            mobility,
            sensors,
            calibration_index,
            joint_constraints,
            joint_sensors,
            parameters: self.parameters,
            min_poses: None,
        };
        index.min_poses = self.parameters.and_then(|n| index.min_poses(n));
        index
    }
}

/// The calibration index of a mechanism and the sums behind it (seed section 3).
///
/// Serialised (for `loopcal index --json`) with the field names below; `links`, `joints`,
/// `mobility`, `sensors` and `calibration_index` are the format's contract.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct CalibrationIndex {
    /// The mechanism's name, if given.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// The space it moves in.
    pub space: Space,
    /// lambda: 6 in space, 3 for planar and spherical mechanisms.
    pub lambda: usize,
    /// L, the number of links, ground and measurement links included.
    pub links: usize,
    /// J, the number of joints, measurement and constraint joints included.
    pub joints: usize,
    /// Independent loops of the link graph, J - L + 1.
    pub loops: usize,
    /// sum f_i, the joints' total freedom.
    pub freedom: usize,
    /// sum D_i, the joints' total constraints (D_i = lambda - f_i).
    pub constraints: usize,
    /// M = lambda (L - 1) - sum D_i, the mobility index (seed eq. 4); negative when the
    /// structure is overconstrained.
    pub mobility: i64,
    /// S = sum S_i, the sensor index (seed eq. 5).
    pub sensors: usize,
    /// C = S - M, the calibration index (seed eq. 6): equations per pose for calibration.
    pub calibration_index: i64,
    /// D_i of each joint, in file order.
    pub joint_constraints: Vec<usize>,
    /// S_i of each joint, in file order.
    pub joint_sensors: Vec<usize>,
    /// Parameters to calibrate, when the mechanism file gives them.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub parameters: Option<usize>,
    /// ceil(parameters / C), when parameters are given and C > 0.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min_poses: Option<usize>,
}

impl CalibrationIndex {
    /// The least number of poses P with C P >= `num_params` equations, ceil(num_params / C)
    /// (seed section 3.3: P poses give C P equations); `None` when C <= 0, as then no number of
    /// poses gives any equation for calibration.
    pub fn min_poses(&self, num_params: usize) -> Option<usize> {
        if self.calibration_index <= 0 {
            return None;
        }
        Some(num_params.div_ceil(self.calibration_index as usize))
    }

    /// A human-readable account of the sums of seed eqs. 4-6, one per line, e.g.
    ///
    /// ```text
    /// M = lambda (L - 1) - sum D_i = 6 (7 - 1) - (5+5+5+5+5+5+0) = 36 - 30 = 6   (eq. 4)
    /// S = sum S_i = 1+1+1+1+1+1+6 = 12   (eq. 5)
    /// C = S - M = 12 - 6 = 6   (eq. 6)
    /// ```
    pub fn describe(&self) -> String {
        let mut out = String::new();
        if let Some(name) = &self.name {
            out.push_str(&format!("{name}\n"));
        }
        out.push_str(&format!(
            "{} mechanism, lambda = {}: L = {}, J = {}, {}\n",
            self.space,
            self.lambda,
            plural(self.links, "link"),
            plural(self.joints, "joint"),
            plural(self.loops, "independent loop")
        ));
        let full = self.lambda * (self.links - 1);
        out.push_str(&format!(
            "M = lambda (L - 1) - sum D_i = {} ({} - 1) - {} = {full} - {} = {}   (eq. 4)\n",
            self.lambda,
            self.links,
            sum_text(&self.joint_constraints),
            self.constraints,
            self.mobility
        ));
        let sensed = sum_text(&self.joint_sensors);
        if self.joints > 1 {
            out.push_str(&format!(
                "S = sum S_i = {} = {}   (eq. 5)\n",
                sensed.trim_start_matches('(').trim_end_matches(')'),
                self.sensors
            ));
        } else {
            out.push_str(&format!("S = sum S_i = {}   (eq. 5)\n", self.sensors));
        }
        out.push_str(&format!(
            "C = S - M = {} - {} = {}   (eq. 6)\n",
            self.sensors,
            paren(self.mobility),
            self.calibration_index
        ));
        let c = self.calibration_index;
        if c > 0 {
            out.push_str(&format!(
                "C > 0: each pose gives {} for calibration, P poses give C P\n",
                plural(c as usize, "equation")
            ));
        } else if c == 0 {
            out.push_str(
                "C = 0: the sensors only just determine the motion, no equation is left for \
                 calibration (add sensing or constraints)\n",
            );
        } else {
            out.push_str(&format!(
                "C < 0: M - S = {} degree{} of freedom unsensed, the sensors do not determine \
                 the motion and calibration is not possible\n",
                -c,
                if c == -1 { "" } else { "s" }
            ));
        }
        if let Some(n) = self.parameters {
            match self.min_poses(n) {
                Some(p) => out.push_str(&format!("{n} parameters need at least P = ceil({n} / {c}) = {p} poses\n")),
                None => out.push_str(&format!("{n} parameters cannot be calibrated from any number of poses\n")),
            }
        }
        out
    }
}

/// "1 link", "3 links".
fn plural(n: usize, what: &str) -> String {
    if n == 1 {
        format!("1 {what}")
    } else {
        format!("{n} {what}s")
    }
}

fn paren(v: i64) -> String {
    if v < 0 {
        format!("({v})")
    } else {
        v.to_string()
    }
}

/// "(5+5+0)" for several terms, "5" for one, "0" for none.
fn sum_text(terms: &[usize]) -> String {
    match terms {
        [] => "0".into(),
        [one] => one.to_string(),
        _ => {
            let parts: Vec<String> = terms.iter().map(|t| t.to_string()).collect();
            format!("({})", parts.join("+"))
        }
    }
}

/// The semantic checks shared by [`parse`] and [`Mechanism::new`]; returns each joint's
/// freedom.
fn check(space: Space, links: usize, joints: &[Joint], at: &dyn Fn(Site) -> Location) -> Result<Vec<usize>> {
    let lambda = space.lambda();
    if links == 0 {
        return Err(Error::input(
            at(Site::Links),
            "links must be at least 1: the ground link 0 always counts",
        ));
    }
    let mut freedoms = Vec::with_capacity(joints.len());
    for (k, joint) in joints.iter().enumerate() {
        let label = match &joint.name {
            Some(n) => format!("joint {k} ({n:?})"),
            None => format!("joint {k}"),
        };
        let freedom = match joint.kind {
            JointKind::Type(t) => t.freedom_or_reason(space).map_err(|why| {
                Error::input(
                    at(Site::Joint(k, JointField::Kind)),
                    format!(
                        "{label}: a {t} joint cannot be used in a {space} mechanism: {why} \
                         (or give `freedom = k` instead of `type`)"
                    ),
                )
            })?,
            JointKind::Freedom(f) => {
                if f > lambda {
                    return Err(Error::input(
                        at(Site::Joint(k, JointField::Kind)),
                        format!(
                            "{label}: freedom = {f} exceeds lambda = {lambda} of a {space} \
                             mechanism (a free joint has freedom {lambda})"
                        ),
                    ));
                }
                f
            }
        };
        if joint.sensed > freedom {
            let what = match joint.kind {
                JointKind::Type(t) => format!("a {t} joint in a {space} mechanism has"),
                JointKind::Freedom(_) => "this joint has".to_string(),
            };
            return Err(Error::input(
                at(Site::Joint(k, JointField::Sensed)),
                format!(
                    "{label}: sensed = {} exceeds its freedom: {what} {freedom} degree{} of \
                     freedom, and a joint cannot have more sensors than freedoms (seed section \
                     3.2: S_i <= lambda - D_i)",
                    joint.sensed,
                    if freedom == 1 { "" } else { "s" }
                ),
            ));
        }
        for &link in &joint.between {
            if link >= links {
                return Err(Error::input(
                    at(Site::Joint(k, JointField::Between)),
                    format!(
                        "{label}: link {link} does not exist: links = {links} declares links 0 \
                         to {}",
                        links - 1
                    ),
                ));
            }
        }
        if joint.between[0] == joint.between[1] {
            return Err(Error::input(
                at(Site::Joint(k, JointField::Between)),
                format!(
                    "{label}: joins link {} to itself; a joint connects two different links",
                    joint.between[0]
                ),
            ));
        }
        freedoms.push(freedom);
    }
    // Every link must be reachable from the ground link 0, which takes at least L - 1 joints
    // (checked first, so that an absurd `links` allocates nothing).
    if links - 1 > joints.len() {
        return Err(Error::input(
            at(Site::Links),
            format!(
                "links = {links} but only {}: at least {} of the links cannot be connected to \
                 the ground link 0 (L links need at least L - 1 joints)",
                plural(joints.len(), "joint"),
                links - 1 - joints.len()
            ),
        ));
    }
    let mut adjacent = vec![Vec::new(); links];
    for joint in joints {
        let [a, b] = joint.between;
        adjacent[a].push(b);
        adjacent[b].push(a);
    }
    let mut reached = vec![false; links];
    let mut stack = vec![0usize];
    reached[0] = true;
    while let Some(l) = stack.pop() {
        for &n in &adjacent[l] {
            if !reached[n] {
                reached[n] = true;
                stack.push(n);
            }
        }
    }
    let lost: Vec<String> = (0..links).filter(|&l| !reached[l]).map(|l| l.to_string()).collect();
    if !lost.is_empty() {
        let which = if lost.len() == 1 {
            format!("link {} is", lost[0])
        } else {
            format!("links {} are", lost.join(", "))
        };
        return Err(Error::input(
            at(Site::Links),
            format!(
                "{which} not connected to the ground link 0 by any chain of joints; every one \
                 of the {links} links must be reachable from link 0 (a disconnected body is not \
                 part of the loop: remove it or add its joint)"
            ),
        ));
    }
    Ok(freedoms)
}

// ---------------------------------------------------------------------------------------
// Reading mechanism files.

/// Reads and checks a mechanism file (format in the module docs and `exchange-format.md`).
/// Errors name the file and the line and field at fault.
pub fn load(path: &Path) -> Result<Mechanism> {
    let text =
        std::fs::read_to_string(path).map_err(|e| Error::input(Location::file(path), format!("cannot read the mechanism file: {e}")))?;
    parse(&text, path)
}

#[derive(Deserialize)]
struct RawFile {
    mechanism: Option<Spanned<RawMechanism>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields, expecting = "a [mechanism] table")]
struct RawMechanism {
    name: Option<Spanned<Value>>,
    space: Option<Spanned<Value>>,
    links: Option<Spanned<Value>>,
    parameters: Option<Spanned<Value>>,
    joints: Option<Spanned<Vec<Spanned<RawJoint>>>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields, expecting = "a table of a joint")]
struct RawJoint {
    name: Option<Spanned<Value>>,
    #[serde(rename = "type")]
    kind: Option<Spanned<Value>>,
    freedom: Option<Spanned<Value>>,
    between: Option<Spanned<Value>>,
    sensed: Option<Spanned<Value>>,
}

/// Lines of one joint's fields, for messages.
struct JointLines {
    kind: usize,
    between: usize,
    sensed: usize,
}

/// Parses and checks the text of a mechanism file; `path` is only used in messages.
///
/// Checks, each reported with the file, line and field: TOML syntax; a `[mechanism]` table
/// with a known `space` and a positive integer `links`; per joint exactly one of a known
/// `type` or a `freedom` in 0..=lambda, `between` two existing, different links, `sensed` a
/// non-negative integer not above the joint's freedom (seed section 3.2); no unknown keys;
/// every link reachable from link 0.
pub fn parse(text: &str, path: &Path) -> Result<Mechanism> {
    let raw: RawFile = toml::from_str(text).map_err(|e| toml_error(text, path, &e))?;
    let line = |span: Range<usize>| line_of(text, span.start);
    let at = |span: Range<usize>, field: &str| Location::file(path).line(line(span)).field(field);

    let Some(mech) = raw.mechanism else {
        return Err(Error::input(
            Location::file(path).field("mechanism"),
            "no [mechanism] table: a mechanism file gives `[mechanism]` with `space` and \
             `links`, and one `[[mechanism.joints]]` table per joint",
        ));
    };
    let mech_line = line(mech.span());
    let mech = mech.into_inner();
    let missing = |field: &str, what: &str| {
        Error::input(
            Location::file(path).line(mech_line).field(field),
            format!("missing `{}` in [mechanism]: {what}", last_key(field)),
        )
    };

    let name = match mech.name {
        Some(v) => Some(string(&v, at(v.span(), "mechanism.name"))?),
        None => None,
    };
    let space_value = mech.space.ok_or_else(|| {
        missing(
            "mechanism.space",
            "give \"spatial\" (lambda = 6), \"planar\" or \"spherical\" (lambda = 3)",
        )
    })?;
    let space_loc = at(space_value.span(), "mechanism.space");
    let space_name = string(&space_value, space_loc.clone())?;
    let space = Space::from_name(&space_name).ok_or_else(|| {
        Error::input(
            space_loc,
            format!(
                "unknown space {space_name:?}: expected \"spatial\" (lambda = 6), \"planar\" or \
                 \"spherical\" (lambda = 3)"
            ),
        )
    })?;
    let links_value = mech
        .links
        .ok_or_else(|| missing("mechanism.links", "give the number of links, ground and measurement links included"))?;
    let links_line = line(links_value.span());
    let links = count(&links_value, at(links_value.span(), "mechanism.links"))?;
    let parameters = match mech.parameters {
        Some(v) => Some(count(&v, at(v.span(), "mechanism.parameters"))?),
        None => None,
    };

    let raw_joints = match mech.joints {
        Some(j) => j.into_inner(),
        None => Vec::new(),
    };
    let mut joints = Vec::with_capacity(raw_joints.len());
    let mut lines = Vec::with_capacity(raw_joints.len());
    for (k, spanned) in raw_joints.into_iter().enumerate() {
        let whole = line(spanned.span());
        let j = spanned.into_inner();
        let field = |f: &str| format!("mechanism.joints[{k}].{f}");
        let here = |v: &Spanned<Value>, f: &str| at(v.span(), &field(f));

        let name = match &j.name {
            Some(v) => Some(string(v, here(v, "name"))?),
            None => None,
        };
        let (kind, kind_line) = match (&j.kind, &j.freedom) {
            (Some(t), Some(f)) => {
                return Err(Error::input(
                    here(f, "freedom"),
                    format!(
                        "joint {k} gives both `type` (line {}) and `freedom`: give one of them",
                        line(t.span())
                    ),
                ))
            }
            (None, None) => {
                return Err(Error::input(
                    Location::file(path).line(whole).field(format!("mechanism.joints[{k}]")),
                    format!(
                        "joint {k} has neither `type` nor `freedom`: give `type` (one of {}) \
                         or `freedom = k`",
                        type_list()
                    ),
                ))
            }
            (Some(t), None) => {
                let loc = here(t, "type");
                let s = string(t, loc.clone())?;
                let jt = JointType::from_name(&s).ok_or_else(|| {
                    Error::input(
                        loc,
                        format!(
                            "unknown joint type {s:?}: expected one of {} (or `freedom = k` \
                             instead of `type`)",
                            type_list()
                        ),
                    )
                })?;
                (JointKind::Type(jt), line(t.span()))
            }
            (None, Some(f)) => (JointKind::Freedom(count(f, here(f, "freedom"))?), line(f.span())),
        };
        let (between, between_line) = match &j.between {
            Some(v) => (link_pair(v, here(v, "between"))?, line(v.span())),
            None => {
                return Err(Error::input(
                    Location::file(path).line(whole).field(field("between")),
                    format!("joint {k} has no `between`: give the two links it connects, e.g. between = [0, 1]"),
                ))
            }
        };
        let (sensed, sensed_line) = match &j.sensed {
            Some(v) => (count(v, here(v, "sensed"))?, line(v.span())),
            None => (0, whole),
        };
        joints.push(Joint {
            name,
            kind,
            between,
            sensed,
        });
        lines.push(JointLines {
            kind: kind_line,
            between: between_line,
            sensed: sensed_line,
        });
    }

    let freedoms = check(space, links, &joints, &|site| {
        let line = match site {
            Site::Links => links_line,
            Site::Joint(k, f) => match f {
                JointField::Kind => lines[k].kind,
                JointField::Between => lines[k].between,
                JointField::Sensed => lines[k].sensed,
            },
        };
        Location::file(path).line(line).field(site.field(&joints))
    })?;
    Ok(Mechanism {
        name,
        space,
        links,
        joints,
        freedoms,
        parameters,
    })
}

fn last_key(field: &str) -> &str {
    field.rsplit('.').next().unwrap_or(field)
}

fn type_list() -> String {
    let names: Vec<&str> = JointType::ALL.iter().map(|t| t.name()).collect();
    names.join(", ")
}

/// 1-based line of a byte offset.
fn line_of(text: &str, offset: usize) -> usize {
    let end = offset.min(text.len());
    text.as_bytes()[..end].iter().filter(|&&b| b == b'\n').count() + 1
}

/// 1-based column (in characters) of a byte offset.
fn column_of(text: &str, offset: usize) -> usize {
    let mut end = offset.min(text.len());
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    let start = text[..end].rfind('\n').map_or(0, |i| i + 1);
    text[start..end].chars().count() + 1
}

fn type_name(v: &Value) -> &'static str {
    match v {
        Value::String(_) => "a string",
        Value::Integer(_) => "an integer",
        Value::Float(_) => "a float",
        Value::Boolean(_) => "a boolean",
        Value::Datetime(_) => "a date",
        Value::Array(_) => "an array",
        Value::Table(_) => "a table",
    }
}

fn string(v: &Spanned<Value>, loc: Location) -> Result<String> {
    match v.get_ref() {
        Value::String(s) => Ok(s.clone()),
        other => Err(Error::input(loc, format!("expected a string, found {}", type_name(other)))),
    }
}

fn non_negative(v: &Value, loc: Location) -> Result<usize> {
    match v {
        Value::Integer(i) if *i < 0 => Err(Error::input(loc, format!("must not be negative, found {i}"))),
        Value::Integer(i) => usize::try_from(*i).map_err(|_| Error::input(loc, format!("{i} is too large"))),
        other => Err(Error::input(
            loc,
            format!("expected a non-negative integer, found {}", type_name(other)),
        )),
    }
}

fn count(v: &Spanned<Value>, loc: Location) -> Result<usize> {
    non_negative(v.get_ref(), loc)
}

fn link_pair(v: &Spanned<Value>, loc: Location) -> Result<[usize; 2]> {
    match v.get_ref() {
        Value::Array(items) if items.len() == 2 => {
            let a = non_negative(&items[0], loc.clone()).map_err(|e| relabel(e, "the first link index"))?;
            let b = non_negative(&items[1], loc.clone()).map_err(|e| relabel(e, "the second link index"))?;
            Ok([a, b])
        }
        Value::Array(items) => Err(Error::input(
            loc,
            format!(
                "expected two link indices, e.g. [0, 1], found {} value{}",
                items.len(),
                if items.len() == 1 { "" } else { "s" }
            ),
        )),
        other => Err(Error::input(
            loc,
            format!("expected two link indices, e.g. [0, 1], found {}", type_name(other)),
        )),
    }
}

fn relabel(e: Error, what: &str) -> Error {
    match e {
        Error::Input { location, message } => Error::input(location, format!("{what} {message}")),
        other => other,
    }
}

/// A TOML or shape error of the file, with its line and, where it can be found, its field.
fn toml_error(text: &str, path: &Path, e: &toml::de::Error) -> Error {
    let mut loc = Location::file(path);
    let Some(span) = e.span() else {
        return Error::input(loc, format!("invalid TOML: {}", e.message()));
    };
    loc = loc.line(line_of(text, span.start));
    // A syntax error leaves no document to locate fields in.
    let Some(field) = field_at(text, span.start) else {
        return Error::input(
            loc,
            format!("invalid TOML (column {}): {}", column_of(text, span.start), e.message()),
        );
    };
    let message = e.message();
    let message = if message.starts_with("invalid type") {
        let found = message
            .split(',')
            .next()
            .and_then(|s| s.strip_prefix("invalid type: "))
            .unwrap_or("another type");
        let expected = if field == "mechanism" {
            "a [mechanism] table".to_string()
        } else if field == "mechanism.joints" {
            "an array of tables, one [[mechanism.joints]] per joint".to_string()
        } else if field.starts_with("mechanism.joints[") {
            "a table of a joint, with `type` or `freedom`, `between` and `sensed`".to_string()
        } else {
            message.to_string()
        };
        format!("expected {expected}, found {found}")
    } else {
        message.to_string()
    };
    Error::input(loc.field(field), message)
}

/// The dotted key path (`mechanism.joints[2].sensd`) of the key or value at byte `offset`,
/// if the text is valid TOML and something is there.
fn field_at(text: &str, offset: usize) -> Option<String> {
    let doc = toml::de::DeTable::parse(text).ok()?;
    find_in_table(doc.get_ref(), "", offset)
}

fn contains(span: &Range<usize>, offset: usize) -> bool {
    span.start <= offset && (offset < span.end || (span.is_empty() && offset == span.start))
}

fn find_in_table(table: &toml::de::DeTable<'_>, path: &str, offset: usize) -> Option<String> {
    for (key, value) in table.iter() {
        let p = if path.is_empty() {
            key.get_ref().to_string()
        } else {
            format!("{path}.{}", key.get_ref())
        };
        if contains(&key.span(), offset) {
            return Some(p);
        }
        if let Some(found) = find_in_value(value, &p, offset) {
            return Some(found);
        }
    }
    None
}

fn find_in_value(value: &Spanned<toml::de::DeValue<'_>>, path: &str, offset: usize) -> Option<String> {
    use toml::de::DeValue;
    let inner = match value.get_ref() {
        DeValue::Table(t) => find_in_table(t, path, offset),
        DeValue::Array(items) => items
            .iter()
            .enumerate()
            .find_map(|(i, item)| find_in_value(item, &format!("{path}[{i}]"), offset)),
        _ => None,
    };
    inner.or_else(|| contains(&value.span(), offset).then(|| path.to_string()))
}
