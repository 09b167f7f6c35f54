//! The user's priors (`[priors]`, seed 000 section 5: a priori estimates in the implicit
//! loop method's objective) on the PUMA 560 with a laser tracker: infinite sigmas give the
//! plain fit, a tight prior pulls its parameter to the mean, a prior makes an unobservable
//! parameter estimable to its prior sigma, honest standard errors when the truth is drawn
//! from the prior, sigma zero fixes, and bad input is refused with file, line and field.

mod support;

use loopcal_core::calibrate::Outcome;
use loopcal_core::io::setup::{self, Setup};
use loopcal_core::sim::{simulate, SimOptions};
use support::{rms, run, setup_file};

/// The PUMA setup with `extra` TOML appended (the `[priors]` table under test).
fn puma(extra: &str) -> Setup {
    let path = setup_file("puma560_dh.toml");
    let text = std::fs::read_to_string(&path).unwrap() + "\n" + extra;
    setup::parse(&text, &path).unwrap_or_else(|e| panic!("setup parses: {e}"))
}

/// The error of the PUMA setup with `extra` appended.
fn refused(extra: &str) -> String {
    let path = setup_file("puma560_dh.toml");
    let text = std::fs::read_to_string(&path).unwrap() + "\n" + extra;
    match setup::parse(&text, &path) {
        Ok(_) => panic!("accepted:\n{extra}"),
        Err(e) => e.to_string(),
    }
}

/// The line of `text` (1-based) of the appended `extra` that starts with `key`.
fn line_of(extra: &str, key: &str) -> usize {
    let path = setup_file("puma560_dh.toml");
    let base = std::fs::read_to_string(&path).unwrap() + "\n";
    base.lines().count() + 1 + extra.lines().position(|l| l.trim_start().starts_with(key)).unwrap()
}

fn sim_opts(seed: u64) -> SimOptions {
    SimOptions {
        poses: 60,
        seed,
        ..Default::default()
    }
}

fn index(o: &Outcome, name: &str) -> usize {
    o.layout.index_of(name).unwrap_or_else(|| panic!("no parameter {name}"))
}

fn is_free(o: &Outcome, name: &str) -> bool {
    o.free.contains(&index(o, name))
}

#[test]
fn huge_sigmas_give_the_plain_fit() {
    let plain = puma("");
    let sim = simulate(&plain.spec, &sim_opts(3));
    let a = run(&plain, &sim);
    let loose = puma("[priors]\nsigma_length = 1.0e6\nsigma_angle = 1.0e6\n[priors.parameters]\na3 = { sigma = 1.0e6 }\n");
    let b = run(&loose, &sim);
    assert_eq!(a.free, b.free, "the same parameters are estimated");
    let worst = a
        .free
        .iter()
        .map(|&k| (a.estimate[k] - b.estimate[k]).abs() / a.std[k])
        .fold(0.0, f64::max);
    eprintln!("largest move of an estimate by sigma 1e6 priors: {worst:.3e} std");
    assert!(worst < 1e-4, "{worst:e} std");
    for &k in &a.free {
        assert!((a.std[k] / b.std[k] - 1.0).abs() < 1e-6, "{}", a.layout.params[k].name);
    }
    assert_eq!(
        b.priors.len(),
        b.free
            .iter()
            .filter(|&&k| b.layout.params[k].group != loopcal_core::params::Group::Base)
            .count()
    );
}

#[test]
fn a_tight_prior_pulls_its_parameter_to_the_mean() {
    let plain = puma("");
    let sim = simulate(&plain.spec, &sim_opts(4));
    let a = run(&plain, &sim);
    let (k0, data_std) = (index(&a, "a3"), a.std[index(&a, "a3")]);
    // A mean three of the data's standard errors off the truth, with a sigma a twentieth of
    // them: the estimate follows the prior (a mean far off would inflate the a posteriori
    // variance factor, the data disagreeing with it).
    let mean = sim.truth[k0] + 3.0 * data_std;
    let sigma = data_std / 20.0;
    let s = puma(&format!("[priors.parameters]\na3 = {{ mean = {mean:.12}, sigma = {sigma:e} }}\n"));
    let o = run(&s, &sim);
    let k = index(&o, "a3");
    let row = o.priors.iter().find(|r| r.name == "a3").expect("a3 row");
    eprintln!("a3: data-only std {data_std:.3e}, plain estimate {:.7}", a.estimate[k0]);
    eprintln!(
        "a3: mean {mean:.7}, estimate {:.7}, std {:.3e} (prior {sigma:e}), moved {:.3} sigmas, variance factor {:.3}",
        o.estimate[k], o.std[k], row.moved_sigmas, o.covariance.variance_factor
    );
    assert!(
        (o.estimate[k] - mean).abs() < 3.0 * sigma,
        "estimate {} vs mean {mean}",
        o.estimate[k]
    );
    assert!((o.std[k] / sigma - 1.0).abs() < 0.1, "std {} vs prior sigma {sigma}", o.std[k]);
    assert!(row.prior_dominated);
    assert_eq!(row.estimate, o.estimate[k]);
    assert!((row.mean - mean).abs() < 1e-11 && (row.moved_sigmas - (o.estimate[k] - row.mean) / row.sigma).abs() < 1e-9);
}

#[test]
fn a_prior_makes_an_unobservable_parameter_estimable_to_its_prior() {
    let plain = puma("");
    let sim = simulate(&plain.spec, &sim_opts(5));
    let a = run(&plain, &sim);
    assert!(!is_free(&a, "d1"), "without a prior d1 (= base.z) is unidentifiable");
    let sigma = 2e-3;
    let s = puma(&format!("[priors.parameters]\nd1 = {{ sigma = {sigma:e} }}\n"));
    let o = run(&s, &sim);
    assert!(is_free(&o, "d1"), "with a prior d1 is estimated");
    assert!(!support::unidentifiable(&o).contains(&"d1".to_string()));
    let k = index(&o, "d1");
    let nominal = o.layout.params[k].nominal;
    let row = o.priors.iter().find(|r| r.name == "d1").unwrap();
    eprintln!(
        "d1: nominal {nominal:.6}, estimate {:.6}, std {:.4e} (prior {sigma:e}), base.z std {:.4e}",
        o.estimate[k],
        o.std[k],
        o.std[index(&o, "base.z")]
    );
    assert!((o.std[k] / sigma - 1.0).abs() < 0.1, "std {} vs {sigma}", o.std[k]);
    assert!(
        (o.estimate[k] - nominal).abs() < 0.01 * sigma,
        "estimate moved {}",
        o.estimate[k] - nominal
    );
    assert!(row.prior_dominated, "d1 is determined by its prior");
    // The data still fix d1 + base.z: the fit is as good as without the prior.
    let (ra, ro) = (a.calibration.1.rms, o.calibration.1.rms);
    assert!((ra / ro - 1.0).abs() < 1e-3, "calibration rms {ra} vs {ro}");
}

#[test]
fn truth_drawn_from_the_prior_gives_z_scores_of_unit_rms() {
    // Class priors equal to the simulator's perturbation of every robot parameter: the
    // truth is a draw from the prior, so (estimate - truth) / std is standard normal, the
    // parameters the data alone cannot see (d1, theta1, d3, d6) included.
    let s = puma("[priors]\nsigma_length = 1.0e-3\nsigma_angle = 2.0e-3\n");
    let (mut all, mut hidden) = (Vec::new(), Vec::new());
    for r in 0..30 {
        let sim = simulate(
            &s.spec,
            &SimOptions {
                perturb_length: 1e-3,
                perturb_angle: 2e-3,
                ..sim_opts(100 + r)
            },
        );
        let o = run(&s, &sim);
        for name in ["d1", "theta1", "d3", "d6"] {
            assert!(is_free(&o, name), "{name} estimated from its prior");
        }
        for &k in &o.free {
            let z = (o.estimate[k] - sim.truth[k]) / o.std[k];
            all.push(z);
            if ["d1", "theta1", "d3", "d6"].contains(&o.layout.params[k].name.as_str()) {
                hidden.push(z);
            }
        }
    }
    let (z, zh) = (rms(&all), rms(&hidden));
    eprintln!("z-score RMS over {} estimates: {z:.3}; of d1, theta1, d3, d6: {zh:.3}", all.len());
    assert!((z - 1.0).abs() < 0.15, "z RMS {z}");
    assert!((zh - 1.0).abs() < 0.3, "z RMS of the prior-determined parameters {zh}");
}

#[test]
fn sigma_zero_fixes_the_parameter_at_its_mean() {
    let plain = puma("");
    let sim = simulate(&plain.spec, &sim_opts(6));
    let s = puma("[priors.parameters]\na3 = { mean = 0.0205, sigma = 0.0 }\n");
    let o = run(&s, &sim);
    let k = index(&o, "a3");
    assert!(!is_free(&o, "a3"), "a3 is not estimated");
    assert_eq!(o.estimate[k], 0.0205);
    assert_eq!(o.std[k], 0.0);
    assert!(
        o.notes.iter().any(|n| n.contains("a3 = 2.05") && n.contains("fixes")),
        "{:?}",
        o.notes
    );
    let row = o.priors.iter().find(|r| r.name == "a3").unwrap();
    assert_eq!((row.sigma, row.estimate, row.moved_sigmas), (0.0, 0.0205, 0.0));
}

#[test]
fn priors_are_in_the_setups_units() {
    let path = setup_file("puma560_dh.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let mm = text.replace("[robot]\n", "[units]\nlength = \"mm\"\nangle = \"deg\"\n\n[robot]\n");
    let mm = mm + "\n[priors]\nsigma_length = 5.0\nsigma_angle = 1.0\n[priors.parameters]\na3 = { mean = 20.3, sigma = 0.5 }\n";
    let p = setup::parse(&mm, &path).unwrap().spec.options.priors;
    assert_eq!(p.sigma_length, Some(5e-3));
    assert!((p.sigma_angle.unwrap() - 1f64.to_radians()).abs() < 1e-15);
    assert!((p.parameters[0].mean.unwrap() - 0.0203).abs() < 1e-15);
    assert!((p.parameters[0].sigma - 5e-4).abs() < 1e-15);
}

#[test]
fn bad_priors_are_refused_with_file_line_and_field() {
    let file = "puma560_dh.toml";
    let cases: [(&str, &str, &[&str]); 7] = [
        (
            "[priors.parameters]\nq9 = { sigma = 1.0e-3 }\n",
            "q9",
            &["priors.parameters.q9", "unknown parameter `q9`"],
        ),
        (
            "[priors.parameters]\na3 = { sigma = -1.0e-3 }\n",
            "a3",
            &["priors.parameters.a3.sigma", ">= 0", "-0.001"],
        ),
        (
            "[priors.parameters]\na3 = { sigma = nan }\n",
            "a3",
            &["priors.parameters.a3.sigma", "NaN"],
        ),
        ("[priors]\nsigma_length = -1.0\n", "sigma_length", &["priors.sigma_length", ">= 0"]),
        ("[priors]\nsigma_lenght = 1.0e-3\n", "sigma_lenght", &["sigma_lenght"]),
        ("[priors.parameters]\na3 = { sigma = 1.0e-3, sd = 2.0 }\n", "a3", &["sd"]),
        (
            "[priors.parameters]\na3 = { mean = inf, sigma = 1.0e-3 }\n",
            "a3",
            &["priors.parameters.a3.mean", "finite"],
        ),
    ];
    for (extra, key, needles) in cases {
        let e = refused(extra);
        let line = line_of(extra, key);
        eprintln!("{e}");
        assert!(e.contains(file), "{e}");
        assert!(
            e.contains(&format!("line {line}")) || e.contains(&format!(":{line}")),
            "line {line}: {e}"
        );
        for n in needles {
            assert!(e.contains(n), "`{n}` in: {e}");
        }
    }
    let cpa = refused("[method]\nestimator = \"aco\"\n[priors]\nsigma_length = 1.0e-3\n");
    assert!(cpa.contains("priors") && cpa.contains("aco"), "{cpa}");
}

#[test]
fn weighted_and_robust_fits_use_the_priors_too() {
    let path = setup_file("puma560_dh.toml");
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("joint_sigma = 0.0", "joint_sigma = 1.0e-5");
    let sigma = 2e-3;
    for method in ["estimator = \"weighted\"", "loss = \"huber\""] {
        let t = format!("{text}\n[method]\n{method}\n[priors.parameters]\nd1 = {{ sigma = {sigma:e} }}\n");
        let s = setup::parse(&t, &path).unwrap();
        let sim = simulate(&s.spec, &sim_opts(7));
        let o = run(&s, &sim);
        let k = index(&o, "d1");
        eprintln!(
            "{method}: d1 std {:.4e}, moved {:.2e} m",
            o.std[k],
            o.estimate[k] - o.layout.params[k].nominal
        );
        assert!(is_free(&o, "d1"), "{method}");
        // The a posteriori covariance scales the prior's information by the variance factor.
        let vf = o.covariance.variance_factor;
        assert!((vf - 1.0).abs() < 0.35, "{method}: variance factor {vf}");
        assert!(
            (o.std[k] / (sigma * vf.sqrt()) - 1.0).abs() < 0.05,
            "{method}: std {} (variance factor {vf})",
            o.std[k]
        );
        assert!((o.estimate[k] - o.layout.params[k].nominal).abs() < 0.01 * sigma, "{method}");
    }
}

#[test]
fn a_parameter_with_its_own_prior_is_estimated_whatever_the_selection() {
    let path = setup_file("puma560_dh.toml");
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("parameters = \"auto\"", "parameters = \"offsets\"");
    let offsets = setup::parse(&text, &path).unwrap();
    let sim = simulate(&offsets.spec, &sim_opts(8));
    assert!(!is_free(&run(&offsets, &sim), "a3"), "offsets alone do not estimate a3");
    let with = setup::parse(&(text + "\n[priors.parameters]\na3 = { sigma = 1.0e-3 }\n"), &path).unwrap();
    let o = run(&with, &sim);
    assert!(is_free(&o, "a3"), "a3 is estimated with its prior");
    let k = index(&o, "a3");
    // The data determine a3 far better than its prior.
    assert!(o.std[k] < 0.1e-3, "std {}", o.std[k]);
    assert!(!o.priors.iter().find(|r| r.name == "a3").unwrap().prior_dominated);
}
