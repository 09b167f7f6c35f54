//! A loop kind defined outside the library: the tool point held on a sphere of unknown
//! centre c and radius R (a ball seated in a spherical cup, moved over its surface), C = 1:
//!
//! ```text
//!     f = |p - c| - R
//! ```
//!
//! It is registered by name, then a setup that says `kind = "sphere"` simulates a campaign
//! and calibrates it like any built-in kind. Run with
//! `cargo run --release -p loopcal-core --example custom_loop_kind`; it exits with status 1
//! when the calibration does not reach the noise limit.

use std::process::ExitCode;

use loopcal_core::calibrate::calibrate;
use loopcal_core::campaign::{Campaign, Reading};
use loopcal_core::geometry::fit::sphere_fit;
use loopcal_core::io::setup;
use loopcal_core::loops::local::v3;
use loopcal_core::loops::{registry, Closure, Columns, Description, EndJoint, Flags, Local, LoopKind, OwnParameter, OwnSlot};
use loopcal_core::params::Quantity;
use loopcal_core::sim::{simulate, SimOptions};
use nalgebra::{Isometry3, Vector3};
use rand::RngCore;
use rand_distr::{Distribution, StandardNormal};

/// The `sphere` kind.
struct Sphere;

const NAMES: [(&str, Quantity); 4] = [
    ("sphere.cx", Quantity::Length),
    ("sphere.cy", Quantity::Length),
    ("sphere.cz", Quantity::Length),
    ("sphere.radius", Quantity::Length),
];

fn own(values: [f64; 4]) -> Vec<OwnParameter> {
    NAMES.iter().zip(values).map(|((n, q), v)| OwnParameter::new(*n, *q, v)).collect()
}

/// One equation per pose; a point held on a surface is an end joint of five freedoms, none
/// sensed; no CSV columns but the joints'.
const DESCRIPTION: Description = Description {
    name: "sphere",
    equations: 1,
    end_joint: EndJoint { freedom: 5, sensed: 0 },
    flags: Flags {
        own_geometry: true,
        ..Flags::NONE
    },
    columns: Columns::NONE,
    reading_noise: &[],
};

impl LoopKind for Sphere {
    fn describe(&self) -> &Description {
        &DESCRIPTION
    }
    fn guess_quantity(&self, name: &str) -> Option<Quantity> {
        NAMES.iter().find(|(n, _)| *n == name).map(|(_, q)| *q)
    }
    /// Centre and radius from an algebraic sphere fit of the nominal predictions.
    fn start(&self, data: &[(Isometry3<f64>, &Reading)]) -> Vec<OwnParameter> {
        let pts: Vec<Vector3<f64>> = data.iter().map(|(f, _)| f.translation.vector).collect();
        let (c, r) = sphere_fit(&pts).unwrap_or((Vector3::zeros(), 0.3));
        own([c.x, c.y, c.z, r])
    }
    /// A 0.3 m sphere whose surface passes through the tool point at `f0`.
    fn simulated(&self, f0: &Isometry3<f64>, _instances: usize, rng: &mut dyn RngCore) -> Vec<OwnParameter> {
        let dir = Vector3::<f64>::from_fn(|_, _| StandardNormal.sample(rng)).normalize();
        let c = f0.translation.vector + dir * 0.3;
        own([c.x, c.y, c.z, 0.3])
    }
    fn closure(&self, own: &[OwnSlot], _phi: &[f64]) -> Box<dyn Closure> {
        Box::new(SphereClosure(own.iter().map(|s| s.index).collect()))
    }
}

/// A sphere whose centre and radius sit at these parameter indices.
#[derive(Debug)]
struct SphereClosure(Vec<usize>);

impl Closure for SphereClosure {
    fn evaluate(&self, phi: &[f64], frame: &Isometry3<f64>, _reading: &Reading, lever: f64) -> Local {
        let k = &self.0;
        let v = frame.translation.vector - v3(phi, &k[..3]);
        let d = v.norm().max(f64::MIN_POSITIVE);
        let mut l = Local::new(1, lever);
        l.set_theta(k);
        l.r[0] = d - phi[k[3]];
        l.dp[0] = v / d;
        for j in 0..3 {
            l.dtheta[0][j] = -v[j] / d;
        }
        l.dtheta[0][3] = -1.0;
        l
    }
}

fn main() -> ExitCode {
    registry::register(&Sphere).expect("`sphere` is a new name");
    let text = include_str!("../../../examples/puma560/setup.toml")
        .replace("kind = \"position\"", "kind = \"sphere\"")
        .replace(
            "[robot.tool]",
            "[robot.base]\nxyz = [1.2, 0.3, -0.2]\nrpy = [0.0, 0.0, 2.5]\n\n[robot.tool]",
        );
    let s = setup::parse(&text, std::path::Path::new("examples/puma560/sphere.toml")).expect("a sphere setup");
    let sigma = s.spec.blocks[0].noise.sigma;
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: 300,
            validation_poses: 100,
            seed: 11,
            ..Default::default()
        },
    );
    let o = calibrate(&s.spec, &Campaign::of(sim.calibration), Some(&Campaign::of(sim.validation))).expect("calibrates");
    let (before, after) = o.validation.as_ref().expect("validation data");
    let truth_radius = sim.truth[sim.layout.index_of("sphere.radius").unwrap()];
    let k = o.layout.index_of("sphere.radius").unwrap();
    println!(
        "sphere: {} poses, {} parameters identified, variance factor {:.3}",
        o.poses,
        o.free.len(),
        o.covariance.variance_factor
    );
    println!(
        "calibration rms {:.2} um (noise {:.0} um); validation rms {:.2} um -> {:.2} um (noise-free poses)",
        o.calibration.1.rms * 1e6,
        sigma * 1e6,
        before.rms * 1e6,
        after.rms * 1e6
    );
    println!(
        "sphere radius {:.6} mm +- {:.6} mm (true {:.6} mm)",
        o.estimate[k] * 1e3,
        o.std[k] * 1e3,
        truth_radius * 1e3
    );
    let at_noise_limit =
        o.solve.converged && after.rms < 0.5 * sigma && before.rms > 10.0 * sigma && (o.covariance.variance_factor - 1.0).abs() < 0.3;
    if at_noise_limit {
        ExitCode::SUCCESS
    } else {
        eprintln!("error: the sphere campaign did not calibrate to the noise limit");
        ExitCode::from(1)
    }
}
