//! Measured data: the TIAGo arm with Qualisys motion capture (tests/data/real/tiago-qualisys,
//! FIGAROH, Apache-2.0). Fit on the training session only, score on the validation session,
//! and guard the figures against the ones published upstream (norm RMS of marker 1, mm,
//! training / validation): registration 3.37 / 4.87, joint offsets 2.88 / 4.23, full joint
//! placements 1.64 / 3.07.

mod support;

use std::path::Path;

use loopcal_core::calibrate::{calibrate, Outcome};
use loopcal_core::io::setup;
use loopcal_core::model::urdf_arm::UrdfArm;

fn run(model: &str) -> (setup::Setup, Outcome) {
    let s = setup::load(&support::data("real/tiago-qualisys").join(format!("setup_{model}.toml"))).expect("setup");
    let (train, valid) = s.load_data().expect("data");
    let valid = valid.expect("validation data");
    assert_eq!(train.poses.len(), 37);
    assert_eq!(valid.poses.len(), 62);
    let o = calibrate(&s.spec, &train, Some(&valid)).expect("calibrates");
    assert!(o.solve.converged, "{model}: {:?}", o.solve.termination);
    (s, o)
}

fn mm(o: &Outcome) -> (f64, f64) {
    (o.calibration.1.rms * 1e3, o.validation.as_ref().unwrap().1.rms * 1e3)
}

#[test]
fn registration_only_matches_the_published_figure() {
    let (_, o) = run("registration");
    let (t, v) = mm(&o);
    eprintln!("registration: {} parameters, {t:.3} / {v:.3} mm", o.free.len());
    assert_eq!(o.free.len(), 9);
    assert!((t - 3.37).abs() < 0.05, "training {t}");
    assert!(v <= 4.87, "validation {v}");
}

#[test]
fn joint_offsets_do_at_least_as_well_as_published() {
    let (_, o) = run("offsets");
    let (t, v) = mm(&o);
    eprintln!("offsets: {} parameters, {t:.3} / {v:.3} mm", o.free.len());
    assert!(t <= 2.90, "training {t}");
    assert!(v <= 4.23, "validation {v}");
}

/// `auto` with `selection = "noise-bound"` at the stated 0.5 mm: the set that happens to
/// score best on the validation session (it exists only for stated sigmas of about
/// 0.45-0.75 mm; see the data-driven test below).
#[test]
fn noise_bound_auto_model_beats_the_published_full_placement_model_on_validation() {
    let (s, o) = run("noise_bound");
    let (t, v) = mm(&o);
    eprintln!("auto: {} parameters, {t:.3} / {v:.3} mm", o.free.len());
    assert!(v <= 3.07, "validation {v} mm (published best 3.07)");
    assert!(t <= 1.70, "training {t}");
    // Torso and arm_1 offsets are not separable from the unknown capture frame.
    let names: Vec<&str> = o.unidentifiable.iter().map(|u| o.layout.params[u.index].name.as_str()).collect();
    assert!(
        names.contains(&"torso_lift_joint.offset") && names.contains(&"arm_1_joint.offset"),
        "{names:?}"
    );
    // The calibrated URDF reproduces the calibrated model: same tool points everywhere.
    let text = loopcal_core::io::output::calibrated_urdf(&s, &o).unwrap().unwrap();
    let Some(u) = s.spec.robot.as_any().downcast_ref::<UrdfArm>() else {
        panic!("URDF robot")
    };
    let chain = loopcal_core::io::urdf::parse_chain(&text, Path::new("calibrated.urdf"), "base_link", "wrist_ft_tool_link").unwrap();
    let Some(cu) = o.robot.as_any().downcast_ref::<UrdfArm>() else {
        panic!()
    };
    let q = vec![0.2, 0.3, -0.4, -1.0, 1.5, 0.2, 0.7, -0.3];
    let tool = cu.tools[0].isometry();
    let base = cu.base.isometry();
    let from_urdf = base * chain.forward_kinematics(&q) * tool;
    let from_model = o.model.tool_frame(&o.estimate, &q, 0);
    assert!((from_urdf.translation.vector - from_model.translation.vector).norm() < 1e-9);
    assert_eq!(u.chain.joints.len(), chain.joints.len());
}

/// `auto` chooses its set from the training data alone (`selection = "data"`, k-fold
/// cross-validation): the same set for any stated sigma from 0.2 to 2 mm. The figures
/// are guards of what it gives, not the target: within the training session the
/// cross-validation predicts about 2.9 mm (norm) for its set, but the validation session
/// reaches wrist angles the training never did (arm_6_joint down to -1.18 rad where the
/// training has -0.13), and there its error is larger.
#[test]
fn data_driven_auto_chooses_one_set_for_any_stated_sigma() {
    let path = support::data("real/tiago-qualisys").join("setup_auto.toml");
    let base = setup::load(&path).expect("setup");
    let (train, valid) = base.load_data().expect("data");
    let valid = valid.expect("validation data");
    let mut chosen: Option<Vec<String>> = None;
    for sigma in [2e-4, 5e-4, 1e-3, 2e-3] {
        let mut s = base.clone();
        s.spec.blocks[0].noise.sigma = sigma;
        let o = calibrate(&s.spec, &train, Some(&valid)).expect("calibrates");
        assert!(o.solve.converged);
        let sel = o.selection.as_ref().expect("a data-driven selection");
        assert_eq!(sel.sets[sel.chosen].free, o.free);
        assert!(sel.sets.len() > 3, "candidates {}", sel.sets.len());
        let mut names: Vec<String> = o.free.iter().map(|&k| o.layout.params[k].name.clone()).collect();
        names.sort();
        let (t, v) = mm(&o);
        eprintln!("sigma {sigma}: {} parameters, {t:.3} / {v:.3} mm", o.free.len());
        assert!(t <= 2.0 && v <= 4.75, "training {t}, validation {v}");
        match &chosen {
            None => chosen = Some(names),
            Some(c) => assert_eq!(c, &names, "sigma {sigma}"),
        }
    }
}

/// The non-geometric terms the TIAGo data can speak to (no backlash: the data have no
/// direction columns): offered the compliance of every arm joint under the URDF's own
/// inertials and the eccentricity of arm_5 and arm_6, the cross-validation keeps the
/// shoulder's compliance only, which lowers the validation error a little (guards of what
/// it gives: README "Measured data").
#[test]
fn data_driven_auto_keeps_the_shoulder_compliance_and_no_eccentricity() {
    let path = support::data("real/tiago-qualisys").join("setup_auto.toml");
    let base = setup::load(&path).expect("setup");
    let (train, valid) = base.load_data().expect("data");
    let valid = valid.expect("validation data");
    let plain = calibrate(&base.spec, &train, Some(&valid)).expect("calibrates");
    let extra: Vec<String> = (1..=6)
        .map(|j| format!("\"arm_{j}_joint.compliance\""))
        .chain(["arm_5_joint.ecc.s", "arm_5_joint.ecc.c", "arm_6_joint.ecc.s", "arm_6_joint.ecc.c"].map(|n| format!("\"{n}\"")))
        .collect();
    let text = std::fs::read_to_string(&path).unwrap().replace(
        "parameters = \"auto\"",
        &format!("parameters = \"auto\"\nextra = [{}]", extra.join(", ")),
    );
    let s = setup::parse(&text, &path).expect("setup with terms");
    let o = calibrate(&s.spec, &train, Some(&valid)).expect("calibrates");
    let terms: Vec<&str> = o
        .free
        .iter()
        .map(|&k| o.layout.params[k].name.as_str())
        .filter(|n| n.contains("compliance") || n.contains("ecc"))
        .collect();
    let (_, v0) = mm(&plain);
    let (t, v) = mm(&o);
    eprintln!(
        "with terms: {} parameters {terms:?}, {t:.3} / {v:.3} mm (without: {v0:.3})",
        o.free.len()
    );
    assert_eq!(terms, ["arm_2_joint.compliance"]);
    assert!(v < v0 && v <= 4.65, "validation {v} mm, without the terms {v0} mm");
}
