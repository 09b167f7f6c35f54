//! The calibration index (Hollerbach & Wampler, seed 000, sections 3-4) of every worked
//! example of the seed's sections 4.1-4.3, and the errors of bad mechanism files.
//!
//! Each example's file in `tests/data/mechanisms/` quotes the paper and explains its links and
//! joints; the comment above each test quotes the numbers the paper states.

use std::path::{Path, PathBuf};

use loopcal_core::io::mechanism as mechanism_file;
use loopcal_core::mechanism::{CalibrationIndex, Joint, JointType, Mechanism, Space};
use loopcal_core::Error;

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/mechanisms").join(name)
}

fn index_of(name: &str) -> CalibrationIndex {
    let path = data(name);
    match mechanism_file::load(&path) {
        Ok(m) => m.index(),
        Err(e) => panic!("{}: {e}", path.display()),
    }
}

/// Asserts L, J, M, S and C of a mechanism file, and C = S - M.
#[track_caller]
fn check(name: &str, links: usize, joints: usize, m: i64, s: usize, c: i64) {
    let ix = index_of(name);
    let got = (ix.links, ix.joints, ix.mobility, ix.sensors, ix.calibration_index);
    assert_eq!(got, (links, joints, m, s, c), "{name}: (L, J, M, S, C)\n{}", ix.describe());
    assert_eq!(ix.calibration_index, ix.sensors as i64 - ix.mobility);
    assert_eq!(ix.mobility, (ix.lambda * (ix.links - 1)) as i64 - ix.constraints as i64);
}

// ---------------------------------------------------------------------------------------
// Section 4.1.1, serial-link manipulators: a sensed 6R arm closed by one end-point joint
// (S_J, D_J), for which eq. 7 gives C = S_J + D_J.

#[test]
fn full_pose_measurement() {
    // "C=6: D = 0 and S = 6 corresponds to full pose measurement" -> C = 6.
    check("serial_full_pose.toml", 7, 7, 6, 12, 6);
}

#[test]
fn rigid_attachment() {
    // "D = 6 and S = 0 corresponds to rigid endpoint attachment" -> C = 6.
    check("serial_rigid_attachment.toml", 7, 7, 0, 6, 6);
}

#[test]
fn pose5_measurement() {
    // "C=5: D = 0 and S = 5 corresponds to 5-DOF pose measurement" -> C = 5.
    check("serial_pose5.toml", 7, 7, 6, 11, 5);
}

#[test]
fn passive_hinge() {
    // "D = 5 and S = 0 corresponds to 5-DOF endpoint constraints, such as manipulation of an
    // unsensed passive hinge joint" -> C = 5.
    check("serial_passive_hinge.toml", 7, 7, 1, 6, 5);
}

#[test]
fn line_with_orientation_constraint() {
    // "C=4: ... S = 0 and D = 4 ... Motion along a line with orientation constraint leaves 4
    // equations per pose ... placing a round peg into a round hole" -> C = 4.
    check("serial_line_with_orientation.toml", 7, 7, 2, 6, 4);
}

#[test]
fn point_measurement() {
    // "C=3: D = 0 and S = 3 corresponds to 3-DOF pose measurement" -> C = 3.
    check("serial_point_measurement.toml", 7, 7, 6, 9, 3);
}

#[test]
fn fixed_point_contact() {
    // "D = 3 and S = 0 corresponds to 3-DOF endpoint constraints, such as fixed point
    // contact" -> C = 3.
    check("serial_fixed_point.toml", 7, 7, 3, 6, 3);
}

#[test]
fn theodolite() {
    // "C=2: D = 0 and S = 2 corresponds to 2-DOF pose measurements, such as is provided by a
    // single theodolite" -> C = 2.
    check("serial_theodolite.toml", 7, 7, 6, 8, 2);
}

#[test]
fn line_constraint() {
    // "D = 2 and S = 0 corresponds to 2-DOF endpoint constraints. Motion along a line
    // provides two constraints" -> C = 2.
    check("serial_line_constraint.toml", 7, 7, 4, 6, 2);
}

#[test]
fn lvdt_wire_potentiometer() {
    // "C=1: D = 0 and S = 1 corresponds to measurement of just 1-DOF pose, provided by a
    // linear transducer such as an LVDT or wire potentiometer" -> C = 1.
    check("serial_lvdt.toml", 7, 7, 6, 7, 1);
}

#[test]
fn plane_constraint() {
    // "D = 1 and S = 0 corresponds to plane constraint" -> C = 1.
    check("serial_plane_constraint.toml", 7, 7, 5, 6, 1);
}

// ---------------------------------------------------------------------------------------
// Section 4.1.2, parallel-link manipulators.

#[test]
fn stewart_platform_with_instrumented_leg() {
    // "the 6-legged Stewart platform (M = 6) ... all angles on one of the legs were measured
    // (S = 11). Hence C = 5".
    check("stewart_instrumented_leg.toml", 14, 18, 6, 11, 5);
}

#[test]
fn stewart_platform_without_instrumented_leg() {
    // "For a regular Stewart platform without the instrumented leg, S = 6 and hence C = 0."
    check("stewart_plain.toml", 14, 18, 6, 6, 0);
}

#[test]
fn stewart_platform_with_full_pose_measurement() {
    // "with full pose measurement S = 12 and C = 6 (Masory et al., 1993)".
    check("stewart_full_pose.toml", 14, 19, 6, 12, 6);
}

#[test]
fn redundant_parallel_shoulder() {
    // "a spherical shoulder joint ... driven redundantly by four prismatic legs ... M = 3 and
    // S = 4, so that C = 1."
    check("shoulder_redundant.toml", 10, 13, 3, 4, 1);
}

#[test]
fn parallel_shoulder_without_extra_leg() {
    // "without the extra leg and the sensing it provides, one would have C = 0."
    check("shoulder_three_legs.toml", 8, 10, 3, 3, 0);
}

#[test]
fn hand_controller_three_rotary_legs() {
    // "a platform driven by three rotary legs. In each arm, there is an unsensed spherical
    // wrist and sensed upper arm joints (S = 9). Given that M = 6, therefore C = 3."
    check("hand_controller.toml", 11, 12, 6, 9, 3);
}

#[test]
fn extensible_ball_bar() {
    // "a ball bar with linear extension measured by an LVDT ... Here S = 1 and D = 0, and so
    // C = 1."
    check("ballbar_extensible.toml", 9, 9, 6, 7, 1);
}

#[test]
fn fixed_ball_bar() {
    // "a ball bar with fixed length ... here S = 0 and D = 1, and so C = 1."
    check("ballbar_fixed.toml", 8, 8, 5, 6, 1);
}

#[test]
fn measured_and_constrained_ball_bars_are_equivalent() {
    // "This method is equivalent to the use of the measured extendable ball bar ... in terms
    // of yielding one equation per pose".
    assert_eq!(
        index_of("ballbar_fixed.toml").calibration_index,
        index_of("ballbar_extensible.toml").calibration_index
    );
}

// ---------------------------------------------------------------------------------------
// Section 4.2, laser limbs.

#[test]
fn four_beam_laser_tracker() {
    // "The mobility M = 3 while S = 4, hence C = S - M = 1."
    check("laser_tracker_4beam.toml", 9, 11, 3, 4, 1);
}

#[test]
fn three_beam_laser_tracker() {
    // "If only 3 trackers were used, then again M = 3 but S = 3 and C = 0".
    check("laser_tracker_3beam.toml", 7, 8, 3, 3, 0);
}

#[test]
fn laser_tracker_with_sensed_pan_tilt() {
    // "S = 3: Sometimes the pan-tilt mirror angles are sensed, as well as the linear
    // displacement" -> a 3D point measurement, C = S_J + D_J = 3 (eq. 7).
    check("laser_pan_tilt.toml", 9, 9, 6, 9, 3);
}

#[test]
fn laser_tracker_with_steered_mirror() {
    // "S = 5: Additionally, a measured steerable pan-tilt mirror on the end effector" ->
    // C = 5 (eq. 7), as for the 5-DOF pose measurement of section 4.1.1.
    check("laser_steered_mirror.toml", 9, 9, 6, 11, 5);
    assert_eq!(index_of("serial_pose5.toml").calibration_index, 5);
}

#[test]
fn laser_tracker_with_retroreflector() {
    // "S = 1: If a retroreflector is employed and pan-tilt measurements are not provided,
    // then only linear displacement is sensed." -> C = 1 (eq. 7).
    check("laser_retroreflector.toml", 9, 9, 6, 7, 1);
}

#[test]
fn laser_line_tracking() {
    // Newman and Osborn: "D = 2 ... Since length along the line is not measured, then S = 0
    // yielding C = 2."
    check("laser_line_tracking.toml", 7, 7, 4, 6, 2);
}

// ---------------------------------------------------------------------------------------
// Section 4.3, light limbs.

#[test]
fn camera_on_the_hand() {
    // "A single loop is formed with S = 2 and D = 0; hence C = 2."
    check("camera_on_hand.toml", 9, 9, 6, 8, 2);
}

#[test]
fn stereo_cameras_on_tripods() {
    // "For this system, it turns out that M = 8 and S = 12; hence C = 4".
    check("stereo_tripods.toml", 13, 14, 8, 12, 4);
}

#[test]
fn every_example_file_is_tested_and_has_a_header() {
    let dir = data("");
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".toml"))
        .collect();
    names.sort();
    assert_eq!(names.len(), 27, "{names:?}");
    let this = include_str!("index.rs");
    for name in names {
        let text = std::fs::read_to_string(dir.join(&name)).unwrap();
        assert!(text.starts_with("# Seed 000") && text.contains("Paper:"), "{name} lacks its header");
        assert!(this.contains(&format!("\"{name}\"")), "{name} is not tested");
    }
}

// ---------------------------------------------------------------------------------------
// Eq. 7 and the other spaces.

/// A serial arm of `n` sensed revolute joints closed to ground by one joint, as TOML.
fn serial_closed_by(n: usize, end: &str, sensed: usize) -> String {
    let mut t = format!("[mechanism]\nspace = \"spatial\"\nlinks = {}\n", n + 1);
    for i in 0..n {
        t += &format!(
            "[[mechanism.joints]]\ntype = \"revolute\"\nbetween = [{i}, {}]\nsensed = 1\n",
            i + 1
        );
    }
    t += &format!("[[mechanism.joints]]\n{end}\nbetween = [{n}, 0]\nsensed = {sensed}\n");
    t
}

#[test]
fn single_loop_calibration_index_is_sensors_plus_constraints_of_the_end_joint() {
    // Eq. 7: a loop of sensed lower pairs (S_i = 1, D_i = 5) closed by (S_J, D_J) has
    // C = S_J + D_J, whatever the number of arm joints.
    for n in 1..=8 {
        for t in JointType::ALL {
            let f = t.freedom(Space::Spatial).unwrap();
            for s in 0..=f {
                let text = serial_closed_by(n, &format!("type = \"{t}\""), s);
                let ix = mechanism_file::parse(&text, Path::new("eq7.toml")).unwrap().index();
                assert_eq!(ix.calibration_index, (s + 6 - f) as i64, "{n} joints, {t}");
                assert_eq!(ix.loops, 1);
            }
        }
    }
}

#[test]
fn freedom_may_replace_type() {
    let a = mechanism_file::parse(&serial_closed_by(6, "type = \"point-plane\"", 0), Path::new("a.toml")).unwrap();
    let b = mechanism_file::parse(&serial_closed_by(6, "freedom = 5", 0), Path::new("b.toml")).unwrap();
    assert_eq!(a.index(), b.index());
}

/// A mechanism file's text: its `space`, `links` and joints (type, the two links it joins,
/// how many of its freedoms are sensed; 0 leaves `sensed` out).
fn mechanism_text(space: &str, links: usize, joints: &[(&str, [usize; 2], usize)]) -> String {
    let mut t = format!("[mechanism]\nspace = \"{space}\"\nlinks = {links}\n");
    for (kind, [a, b], sensed) in joints {
        t += &format!("[[mechanism.joints]]\ntype = \"{kind}\"\nbetween = [{a}, {b}]\n");
        if *sensed > 0 {
            t += &format!("sensed = {sensed}\n");
        }
    }
    t
}

#[test]
fn planar_four_bar() {
    // A planar four-bar (lambda = 3): M = 3 (4 - 1) - 4 * 2 = 1.
    let text = mechanism_text(
        "planar",
        4,
        &[
            ("revolute", [0, 1], 1),
            ("revolute", [1, 2], 0),
            ("revolute", [2, 3], 1),
            ("revolute", [3, 0], 0),
        ],
    );
    let ix = mechanism_file::parse(&text, Path::new("fourbar.toml")).unwrap().index();
    assert_eq!((ix.lambda, ix.mobility, ix.sensors, ix.calibration_index), (3, 1, 2, 1));
    // The same linkage as a spherical four-bar has the same counts.
    let sph = mechanism_file::parse(&text.replace("planar", "spherical"), Path::new("fourbar.toml"))
        .unwrap()
        .index();
    assert_eq!((sph.mobility, sph.calibration_index), (1, 1));
}

#[test]
fn planar_joint_freedoms() {
    // Planar 2R arm whose end point slides in a slot (pin in slot = point-line, f = 2):
    // M = 3 * 2 - (2 + 2 + 1) = 1, S = 2, C = 1.
    let text = mechanism_text(
        "planar",
        3,
        &[("revolute", [0, 1], 1), ("revolute", [1, 2], 1), ("point-line", [2, 0], 0)],
    );
    let ix = mechanism_file::parse(&text, Path::new("slot.toml")).unwrap().index();
    assert_eq!((ix.mobility, ix.sensors, ix.calibration_index), (1, 2, 1));
    assert_eq!(JointType::Free.freedom(Space::Planar), Some(3));
    assert_eq!(JointType::Spherical.freedom(Space::Planar), None);
    assert_eq!(JointType::Prismatic.freedom(Space::Spherical), None);
    assert_eq!(JointType::Universal.freedom(Space::Spherical), Some(2));
    for t in JointType::ALL {
        for space in Space::ALL {
            if let Some(f) = t.freedom(space) {
                assert!(f <= space.lambda(), "{t} in {space}");
            }
        }
    }
}

// ---------------------------------------------------------------------------------------
// Poses, text and JSON.

#[test]
fn min_poses_is_the_ceiling_of_parameters_over_c() {
    let stewart = index_of("stewart_instrumented_leg.toml"); // C = 5
    assert_eq!(stewart.min_poses(0), Some(0));
    assert_eq!(stewart.min_poses(1), Some(1));
    assert_eq!(stewart.min_poses(5), Some(1));
    assert_eq!(stewart.min_poses(6), Some(2));
    assert_eq!(stewart.min_poses(42), Some(9));
    assert_eq!(index_of("stewart_plain.toml").min_poses(42), None); // C = 0
    let negative = Mechanism::new(Space::Spatial, 2, vec![Joint::new(JointType::Free, [0, 1], 0)])
        .unwrap()
        .index();
    assert_eq!(negative.calibration_index, -6);
    assert_eq!(negative.min_poses(10), None);
}

#[test]
fn parameters_in_the_file_give_min_poses() {
    let text = serial_closed_by(6, "type = \"free\"", 6).replace("links = 7", "links = 7\nparameters = 42\nname = \"arm\"");
    let m = mechanism_file::parse(&text, Path::new("p.toml")).unwrap();
    assert_eq!(m.parameters(), Some(42));
    assert_eq!(m.name(), Some("arm"));
    let ix = m.index();
    assert_eq!(ix.min_poses, Some(7));
    assert!(ix.describe().contains("42 parameters need at least P = ceil(42 / 6) = 7 poses"));
}

#[test]
fn describe_shows_the_sums() {
    let text = index_of("serial_full_pose.toml").describe();
    assert!(
        text.contains("M = lambda (L - 1) - sum D_i = 6 (7 - 1) - (5+5+5+5+5+5+0) = 36 - 30 = 6"),
        "{text}"
    );
    assert!(text.contains("S = sum S_i = 1+1+1+1+1+1+6 = 12"), "{text}");
    assert!(text.contains("C = S - M = 12 - 6 = 6"), "{text}");
    assert!(text.contains("each pose gives 6 equations"), "{text}");
    assert!(
        text.starts_with("6R arm, full pose measurement\nspatial mechanism, lambda = 6: L = 7 links, J = 7 joints, 1 independent loop\n"),
        "{text}"
    );
    let zero = index_of("stewart_plain.toml").describe();
    assert!(zero.contains("C = S - M = 6 - 6 = 0"), "{zero}");
    assert!(zero.contains("C = 0"), "{zero}");
}

#[test]
fn json_has_the_contract_fields() {
    let ix = index_of("stereo_tripods.toml");
    let json = serde_json::to_value(&ix).unwrap();
    assert_eq!(json["links"], 13);
    assert_eq!(json["joints"], 14);
    assert_eq!(json["mobility"], 8);
    assert_eq!(json["sensors"], 12);
    assert_eq!(json["calibration_index"], 4);
    assert_eq!(json["lambda"], 6);
    assert_eq!(json["constraints"], 64);
    assert_eq!(json["space"], "spatial");
    assert_eq!(json["loops"], 2);
}

#[test]
fn mechanism_new_checks_like_parse() {
    let m = Mechanism::new(
        Space::Spatial,
        3,
        vec![
            Joint::new(JointType::Revolute, [0, 1], 1).named("a"),
            Joint::with_freedom(2, [1, 2], 2),
        ],
    )
    .unwrap();
    assert_eq!(m.freedom(1), 2);
    assert_eq!(m.joints()[0].name.as_deref(), Some("a"));
    let err = Mechanism::new(
        Space::Spatial,
        3,
        vec![
            Joint::new(JointType::Revolute, [0, 1], 2),
            Joint::new(JointType::Revolute, [1, 2], 0),
        ],
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("mechanism.joints[0].sensed"), "{err}");
}

// ---------------------------------------------------------------------------------------
// Bad input: each error names the file, the line and the field.

const GOOD: &str = r#"[mechanism]
space = "spatial"
links = 3

[[mechanism.joints]]
type = "revolute"
between = [0, 1]
sensed = 1

[[mechanism.joints]]
type = "revolute"
between = [1, 2]
sensed = 1
"#;

/// Parses `text` as `bad.toml`; returns the message, checking it is an input error naming
/// the file and, when given, the line and field.
#[track_caller]
fn bad(text: &str, line: Option<usize>, field: Option<&str>) -> String {
    let err = match mechanism_file::parse(text, Path::new("bad.toml")) {
        Ok(m) => panic!("accepted: {m:?}"),
        Err(e) => e,
    };
    let Error::Input { location, .. } = &err else {
        panic!("not an input error: {err}")
    };
    assert_eq!(location.file.as_deref(), Some(Path::new("bad.toml")));
    assert_eq!(location.line, line, "{err}");
    assert_eq!(location.field.as_deref(), field, "{err}");
    let msg = err.to_string();
    assert!(msg.starts_with("bad.toml"), "{msg}");
    msg
}

#[test]
fn good_text_is_accepted() {
    let ix = mechanism_file::parse(GOOD, Path::new("good.toml")).unwrap().index();
    assert_eq!((ix.mobility, ix.sensors, ix.calibration_index), (2, 2, 0));
}

#[test]
fn toml_syntax_error_names_its_line() {
    let msg = bad(
        &GOOD
            .replacen("type = \"revolute\"", "type = revolute", 2)
            .replacen("type = revolute", "type = \"revolute\"", 1),
        Some(11),
        None,
    );
    assert!(msg.contains("invalid TOML (column 8)"), "{msg}");
    // An unclosed array is found where the next key appears.
    bad(&GOOD.replace("between = [1, 2]", "between = [1, 2"), Some(13), None);
    bad(&GOOD.replace("links = 3", "links = "), Some(3), None);
}

#[test]
fn missing_mechanism_table() {
    let msg = bad("[robot]\nlinks = 3\n", None, Some("mechanism"));
    assert!(msg.contains("no [mechanism] table"), "{msg}");
    let msg = bad("mechanism = 3\n", Some(1), Some("mechanism"));
    assert!(msg.contains("expected a [mechanism] table"), "{msg}");
}

#[test]
fn missing_space() {
    let msg = bad(&GOOD.replace("space = \"spatial\"\n", ""), Some(1), Some("mechanism.space"));
    assert!(msg.contains("missing `space`"), "{msg}");
}

#[test]
fn unknown_space() {
    let msg = bad(&GOOD.replace("\"spatial\"", "\"3d\""), Some(2), Some("mechanism.space"));
    assert!(msg.contains("unknown space \"3d\""), "{msg}");
    bad(&GOOD.replace("\"spatial\"", "6"), Some(2), Some("mechanism.space"));
}

#[test]
fn missing_links() {
    let msg = bad(&GOOD.replace("links = 3\n", ""), Some(1), Some("mechanism.links"));
    assert!(msg.contains("missing `links`"), "{msg}");
}

#[test]
fn negative_or_non_integer_links() {
    let msg = bad(&GOOD.replace("links = 3", "links = -3"), Some(3), Some("mechanism.links"));
    assert!(msg.contains("must not be negative"), "{msg}");
    let msg = bad(&GOOD.replace("links = 3", "links = 3.5"), Some(3), Some("mechanism.links"));
    assert!(msg.contains("found a float"), "{msg}");
    let msg = bad("[mechanism]\nspace = \"planar\"\nlinks = 0\n", Some(3), Some("mechanism.links"));
    assert!(msg.contains("at least 1"), "{msg}");
}

#[test]
fn negative_parameters() {
    bad(
        &GOOD.replace("links = 3", "links = 3\nparameters = -1"),
        Some(4),
        Some("mechanism.parameters"),
    );
}

#[test]
fn unknown_joint_type() {
    let msg = bad(
        &GOOD.replacen("\"revolute\"", "\"hinge\"", 1),
        Some(6),
        Some("mechanism.joints[0].type"),
    );
    assert!(msg.contains("unknown joint type \"hinge\""), "{msg}");
    assert!(msg.contains("point-plane"), "{msg}");
}

#[test]
fn type_and_freedom_together_or_neither() {
    let msg = bad(
        &GOOD.replacen("type = \"revolute\"", "type = \"revolute\"\nfreedom = 1", 1),
        Some(7),
        Some("mechanism.joints[0].freedom"),
    );
    assert!(msg.contains("both `type`"), "{msg}");
    let msg = bad(&GOOD.replacen("type = \"revolute\"\n", "", 1), Some(5), Some("mechanism.joints[0]"));
    assert!(msg.contains("neither `type` nor `freedom`"), "{msg}");
}

#[test]
fn negative_or_excessive_freedom() {
    let msg = bad(
        &GOOD.replacen("type = \"revolute\"", "freedom = -1", 2),
        Some(6),
        Some("mechanism.joints[0].freedom"),
    );
    assert!(msg.contains("must not be negative"), "{msg}");
    let msg = bad(
        &GOOD.replacen("type = \"revolute\"", "freedom = 7", 1),
        Some(6),
        Some("mechanism.joints[0].freedom"),
    );
    assert!(msg.contains("exceeds lambda = 6"), "{msg}");
    let msg = bad(
        &GOOD.replace("spatial", "planar").replacen("type = \"revolute\"", "freedom = 4", 1),
        Some(6),
        Some("mechanism.joints[0].freedom"),
    );
    assert!(msg.contains("exceeds lambda = 3"), "{msg}");
}

#[test]
fn sensed_exceeds_freedom() {
    let msg = bad(
        &GOOD.replacen("sensed = 1", "sensed = 2", 2).replacen("sensed = 2", "sensed = 1", 1),
        Some(13),
        Some("mechanism.joints[1].sensed"),
    );
    assert!(msg.contains("sensed = 2 exceeds its freedom"), "{msg}");
    assert!(msg.contains("revolute joint"), "{msg}");
    let msg = bad(
        &GOOD.replacen("type = \"revolute\"", "freedom = 0", 1),
        Some(8),
        Some("mechanism.joints[0].sensed"),
    );
    assert!(msg.contains("sensed = 1 exceeds its freedom"), "{msg}");
}

#[test]
fn negative_sensed() {
    let msg = bad(
        &GOOD.replacen("sensed = 1", "sensed = -1", 1),
        Some(8),
        Some("mechanism.joints[0].sensed"),
    );
    assert!(msg.contains("must not be negative"), "{msg}");
}

#[test]
fn joint_impossible_in_its_space() {
    // A spherical joint in a planar mechanism cannot be.
    let text = GOOD
        .replace("spatial", "planar")
        .replacen("type = \"revolute\"", "type = \"spherical\"", 2)
        .replacen("type = \"spherical\"", "type = \"revolute\"", 1);
    let msg = bad(&text, Some(11), Some("mechanism.joints[1].type"));
    assert!(msg.contains("cannot be used in a planar mechanism"), "{msg}");
    let text = GOOD
        .replace("spatial", "spherical")
        .replacen("type = \"revolute\"", "type = \"prismatic\"", 1);
    let msg = bad(&text, Some(6), Some("mechanism.joints[0].type"));
    assert!(msg.contains("cannot be used in a spherical mechanism"), "{msg}");
}

#[test]
fn missing_between() {
    let msg = bad(
        &GOOD.replacen("between = [1, 2]\n", "", 1),
        Some(10),
        Some("mechanism.joints[1].between"),
    );
    assert!(msg.contains("no `between`"), "{msg}");
}

#[test]
fn malformed_between() {
    let f = Some("mechanism.joints[1].between");
    let msg = bad(&GOOD.replace("[1, 2]", "[1, 2, 0]"), Some(12), f);
    assert!(msg.contains("expected two link indices"), "{msg}");
    let msg = bad(&GOOD.replace("[1, 2]", "[1, -2]"), Some(12), f);
    assert!(msg.contains("second link index must not be negative"), "{msg}");
    let msg = bad(&GOOD.replace("[1, 2]", "\"1-2\""), Some(12), f);
    assert!(msg.contains("found a string"), "{msg}");
}

#[test]
fn joint_to_a_link_that_does_not_exist() {
    let msg = bad(&GOOD.replace("[1, 2]", "[1, 3]"), Some(12), Some("mechanism.joints[1].between"));
    assert!(msg.contains("link 3 does not exist"), "{msg}");
    assert!(msg.contains("links 0 to 2"), "{msg}");
}

#[test]
fn joint_between_a_link_and_itself() {
    let msg = bad(&GOOD.replace("[1, 2]", "[2, 2]"), Some(12), Some("mechanism.joints[1].between"));
    assert!(msg.contains("joins link 2 to itself"), "{msg}");
}

#[test]
fn disconnected_links() {
    // Too few joints to connect the links.
    let msg = bad(&GOOD.replace("links = 3", "links = 5"), Some(3), Some("mechanism.links"));
    assert!(
        msg.contains("links = 5 but only 2 joints: at least 2 of the links cannot be connected"),
        "{msg}"
    );
    let msg = bad("[mechanism]\nspace = \"spatial\"\nlinks = 2\n", Some(3), Some("mechanism.links"));
    assert!(msg.contains("only 0 joints"), "{msg}");
    // An absurd number of links is an error, not an allocation.
    bad(
        &GOOD.replace("links = 3", "links = 9223372036854775807"),
        Some(3),
        Some("mechanism.links"),
    );
    // Enough joints, but link 3 hangs on a loop of its own.
    let text = GOOD.replace("links = 3", "links = 4") + "\n[[mechanism.joints]]\ntype = \"rigid\"\nbetween = [1, 2]\n";
    let msg = bad(&text, Some(3), Some("mechanism.links"));
    assert!(msg.contains("link 3 is not connected"), "{msg}");
    // A closed loop that does not reach ground.
    let text = GOOD
        .replace("links = 3", "links = 4")
        .replace("[0, 1]", "[2, 3]")
        .replace("[1, 2]", "[3, 1]")
        + "\n[[mechanism.joints]]\ntype = \"rigid\"\nbetween = [1, 2]\n";
    let msg = bad(&text, Some(3), Some("mechanism.links"));
    assert!(msg.contains("links 1, 2, 3 are not connected"), "{msg}");
}

#[test]
fn unknown_keys_are_rejected() {
    let msg = bad(
        &GOOD.replacen("sensed = 1", "sensd = 1", 2).replacen("sensd", "sensed", 1),
        Some(13),
        Some("mechanism.joints[1].sensd"),
    );
    assert!(msg.contains("unknown field `sensd`"), "{msg}");
    let msg = bad(
        &GOOD.replace("links = 3", "links = 3\nlambda = 6"),
        Some(4),
        Some("mechanism.lambda"),
    );
    assert!(msg.contains("unknown field `lambda`"), "{msg}");
    // Inline tables are located too.
    let text = "[mechanism]\nspace = \"spatial\"\nlinks = 2\njoints = [\n  { type = \"revolute\", between = [0, 1], sense = 1 },\n]\n";
    bad(text, Some(5), Some("mechanism.joints[0].sense"));
}

#[test]
fn joints_of_the_wrong_shape() {
    let msg = bad(
        "[mechanism]\nspace = \"spatial\"\nlinks = 2\njoints = 3\n",
        Some(4),
        Some("mechanism.joints"),
    );
    assert!(msg.contains("expected an array of tables"), "{msg}");
    let msg = bad(
        "[mechanism]\nspace = \"spatial\"\nlinks = 2\njoints = [1]\n",
        Some(4),
        Some("mechanism.joints[0]"),
    );
    assert!(msg.contains("expected a table of a joint"), "{msg}");
}

#[test]
fn wrong_value_types() {
    bad(
        &GOOD.replacen("sensed = 1", "sensed = true", 1),
        Some(8),
        Some("mechanism.joints[0].sensed"),
    );
    bad(
        &GOOD.replacen("type = \"revolute\"", "type = 1", 1),
        Some(6),
        Some("mechanism.joints[0].type"),
    );
    bad(
        &GOOD.replacen("type = \"revolute\"", "type = \"revolute\"\nname = 3", 1),
        Some(7),
        Some("mechanism.joints[0].name"),
    );
}

#[test]
fn unreadable_file() {
    let path = data("does-not-exist.toml");
    let err = mechanism_file::load(&path).unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("does-not-exist.toml"), "{msg}");
    assert!(msg.contains("cannot read file"), "{msg}");
}
