//! URDF import: chains of real robot models, reference forward kinematics against an
//! independent DH model, the byte-preserving origin rewrite, errors, and rpy extraction.

mod support;

use std::f64::consts::{FRAC_PI_2, PI};
use std::path::Path;

use loopcal_core::geometry::rotation::{rotation_from_rpy, rpy_from_rotation};
use loopcal_core::io::urdf::{load_chain, parse_chain, write_calibrated};
use loopcal_core::model::urdf_chain::UrdfJointKind;
use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use support::{load_urdf as load, model, pose_diff};

/// The error message of a result that must be an error.
fn error_text<T: std::fmt::Debug>(r: loopcal_core::Result<T>) -> String {
    match r {
        Ok(v) => panic!("expected an error, got {v:?}"),
        Err(e) => e.to_string(),
    }
}

/// Deterministic pseudo-random numbers in [-1, 1) (a 64-bit LCG), for joint readings.
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
    fn vec(&mut self, n: usize, scale: f64) -> Vec<f64> {
        (0..n).map(|_| scale * self.next()).collect()
    }
}

/// Every model with a sensible base/tip pair, the expected number of movable joints and
/// the expected number of joints (fixed ones included) in the chain.
const MODELS: &[(&str, &str, &str, usize, usize)] = &[
    ("irb140.urdf", "base_link", "tool0", 6, 7),
    ("kinova.urdf", "base", "j2s6s200_end_effector", 6, 8),
    ("kr16_2.urdf", "base_link", "tool0", 6, 7),
    ("kr210l150.urdf", "base_link", "tool0", 6, 7),
    ("lbr_iiwa_14_r820.urdf", "base_link", "tool0", 7, 8),
    ("panda.urdf", "panda_link0", "panda_link8", 7, 8),
    ("panda.urdf", "panda_link0", "panda_leftfinger", 8, 10),
    ("puma560_robot.urdf", "link1", "link7", 6, 6),
    ("talos_full_v2.urdf", "base_link", "wrist_left_ft_tool_link", 9, 11),
    ("talos_full_v2.urdf", "base_link", "right_sole_link", 6, 7),
    ("talos_left_arm.urdf", "arm_left_1_link", "wrist_left_ft_tool_link", 6, 8),
    ("talos_left_arm.urdf", "arm_left_1_link", "gripper_left_fingertip_1_link", 6, 11),
    ("tiago.urdf", "base_link", "wrist_ft_tool_link", 8, 12),
    ("tiago_hey5.urdf", "base_link", "wrist_ft_tool_link", 8, 12),
    ("tiago_hey5.urdf", "base_footprint", "hand_index_flex_3_link", 15, 21),
    ("tiago_pro.urdf", "base_link", "arm_left_tool_link", 8, 10),
    ("tx40_mdh_modified.urdf", "base_link", "tool0", 6, 7),
    ("ur3_robot.urdf", "base_link", "tool0", 6, 7),
    ("ur5_robot.urdf", "base_link", "tool0", 6, 7),
    ("ur10_robot.urdf", "base_link", "tool0", 6, 7),
    ("ur10_robot.urdf", "world", "ee_link", 6, 8),
    ("xarm7.urdf", "link_base", "link_eef", 7, 8),
];

#[test]
fn every_model_loads() {
    for &(file, base, tip, movable, joints) in MODELS {
        let c = load(file, base, tip);
        assert_eq!(c.base_link, base);
        assert_eq!(c.tip_link, tip);
        assert_eq!(c.num_movable(), movable, "{file} {base} -> {tip}");
        assert_eq!(c.movable().count(), movable, "{file} {base} -> {tip}");
        assert_eq!(c.joints.len(), joints, "{file} {base} -> {tip}");
        // Base-to-tip order: the links connect.
        assert_eq!(c.joints[0].parent, base, "{file}");
        assert_eq!(c.joints[joints - 1].child, tip, "{file}");
        for w in c.joints.windows(2) {
            assert_eq!(w[0].child, w[1].parent, "{file}");
        }
        for j in &c.joints {
            assert!((Vector3::from(j.axis).norm() - 1.0).abs() < 1e-12, "{file} {}", j.name);
            if let Some((lo, hi)) = j.limits {
                assert!(lo < hi && j.is_movable(), "{file} {}", j.name);
            }
        }
        let fk = c.forward_kinematics(&vec![0.1; movable]);
        assert!(fk.translation.vector.iter().all(|v| v.is_finite()), "{file}");
    }
}

#[test]
fn robot_names_and_joint_columns() {
    let c = load("ur10_robot.urdf", "base_link", "tool0");
    assert_eq!(c.robot_name, "ur10");
    let names: Vec<&str> = c.movable().map(|j| j.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "shoulder_pan_joint",
            "shoulder_lift_joint",
            "elbow_joint",
            "wrist_1_joint",
            "wrist_2_joint",
            "wrist_3_joint"
        ]
    );
    let j = &c.joints[0];
    assert_eq!(j.kind, UrdfJointKind::Revolute);
    assert_eq!(j.xyz, [0.0, 0.0, 0.1273]);
    assert_eq!(j.axis, [0.0, 0.0, 1.0]);
    // The file writes 2 pi to 12 digits: "6.28318530718".
    let (lo, hi) = j.limits.unwrap();
    assert_eq!((lo, hi), (-hi, "6.28318530718".parse().unwrap()));
    assert_eq!(c.joints[6].kind, UrdfJointKind::Fixed);
    assert_eq!(c.joints[6].limits, None);
}

#[test]
fn panda_mimic_fingers_outside_the_chain_are_ignored() {
    let c = load("panda.urdf", "panda_link0", "panda_link8");
    assert_eq!(c.robot_name, "panda");
    let names: Vec<String> = c.movable().map(|j| j.name.clone()).collect();
    let expected: Vec<String> = (1..=7).map(|i| format!("panda_joint{i}")).collect();
    assert_eq!(names, expected);
    assert_eq!(c.joints[7].name, "panda_joint8");
    assert_eq!(c.joints[7].kind, UrdfJointKind::Fixed);
    // The left finger is the mimicked one: allowed, and prismatic.
    let c = load("panda.urdf", "panda_link0", "panda_leftfinger");
    let finger = c.joints.last().unwrap();
    assert_eq!(finger.kind, UrdfJointKind::Prismatic);
    assert_eq!(finger.limits, Some((0.0, 0.04)));
}

#[test]
fn tiago_hey5_torso_is_prismatic_and_arm_revolute() {
    let c = load("tiago_hey5.urdf", "base_link", "wrist_ft_tool_link");
    let movable: Vec<(&str, UrdfJointKind)> = c.movable().map(|j| (j.name.as_str(), j.kind)).collect();
    let mut expected = vec![("torso_lift_joint".to_string(), UrdfJointKind::Prismatic)];
    expected.extend((1..=7).map(|i| (format!("arm_{i}_joint"), UrdfJointKind::Revolute)));
    let expected: Vec<(&str, UrdfJointKind)> = expected.iter().map(|(n, k)| (n.as_str(), *k)).collect();
    assert_eq!(movable, expected);
    // Prismatic motion: moving the torso lifts the whole arm along the torso axis.
    let torso = &c.joints[1];
    assert_eq!(torso.name, "torso_lift_joint");
    let mut q = vec![0.0; 8];
    let t0 = c.forward_kinematics(&q);
    q[0] = 0.2;
    let t1 = c.forward_kinematics(&q);
    let lift = t1.translation.vector - t0.translation.vector;
    assert!((lift - Vector3::new(0.0, 0.0, 0.2)).norm() < 1e-12, "{lift}");
    assert!(t0.rotation.angle_to(&t1.rotation) < 1e-12);
}

#[test]
fn continuous_joints_are_revolute_without_limits() {
    let c = load("kinova.urdf", "base", "j2s6s200_end_effector");
    let j1 = c.movable().next().unwrap();
    assert_eq!(j1.name, "j2s6s200_joint_1");
    assert_eq!(j1.kind, UrdfJointKind::Revolute);
    assert_eq!(j1.limits, None);
    let j2 = c.movable().nth(1).unwrap();
    assert!(j2.limits.is_some());
}

#[test]
fn mimic_inside_the_chain_is_an_error() {
    for (file, base, tip, joint) in [
        (
            "talos_full_v2.urdf",
            "base_link",
            "gripper_left_fingertip_1_link",
            "gripper_left_inner_double_joint",
        ),
        (
            "tiago_pro.urdf",
            "base_link",
            "gripper_left_fingertip_left_link",
            "gripper_left_inner_finger_left_joint",
        ),
        ("panda.urdf", "panda_link0", "panda_rightfinger", "panda_finger_joint2"),
    ] {
        let msg = error_text(load_chain(&model(file), base, tip));
        assert!(msg.contains(file), "{msg}");
        assert!(msg.contains(&format!("joint `{joint}`")), "{msg}");
        assert!(msg.contains("mimic"), "{msg}");
        assert!(msg.contains("line "), "{msg}");
    }
    // On a fixed joint, <mimic> means nothing and is ignored.
    let c = load("talos_left_arm.urdf", "arm_left_1_link", "gripper_left_fingertip_1_link");
    assert_eq!(c.joints[9].name, "gripper_left_inner_double_joint");
    assert_eq!(c.joints[9].kind, UrdfJointKind::Fixed);
}

// ---------------------------------------------------------------------------------------
// UR10 against its standard-DH table.

/// Standard DH: T_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i), written out independently of
/// the URDF code.
fn ur10_dh(q: &[f64]) -> Isometry3<f64> {
    let d = [0.1273, 0.0, 0.0, 0.163941, 0.1157, 0.0922];
    let a = [0.0, -0.612, -0.5723, 0.0, 0.0, 0.0];
    let alpha = [FRAC_PI_2, 0.0, 0.0, FRAC_PI_2, -FRAC_PI_2, 0.0];
    let mut t = Isometry3::identity();
    for i in 0..6 {
        t *= Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), q[i]))
            * Isometry3::translation(a[i], 0.0, d[i])
            * Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), alpha[i]),
            );
    }
    t
}

#[test]
fn ur10_matches_standard_dh() {
    let c = load("ur10_robot.urdf", "base_link", "tool0");
    let rz_pi = Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), PI));
    let mut rng = Lcg(10);
    let (mut max_p, mut max_r) = (0.0f64, 0.0f64);
    let mut configs = vec![vec![0.0; 6]];
    configs.extend((0..200).map(|_| rng.vec(6, PI)));
    for q in &configs {
        let (dp, dr) = pose_diff(&c.forward_kinematics(q), &(rz_pi * ur10_dh(q)));
        max_p = max_p.max(dp);
        max_r = max_r.max(dr);
    }
    // The URDF writes pi/2 as 1.57079632679 (5e-12 short); everything else is exact.
    assert!(max_p < 1e-10 && max_r < 1e-10, "max {max_p} m, {max_r} rad");
    // Without the base rotation they disagree (the check has teeth).
    let q = &configs[1];
    let (dp, _) = pose_diff(&c.forward_kinematics(q), &ur10_dh(q));
    assert!(dp > 0.1, "{dp}");
    eprintln!(
        "UR10 URDF vs Rz(pi) * DH over {} configurations: max {max_p:e} m, {max_r:e} rad",
        configs.len()
    );
}

// ---------------------------------------------------------------------------------------
// write_calibrated.

/// `text` with the `<origin .../>` tag of each top-level joint in `joints` removed (the tag
/// is found textually: first `<origin` after `<joint name="J"`, up to the next `/>`).
fn without_origins(text: &str, joints: &[&str]) -> String {
    let mut text = text.to_string();
    for j in joints {
        let at = text
            .find(&format!("<joint name=\"{j}\" type="))
            .unwrap_or_else(|| panic!("joint {j}"));
        let o = at + text[at..].find("<origin").unwrap();
        let end = o + text[o..].find("/>").unwrap() + 2;
        assert!(!text[at..o].contains("</joint>"), "origin of {j} not in its joint");
        text.replace_range(o..end, "");
    }
    text
}

#[test]
fn write_calibrated_round_trip() {
    let path = model("tiago_hey5.urdf");
    let src = std::fs::read_to_string(&path).unwrap();
    let (base, tip) = ("base_link", "wrist_ft_tool_link");
    let chain = parse_chain(&src, &path, base, tip).unwrap();

    let mut expected = chain.clone();
    let changes = [
        ("arm_3_joint", [0.0012, -0.0007, 0.3001], [0.001, -0.002, 0.0031]),
        ("torso_lift_joint", [-0.062, 0.0004, 0.8], [1e-4, -3e-4, 1.0 / 3.0]),
    ];
    let mut new_origins = Vec::new();
    for (name, xyz, rpy) in changes {
        let j = expected.joints.iter_mut().find(|j| j.name == name).unwrap();
        assert_ne!((j.xyz, j.rpy), (xyz, rpy));
        j.xyz = xyz;
        j.rpy = rpy;
        new_origins.push((name.to_string(), xyz, rpy));
    }
    let out = write_calibrated(&src, &path, &new_origins).unwrap();
    let again = parse_chain(&out, &path, base, tip).unwrap();
    assert_eq!(again, expected);

    // FK follows the new origins, and differs from the original one.
    let mut rng = Lcg(3);
    for _ in 0..20 {
        let q = rng.vec(8, 1.0);
        let (dp, dr) = pose_diff(&again.forward_kinematics(&q), &expected.forward_kinematics(&q));
        assert!(dp < 1e-14 && dr < 1e-14);
        let (dp, _) = pose_diff(&again.forward_kinematics(&q), &chain.forward_kinematics(&q));
        assert!(dp > 1e-4);
    }

    // Every byte outside the two origin tags is unchanged (the <joint name="arm_3_joint">
    // inside the arm transmission included).
    let names = ["arm_3_joint", "torso_lift_joint"];
    assert_eq!(without_origins(&out, &names), without_origins(&src, &names));
    assert!(out.contains("<origin xyz=\"-0.062 0.0004 0.8\" rpy=\"0.0001 -0.0003 0.3333333333333333\"/>"));
    assert_eq!(src.matches("arm_3_joint").count(), out.matches("arm_3_joint").count());
}

#[test]
fn identity_rewrite_keeps_every_chain() {
    for &(file, base, tip, _, _) in MODELS {
        let path = model(file);
        let src = std::fs::read_to_string(&path).unwrap();
        let chain = parse_chain(&src, &path, base, tip).unwrap();
        let same: Vec<_> = chain.joints.iter().map(|j| (j.name.clone(), j.xyz, j.rpy)).collect();
        let out = write_calibrated(&src, &path, &same).unwrap();
        assert_eq!(parse_chain(&out, &path, base, tip).unwrap(), chain, "{file}");
    }
}

const SMALL: &str = r#"<?xml version="1.0"?>
<!-- a test robot; <joint name="j1"> in a comment is not a joint -->
<robot name="small">
  <link name="a"/>
  <link name="b"/>
  <link name="c"/>
  <joint name="j1" type="revolute">
    <parent link="a"/>
    <child link="b"/>
    <axis xyz="0 0 2"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
  <joint name="j2" type="prismatic">
    <origin xyz="0 0 1" rpy="0 0 0"></origin>
    <parent link="b"/>
    <child link="c"/>
    <limit lower="0" upper="0.5" effort="1" velocity="1"/>
  </joint>
</robot>
"#;

#[test]
fn small_robot_defaults_and_inserted_origin() {
    let path = Path::new("small.urdf");
    let c = parse_chain(SMALL, path, "a", "c").unwrap();
    assert_eq!(c.joints[0].xyz, [0.0; 3]);
    assert_eq!(c.joints[0].rpy, [0.0; 3]);
    assert_eq!(c.joints[0].axis, [0.0, 0.0, 1.0]);
    // Missing <axis> is (1, 0, 0).
    assert_eq!(c.joints[1].axis, [1.0, 0.0, 0.0]);
    assert_eq!(c.joints[1].kind, UrdfJointKind::Prismatic);
    let t = c.forward_kinematics(&[FRAC_PI_2, 0.25]);
    assert!((t.translation.vector - Vector3::new(0.0, 0.25, 1.0)).norm() < 1e-15);

    let out = write_calibrated(
        SMALL,
        path,
        &[
            ("j1".into(), [0.5, 0.0, -0.0], [0.0, 0.1, 0.0]),
            ("j2".into(), [0.0, 0.0, 2.0], [0.0; 3]),
        ],
    )
    .unwrap();
    let expected = SMALL
        .replace(
            "<joint name=\"j1\" type=\"revolute\">\n",
            "<joint name=\"j1\" type=\"revolute\">\n    <origin xyz=\"0.5 0 0\" rpy=\"0 0.1 0\"/>\n",
        )
        .replace(
            "<origin xyz=\"0 0 1\" rpy=\"0 0 0\"></origin>",
            "<origin xyz=\"0 0 2\" rpy=\"0 0 0\"/>",
        );
    assert_eq!(out, expected);
    let c2 = parse_chain(&out, path, "a", "c").unwrap();
    assert_eq!(c2.joints[0].xyz, [0.5, 0.0, 0.0]);
    assert_eq!(c2.joints[1].xyz, [0.0, 0.0, 2.0]);
}

// ---------------------------------------------------------------------------------------
// Bad inputs: one clear error each, never a panic.

#[test]
fn bad_files_and_links() {
    let missing = model("no_such_robot.urdf");
    let msg = error_text(load_chain(&missing, "a", "b"));
    assert!(msg.contains("no_such_robot.urdf") && msg.contains("cannot read"), "{msg}");

    let ur10 = model("ur10_robot.urdf");
    let msg = error_text(load_chain(&ur10, "base_link", "tool9"));
    assert!(msg.contains("ur10_robot.urdf") && msg.contains("link `tool9`"), "{msg}");
    let msg = error_text(load_chain(&ur10, "basis", "tool0"));
    assert!(msg.contains("link `basis`") && msg.contains("base link"), "{msg}");
    // Tip not below base: reversed, and on another branch.
    let msg = error_text(load_chain(&ur10, "tool0", "base_link"));
    assert!(msg.contains("not below base link `tool0`"), "{msg}");
    let msg = error_text(load_chain(&ur10, "ee_link", "tool0"));
    assert!(msg.contains("link `tool0`") && msg.contains("root link `world`"), "{msg}");
    let msg = error_text(load_chain(&ur10, "tool0", "tool0"));
    assert!(msg.contains("same link"), "{msg}");
}

#[test]
fn bad_xml_and_urdf() {
    let p = Path::new("bad.urdf");
    let cases: Vec<(String, &str)> = vec![
        ("".into(), "no root element"),
        ("not xml at all".into(), "no root element"),
        (SMALL.replace("</joint>\n</robot>", "</robot>"), "line 18"),
        (SMALL.replace("<link name=\"c\"/>", "<link name=\"c\">"), "line "),
        (SMALL.replace("upper=\"1\"", "upper=1"), "not quoted"),
        (SMALL.replace("<parent link=\"b\"/>", ""), "bad.urdf"),
        (SMALL.replace("<link name=\"c\"/>", ""), "joint `j2`"),
        (SMALL.replace("0 0 2", "0 0 0"), "joint `j1`"),
        (SMALL.replace("0 0 2", "0 0 nan"), "joint `j1`"),
        (SMALL.replace("0 0 2", "0 zero 2"), "bad.urdf"),
        (SMALL.replace("xyz=\"0 0 1\"", "xyz=\"0 0 inf\""), "joint `j2`"),
        (SMALL.replace("\"prismatic\"", "\"floating\""), "floating"),
        (SMALL.replace("\"prismatic\"", "\"planar\""), "planar"),
        (SMALL.replace("\"revolute\"", "\"gimbal\""), "bad.urdf"),
        (SMALL.replace("upper=\"0.5\"", "upper=\"-0.5\""), "joint `j2`"),
        (SMALL.replace("<child link=\"c\"/>", "<child link=\"b\"/>"), "child of two joints"),
        (SMALL.replace("name=\"j2\"", "name=\"j1\""), "more than once"),
        (
            SMALL.replace("<child link=\"c\"/>", "<child link=\"c\"/>\n    <mimic joint=\"j1\"/>"),
            "mimics joint `j1`",
        ),
    ];
    for (xml, needle) in &cases {
        let msg = error_text(parse_chain(xml, p, "a", "c"));
        assert!(msg.contains("bad.urdf"), "{msg}");
        assert!(msg.contains(needle), "expected `{needle}` in: {msg}");
    }
    let msg = error_text(parse_chain(&cases[2].0, p, "a", "c"));
    assert!(msg.contains("does not match <joint> of line 13"), "{msg}");
}

#[test]
fn cycles_are_errors() {
    let cyclic = SMALL.replace(
        "</robot>",
        "  <link name=\"d\"/>\n  <joint name=\"back\" type=\"fixed\">\n    <parent link=\"c\"/>\n    <child link=\"a\"/>\n  </joint>\n</robot>",
    );
    let msg = error_text(parse_chain(&cyclic, Path::new("cyclic.urdf"), "d", "c"));
    assert!(msg.contains("cycle"), "{msg}");
}

#[test]
fn joints_outside_the_chain_are_not_checked() {
    let extra = SMALL.replace(
        "</robot>",
        r#"  <link name="d"/>
  <link name="e"/>
  <joint name="free" type="floating">
    <parent link="a"/>
    <child link="d"/>
  </joint>
  <joint name="copy" type="revolute">
    <parent link="b"/>
    <child link="e"/>
    <axis xyz="0 0 0"/>
    <mimic joint="j1"/>
  </joint>
</robot>"#,
    );
    let c = parse_chain(&extra, Path::new("extra.urdf"), "a", "c").unwrap();
    assert_eq!(c.num_movable(), 2);
    let msg = error_text(parse_chain(&extra, Path::new("extra.urdf"), "a", "d"));
    assert!(msg.contains("joint `free`") && msg.contains("floating"), "{msg}");
    let msg = error_text(parse_chain(&extra, Path::new("extra.urdf"), "b", "e"));
    assert!(msg.contains("joint `copy`") && msg.contains("mimics joint `j1`"), "{msg}");
}

#[test]
fn quaternion_origins_are_rewritten_as_rpy() {
    let v11 = SMALL
        .replace("<robot name=\"small\">", "<robot name=\"small\" version=\"1.1\">")
        .replace(
            "<origin xyz=\"0 0 1\" rpy=\"0 0 0\"></origin>",
            "<origin xyz=\"0 0 1\" quat_xyzw=\"0 0 0.7071067811865476 0.7071067811865476\"/>",
        );
    let p = Path::new("v11.urdf");
    let c = parse_chain(&v11, p, "a", "c").unwrap();
    assert!((c.joints[1].rpy[2] - FRAC_PI_2).abs() < 1e-12, "{:?}", c.joints[1].rpy);
    let out = write_calibrated(&v11, p, &[("j2".into(), [0.0, 0.0, 1.0], [0.0, 0.0, 0.5])]).unwrap();
    assert!(!out.contains("quat_xyzw"));
    assert_eq!(parse_chain(&out, p, "a", "c").unwrap().joints[1].rpy, [0.0, 0.0, 0.5]);
}

#[test]
fn bad_rewrites() {
    let p = Path::new("small.urdf");
    let msg = error_text(write_calibrated(SMALL, p, &[("j9".into(), [0.0; 3], [0.0; 3])]));
    assert!(msg.contains("joint `j9`") && msg.contains("small.urdf"), "{msg}");
    let msg = error_text(write_calibrated(SMALL, p, &[("j1".into(), [f64::NAN, 0.0, 0.0], [0.0; 3])]));
    assert!(msg.contains("joint `j1`") && msg.contains("not finite"), "{msg}");
    let twice = [("j1".to_string(), [0.0; 3], [0.0; 3]), ("j1".to_string(), [1.0; 3], [0.0; 3])];
    assert!(error_text(write_calibrated(SMALL, p, &twice)).contains("more than one"));
    let two_origins = SMALL.replace("<parent link=\"b\"/>", "<parent link=\"b\"/>\n    <origin xyz=\"1 0 0\"/>");
    let msg = error_text(write_calibrated(&two_origins, p, &[("j2".into(), [0.0; 3], [0.0; 3])]));
    assert!(msg.contains("2 <origin> elements") && msg.contains("line 13"), "{msg}");
    let msg = error_text(write_calibrated("<robot>", p, &[]));
    assert!(msg.contains("small.urdf") && msg.contains("never closed"), "{msg}");
    // Joint references outside <robot>'s own children are not joints.
    let msg = error_text(write_calibrated(
        &SMALL.replace("</robot>", "<transmission name=\"t\"><joint name=\"jt\"/></transmission>\n</robot>"),
        p,
        &[("jt".into(), [0.0; 3], [0.0; 3])],
    ));
    assert!(msg.contains("no joint `jt`"), "{msg}");
}

// ---------------------------------------------------------------------------------------
// rpy_from_rotation.

fn rot(rpy: [f64; 3]) -> Rotation3<f64> {
    rotation_from_rpy(rpy).to_rotation_matrix()
}

/// Angle of R1^T R2, robust for tiny angles.
fn rot_diff(a: &Rotation3<f64>, b: &Rotation3<f64>) -> f64 {
    (a.matrix() - b.matrix()).norm()
}

#[test]
fn rpy_convention_is_urdf() {
    let [r, p, y] = [0.3, -0.4, 1.2];
    let expected = Rotation3::from_axis_angle(&Vector3::z_axis(), y)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), p)
        * Rotation3::from_axis_angle(&Vector3::x_axis(), r);
    assert!(rot_diff(&rot([r, p, y]), &expected) < 1e-15);
    let got = rpy_from_rotation(&expected);
    for (g, e) in got.iter().zip([r, p, y]) {
        assert!((g - e).abs() < 1e-14, "{got:?}");
    }
    assert_eq!(rpy_from_rotation(&Rotation3::identity()), [0.0; 3]);
}

#[test]
fn rpy_at_and_near_gimbal_lock() {
    for p0 in [FRAC_PI_2, -FRAC_PI_2] {
        for eps in [0.0, 1e-15, 1e-12, 1e-9, 1e-7, 1e-5, 1e-3] {
            for sign in [1.0, -1.0] {
                for (r, y) in [(0.0, 0.0), (0.7, -2.0), (-3.0, 3.0), (PI, -PI), (1e-9, 2.5)] {
                    let pitch = p0 - sign * p0.signum() * eps;
                    let r0 = rot([r, pitch, y]);
                    let rpy = rpy_from_rotation(&r0);
                    assert!(rpy[1].abs() <= FRAC_PI_2, "{rpy:?}");
                    assert!(
                        rot_diff(&rot(rpy), &r0) < 1e-14,
                        "pitch {pitch} r {r} y {y}: {rpy:?} off by {}",
                        rot_diff(&rot(rpy), &r0)
                    );
                    if eps >= 1e-5 {
                        // Away from the lock the pitch itself comes back (folded into
                        // [-pi/2, pi/2] when it was beyond).
                        let folded = if pitch.abs() > FRAC_PI_2 {
                            pitch.signum() * PI - pitch
                        } else {
                            pitch
                        };
                        assert!((rpy[1] - folded).abs() < 1e-10, "{rpy:?} {pitch}");
                    }
                }
            }
        }
    }
}

fn wrap(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if (w + PI).abs() < 1e-12 {
        PI
    } else {
        w
    }
}

proptest! {
    #[test]
    fn rpy_round_trip(r in -PI..PI, p in -FRAC_PI_2..FRAC_PI_2, y in -PI..PI) {
        let r0 = rot([r, p, y]);
        let rpy = rpy_from_rotation(&r0);
        prop_assert!(rot_diff(&rot(rpy), &r0) < 1e-14);
        if FRAC_PI_2 - p.abs() > 1e-4 {
            prop_assert!((wrap(rpy[0] - r)).abs() < 1e-10);
            prop_assert!((rpy[1] - p).abs() < 1e-10);
            prop_assert!((wrap(rpy[2] - y)).abs() < 1e-10);
        }
    }

    #[test]
    fn rpy_of_any_rotation(w in -1.0..1.0f64, x in -1.0..1.0f64, y in -1.0..1.0f64, z in -1.0..1.0f64) {
        let q = nalgebra::Quaternion::new(w, x, y, z);
        prop_assume!(q.norm() > 1e-3);
        let r0 = UnitQuaternion::from_quaternion(q).to_rotation_matrix();
        let rpy = rpy_from_rotation(&r0);
        prop_assert!(rot_diff(&rot(rpy), &r0) < 1e-14);
        prop_assert!(rpy.iter().all(|a| a.abs() <= PI));
    }

    #[test]
    fn rpy_near_lock_any_roll_yaw(r in -PI..PI, y in -PI..PI, e in -1e-6..1e-6f64, s in prop::bool::ANY) {
        let p = if s { FRAC_PI_2 } else { -FRAC_PI_2 } - e.abs() * if s { 1.0 } else { -1.0 };
        let r0 = rot([r, p, y]);
        let rpy = rpy_from_rotation(&r0);
        prop_assert!(rot_diff(&rot(rpy), &r0) < 1e-14);
    }
}
