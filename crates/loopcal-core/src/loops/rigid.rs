//! `rigid`: the tool rigidly fixed to an unknown fixture (C = 6, no reading): p - t_f and
//! s(R R_f^T), with R_f = Rz(yaw) Ry(pitch) Rx(roll). Own parameters `fixture.x` ...
//! `fixture.yaw`. A fixture needs a redundant arm (or several fixtures).

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use rand::RngCore;

use super::local::v3;
use super::shared::{indices, named, quantity_in};
use super::{Closure, Columns, Description, EndJoint, Flags, Local, LoopKind, OwnParameter, OwnSlot, Reading};
use crate::geometry::fit::centroid;
use crate::geometry::rotation::{rotation_error, rotation_error_wrt_reference, rpy_of};
use crate::params::Quantity;

/// The `rigid` kind.
#[derive(Debug)]
pub struct Rigid;

const FIXTURE: [(&str, Quantity); 6] = [
    ("x", Quantity::Length),
    ("y", Quantity::Length),
    ("z", Quantity::Length),
    ("roll", Quantity::Angle),
    ("pitch", Quantity::Angle),
    ("yaw", Quantity::Angle),
];

fn fixture(p: &Vector3<f64>, r: &UnitQuaternion<f64>) -> Vec<OwnParameter> {
    let [roll, pitch, yaw] = rpy_of(r);
    named("fixture", &FIXTURE, &[p.x, p.y, p.z, roll, pitch, yaw])
}

/// What the `rigid` kind is.
const DESCRIPTION: Description = Description {
    name: "rigid",
    equations: 6,
    end_joint: EndJoint { freedom: 0, sensed: 0 },
    flags: Flags {
        orientation: true,
        angular_rows: true,
        own_geometry: true,
        ..Flags::NONE
    },
    columns: Columns::NONE,
    reading_noise: &[],
};

impl LoopKind for Rigid {
    fn describe(&self) -> &Description {
        &DESCRIPTION
    }
    fn guess_quantity(&self, name: &str) -> Option<Quantity> {
        quantity_in("fixture", &FIXTURE, name)
    }
    /// The centroid of the predicted points and the first predicted orientation.
    fn start(&self, data: &[(Isometry3<f64>, &Reading)]) -> Vec<OwnParameter> {
        let pts: Vec<_> = data.iter().map(|(f, _)| f.translation.vector).collect();
        let r = data.first().map(|(f, _)| f.rotation).unwrap_or_else(UnitQuaternion::identity);
        fixture(&centroid(&pts), &r)
    }
    /// The tool frame at `f0`.
    fn simulated(&self, f0: &Isometry3<f64>, _instances: usize, _rng: &mut dyn RngCore) -> Vec<OwnParameter> {
        fixture(&f0.translation.vector, &f0.rotation)
    }
    fn closure(&self, own: &[OwnSlot], _phi: &[f64]) -> Box<dyn Closure> {
        Box::new(RigidClosure(indices(own)))
    }
}

#[derive(Debug)]
struct RigidClosure(Vec<usize>);

impl RigidClosure {
    fn fixture_rotation(&self, phi: &[f64]) -> UnitQuaternion<f64> {
        let own = &self.0;
        UnitQuaternion::from_euler_angles(phi[own[3]], phi[own[4]], phi[own[5]])
    }
}

impl Closure for RigidClosure {
    fn evaluate(&self, phi: &[f64], frame: &Isometry3<f64>, _r: &Reading, lever: f64) -> Local {
        let own = &self.0;
        let rot = frame.rotation;
        let mut l = Local::new(6, lever);
        l.set_theta(&own[..6]);
        l.point_rows(0, &frame.translation.vector, &v3(phi, &own[..3]), true, None);
        let (pitch, yaw) = (phi[own[4]], phi[own[5]]);
        let rf = self.fixture_rotation(phi);
        let (s, d) = rotation_error(&rot, &rf);
        let dmeas = rotation_error_wrt_reference(&rot, &rf);
        // World angular rates of Rz(yaw) Ry(pitch) Rx(roll) per unit roll, pitch, yaw.
        let rz = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
        let ry = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), pitch);
        let rates = [rz * ry * Vector3::x(), rz * Vector3::y(), Vector3::z()];
        for i in 0..3 {
            l.r[3 + i] = s[i];
            l.angular[3 + i] = true;
            l.dw[3 + i] = d.row(i).transpose();
            for (j, w) in rates.iter().enumerate() {
                l.dtheta[3 + i][3 + j] = (dmeas.row(i) * w)[0];
            }
        }
        l
    }
    /// The rotation-error vector also vanishes for a half-turn about any axis.
    fn admissible(&self, phi: &[f64], frame: &Isometry3<f64>) -> bool {
        frame.rotation.angle_to(&self.fixture_rotation(phi)) <= std::f64::consts::FRAC_PI_2
    }
}
