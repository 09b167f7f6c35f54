//! End-to-end calibration on simulated campaigns: exact recovery without noise, the noise
//! limit with noise, honest standard errors (Monte Carlo z-scores), identifiability, units.

mod support;

use std::path::Path;

use loopcal_core::calibrate::{calibrate, z_scores, Selection, Status};
use loopcal_core::campaign::Campaign;
use loopcal_core::io::campaign::csv_text;
use loopcal_core::io::data;
use loopcal_core::io::setup::{self, Setup};
use loopcal_core::model::serial::SerialArm;
use loopcal_core::sim::{simulate, SimOptions};
use support::{load_setup as load, mean, rms, run, setup_file, unidentifiable as names};

#[test]
fn noise_free_data_are_recovered_to_machine_precision() {
    for file in ["puma560_dh.toml", "panda_mdh_pose.toml", "ur5_mm_deg_gains.toml"] {
        let s = load(file);
        let sim = simulate(
            &s.spec,
            &SimOptions {
                poses: 60,
                validation_poses: 40,
                seed: 11,
                noise_free: true,
                ..Default::default()
            },
        );
        let o = run(&s, &sim);
        let (vb, va) = o.validation.as_ref().unwrap();
        assert!(o.solve.converged, "{file}: {:?}", o.solve.termination);
        assert!(vb.rms > 1e-4, "{file}: the perturbation is visible before calibration ({})", vb.rms);
        assert!(va.rms < 1e-9, "{file}: validation rms after {} m", va.rms);
        assert!(o.calibration.1.rms < 1e-9, "{file}: calibration rms after {}", o.calibration.1.rms);
        if let Some(a) = va.rms_angle {
            assert!(a < 1e-9, "{file}: validation angle rms {a}");
        }
    }
}

#[test]
fn noisy_data_reach_the_noise_limit() {
    let s = load("puma560_dh.toml");
    let sigma = s.spec.blocks[0].noise.sigma;
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: 400,
            validation_poses: 100,
            seed: 5,
            ..Default::default()
        },
    );
    let o = run(&s, &sim);
    let expected = sigma * 3f64.sqrt();
    let got = o.calibration.1.rms;
    // RMS of |e| over 3 coordinates; the fit absorbs n of the 3N degrees of freedom.
    let dof_corrected = expected * ((3.0 * 400.0 - o.free.len() as f64) / (3.0 * 400.0)).sqrt();
    assert!((got / dof_corrected - 1.0).abs() < 0.06, "calibration rms {got} vs {dof_corrected}");
    let va = o.validation.as_ref().unwrap().1.rms;
    assert!(va < 0.35 * sigma, "validation rms {va} vs sigma {sigma}");
    assert!(
        (o.covariance.variance_factor - 1.0).abs() < 0.15,
        "variance factor {}",
        o.covariance.variance_factor
    );
}

#[test]
fn auto_identifiability_names_the_classic_dependencies() {
    let s = load("puma560_dh.toml");
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: 50,
            ..Default::default()
        },
    );
    let o = run(&s, &sim);
    let n = names(&o);
    for want in ["d1", "theta1", "d3", "d6"] {
        assert!(n.contains(&want.to_string()), "{want} should be unidentifiable: {n:?}");
    }
    for keep in ["base.z", "base.yaw", "d2", "tool.z", "a2", "a3"] {
        assert!(!n.contains(&keep.to_string()), "{keep} should be kept: {n:?}");
    }
    let d1 = o.unidentifiable.iter().find(|u| o.layout.params[u.index].name == "d1").unwrap();
    assert!(d1.reason.contains("base.z"), "{}", d1.reason);
}

/// Runs `runs` seeded campaigns with only the identifiable parameters perturbed and
/// returns the z-scores of every identified parameter.
fn monte_carlo_z(s: &Setup, runs: u64, poses: usize) -> Vec<f64> {
    let probe = run(
        s,
        &simulate(
            &s.spec,
            &SimOptions {
                poses,
                ..Default::default()
            },
        ),
    );
    let free: Vec<String> = probe.free.iter().map(|&k| probe.layout.params[k].name.clone()).collect();
    let mut z = Vec::new();
    for seed in 0..runs {
        let sim = simulate(
            &s.spec,
            &SimOptions {
                poses,
                validation_poses: 1,
                seed: 1000 + seed,
                perturb_only: Some(free.clone()),
                ..Default::default()
            },
        );
        let o = run(s, &sim);
        assert!(o.solve.converged);
        z.extend(z_scores(&o, &sim.truth).into_iter().map(|(_, v)| v));
    }
    z
}

#[test]
fn standard_errors_match_monte_carlo_scatter() {
    for file in ["puma560_dh.toml", "panda_mdh_pose.toml"] {
        let s = load(file);
        let z = monte_carlo_z(&s, 40, 80);
        let (rms, mean) = (rms(&z), mean(&z));
        // About 1000 z-scores: the RMS of unit normals is within a few percent of 1.
        assert!((rms - 1.0).abs() < 0.1, "{file}: z-score rms {rms} over {} scores", z.len());
        assert!(mean.abs() < 0.1, "{file}: z-score mean {mean} (bias)");
    }
}

/// The mm/deg test setup written in metres and radians.
fn ur5_in_si() -> Setup {
    let text = std::fs::read_to_string(setup_file("ur5_mm_deg_gains.toml")).unwrap();
    let mm = |v: &str| (v.parse::<f64>().unwrap() / 1000.0).to_string();
    let mut out = String::new();
    for line in text.lines() {
        let (key, value) = line.split_once(" = ").unwrap_or((line, ""));
        let line = match key {
            "length" | "angle" => String::new(),
            "a" | "d" => format!("{key} = {}", mm(value)),
            "alpha" => format!("{key} = {}", value.parse::<f64>().unwrap().to_radians()),
            "sigma" => format!("sigma = {}", mm(value)),
            "xyz" => {
                let v: Vec<String> = value.trim_matches(['[', ']']).split(", ").map(mm).collect();
                format!("xyz = [{}]", v.join(", "))
            }
            _ => line.to_string(),
        };
        out += &line;
        out.push('\n');
    }
    assert!(!out.contains("[units]\nlength"), "{out}");
    setup::parse(&out, &setup_file("ur5_si.toml")).unwrap()
}

#[test]
fn units_in_mm_and_deg_give_the_same_answer_as_si() {
    let s = load("ur5_mm_deg_gains.toml");
    let Some(arm) = s.spec.robot.as_any().downcast_ref::<SerialArm>() else {
        panic!("a DH arm")
    };
    assert!((arm.joints[1].a + 0.425).abs() < 1e-15);
    assert!((arm.joints[0].alpha - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
    assert!((s.spec.blocks[0].noise.sigma - 2e-5).abs() < 1e-18);
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: 80,
            seed: 3,
            ..Default::default()
        },
    );
    let o = run(&s, &sim);
    for g in ["gain2", "gain3"] {
        let k = o.layout.index_of(g).unwrap();
        assert_eq!(o.status[k], Status::Identified, "{g}");
        let z = (o.estimate[k] - sim.truth[k]) / o.std[k];
        assert!(z.abs() < 4.0, "{g}: z = {z}");
    }
    // CSV round trip in the file units reproduces the same campaign.
    let text = csv_text(&s, &sim.calibration);
    let back = data::parse(&text, Path::new("c.csv"), &s.columns(), &s.units).unwrap();
    assert_eq!(back.poses.len(), sim.calibration.len());
    for (a, b) in back.poses.iter().zip(&sim.calibration) {
        assert_eq!(a.reading.values.len(), 3);
        for (x, y) in a.reading.values.iter().zip(&b.reading.values) {
            assert!((x - y).abs() < 1e-15);
        }
        for (x, y) in a.q.iter().zip(&b.q) {
            assert!((x - y).abs() < 1e-14);
        }
    }
    // The same setup in metres and radians: the same campaign and the same estimates.
    let si = ur5_in_si();
    let sim_si = simulate(
        &si.spec,
        &SimOptions {
            poses: 80,
            seed: 3,
            ..Default::default()
        },
    );
    assert_eq!(sim_si.calibration.len(), sim.calibration.len());
    let o_si = run(&si, &sim_si);
    assert_eq!(o_si.free, o.free);
    assert_eq!(o_si.estimate.len(), o.estimate.len());
    for (k, (a, b)) in o.estimate.iter().zip(&o_si.estimate).enumerate() {
        assert!((a - b).abs() < 1e-9 * (1.0 + a.abs()), "{}: {a} vs {b}", o.layout.params[k].name);
    }
}

#[test]
fn too_few_poses_and_unobservable_lists_are_refused() {
    let s = load("puma560_dh.toml");
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: 5,
            ..Default::default()
        },
    );
    let e = calibrate(&s.spec, &Campaign::of(sim.calibration.clone()), None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("too few poses"), "{e}");
    let mut s2 = s.clone();
    s2.spec.options.selection = Selection::List(vec!["a2".into(), "d2".into(), "d3".into()]);
    let sim = simulate(
        &s2.spec,
        &SimOptions {
            poses: 40,
            ..Default::default()
        },
    );
    let e = calibrate(&s2.spec, &Campaign::of(sim.calibration), None).unwrap_err().to_string();
    assert!(e.contains("unobservable") && e.contains("d3 = 1.0000 d2"), "{e}");
}

/// Noisy joint readings: ordinary least squares with the instrument's sigma alone
/// understates the errors (variance factor far above 1, a priori z-scores far above 1);
/// weighting each pose by its full covariance sigma^2 I + J_q P J_q^T restores both.
#[test]
fn input_noise_weighting_gives_honest_errors_with_noisy_joints() {
    let text = std::fs::read_to_string(setup_file("puma560_dh.toml"))
        .unwrap()
        .replace("joint_sigma = 0.0", "joint_sigma = 5.0e-5")
        + "\n[method]\ncovariance = \"a-priori\"\n";
    let ols = setup::parse(&text, &setup_file("noisy_joints.toml")).unwrap();
    let weighted = setup::parse(
        &text.replace("covariance = \"a-priori\"", "covariance = \"a-priori\"\nestimator = \"weighted\""),
        &setup_file("noisy_joints.toml"),
    )
    .unwrap();
    let probe = run(
        &ols,
        &simulate(
            &ols.spec,
            &SimOptions {
                poses: 150,
                ..Default::default()
            },
        ),
    );
    let free: Vec<String> = probe.free.iter().map(|&k| probe.layout.params[k].name.clone()).collect();
    let (mut z_ols, mut z_w, mut vf_ols, mut vf_w) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for seed in 0..15 {
        let sim = simulate(
            &ols.spec,
            &SimOptions {
                poses: 150,
                validation_poses: 1,
                seed: 500 + seed,
                perturb_only: Some(free.clone()),
                ..Default::default()
            },
        );
        let a = run(&ols, &sim);
        let b = run(&weighted, &sim);
        z_ols.extend(z_scores(&a, &sim.truth).into_iter().map(|(_, v)| v));
        z_w.extend(z_scores(&b, &sim.truth).into_iter().map(|(_, v)| v));
        vf_ols.push(a.covariance.variance_factor);
        vf_w.push(b.covariance.variance_factor);
    }
    eprintln!(
        "OLS: z rms {:.2}, variance factor {:.2}; weighted: z rms {:.2}, variance factor {:.3}",
        rms(&z_ols),
        mean(&vf_ols),
        rms(&z_w),
        mean(&vf_w)
    );
    assert!(mean(&vf_ols) > 3.0 && rms(&z_ols) > 1.5, "OLS understates");
    assert!((mean(&vf_w) - 1.0).abs() < 0.15, "weighted variance factor {}", mean(&vf_w));
    assert!((rms(&z_w) - 1.0).abs() < 0.15, "weighted z rms {}", rms(&z_w));
}

/// Above `PREFIT_POSES` the pre-fit sees a spread sample; the full fit still ends at the
/// exact solution on noise-free data.
#[test]
fn a_large_campaigns_sampled_prefit_still_reaches_the_exact_solution() {
    let s = load("puma560_dh.toml");
    let poses = 3 * loopcal_core::calibrate::PREFIT_POSES;
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses,
            validation_poses: 40,
            seed: 17,
            noise_free: true,
            ..Default::default()
        },
    );
    let o = run(&s, &sim);
    assert!(o.solve.converged, "{:?}", o.solve.termination);
    let va = o.validation.as_ref().unwrap().1.rms;
    assert!(va < 1e-9, "validation rms after {va} m");
}

/// A calibration's numbers do not depend on the number of threads nor on the run: the
/// passes' sums are combined in a fixed order (8000 poses: 125 blocks, more than one run of
/// the partial sums each, in parallel).
#[test]
fn results_are_the_same_on_any_number_of_threads() {
    let s = loopcal_core::io::setup::parse(
        include_str!("../../../examples/puma560/setup.toml"),
        std::path::Path::new("examples/puma560/setup.toml"),
    )
    .unwrap();
    let sim = loopcal_core::sim::simulate(
        &s.spec,
        &loopcal_core::sim::SimOptions {
            poses: 8000,
            seed: 3,
            ..Default::default()
        },
    );
    let calib = loopcal_core::campaign::Campaign::of(sim.calibration);
    let on = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let o = pool.install(|| loopcal_core::calibrate::calibrate(&s.spec, &calib, None)).unwrap();
        (o.estimate.clone(), o.std.clone(), o.solve.iterations)
    };
    let one = on(1);
    for threads in [2, 3, 2] {
        assert_eq!(on(threads), one, "{threads} threads");
    }
}

/// The solver's residuals a report takes instead of its own pass are the plain whitened
/// residuals of the calibration poses at the estimate, bit for bit: position, plane
/// (renormalised normals: not offered), pose and three-marker campaigns, with priors, on
/// both sides of the parallel passes' threshold; not offered for a robust loss or another
/// estimator.
#[test]
fn plain_residuals_are_the_whitened_residuals_bit_for_bit() {
    use loopcal_core::calibrate::whitened_residuals;
    let mut cases: Vec<(String, Setup, Vec<loopcal_core::campaign::PoseRecord>)> = Vec::new();
    for (kind, planes, poses) in [("position", 0, 60), ("position", 0, 3000), ("plane", 3, 200)] {
        let (s, p) = support::single_marker_campaign(kind, planes, poses, "lm");
        cases.push((format!("{kind} {poses}"), s, p));
    }
    let simulated = |s: &Setup, poses: usize, seed: u64| {
        let opts = SimOptions {
            poses,
            seed,
            ..Default::default()
        };
        simulate(&s.spec, &opts).calibration
    };
    let panda = load("panda_mdh_pose.toml");
    let poses = simulated(&panda, 150, 4);
    cases.push(("panda pose".into(), panda, poses));
    let markers = support::puma_three_markers(0.0, "[priors.parameters]\na3 = { mean = 0.4318, sigma = 5.0e-4 }\n");
    let poses = simulated(&markers, 120, 5);
    cases.push(("three markers, a prior".into(), markers, poses));
    let mut offered = 0;
    for (label, s, poses) in &cases {
        let mut o = support::fit_poses(s, poses);
        let plain = o.take_plain_residuals();
        if label.starts_with("plane") {
            assert!(plain.is_none(), "{label}: the normals are renormalised after the fit");
            continue;
        }
        let plain = plain.unwrap_or_else(|| panic!("{label}: a plain lm fit offers its residuals"));
        let recomputed = whitened_residuals(&*o.model, &o.loops, &o.estimate, poses);
        assert_eq!(plain.len(), recomputed.len(), "{label}");
        assert!(
            plain.iter().zip(recomputed.iter()).all(|(a, b)| a.to_bits() == b.to_bits()),
            "{label}"
        );
        offered += 1;
    }
    assert_eq!(offered, cases.len() - 1);
    let (s, poses) = support::single_marker_campaign("position", 0, 60, "weighted");
    assert!(support::fit_poses(&s, &poses).take_plain_residuals().is_none(), "weighted");
    let mut huber = s.clone();
    huber.spec.options.estimator = loopcal_core::estimate::registry::find("lm").unwrap();
    huber.spec.options.loss.loss = loopcal_core::estimate::robust::Loss::Huber;
    assert!(support::fit_poses(&huber, &poses).take_plain_residuals().is_none(), "huber");
}
