//! Closed-loop calibration with every instrument and passive constraint of seed 000,
//! section 4.1.1, on simulated campaigns: exact recovery without noise, the measured
//! equations per pose equal the calibration index, the noise limit and honest standard
//! errors with noise, what `auto` cannot see, and the guards against the degenerate
//! exact solutions of loops without a length reference.

mod support;

use loopcal_core::calibrate::z_scores;
use loopcal_core::io::setup::{self, Setup};
use loopcal_core::loops::{registry, LoopKind};
use loopcal_core::sim::SimOptions;
use support::{mean, rms, simulate_and_run as run, unidentifiable};

/// The PUMA 560 test arm (or the 7-DOF Panda for a rigid fixture, which a 6-DOF arm could
/// not move in), closed by `kind`, with a known base for the constraint kinds.
fn setup_for(kind: &dyn LoopKind, guards: bool) -> Setup {
    let dir = support::data("setups");
    let (file, base) = if kind.name() == "rigid" {
        ("panda_mdh_pose.toml", "")
    } else {
        ("puma560_dh.toml", "[robot.base]\nxyz = [1.2, 0.3, -0.2]\nrpy = [0.0, 0.0, 2.5]\n\n")
    };
    let text = std::fs::read_to_string(dir.join(file)).unwrap();
    let text = text
        .replace("kind = \"position\"", "kind = \"pose\"")
        .replace("kind = \"pose\"", &format!("kind = \"{}\"", kind.name()))
        .replace("[robot.tool]", &format!("{base}[robot.tool]"))
        .replace("sigma_angle = 1.0e-4\n", "")
        .replace("[measurement]\n", "[measurement]\nsigma_angle = 1.0e-4\n");
    let text = match (guards, text.contains("[identify]\n")) {
        (true, _) => text,
        (false, true) => text.replace("[identify]\n", "[identify]\nguards = false\n"),
        (false, false) => text.replace("[measurement]\n", "[identify]\nguards = false\n\n[measurement]\n"),
    };
    setup::parse(&text, &dir.join(format!("{}.toml", kind.name()))).unwrap()
}

/// Every kind that closes a loop, besides the position and pose measurements of the core
/// (`wrench` and `twist`, the Jacobian method's data, close none: `--test jacobian`).
fn kinds() -> Vec<&'static dyn LoopKind> {
    registry::all()
        .into_iter()
        .filter(|k| !matches!(k.name(), "position" | "pose") && k.equations() > 0)
        .collect()
}

fn kind(name: &str) -> &'static dyn LoopKind {
    registry::find(name).expect("a known kind")
}

#[test]
fn every_kind_recovers_noise_free_truth_and_measures_its_index() {
    for kind in kinds() {
        // Exact data: no guard is needed (and a priori sigmas would only trade the last
        // digits of the fit for stability: about 5e-9 m here).
        let s = setup_for(kind, false);
        let (o, _) = run(
            &s,
            &SimOptions {
                poses: 120,
                validation_poses: 40,
                seed: 21,
                noise_free: true,
                ..Default::default()
            },
        );
        let (vb, va) = o.validation.as_ref().unwrap();
        eprintln!(
            "{:>16}: C = {} measured {}, {} identified, validation {:.3e} -> {:.3e} m",
            kind.name(),
            kind.equations(),
            o.measured_equations()[0],
            o.free.len(),
            vb.rms,
            va.rms
        );
        let name = kind.name();
        assert!(o.solve.converged, "{name}: {:?}", o.solve.termination);
        assert!(vb.rms > 1e-5, "{name}: the perturbation shows before calibration");
        assert!(va.rms < 1e-9, "{name}: validation error {} m", va.rms);
        assert_eq!(o.measured_equations()[0], kind.equations(), "{name}");
        assert_eq!(o.equations[0].index, kind.equations(), "{name}: the mechanism's index");
    }
}

#[test]
fn every_kind_reaches_the_noise_limit_with_honest_standard_errors() {
    for kind in kinds() {
        let s = setup_for(kind, true);
        let mut z = Vec::new();
        let mut vf = Vec::new();
        for seed in 0..12 {
            let (o, truth) = run(
                &s,
                &SimOptions {
                    poses: 150,
                    validation_poses: 30,
                    seed: 100 + seed,
                    ..Default::default()
                },
            );
            assert!(o.solve.converged, "{}", kind.name());
            // Robot and tool parameters only: block gauges (a point's slide along its
            // line, a normal's length) have no truth to compare with.
            z.extend(
                z_scores(&o, &truth)
                    .into_iter()
                    .filter(|(n, _)| {
                        !["pivot", "plane", "line", "point", "hinge", "fixture", "ballbar", "distance"]
                            .iter()
                            .any(|p| n.starts_with(p))
                    })
                    .map(|(_, v)| v),
            );
            vf.push(o.covariance.variance_factor);
        }
        let (rms, mean_vf) = (rms(&z), mean(&vf));
        eprintln!(
            "{:>16}: z-score rms {rms:.3} over {} scores, variance factor {mean_vf:.3}",
            kind.name(),
            z.len()
        );
        assert!((mean_vf - 1.0).abs() < 0.15, "{}: variance factor {mean_vf}", kind.name());
        assert!(rms > 0.7 && rms < 1.3, "{}: z-score rms {rms}", kind.name());
    }
}

#[test]
fn auto_names_what_each_constraint_cannot_see() {
    let opts = SimOptions {
        poses: 100,
        seed: 4,
        ..Default::default()
    };
    // A plane cannot see motion within itself, nor where the base is; the unit normal's
    // length is a gauge.
    let (o, _) = run(&setup_for(kind("plane"), true), &opts);
    let n = unidentifiable(&o);
    for want in ["base.x", "base.yaw", "plane0.nz", "d1", "theta1"] {
        assert!(n.contains(&want.to_string()), "plane: {want} in {n:?}");
    }
    assert!(!o.scale_observable);
    // A point fixes the tool point: no base, and a point has no gauge.
    let (o, _) = run(&setup_for(kind("point"), true), &opts);
    let n = unidentifiable(&o);
    assert!(
        n.contains(&"base.z".to_string()) && !n.iter().any(|x| x.starts_with("point.")),
        "point: {n:?}"
    );
    // A line: the point's slide along it and the direction's length are gauges.
    let (o, _) = run(&setup_for(kind("line"), true), &opts);
    let n = unidentifiable(&o);
    assert_eq!(n.iter().filter(|x| x.starts_with("line.p")).count(), 1, "line: {n:?}");
    assert_eq!(n.iter().filter(|x| x.starts_with("line.u")).count(), 1, "line: {n:?}");
    // A distance measurement carries the length scale; a ball bar does not.
    let (o, _) = run(&setup_for(kind("distance"), true), &opts);
    assert!(o.scale_observable);
    let (o, _) = run(&setup_for(kind("ballbar"), true), &opts);
    assert!(!o.scale_observable);
    // Rotation of the tool about the peg's axis is invisible.
    let (o, _) = run(&setup_for(kind("line-orientation"), true), &opts);
    assert!(unidentifiable(&o).contains(&"tool.yaw".to_string()), "{:?}", unidentifiable(&o));
}

#[test]
fn a_plane_only_campaign_collapses_without_guards_and_not_with_them() {
    let opts = SimOptions {
        poses: 150,
        seed: 9,
        ..Default::default()
    };
    let (bare, _) = run(&setup_for(kind("plane"), false), &opts);
    let a2 = bare.layout.index_of("a2").unwrap();
    // Without guards every length shrinks toward zero and the residual vanishes.
    assert!(bare.estimate[a2].abs() < 0.01, "a2 = {}", bare.estimate[a2]);
    assert!(bare.covariance.variance_factor < 1e-6);
    assert!(bare.degenerate, "the collapse is flagged");
    assert!(bare.warnings.iter().any(|w| w.contains("far below the stated noise")));
    let (guarded, truth) = run(&setup_for(kind("plane"), true), &opts);
    assert!(
        (guarded.estimate[a2] - truth[a2]).abs() < 2e-3,
        "a2 = {} vs {}",
        guarded.estimate[a2],
        truth[a2]
    );
    assert!(!guarded.degenerate);
    assert!((guarded.covariance.variance_factor - 1.0).abs() < 0.3);
}

/// A campaign mixing a laser tracker (which also registers the unknown base) with touches
/// of two planes, which existing methods never combine (seed 000, section 4.1.1).
fn mixed_setup() -> Setup {
    let dir = support::data("setups");
    let text = std::fs::read_to_string(dir.join("puma560_dh.toml")).unwrap().replace(
        "[measurement]\nkind = \"position\"\nsigma = 2.0e-5\n",
        "[measurement]\nkind = \"mixed\"\n",
    ) + "\n[[measurement.blocks]]\nname = \"tracker\"\nkind = \"position\"\nsigma = 2.0e-5\n\n[[measurement.blocks]]\nname = \"table\"\nkind = \"plane\"\nsigma = 2.0e-5\n";
    setup::parse(&text, &dir.join("mixed.toml")).unwrap()
}

#[test]
fn a_mixed_campaign_recovers_its_truth_and_reports_each_block() {
    let s = mixed_setup();
    assert_eq!(s.spec.blocks.len(), 2);
    let (o, _) = run(
        &s,
        &SimOptions {
            poses: 80,
            seed: 8,
            noise_free: true,
            planes: 2,
            ..Default::default()
        },
    );
    assert!(o.validation.as_ref().unwrap().1.rms < 1e-9);
    assert_eq!(o.measured_equations(), vec![3, 1]);
    assert!(o.scale_observable, "the tracker carries the length scale");
    assert!(o.layout.index_of("plane1.offset").is_some(), "two planes");
    let mut z = Vec::new();
    for seed in 0..10 {
        let (o, truth) = run(
            &s,
            &SimOptions {
                poses: 100,
                seed: 300 + seed,
                ..Default::default()
            },
        );
        z.extend(
            z_scores(&o, &truth)
                .into_iter()
                .filter(|(n, _)| !n.starts_with("plane"))
                .map(|(_, v)| v),
        );
    }
    let rms = rms(&z);
    assert!(rms > 0.8 && rms < 1.2, "z-score rms {rms}");
}

#[test]
fn plane_normals_are_reported_as_unit_vectors_in_the_truths_frame() {
    // An unknown base on planes alone is unobservable: the simulator's true base is then
    // the robot's own, so that the planes of the truth and of the result share a frame; the
    // fitted normal's length (a gauge) and sign are normalised like the truth's.
    let dir = support::data("setups");
    let text = std::fs::read_to_string(dir.join("puma560_dh.toml"))
        .unwrap()
        .replace("kind = \"position\"", "kind = \"plane\"");
    let s = setup::parse(&text, &dir.join("plane.toml")).unwrap();
    let (o, truth) = run(
        &s,
        &SimOptions {
            poses: 150,
            planes: 3,
            seed: 2,
            ..Default::default()
        },
    );
    for k in 0..3 {
        let at = |c: &str| o.layout.index_of(&format!("plane{k}.{c}")).unwrap();
        let n: Vec<f64> = ["nx", "ny", "nz"].iter().map(|c| o.estimate[at(c)]).collect();
        let len = (n.iter().map(|v| v * v).sum::<f64>()).sqrt();
        assert!((len - 1.0).abs() < 1e-12, "plane{k} normal length {len}");
        assert!(o.estimate[at("offset")] >= 0.0);
        for c in ["nx", "ny", "nz", "offset"] {
            let i = at(c);
            let err = o.estimate[i] - truth[i];
            let bound = if o.std[i] > 0.0 { 5.0 * o.std[i] } else { 1e-4 };
            assert!(
                err.abs() < bound,
                "plane{k}.{c}: {} vs truth {} (std {})",
                o.estimate[i],
                truth[i],
                o.std[i]
            );
        }
    }
}
