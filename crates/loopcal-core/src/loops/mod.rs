//! Loop-closure blocks: for one pose, the residual f(x_i, phi) of the loop through the
//! robot and an instrument or passive constraint (seed 000, section 4.1.1), its Jacobian in
//! the parameters (df/dphi), in the joint readings (df/dq) and in the instrument's reading
//! (df/dx). Residuals are whitened by the block's standard deviations, so a correct model
//! leaves unit-variance residuals.
//!
//! Every kind of loop is a [`LoopKind`] in a file of its own, found by name through the
//! [`registry`]; nothing outside this module knows a kind by its name. A kind describes
//! itself (equations per pose C, the end joint that closes the loop, flags, CSV columns),
//! turns CSV values into a [`Reading`], names and starts its own geometry, and builds the
//! [`Closure`] that evaluates a pose: the residual rows and their local derivatives
//! ([`Local`]). [`Block`] applies the chain rule through the robot's Jacobian.
//!
//! | kind | residual | C |
//! |---|---|---|
//! | position | p - p_m | 3 |
//! | pose | p - p_m, s(R R_m^T) | 6 |
//! | pose5 | p - p_m, e_i . (z - u_m) | 5 |
//! | distance | \|p - c\| - offset - d_m | 1 |
//! | ballbar | \|p - c\| - L | 1 |
//! | plane | n̂ . p - offset | 1 |
//! | line | e_i . (v - (v.û) û), v = p - c | 2 |
//! | point | p - c | 3 |
//! | line-orientation | line rows, e_i . (z - û) | 4 |
//! | hinge | line-orientation rows, (p - c) . û | 5 |
//! | rigid | p - t_f, s(R R_f^T) | 6 |
//! | theodolite | pan(p) - pan_m, tilt(p) - tilt_m | 2 |
//!
//! with z the tool z axis, û = u / |u| a unit direction, e_1, e_2 a fixed orthonormal pair
//! perpendicular to the block's start direction (or to the measured direction for `pose5`).

pub mod ballbar;
pub mod block;
pub mod distance;
pub mod hinge;
pub mod line;
pub mod line_orientation;
pub mod local;
pub mod planar_position;
pub mod plane;
pub mod point;
pub mod pose;
pub mod pose5;
pub mod position;
pub mod registry;
pub mod rigid;
mod shared;
pub mod statics;
pub mod theodolite;

use nalgebra::{Isometry3, Vector3};
use rand::RngCore;

pub use crate::campaign::Reading;
use crate::params::Quantity;
pub use block::{Block, Loops, PoseError};
pub use local::Local;

/// Noise of a block: the standard deviation of its length and of its angular equations
/// (and of the reading's length and angle coordinates).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Noise {
    /// Std dev of each length equation (m).
    pub sigma: f64,
    /// Std dev of each angular equation (rad).
    pub sigma_angle: f64,
}

impl Noise {
    /// The std dev of a length or an angle.
    pub fn of(&self, q: Quantity) -> f64 {
        match q {
            Quantity::Angle => self.sigma_angle,
            _ => self.sigma,
        }
    }
}

/// The joint that closes the loop between the tool and ground (seed 000, eq. 7): an
/// instrument is free and sensed in what it measures, a passive constraint has the
/// contact's freedom and no sensor. C = S_J + 6 - f_J for a sensed serial arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EndJoint {
    /// Its freedom f_J.
    pub freedom: usize,
    /// Its sensed degrees of freedom S_J (the instrument's readings per pose).
    pub sensed: usize,
}

/// Properties of a loop kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Flags {
    /// The loop carries a length reference; without one, scaling every length of arm and
    /// constraint together leaves every residual zero (seed 000, section 4.1.1).
    pub length_reference: bool,
    /// The tool's orientation enters the loop (tool roll, pitch, yaw are candidates).
    pub orientation: bool,
    /// The kind measures tool points in the instrument frame, so an unknown instrument pose
    /// can be registered from the data.
    pub registers_base: bool,
    /// Some rows are angles (the block needs `sigma_angle`).
    pub angular_rows: bool,
    /// The block has geometry of its own (a pivot, plane, line, fixture).
    pub own_geometry: bool,
    /// One tool frame only: a single marker.
    pub one_marker: bool,
    /// The instrument's pose cannot be registered and must be given as a start.
    pub needs_base: bool,
}

impl Flags {
    /// No property set (`..Flags::NONE` in a kind's description).
    pub const NONE: Flags = Flags {
        length_reference: false,
        orientation: false,
        registers_base: false,
        angular_rows: false,
        own_geometry: false,
        one_marker: false,
        needs_base: false,
    };
}

/// How a CSV cell is read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColumnUnit {
    /// A length, in the file's length unit.
    Length,
    /// An angle, in the file's angle unit.
    Angle,
    /// A plain number.
    Ratio,
    /// A non-negative integer label; the text says what it labels ("plane id").
    Label(&'static str),
    /// The joint's own unit (the angle unit for revolute joints, the length unit for
    /// prismatic ones), for per-joint columns such as joint rates.
    Joint,
}

/// One CSV column of a reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Column {
    /// Column name.
    pub name: &'static str,
    /// How it is read.
    pub unit: ColumnUnit,
    /// Its value when the column is absent (`None`: the column is required).
    pub default: Option<f64>,
}

impl Column {
    /// A required column.
    pub const fn required(name: &'static str, unit: ColumnUnit) -> Self {
        Column { name, unit, default: None }
    }
}

/// The CSV columns of a kind's reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Columns {
    /// The reading starts with each marker's tool point (`x, y, z` or `x{k}, y{k}, z{k}`),
    /// one pose record per marker.
    pub marker_point: bool,
    /// Further columns, once per row, after the point.
    pub extra: &'static [Column],
    /// Columns once per joint, named by a prefix and the joint number (`tau1 ... taun`),
    /// after the extra ones, joint by joint within each prefix.
    pub per_joint: &'static [Column],
}

impl Columns {
    /// No reading columns (a passive constraint).
    pub const NONE: Columns = Columns {
        marker_point: false,
        extra: &[],
        per_joint: &[],
    };
}

/// What a loop kind is: its name, equations per pose, the end joint that closes the loop,
/// its flags, CSV columns and the noise of its reading's tangent coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Description {
    /// Name in the exchange format (`position`).
    pub name: &'static str,
    /// Equations per pose: the calibration index C of the loop.
    pub equations: usize,
    /// The end joint that closes the loop (so that the calibration index follows from the
    /// mechanism, [`crate::mechanism::Mechanism::serial_loop`]).
    pub end_joint: EndJoint,
    /// Its properties.
    pub flags: Flags,
    /// Its CSV columns.
    pub columns: Columns,
    /// Length or angle of each tangent coordinate of a reading (the coordinates of df/dx
    /// and of instrument noise); empty for a passive constraint.
    pub reading_noise: &'static [Quantity],
}

/// A reading that its kind refuses.
#[derive(Debug, Clone, PartialEq)]
pub struct ColumnError {
    /// The column at fault.
    pub column: &'static str,
    /// Why.
    pub message: String,
}

/// One of a block's own parameters: its full name, quantity and (start or true) value.
#[derive(Debug, Clone, PartialEq)]
pub struct OwnParameter {
    /// Full name (`pivot.x`, `plane0.nz`).
    pub name: String,
    /// Physical kind.
    pub quantity: Quantity,
    /// Value, SI.
    pub value: f64,
}

impl OwnParameter {
    /// A parameter.
    pub fn new(name: impl Into<String>, quantity: Quantity, value: f64) -> Self {
        OwnParameter {
            name: name.into(),
            quantity,
            value,
        }
    }
}

/// Where a block's own parameter sits in the full parameter vector.
#[derive(Debug, Clone, PartialEq)]
pub struct OwnSlot {
    /// Index into phi.
    pub index: usize,
    /// Full name.
    pub name: String,
}

/// Own parameters of a kind that form a unit vector up to a gauge ([`LoopKind::unit_vectors`]).
#[derive(Debug, Clone, Copy)]
pub struct UnitVector {
    /// Short names of its three components (after the instance's `prefix.`).
    pub components: [&'static str; 3],
    /// A parameter whose sign flips with the vector's (the vector and it together are the
    /// gauge); the report makes it non-negative.
    pub sign_from: Option<&'static str>,
}

/// A kind of loop closure: an instrument or a passive constraint (module documentation).
pub trait LoopKind: Send + Sync {
    /// What the kind is ([`Description`]).
    fn describe(&self) -> &Description;
    /// Name in the exchange format (`position`).
    fn name(&self) -> &'static str {
        self.describe().name
    }
    /// Equations per pose: the calibration index C of the loop.
    fn equations(&self) -> usize {
        self.describe().equations
    }
    /// The end joint that closes the loop.
    fn end_joint(&self) -> EndJoint {
        self.describe().end_joint
    }
    /// Its properties.
    fn flags(&self) -> Flags {
        self.describe().flags
    }
    /// Its CSV columns.
    fn columns(&self) -> Columns {
        self.describe().columns
    }
    /// Its own parameters that are unit vectors up to a length (and a sign) the data cannot
    /// fix (a gauge): reported normalised after the fit ([`crate::calibrate::gauge`]).
    fn unit_vectors(&self) -> &'static [UnitVector] {
        &[]
    }
    /// Length or angle of each tangent coordinate of a reading.
    fn reading_noise(&self) -> &'static [Quantity] {
        self.describe().reading_noise
    }
    /// The reading of one record from its column values (SI; the marker's point first when
    /// `marker_point`), checked.
    fn reading(&self, values: Vec<f64>) -> Result<Reading, ColumnError> {
        Ok(Reading::new(values))
    }
    /// The reading moved by `dx` in its tangent coordinates (the retraction that defines
    /// them, and how simulated noise is added).
    fn perturb(&self, reading: &Reading, _dx: &[f64]) -> Reading {
        reading.clone()
    }
    /// The measured tool point in the instrument frame, for kinds that register the base.
    fn measured_point(&self, _reading: &Reading) -> Option<Vector3<f64>> {
        None
    }
    /// The mean of repeated readings of one pose (component-wise; kinds with unit
    /// quaternions or directions renormalise them).
    fn average(&self, readings: &[&Reading]) -> Reading {
        let n = readings.first().map_or(0, |r| r.values.len());
        let k = readings.len().max(1) as f64;
        Reading::new((0..n).map(|i| readings.iter().map(|r| r.values[i]).sum::<f64>() / k).collect())
    }
    /// The measured tool orientation in the instrument frame, for kinds that measure one
    /// in full.
    fn measured_orientation(&self, _reading: &Reading) -> Option<nalgebra::UnitQuaternion<f64>> {
        None
    }
    /// The quantity of `name` if it is one of this kind's own parameters (user guesses).
    fn guess_quantity(&self, _name: &str) -> Option<Quantity> {
        None
    }
    /// Its own parameters with start values fitted to the nominal predictions: the tool
    /// frame the nominal model predicts for each calibration record, with its reading.
    fn start(&self, _data: &[(Isometry3<f64>, &Reading)]) -> Vec<OwnParameter> {
        Vec::new()
    }
    /// True geometry of a simulated campaign, placed around the tool frame `f0`
    /// (`instances` of it for kinds that take several, such as planes).
    fn simulated(&self, _f0: &Isometry3<f64>, _instances: usize, _rng: &mut dyn RngCore) -> Vec<OwnParameter> {
        Vec::new()
    }
    /// The closure of a block whose own parameters sit at `own` (in [`Self::start`] order)
    /// with values in `phi`.
    fn closure(&self, own: &[OwnSlot], phi: &[f64]) -> Box<dyn Closure>;
    /// Noise keys of `[measurement]` this kind needs beyond `sigma` (all required), with
    /// their file units ([`ColumnUnit::Joint`]: the joints' own units).
    fn extra_sigmas(&self) -> &'static [(&'static str, ColumnUnit)] {
        &[]
    }
    /// The kind of the `[validation]` data when it is not this one (the data of the
    /// Jacobian measurement method are scored on measured tool points).
    fn validation_kind(&self) -> Option<&'static str> {
        None
    }
}

/// A loop kind with its own geometry in place: evaluates one pose.
pub trait Closure: Send + Sync + std::fmt::Debug {
    /// Residual rows and their local derivatives at tool frame `frame` (angular rows at
    /// `lever` metres).
    fn evaluate(&self, phi: &[f64], frame: &Isometry3<f64>, reading: &Reading, lever: f64) -> Local;
    /// The raw loop-closure error of a pose (see [`PoseError`]); by default the norm of the
    /// rows, angular rows converted to metres at the lever.
    fn pose_error(&self, phi: &[f64], frame: &Isometry3<f64>, reading: &Reading, lever: f64) -> PoseError {
        PoseError {
            position: self.evaluate(phi, frame, reading, lever).metres(),
            angle: None,
            delta: None,
        }
    }
    /// The noise-free reading of a sensed kind at tool frame `frame` (simulation).
    fn reading(&self, _phi: &[f64], _frame: &Isometry3<f64>) -> Reading {
        Reading::none()
    }
    /// The reading of the `i`-th simulated pose of a passive constraint (which plane).
    fn constraint_reading(&self, _i: usize) -> Reading {
        Reading::none()
    }
    /// Whether a configuration that meets the constraint is a real pose (not the antipodal
    /// solution of a direction equation).
    fn admissible(&self, _phi: &[f64], _frame: &Isometry3<f64>) -> bool {
        true
    }
    /// Whether this block can evaluate `reading` (a plane it knows).
    fn check(&self, _reading: &Reading) -> Result<(), ColumnError> {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{DMatrix, UnitQuaternion};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::mechanism::Mechanism;
    use crate::model::JointType;

    /// A kind's closure around a random frame: (closure, phi, a frame near the geometry, a
    /// reading at it).
    fn instance(kind: &dyn LoopKind, rng: &mut ChaCha8Rng) -> (Box<dyn Closure>, Vec<f64>, Isometry3<f64>, Reading) {
        let f0 = Isometry3::new(Vector3::new(0.4, -0.3, 0.6), Vector3::new(0.3, -0.5, 0.2));
        let own = kind.simulated(&f0, 2, rng);
        let phi: Vec<f64> = own.iter().map(|p| p.value).collect();
        let slots: Vec<OwnSlot> = own
            .iter()
            .enumerate()
            .map(|(index, p)| OwnSlot {
                index,
                name: p.name.clone(),
            })
            .collect();
        let closure = kind.closure(&slots, &phi);
        // Off the constraint, so that every row is non-zero.
        let frame = Isometry3::from_parts(
            (f0.translation.vector + Vector3::new(0.011, -0.007, 0.013)).into(),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.02, 0.03, -0.01)) * f0.rotation,
        );
        let reading = if kind.end_joint().sensed == 0 {
            closure.constraint_reading(1)
        } else {
            let exact = closure.reading(&phi, &f0);
            let dx: Vec<f64> = (0..kind.reading_noise().len()).map(|j| 0.01 * (j as f64 + 1.0).sin()).collect();
            kind.perturb(&exact, &dx)
        };
        (closure, phi, frame, reading)
    }

    /// Every kind's local derivatives (tool point, tool rotation, own parameters, reading)
    /// against central differences.
    #[test]
    fn local_derivatives_match_central_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let h = 1e-6;
        for kind in registry::all() {
            let name = kind.name();
            let (c, phi, frame, reading) = instance(kind, &mut rng);
            let l = c.evaluate(&phi, &frame, &reading, 0.1);
            assert_eq!(l.rows, kind.equations(), "{name}");
            assert_eq!(l.nx, kind.reading_noise().len(), "{name}");
            let eval = |f: &Isometry3<f64>, p: &[f64], r: &Reading| c.evaluate(p, f, r, 0.1);
            for a in 0..3 {
                let mut d = Vector3::zeros();
                d[a] = h;
                let t = frame.translation.vector;
                let fp = Isometry3::from_parts((t + d).into(), frame.rotation);
                let fm = Isometry3::from_parts((t - d).into(), frame.rotation);
                let wp = Isometry3::from_parts(frame.translation, UnitQuaternion::from_scaled_axis(d) * frame.rotation);
                let wm = Isometry3::from_parts(frame.translation, UnitQuaternion::from_scaled_axis(-d) * frame.rotation);
                let (lp, lm) = (eval(&fp, &phi, &reading), eval(&fm, &phi, &reading));
                let (lwp, lwm) = (eval(&wp, &phi, &reading), eval(&wm, &phi, &reading));
                for i in 0..l.rows {
                    let fd = (lp.r[i] - lm.r[i]) / (2.0 * h);
                    assert!((fd - l.dp[i][a]).abs() < 1e-7, "{name} row {i} dp{a}: {fd} vs {}", l.dp[i][a]);
                    let fd = (lwp.r[i] - lwm.r[i]) / (2.0 * h);
                    assert!((fd - l.dw[i][a]).abs() < 1e-7, "{name} row {i} dw{a}: {fd} vs {}", l.dw[i][a]);
                }
            }
            for j in 0..l.ntheta {
                let k = l.theta[j];
                let (mut a, mut b) = (phi.clone(), phi.clone());
                a[k] += h;
                b[k] -= h;
                let (la, lb) = (eval(&frame, &a, &reading), eval(&frame, &b, &reading));
                for i in 0..l.rows {
                    let fd = (la.r[i] - lb.r[i]) / (2.0 * h);
                    assert!(
                        (fd - l.dtheta[i][j]).abs() < 1e-7,
                        "{name} row {i} theta{j}: {fd} vs {}",
                        l.dtheta[i][j]
                    );
                }
            }
            for j in 0..l.nx {
                let mut dx = vec![0.0; l.nx];
                dx[j] = h;
                let rp = kind.perturb(&reading, &dx);
                dx[j] = -h;
                let rm = kind.perturb(&reading, &dx);
                let (la, lb) = (eval(&frame, &phi, &rp), eval(&frame, &phi, &rm));
                for i in 0..l.rows {
                    let fd = (la.r[i] - lb.r[i]) / (2.0 * h);
                    assert!((fd - l.dx[i][j]).abs() < 1e-7, "{name} row {i} x{j}: {fd} vs {}", l.dx[i][j]);
                }
            }
        }
    }

    /// At a noise-free reading the instrument's noise, mapped through df/dx and whitened by
    /// the rows' sigmas, has unit covariance: the rows' whitening and the reading's noise
    /// model agree ([`Block::reading_jacobian`]).
    #[test]
    fn whitened_reading_noise_has_unit_covariance() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for kind in registry::all().into_iter().filter(|k| k.end_joint().sensed > 0) {
            let (c, phi, frame, _) = instance(kind, &mut rng);
            let pose = crate::campaign::PoseRecord::new("1", 2, crate::campaign::Joints::new(), c.reading(&phi, &frame));
            let block = Block {
                name: kind.name().into(),
                kind,
                noise: Noise {
                    sigma: 2e-5,
                    sigma_angle: 1e-4,
                },
                own: (0..phi.len()).collect(),
                tool_length: 0.1,
                closure: std::sync::Arc::from(c),
            };
            let jx = block.reading_jacobian(&phi, &frame, &pose);
            assert_eq!(jx.shape(), (kind.equations(), kind.reading_noise().len()), "{}", kind.name());
            let cov = &jx * jx.transpose();
            assert!((cov - DMatrix::identity(jx.nrows(), jx.nrows())).norm() < 1e-9, "{}", kind.name());
        }
    }

    /// The calibration index of a 6R arm closed by each kind's end joint is the kind's
    /// number of equations per pose (seed 000, eq. 7: C = S_J + D_J).
    #[test]
    fn each_kinds_end_joint_gives_its_calibration_index() {
        for kind in registry::all() {
            let end = kind.end_joint();
            let m = Mechanism::serial_loop(&[JointType::Revolute; 6], end.freedom, end.sensed).unwrap();
            assert_eq!(m.index().calibration_index, kind.equations() as i64, "{}", kind.name());
        }
    }
}
