//! URDF <-> DH/MDH conversion (`model::convert`) on the robot models of
//! `tests/data/models/`: URDF -> DH -> MDH -> URDF with equal forward kinematics, and the
//! errors of impossible conversions.

mod support;

use std::f64::consts::PI;
use std::path::Path;

use loopcal_core::io::urdf::{parse_chain, serial_to_urdf};
use loopcal_core::model::convert::{change_convention, serial_to_chain, urdf_to_serial, urdf_to_serial_at};
use loopcal_core::model::serial::{Convention, DhRow, SerialArm};
use loopcal_core::model::urdf_chain::{UrdfChain, UrdfJointKind};
use loopcal_core::model::{Frame6, JointType, Kinematics};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use support::{fk, load_urdf as load, pose_diff_max as pose_diff};

/// Serial chains of the models (every base/tip pair of `tests/urdf.rs`).
const CHAINS: &[(&str, &str, &str)] = &[
    ("ur3_robot.urdf", "base_link", "tool0"),
    ("ur5_robot.urdf", "base_link", "tool0"),
    ("ur10_robot.urdf", "base_link", "tool0"),
    ("ur10_robot.urdf", "world", "ee_link"),
    ("kr16_2.urdf", "base_link", "tool0"),
    ("kr210l150.urdf", "base_link", "tool0"),
    ("irb140.urdf", "base_link", "tool0"),
    ("lbr_iiwa_14_r820.urdf", "base_link", "tool0"),
    ("puma560_robot.urdf", "link1", "link7"),
    ("xarm7.urdf", "link_base", "link_eef"),
    ("panda.urdf", "panda_link0", "panda_link8"),
    ("panda.urdf", "panda_link0", "panda_leftfinger"),
    ("tiago_hey5.urdf", "base_link", "wrist_ft_tool_link"),
    ("tiago_hey5.urdf", "base_footprint", "hand_index_flex_3_link"),
    ("tiago.urdf", "base_link", "wrist_ft_tool_link"),
    ("tiago_pro.urdf", "base_link", "arm_left_tool_link"),
    ("kinova.urdf", "base", "j2s6s200_end_effector"),
    ("talos_left_arm.urdf", "arm_left_1_link", "wrist_left_ft_tool_link"),
    ("talos_full_v2.urdf", "base_link", "wrist_left_ft_tool_link"),
    ("talos_full_v2.urdf", "base_link", "right_sole_link"),
    ("tx40_mdh_modified.urdf", "base_link", "tool0"),
];

/// q = 0 and 20 random readings: within the limits, ±pi for continuous joints.
fn configurations(chain: &UrdfChain, rng: &mut ChaCha8Rng) -> Vec<Vec<f64>> {
    let mut out = vec![vec![0.0; chain.num_movable()]];
    for _ in 0..20 {
        out.push(
            chain
                .movable()
                .map(|j| match j.limits {
                    Some((lo, hi)) => rng.random_range(lo..hi),
                    None => rng.random_range(-PI..PI),
                })
                .collect(),
        );
    }
    out
}

fn reparse(arm: &SerialArm, name: &str) -> UrdfChain {
    let text = serial_to_urdf(arm, name);
    parse_chain(&text, Path::new(name), "base_link", "tool0").unwrap_or_else(|e| panic!("{name}: {e}\n{text}"))
}

#[test]
fn urdf_models_to_dh_to_mdh_to_urdf() {
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    // Max error of URDF -> DH, -> MDH (from URDF), DH -> MDH, DH -> URDF, MDH -> URDF.
    let mut worst = [0.0f64; 5];
    let mut lines = Vec::new();
    for &(file, base, tip) in CHAINS {
        let urdf = load(file, base, tip);
        let what = format!("{file} {base} -> {tip}");
        let dh = urdf_to_serial(&urdf, Convention::Dh).unwrap_or_else(|e| panic!("{what}: {e}"));
        let mdh = urdf_to_serial(&urdf, Convention::Mdh).unwrap_or_else(|e| panic!("{what}: {e}"));
        let dh_mdh = change_convention(&dh, Convention::Mdh).unwrap_or_else(|e| panic!("{what}: {e}"));
        assert_eq!(
            (dh.convention, mdh.convention, dh_mdh.convention),
            (Convention::Dh, Convention::Mdh, Convention::Mdh)
        );
        let dh_urdf = reparse(&dh, &urdf.robot_name);
        let mdh_urdf = reparse(&dh_mdh, &urdf.robot_name);
        for (arm, conv) in [(&dh, Convention::Dh), (&mdh, Convention::Mdh)] {
            assert_eq!(arm.joints.len(), urdf.num_movable());
            for (row, j) in arm.joints.iter().zip(urdf.movable()) {
                let want = match j.kind {
                    UrdfJointKind::Prismatic => JointType::Prismatic,
                    _ => JointType::Revolute,
                };
                assert_eq!(row.joint_type, want, "{what} {conv:?} {}", j.name);
            }
        }
        let mut model_max = 0.0f64;
        for q in configurations(&urdf, &mut rng) {
            let want = urdf.forward_kinematics(&q);
            let errs = [
                pose_diff(&fk(&dh, &q), &want),
                pose_diff(&fk(&mdh, &q), &want),
                pose_diff(&fk(&dh_mdh, &q), &want),
                pose_diff(&dh_urdf.forward_kinematics(&q), &want),
                pose_diff(&mdh_urdf.forward_kinematics(&q), &want),
            ];
            for (w, e) in worst.iter_mut().zip(errs) {
                assert!(e < 1e-9, "{what} at {q:?}: {errs:?}");
                *w = w.max(e);
                model_max = model_max.max(e);
            }
        }
        lines.push(format!("{what}: {} joints, max {model_max:.1e}", urdf.num_movable()));
    }
    eprintln!("{}", lines.join("\n"));
    eprintln!(
        "max error (m or rad) over {} chains: URDF->DH {:e}, URDF->MDH {:e}, DH->MDH {:e}, \
         DH->URDF {:e}, MDH->URDF {:e}",
        CHAINS.len(),
        worst[0],
        worst[1],
        worst[2],
        worst[3],
        worst[4]
    );
}

/// The UR10 URDF gives back (up to the frame choices at the ends) the familiar UR10 DH
/// table: d1 = 0.1273, a2 = -0.612, a3 = -0.5723, d4 = 0.163941, d5 = 0.1157, d6 = 0.0922,
/// alpha = (pi/2, 0, 0, pi/2, -pi/2, 0), as asserted in `tests/urdf.rs`, with the last frame
/// at `tool0` as UR's table has it (by default it sits at `wrist_3_link`, and the 0.0922
/// stays in the tool).
#[test]
fn ur10_table_is_the_published_one() {
    let urdf = load("ur10_robot.urdf", "base_link", "tool0");
    let default = urdf_to_serial(&urdf, Convention::Dh).unwrap();
    assert!(default.joints[5].d.abs() < 1e-12, "d6 at the wrist: {:?}", default.joints[5]);
    assert!((default.tools[0].xyz[2].abs() - 0.0922).abs() < 1e-9, "tool {:?}", default.tools[0]);
    let dh = urdf_to_serial_at(&urdf, Convention::Dh, Some("tool0")).unwrap();
    let want: [(f64, f64, f64); 6] = [
        (0.0, PI / 2.0, 0.1273),
        (-0.612, 0.0, 0.0),
        (-0.5723, 0.0, 0.0),
        (0.0, PI / 2.0, 0.163941),
        (0.0, -PI / 2.0, 0.1157),
        (0.0, 0.0, 0.0922),
    ];
    let wrap = |x: f64| (x + PI).rem_euclid(2.0 * PI) - PI;
    for (i, (row, &(a, alpha, d))) in dh.joints.iter().zip(&want).enumerate() {
        // Axes may point either way: compare a and d up to sign, alpha up to sign and pi.
        assert!((row.a.abs() - a.abs()).abs() < 1e-9, "a{}: {row:?}", i + 1);
        assert!((row.d.abs() - d.abs()).abs() < 1e-9, "d{}: {row:?}", i + 1);
        let al = wrap(row.alpha).abs();
        assert!(
            (al - alpha.abs()).abs() < 1e-9 || (al - (PI - alpha.abs())).abs() < 1e-9,
            "alpha{}: {row:?}",
            i + 1
        );
    }
    eprintln!("UR10 from URDF: {:#?}", dh.joints);
}

fn arm(convention: Convention, joints: Vec<DhRow>) -> SerialArm {
    SerialArm {
        convention,
        joints,
        base: Frame6 {
            xyz: [0.1, -0.2, 0.3],
            rpy: [0.2, -0.4, 1.0],
        },
        tools: vec![
            Frame6 {
                xyz: [0.01, 0.02, 0.15],
                rpy: [0.0, PI / 2.0, 0.3],
            },
            Frame6 {
                xyz: [-0.05, 0.0, 0.1],
                rpy: [0.1, 0.2, 0.3],
            },
        ],
        tool_ids: vec![1, 2],
        gains: vec![],
    }
}

/// Degenerate geometry: coincident, parallel, anti-parallel and intersecting axes,
/// prismatic joints, gains and several tools survive a change of convention.
#[test]
fn degenerate_axes_gains_and_tools() {
    use JointType::{Prismatic as P, Revolute as R};
    let tables = [
        // Coincident consecutive axes, then anti-parallel offset ones.
        vec![
            DhRow::new(R, 0.0, 0.0, 0.2, 0.1),
            DhRow::new(R, 0.0, 0.0, 0.1, -0.3),
            DhRow::new(R, 0.3, PI, 0.0, 0.0),
            DhRow::new(R, 0.2, 0.0, 0.05, 0.2),
        ],
        // Prismatic stages (Cartesian), then a spherical wrist.
        vec![
            DhRow::new(P, 0.0, -PI / 2.0, 0.3, 0.0),
            DhRow::new(P, 0.0, PI / 2.0, 0.2, -PI / 2.0),
            DhRow::new(P, 0.1, 0.0, 0.4, 0.0),
            DhRow::new(R, 0.0, -PI / 2.0, 0.0, 0.0),
            DhRow::new(R, 0.0, PI / 2.0, 0.0, 0.5),
            DhRow::new(R, 0.0, 0.0, 0.1, 0.0),
        ],
        // Skew axes everywhere.
        vec![
            DhRow::new(R, 0.1, 0.7, 0.2, 0.3),
            DhRow::new(P, -0.2, -1.1, 0.3, 0.4),
            DhRow::new(R, 0.3, 2.5, -0.1, -2.0),
            DhRow::new(R, 0.05, -0.3, 0.0, 1.0),
        ],
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for table in tables {
        for conv in [Convention::Dh, Convention::Mdh] {
            let mut a = arm(conv, table.clone());
            a.gains = vec![0, 2];
            a.joints[0].gain = 0.01;
            a.joints[2].gain = -0.02;
            let other_conv = match conv {
                Convention::Dh => Convention::Mdh,
                Convention::Mdh => Convention::Dh,
            };
            let b = change_convention(&a, other_conv).unwrap();
            let c = change_convention(&b, conv).unwrap();
            assert_eq!(b.gains, a.gains);
            assert_eq!(b.tools.len(), 2);
            let (ca, la) = a.chain();
            let (cb, lb) = b.chain();
            let (cc, lc) = c.chain();
            for _ in 0..20 {
                let q: Vec<f64> = (0..table.len()).map(|_| rng.random_range(-2.0..2.0)).collect();
                for tool in 0..2 {
                    let want = ca.tool_frame(&la.nominal(), &q, tool);
                    let eb = pose_diff(&cb.tool_frame(&lb.nominal(), &q, tool), &want);
                    let ec = pose_diff(&cc.tool_frame(&lc.nominal(), &q, tool), &want);
                    assert!(eb < 1e-9 && ec < 1e-9, "{conv:?} {q:?}: {eb:e} {ec:e}");
                }
                // The URDF (no gains) at the scaled readings.
                let urdf = serial_to_chain(&a, "t");
                let qs: Vec<f64> = q.iter().zip(&a.joints).map(|(q, r)| (1.0 + r.gain) * q).collect();
                let e = pose_diff(&urdf.forward_kinematics(&qs), &ca.tool_frame(&la.nominal(), &q, 0));
                assert!(e < 1e-9, "{e:e}");
            }
        }
    }
}

/// Coincident axes: the DH and MDH tables have a = alpha = 0 between them and the
/// same frames as a table written by hand.
#[test]
fn parallel_axes_give_zero_twist() {
    use JointType::Revolute as R;
    let a = arm(
        Convention::Dh,
        vec![
            DhRow::new(R, 0.4, 0.0, 0.3, 0.0),
            DhRow::new(R, 0.3, 0.0, 0.0, 0.0),
            DhRow::new(R, 0.0, 0.0, 0.1, 0.0),
        ],
    );
    let urdf = serial_to_chain(&a, "planar");
    for conv in [Convention::Dh, Convention::Mdh] {
        let b = urdf_to_serial(&urdf, conv).unwrap();
        for r in &b.joints {
            let twist = (r.alpha + PI).rem_euclid(2.0 * PI) - PI;
            assert!(twist.abs() < 1e-12 || (twist.abs() - PI).abs() < 1e-12, "{r:?}");
        }
        let a_sum: f64 = b.joints.iter().map(|r| r.a.abs()).sum();
        assert!((a_sum - 0.7).abs() < 1e-12, "{conv:?}: {:?}", b.joints);
    }
}

/// What cannot be converted is an error naming the joint or link.
#[test]
fn impossible_conversions_are_errors() {
    // No movable joint.
    let mut fixed = load("ur10_robot.urdf", "base_link", "tool0");
    fixed.joints.retain(|j| !j.is_movable());
    let e = urdf_to_serial(&fixed, Convention::Dh).unwrap_err().to_string();
    assert!(e.contains("no movable joint") && e.contains("link `tool0`"), "{e}");

    // Two nearly parallel axes 0.5 m apart, tilted by 1e-9 rad: the common normal is
    // 5e8 m away.
    let two = arm(
        Convention::Dh,
        vec![
            DhRow::new(JointType::Revolute, 0.5, 0.0, 0.0, 0.0),
            DhRow::new(JointType::Revolute, 0.2, 0.0, 0.0, 0.0),
        ],
    );
    let mut urdf = serial_to_chain(&two, "tilted");
    urdf.joints[1].rpy[1] += 1e-9;
    let e = urdf_to_serial(&urdf, Convention::Mdh).unwrap_err().to_string();
    assert!(e.contains("joint `joint2`") && e.contains("nearly parallel"), "{e}");
    // Tilted by 1e-12 rad, they are taken as parallel (error ~1e-12 m).
    urdf.joints[1].rpy[1] = 1e-12;
    let arm2 = urdf_to_serial(&urdf, Convention::Dh).unwrap();
    let q = [0.3, -0.4];
    assert!(pose_diff(&fk(&arm2, &q), &urdf.forward_kinematics(&q)) < 1e-11);
    // Tilted by 1e-3 rad, they are skew with a normal 500 m away: still accurate.
    urdf.joints[1].rpy[1] = 1e-3;
    for conv in [Convention::Dh, Convention::Mdh] {
        let arm3 = urdf_to_serial(&urdf, conv).unwrap();
        assert!(pose_diff(&fk(&arm3, &q), &urdf.forward_kinematics(&q)) < 1e-9);
        assert!(arm3.joints.iter().any(|r| r.d.abs() > 100.0), "{arm3:?}");
    }
}

/// DH -> URDF -> DH keeps the table and the tool apart: the PUMA's d6 = 0 and its tool
/// (0.03, -0.02, 0.12) come back as they were (the tool was folded into d6 before); a
/// flange link off the chain, or before its last movable joint, is refused by name.
#[test]
fn dh_to_urdf_and_back_keeps_the_tool_in_the_tool() {
    let s = loopcal_core::io::setup::load(&support::setup_file("puma560_dh.toml")).unwrap();
    let arm = s.spec.robot.as_any().downcast_ref::<SerialArm>().unwrap().clone();
    let chain = serial_to_chain(&arm, "puma");
    let back = urdf_to_serial(&chain, Convention::Dh).unwrap();
    for (a, b) in arm.joints.iter().zip(&back.joints) {
        assert!((a.a - b.a).abs() < 1e-12 && (a.d - b.d).abs() < 1e-12, "{a:?} vs {b:?}");
    }
    for c in 0..3 {
        assert!(
            (arm.tools[0].xyz[c] - back.tools[0].xyz[c]).abs() < 1e-12,
            "tool {:?}",
            back.tools[0]
        );
    }
    let off = urdf_to_serial_at(&chain, Convention::Dh, Some("nowhere")).unwrap_err().to_string();
    assert!(off.contains("--flange-link") && off.contains("nowhere"), "{off}");
    let early = urdf_to_serial_at(&chain, Convention::Dh, Some("link3")).unwrap_err().to_string();
    assert!(
        early.contains("--flange-link") && early.contains("before the movable joint"),
        "{early}"
    );
}
