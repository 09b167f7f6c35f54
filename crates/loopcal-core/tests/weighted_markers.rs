//! `weighted` with several markers per measurement row: the row has one joint reading, so
//! its markers' residuals are correlated through the shared joint noise and the row is
//! whitened as one unit (L_row L_row^T = I + J_q,row P J_q,row^T). A seeded Monte Carlo:
//! the tied standard errors match the scatter, the untied ones (every record weighted on
//! its own) understate it; the whitening checked in closed form and by central
//! differences, and through every pass of the problem; single-marker results unchanged.

mod support;

use loopcal_core::calibrate::prepare::{prepare, Prepared};
use loopcal_core::calibrate::{Outcome, Selection};
use loopcal_core::campaign::{Campaign, PoseRecord};
use loopcal_core::io::setup::Setup;
use loopcal_core::lm::LeastSquares;
use loopcal_core::model::FrameDerivatives;
use loopcal_core::problem::{input_noise_weights, CalibrationProblem};
use loopcal_core::sim::{simulate, SimOptions};
use nalgebra::{DMatrix, DVector};
use support::{fit_poses, puma_three_markers, untied, with_estimator};

/// One treatment's Monte Carlo: the z-scores (estimate - truth) / reported (a priori) std
/// of every identified parameter over the runs.
#[derive(Default)]
struct Scatter {
    z: Vec<f64>,
    /// Seconds spent in the fits.
    seconds: f64,
}

impl Scatter {
    fn add(&mut self, o: &Outcome, truth: &[f64], free: usize, seed: u64) {
        assert!(o.solve.converged, "seed {seed}: {}", o.solve.termination);
        assert_eq!(o.free.len(), free, "seed {seed}");
        self.z.extend(o.free.iter().map(|&k| (o.estimate[k] - truth[k]) / o.std[k]));
    }
}

/// `runs` seeded three-marker campaigns (60 rows, joint noise 0.3 mrad, 15 times the
/// tracker's 20 um at the reach), each fitted by `weighted` tied (rows as units) and
/// untied (every record a row of its own) with the a priori covariance, the same
/// parameters every run: (tied, untied) z-scores.
fn monte_carlo(runs: usize) -> (Scatter, Scatter) {
    let s = with_estimator(&puma_three_markers(3e-4, "[method]\ncovariance = \"a-priori\"\n"), "weighted");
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
        let clock = std::time::Instant::now();
        let t = fit_poses(&s, &sim.calibration);
        tied.seconds += clock.elapsed().as_secs_f64();
        tied.add(&t, &sim.truth, free.len(), seed);
        let clock = std::time::Instant::now();
        let u = fit_poses(&s, &untied(&sim.calibration));
        old.seconds += clock.elapsed().as_secs_f64();
        old.add(&u, &sim.truth, free.len(), seed);
    }
    (tied, old)
}

/// The tied a priori standard errors match the Monte Carlo scatter: z-score RMS within
/// [0.8, 1.25] over 30 runs of about 30 parameters; the untied treatment (the one joint
/// reading counted once per marker) understates it. The z-score RMS over R = 30 runs,
/// counted as 4 independent parameters, has a standard error of 1/sqrt(8R) = 0.065: the
/// untied one is required 3 of them above the tied one.
#[test]
fn tied_standard_errors_match_the_scatter_and_untied_ones_understate_it() {
    let t0 = std::time::Instant::now();
    let (tied, old) = monte_carlo(30);
    let (zt, zu) = (support::rms(&tied.z), support::rms(&old.z));
    eprintln!(
        "weighted, three markers, 30 runs ({:.1} s; fits {:.2} s tied, {:.2} s untied): z RMS tied {zt:.3}, untied {zu:.3}",
        t0.elapsed().as_secs_f64(),
        tied.seconds,
        old.seconds
    );
    assert!((0.8..=1.25).contains(&zt), "tied z RMS {zt:.3}");
    let se = 1.0 / (8.0f64 * 30.0).sqrt();
    assert!(
        zu > zt + 3.0 * se,
        "untied z RMS {zu:.3} vs tied {zt:.3}: expected the double-counted joints to show"
    );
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
/// parameter within 1e-12 of its std and every std within 1e-12 relative of the stored run
/// (a row of one record is whitened by the same operations; the run here matched it bit
/// for bit).
#[test]
fn single_marker_results_are_unchanged() {
    support::check_stored_run(STORED, &single_marker_cases(), 1e-12);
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
