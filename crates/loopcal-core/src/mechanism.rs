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
//! # Mechanism file (`loopcal index`, see `exchange-format.md`; read by `io::mechanism`)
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

use serde::Serialize;

use crate::error::{Error, Location, Result};
use crate::model::JointType as ReadingJoint;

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

/// Where in a mechanism a semantic check failed (so that a reader can name the line).
#[derive(Debug, Clone, Copy)]
pub enum Site {
    /// The number of links.
    Links,
    /// A field of joint k.
    Joint(usize, JointField),
}

/// A field of a joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointField {
    /// `type` or `freedom`.
    Kind,
    /// `between`.
    Between,
    /// `sensed`.
    Sensed,
}

impl Site {
    /// The field's key path in a mechanism file (`mechanism.joints[2].sensed`).
    pub fn field(self, joints: &[Joint]) -> String {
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
    /// Checks a mechanism built in code (the same checks as a mechanism file; errors name
    /// the field as in a mechanism file, without a file or line).
    pub fn new(space: Space, links: usize, joints: Vec<Joint>) -> Result<Mechanism> {
        Mechanism::checked(None, space, links, joints, None, &|site, joints| {
            Location::default().field(site.field(joints))
        })
    }

    /// Checks a mechanism, naming each failed [`Site`] by `at` (a file reader gives the
    /// file and line).
    pub fn checked(
        name: Option<String>,
        space: Space,
        links: usize,
        joints: Vec<Joint>,
        parameters: Option<usize>,
        at: &dyn Fn(Site, &[Joint]) -> Location,
    ) -> Result<Mechanism> {
        let freedoms = check(space, links, &joints, &|site| at(site, &joints))?;
        Ok(Mechanism {
            name,
            space,
            links,
            joints,
            freedoms,
            parameters,
        })
    }

    /// The loop of a serial arm closed by an end joint (seed 000, section 4.1.1 and eq. 7):
    /// ground, one link per robot joint, each joint sensed once, and the end joint between
    /// the last link and ground with freedom `end_freedom`, `end_sensed` of them sensed
    /// (an instrument: free and sensed in what it measures; a passive constraint: the
    /// contact's freedom, unsensed). Its calibration index is C = S_J + D_J.
    pub fn serial_loop(joints: &[ReadingJoint], end_freedom: usize, end_sensed: usize) -> Result<Mechanism> {
        let n = joints.len();
        let mut list: Vec<Joint> = joints
            .iter()
            .enumerate()
            .map(|(i, t)| {
                let kind = match t {
                    ReadingJoint::Revolute => JointType::Revolute,
                    ReadingJoint::Prismatic => JointType::Prismatic,
                };
                Joint::new(kind, [i, i + 1], 1)
            })
            .collect();
        list.push(Joint::with_freedom(end_freedom, [n, 0], end_sensed).named("end"));
        Mechanism::new(Space::Spatial, n + 1, list)
    }

    /// The same mechanism with a name.
    pub fn named(mut self, name: impl Into<String>) -> Mechanism {
        self.name = Some(name.into());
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

/// The semantic checks of every mechanism ([`Mechanism::checked`]); returns each joint's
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
