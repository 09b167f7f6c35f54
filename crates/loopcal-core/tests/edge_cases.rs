//! Edge cases of the pipeline, each once a defect: blocks without calibration poses,
//! one-sided priors, mixed campaigns with orientation, the weighted estimator's needs and
//! warnings, orientation errors in mixed campaigns, bad block indices and plane ids,
//! parameters dropped for noise rather than dependence, and huge numbers.

mod support;

use loopcal_core::calibrate::{calibrate, Status};
use loopcal_core::campaign::Campaign;
use loopcal_core::io::setup::{self, Setup};
use loopcal_core::sim::{simulate, SimOptions};
use support::{run, setup_file};

fn puma(edit: impl Fn(String) -> String) -> Setup {
    let text = edit(std::fs::read_to_string(setup_file("puma560_dh.toml")).unwrap());
    setup::parse(&text, &setup_file("edited.toml")).unwrap()
}

/// The PUMA with a tracker and one more block of `kind` (known base for constraints).
fn puma_mixed(kind: &str) -> Setup {
    puma(|t| support::tracker_and(&t, kind))
}

fn opts(poses: usize, seed: u64) -> SimOptions {
    SimOptions {
        poses,
        seed,
        ..Default::default()
    }
}

#[test]
fn a_block_with_validation_but_no_calibration_poses_is_refused() {
    for kind in ["line", "point", "ballbar", "plane"] {
        let s = puma_mixed(kind);
        let sim = simulate(&s.spec, &opts(60, 2));
        let calib: Vec<_> = sim.calibration.iter().filter(|p| p.block == 0).cloned().collect();
        let e = calibrate(&s.spec, &Campaign::of(calib.clone()), Some(&Campaign::of(sim.validation.clone())))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("validation data") && e.contains("no calibration poses") && e.contains("`other`"),
            "{kind}: {e}"
        );
        // Without validation poses of that block it is simply unused.
        let valid: Vec<_> = sim.validation.iter().filter(|p| p.block == 0).cloned().collect();
        let o = calibrate(&s.spec, &Campaign::of(calib), Some(&Campaign::of(valid))).expect(kind);
        assert!(o.solve.converged, "{kind}");
    }
}

#[test]
fn one_sided_priors_apply_to_their_class_only() {
    for (line, class) in [("prior_length = 0.005", "length"), ("prior_angle = 0.02", "angle")] {
        let s = puma(|t| t.replace("[identify]\n", &format!("[identify]\n{line}\n")));
        match class {
            "length" => assert!(s.spec.options.prior_length == Some(0.005) && s.spec.options.prior_angle.is_none()),
            _ => assert!(s.spec.options.prior_angle == Some(0.02) && s.spec.options.prior_length.is_none()),
        }
        let sim = simulate(&s.spec, &opts(80, 3));
        let o = run(&s, &sim);
        assert!(o.solve.converged, "{class}");
        // One prior row per free robot parameter of that class (tool and joints).
        let priors = o.solve.residuals.len() - o.solve.data_rows;
        let expected = o
            .free
            .iter()
            .filter(|&&k| {
                let p = &o.layout.params[k];
                !p.name.starts_with("base") && format!("{:?}", p.quantity).to_lowercase() == class
            })
            .count();
        assert!(
            expected > 0 && priors == expected,
            "{class}: {priors} prior rows, {expected} expected"
        );
    }
}

#[test]
fn a_mixed_tracker_and_pose_campaign_keeps_the_tool_angles() {
    let s = puma_mixed("pose");
    let sim = simulate(&s.spec, &opts(80, 4));
    let o = run(&s, &sim);
    for name in ["tool.roll", "tool.pitch", "tool.yaw"] {
        let k = o.layout.index_of(name).unwrap();
        assert_eq!(o.status[k], Status::Identified, "{name}");
    }
    // Orientation errors are reported over the poses that measure one.
    let (_, after) = &o.calibration;
    let a = after.rms_angle.expect("the pose block's orientation errors");
    assert!(a > 0.0 && a < 1e-3, "{a}");
}

#[test]
fn the_weighted_estimator_needs_noisy_joints() {
    let text = std::fs::read_to_string(setup_file("puma560_dh.toml")).unwrap() + "\n[method]\nestimator = \"weighted\"\n";
    let e = setup::parse(&text, &setup_file("w.toml")).unwrap_err().to_string();
    assert!(e.contains("method.estimator") && e.contains("joint_sigma"), "{e}");
    let ok = setup::parse(&text.replace("joint_sigma = 0.0", "joint_sigma = 5.0e-5"), &setup_file("w.toml")).unwrap();
    assert_eq!(ok.spec.options.estimator.name(), "weighted");
}

#[test]
fn a_weighted_fit_that_does_not_converge_says_so() {
    let text = std::fs::read_to_string(setup_file("puma560_dh.toml"))
        .unwrap()
        .replace("joint_sigma = 0.0", "joint_sigma = 5.0e-5")
        + "\n[method]\nestimator = \"weighted\"\nmax_iterations = 1\n";
    let s = setup::parse(&text, &setup_file("w.toml")).unwrap();
    let sim = simulate(&s.spec, &opts(60, 5));
    let o = run(&s, &sim);
    assert!(!o.solve.converged);
    assert!(
        o.warnings.iter().any(|w| w.contains("weighted fit did not converge")),
        "{:?}",
        o.warnings
    );
    let s = setup::parse(&text.replace("max_iterations = 1\n", ""), &setup_file("w.toml")).unwrap();
    let o = run(&s, &sim);
    assert!(o.solve.converged);
    assert!(!o.warnings.iter().any(|w| w.contains("weighted fit")), "{:?}", o.warnings);
}

#[test]
fn bad_block_indices_and_unknown_planes_are_refused() {
    let s = puma_mixed("plane");
    let sim = simulate(&s.spec, &opts(60, 6));
    let mut calib = sim.calibration.clone();
    calib[3].block = 7;
    let e = calibrate(&s.spec, &Campaign::of(calib), None).unwrap_err().to_string();
    assert!(e.contains("calibration data") && e.contains("block 7"), "{e}");
    let mut valid = sim.validation.clone();
    let k = valid.iter().position(|p| p.block == 1).unwrap();
    valid[k].reading.values[0] = 4.0;
    let e = calibrate(&s.spec, &Campaign::of(sim.calibration.clone()), Some(&Campaign::of(valid)))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("validation data") && e.contains("plane 4") && e.contains("`plane`"),
        "{e}"
    );
}

#[test]
fn parameters_the_data_leave_out_say_so() {
    // The same noisy tracker with the data-driven selection: what the cross-validation
    // leaves out is named as its choice, not as the stated noise's bound.
    let s = puma(|t| t.replace("sigma = 2.0e-5", "sigma = 2.0e-2"));
    let sim = simulate(&s.spec, &opts(12, 7));
    let o = run(&s, &sim);
    let left: Vec<&str> = o.unidentifiable.iter().filter(|u| u.for_noise).map(|u| u.reason.as_str()).collect();
    assert!(!left.is_empty(), "{:?}", o.unidentifiable);
    for r in left {
        assert!(
            r.contains("left out by the data-driven selection") && !r.contains("stated noise"),
            "{r}"
        );
    }
}

#[test]
fn parameters_dropped_for_noise_say_so() {
    // A noisy tracker: some separable parameters would have standard errors above 10 mm or
    // 0.01 rad.
    let mut s = puma(|t| t.replace("sigma = 2.0e-5", "sigma = 2.0e-2"));
    s.spec.options.selection_method = loopcal_core::calibrate::spec::SelectionMethod::NoiseBound;
    let sim = simulate(&s.spec, &opts(12, 7));
    let o = run(&s, &sim);
    let noise: Vec<&str> = o
        .unidentifiable
        .iter()
        .filter(|u| u.reason.contains("dropped for noise"))
        .map(|u| u.reason.as_str())
        .collect();
    assert!(!noise.is_empty(), "{:?}", o.unidentifiable);
    for r in noise {
        // Named as a noise bound first, not as an exact combination ("d1 = 1.0 base.z").
        let (head, _) = r.split_once(';').unwrap_or((r, ""));
        assert!(
            head.contains("standard error") && head.contains("above the limit") && !head.contains(" = "),
            "{r}"
        );
    }
}

/// Finite but huge numbers (a2 = 1e200, a coordinate 1e300, limits of 1e307) are refused as
/// input naming the field or line (they used to end in NaN results or a hang in the plots).
#[test]
fn huge_numbers_are_refused_as_input() {
    let text = std::fs::read_to_string(setup_file("puma560_dh.toml")).unwrap();
    let parse = |t: String| setup::parse(&t, &setup_file("huge.toml")).err().map(|e| e.to_string());
    let e = parse(text.replacen("a = 0.4318", "a = 1.0e200", 1)).expect("refused");
    assert!(e.contains("robot.joints[2].a") && e.contains("too large"), "{e}");
    let e = parse(text.replacen("limits = [-2.792526803, 2.792526803]", "limits = [-1.0e307, 1.0e307]", 1)).expect("refused");
    assert!(e.contains("limits") && e.contains("1e9"), "{e}");
    let s = setup::parse(&text, &setup_file("huge.toml")).unwrap();
    let dir = std::env::temp_dir().join(format!("loopcal-huge-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("calibration.csv");
    std::fs::write(&csv, "id,q1,q2,q3,q4,q5,q6,x,y,z\n1,0,0,0,0,0,0,1e300,0,0\n").unwrap();
    let e = loopcal_core::io::data::load(&csv, &s.columns(), &s.units).unwrap_err().to_string();
    assert!(e.contains("line 2") && e.contains("`x`") && e.contains("too large"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A stated sigma far below the residuals (the signature of data in other units) and joint
/// readings far outside the limits (degrees read as radians) are warned about.
#[test]
fn implausible_noise_and_readings_are_warned_about() {
    // Noise of 20 um stated as 0.1 um.
    let clean = puma(|t| t);
    let s = puma(|t| t.replace("sigma = 2.0e-5", "sigma = 1.0e-7"));
    let sim = simulate(&clean.spec, &opts(60, 4));
    let o = calibrate(&s.spec, &Campaign::of(sim.calibration.clone()), None).unwrap();
    assert!(
        o.warnings
            .iter()
            .any(|w| w.contains("times the stated noise") && w.contains("units")),
        "{:?}",
        o.warnings
    );
    let o = calibrate(&clean.spec, &Campaign::of(sim.calibration.clone()), None).unwrap();
    assert!(!o.warnings.iter().any(|w| w.contains("times the stated noise")), "{:?}", o.warnings);
    let mut calib = sim.calibration;
    calib[5].q[2] = 200.0;
    let o = calibrate(&clean.spec, &Campaign::of(calib), None).unwrap();
    let w = o
        .warnings
        .iter()
        .find(|w| w.contains("far outside the joint limits"))
        .expect("a limits warning");
    assert!(
        w.starts_with("1 poses") && w.contains("q3") && w.contains(&format!("line {}", 7)),
        "{w}"
    );
}

/// A plane campaign on a URDF arm (KR16): the scale reference is a real length (the joint
/// origin coordinate with the largest constant, not a correction of nominal 0), so the
/// calibrated model is right over the workspace, not only on the planes (it used to drift
/// to 6.8 mm RMS while reporting 4 um).
#[test]
fn urdf_plane_campaigns_hold_a_real_length_as_scale_reference() {
    use rand::{Rng, SeedableRng};
    let text = "[robot]\nurdf = \"../models/kr16_2.urdf\"\nbase_link = \"base_link\"\ntip_link = \"tool0\"\n\n[robot.base]\nxyz = [0.0, 0.0, 0.0]\n\n\
                [robot.tool]\nxyz = [0.05, 0.02, 0.08]\n\n[measurement]\nkind = \"plane\"\nsigma = 2.0e-5\ndata = \"unused.csv\"\n";
    let s = setup::parse(text, &setup_file("urdf.toml")).unwrap();
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: 200,
            planes: 3,
            seed: 3,
            ..Default::default()
        },
    );
    let o = calibrate(&s.spec, &Campaign::of(sim.calibration.clone()), None).unwrap();
    let reference = o
        .unidentifiable
        .iter()
        .find(|u| u.reason.contains("scale reference"))
        .expect("a scale reference");
    let p = &o.layout.params[reference.index];
    assert!(p.length_offset.abs() > 0.1, "{} carries {} m", p.name, p.length_offset);
    let (tm, tl) = sim.true_robot.build();
    let (nm, nl) = s.spec.robot.build();
    let (tphi, nphi) = (tl.nominal(), nl.nominal());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let (mut calibrated, mut nominal) = (0.0, 0.0);
    for _ in 0..200 {
        let q: Vec<f64> = s.spec.limits.iter().map(|&(lo, hi)| rng.random_range(lo..hi)).collect();
        let t = tm.tool_frame(&tphi, &q, 0).translation.vector;
        calibrated += (o.model.tool_frame(&o.estimate, &q, 0).translation.vector - t).norm_squared();
        nominal += (nm.tool_frame(&nphi, &q, 0).translation.vector - t).norm_squared();
    }
    let (calibrated, nominal) = ((calibrated / 200.0f64).sqrt(), (nominal / 200.0f64).sqrt());
    eprintln!(
        "KR16 plane: calibrated {:.3} mm, nominal {:.3} mm over the workspace",
        calibrated * 1e3,
        nominal * 1e3
    );
    assert!(calibrated < 0.1 * nominal, "{calibrated} vs {nominal}");
}

/// A ball-bar campaign on the KR16 whose bar length is known (a calibrated bar, 250 mm):
/// declared with `[identify] fixed = ["ballbar.length"]` and its value as the guess, it is
/// the loop's length reference, so that no robot length is held and the calibrated arm is
/// right in absolute size; without it the length comes out relative to the held reference.
#[test]
fn a_declared_ball_bar_length_is_the_length_reference() {
    use rand::{Rng, SeedableRng};
    let base = "[robot]\nurdf = \"../models/kr16_2.urdf\"\nbase_link = \"base_link\"\ntip_link = \"tool0\"\n\n[robot.base]\nxyz = [0.0, 0.0, 0.0]\n\n\
                [robot.tool]\nxyz = [0.05, 0.02, 0.08]\n\n[measurement]\nkind = \"ballbar\"\nsigma = 2.0e-6\ndata = \"unused.csv\"\n";
    let known = format!("[identify]\nfixed = [\"ballbar.length\"]\n\n{base}\n[measurement.ballbar]\nlength = 0.25\n");
    let free = setup::parse(base, &setup_file("urdf.toml")).unwrap();
    let fixed = setup::parse(&known, &setup_file("urdf.toml")).unwrap();
    let sim = simulate(
        &free.spec,
        &SimOptions {
            poses: 300,
            seed: 5,
            geometry: vec![("ballbar.length".into(), 0.25)],
            ..Default::default()
        },
    );
    let workspace_rms = |o: &loopcal_core::calibrate::Outcome| {
        let (tm, tl) = sim.true_robot.build();
        let tphi = tl.nominal();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut sum = 0.0;
        for _ in 0..200 {
            let q: Vec<f64> = free.spec.limits.iter().map(|&(lo, hi)| rng.random_range(lo..hi)).collect();
            let t = tm.tool_frame(&tphi, &q, 0).translation.vector;
            sum += (o.model.tool_frame(&o.estimate, &q, 0).translation.vector - t).norm_squared();
        }
        (sum / 200.0f64).sqrt()
    };
    let o = calibrate(&fixed.spec, &Campaign::of(sim.calibration.clone()), None).unwrap();
    assert!(o.scale_observable && !o.unidentifiable.iter().any(|u| u.reason.contains("scale reference")));
    let k = o.layout.index_of("ballbar.length").unwrap();
    assert_eq!(o.estimate[k], 0.25);
    let with_known = workspace_rms(&o);
    let r = calibrate(&free.spec, &Campaign::of(sim.calibration.clone()), None).unwrap();
    let relative = workspace_rms(&r);
    eprintln!(
        "KR16 ball bar: known length {:.3} mm over the workspace, held robot length {:.3} mm; free length estimated {:.6} m",
        with_known * 1e3,
        relative * 1e3,
        r.estimate[r.layout.index_of("ballbar.length").unwrap()]
    );
    assert!(with_known < 0.2e-3, "{with_known}");
    // Unknown names are refused at the field.
    let bad = known.replace("fixed = [\"ballbar.length\"]", "fixed = [\"ballbar.lenght\"]");
    let bad = setup::parse(&bad, &setup_file("urdf.toml")).unwrap();
    let e = calibrate(&bad.spec, &Campaign::of(sim.calibration), None).unwrap_err().to_string();
    assert!(e.contains("identify.fixed") && e.contains("ballbar.lenght"), "{e}");
}
