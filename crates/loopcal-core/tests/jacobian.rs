//! The Jacobian measurement method (seed 003, section 2): noise-free torques and wrenches
//! (or rates and twists) give the exact arm for 5, 6 and 7 joints, noisy ones standard
//! errors that match the Monte Carlo scatter, and bad data are named.

mod support;

use loopcal_core::calibrate::{calibrate, Outcome};
use loopcal_core::campaign::Campaign;
use loopcal_core::io::setup::{self, Setup};
use loopcal_core::sim::{simulate, SimOptions};
use support::setup_file;

/// The test setup `name` measured by `kind` (`wrench` or `twist`) with the paper's sensors
/// (force/torque sensor about 1 % of full scale, joint torques 1 part in 2000), their noise
/// scaled by `scale` (the corrected least squares trusts the stated regressor noise, so
/// noise-free data are stated nearly noise-free).
fn statics_setup(name: &str, kind: &str, scale: f64) -> Setup {
    let path = setup_file(name);
    let text = std::fs::read_to_string(&path).unwrap();
    let start = text.find("[measurement]").unwrap();
    let end = text[start..].find("\n[").map_or(text.len(), |e| start + e + 1);
    let noise = if kind == "wrench" {
        format!(
            "sigma_torque = {}\nsigma_force = {}\nsigma_moment = {}\n",
            0.05 * scale,
            0.5 * scale,
            0.05 * scale
        )
    } else {
        format!(
            "sigma_rate = {}\nsigma_velocity = {}\nsigma_angular_velocity = {}\n",
            1e-3 * scale,
            1e-4 * scale,
            1e-4 * scale
        )
    };
    let measurement = format!("[measurement]\nkind = \"{kind}\"\n{noise}data = \"unused.csv\"\n\n");
    let mut text = format!("{}{}{}", &text[..start], measurement, &text[end..]);
    text = text.replace("[method]\nestimator = \"cpa\"\n", "");
    text.push_str("\n[method]\nestimator = \"jacobian\"\n");
    setup::parse(&text, &path).unwrap_or_else(|e| panic!("{name} {kind}: {e}\n{text}"))
}

fn run(s: &Setup, opts: &SimOptions) -> (Outcome, loopcal_core::sim::Simulated) {
    let sim = simulate(&s.spec, opts);
    let o = calibrate(
        &s.spec,
        &Campaign::of(sim.calibration.clone()),
        Some(&Campaign::of(sim.validation.clone())),
    )
    .unwrap();
    (o, sim)
}

/// Noise-free data give the exact arm: the derived model predicts the sensor origin on
/// random validation configurations to 1e-9 m, for the Sarcos-like 5-DOF arm (section 2.2,
/// pseudoinverse), the PUMA (6 joints) and the Panda (7 joints, section 2.3), from wrenches
/// and from twists, with one and with several configurations.
#[test]
fn noise_free_data_give_the_exact_arm() {
    for name in ["sarcos5_dh_cpa.toml", "puma560_dh.toml", "panda_mdh_pose.toml"] {
        for kind in ["wrench", "twist"] {
            let s = statics_setup(name, kind, 1e-9);
            for poses in [14, 60] {
                let (o, _) = run(
                    &s,
                    &SimOptions {
                        poses,
                        validation_poses: 40,
                        noise_free: true,
                        seed: 3,
                        ..Default::default()
                    },
                );
                let v = o.validation.as_ref().unwrap().1.rms;
                eprintln!("{name} {kind} {} configurations: validation {v:.2e} m", o.jacobians.len());
                assert!(v < 1e-9, "{name} {kind}: {v}");
                assert_eq!(o.axes.len(), o.robot.joint_types().len());
                assert!(o.calibration.1.rms.is_nan(), "no tool-point errors on wrench data");
            }
        }
    }
}

/// Noisy wrenches on the Sarcos-like arm (the paper's sensors, three configurations): over
/// 200 seeded campaigns each derived parameter scatters about its noise-free value as its
/// reported standard error says (z-score RMS within 0.8-1.25, overall within 0.1 of 1),
/// without bias beyond the Monte Carlo error.
#[test]
fn reported_standard_errors_match_the_scatter() {
    let noisy_setup = statics_setup("sarcos5_dh_cpa.toml", "wrench", 1.0);
    let exact_setup = statics_setup("sarcos5_dh_cpa.toml", "wrench", 1e-9);
    let z = support::z_scores(200, |r| {
        let opts = SimOptions {
            poses: 30,
            validation_poses: 0,
            seed: 500 + r,
            ..Default::default()
        };
        let noisy = simulate(&noisy_setup.spec, &opts);
        let clean = simulate(&noisy_setup.spec, &SimOptions { noise_free: true, ..opts });
        (
            calibrate(&noisy_setup.spec, &Campaign::of(noisy.calibration), None).unwrap(),
            calibrate(&exact_setup.spec, &Campaign::of(clean.calibration), None).unwrap(),
        )
    });
    let (bad, overall) = support::z_check(&z);
    assert!(bad.is_empty(), "{bad:?}");
    assert!((overall - 1.0).abs() < 0.1, "{overall}");
}

/// Bad data are named: too few torque applications, wrench sets that repeat each other (a
/// singular set), a configuration whose rows disagree on the joint readings; and setups the
/// method cannot serve.
#[test]
fn bad_data_are_named() {
    let s = statics_setup("puma560_dh.toml", "wrench", 1.0);
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: 24,
            seed: 4,
            ..Default::default()
        },
    );
    let err = |poses: Vec<loopcal_core::campaign::PoseRecord>| match calibrate(&s.spec, &Campaign::of(poses), None) {
        Ok(_) => panic!("expected an error"),
        Err(e) => e.to_string(),
    };
    let first: Vec<_> = sim.calibration.iter().filter(|p| p.reading.values[0] == 1.0).cloned().collect();
    let e = err(first[..5].to_vec());
    assert!(
        e.contains("configuration 1") && e.contains("5 rows") && e.contains("at least 7"),
        "{e}"
    );
    // Twelve rows (distinct ids: not repeated samples) of only two wrenches.
    let repeated: Vec<_> = (0..12)
        .map(|i| loopcal_core::campaign::PoseRecord {
            id: format!("r{i}").into(),
            line: (i + 2) as u32,
            ..first[i % 2].clone()
        })
        .collect();
    let e = err(repeated);
    assert!(e.contains("configuration 1") && e.contains("do not span"), "{e}");
    let mut moved = sim.calibration.clone();
    moved[3].q[2] += 0.01;
    let e = err(moved);
    assert!(e.contains("configuration 1") && e.contains("joint 3"), "{e}");
    // A position setup with the jacobian estimator.
    let mut wrong = s.spec.clone();
    wrong.blocks[0].kind = loopcal_core::loops::registry::find("position").unwrap();
    wrong.blocks.truncate(1);
    let e = match calibrate(&wrong, &Campaign::of(Vec::new()), None) {
        Ok(_) => panic!("expected an error"),
        Err(e) => e.to_string(),
    };
    assert!(e.contains("wrench") || e.contains("twist"), "{e}");
}
