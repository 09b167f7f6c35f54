//! The assembled calibration problem: the streaming triangular factor against the full
//! Jacobian, and the whole stacked Jacobian (chain rule through the robot, the blocks' own
//! parameters, input-noise weights, priors) against central differences of the residuals.

mod support;

use std::sync::Arc;

use loopcal_core::analysis::identifiability::{select_with_bounds, DEFAULT_TOLERANCE};
use loopcal_core::calibrate::prepare::{prepare, Prepared};
use loopcal_core::campaign::Campaign;
use loopcal_core::io::setup;
use loopcal_core::lm::LeastSquares;
use loopcal_core::problem::{input_noise_weights, CalibrationProblem, Prior};
use loopcal_core::sim::{simulate, SimOptions};
use nalgebra::{DMatrix, DVector};

/// A PUMA campaign mixing a tracker, two planes and a peg in a hole, with noisy joints.
fn mixed() -> setup::Setup {
    let text = std::fs::read_to_string(support::setup_file("puma560_dh.toml"))
        .unwrap()
        .replace("joint_sigma = 0.0", "joint_sigma = 5.0e-5")
        .replace(
            "[measurement]\nkind = \"position\"\nsigma = 2.0e-5\n",
            "[measurement]\nkind = \"mixed\"\n",
        )
        + "\n[[measurement.blocks]]\nname = \"tracker\"\nkind = \"position\"\nsigma = 2.0e-5\n\n\
           [[measurement.blocks]]\nname = \"table\"\nkind = \"plane\"\nsigma = 2.0e-5\n\n\
           [[measurement.blocks]]\nname = \"peg\"\nkind = \"line-orientation\"\nsigma = 2.0e-5\nsigma_angle = 1.0e-4\n";
    setup::parse(&text, &support::setup_file("mixed.toml")).unwrap()
}

#[test]
fn assembled_jacobian_matches_central_differences() {
    let s = mixed();
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: 45,
            planes: 2,
            seed: 4,
            ..Default::default()
        },
    );
    let calib = Campaign::of(sim.calibration);
    let p = prepare(&s.spec, &calib, None).unwrap();
    let phi = p.layout.nominal();
    // Every robot parameter and every block parameter free.
    let free: Vec<usize> = (0..p.layout.len()).collect();
    let model = Arc::clone(&p.model);
    let mut problem = CalibrationProblem::new(&*model, &p.loops, &calib.poses, phi.clone(), free.clone());
    problem.weights = Some(input_noise_weights(&*model, &p.loops, &calib.poses, &phi, &s.spec.joint_sigma));
    problem.priors = vec![
        Prior {
            index: 8,
            centre: 0.1,
            sigma: 0.01,
        },
        Prior {
            index: p.layout.len() - 1,
            centre: 0.0,
            sigma: 0.5,
        },
    ];
    let x = problem.start();
    let mut j = DMatrix::zeros(problem.num_residuals(), free.len());
    problem.jacobian(&x, &mut j);
    // Large enough that rounding of the (large, whitened) residuals does not dominate.
    // Large enough that rounding of the (large, whitened) residuals does not dominate.
    let h = 1e-5;
    let mut worst: f64 = 0.0;
    for c in 0..free.len() {
        let (mut a, mut b) = (x.clone(), x.clone());
        a[c] += h;
        b[c] -= h;
        let (mut ra, mut rb) = (DVector::zeros(problem.num_residuals()), DVector::zeros(problem.num_residuals()));
        assert!(problem.residuals(&a, &mut ra) && problem.residuals(&b, &mut rb));
        let fd = (ra - rb) / (2.0 * h);
        let err = (&fd - j.column(c)).norm() / (1.0 + fd.norm());
        worst = worst.max(err);
        assert!(err < 1e-5, "{}: relative error {err}", p.layout.params[c].name);
    }
    eprintln!("{} parameters, worst relative column error {worst:.2e}", free.len());
    // Each kind contributes rows with its own parameters.
    for b in &p.loops.blocks[1..] {
        assert!(!b.own.is_empty(), "{}", b.name);
    }
}

/// A campaign of `poses` simulated poses (the default seed) of the PUMA example's setup,
/// prepared for calibration.
fn prepared_puma(poses: usize) -> (Campaign, Prepared) {
    let s = setup::parse(
        include_str!("../../../examples/puma560/setup.toml"),
        std::path::Path::new("examples/puma560/setup.toml"),
    )
    .unwrap();
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses,
            ..Default::default()
        },
    );
    let calib = Campaign::of(sim.calibration);
    let prepared = prepare(&s.spec, &calib, None).unwrap();
    (calib, prepared)
}

/// The streaming factor reproduces the normal-equation quantities of the full Jacobian
/// (R^T R = J^T J, R^T Q^T r = J^T r), with and without priors, serial and parallel.
#[test]
fn streaming_factor_matches_the_full_jacobian() {
    for poses in [30, 700] {
        let (calib, prepared) = prepared_puma(poses);
        let free: Vec<usize> = (6..20).collect();
        let mut p = CalibrationProblem::new(
            &*prepared.model,
            &prepared.loops,
            &calib.poses,
            prepared.layout.nominal(),
            free.clone(),
        );
        p.priors = vec![
            Prior {
                index: free[2],
                centre: 0.1,
                sigma: 0.01,
            },
            Prior {
                index: free[5],
                centre: -0.2,
                sigma: 0.05,
            },
        ];
        let x = p.start();
        let mut r = DVector::zeros(p.num_residuals());
        assert!(p.residuals(&x, &mut r));
        let mut j = DMatrix::zeros(p.num_residuals(), free.len());
        p.jacobian(&x, &mut j);
        let (rf, qtr) = p.r_factor(&x, &r).unwrap();
        let jtj = j.transpose() * &j;
        let rtr = rf.transpose() * &rf;
        assert!((&jtj - &rtr).norm() < 1e-9 * jtj.norm(), "{poses} poses");
        let jtr = j.transpose() * &r;
        assert!((jtr - rf.transpose() * qtr).norm() < 1e-9 * (j.norm() * r.norm()));
        // J v formed block by block.
        let v = DVector::from_fn(free.len(), |i, _| (i as f64).cos());
        let jv = p.jacobian_times(&p.full(&x), &v);
        assert!((jv - j.rows(0, p.pose_rows()) * &v).norm() < 1e-12 * (1.0 + j.norm()));
    }
}

/// The normal-equation factor (taken when the scaled J^T J is well conditioned) gives the
/// Householder factor's least-squares step and normal matrix; a rank-deficient J (a
/// repeated column) is refused and gets the Householder factor itself.
#[test]
fn normal_equation_factor_agrees_with_householder_and_refuses_rank_deficiency() {
    let (calib, prepared) = prepared_puma(400);
    let free: Vec<usize> = (6..20).collect();
    let p = CalibrationProblem::new(
        &*prepared.model,
        &prepared.loops,
        &calib.poses,
        prepared.layout.nominal(),
        free.clone(),
    );
    let phi = p.full(&p.start());
    let r = p.residuals_at(&phi);
    let (rn, qn) = p.data_factor_at(&phi, &r);
    let (rh, qh) = p.householder_factor_at(&phi, &r);
    // Normal-equation R has a positive diagonal; Householder's need not.
    assert!((0..free.len()).all(|k| rn[(k, k)] > 0.0), "the normal-equation path was taken");
    let (gn, gh) = (rn.transpose() * &rn, rh.transpose() * &rh);
    assert!((&gn - &gh).norm() < 1e-10 * gh.norm());
    let xn = rn.solve_upper_triangular(&qn).unwrap();
    let xh = rh.solve_upper_triangular(&qh).unwrap();
    assert!((&xn - &xh).norm() < 1e-8 * xh.norm(), "{} vs {}", xn.norm(), xh.norm());
    // A repeated column: refused, so the factor is the Householder one exactly.
    let mut twice = free.clone();
    twice.push(free[3]);
    let q = CalibrationProblem::new(&*prepared.model, &prepared.loops, &calib.poses, prepared.layout.nominal(), twice);
    let (ra, _) = q.data_factor_at(&phi, &r);
    let (rb, _) = q.householder_factor_at(&phi, &r);
    assert_eq!(ra, rb);
}

/// The Gram square root used for rank decisions has the Householder factor's column inner
/// products, and on candidates that are rank-deficient together (every DH parameter, base
/// and tool of the PUMA, whose d2/d3 and base/first-joint directions coincide) it keeps
/// and drops the same parameters, with the same combinations to 1e-6.
#[test]
fn gram_root_makes_the_householder_factors_rank_decisions() {
    let (calib, prepared) = prepared_puma(300);
    let all: Vec<usize> = (0..prepared.layout.len()).collect();
    let p = CalibrationProblem::new(
        &*prepared.model,
        &prepared.loops,
        &calib.poses,
        prepared.layout.nominal(),
        all.clone(),
    );
    let phi = prepared.layout.nominal();
    let root = p.gram_root_at(&phi);
    let (rh, _) = p.householder_factor_at(&phi, &DVector::zeros(p.pose_rows()));
    let (gs, gh) = (root.transpose() * &root, rh.transpose() * &rh);
    assert!((&gs - &gh).norm() < 1e-12 * gh.norm(), "{}", (&gs - &gh).norm() / gh.norm());
    let max_std = vec![f64::INFINITY; all.len()];
    let a = select_with_bounds(&root, DEFAULT_TOLERANCE, &max_std);
    let b = select_with_bounds(&rh, DEFAULT_TOLERANCE, &max_std);
    assert!(!b.dropped.is_empty(), "the candidates are rank-deficient together");
    assert_eq!(a.kept, b.kept);
    assert_eq!(a.dropped.len(), b.dropped.len());
    for (x, y) in a.dropped.iter().zip(&b.dropped) {
        assert_eq!(x.candidate, y.candidate);
        for (&(cx, vx), &(cy, vy)) in x.combination.iter().zip(&y.combination) {
            assert_eq!(cx, cy);
            assert!((vx - vy).abs() < 1e-6 * (1.0 + vy.abs()), "{vx} vs {vy}");
        }
    }
}

/// The parameters the rank test keeps at nominal values (a well-conditioned set: its
/// factor comes from the normal equations of the fused pass).
fn kept_at_nominal(calib: &Campaign, prepared: &Prepared) -> Vec<usize> {
    let all: Vec<usize> = (0..prepared.layout.len()).collect();
    let phi = prepared.layout.nominal();
    let probe = CalibrationProblem::new(&*prepared.model, &prepared.loops, &calib.poses, phi.clone(), all.clone());
    let kept = select_with_bounds(&probe.gram_root_at(&phi), DEFAULT_TOLERANCE, &vec![f64::INFINITY; all.len()]).kept;
    kept.iter().map(|&c| all[c]).collect()
}

/// The rank test's pass (all parameters) primes a fit of a subset at the same point: its
/// first evaluation makes no pass of its own and gives the residuals and the factor an
/// unprimed problem computes; a pass at another point, or for a problem with other
/// weights, is not used (the problem makes its own pass) and changes nothing.
#[test]
fn a_rank_test_pass_serves_a_fit_at_its_point_only() {
    let (calib, prepared) = prepared_puma(300);
    let all: Vec<usize> = (0..prepared.layout.len()).collect();
    let phi = prepared.layout.nominal();
    let free: Vec<usize> = kept_at_nominal(&calib, &prepared).into_iter().skip(1).collect();
    let problem = |phi: &[f64]| CalibrationProblem::new(&*prepared.model, &prepared.loops, &calib.poses, phi.to_vec(), free.clone());
    let pass_at = |phi: &[f64]| {
        let probe = CalibrationProblem::new(&*prepared.model, &prepared.loops, &calib.poses, phi.to_vec(), all.clone());
        let (root, pass) = probe.gram_root_and_pass_at(phi);
        assert_eq!(root, probe.gram_root_at(phi), "the same root with its pass kept");
        pass
    };
    // (residuals, factor, passes made) of the first evaluation and factor at the start.
    let first = |p: &CalibrationProblem| {
        let x = p.start();
        let mut r = DVector::zeros(p.num_residuals());
        assert!(p.residuals(&x, &mut r));
        let (rf, qtr) = p.r_factor(&x, &r).unwrap();
        (r, rf, qtr, p.passes())
    };
    let (r0, rf0, q0, passes0) = first(&problem(&phi));
    assert_eq!(passes0, 1, "one fused pass for the residuals and the factor");
    let primed = problem(&phi);
    primed.prime(pass_at(&phi));
    let (r1, rf1, q1, passes1) = first(&primed);
    assert_eq!(passes1, 0, "the rank test's pass served the first evaluation");
    assert_eq!(r1, r0);
    assert!((&rf1 - &rf0).norm() < 1e-12 * rf0.norm() && (&q1 - &q0).norm() < 1e-12 * q0.norm());
    // Only the first evaluation: the next one makes its pass.
    let mut r = DVector::zeros(primed.num_residuals());
    assert!(primed.residuals(&primed.start(), &mut r));
    assert_eq!(primed.passes(), 1);
    // Another point: not used.
    let mut moved = phi.clone();
    moved[free[0]] += 1e-9;
    let elsewhere = problem(&phi);
    elsewhere.prime(pass_at(&moved));
    let (r2, rf2, _, passes2) = first(&elsewhere);
    assert_eq!((passes2, &r2, &rf2), (1, &r0, &rf0));
    // Other weights (robust ones): not used.
    let mut robust = problem(&phi);
    robust.robust = Some(vec![0.5; calib.poses.len()]);
    robust.prime(pass_at(&phi));
    let (r3, _, _, passes3) = first(&robust);
    assert_eq!(passes3, 1);
    assert!((r3 - r0 * 0.5).norm() < 1e-15 * r.norm());
}

/// A fit given the cross-validation's folds sums their normal equations in its final pass:
/// the same sums as the folds' own pass about the estimate (to rounding), with no pass more
/// than the fit without them, and the same iterates bit for bit.
#[test]
fn a_fits_final_pass_sums_the_folds() {
    use loopcal_core::calibrate::cross_validation::fold_of_each;
    use loopcal_core::lm::{levenberg_marquardt, LmOptions};
    use loopcal_core::problem::Folds;
    let (calib, prepared) = prepared_puma(300);
    let phi = prepared.layout.nominal();
    let free = kept_at_nominal(&calib, &prepared);
    let (of_pose, count) = fold_of_each(&calib.poses);
    let fit = |folds: bool| {
        let mut p = CalibrationProblem::new(&*prepared.model, &prepared.loops, &calib.poses, phi.clone(), free.clone());
        if folds {
            p.sum_folds = Some(std::sync::Arc::new(Folds {
                of_pose: of_pose.clone(),
                count,
            }));
        }
        let lm = levenberg_marquardt(&p, &p.start(), &LmOptions::default());
        assert!(lm.termination.converged(), "{}", lm.termination.describe());
        let sums = p.take_final_folds(&p.full(&lm.x));
        let at = p.full(&lm.x);
        (lm.x, p.passes(), sums, at)
    };
    let (x0, passes0, none, _) = fit(false);
    assert!(none.is_none());
    let (x1, passes1, sums, at) = fit(true);
    assert_eq!(x1, x0, "the same iterates");
    assert_eq!(passes1, passes0, "no pass more");
    let sums = sums.expect("the final pass summed the folds");
    let plain = CalibrationProblem::new(&*prepared.model, &prepared.loops, &calib.poses, at.clone(), free.clone());
    let direct = plain.fold_normal_equations(&at, count, &|i| of_pose[i]);
    assert_eq!(sums.len(), direct.len());
    for (a, b) in sums.iter().zip(&direct) {
        assert_eq!(a.rows, b.rows);
        assert!((&a.gram - &b.gram).norm() <= 1e-12 * b.gram.norm());
        assert!((&a.jtr - &b.jtr).norm() <= 1e-12 * (b.jtr.norm() + b.gram.norm().sqrt()));
        assert!((a.rtr - b.rtr).abs() <= 1e-12 * b.rtr);
    }
}
