//! The implicit loop method with several markers per configuration: a measurement row has
//! one joint reading, so its markers' records share one vector of joint corrections (one
//! elimination unit per row). Noise-free joints: ordinary least squares; a seeded Monte
//! Carlo: the tied standard errors match the scatter, while treating each marker's record
//! as its own pose (the joint reading counted once per marker) understates it; corrected
//! rows keep one joint vector; a configuration whose readings cannot be corrected is named.

mod support;

use loopcal_core::calibrate::Outcome;
use loopcal_core::campaign::PoseRecord;
use loopcal_core::io::setup::Setup;
use loopcal_core::sim::{simulate, SimOptions};
use support::uncorrectable::quarter_turn;
use support::{pose_campaign_for_implicit_loop, puma_three_markers, untied, with_estimator};

fn fit(s: &Setup, poses: &[PoseRecord]) -> Outcome {
    support::fit_poses(s, poses)
}

/// The simulator's rows are three records each (one per marker) sharing line, id and joint
/// reading: one configuration per row.
#[test]
fn a_rows_markers_form_one_configuration() {
    use loopcal_core::campaign::measurement_rows;
    let s = puma_three_markers(3e-4, "");
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: 20,
            seed: 5,
            ..Default::default()
        },
    );
    let c = measurement_rows(&sim.calibration);
    assert_eq!(sim.calibration.len(), 60);
    assert_eq!(c.len(), 20, "{c:?}");
    assert!(c.iter().all(|r| r.len() == 3), "{c:?}");
    assert_eq!(measurement_rows(&untied(&sim.calibration)).len(), 60);
}

/// Noise-free joints: every reading enters linearly with unit whitened covariance, so the
/// tied implicit loop method is ordinary least squares (its rows' whitening is the
/// identity, each row's three records together).
#[test]
fn with_noise_free_joints_the_tied_method_is_ordinary_least_squares() {
    let s = puma_three_markers(0.0, "");
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: 40,
            seed: 3,
            ..Default::default()
        },
    );
    let lm = fit(&s, &sim.calibration);
    let il = fit(&with_estimator(&s, "implicit-loop"), &sim.calibration);
    assert!(il.solve.converged, "{}", il.solve.termination);
    let d = support::largest_difference(&lm, &il);
    assert!(d < 1e-6, "implicit-loop differs from lm by {d:.2e} std");
    let dstd = lm.free.iter().map(|&k| (lm.std[k] / il.std[k] - 1.0).abs()).fold(0.0, f64::max);
    assert!(dstd < 1e-6, "standard errors differ by {dstd:.2e} relative");
}

/// Every tied run's corrected rows: one joint vector per row, the loops closed.
fn check_corrected_rows(t: &Outcome, seed: u64) {
    let corrected = t.solve.corrected.as_ref().expect("corrections");
    for row in corrected.chunks(3) {
        assert!(
            row.iter().all(|p| p.q == row[0].q && p.id == row[0].id),
            "seed {seed}: a row's markers disagree in their joints"
        );
    }
    let worst = support::worst_position_error(t, corrected);
    assert!(worst < 1e-9, "seed {seed}: the corrected readings leave {worst} m");
}

/// Over 30 seeded three-marker campaigns (60 rows, joint noise 0.3 mrad, 15 times the
/// tracker's 20 um at the reach), the tied estimator's a priori standard errors match its
/// Monte Carlo scatter (z-score RMS within [0.7, 1.4] over 30 runs of about 30
/// parameters); the untied treatment, which counts the one joint reading once per marker
/// (three markers a few cm apart see nearly the same joint error: up to sqrt(3) too much
/// information where the joints dominate), reports standard errors too small. The z-score
/// RMS over R = 30 runs, counted as 4 independent parameters, has a standard error of
/// 1/sqrt(8R) = 0.065: the untied one is required 3 of them above the tied one. Every tied
/// run's corrected rows are checked too.
#[test]
fn tied_standard_errors_match_the_scatter_and_untied_ones_understate_it() {
    support::assert_tied_matches_and_untied_understates("three markers", "implicit-loop", 30, 0.7..=1.4, check_corrected_rows);
}

/// corrections.csv's text: one row per measurement row, the markers' points in their own
/// columns, the shared joints once.
#[test]
fn corrections_have_one_row_per_measurement_row() {
    let s = with_estimator(&puma_three_markers(3e-4, ""), "implicit-loop");
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: 30,
            seed: 12,
            ..Default::default()
        },
    );
    let o = fit(&s, &sim.calibration);
    let corrected = o.solve.corrected.as_ref().unwrap();
    let text = loopcal_core::io::campaign::csv_text(&s, corrected);
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 31, "{text}");
    assert!(lines[0].contains("x1,y1,z1,x2,y2,z2,x3,y3,z3"), "{}", lines[0]);
    // The joints moved (noisy joints are corrected), the same for every marker of a row.
    let moved = corrected
        .iter()
        .zip(&sim.calibration)
        .map(|(c, p)| c.q.iter().zip(&p.q).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max);
    assert!(moved > 1e-5, "joint corrections of up to {moved} rad");
}

/// A configuration whose readings cannot be corrected (a pose reading a quarter turn from
/// the model's, noise-free joints; here in the second of two records of one row) is named
/// by its first record's id and line, with its records' count, not a panic.
#[test]
fn a_configuration_whose_readings_cannot_be_corrected_is_named() {
    use loopcal_core::estimate::implicit_loop::check_readings;
    let (s, sim) = pose_campaign_for_implicit_loop();
    // Every row read twice by the instrument (two records sharing line, id and joints).
    let mut poses: Vec<PoseRecord> = sim.calibration.iter().flat_map(|p| [p.clone(), p.clone()]).collect();
    let bad = &mut poses[13];
    quarter_turn(bad);
    let line = bad.line;
    // (A calibration would average the copies as repeated samples: the check itself.)
    let o = fit(&with_estimator(&s, "lm"), &sim.calibration);
    let e = check_readings(&*o.model, &o.loops, &poses, &o.estimate, &s.spec.joint_sigma).unwrap_err();
    let m = e.to_string();
    assert!(
        m.contains("pose `7` (its 2 markers' records") && m.contains("rank 11, not 12"),
        "{m}"
    );
    assert!(m.contains(&format!("line {line}")), "{m}");
    assert!(matches!(e, loopcal_core::Error::Input { .. }), "{e:?}");
}

/// The stored run: single-marker campaigns (tracker; three planes), implicit-loop's
/// estimates and standard errors, written by the estimator before configurations were tied
/// (commit 8aa118f; the tied code gave the same bits). A campaign with one record per row
/// keeps the per-pose path.
const STORED: &str = "implicit_loop/single_marker_8aa118f.txt";

/// Single-marker results are those of the estimator before tying: every identified
/// parameter within 1e-8 of its std and every std within 1e-8 relative of the stored run
/// (rounding-level agreement; the run here matched it bit for bit).
#[test]
fn single_marker_results_are_those_of_the_untied_estimator() {
    let cases: Vec<(&str, Setup, Vec<PoseRecord>)> = [("position", 0), ("plane", 3)]
        .into_iter()
        .map(|(kind, planes)| {
            let (s, poses) = support::single_marker_campaign(kind, planes, 80, "implicit-loop");
            (kind, s, poses)
        })
        .collect();
    support::check_stored_run(STORED, &cases, 1e-8);
}

/// The stored three-marker run: estimates and standard errors of the tied estimator when
/// it whitened the configurations itself and factored the dense whitened Jacobian (commit
/// e96331a), before the configurations became [`loopcal_core::problem::RowWeight`]s of
/// the block-wise problem.
const STORED_TIED: &str = "implicit_loop/three_markers_e96331a.txt";

/// Tied results are those of the dense solve: every identified parameter within 1e-6 of
/// its std (the Huber case's reweighting rounds stop at their own tolerance: 2.8e-7 std
/// here; the others agree to 2e-8) and every std within 1e-6 relative.
#[test]
fn tied_results_are_those_of_the_dense_solve() {
    use loopcal_core::sim::GrossErrors;
    let cases: Vec<(&str, Setup, Vec<PoseRecord>)> = [
        ("three-markers", "", 60, 21, None),
        (
            "three-markers-huber",
            "[method]\nloss = \"huber\"\n",
            60,
            22,
            Some(GrossErrors {
                fraction: 0.05,
                size: 5e-3,
            }),
        ),
        ("three-markers-300", "", 300, 23, None),
    ]
    .into_iter()
    .map(|(label, extra, poses, seed, outliers)| {
        let s = with_estimator(&puma_three_markers(3e-4, extra), "implicit-loop");
        let sim = simulate(
            &s.spec,
            &SimOptions {
                poses,
                seed,
                outliers,
                ..Default::default()
            },
        );
        (label, s, sim.calibration)
    })
    .collect();
    support::check_stored_run(STORED_TIED, &cases, 1e-6);
}
