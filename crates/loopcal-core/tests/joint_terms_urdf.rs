//! Non-geometric joint terms on URDF robots and on prismatic joints (issue 10): `J.ecc.s`,
//! `J.ecc.c`, `J.compliance` (gravity torques of the URDF's own `<inertial>` masses unless
//! `[[robot.masses]]` is given) and `J.backlash` (the `dir.J` column) on the UR5; backlash
//! and compliance (m per N, under the gravity force along the axis) on prismatic joints of
//! a DH table and of TIAGo's torso. The decorated models' derivatives and the gravity
//! torques (and forces) against central differences, recovery of planted terms within 3
//! standard errors with a lower validation error than a fit without them, `calibrated.toml`
//! round trips, and bad input refused naming the field.

mod support;

use loopcal_core::io::setup::{self, Setup};
use loopcal_core::model::gravity::{urdf_torques, PointMass, STANDARD_GRAVITY};
use loopcal_core::model::termed_urdf::TermedUrdfArm;
use loopcal_core::model::urdf_chain::UrdfChain;
use loopcal_core::model::Directions;
use loopcal_core::sim::{simulate, SimOptions};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use support::{run, setup_file};

/// The UR5 (URDF, base_link to tool0) with a laser tracker, `extra` named, `tail` appended.
fn ur5_text(extra: &[&str], tail: &str) -> String {
    let names: Vec<String> = extra.iter().map(|e| format!("\"{e}\"")).collect();
    format!(
        "[robot]\nurdf = \"../models/ur5_robot.urdf\"\nbase_link = \"base_link\"\ntip_link = \"tool0\"\n\n\
         [robot.tool]\nxyz = [0.05, 0.02, 0.08]\n\n{tail}\n\
         [identify]\nparameters = \"auto\"\nextra = [{}]\n\n\
         [measurement]\nkind = \"position\"\nsigma = 2.0e-5\njoint_sigma = 0.0\ndata = \"unused.csv\"\n",
        names.join(", ")
    )
}

/// A DH arm with a prismatic boom (joint 3, after a waist and a shoulder, as the Stanford
/// arm's): the shoulder tilts the boom, so that the gravity force along it varies with the
/// pose; masses on the shoulder, the boom and the last link.
fn lift_text(extra: &[&str], tail: &str) -> String {
    let names: Vec<String> = extra.iter().map(|e| format!("\"{e}\"")).collect();
    format!(
        "[robot]\nconvention = \"dh\"\n\n\
         [[robot.joints]]\ntype = \"revolute\"\nd = 0.4\nalpha = -1.570796327\nlimits = [-2.5, 2.5]\n\n\
         [[robot.joints]]\ntype = \"revolute\"\nd = 0.15\nalpha = 1.570796327\nlimits = [-1.4, 1.4]\n\n\
         [[robot.joints]]\ntype = \"prismatic\"\nd = 0.3\nlimits = [0.2, 0.6]\n\n\
         [[robot.joints]]\ntype = \"revolute\"\na = 0.15\nlimits = [-2.5, 2.5]\n\n\
         [robot.tool]\nxyz = [0.05, 0.02, 0.08]\n\n\
         [[robot.masses]]\nlink = 2\nmass = 8.0\ncom = [0.0, 0.0, 0.05]\n\n\
         [[robot.masses]]\nlink = 3\nmass = 10.0\ncom = [0.0, 0.0, -0.2]\n\n\
         [[robot.masses]]\nlink = 4\nmass = 3.0\ncom = [-0.1, 0.0, 0.02]\n\n{tail}\n\
         [identify]\nparameters = \"auto\"\nextra = [{}]\n\n\
         [measurement]\nkind = \"position\"\nsigma = 2.0e-5\njoint_sigma = 0.0\ndata = \"unused.csv\"\n",
        names.join(", ")
    )
}

/// TIAGo from its torso lift (prismatic) to the arm's tool link.
fn tiago_text(extra: &[&str], tail: &str) -> String {
    let names: Vec<String> = extra.iter().map(|e| format!("\"{e}\"")).collect();
    format!(
        "[robot]\nurdf = \"../models/tiago.urdf\"\nbase_link = \"torso_fixed_link\"\ntip_link = \"arm_tool_link\"\n\n\
         [robot.tool]\nxyz = [0.05, 0.02, 0.08]\n\n{tail}\n\
         [identify]\nparameters = \"auto\"\nextra = [{}]\n\n\
         [measurement]\nkind = \"position\"\nsigma = 2.0e-5\njoint_sigma = 0.0\ndata = \"unused.csv\"\n",
        names.join(", ")
    )
}

fn parse(text: &str) -> Setup {
    setup::parse(text, &setup_file("urdf.toml")).unwrap_or_else(|e| panic!("setup parses: {e}\n{text}"))
}

fn refused(text: &str) -> String {
    support::refusal(text, &setup_file("urdf.toml"))
}

fn termed(s: &Setup) -> TermedUrdfArm {
    support::robot_as(s)
}

/// Analytic derivatives of `s`'s model in every parameter and reading against central
/// differences, at random parameters, readings (within `limits`) and directions.
fn check_derivatives(s: &Setup, seed: u64) {
    let (model, layout) = s.spec.robot.build();
    let dir_joints: Vec<usize> = s.spec.robot.direction_columns().iter().map(|d| d.0).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for _ in 0..8 {
        let mut phi = layout.nominal();
        for (k, p) in layout.params.iter().enumerate() {
            phi[k] += match p.name.as_str() {
                n if n.ends_with("compliance") || n.starts_with("compliance") => rng.random_range(-2e-3..2e-3),
                n if n.contains("backlash") => rng.random_range(0.0..0.05),
                n if n.contains("ecc") => rng.random_range(-0.05..0.05),
                _ => rng.random_range(-0.01..0.01),
            };
        }
        let q: Vec<f64> = s.spec.limits.iter().map(|&(lo, hi)| rng.random_range(lo..hi)).collect();
        let mut dirs = Directions::NONE;
        for &j in &dir_joints {
            dirs.set(j, if rng.random_bool(0.5) { 1.0 } else { -1.0 });
        }
        let d = support::check_frame_derivatives(&*model, &layout, &phi, &q, dirs);
        for (k, p) in layout.params.iter().enumerate() {
            if p.group == loopcal_core::params::Group::Extra {
                assert!(d.dp_dphi[k].norm() > 1e-4, "{} moves the tool", p.name);
            }
        }
    }
}

#[test]
fn urdf_term_derivatives_match_central_differences() {
    let s = parse(&ur5_text(
        &[
            "shoulder_lift_joint.ecc.s",
            "shoulder_lift_joint.ecc.c",
            "shoulder_lift_joint.compliance",
            "elbow_joint.compliance",
            "elbow_joint.backlash",
            "wrist_1_joint.backlash",
        ],
        "[robot.joint_terms.shoulder_lift_joint]\ngear_ratio = 2.0\n",
    ));
    let t = termed(&s);
    assert_eq!(t.terms[1].gear_ratio, 2.0);
    assert!(!t.masses_given && !t.masses.is_empty(), "the URDF's own masses");
    assert_eq!(
        s.spec.robot.direction_columns(),
        [(2, "dir.elbow_joint".to_string()), (3, "dir.wrist_1_joint".to_string())]
    );
    check_derivatives(&s, 12);
}

#[test]
fn prismatic_term_derivatives_match_central_differences() {
    let s = parse(&lift_text(&["compliance2", "backlash2", "compliance3", "backlash3", "ecc2.s"], ""));
    check_derivatives(&s, 13);
    let s = parse(&tiago_text(
        &["torso_lift_joint.compliance", "torso_lift_joint.backlash", "arm_2_joint.compliance"],
        "",
    ));
    check_derivatives(&s, 14);
}

/// Potential energy sum m g z of the masses, each placed by the reference forward
/// kinematics of the chain cut after its segment's joint (independent of `gravity.rs`).
fn potential(chain: &UrdfChain, masses: &[PointMass], q: &[f64]) -> f64 {
    let movable: Vec<usize> = (0..chain.joints.len()).filter(|&i| chain.joints[i].is_movable()).collect();
    masses
        .iter()
        .map(|m| {
            let t = if m.link == 0 {
                nalgebra::Isometry3::identity()
            } else {
                let cut = UrdfChain {
                    joints: chain.joints[..=movable[m.link - 1]].to_vec(),
                    ..chain.clone()
                };
                cut.forward_kinematics(&q[..m.link])
            };
            m.mass * STANDARD_GRAVITY * (t * nalgebra::Point3::from(m.com)).z
        })
        .sum()
}

/// tau_i = -dV/dq_i for a URDF chain (revolute torques and the prismatic torso's force),
/// d tau / d q against central differences of tau; the URDF masses are the links'
/// `<inertial>` masses (UR5: every link below base_link).
#[test]
fn urdf_gravity_torques_are_minus_the_gradient_of_the_potential() {
    let ur5 = termed(&parse(&ur5_text(&["elbow_joint.compliance"], "")));
    let total: f64 = ur5.masses.iter().filter(|m| m.link > 0).map(|m| m.mass).sum();
    assert!((total - (3.7 + 8.393 + 2.275 + 1.219 + 1.219 + 0.1879)).abs() < 1e-9, "{total}");
    let tiago = termed(&parse(&tiago_text(&["torso_lift_joint.compliance"], "")));
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for (what, t, lifted) in [("ur5", &ur5, 1), ("tiago", &tiago, 0)] {
        let chain = &t.arm.chain;
        let n = chain.num_movable();
        let mut loaded: f64 = 0.0;
        for _ in 0..10 {
            let q: Vec<f64> = (0..n)
                .map(|j| {
                    if what == "tiago" && j == 0 {
                        rng.random_range(0.0..0.35)
                    } else {
                        rng.random_range(-2.5..2.5)
                    }
                })
                .collect();
            let (tau, dtau) = urdf_torques(chain, &t.masses, &q);
            let h = 1e-5;
            for i in 0..n {
                let (mut a, mut b) = (q.clone(), q.clone());
                a[i] += h;
                b[i] -= h;
                let fd = -(potential(chain, &t.masses, &a) - potential(chain, &t.masses, &b)) / (2.0 * h);
                assert!(
                    (fd - tau[i]).abs() < 1e-6 * (1.0 + fd.abs()),
                    "{what} tau{}: {} vs {fd}",
                    i + 1,
                    tau[i]
                );
                let (ta, tb) = (urdf_torques(chain, &t.masses, &a).0, urdf_torques(chain, &t.masses, &b).0);
                for j in 0..n {
                    let fd = (ta[j] - tb[j]) / (2.0 * h);
                    assert!(
                        (fd - dtau[(j, i)]).abs() < 1e-5,
                        "{what} dtau{}/dq{}: {} vs {fd}",
                        j + 1,
                        i + 1,
                        dtau[(j, i)]
                    );
                }
            }
            loaded = loaded.max(tau[lifted].abs());
        }
        assert!(loaded > 10.0, "{what}: joint {} carries {loaded}", lifted + 1);
    }
    // The torso lifts everything above it: the force is the weight of its subtree.
    let weight: f64 = tiago.masses.iter().filter(|m| m.link > 0).map(|m| m.mass).sum::<f64>() * STANDARD_GRAVITY;
    let (tau, _) = urdf_torques(&tiago.arm.chain, &tiago.masses, &vec![0.1; tiago.arm.chain.num_movable()]);
    assert!((tau[0] + weight).abs() < 1e-9 * weight, "{} vs -{weight}", tau[0]);
}

#[test]
fn planted_urdf_terms_are_recovered() {
    let planted = [
        ("shoulder_lift_joint.compliance", 2e-5),
        ("elbow_joint.compliance", 3e-5),
        ("elbow_joint.backlash", 1.5e-3),
        ("wrist_1_joint.ecc.s", 5e-4),
        ("wrist_1_joint.ecc.c", -3e-4),
    ];
    let names: Vec<&str> = planted.iter().map(|p| p.0).collect();
    support::recovers_terms("ur5", &parse(&ur5_text(&names, "")), &parse(&ur5_text(&[], "")), &planted, 31);
}

#[test]
fn planted_prismatic_terms_are_recovered() {
    let planted = [("compliance3", 4e-6), ("backlash3", 1.0e-3)];
    let names: Vec<&str> = planted.iter().map(|p| p.0).collect();
    let o = support::recovers_terms("dh boom", &parse(&lift_text(&names, "")), &parse(&lift_text(&[], "")), &planted, 32);
    let k = o.layout.index_of("compliance3").unwrap();
    assert_eq!(o.layout.params[k].quantity.unit(), "m/N");
    let planted = [("torso_lift_joint.backlash", 1.0e-3)];
    support::recovers_terms(
        "tiago torso",
        &parse(&tiago_text(&["torso_lift_joint.backlash"], "")),
        &parse(&tiago_text(&[], "")),
        &planted,
        33,
    );
}

/// A vertical lift carries a constant weight: its compliance only shifts the lift's
/// offset, and `auto` says so instead of estimating it.
#[test]
fn a_vertical_lifts_compliance_is_unidentifiable() {
    let s = parse(&tiago_text(&["torso_lift_joint.compliance"], ""));
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: 60,
            seed: 3,
            ..Default::default()
        },
    );
    let o = run(&s, &sim);
    let u = support::unidentifiable(&o);
    assert!(u.iter().any(|n| n == "torso_lift_joint.compliance"), "{u:?}");
}

/// `calibrated.toml` of a URDF robot writes the terms under `[robot.joint_terms.J]` and
/// reloads to the same model (the URDF's masses, the gear ratio kept).
#[test]
fn calibrated_toml_round_trips_urdf_terms() {
    let planted = [
        ("elbow_joint.compliance", 3e-5),
        ("elbow_joint.backlash", 1.5e-3),
        ("wrist_1_joint.ecc.s", 5e-4),
    ];
    let names: Vec<&str> = planted.iter().map(|p| p.0).collect();
    let s = parse(&ur5_text(&names, "[robot.joint_terms.wrist_1_joint]\ngear_ratio = 3.0\n"));
    let truth = support::planted_truth(&planted);
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: 60,
            seed: 7,
            truth,
            ..Default::default()
        },
    );
    let o = run(&s, &sim);
    let dir = std::env::temp_dir().join(format!("loopcal-urdf-terms-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    loopcal_core::io::output::write_calibrated_toml(&s, &o, &dir).unwrap();
    let text = std::fs::read_to_string(dir.join("calibrated.toml")).unwrap();
    assert!(text.contains("[robot.joint_terms.elbow_joint]"), "{text}");
    let back = setup::parse(&text, &dir.join("calibrated.toml")).unwrap_or_else(|e| panic!("reloads: {e}\n{text}"));
    let t = termed(&back);
    assert_eq!(t.terms[3].gear_ratio, 3.0);
    assert_eq!(t.masses, termed(&s).masses);
    let (_, layout) = back.spec.robot.build();
    for (n, _) in planted {
        let k = layout.index_of(n).unwrap_or_else(|| panic!("{n} reloads"));
        let ko = o.layout.index_of(n).unwrap();
        assert!(
            (layout.params[k].nominal - o.estimate[ko]).abs() <= 1e-12 * o.estimate[ko].abs().max(1e-9),
            "{n}"
        );
    }
}

#[test]
fn bad_urdf_and_prismatic_terms_are_refused_naming_the_field() {
    let e = refused(&ur5_text(&["elbow_joint.ecc"], ""));
    assert!(e.contains("identify.extra[1]"), "{e}");
    let e = refused(&ur5_text(&["no_such_joint.backlash"], ""));
    assert!(e.contains("identify.extra[1]") && e.contains("no_such_joint.backlash"), "{e}");
    let e = refused(&ur5_text(&[], "[robot.joint_terms.no_such_joint]\nbacklash = 0.001\n"));
    assert!(e.contains("robot.joint_terms.no_such_joint"), "{e}");
    let e = refused(&ur5_text(&[], "[robot.joint_terms.elbow_joint]\nfriction = 1.0\n"));
    assert!(e.contains("robot.joint_terms.elbow_joint") && e.contains("friction"), "{e}");
    let e = refused(&ur5_text(
        &["elbow_joint.ecc.s"],
        "[robot.joint_terms.elbow_joint]\ngear_ratio = -1.0\n",
    ));
    assert!(e.contains("robot.joint_terms.elbow_joint.gear_ratio"), "{e}");
    let e = refused(&ur5_text(&[], "[robot.joint_terms.elbow_joint]\nbacklash = nan\n"));
    assert!(e.contains("robot.joint_terms.elbow_joint.backlash"), "{e}");
    let e = refused(&tiago_text(&["torso_lift_joint.ecc.s"], ""));
    assert!(e.contains("identify.extra[1]") && e.contains("prismatic"), "{e}");
    let e = refused(&lift_text(&["ecc3.c"], ""));
    assert!(
        e.contains("identify.extra[1]") && e.contains("prismatic") && e.contains("compliance3"),
        "{e}"
    );
    let e = refused(&lift_text(&[], "").replace("limits = [0.2, 0.6]", "limits = [0.2, 0.6]\necc = [0.001, 0.0]"));
    assert!(e.contains("robot.joints[3].ecc") && e.contains("revolute"), "{e}");
    let e = refused(&lift_text(&[], "[robot.joint_terms.x]\nbacklash = 0.001\n"));
    assert!(e.contains("robot.joint_terms"), "{e}");
    // Masses beside a URDF with no compliance are pointless.
    let e = refused(&ur5_text(&[], "[[robot.masses]]\nlink = 2\nmass = 1.0\ncom = [0.0, 0.0, 0.0]\n"));
    assert!(e.contains("robot.masses"), "{e}");
    // Given masses replace the URDF's.
    let s = parse(&ur5_text(
        &["elbow_joint.compliance"],
        "[[robot.masses]]\nlink = 2\nmass = 5.0\ncom = [0.0, 0.0, 0.2]\n",
    ));
    let t = termed(&s);
    assert!(t.masses_given && t.masses.len() == 1 && t.masses[0].mass == 5.0);
}
