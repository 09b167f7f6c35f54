//! Helpers shared by the integration tests (each test file uses some of them).
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use loopcal_core::calibrate::{calibrate, Outcome, Selection};
use loopcal_core::campaign::{Campaign, PoseRecord};
use loopcal_core::io::setup::{self, Setup};
use loopcal_core::io::urdf::load_chain;
use loopcal_core::model::serial::SerialArm;
use loopcal_core::model::urdf_chain::UrdfChain;
use loopcal_core::model::Kinematics;
use loopcal_core::sim::{simulate, SimOptions, Simulated};
use nalgebra::Isometry3;

pub mod uncorrectable;

/// A file of `tests/data/`.
pub fn data(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(path)
}

/// A test setup of `tests/data/setups/`.
pub fn setup_file(name: &str) -> PathBuf {
    data("setups").join(name)
}

/// Loads a test setup.
pub fn load_setup(name: &str) -> Setup {
    setup::load(&setup_file(name)).expect("test setup loads")
}

/// A URDF model of `tests/data/models/`.
pub fn model(file: &str) -> PathBuf {
    data("models").join(file)
}

/// The chain of a URDF model between two links.
pub fn load_urdf(file: &str, base: &str, tip: &str) -> UrdfChain {
    load_chain(&model(file), base, tip).unwrap_or_else(|e| panic!("{file} {base} -> {tip}: {e}"))
}

/// The message with which a setup text (read as the file `path`) is refused.
pub fn refusal(text: &str, path: &Path) -> String {
    match setup::parse(text, path) {
        Ok(_) => panic!("accepted: {text}"),
        Err(e) => e.to_string(),
    }
}

/// The setup's robot as its model type `T`.
pub fn robot_as<T: Clone + 'static>(s: &Setup) -> T {
    s.spec
        .robot
        .as_any()
        .downcast_ref::<T>()
        .unwrap_or_else(|| panic!("the robot is a {}", std::any::type_name::<T>()))
        .clone()
}

/// Position difference (m) and rotation angle (rad) between two poses.
pub fn pose_diff(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    (
        (a.translation.vector - b.translation.vector).norm(),
        a.rotation.angle_to(&b.rotation),
    )
}

/// The larger of the position (m) and rotation (rad) differences.
pub fn pose_diff_max(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    let (p, r) = pose_diff(a, b);
    p.max(r)
}

/// Forward kinematics of a serial arm's first tool at its nominal values.
pub fn fk(arm: &SerialArm, q: &[f64]) -> Isometry3<f64> {
    let (chain, layout) = arm.chain();
    chain.tool_frame(&layout.nominal(), q, 0)
}

/// Root mean square.
pub fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

/// Mean.
pub fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Calibrates a simulated campaign (scored on its validation poses).
pub fn run(s: &Setup, sim: &Simulated) -> Outcome {
    calibrate(
        &s.spec,
        &Campaign::of(sim.calibration.clone()),
        Some(&Campaign::of(sim.validation.clone())),
    )
    .expect("calibrates")
}

/// Simulates a campaign and calibrates it; returns the outcome and the truth.
pub fn simulate_and_run(s: &Setup, opts: &SimOptions) -> (Outcome, Vec<f64>) {
    let sim = simulate(&s.spec, opts);
    (run(s, &sim), sim.truth)
}

/// Names of the unidentifiable parameters.
pub fn unidentifiable(o: &Outcome) -> Vec<String> {
    o.unidentifiable.iter().map(|u| o.layout.params[u.index].name.clone()).collect()
}

/// The largest position error (m) the fit's model and estimate leave on the `poses` (say,
/// its corrected readings).
pub fn worst_position_error(o: &Outcome, poses: &[PoseRecord]) -> f64 {
    o.loops
        .pose_errors(&*o.model, &o.estimate, poses)
        .iter()
        .map(|e| e.position)
        .fold(0.0, f64::max)
}

/// Largest |difference| of the identified parameters of two fits (the same ones) in units
/// of `a`'s std.
pub fn largest_difference(a: &Outcome, b: &Outcome) -> f64 {
    assert_eq!(a.free, b.free);
    a.free
        .iter()
        .map(|&k| (a.estimate[k] - b.estimate[k]).abs() / a.std[k])
        .fold(0.0, f64::max)
}

/// Planted values as [`SimOptions::truth`] takes them.
pub fn planted_truth(planted: &[(&str, f64)]) -> Vec<(String, f64)> {
    planted.iter().map(|(n, v)| (n.to_string(), *v)).collect()
}

/// Largest |estimate - truth| / std over the parameters of `truth` (each must be
/// estimated), printing each.
pub fn worst_z(o: &Outcome, truth: &[(String, f64)]) -> f64 {
    truth
        .iter()
        .map(|(n, t)| {
            let k = o.layout.index_of(n).unwrap_or_else(|| panic!("no {n}"));
            assert!(o.free.contains(&k), "{n} is estimated (unidentifiable: {:?})", unidentifiable(o));
            let z = (o.estimate[k] - t) / o.std[k];
            eprintln!(
                "{n}: truth {t:.4e}, estimate {:.4e}, std {:.2e}, z {z:+.2}",
                o.estimate[k], o.std[k]
            );
            z.abs()
        })
        .fold(0.0, f64::max)
}

/// Simulates `with` (100 calibration and 100 validation poses of `seed`, the `planted`
/// values replacing drawn ones) and fits it with and without the terms (`plain`): every
/// term planted, recovered within 3 std, and the validation RMS at least halved by the
/// terms. `what` names the case in messages.
pub fn recovers_terms(what: &str, with: &Setup, plain: &Setup, planted: &[(&str, f64)], seed: u64) -> Outcome {
    let truth = planted_truth(planted);
    let sim = simulate(
        &with.spec,
        &SimOptions {
            poses: 100,
            validation_poses: 100,
            seed,
            truth: truth.clone(),
            ..Default::default()
        },
    );
    for (n, v) in &truth {
        assert_eq!(sim.truth[sim.layout.index_of(n).unwrap()], *v, "{what}: {n} planted");
    }
    let o = run(with, &sim);
    let z = worst_z(&o, &truth);
    assert!(z < 3.0, "{what}: recovered within 3 std: worst z {z:.2}");
    let without = run(plain, &sim);
    let (v_with, v_without) = (o.validation.as_ref().unwrap().1.rms, without.validation.as_ref().unwrap().1.rms);
    eprintln!("{what}: validation RMS with the terms {v_with:.3e} m, without {v_without:.3e} m");
    assert!(v_with < 0.5 * v_without, "{what}: {v_with:e} vs {v_without:e}");
    o
}

/// Per identified parameter (by name, in the first run's order), the z-scores
/// (noisy - noise-free) / reported std over `runs` campaigns; `pair(r)` calibrates run r's
/// noisy and noise-free campaigns, which must identify the same parameters.
pub fn z_scores(runs: u64, pair: impl Fn(u64) -> (Outcome, Outcome)) -> Vec<(String, Vec<f64>)> {
    let mut z: Vec<(String, Vec<f64>)> = Vec::new();
    for r in 0..runs {
        let (o, c) = pair(r);
        assert_eq!(o.free, c.free);
        if z.is_empty() {
            z = o.free.iter().map(|&k| (o.layout.params[k].name.clone(), Vec::new())).collect();
        }
        for (i, &k) in o.free.iter().enumerate() {
            z[i].1.push((o.estimate[k] - c.estimate[k]) / o.std[k]);
        }
    }
    z
}

/// The parameters whose z-scores have RMS outside 0.8-1.25 or a mean beyond 4 of its
/// standard errors (printing every parameter's), and the overall RMS.
pub fn z_check(z: &[(String, Vec<f64>)]) -> (Vec<String>, f64) {
    let (mut all, mut bad) = (Vec::new(), Vec::new());
    for (name, zs) in z {
        let (rms, mean) = (rms(zs), mean(zs));
        eprintln!("{name}: z RMS {rms:.3}, mean {mean:+.3}");
        if !(rms > 0.8 && rms < 1.25) || mean.abs() > 4.0 / (zs.len() as f64).sqrt() {
            bad.push(format!("{name}: z RMS {rms:.3}, mean {mean:+.3}"));
        }
        all.extend(zs.iter().cloned());
    }
    let overall = rms(&all);
    eprintln!("{} parameters: overall z RMS {overall:.3}", z.len());
    (bad, overall)
}

/// Checks the model's frame derivatives at `phi`, `q` and backlash directions `dirs`
/// against central differences of its frames (step 1e-6, to 1e-7 in position and rotation,
/// every parameter and every joint reading), and that the derivatives' frame is the frame;
/// returns the derivatives for further checks.
pub fn check_frame_derivatives(
    model: &dyn Kinematics,
    layout: &loopcal_core::params::Layout,
    phi: &[f64],
    q: &[f64],
    dirs: loopcal_core::model::Directions,
) -> loopcal_core::model::FrameDerivatives {
    let ws = model.workspace(phi);
    let mut d = loopcal_core::model::FrameDerivatives::for_model(model);
    ws.derivatives_dirs(q, dirs, 0, &mut d);
    assert!((d.frame.to_homogeneous() - ws.frame_dirs(q, dirs, 0).to_homogeneous()).norm() < 1e-12);
    let h = 1e-6;
    let frame = |p: &[f64], q: &[f64]| model.workspace(p).frame_dirs(q, dirs, 0);
    let fd = |pa: &[f64], pb: &[f64], qa: &[f64], qb: &[f64]| {
        let (ta, tb) = (frame(pa, qa), frame(pb, qb));
        (
            (ta.translation.vector - tb.translation.vector) / (2.0 * h),
            (ta.rotation * tb.rotation.inverse()).scaled_axis() / (2.0 * h),
        )
    };
    for k in 0..layout.len() {
        let (mut a, mut b) = (phi.to_vec(), phi.to_vec());
        a[k] += h;
        b[k] -= h;
        let (dp, dw) = fd(&a, &b, q, q);
        let name = &layout.params[k].name;
        assert!((dp - d.dp_dphi[k]).norm() < 1e-7, "{name}: {dp} vs {}", d.dp_dphi[k]);
        assert!((dw - d.dw_dphi[k]).norm() < 1e-7, "{name} rotation");
    }
    for j in 0..q.len() {
        let (mut a, mut b) = (q.to_vec(), q.to_vec());
        a[j] += h;
        b[j] -= h;
        let (dp, dw) = fd(phi, phi, &a, &b);
        assert!((dp - d.dp_dq[j]).norm() < 1e-7, "q{}: {dp} vs {}", j + 1, d.dp_dq[j]);
        assert!((dw - d.dw_dq[j]).norm() < 1e-7, "q{} rotation", j + 1);
    }
    d
}

/// A tracker setup's text (`[measurement]` of kind `position`, sigma 20 um) made a mixed
/// campaign: the tracker and one more block, `other`, of `kind`.
pub fn tracker_and(text: &str, kind: &str) -> String {
    text.replace(
        "[measurement]\nkind = \"position\"\nsigma = 2.0e-5\n",
        "[measurement]\nkind = \"mixed\"\n",
    ) + &format!(
        "\n[[measurement.blocks]]\nname = \"tracker\"\nkind = \"position\"\nsigma = 2.0e-5\n\n\
         [[measurement.blocks]]\nname = \"other\"\nkind = \"{kind}\"\nsigma = 2.0e-5\nsigma_angle = 1.0e-4\n"
    )
}

/// The PUMA test setup (`puma560_dh.toml`) measured at three markers (tool points a few cm
/// apart) with `joint_sigma` and `extra` setup text appended.
pub fn puma_three_markers(joint_sigma: f64, extra: &str) -> Setup {
    let text = std::fs::read_to_string(setup_file("puma560_dh.toml"))
        .unwrap()
        .replace("joint_sigma = 0.0", &format!("joint_sigma = {joint_sigma:e}"))
        .replace("data = \"unused.csv\"", "markers = [1, 2, 3]\ndata = \"unused.csv\"")
        .replace(
            "[robot.tool]",
            "[robot.tool2]\nxyz = [0.0, 0.08, 0.1]\n\n[robot.tool3]\nxyz = [0.07, -0.05, 0.12]\n\n[robot.tool]",
        )
        + "\n"
        + extra;
    setup::parse(&text, &setup_file("markers.toml")).unwrap()
}

/// The setup with estimator `name`.
pub fn with_estimator(s: &Setup, name: &str) -> Setup {
    let mut s = s.clone();
    s.spec.options.estimator = loopcal_core::estimate::registry::find(name).unwrap();
    s
}

/// Calibrates the poses (no validation poses).
pub fn fit_poses(s: &Setup, poses: &[PoseRecord]) -> Outcome {
    calibrate(&s.spec, &Campaign::of(poses.to_vec()), None).expect("calibrates")
}

/// The same records with each marker's record on a line of its own: the untied
/// treatment, every record a measurement row of its own (its joint reading counted once
/// per marker).
pub fn untied(poses: &[PoseRecord]) -> Vec<PoseRecord> {
    poses
        .iter()
        .map(|p| PoseRecord {
            line: p.line * 4 + p.tool as u32,
            ..p.clone()
        })
        .collect()
}

/// One treatment's Monte Carlo: the z-scores (estimate - truth) / reported (a priori) std
/// of every identified parameter over the runs.
#[derive(Default)]
pub struct Scatter {
    pub z: Vec<f64>,
    /// Seconds spent in the fits.
    pub seconds: f64,
}

impl Scatter {
    /// Fits `poses` (timed), checks the fit converged with `free` parameters and adds its
    /// z-scores against `truth`; returns the fit.
    fn fit(&mut self, s: &Setup, poses: &[PoseRecord], truth: &[f64], free: usize, seed: u64) -> Outcome {
        let clock = std::time::Instant::now();
        let o = fit_poses(s, poses);
        self.seconds += clock.elapsed().as_secs_f64();
        assert!(o.solve.converged, "seed {seed}: {}", o.solve.termination);
        assert_eq!(o.free.len(), free, "seed {seed}");
        self.z.extend(o.free.iter().map(|&k| (o.estimate[k] - truth[k]) / o.std[k]));
        o
    }
}

/// `runs` seeded three-marker campaigns (60 rows, joint noise 0.3 mrad, 15 times the
/// tracker's 20 um at the reach), each fitted by `estimator` tied (rows as units) and
/// untied (every record a row of its own) with the a priori covariance, the same
/// parameters every run: (tied, untied) z-scores. `check_tied(fit, seed)` checks each
/// tied fit further.
pub fn three_marker_monte_carlo(estimator: &str, runs: usize, mut check_tied: impl FnMut(&Outcome, u64)) -> (Scatter, Scatter) {
    let s = with_estimator(&puma_three_markers(3e-4, "[method]\ncovariance = \"a-priori\"\n"), estimator);
    let opts = |seed| SimOptions {
        poses: 60,
        seed,
        ..Default::default()
    };
    let probe = fit_poses(&s, &simulate(&s.spec, &opts(1)).calibration);
    let free: Vec<String> = probe.free.iter().map(|&k| probe.layout.params[k].name.clone()).collect();
    let mut s = s;
    s.spec.options.selection = Selection::List(free.clone());
    let (mut tied, mut old) = (Scatter::default(), Scatter::default());
    for seed in 9000..9000 + runs as u64 {
        let sim = simulate(
            &s.spec,
            &SimOptions {
                perturb_only: Some(free.clone()),
                ..opts(seed)
            },
        );
        let t = tied.fit(&s, &sim.calibration, &sim.truth, free.len(), seed);
        old.fit(&s, &untied(&sim.calibration), &sim.truth, free.len(), seed);
        check_tied(&t, seed);
    }
    (tied, old)
}

/// Runs [`three_marker_monte_carlo`] and asserts the tied z-score RMS lies in `tied_rms`
/// and the untied one at least 3 standard errors above it: the z RMS over R runs, counted
/// as 4 independent parameters, has a standard error of 1/sqrt(8R). `label` names the
/// case in the printed summary.
pub fn assert_tied_matches_and_untied_understates(
    label: &str,
    estimator: &str,
    runs: usize,
    tied_rms: std::ops::RangeInclusive<f64>,
    check_tied: impl FnMut(&Outcome, u64),
) {
    let t0 = std::time::Instant::now();
    let (tied, old) = three_marker_monte_carlo(estimator, runs, check_tied);
    let (zt, zu) = (rms(&tied.z), rms(&old.z));
    eprintln!(
        "{label}, {runs} runs ({:.1} s; fits {:.2} s tied, {:.2} s untied): z RMS tied {zt:.3}, untied {zu:.3}",
        t0.elapsed().as_secs_f64(),
        tied.seconds,
        old.seconds
    );
    assert!(tied_rms.contains(&zt), "tied z RMS {zt:.3}");
    let se = 1.0 / (8.0 * runs as f64).sqrt();
    assert!(
        zu > zt + 3.0 * se,
        "untied z RMS {zu:.3} vs tied {zt:.3}: expected the double-counted joints to show"
    );
}

/// The PUMA test setup measured as poses (a known base, `a2` and `d3` identified) fitted
/// by implicit-loop, and a noise-free, unperturbed 30-pose campaign of it (seed 2).
pub fn pose_campaign_for_implicit_loop() -> (Setup, Simulated) {
    let text = uncorrectable::implicit_loop_pose_text(&std::fs::read_to_string(setup_file("puma560_dh.toml")).unwrap());
    let s = setup::parse(&text, &setup_file("eiv.toml")).unwrap();
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: 30,
            seed: 2,
            noise_free: true,
            perturb_only: Some(vec![]),
            ..Default::default()
        },
    );
    (s, sim)
}

/// A single-marker PUMA campaign (`puma560_dh.toml`, noisy joints 0.3 mrad) of `kind`
/// (`planes` planes for "plane"), `poses` poses of seed 3, fitted by `estimator`.
pub fn single_marker_campaign(kind: &str, planes: usize, poses: usize, estimator: &str) -> (Setup, Vec<PoseRecord>) {
    let text = std::fs::read_to_string(setup_file("puma560_dh.toml"))
        .unwrap()
        .replace("kind = \"position\"", &format!("kind = \"{kind}\""))
        .replace("joint_sigma = 0.0", "joint_sigma = 3.0e-4")
        + &format!("\n[method]\nestimator = \"{estimator}\"\n");
    let s = setup::parse(&text, &setup_file("eiv.toml")).unwrap();
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses,
            planes,
            seed: 3,
            ..Default::default()
        },
    );
    (s, sim.calibration)
}

/// Checks fits of `cases` (label, setup, poses) against a stored run (`tests/data/`
/// `stored`: lines "label parameter estimate std", `#` comments): every identified
/// parameter within `tolerance` of its std and every std within `tolerance` relative.
pub fn check_stored_run(stored: &str, cases: &[(&str, Setup, Vec<PoseRecord>)], tolerance: f64) {
    let text = std::fs::read_to_string(data(stored)).unwrap();
    let mut rows = text.lines().filter(|l| !l.starts_with('#'));
    for (label, s, poses) in cases {
        let o = fit_poses(s, poses);
        assert!(o.solve.converged, "{label}: {}", o.solve.termination);
        for &k in &o.free {
            let row = rows.next().unwrap_or_else(|| panic!("{label}: the stored run ends early"));
            let f: Vec<&str> = row.split_whitespace().collect();
            let name = &o.layout.params[k].name;
            assert_eq!((f[0], f[1]), (*label, name.as_str()), "{row}");
            let (est, std): (f64, f64) = (f[2].parse().unwrap(), f[3].parse().unwrap());
            assert!(
                (o.estimate[k] - est).abs() <= tolerance * std,
                "{label} {name}: {} vs stored {est}",
                o.estimate[k]
            );
            assert!(
                (o.std[k] / std - 1.0).abs() <= tolerance,
                "{label} {name}: std {} vs stored {std}",
                o.std[k]
            );
        }
    }
    assert!(rows.next().is_none(), "the stored run has more parameters than identified");
}
