//! The elementary transforms that chains are made of (see [`super::chain`]): a rotation
//! about or a translation along a fixed unit axis, or a constant transform, with an amount
//! affine in the parameters and one joint reading.

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

/// The motion of an elementary transform.
#[derive(Debug, Clone, PartialEq)]
pub enum Motion {
    /// Rotation by v about a unit axis of the preceding frame.
    Rotate(Unit<Vector3<f64>>),
    /// Translation by v along a unit axis of the preceding frame.
    Translate(Unit<Vector3<f64>>),
    /// A constant transform (no amount).
    Fixed(Isometry3<f64>),
}

/// One elementary transform and how its amount depends on parameters and readings.
#[derive(Debug, Clone, PartialEq)]
pub struct Element {
    /// What the element does.
    pub motion: Motion,
    /// Constant part c_e of the amount.
    pub constant: f64,
    /// Parameters whose values are added to the amount.
    pub params: Vec<usize>,
    /// Joint whose reading is added to the amount (0-based).
    pub joint: Option<usize>,
    /// Gain parameter g: the reading enters as (1 + phi_g) q.
    pub gain: Option<usize>,
}

impl Element {
    /// A rotation about local x, y or z (`axis` 0, 1, 2) whose amount is the sum of `params`.
    pub fn rot(axis: usize, params: Vec<usize>) -> Self {
        Element {
            motion: Motion::Rotate(unit_axis(axis)),
            constant: 0.0,
            params,
            joint: None,
            gain: None,
        }
    }
    /// A translation along local x, y or z whose amount is the sum of `params`.
    pub fn trans(axis: usize, params: Vec<usize>) -> Self {
        Element {
            motion: Motion::Translate(unit_axis(axis)),
            constant: 0.0,
            params,
            joint: None,
            gain: None,
        }
    }
    /// Adds joint `j`'s reading (with an optional gain parameter) to the amount.
    pub fn with_joint(mut self, j: usize, gain: Option<usize>) -> Self {
        self.joint = Some(j);
        self.gain = gain;
        self
    }
    /// The element's amount for parameter values `phi` and readings `q`.
    #[inline]
    pub fn amount(&self, phi: &[f64], q: &[f64]) -> f64 {
        let mut v = self.fixed_amount(phi);
        if let Some((j, scale)) = self.reading_scale(phi) {
            v += scale * q[j];
        }
        v
    }
    /// The part of the amount that does not depend on a reading: c_e + sum of its parameters.
    #[inline]
    pub fn fixed_amount(&self, phi: &[f64]) -> f64 {
        let mut v = self.constant;
        for &p in &self.params {
            v += phi[p];
        }
        v
    }
    /// The joint whose reading enters the amount and its factor 1 + phi_g.
    #[inline]
    pub fn reading_scale(&self, phi: &[f64]) -> Option<(usize, f64)> {
        self.joint.map(|j| (j, 1.0 + self.gain.map_or(0.0, |g| phi[g])))
    }
    /// The transform for amount `v`.
    #[inline]
    pub fn transform(&self, v: f64) -> Isometry3<f64> {
        match &self.motion {
            Motion::Rotate(a) => Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_axis_angle(a, v)),
            Motion::Translate(a) => Isometry3::from_parts(Translation3::from(a.into_inner() * v), UnitQuaternion::identity()),
            Motion::Fixed(t) => *t,
        }
    }
}

/// Unit x, y or z axis.
pub fn unit_axis(axis: usize) -> Unit<Vector3<f64>> {
    match axis {
        0 => Vector3::x_axis(),
        1 => Vector3::y_axis(),
        _ => Vector3::z_axis(),
    }
}
