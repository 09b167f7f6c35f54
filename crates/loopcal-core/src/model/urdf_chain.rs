//! URDF chains as descriptions: the joints between a base and a tip link with their URDF
//! data, and the reference forward kinematics of the URDF specification
//! (<http://wiki.ros.org/urdf/XML/joint>): each joint contributes its origin
//! `Trans(xyz) * Rz(yaw) * Ry(pitch) * Rx(roll)` and then its motion about (revolute) or along
//! (prismatic) its unit axis, expressed in the joint frame. Reading and writing URDF files is
//! `io::urdf`.

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

use crate::geometry::rotation::rotation_from_rpy;

/// Kind of a URDF joint, as far as kinematics is concerned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UrdfJointKind {
    /// Rotation about the axis (`revolute` and `continuous` joints).
    Revolute,
    /// Translation along the axis (`prismatic` joints).
    Prismatic,
    /// No motion (`fixed` joints).
    Fixed,
}

/// One joint of a chain, with its URDF data.
#[derive(Debug, Clone, PartialEq)]
pub struct UrdfJoint {
    /// Joint name (for movable joints, also the CSV column of its reading).
    pub name: String,
    /// Kinematic kind.
    pub kind: UrdfJointKind,
    /// Parent link.
    pub parent: String,
    /// Child link.
    pub child: String,
    /// Origin translation (m), in the parent link frame.
    pub xyz: [f64; 3],
    /// Origin rotation as roll, pitch, yaw (rad): `R = Rz(yaw) Ry(pitch) Rx(roll)`.
    pub rpy: [f64; 3],
    /// Unit joint axis in the joint frame (`(1, 0, 0)` when the URDF gives none, and for a
    /// fixed joint whose axis is zero).
    pub axis: [f64; 3],
    /// `(lower, upper)` position limits (rad or m) of a revolute or prismatic joint.
    /// `None` for fixed and continuous joints, and where the URDF gives no usable range
    /// (missing, infinite, or `lower == upper`, which is what `urdf-rs` reports for an
    /// omitted `<limit>`).
    pub limits: Option<(f64, f64)>,
}

impl UrdfJoint {
    /// The fixed transform from the parent link frame to the joint frame,
    /// `Trans(xyz) * Rz(yaw) * Ry(pitch) * Rx(roll)`.
    pub fn origin(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(self.xyz[0], self.xyz[1], self.xyz[2]),
            rotation_from_rpy(self.rpy),
        )
    }

    /// The joint motion for reading `q`: rotation about the axis by `q` (revolute),
    /// translation along the axis by `q` (prismatic), identity (fixed, `q` ignored).
    pub fn motion(&self, q: f64) -> Isometry3<f64> {
        let axis = Vector3::from(self.axis);
        match self.kind {
            UrdfJointKind::Revolute => Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&Unit::new_normalize(axis), q),
            ),
            UrdfJointKind::Prismatic => Isometry3::from_parts(Translation3::from(axis * q), UnitQuaternion::identity()),
            UrdfJointKind::Fixed => Isometry3::identity(),
        }
    }

    /// Whether the joint moves (revolute or prismatic).
    pub fn is_movable(&self) -> bool {
        self.kind != UrdfJointKind::Fixed
    }
}

/// The serial chain of a URDF robot between a base link and a tip link.
#[derive(Debug, Clone, PartialEq)]
pub struct UrdfChain {
    /// `name` attribute of `<robot>`.
    pub robot_name: String,
    /// The link the chain starts from.
    pub base_link: String,
    /// The link the chain ends at.
    pub tip_link: String,
    /// Every joint (fixed ones included) from base to tip, in that order.
    pub joints: Vec<UrdfJoint>,
}

impl UrdfChain {
    /// The non-fixed joints, base to tip; their names are the joint columns of the CSV.
    pub fn movable(&self) -> impl Iterator<Item = &UrdfJoint> {
        self.joints.iter().filter(|j| j.is_movable())
    }

    /// Number of movable joints, i.e. the length of `q` in [`UrdfChain::forward_kinematics`].
    pub fn num_movable(&self) -> usize {
        self.movable().count()
    }

    /// Reference forward kinematics
    /// `T_base_tip(q) = prod_j Origin_j * Motion_j(q_j)` over the joints base to tip, with
    /// one entry of `q` per movable joint (in the order of [`UrdfChain::movable`]).
    ///
    /// # Panics
    ///
    /// If `q.len()` differs from the number of movable joints: that is a programming
    /// error of the caller, which maps data columns to [`UrdfChain::movable`].
    pub fn forward_kinematics(&self, q: &[f64]) -> Isometry3<f64> {
        assert_eq!(
            q.len(),
            self.num_movable(),
            "forward_kinematics of chain {} -> {}: one reading per movable joint expected",
            self.base_link,
            self.tip_link
        );
        let mut readings = q.iter();
        let mut t = Isometry3::identity();
        for j in &self.joints {
            t *= j.origin();
            if j.is_movable() {
                // Cannot fail: the length was checked above.
                let qj = readings.next().copied().unwrap_or(0.0);
                t *= j.motion(qj);
            }
        }
        t
    }
}
