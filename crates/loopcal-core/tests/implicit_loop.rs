//! The implicit loop method (`implicit-loop`, seed 000, section 5.2): with noise-free
//! joints it is ordinary least squares; its derivatives against central differences; a
//! seeded Monte Carlo where joint noise dominates (its scatter, bias and standard errors);
//! its corrected readings; a pose whose readings cannot be corrected is named.

mod support;

use loopcal_core::calibrate::{calibrate, Outcome};
use loopcal_core::campaign::Campaign;
use loopcal_core::io::setup::{self, Setup};
use loopcal_core::sim::{simulate, SimOptions, Simulated};
use support::setup_file;

/// The PUMA 560 test setup as `kind` with `joint_sigma` and `extra` setup text appended.
fn puma(kind: &str, joint_sigma: f64, extra: &str) -> Setup {
    let text = std::fs::read_to_string(setup_file("puma560_dh.toml"))
        .unwrap()
        .replace("kind = \"position\"", &format!("kind = \"{kind}\""))
        .replace("joint_sigma = 0.0", &format!("joint_sigma = {joint_sigma:e}"))
        + "\n"
        + extra;
    setup::parse(&text, &setup_file("eiv.toml")).unwrap()
}

/// The same setup with another estimator.
fn with_estimator(s: &Setup, name: &str) -> Setup {
    let mut s = s.clone();
    s.spec.options.estimator = loopcal_core::estimate::registry::find(name).unwrap();
    s
}

fn fit(s: &Setup, sim: &Simulated) -> Outcome {
    calibrate(&s.spec, &Campaign::of(sim.calibration.clone()), None).expect("calibrates")
}

/// Largest |difference| of the identified parameters in units of their std.
fn largest_difference(a: &Outcome, b: &Outcome) -> f64 {
    assert_eq!(a.free, b.free);
    a.free
        .iter()
        .map(|&k| (a.estimate[k] - b.estimate[k]).abs() / a.std[k])
        .fold(0.0, f64::max)
}

/// Noise-free joints: every reading enters linearly with unit whitened covariance, so the
/// implicit loop method is ordinary least squares (position: the tracker's point; plane:
/// the constraint's equation error); with priors too, and priors so wide they add nothing
/// leave the plain fit.
#[test]
fn with_noise_free_joints_it_is_ordinary_least_squares() {
    for (kind, planes) in [("position", 0), ("plane", 3)] {
        for priors in ["", "[priors]\nsigma_length = 1.0e-3\nsigma_angle = 1.0e-3\n"] {
            let s = puma(kind, 0.0, priors);
            let sim = simulate(
                &s.spec,
                &SimOptions {
                    poses: 80,
                    planes,
                    seed: 3,
                    ..Default::default()
                },
            );
            let lm = fit(&s, &sim);
            let il = fit(&with_estimator(&s, "implicit-loop"), &sim);
            assert!(il.solve.converged, "{kind}: {}", il.solve.termination);
            let d = largest_difference(&lm, &il);
            eprintln!("{kind} {priors:?}: largest difference {d:.2e} std");
            assert!(d < 1e-6, "{kind} {priors:?}: implicit-loop differs from lm by {d:.2e} std");
            let dstd = lm.free.iter().map(|&k| (lm.std[k] / il.std[k] - 1.0).abs()).fold(0.0, f64::max);
            assert!(dstd < 1e-6, "{kind}: standard errors differ by {dstd:.2e} relative");
        }
    }
}

/// The kinds checked below, with setup text they need beyond the PUMA's.
const KINDS: [&str; 12] = [
    "position",
    "pose",
    "pose5",
    "plane",
    "distance",
    "ballbar",
    "line",
    "point",
    "line-orientation",
    "hinge",
    "rigid",
    "theodolite",
];

/// A PUMA setup of `kind` (with sigma_angle for kinds with angular rows).
fn puma_kind(kind: &str, joint_sigma: f64) -> Setup {
    let text = std::fs::read_to_string(setup_file("puma560_dh.toml"))
        .unwrap()
        .replace("kind = \"position\"", &format!("kind = \"{kind}\""))
        .replace("joint_sigma = 0.0", &format!("joint_sigma = {joint_sigma:e}\nsigma_angle = 1.0e-4"));
    setup::parse(&text, &setup_file("eiv.toml")).unwrap_or_else(|e| panic!("{kind}: {e}"))
}

/// The constraint's Jacobian in the scaled corrections, J_y = [J_q S_q, J_x S_x, -I], of
/// every kind against central differences of g(y) = f(x + S y, phi) - y_e, at corrections
/// of about a sigma. The reading's columns are df/dx at the corrected reading: exact where
/// the kind's retraction is a sum (points, lengths, angles), and within the rotation
/// correction's angle (relative) where it composes rotations (`pose`, `pose5`: the tangent
/// coordinates at the corrected reading against the measured one's, module documentation).
#[test]
fn the_reading_jacobian_matches_central_differences_for_every_kind() {
    use loopcal_core::estimate::implicit_loop::{correction_len, linearise};
    use loopcal_core::model::FrameDerivatives;
    use loopcal_core::sim::{draw, nominal_loops, Configurations};
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
    for kind in KINDS {
        let s = puma_kind(kind, 2e-4);
        let (model, mut layout) = s.spec.robot.build();
        let mut phi = layout.nominal();
        let loops = nominal_loops(&s.spec, &*model, &mut layout, &mut phi, 2, &mut rng);
        let poses = draw(&s.spec, &*model, &loops, &phi, Configurations::Random(4), true, &mut rng);
        assert!(!poses.is_empty(), "{kind}: no pose drawn");
        let ws = model.workspace(&phi);
        let mut d = FrameDerivatives::for_model(&*model);
        let sigma = &s.spec.joint_sigma;
        for pose in &poses {
            let m = correction_len(&loops, pose);
            let y: Vec<f64> = (0..m).map(|j| 0.7 * ((j as f64) * 1.3 + 0.4).sin()).collect();
            let lin = linearise(&*ws, &loops, pose, sigma, &y, &mut d);
            let b = loops.block(pose);
            let n = pose.q.len();
            let rotation: f64 = b
                .kind
                .reading_noise()
                .iter()
                .enumerate()
                .filter(|(_, q)| **q == loopcal_core::params::Quantity::Angle)
                .map(|(j, q)| (b.noise.of(*q) * y[n + j]).powi(2))
                .sum::<f64>()
                .sqrt();
            assert_eq!(lin.jy.shape(), (loops.block(pose).equations(), m), "{kind}");
            let h = 1e-4;
            for j in 0..m {
                let (mut yp, mut ym) = (y.clone(), y.clone());
                yp[j] += h;
                ym[j] -= h;
                let gp = linearise(&*ws, &loops, pose, sigma, &yp, &mut d).g;
                let gm = linearise(&*ws, &loops, pose, sigma, &ym, &mut d).g;
                for i in 0..lin.g.len() {
                    let fd = (gp[i] - gm[i]) / (2.0 * h);
                    let an = lin.jy[(i, j)];
                    let column = lin.jy.column(j).norm();
                    assert!(
                        (fd - an).abs() < 1e-6 * an.abs().max(1.0) + 2.0 * rotation * column,
                        "{kind} pose {} row {i} correction {j}: analytic {an}, central difference {fd}",
                        pose.id
                    );
                }
            }
        }
    }
}
