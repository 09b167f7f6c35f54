//! Numerical hazards (issue 12), each on a simulated campaign with every random source
//! seeded: poses at kinematic singularities, duplicated poses, joints that never move,
//! collinear and coplanar tool points, an instrument 50 m away, and nearly parallel DH
//! axes. Each test checks the warning or error (one line, naming what is at fault) and the
//! answer where the data permit one.

mod support;

use loopcal_core::calibrate::{calibrate, Outcome};
use loopcal_core::campaign::{Campaign, PoseRecord};
use loopcal_core::error::Error;
use loopcal_core::io::setup::{self, Setup};
use loopcal_core::params::Group;
use loopcal_core::sim::{simulate, SimOptions, Simulated};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use support::{setup_file, unidentifiable};

fn puma(edit: impl Fn(String) -> String) -> Setup {
    let text = edit(std::fs::read_to_string(setup_file("puma560_dh.toml")).unwrap());
    setup::parse(&text, &setup_file("edited.toml")).unwrap()
}

/// `n` seeded random configurations within the limits, each edited by `f(i, q)`.
fn configurations(s: &Setup, n: usize, seed: u64, f: impl Fn(usize, &mut Vec<f64>)) -> Vec<(usize, Vec<f64>)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|i| {
            let mut q: Vec<f64> = s.spec.limits.iter().map(|&(lo, hi)| rng.random_range(lo..hi)).collect();
            f(i, &mut q);
            (0, q)
        })
        .collect()
}

fn sim_at(s: &Setup, configs: Vec<(usize, Vec<f64>)>, seed: u64) -> Simulated {
    simulate(
        &s.spec,
        &SimOptions {
            poses: configs.len(),
            seed,
            configurations: Some(configs),
            ..Default::default()
        },
    )
}

fn run_on(s: &Setup, calib: Vec<PoseRecord>, valid: Option<Vec<PoseRecord>>) -> Result<Outcome, Error> {
    calibrate(&s.spec, &Campaign::of(calib), valid.map(Campaign::of).as_ref())
}

/// Largest |estimate - truth| / std over the identified parameters.
fn z_max(o: &Outcome, truth: &[f64]) -> f64 {
    loopcal_core::calibrate::z_scores(o, truth)
        .iter()
        .map(|z| z.1.abs())
        .fold(0.0, f64::max)
}

fn warnings_with<'o>(o: &'o Outcome, needle: &str) -> Vec<&'o String> {
    o.warnings.iter().filter(|w| w.contains(needle)).collect()
}

/// The same true robot at other configurations, measured without noise (validation).
fn noise_free_at(s: &Setup, sim: &Simulated, configs: Vec<(usize, Vec<f64>)>) -> Vec<PoseRecord> {
    let truth: Vec<(String, f64)> = sim
        .layout
        .params
        .iter()
        .map(|p| p.name.clone())
        .zip(sim.truth.iter().cloned())
        .collect();
    simulate(
        &s.spec,
        &SimOptions {
            poses: configs.len(),
            configurations: Some(configs),
            truth,
            noise_free: true,
            ..Default::default()
        },
    )
    .calibration
}

// 1. Singularities -----------------------------------------------------------------------

/// A handful of wrist-singular poses (q5 = 0) passes without a word; 90 % of them cost the
/// identification (theta4 and theta6 act alike there) and are named, and the answer stays
/// right in both.
#[test]
fn wrist_singular_poses_warn_only_when_they_cost_identifiability() {
    let s = puma(|t| t);
    for (share, warned) in [(0.1, false), (0.9, true)] {
        let n = 120;
        let configs = configurations(&s, n, 7, |i, q| {
            if (i as f64) < share * n as f64 {
                q[4] = 0.0;
            }
        });
        let sim = sim_at(&s, configs, 3);
        let o = run_on(&s, sim.calibration.clone(), Some(sim.validation.clone())).unwrap();
        let w = warnings_with(&o, "kinematic singularity");
        assert_eq!(!w.is_empty(), warned, "share {share}: {:?}", o.warnings);
        if warned {
            assert!(w.len() == 1 && w[0].contains("q4, q6") && w[0].contains("108 of 120"), "{}", w[0]);
            assert!(w[0].contains("times what as many regular poses would give"), "{}", w[0]);
        }
        let z = z_max(&o, &sim.truth);
        let (valid, predicted) = (o.validation.as_ref().unwrap().1.rms, o.predicted_validation.unwrap());
        eprintln!("share {share}: z max {z:.2}, validation {valid:.3e} (predicted {predicted:.3e})");
        assert!(o.solve.converged && z < 4.5, "share {share}: z max {z}");
        assert!(valid < 2.0 * predicted, "share {share}: {valid} vs {predicted}");
    }
}

/// Every pose singular: the data cannot separate the wrist offsets, `auto` fixes what they
/// cannot see and the warning says the singular poses set the identifiability.
#[test]
fn all_singular_poses_are_named_with_their_consequence() {
    let s = puma(|t| t);
    let sim = sim_at(&s, configurations(&s, 100, 11, |_, q| q[4] = 0.0), 5);
    let o = run_on(&s, sim.calibration.clone(), None).unwrap();
    let w = warnings_with(&o, "kinematic singularity");
    assert!(
        w.len() == 1 && w[0].contains("100 of 100") && w[0].contains("regular poses alone cannot"),
        "{:?}",
        o.warnings
    );
    assert!(!warnings_with(&o, "joint 5 (q5) never moves").is_empty(), "{:?}", o.warnings);
    // Still a fit to the noise on the data it has.
    assert!(o.solve.converged && o.calibration.1.rms < 2.0 * 2e-5 * 3f64.sqrt());
}

// 2. Duplicated poses --------------------------------------------------------------------

/// Configurations measured again under other ids are fine to use (the answer stays right)
/// but named when they are a large share; a few are not.
#[test]
fn repeated_configurations_are_used_and_named_when_many() {
    let s = puma(|t| t);
    for (repeats, warned) in [(8, false), (60, true)] {
        let mut configs = configurations(&s, 100, 21, |_, _| {});
        let again: Vec<(usize, Vec<f64>)> = configs[..repeats].to_vec();
        configs.extend(again);
        let sim = sim_at(&s, configs, 4);
        let o = run_on(&s, sim.calibration.clone(), Some(sim.validation.clone())).unwrap();
        let w = warnings_with(&o, "repeat the joint readings of another pose");
        assert_eq!(!w.is_empty(), warned, "{repeats}: {:?}", o.warnings);
        if warned {
            assert!(
                w[0].contains(&format!("{repeats} of {}", 100 + repeats)) && w[0].contains("100 distinct configurations"),
                "{}",
                w[0]
            );
        }
        assert!(
            warnings_with(&o, "exact copies").is_empty(),
            "re-measured, not copied: {:?}",
            o.warnings
        );
        let z = z_max(&o, &sim.truth);
        assert!(o.solve.converged && z < 4.5, "{repeats}: z max {z}");
    }
}

/// Rows copied under other ids, or under the same id (then averaged as repeated samples
/// with zero scatter), are named as copies with the understatement of the standard errors;
/// genuine repeated samples are not.
#[test]
fn copied_rows_are_named_and_repeated_samples_are_not() {
    let s = puma(|t| t);
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: 100,
            seed: 4,
            ..Default::default()
        },
    );
    for same_id in [false, true] {
        let mut rows = sim.calibration.clone();
        for p in sim.calibration.iter().take(60) {
            let mut c = p.clone();
            if !same_id {
                c.id = format!("{}-copy", p.id).into();
            }
            rows.push(c);
        }
        let o = run_on(&s, rows, None).unwrap();
        let w = warnings_with(&o, "exact copies of another row");
        assert!(
            w.len() == 1 && w[0].contains("60 of 160") && w[0].contains("understated by up to a factor 1.26"),
            "{:?}",
            o.warnings
        );
        assert_eq!(w[0].contains("repeated samples' scatter"), same_id, "{}", w[0]);
        assert_eq!(o.repeated.is_some(), same_id);
    }
    // Three genuine samples per pose (each with its own noise): averaged, nothing said.
    let sampled = simulate(
        &s.spec,
        &SimOptions {
            poses: 60,
            seed: 6,
            samples: 3,
            ..Default::default()
        },
    );
    let o = run_on(&s, sampled.calibration.clone(), None).unwrap();
    let r = o.repeated.as_ref().expect("repeated samples averaged");
    assert_eq!((r.rows, r.poses), (180, 60));
    assert!(
        warnings_with(&o, "copies").is_empty() && warnings_with(&o, "repeat the joint").is_empty(),
        "{:?}",
        o.warnings
    );
}

// 3. Constant joints ---------------------------------------------------------------------

/// Joint 3 held at 0.3 rad: `auto` fixes its offset, the warning names the joint, and the
/// calibrated model is right where the data are (q3 = 0.3).
#[test]
fn a_joint_that_never_moves_is_named_and_its_offset_fixed() {
    let s = puma(|t| t);
    let sim = sim_at(&s, configurations(&s, 100, 8, |_, q| q[2] = 0.3), 3);
    let valid = noise_free_at(&s, &sim, configurations(&s, 50, 9, |_, q| q[2] = 0.3));
    let o = run_on(&s, sim.calibration.clone(), Some(valid)).unwrap();
    let w = warnings_with(&o, "never moves");
    assert_eq!(w.len(), 1, "{:?}", o.warnings);
    assert!(
        w[0].starts_with("joint 3 (q3) never moves in the calibration data") && w[0].contains("theta3"),
        "{}",
        w[0]
    );
    assert!(unidentifiable(&o).contains(&"theta3".to_string()), "{:?}", unidentifiable(&o));
    let (valid, predicted) = (o.validation.as_ref().unwrap().1.rms, o.predicted_validation.unwrap());
    assert!(valid < 2.0 * predicted && valid < 2e-5, "{valid} vs {predicted}");
    // Moving joints are not named.
    let moving = sim_at(&s, configurations(&s, 100, 8, |_, _| {}), 3);
    let o = run_on(&s, moving.calibration.clone(), None).unwrap();
    assert!(warnings_with(&o, "never moves").is_empty(), "{:?}", o.warnings);
}

// 4. Collinear and coplanar points --------------------------------------------------------

/// A tool point on the axis of the only joint that moves: the nominal points coincide, and
/// the registration of the unknown instrument pose refuses them, naming the joint (before,
/// the round-off scatter of one point was registered and the fit went astray).
#[test]
fn coincident_tool_points_are_refused_by_the_registration() {
    let s = puma(|t| t.replace("xyz = [0.03, -0.02, 0.12]", "xyz = [0.0, 0.0, 0.12]"));
    let sim = sim_at(
        &s,
        configurations(&s, 60, 8, |_, q| q[..5].copy_from_slice(&[0.1, 0.3, 0.5, 0.7, 0.9])),
        3,
    );
    let e = run_on(&s, sim.calibration.clone(), None).unwrap_err().to_string();
    assert!(
        e.contains("degenerate data") && e.contains("coincide") && e.contains("only joint 6 (q6) moves"),
        "{e}"
    );
    assert!(e.contains("calibration data") && !e.contains('\n'), "{e}");
}

/// A revolute-prismatic arm: moving only the prismatic joint puts the points on a line,
/// and moving the revolute joint by 0.1 mrad besides leaves them nearly on it; both are
/// refused with the line named (the second was registered before, with a rotation about
/// the line taken from the model errors).
#[test]
fn collinear_tool_points_are_refused_by_the_registration() {
    let text = "[robot]\nconvention = \"dh\"\n\n\
        [[robot.joints]]\ntype = \"revolute\"\na = 0.3\nalpha = 0.0\nd = 0.5\ntheta = 0.0\nlimits = [-3.0, 3.0]\n\n\
        [[robot.joints]]\ntype = \"prismatic\"\na = 0.0\nalpha = 0.0\nd = 0.1\ntheta = 0.0\nlimits = [0.0, 0.3]\n\n\
        [robot.tool]\nxyz = [0.05, 0.02, 0.1]\n\n[identify]\nparameters = \"auto\"\n\n\
        [measurement]\nkind = \"position\"\nsigma = 2.0e-5\ndata = \"unused.csv\"\n";
    let s = setup::parse(text, &setup_file("rp.toml")).unwrap();
    for (wiggle, shape) in [(0.0, "lie on one line"), (1e-4, "lie nearly on one line")] {
        let sim = sim_at(&s, configurations(&s, 40, 8, |i, q| q[0] = 0.4 + wiggle * (i % 2) as f64), 3);
        let e = run_on(&s, sim.calibration.clone(), None).unwrap_err().to_string();
        assert!(e.contains("degenerate data") && e.contains(shape), "{wiggle}: {e}");
        if wiggle == 0.0 {
            assert!(e.contains("only joint 2 (q2) moves"), "{e}");
        } else {
            assert!(
                e.contains("joints q1, q2 move") && e.contains("1.0000] in the robot base frame"),
                "{e}"
            );
        }
    }
    // Moving the revolute joint through its range spreads the points: accepted.
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: 40,
            seed: 3,
            ..Default::default()
        },
    );
    assert!(run_on(&s, sim.calibration.clone(), None).is_ok());
}

/// Only joint 1 moves: the tool points lie on a circle (one plane). The registration
/// accepts them, `auto` keeps exactly the circle's 7 degrees of freedom (its axis, centre,
/// radius and phase: base and one tool coordinate), the other joints are named as never
/// moving, and the model is right on that circle.
#[test]
fn coplanar_tool_points_register_and_identify_the_circle() {
    let s = puma(|t| t);
    let fixed = |_: usize, q: &mut Vec<f64>| q[1..].copy_from_slice(&[0.2, 0.4, 0.6, 0.8, 1.0]);
    let sim = sim_at(&s, configurations(&s, 100, 8, fixed), 3);
    let valid = noise_free_at(&s, &sim, configurations(&s, 50, 9, fixed));
    let o = run_on(&s, sim.calibration.clone(), Some(valid)).unwrap();
    assert_eq!(
        o.free.len(),
        7,
        "{:?}",
        o.free.iter().map(|&k| &o.layout.params[k].name).collect::<Vec<_>>()
    );
    for j in 2..=6 {
        assert_eq!(
            warnings_with(&o, &format!("joint {j} (q{j}) never moves")).len(),
            1,
            "{:?}",
            o.warnings
        );
    }
    let valid = o.validation.as_ref().unwrap().1.rms;
    assert!(o.base_registered && valid < 2e-5, "{valid}");
}

// 5. Huge coordinates ---------------------------------------------------------------------

/// The same robot and noise measured by an instrument 2 m and 50 m away: the robot's
/// calibrated parameters (joints, tool) and the base orientation agree to a tiny fraction
/// of their standard errors, and so do the errors.
#[test]
fn an_instrument_50_m_away_gives_the_same_robot() {
    let s = puma(|t| t);
    let run_at = |x: f64| {
        let sim = simulate(
            &s.spec,
            &SimOptions {
                poses: 100,
                seed: 9,
                truth: vec![("base.x".into(), x)],
                ..Default::default()
            },
        );
        let o = run_on(&s, sim.calibration.clone(), Some(sim.validation.clone())).unwrap();
        (o, sim.truth)
    };
    let (near, t_near) = run_at(2.0);
    let (far, t_far) = run_at(50.0);
    assert_eq!(near.free, far.free);
    let bx = near.layout.index_of("base.x").unwrap();
    assert!((far.estimate[bx] - 50.0).abs() < 0.01 && (t_far[bx] - t_near[bx] - 48.0).abs() < 1e-12);
    let mut worst: f64 = 0.0;
    for &k in &near.free {
        let p = &near.layout.params[k];
        if matches!(p.name.as_str(), "base.x" | "base.y" | "base.z") {
            continue;
        }
        let d = (far.estimate[k] - near.estimate[k]).abs() / near.std[k];
        assert!(
            (far.std[k] / near.std[k] - 1.0).abs() < 1e-6,
            "{}: std {} vs {}",
            p.name,
            far.std[k],
            near.std[k]
        );
        worst = worst.max(d);
    }
    eprintln!("50 m vs 2 m: largest difference {worst:.2e} standard errors");
    assert!(worst < 1e-4, "{worst}");
    assert!(matches!(near.layout.params[near.free[0]].group, Group::Base));
    assert!((far.validation.as_ref().unwrap().1.rms / near.validation.as_ref().unwrap().1.rms - 1.0).abs() < 1e-6);
    assert!(z_max(&far, &t_far) < 4.5);
}

// 6. Nearly parallel DH axes ----------------------------------------------------------------

/// Joints 2 and 3 of the PUMA 0.1 degrees from parallel: the warning names the pair and
/// suggests Hayati's parameterisation or a URDF chain; the calibrated model is still right
/// (noise-free validation). Exactly parallel axes stay the rank test's case ("d3 = d2").
#[test]
fn nearly_parallel_dh_axes_are_named_with_the_remedy() {
    let tilted = puma(|t| t.replacen("a = 0.4318\nalpha = 0.0", "a = 0.4318\nalpha = 0.001745", 1));
    let sim = simulate(
        &tilted.spec,
        &SimOptions {
            poses: 150,
            seed: 5,
            ..Default::default()
        },
    );
    let o = run_on(&tilted, sim.calibration.clone(), Some(sim.validation.clone())).unwrap();
    let w = warnings_with(&o, "have nearly parallel axes");
    assert_eq!(w.len(), 1, "{:?}", o.warnings);
    assert!(
        w[0].starts_with("joints 2 and 3 have nearly parallel axes (0.100 degrees"),
        "{}",
        w[0]
    );
    assert!(
        w[0].contains("d2 and d3") && w[0].contains("Hayati") && w[0].contains("URDF"),
        "{}",
        w[0]
    );
    let (valid, predicted) = (o.validation.as_ref().unwrap().1.rms, o.predicted_validation.unwrap());
    assert!(valid < 2.0 * predicted && valid < 2e-5, "{valid} vs {predicted}");
    let exact = puma(|t| t);
    let sim = simulate(
        &exact.spec,
        &SimOptions {
            poses: 150,
            seed: 5,
            ..Default::default()
        },
    );
    let o = run_on(&exact, sim.calibration.clone(), None).unwrap();
    assert!(warnings_with(&o, "have nearly parallel axes").is_empty(), "{:?}", o.warnings);
    assert!(
        o.unidentifiable.iter().any(|u| u.reason == "d3 = 1.0000 d2"),
        "{:?}",
        unidentifiable(&o)
    );
}
