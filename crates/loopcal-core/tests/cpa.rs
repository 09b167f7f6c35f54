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
    let z = support::z_scores(200, |r| {
        let opts = SimOptions {
            poses: 150,
            validation_poses: 0,
            seed: 100 + r,
            ..Default::default()
        };
        let noisy = simulate(&s.spec, &opts);
        let clean = simulate(&s.spec, &SimOptions { noise_free: true, ..opts });
        (
            calibrate(&s.spec, &Campaign::of(noisy.calibration), None).unwrap(),
            calibrate(&s.spec, &Campaign::of(clean.calibration), None).unwrap(),
        )
    });
    let (bad, overall) = support::z_check(&z);
    assert!(bad.is_empty(), "{bad:?}");
    assert!((overall - 1.0).abs() < 0.1, "overall z RMS {overall}");
}

/// The setup's DH table moved far off (lengths +5 cm, angles +0.3 rad): the nominal only
/// chooses among equivalent parameter sets, so circle point analysis gives the same arm.
#[test]
fn a_wrong_nominal_does_no_harm() {
    use loopcal_core::model::serial::SerialArm;
    let s = with_estimator("puma560_dh.toml", "cpa");
    for noise_free in [true, false] {
        let sim = simulate(
            &s.spec,
            &SimOptions {
                poses: 150,
                noise_free,
                seed: 8,
                ..Default::default()
            },
        );
        let (calib, valid) = (Campaign::of(sim.calibration), Campaign::of(sim.validation));
        let right = calibrate(&s.spec, &calib, Some(&valid)).unwrap();
        let mut wrong = s.spec.clone();
        let mut arm = s.spec.robot.as_any().downcast_ref::<SerialArm>().unwrap().clone();
        for row in &mut arm.joints {
            row.a += 0.05;
            row.d += 0.05;
            row.alpha += 0.3;
            row.theta += 0.3;
        }
        wrong.robot = Box::new(arm);
        let o = calibrate(&wrong, &calib, Some(&valid)).unwrap();
        let (r, w) = (right.validation.unwrap(), o.validation.unwrap());
        eprintln!(
            "noise-free {noise_free}: before {:.1} mm (wrong nominal) vs {:.2} mm; after {:.3e} vs {:.3e} m",
            w.0.rms * 1e3,
            r.0.rms * 1e3,
            w.1.rms,
            r.1.rms
        );
        assert!(w.0.rms > 50.0 * r.0.rms.max(1e-3), "the nominal is far off");
        assert!((w.1.rms - r.1.rms).abs() <= 1e-9 + 1e-6 * r.1.rms, "{} vs {}", w.1.rms, r.1.rms);
        if noise_free {
            assert!(w.1.rms < 1e-9);
        }
    }
}

/// Sweeps that cannot give an axis are named: a joint never moved alone, an arc too short,
/// a still joint that drifted, points off their plane; and the setups CPA cannot serve.
#[test]
fn degenerate_sweeps_are_named() {
    let s = with_estimator("puma560_dh.toml", "cpa");
    let opts = SimOptions {
        poses: 120,
        seed: 9,
        ..Default::default()
    };
    let sim = simulate(&s.spec, &opts);
    let err = |spec: &loopcal_core::calibrate::Spec, poses: Vec<loopcal_core::campaign::PoseRecord>| match calibrate(
        spec,
        &Campaign::of(poses),
        None,
    ) {
        Ok(o) => panic!("expected an error, got a calibration with notes {:?}", o.notes),
        Err(e) => e.to_string(),
    };
    // Joint 3 never sweeps.
    let without: Vec<_> = sim.calibration.iter().filter(|p| p.joint != Some(2)).cloned().collect();
    let e = err(&s.spec, without);
    assert!(e.contains("joint 3 never moves alone"), "{e}");
    // Joint 2 swept over about 5 degrees only.
    let mut narrow = s.spec.clone();
    let lo = narrow.limits[1].0;
    narrow.limits[1] = (lo, lo + 0.11);
    let e = err(&narrow, simulate(&narrow, &opts).calibration);
    assert!(e.contains("joint 2") && e.contains("degrees") && e.contains("10.00"), "{e}");
    // Joint 2 drifts during joint 1's sweep.
    let mut drift = sim.calibration.clone();
    let k = drift.iter().position(|p| p.joint == Some(0)).unwrap() + 3;
    drift[k].q[1] += 2e-3;
    let e = err(&s.spec, drift);
    assert!(e.contains("sweep of joint 1") && e.contains("joint 2 drifted"), "{e}");
    // Joint 5's points about 1 mm off their plane (the marker slipped), with noise-free
    // joints: offsets along (1, 1, 1), which is far from the sweep's plane.
    let mut bent = sim.calibration.clone();
    for (i, p) in bent.iter_mut().filter(|p| p.joint == Some(4)).enumerate() {
        let o = if i % 2 == 0 { 1e-3 } else { -1e-3 };
        for c in 0..3 {
            p.reading.values[c] += o;
        }
    }
    let e = err(&s.spec, bent);
    assert!(e.contains("joint 5") && e.contains("off their plane"), "{e}");
    // Not a tool point measurement.
    let mut distance = s.spec.clone();
    distance.blocks[0].kind = loopcal_core::loops::registry::find("distance").unwrap();
    let e = err(&distance, sim.calibration.clone());
    assert!(e.contains("measurement.kind") || e.contains("position"), "{e}");
}

/// `cpa+lm` starts least squares from the circle point analysis: on noisy sweeps it ends
/// where `lm` from the nominal ends, and no worse than `cpa` alone on validation.
#[test]
fn cpa_then_lm_refines_to_the_least_squares_solution() {
    let s = with_estimator("puma560_dh.toml", "cpa+lm");
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: 150,
            seed: 10,
            ..Default::default()
        },
    );
    let (calib, valid) = (Campaign::of(sim.calibration), Campaign::of(sim.validation));
    let refined = calibrate(&s.spec, &calib, Some(&valid)).unwrap();
    let lm = calibrate(&with_estimator("puma560_dh.toml", "lm").spec, &calib, Some(&valid)).unwrap();
    let cpa = calibrate(&with_estimator("puma560_dh.toml", "cpa").spec, &calib, Some(&valid)).unwrap();
    let v = |o: &loopcal_core::calibrate::Outcome| o.validation.as_ref().unwrap().1.rms;
    eprintln!(
        "validation: cpa {:.2} um, cpa+lm {:.2} um ({} iterations), lm {:.2} um ({} iterations)",
        v(&cpa) * 1e6,
        v(&refined) * 1e6,
        refined.solve.iterations,
        v(&lm) * 1e6,
        lm.solve.iterations
    );
    assert!(refined.solve.converged && !refined.axes.is_empty());
    assert!((v(&refined) - v(&lm)).abs() < 0.02 * v(&lm), "{} vs {}", v(&refined), v(&lm));
    assert!(v(&refined) <= v(&cpa) * 1.001);
    assert!((refined.solve.data_cost() - lm.solve.data_cost()).abs() < 1e-6 * lm.solve.data_cost());
}

/// 25 samples per pose (rows sharing an id): averaged before the analysis, their pooled
/// scatter recovers the instrument's sigma, and the averaged campaign calibrates better
/// than one sample per pose.
#[test]
fn repeated_samples_are_averaged() {
    let s = with_estimator("sarcos5_dh_cpa.toml", "cpa");
    let run = |samples: usize| {
        let sim = simulate(
            &s.spec,
            &SimOptions {
                poses: 100,
                samples,
                seed: 12,
                ..Default::default()
            },
        );
        let rows = sim.calibration.len();
        let o = calibrate(&s.spec, &Campaign::of(sim.calibration), Some(&Campaign::of(sim.validation))).unwrap();
        (rows, o)
    };
    let (rows, many) = run(25);
    let (_, one) = run(1);
    let r = many.repeated.as_ref().expect("repeated samples found");
    assert_eq!((r.rows, r.poses, many.poses), (rows, rows / 25, rows / 25));
    let sigma = r.sigma.unwrap();
    eprintln!(
        "pooled sigma {sigma:.3e} m (stated 1e-4); validation {:.1} um with 25 samples, {:.1} um with one",
        many.validation.as_ref().unwrap().1.rms * 1e6,
        one.validation.as_ref().unwrap().1.rms * 1e6
    );
    assert!((sigma / 1e-4 - 1.0).abs() < 0.1, "{sigma}");
    assert!(one.repeated.is_none());
    assert!(many.validation.unwrap().1.rms < 0.5 * one.validation.unwrap().1.rms);
    assert!(many.notes.iter().any(|n| n.contains("per-sample sigma")));
}

/// Named truth overrides make one true robot for several campaigns: two campaigns of
/// different seeds given the first one's robot parameters share its true robot exactly,
/// and the encoder puts every calibration reading on its converter's grid.
#[test]
fn truth_overrides_share_one_robot_across_campaigns() {
    use loopcal_core::sim::Encoder;
    let s = with_estimator("sarcos5_dh_cpa.toml", "cpa");
    let first = simulate(
        &s.spec,
        &SimOptions {
            poses: 60,
            seed: 1,
            ..Default::default()
        },
    );
    let n = first.true_robot.build().1.params.len();
    let truth: Vec<(String, f64)> = (0..n).map(|k| (first.layout.params[k].name.clone(), first.truth[k])).collect();
    let encoder = Encoder { bits: 12, linearity: 0.02 };
    let second = simulate(
        &s.spec,
        &SimOptions {
            poses: 60,
            seed: 2,
            truth: truth.clone(),
            encoder: Some(encoder),
            ..Default::default()
        },
    );
    for (name, v) in &truth {
        let k = second.layout.index_of(name).expect("same layout");
        assert_eq!(second.truth[k], *v, "{name}");
    }
    let unshared = simulate(
        &s.spec,
        &SimOptions {
            poses: 60,
            seed: 2,
            ..Default::default()
        },
    );
    assert!((0..n).any(|k| unshared.truth[k] != first.truth[k]), "seeds draw different robots");
    for p in &second.calibration {
        for (q, &(lo, hi)) in p.q.iter().zip(&s.spec.limits) {
            let k = (q - lo) / ((hi - lo) / 4096.0);
            assert!((k - k.round()).abs() < 1e-6, "line {}: {q} is off the grid", p.line);
        }
    }
}

/// URDF chains get their joint origins: noise-free sweeps of the UR5 (position tracker,
/// unknown pose) by circle point analysis, and noise-free wrenches of the 7-joint Panda by
/// the Jacobian method, give arms whose tool points match the true arms' on random
/// validation poses to 1e-9 m.
#[test]
fn urdf_arms_get_their_joint_origins() {
    let path = support::setup_file("urdf.toml");
    let setups = [
        (
            "ur5 cpa",
            "[robot]\nurdf = \"../models/ur5_robot.urdf\"\nbase_link = \"base_link\"\ntip_link = \"tool0\"\n\n[robot.tool]\nxyz = [0.05, 0.02, 0.08]\n\n\
             [method]\nestimator = \"cpa\"\n\n[measurement]\nkind = \"position\"\nsigma = 1.0e-5\ndata = \"unused.csv\"\n",
        ),
        (
            "panda jacobian",
            "[robot]\nurdf = \"../models/panda.urdf\"\nbase_link = \"panda_link0\"\ntip_link = \"panda_link8\"\n\n[robot.tool]\nxyz = [0.0, 0.0, 0.05]\n\n\
             [method]\nestimator = \"jacobian\"\n\n[measurement]\nkind = \"wrench\"\nsigma_torque = 1e-9\nsigma_force = 1e-9\nsigma_moment = 1e-9\nsigma = 1.0e-5\ndata = \"unused.csv\"\n",
        ),
    ];
    for (what, text) in setups {
        let s = loopcal_core::io::setup::parse(text, &path).unwrap_or_else(|e| panic!("{what}: {e}"));
        let sim = simulate(
            &s.spec,
            &SimOptions {
                poses: if what.contains("cpa") { 150 } else { 36 },
                validation_poses: 40,
                noise_free: true,
                seed: 8,
                ..Default::default()
            },
        );
        let o = calibrate(&s.spec, &Campaign::of(sim.calibration), Some(&Campaign::of(sim.validation))).unwrap();
        let v = o.validation.as_ref().unwrap().1.rms;
        eprintln!(
            "{what}: validation {v:.2e} m; {}",
            o.notes.iter().find(|n| n.contains("URDF")).map_or("", |s| s.as_str())
        );
        assert!(v < 1e-9, "{what}: {v}");
        assert!(o.notes.iter().any(|n| n.contains("URDF origins")), "{what}: {:?}", o.notes);
    }
}

/// Noisy sweeps of the UR5 URDF (σ = 0.1 mm): over 200 seeded campaigns the joint-origin
/// corrections, base and tool scatter about their noise-free values as their reported
/// standard errors say (z-score RMS within 0.75-1.33 each, 0.9-1.1 overall). Components
/// that the construction's choices fix to first order (standard error below 1e-3 of the
/// largest in some run: they move only at second order, by nanometres) are left out.
#[test]
fn urdf_origin_standard_errors_match_the_scatter() {
    let path = support::setup_file("urdf.toml");
    let text = "[robot]\nurdf = \"../models/ur5_robot.urdf\"\nbase_link = \"base_link\"\ntip_link = \"tool0\"\n\n[robot.tool]\nxyz = [0.05, 0.02, 0.08]\n\n\
                [method]\nestimator = \"cpa\"\n\n[measurement]\nkind = \"position\"\nsigma = 1.0e-4\ndata = \"unused.csv\"\n";
    let s = loopcal_core::io::setup::parse(text, &path).unwrap();
    let mut z: std::collections::BTreeMap<String, Vec<f64>> = Default::default();
    for r in 0..200 {
        let opts = SimOptions {
            poses: 150,
            validation_poses: 0,
            seed: 300 + r,
            ..Default::default()
        };
        let noisy = simulate(&s.spec, &opts);
        let clean = simulate(&s.spec, &SimOptions { noise_free: true, ..opts });
        let o = calibrate(&s.spec, &Campaign::of(noisy.calibration), None).unwrap();
        let c = calibrate(&s.spec, &Campaign::of(clean.calibration), None).unwrap();
        let largest = o.free.iter().map(|&k| o.std[k]).fold(0.0, f64::max);
        for &k in o.free.iter().filter(|&&k| o.std[k] > 1e-3 * largest) {
            z.entry(o.layout.params[k].name.clone())
                .or_default()
                .push((o.estimate[k] - c.estimate[k]) / o.std[k]);
        }
    }
    let mut all = Vec::new();
    z.retain(|_, zs| zs.len() == 200);
    for (name, zs) in &z {
        let rms = support::rms(zs);
        assert!((0.75..1.33).contains(&rms), "{name}: z RMS {rms:.3}");
        all.extend(zs.iter().cloned());
    }
    let overall = support::rms(&all);
    eprintln!("{} URDF parameters: overall z RMS {overall:.3}", z.len());
    assert!(z.len() >= 25 && (0.9..1.1).contains(&overall), "{} {overall}", z.len());
}
