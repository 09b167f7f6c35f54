//! Non-geometric joint terms (issue 10, seed 000 section 2.1): gear eccentricity
//! `ecc{i}.s`, `ecc{i}.c` (harmonic N = `gear_ratio`), joint compliance `compliance{i}`
//! (gravity torques of `[[robot.masses]]`) and backlash `backlash{i}` (the `dir{i}`
//! direction of each pose) on the PUMA 560 with a laser tracker. The
//! decorated model's derivatives against central differences, the gravity torques against
//! the derivative of the potential energy, recovery of planted terms within 3 standard
//! errors with a lower validation error than a fit without them, `calibrated.toml`'s
//! round trip, and bad input refused with the field named.

mod support;

use loopcal_core::calibrate::Outcome;
use loopcal_core::io::setup::{self, Setup};
use loopcal_core::model::gravity::{torques, PointMass, STANDARD_GRAVITY};
use loopcal_core::model::serial::SerialArm;
use loopcal_core::model::termed_arm::TermedArm;
use loopcal_core::model::{Directions, Frame6, Kinematics};
use loopcal_core::sim::{simulate, SimOptions};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use support::{run, setup_file};

/// The upper-arm mass of these tests: 8 kg on link 2 (DH link 2 is the upper arm), 0.2 m
/// along it, and a 3 kg forearm load.
const MASSES: &str = "[[robot.masses]]\nlink = 2\nmass = 8.0\ncom = [-0.2, 0.0, 0.05]\n\
                      [[robot.masses]]\nlink = 3\nmass = 3.0\ncom = [0.0, 0.0, 0.25]\n";

/// The PUMA setup text with `extra` named in `[identify] extra`, joint 3's `gear_ratio`
/// (if any) and `tail` appended.
fn puma_text(extra: &[&str], ratio3: Option<&str>, tail: &str) -> String {
    let path = setup_file("puma560_dh.toml");
    let mut text = std::fs::read_to_string(&path).unwrap();
    let names: Vec<String> = extra.iter().map(|e| format!("\"{e}\"")).collect();
    text = text.replace(
        "parameters = \"auto\"",
        &format!("parameters = \"auto\"\nextra = [{}]", names.join(", ")),
    );
    if let Some(n) = ratio3 {
        let lim = "limits = [-3.926990817, 0.7853981634]";
        assert!(text.contains(lim));
        text = text.replace(lim, &format!("{lim}\ngear_ratio = {n}"));
    }
    text + "\n" + tail
}

fn puma(extra: &[&str], ratio3: Option<&str>, tail: &str) -> Setup {
    let path = setup_file("puma560_dh.toml");
    setup::parse(&puma_text(extra, ratio3, tail), &path).unwrap_or_else(|e| panic!("setup parses: {e}"))
}

/// The message refusing the PUMA with `extra` terms (see [`puma_text`]).
fn refused(extra: &[&str], ratio3: Option<&str>, tail: &str) -> String {
    support::refusal(&puma_text(extra, ratio3, tail), &setup_file("puma560_dh.toml"))
}

fn termed(s: &Setup) -> TermedArm {
    support::robot_as(s)
}

/// The decorated model's analytic derivatives in every parameter and reading against
/// central differences, at random parameters (terms large enough to matter) and readings.
#[test]
fn derivatives_match_central_differences() {
    let s = puma(
        &[
            "gain2",
            "ecc2.s",
            "ecc2.c",
            "ecc3.s",
            "ecc3.c",
            "compliance2",
            "compliance3",
            "compliance5",
        ],
        Some("2.0"),
        &format!("{MASSES}[[robot.masses]]\nlink = 6\nmass = 2.0\ncom = [0.02, 0.01, 0.1]\n"),
    );
    let (model, layout) = s.spec.robot.build();
    let mut rng = ChaCha8Rng::seed_from_u64(10);
    for _ in 0..10 {
        let mut phi = layout.nominal();
        for (k, p) in layout.params.iter().enumerate() {
            phi[k] += match p.name.as_str() {
                n if n.starts_with("compliance") => rng.random_range(-2e-3..2e-3),
                n if n.starts_with("ecc") || n.starts_with("gain") => rng.random_range(-0.05..0.05),
                _ => rng.random_range(-0.01..0.01),
            };
        }
        let q: Vec<f64> = (0..6).map(|_| rng.random_range(-2.0..2.0)).collect();
        let d = support::check_frame_derivatives(&*model, &layout, &phi, &q, Directions::NONE);
        for (k, p) in layout.params.iter().enumerate() {
            if p.name.starts_with("ecc") || p.name.starts_with("compliance") {
                assert!(d.dp_dphi[k].norm() > 1e-3, "{} moves the tool", p.name);
            }
        }
    }
}

/// Potential energy sum m g z of the masses, each placed by the first `link` joints of the
/// arm (a truncated DH chain whose tool is the centre of mass): independent of the link
/// frames of `gravity.rs`.
fn potential(arm: &SerialArm, masses: &[PointMass], q: &[f64]) -> f64 {
    masses
        .iter()
        .map(|m| {
            let z = if m.link == 0 {
                m.com.z
            } else {
                let part = SerialArm {
                    joints: arm.joints[..m.link].to_vec(),
                    base: Frame6::default(),
                    tools: vec![Frame6 {
                        xyz: m.com.into(),
                        rpy: [0.0; 3],
                    }],
                    tool_ids: vec![1],
                    gains: Vec::new(),
                    ..arm.clone()
                };
                support::fk(&part, &q[..m.link]).translation.z
            };
            m.mass * STANDARD_GRAVITY * z
        })
        .sum()
}

/// tau_i = -dV/dq_i (the generalised gravity force), and d tau / dq against central
/// differences of tau; a mass on the base loads no joint; DH and MDH.
#[test]
fn gravity_torques_are_minus_the_gradient_of_the_potential() {
    let s = puma(&["compliance2"], None, MASSES);
    let mut arms = vec![termed(&s).arm];
    let mdh = loopcal_core::model::convert::change_convention(&arms[0], loopcal_core::model::serial::Convention::Mdh);
    arms.push(mdh.expect("the PUMA converts to MDH"));
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for arm in &arms {
        let mut masses = termed(&s).masses;
        masses.push(PointMass {
            link: 0,
            mass: 50.0,
            com: Vector3::new(0.3, 0.1, 0.2),
        });
        masses.push(PointMass {
            link: 6,
            mass: 1.5,
            com: Vector3::new(0.01, 0.02, 0.1),
        });
        let mut loaded: f64 = 0.0;
        for _ in 0..10 {
            let q: Vec<f64> = (0..6).map(|_| rng.random_range(-2.5..2.5)).collect();
            let (tau, dtau) = torques(arm, &masses, &q);
            let h = 1e-5;
            for i in 0..6 {
                let (mut a, mut b) = (q.clone(), q.clone());
                a[i] += h;
                b[i] -= h;
                let fd = -(potential(arm, &masses, &a) - potential(arm, &masses, &b)) / (2.0 * h);
                assert!(
                    (fd - tau[i]).abs() < 1e-6 * (1.0 + fd.abs()),
                    "{:?} tau{}: {} vs {fd}",
                    arm.convention,
                    i + 1,
                    tau[i]
                );
                let (ta, tb) = (torques(arm, &masses, &a).0, torques(arm, &masses, &b).0);
                for j in 0..6 {
                    let fd = (ta[j] - tb[j]) / (2.0 * h);
                    assert!(
                        (fd - dtau[(j, i)]).abs() < 1e-5,
                        "dtau{}/dq{}: {} vs {fd}",
                        j + 1,
                        i + 1,
                        dtau[(j, i)]
                    );
                }
            }
            loaded = loaded.max(tau[1].abs());
        }
        assert!(loaded > 10.0, "the upper-arm mass loads joint 2: {loaded} N m");
    }
}

/// [`support::recovers_terms`] on the PUMA, without the terms the plain PUMA.
fn recovers(with: &Setup, planted: &[(&str, f64)], seed: u64) -> Outcome {
    support::recovers_terms("dh", with, &puma(&[], None, ""), planted, seed)
}

#[test]
fn planted_eccentricity_is_recovered_gear_ratios_1_and_2() {
    let s = puma(&["ecc2.s", "ecc2.c", "ecc3.s", "ecc3.c"], Some("2"), "");
    let t = termed(&s);
    assert_eq!((t.terms[1].gear_ratio, t.terms[2].gear_ratio), (1.0, 2.0));
    recovers(&s, &[("ecc2.s", 5e-4), ("ecc2.c", -3e-4), ("ecc3.s", -4e-4), ("ecc3.c", 5e-4)], 21);
}

#[test]
fn planted_compliance_is_recovered() {
    let s = puma(&["compliance2", "compliance3"], None, MASSES);
    recovers(&s, &[("compliance2", 2e-5), ("compliance3", 3e-5)], 22);
}

/// `calibrated.toml` carries the identified terms (and the gear ratio and masses) and
/// reloads to the same model.
#[test]
fn calibrated_toml_round_trips_the_terms() {
    let s = puma(&["ecc3.s", "ecc3.c", "compliance2"], Some("2"), MASSES);
    let planted = [("ecc3.s", 4e-4), ("ecc3.c", -2e-4), ("compliance2", 2e-5)];
    let truth = support::planted_truth(&planted);
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: 60,
            seed: 5,
            truth,
            ..Default::default()
        },
    );
    let o = run(&s, &sim);
    let dir = std::env::temp_dir().join("loopcal-joint-terms-round-trip");
    let text = loopcal_core::io::output::calibrated_toml(&s, &o, &dir);
    let back = setup::parse(&text, &dir.join("calibrated.toml")).unwrap_or_else(|e| panic!("reloads: {e}\n{text}"));
    let t = termed(&back);
    assert_eq!(t.terms[2].gear_ratio, 2.0);
    assert_eq!(t.masses, termed(&s).masses);
    let (model, layout) = back.spec.robot.build();
    for (n, _) in planted {
        let k = layout.index_of(n).unwrap();
        let ko = o.layout.index_of(n).unwrap();
        assert!(
            (layout.params[k].nominal - o.estimate[ko]).abs() <= 1e-12 * o.estimate[ko].abs().max(1e-12),
            "{n}"
        );
    }
    // The reload is the calibrated description exactly; against the fitted model it differs
    // only by the gravity torques now taken at the calibrated geometry (documented).
    let (cal, cal_layout) = o.robot.build();
    let q = [0.3, 0.8, -1.1, 0.4, 0.6, -0.2];
    let p = |m: &dyn Kinematics, phi: &[f64]| m.tool_frame(phi, &q, 0).translation.vector;
    let reloaded = p(&*model, &layout.nominal());
    let exact = (reloaded - p(&*cal, &cal_layout.nominal())).norm();
    let fitted = (reloaded - p(&*o.model, &o.estimate)).norm();
    eprintln!("reloaded model vs calibrated description: {exact:.3e} m, vs the fitted model {fitted:.3e} m");
    assert!(exact < 1e-9 && fitted < 1e-5, "{exact:e} m, {fitted:e} m");
}

#[test]
fn bad_input_is_refused_naming_the_field() {
    let e = refused(&["compliance2"], None, "");
    assert!(e.contains("identify.extra[1]") && e.contains("robot.masses"), "{e}");
    for bad in ["0.0", "-2.0", "nan", "inf"] {
        let e = refused(&["ecc3.s"], Some(bad), "");
        assert!(e.contains("robot.joints[3].gear_ratio") && e.contains("> 0"), "{bad}: {e}");
    }
    let e = refused(&["ecc7.s"], None, "");
    assert!(e.contains("identify.extra[1]") && e.contains("ecc7.s"), "{e}");
    let e = refused(
        &["compliance2"],
        None,
        "[[robot.masses]]\nlink = 7\nmass = 1.0\ncom = [0.0, 0.0, 0.0]\n",
    );
    assert!(e.contains("robot.masses[1].link"), "{e}");
    let e = refused(
        &["compliance2"],
        None,
        "[[robot.masses]]\nlink = 2\nmass = -1.0\ncom = [0.0, 0.0, 0.0]\n",
    );
    assert!(e.contains("robot.masses[1].mass"), "{e}");
}

/// The errors-in-variables estimators see the terms through the model: with joint noise,
/// `weighted` and `implicit-loop` recover planted eccentricity and compliance within 3 std.
#[test]
fn errors_in_variables_estimators_recover_the_terms() {
    let planted = [("ecc3.s", 4e-4), ("ecc3.c", -3e-4), ("compliance2", 2e-5)];
    assert_estimators_recover(&["weighted", "implicit-loop"], &planted, Some("2"), MASSES, 8);
}

/// Plants `planted` (name, value) in the PUMA with those terms (joint 3's `gear_ratio`
/// `ratio3`, `tail` appended) and 20 urad joint noise: each of `estimators` recovers every
/// term within 3 std from 100 poses of seed `seed`.
fn assert_estimators_recover(estimators: &[&str], planted: &[(&str, f64)], ratio3: Option<&str>, tail: &str, seed: u64) {
    let truth = support::planted_truth(planted);
    let names: Vec<&str> = planted.iter().map(|p| p.0).collect();
    for estimator in estimators {
        let text = puma_text(&names, ratio3, tail).replace("joint_sigma = 0.0", "joint_sigma = 2.0e-5")
            + &format!("\n[method]\nestimator = \"{estimator}\"\n");
        let s = setup::parse(&text, &setup_file("puma560_dh.toml")).unwrap_or_else(|e| panic!("{e}"));
        let sim = simulate(
            &s.spec,
            &SimOptions {
                poses: 100,
                seed,
                truth: truth.clone(),
                ..Default::default()
            },
        );
        let o = run(&s, &sim);
        assert_eq!(o.estimator, *estimator);
        let z = support::worst_z(&o, &truth);
        assert!(z < 3.0, "{estimator}: worst z {z:.2}");
    }
}

/// Circle point analysis rebuilds plain tables only: with the terms it is refused, naming
/// the estimator field and the terms, not misread.
#[test]
fn circle_point_analysis_refuses_the_terms() {
    let text = puma_text(&["ecc3.s", "ecc3.c"], None, "") + "\n[method]\nestimator = \"cpa\"\n";
    let err = match setup::parse(&text, &setup_file("puma560_dh.toml")) {
        Err(e) => e.to_string(),
        Ok(s) => {
            let sim = simulate(
                &s.spec,
                &SimOptions {
                    poses: 60,
                    seed: 2,
                    ..Default::default()
                },
            );
            let c = loopcal_core::campaign::Campaign::of(sim.calibration);
            match loopcal_core::calibrate::calibrate(&s.spec, &c, None) {
                Err(e) => e.to_string(),
                Ok(_) => panic!("cpa accepted eccentricity terms"),
            }
        }
    };
    assert!(err.contains("method.estimator") && err.contains("eccentricity"), "{err}");
}

/// Backlash: q_true = q + backlash / 2 dir. The analytic derivatives with random
/// directions (and with none known: dir 0) against central differences, beside the other
/// terms.
#[test]
fn backlash_derivatives_match_central_differences() {
    let s = puma(
        &[
            "ecc3.s",
            "ecc3.c",
            "compliance2",
            "backlash1",
            "backlash2",
            "backlash3",
            "backlash6",
        ],
        Some("2.0"),
        MASSES,
    );
    assert_eq!(
        s.spec.robot.direction_columns(),
        [(0, "dir1"), (1, "dir2"), (2, "dir3"), (5, "dir6")].map(|(j, c)| (j, c.to_string()))
    );
    let (model, layout) = s.spec.robot.build();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for trial in 0..10 {
        let mut phi = layout.nominal();
        for (k, p) in layout.params.iter().enumerate() {
            phi[k] += match p.name.as_str() {
                n if n.starts_with("compliance") => rng.random_range(-2e-3..2e-3),
                n if n.starts_with("backlash") => rng.random_range(0.0..0.05),
                n if n.starts_with("ecc") => rng.random_range(-0.05..0.05),
                _ => rng.random_range(-0.01..0.01),
            };
        }
        let q: Vec<f64> = (0..6).map(|_| rng.random_range(-2.0..2.0)).collect();
        let mut dirs = Directions::NONE;
        if trial > 0 {
            for j in [0, 1, 2, 5] {
                dirs.set(j, if rng.random_bool(0.5) { 1.0 } else { -1.0 });
            }
        }
        let d = support::check_frame_derivatives(&*model, &layout, &phi, &q, dirs);
        for (k, p) in layout.params.iter().enumerate() {
            if p.name.starts_with("backlash") && trial > 0 && p.name != "backlash6" {
                assert!(d.dp_dphi[k].norm() > 1e-3, "{} moves the tool", p.name);
            }
        }
    }
}

#[test]
fn planted_backlash_is_recovered() {
    let s = puma(&["backlash2", "backlash3"], None, "");
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: 10,
            seed: 1,
            ..Default::default()
        },
    );
    // Random directions, both signs, on the joints with backlash only.
    let d2: Vec<f64> = sim.calibration.iter().map(|p| p.dirs.get(1)).collect();
    assert!(d2.iter().all(|&d| d == 1.0 || d == -1.0) && d2.contains(&1.0) && d2.contains(&-1.0));
    assert!(sim.calibration.iter().all(|p| p.dirs.get(0) == 0.0 && p.dirs.get(3) == 0.0));
    let k = sim.layout.index_of("backlash2").unwrap();
    assert!(sim.truth[k] > 0.0, "a drawn backlash is a width >= 0");
    recovers(&s, &[("backlash2", 2e-3), ("backlash3", 1.5e-3)], 23);
}

/// `weighted` and `implicit-loop` see the backlash through the model; the directions are
/// exact inputs (the implicit loop corrects the joint readings, not them).
#[test]
fn errors_in_variables_estimators_recover_the_backlash() {
    let planted = [("backlash2", 2e-3), ("backlash3", 1.5e-3), ("ecc3.s", 4e-4)];
    assert_estimators_recover(&["lm", "weighted", "implicit-loop"], &planted, None, "", 9);
}

/// `calibrated.toml` writes `backlash` into the joint rows (setup's angle unit) and
/// reloads to a model with the term.
#[test]
fn calibrated_toml_round_trips_the_backlash() {
    let s = puma(&["backlash2"], None, "");
    let truth = vec![("backlash2".to_string(), 2e-3)];
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: 60,
            seed: 6,
            truth,
            ..Default::default()
        },
    );
    let o = run(&s, &sim);
    let dir = std::env::temp_dir().join("loopcal-joint-terms-backlash");
    let text = loopcal_core::io::output::calibrated_toml(&s, &o, &dir);
    assert!(text.contains("backlash = "), "{text}");
    let back = setup::parse(&text, &dir.join("calibrated.toml")).unwrap_or_else(|e| panic!("reloads: {e}\n{text}"));
    let (_, layout) = back.spec.robot.build();
    let k = layout.index_of("backlash2").expect("the reload has the term");
    let ko = o.layout.index_of("backlash2").unwrap();
    assert!(
        (layout.params[k].nominal - o.estimate[ko]).abs() < 1e-12,
        "{}",
        layout.params[k].nominal
    );
    assert_eq!(back.spec.robot.direction_columns(), [(1, "dir2".to_string())]);
}
