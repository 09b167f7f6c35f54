//! Circle point analysis: noise-free sweeps give the exact arm, noisy ones standard errors
//! that match the Monte Carlo scatter, a wrong nominal does no harm, and degenerate sweeps
//! are named.

mod support;

use loopcal_core::calibrate::calibrate;
use loopcal_core::campaign::Campaign;
use loopcal_core::estimate::registry;
use loopcal_core::sim::{simulate, SimOptions};
use support::load_setup;

/// The setup `name` calibrated by `estimator`.
fn with_estimator(name: &str, estimator: &str) -> loopcal_core::io::setup::Setup {
    let mut s = load_setup(name);
    s.spec.options.estimator = registry::find(estimator).expect("a built-in estimator");
    s
}

/// Noise-free sweeps: the derived arm reproduces the true one on random validation poses to
/// 1e-9 m, for DH position (PUMA: parallel axes 2 and 3), MDH pose (Panda, 7 joints, tool
/// orientation from the measured orientations) and the Sarcos-like 5-DOF arm.
#[test]
fn noise_free_sweeps_give_the_exact_arm() {
    for name in ["puma560_dh.toml", "panda_mdh_pose.toml", "sarcos5_dh_cpa.toml"] {
        let s = with_estimator(name, "cpa");
        let sim = simulate(
            &s.spec,
            &SimOptions {
                poses: 150,
                noise_free: true,
                seed: 5,
                ..Default::default()
            },
        );
        assert!(sim.calibration.iter().all(|p| p.joint.is_some()), "{name}: the simulator sweeps");
        let o = calibrate(&s.spec, &Campaign::of(sim.calibration), Some(&Campaign::of(sim.validation))).unwrap();
        let v = &o.validation.as_ref().unwrap().1;
        eprintln!("{name}: validation {:.2e} m, angle {:?} rad", v.rms, v.rms_angle);
        assert!(v.rms < 1e-9, "{name}: validation {}", v.rms);
        assert!(v.rms_angle.is_none_or(|a| a < 1e-9), "{name}: angle {:?}", v.rms_angle);
        assert_eq!(o.axes.len(), o.robot.joint_types().len());
        assert_eq!(o.solve.iterations, 0);
    }
}

/// Noisy sweeps of the Sarcos-like arm (σ = 0.1 mm, 30 points per joint): over 200 seeded
/// campaigns, each derived parameter's scatter about its noise-free value matches the
/// reported standard error (z-score RMS within 0.8-1.25 for each, 0.9-1.1 overall) and shows
/// no bias beyond the Monte Carlo error.
#[test]
fn reported_standard_errors_match_the_scatter() {
    let s = with_estimator("sarcos5_dh_cpa.toml", "cpa");
    let runs = 200;
    let mut z: Vec<Vec<f64>> = Vec::new();
    let mut names = Vec::new();
    for r in 0..runs {
        let opts = SimOptions {
            poses: 150,
            validation_poses: 0,
            seed: 100 + r,
            ..Default::default()
        };
        let noisy = simulate(&s.spec, &opts);
        let clean = simulate(&s.spec, &SimOptions { noise_free: true, ..opts });
        let o = calibrate(&s.spec, &Campaign::of(noisy.calibration), None).unwrap();
        let c = calibrate(&s.spec, &Campaign::of(clean.calibration), None).unwrap();
        assert_eq!(o.free, c.free);
        if names.is_empty() {
            names = o.free.iter().map(|&k| o.layout.params[k].name.clone()).collect();
            z = vec![Vec::new(); names.len()];
        }
        for (i, &k) in o.free.iter().enumerate() {
            z[i].push((o.estimate[k] - c.estimate[k]) / o.std[k]);
        }
    }
    let mut all = Vec::new();
    let mut bad = Vec::new();
    for (name, zs) in names.iter().zip(&z) {
        let rms = support::rms(zs);
        let mean = support::mean(zs);
        eprintln!("{name}: z RMS {rms:.3}, mean {mean:+.3}");
        if !(rms > 0.8 && rms < 1.25) || mean.abs() > 4.0 / (runs as f64).sqrt() {
            bad.push(format!("{name}: z RMS {rms:.3}, mean {mean:+.3}"));
        }
        all.extend(zs.iter().cloned());
    }
    assert!(bad.is_empty(), "{bad:?}");
    let overall = support::rms(&all);
    eprintln!("{} parameters: overall z RMS {overall:.3}", names.len());
    assert!((overall - 1.0).abs() < 0.1, "overall z RMS {overall}");
}
