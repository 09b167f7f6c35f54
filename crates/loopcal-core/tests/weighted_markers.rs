//! `weighted` with several markers per measurement row: the row has one joint reading, so
//! its markers' residuals are correlated through the shared joint noise and the row is
//! whitened as one unit (L_row L_row^T = I + J_q,row P J_q,row^T). A seeded Monte Carlo:
//! the tied standard errors match the scatter, the untied ones (every record weighted on
//! its own) understate it; the whitening checked in closed form and by central
//! differences, and through every pass of the problem; single-marker results unchanged.

mod support;

use loopcal_core::calibrate::prepare::{prepare, Prepared};
use loopcal_core::campaign::{Campaign, PoseRecord};
use loopcal_core::io::setup::Setup;
use loopcal_core::lm::LeastSquares;
use loopcal_core::model::FrameDerivatives;
use loopcal_core::problem::{input_noise_weights, CalibrationProblem};
use loopcal_core::sim::{simulate, SimOptions};
use nalgebra::{DMatrix, DVector};
use support::{puma_three_markers, with_estimator};

/// Over 30 seeded three-marker campaigns (60 rows, joint noise 0.3 mrad, 15 times the
/// tracker's 20 um at the reach) fitted by `weighted`, the tied a priori standard errors
/// match the Monte Carlo scatter: z-score RMS within [0.8, 1.25] over 30 runs of about 30
/// parameters; the untied treatment (the one joint reading counted once per marker)
/// understates it. The z-score RMS over R = 30 runs, counted as 4 independent parameters,
/// has a standard error of 1/sqrt(8R) = 0.065: the untied one is required 3 of them above
/// the tied one.
#[test]
fn tied_standard_errors_match_the_scatter_and_untied_ones_understate_it() {
    support::assert_tied_matches_and_untied_understates("weighted, three markers", "weighted", 30, 0.8..=1.25, |_, _| {});
}

/// The single-marker campaigns of the stored run: (label, setup, poses); the last one
/// large enough for the problem's parallel passes.
fn single_marker_cases() -> Vec<(&'static str, Setup, Vec<PoseRecord>)> {
    [
        ("position", "position", 0, 80),
        ("plane", "plane", 3, 80),
        ("position-400", "position", 0, 400),
    ]
    .into_iter()
    .map(|(label, kind, planes, poses)| {
        let (s, poses) = support::single_marker_campaign(kind, planes, poses, "weighted");
        (label, s, poses)
    })
    .collect()
}

/// The stored run: single-marker campaigns, `weighted`'s estimates and standard errors
/// before rows were weighted as units (commit f78713b).
const STORED: &str = "weighted/single_marker_f78713b.txt";

/// Single-marker results are those before rows were weighted as units: every identified
/// parameter within 1e-9 of its std and every std within 1e-9 relative of the stored run
/// (a row of one record is whitened by the same operations; the run matched it bit for
/// bit until the parallel passes' sums were combined in a fixed order, which moved the
/// 400-pose case by about ten units in the last place).
#[test]
fn single_marker_results_are_unchanged() {
    support::check_stored_run(STORED, &single_marker_cases(), 1e-9);
}

/// A three-marker campaign of `rows` rows (joint noise 0.3 mrad), prepared: the setup, its
/// records, the model and loops, the nominal values and every robot parameter free.
fn prepared(rows: usize) -> (Setup, Vec<PoseRecord>, Prepared) {
    let s = with_estimator(&puma_three_markers(3e-4, ""), "weighted");
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: rows,
            seed: 21,
            ..Default::default()
        },
    );
    let p = prepare(&s.spec, &Campaign::of(sim.calibration.clone()), None).unwrap();
    (s, sim.calibration, p)
}

/// The covariance I + J P J^T of a row's stacked whitened residuals for its stacked joint
/// Jacobian `jq` (rows x joints) and joint sigmas.
fn row_covariance(jq: &DMatrix<f64>, sigma: &[f64]) -> DMatrix<f64> {
    let p = DMatrix::from_diagonal(&DVector::from_iterator(sigma.len(), sigma.iter().map(|s| s * s)));
    DMatrix::identity(jq.nrows(), jq.nrows()) + jq * p * jq.transpose()
}

/// Each row's whitening factor W makes its stacked residual's covariance the identity:
/// W C W^T = I to 1e-10 with C = I + J_q,row P J_q,row^T from the closed-form joint
/// Jacobians of its records, and to 1e-6 with J_q,row from central differences of the
/// row's residuals in its one joint reading (moved in every record at once); W couples the
/// markers (its blocks below the diagonal are not zero).
#[test]
fn a_rows_whitened_residual_has_identity_covariance() {
    let (s, poses, p) = prepared(12);
    let phi = p.layout.nominal();
    let sigma = &s.spec.joint_sigma;
    let weights = input_noise_weights(&*p.model, &p.loops, &poses, &phi, sigma);
    assert_eq!(weights.len(), 12);
    let ws = p.model.workspace(&phi);
    let mut d = FrameDerivatives::for_model(&*p.model);
    let all: Vec<usize> = (0..p.layout.len()).collect();
    for w in &weights {
        assert_eq!(w.poses.len(), 3, "{:?}", w.poses);
        let records = &poses[w.poses.clone()];
        let blocks: Vec<DMatrix<f64>> = records
            .iter()
            .map(|r| {
                ws.derivatives_dirs(&r.q, r.dirs, r.tool, &mut d);
                p.loops.joint_jacobian(&phi, r, &d)
            })
            .collect();
        let jq = DMatrix::from_fn(9, sigma.len(), |i, j| blocks[i / 3][(i % 3, j)]);
        let id = DMatrix::<f64>::identity(9, 9);
        let closed = &w.factor * row_covariance(&jq, sigma) * w.factor.transpose();
        assert!((&closed - &id).amax() < 1e-10, "closed form: {:.2e}", (&closed - &id).amax());
        // Central differences of the row's unweighted residuals in its joint reading.
        let h = 1e-7;
        let residuals = |j: usize, step: f64| {
            let moved: Vec<PoseRecord> = records
                .iter()
                .map(|r| {
                    let mut r = r.clone();
                    r.q[j] += step;
                    r
                })
                .collect();
            CalibrationProblem::new(&*p.model, &p.loops, &moved, phi.clone(), all.clone()).residuals_at(&phi)
        };
        let mut fd = DMatrix::zeros(9, sigma.len());
        for j in 0..sigma.len() {
            fd.column_mut(j).copy_from(&((residuals(j, h) - residuals(j, -h)) / (2.0 * h)));
        }
        let differenced = &w.factor * row_covariance(&fd, sigma) * w.factor.transpose();
        assert!(
            (&differenced - &id).amax() < 1e-6,
            "differenced: {:.2e}",
            (&differenced - &id).amax()
        );
        let coupling = w.factor.view((3, 0), (6, 3)).amax() / w.factor.amax();
        assert!(coupling > 0.1, "the markers' rows barely coupled ({coupling:.2e})");
    }
}

/// The weighted problem's rows are the unweighted rows whitened row by row, whichever pass
/// forms them: 100 rows of three records (300 poses: the parallel ranges of 128 poses and
/// the blocks of 64 split rows) give the same residuals (also those formed with the normal
/// equations) and Jacobian as a dense whitening
/// of the unweighted Jacobian here, and the same R^T R and R^T Q^T r from the normal
/// equations and the Householder factor, and the same sums over folds, to rounding.
#[test]
fn rows_split_between_ranges_and_blocks_are_whitened_whole() {
    let (s, poses, p) = prepared(100);
    let phi = p.layout.nominal();
    let free: Vec<usize> = (0..p.layout.len()).collect();
    let plain = CalibrationProblem::new(&*p.model, &p.loops, &poses, phi.clone(), free.clone());
    let mut weighted = CalibrationProblem::new(&*p.model, &p.loops, &poses, phi.clone(), free.clone());
    weighted.weights = Some(input_noise_weights(&*p.model, &p.loops, &poses, &phi, &s.spec.joint_sigma));
    let (m, n) = (plain.num_residuals(), free.len());
    let x = plain.start();
    let (mut j0, mut j) = (DMatrix::zeros(m, n), DMatrix::zeros(m, n));
    plain.jacobian(&x, &mut j0);
    weighted.jacobian(&x, &mut j);
    let r0 = plain.residuals_at(&phi);
    let r = weighted.residuals_at(&phi);
    // The reference: each row's factor applied to its stacked rows.
    let (mut jr, mut rr) = (j0.clone(), r0.clone());
    for w in weighted.weights.as_ref().unwrap() {
        let rows = plain.rows_of(w.poses.start).start..plain.rows_of(w.poses.end - 1).end;
        let len = rows.len();
        jr.rows_mut(rows.start, len).copy_from(&(&w.factor * j0.rows(rows.start, len)));
        rr.rows_mut(rows.start, len).copy_from(&(&w.factor * r0.rows(rows.start, len)));
    }
    let rel = |a: &DMatrix<f64>, b: &DMatrix<f64>| (a - b).amax() / b.amax();
    assert!(rel(&j, &jr) < 1e-13, "Jacobian: {:.2e}", rel(&j, &jr));
    assert!((&r - &rr).amax() / rr.amax() < 1e-13, "residuals");
    // Levenberg–Marquardt's residuals, formed in the blocks' pass with the normal equations.
    let mut fused = DVector::zeros(m);
    assert!(weighted.residuals(&x, &mut fused));
    assert!((&fused - &rr).amax() / rr.amax() < 1e-13, "residuals of the fused pass");
    let gram = jr.transpose() * &jr;
    let jtr = jr.transpose() * &rr;
    for (name, (rf, qtr)) in [
        ("normal equations", weighted.data_factor_at(&phi, &r)),
        ("Householder", weighted.householder_factor_at(&phi, &r)),
    ] {
        let e = rel(&(rf.transpose() * &rf), &gram);
        assert!(e < 1e-9, "{name}: R^T R off by {e:.2e}");
        let e = (rf.transpose() * qtr - &jtr).amax() / jtr.amax();
        assert!(e < 1e-9, "{name}: R^T Q^T r off by {e:.2e}");
    }
    let folds = weighted.fold_normal_equations(&phi, 3, &|i| (i / 7) % 3);
    let total = folds.iter().fold(DMatrix::zeros(n, n), |a, f| a + &f.gram);
    assert!(rel(&total, &gram) < 1e-12, "folds' Gram: {:.2e}", rel(&total, &gram));
    let rtr: f64 = folds.iter().map(|f| f.rtr).sum();
    assert!((rtr / rr.norm_squared() - 1.0).abs() < 1e-12, "folds' r^T r");
}
