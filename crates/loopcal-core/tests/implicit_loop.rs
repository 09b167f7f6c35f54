//! The implicit loop method (`implicit-loop`, seed 000, section 5.2): with noise-free
//! joints it is ordinary least squares; its derivatives against central differences; a
//! seeded Monte Carlo where joint noise dominates (its scatter, bias and standard errors);
//! its corrected readings; a pose whose readings cannot be corrected is named.

mod support;

use loopcal_core::calibrate::{calibrate, Outcome};
use loopcal_core::campaign::Campaign;
use loopcal_core::io::setup::{self, Setup};
use loopcal_core::sim::{simulate, SimOptions, Simulated};
use support::uncorrectable::quarter_turn;
use support::{pose_campaign_for_implicit_loop, setup_file};

/// The PUMA 560 test setup as `kind` with `joint_sigma` and `extra` setup text appended.
fn puma(kind: &str, joint_sigma: f64, extra: &str) -> Setup {
    let text = std::fs::read_to_string(setup_file("puma560_dh.toml"))
        .unwrap()
        .replace("kind = \"position\"", &format!("kind = \"{kind}\""))
        .replace("joint_sigma = 0.0", &format!("joint_sigma = {joint_sigma:e}"))
        + "\n"
        + extra;
    setup::parse(&text, &setup_file("eiv.toml")).unwrap()
}

/// The same setup with another estimator.
fn with_estimator(s: &Setup, name: &str) -> Setup {
    let mut s = s.clone();
    s.spec.options.estimator = loopcal_core::estimate::registry::find(name).unwrap();
    s
}

fn fit(s: &Setup, sim: &Simulated) -> Outcome {
    calibrate(&s.spec, &Campaign::of(sim.calibration.clone()), None).expect("calibrates")
}

/// Noise-free joints: every reading enters linearly with unit whitened covariance, so the
/// implicit loop method is ordinary least squares (position: the tracker's point; plane:
/// the constraint's equation error); with priors too, and priors so wide they add nothing
/// leave the plain fit.
#[test]
fn with_noise_free_joints_it_is_ordinary_least_squares() {
    for (kind, planes) in [("position", 0), ("plane", 3)] {
        for priors in ["", "[priors]\nsigma_length = 1.0e-3\nsigma_angle = 1.0e-3\n"] {
            let s = puma(kind, 0.0, priors);
            let sim = simulate(
                &s.spec,
                &SimOptions {
                    poses: 80,
                    planes,
                    seed: 3,
                    ..Default::default()
                },
            );
            let lm = fit(&s, &sim);
            let il = fit(&with_estimator(&s, "implicit-loop"), &sim);
            assert!(il.solve.converged, "{kind}: {}", il.solve.termination);
            let d = support::largest_difference(&lm, &il);
            eprintln!("{kind} {priors:?}: largest difference {d:.2e} std");
            assert!(d < 1e-6, "{kind} {priors:?}: implicit-loop differs from lm by {d:.2e} std");
            let dstd = lm.free.iter().map(|&k| (lm.std[k] / il.std[k] - 1.0).abs()).fold(0.0, f64::max);
            assert!(dstd < 1e-6, "{kind}: standard errors differ by {dstd:.2e} relative");
        }
    }
}

/// The kinds checked below, with setup text they need beyond the PUMA's.
const KINDS: [&str; 12] = [
    "position",
    "pose",
    "pose5",
    "plane",
    "distance",
    "ballbar",
    "line",
    "point",
    "line-orientation",
    "hinge",
    "rigid",
    "theodolite",
];

/// A PUMA setup of `kind` (with sigma_angle for kinds with angular rows).
fn puma_kind(kind: &str, joint_sigma: f64) -> Setup {
    let text = std::fs::read_to_string(setup_file("puma560_dh.toml"))
        .unwrap()
        .replace("kind = \"position\"", &format!("kind = \"{kind}\""))
        .replace("joint_sigma = 0.0", &format!("joint_sigma = {joint_sigma:e}\nsigma_angle = 1.0e-4"));
    setup::parse(&text, &setup_file("eiv.toml")).unwrap_or_else(|e| panic!("{kind}: {e}"))
}

/// The constraint's Jacobian in the scaled corrections, J_y = [J_q S_q, J_x S_x, -I], of
/// every kind against central differences of g(y) = f(x + S y, phi) - y_e, at corrections
/// of about a sigma. The reading's columns are df/dx at the corrected reading: exact where
/// the kind's retraction is a sum (points, lengths, angles), and within the rotation
/// correction's angle (relative) where it composes rotations (`pose`, `pose5`: the tangent
/// coordinates at the corrected reading against the measured one's, module documentation).
#[test]
fn the_reading_jacobian_matches_central_differences_for_every_kind() {
    use loopcal_core::estimate::implicit_loop::{correction_len, linearise};
    use loopcal_core::model::FrameDerivatives;
    use loopcal_core::sim::{draw, nominal_loops, Configurations};
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
    for kind in KINDS {
        let s = puma_kind(kind, 2e-4);
        let (model, mut layout) = s.spec.robot.build();
        let mut phi = layout.nominal();
        let loops = nominal_loops(&s.spec, &*model, &mut layout, &mut phi, 2, &mut rng);
        let poses = draw(&s.spec, &*model, &loops, &phi, Configurations::Random(4), true, &mut rng);
        assert!(!poses.is_empty(), "{kind}: no pose drawn");
        let ws = model.workspace(&phi);
        let mut d = FrameDerivatives::for_model(&*model);
        let sigma = &s.spec.joint_sigma;
        for pose in &poses {
            let m = correction_len(&loops, pose);
            let y: Vec<f64> = (0..m).map(|j| 0.7 * ((j as f64) * 1.3 + 0.4).sin()).collect();
            let lin = linearise(&*ws, &loops, pose, sigma, &y, &mut d);
            let b = loops.block(pose);
            let n = pose.q.len();
            let rotation: f64 = b
                .kind
                .reading_noise()
                .iter()
                .enumerate()
                // (Kinds whose reading carries an orientation compose rotations.)
                .filter(|(_, q)| b.kind.flags().orientation && **q == loopcal_core::params::Quantity::Angle)
                .map(|(j, q)| (b.noise.of(*q) * y[n + j]).powi(2))
                .sum::<f64>()
                .sqrt();
            assert_eq!(lin.jy.shape(), (loops.block(pose).equations(), m), "{kind}");
            let h = 1e-4;
            for j in 0..m {
                let (mut yp, mut ym) = (y.clone(), y.clone());
                yp[j] += h;
                ym[j] -= h;
                let gp = linearise(&*ws, &loops, pose, sigma, &yp, &mut d).g;
                let gm = linearise(&*ws, &loops, pose, sigma, &ym, &mut d).g;
                for i in 0..lin.g.len() {
                    let fd = (gp[i] - gm[i]) / (2.0 * h);
                    let an = lin.jy[(i, j)];
                    let column = lin.jy.column(j).norm();
                    assert!(
                        (fd - an).abs() < 1e-6 * an.abs().max(1.0) + 2.0 * rotation * column,
                        "{kind} pose {} row {i} correction {j}: analytic {an}, central difference {fd}",
                        pose.id
                    );
                }
            }
        }
    }
}

/// The tracker's loop as an implicit orthogonal distance regression for [`loopcal_core::odr`]:
/// inputs (q1..q6, x, y, z), constraint p(q; phi) - p_m (m), parameters the free ones.
struct TrackerLoop<'a> {
    model: &'a dyn loopcal_core::model::Kinematics,
    phi: Vec<f64>,
    free: Vec<usize>,
}

impl loopcal_core::odr::OdrModel for TrackerLoop<'_> {
    fn num_params(&self) -> usize {
        self.free.len()
    }
    fn input_dim(&self) -> usize {
        9
    }
    fn output_dim(&self) -> usize {
        3
    }
    fn value(&self, beta: &[f64], x: &[f64], out: &mut [f64]) -> bool {
        let mut phi = self.phi.clone();
        for (c, &k) in self.free.iter().enumerate() {
            phi[k] = beta[c];
        }
        let p = self.model.tool_frame(&phi, &x[..6], 0).translation.vector;
        for i in 0..3 {
            out[i] = p[i] - x[6 + i];
        }
        true
    }
}

/// The maximum-likelihood estimate, found independently: the library's implicit orthogonal
/// distance regression (ODRPACK's implicit form, each observation projected onto its
/// constraint surface, derivatives by central differences) on the same tracker campaign
/// with noisy joints reaches the implicit-loop estimate and the same corrected readings;
/// `weighted` (first order in the joint noise) lies farther from it.
#[test]
fn it_is_the_maximum_likelihood_estimate_of_an_independent_odr_fit() {
    use loopcal_core::odr::{fit as odr_fit, Observations, OdrOptions};
    let s = puma("position", 3e-4, "");
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: 60,
            seed: 21,
            ..Default::default()
        },
    );
    let il = fit(&with_estimator(&s, "implicit-loop"), &sim);
    let w = fit(&with_estimator(&s, "weighted"), &sim);
    assert!(il.solve.converged, "{}", il.solve.termination);
    let poses = &sim.calibration;
    let x = nalgebra::DMatrix::from_fn(
        poses.len(),
        9,
        |i, j| if j < 6 { poses[i].q[j] } else { poses[i].reading.values[j - 6] },
    );
    let mut obs = Observations::implicit(x).unwrap();
    let sigma = s.spec.blocks[0].noise.sigma;
    let sigmas: Vec<f64> = s.spec.joint_sigma.iter().cloned().chain([sigma; 3]).collect();
    for i in 0..poses.len() {
        obs.set_input_sigmas(i, &sigmas).unwrap();
    }
    let odr = TrackerLoop {
        model: &*il.model,
        phi: il.estimate.clone(),
        free: il.free.clone(),
    };
    // From the weighted estimate, so that the ODR solver has its own way to go.
    let beta0: Vec<f64> = il.free.iter().map(|&k| w.estimate[k]).collect();
    let f = odr_fit(&odr, &obs, &beta0, &OdrOptions::default()).unwrap();
    assert!(f.converged(), "{:?}", f.termination);
    let (mut d_il, mut d_w) = (0.0f64, 0.0f64);
    for (c, &k) in il.free.iter().enumerate() {
        d_il = d_il.max((il.estimate[k] - f.beta[c]).abs() / il.std[k]);
        d_w = d_w.max((w.estimate[k] - f.beta[c]).abs() / il.std[k]);
    }
    eprintln!("largest difference from the ODR fit: implicit-loop {d_il:.2e} std, weighted {d_w:.2e} std");
    assert!(d_il < 1e-4, "implicit-loop differs from the ML estimate by {d_il:.2e} std");
    assert!(d_w > 10.0 * d_il, "weighted ({d_w:.2e} std) should be farther from the ML estimate");
    // The corrected readings are the ODR's x + delta.
    let corrected = il.solve.corrected.as_ref().expect("corrections");
    for (i, c) in corrected.iter().enumerate() {
        for (j, s) in sigmas.iter().enumerate() {
            let v = if j < 6 { c.q[j] } else { c.reading.values[j - 6] };
            let want = obs_x(poses, i, j) + f.delta[(i, j)];
            assert!((v - want).abs() < 1e-3 * s, "pose {i} input {j}: {v} vs ODR {want}");
        }
    }
}

fn obs_x(poses: &[loopcal_core::campaign::PoseRecord], i: usize, j: usize) -> f64 {
    if j < 6 {
        poses[i].q[j]
    } else {
        poses[i].reading.values[j - 6]
    }
}

/// One estimator's Monte Carlo: per identified parameter the errors (estimate - truth) and
/// reported (a priori) standard errors over the runs, and the variance factors.
#[derive(Default, Clone)]
struct Scatter {
    errors: Vec<Vec<f64>>,
    std: Vec<Vec<f64>>,
    variance_factor: Vec<f64>,
}

const MC_ESTIMATORS: [&str; 3] = ["lm", "weighted", "implicit-loop"];

/// `runs` seeded campaigns of `kind` (joint noise 0.3 mrad, 15 times the tracker's 20 um
/// at the PUMA's reach), each calibrated by the three estimators with the a priori
/// covariance, the same parameters every run (the probe's, with a constraint loop's scale
/// reference held and not perturbed).
fn monte_carlo(kind: &str, planes: usize, runs: usize) -> Vec<Scatter> {
    let s = puma(kind, 3e-4, "[method]\ncovariance = \"a-priori\"\n");
    let opts = |seed| SimOptions {
        poses: 150,
        planes,
        seed,
        ..Default::default()
    };
    let probe = fit(&s, &simulate(&s.spec, &opts(1)));
    let free: Vec<String> = probe.free.iter().map(|&k| probe.layout.params[k].name.clone()).collect();
    let mut s = s;
    let reference = probe.unidentifiable.iter().filter(|u| u.reason.contains("scale reference"));
    let listed = free
        .iter()
        .cloned()
        .chain(reference.map(|u| probe.layout.params[u.index].name.clone()));
    s.spec.options.selection = loopcal_core::calibrate::Selection::List(listed.collect());
    let mut out = vec![Scatter::default(); MC_ESTIMATORS.len()];
    let (mut done, mut seed, mut redrawn) = (0, 7000, 0);
    while done < runs {
        seed += 1;
        let sim = simulate(
            &s.spec,
            &SimOptions {
                perturb_only: Some(free.clone()),
                ..opts(seed)
            },
        );
        let data = Campaign::of(sim.calibration.clone());
        // A campaign whose constraint the simulator could reach too rarely to fix its
        // geometry, or where the rank test dropped a listed parameter, is drawn again.
        let fits: Result<Vec<Outcome>, _> = MC_ESTIMATORS
            .iter()
            .map(|name| calibrate(&with_estimator(&s, name).spec, &data, None))
            .collect();
        let Some(fits) = fits.ok().filter(|f| f.iter().all(|o| o.free.len() == free.len())) else {
            redrawn += 1;
            assert!(redrawn <= runs, "{kind}: {redrawn} campaigns redrawn");
            continue;
        };
        done += 1;
        for (m, o) in out.iter_mut().zip(fits) {
            assert!(o.solve.converged, "{kind} seed {seed} {}: {}", o.estimator, o.solve.termination);
            m.errors.resize(free.len(), Vec::new());
            m.std.resize(free.len(), Vec::new());
            for (c, &k) in o.free.iter().enumerate() {
                m.errors[c].push(o.estimate[k] - sim.truth[k]);
                m.std[c].push(o.std[k]);
            }
            m.variance_factor.push(o.covariance.variance_factor);
        }
    }
    out
}

/// Geometric mean over the parameters of the ratio of the RMS errors of `a` and `b`.
fn scatter_ratio(a: &Scatter, b: &Scatter) -> f64 {
    let n = a.errors.len();
    ((0..n)
        .map(|c| (support::rms(&a.errors[c]) / support::rms(&b.errors[c])).ln())
        .sum::<f64>()
        / n as f64)
        .exp()
}

/// RMS over runs and parameters of (estimate - truth) / reported std.
fn z_rms(m: &Scatter) -> f64 {
    let z: Vec<f64> = m
        .errors
        .iter()
        .zip(&m.std)
        .flat_map(|(e, s)| e.iter().zip(s).map(|(e, s)| e / s))
        .collect();
    support::rms(&z)
}

/// The largest |mean error| over the parameters in Monte Carlo standard errors
/// (RMS error / sqrt(runs)).
fn largest_bias(m: &Scatter) -> f64 {
    let runs = m.errors[0].len() as f64;
    m.errors
        .iter()
        .map(|e| (support::mean(e) / (support::rms(e) / runs.sqrt())).abs())
        .fold(0.0, f64::max)
}

/// Where joint noise dominates (tracker, plane): ordinary least squares scatters more than
/// the errors-in-variables estimators and its a priori standard errors understate its
/// spread; `weighted` and `implicit-loop` are unbiased and their standard errors match the
/// scatter.
///
/// Tolerances from the run counts: each parameter's mean error is tested at 4 Monte Carlo
/// standard errors (about 27 parameters x 2 estimators per campaign: a false alarm below
/// 1 in 250); the z-score RMS over R runs of k parameters has a standard error of at most
/// 1/sqrt(2R) if the parameters were perfectly correlated and 1/sqrt(2kR) if independent;
/// counting them as 4 independent ones, 1 +- 3/sqrt(8R) is 3 of its standard errors
/// (R = 60: 0.14). The variance factor's mean over R runs of about 420 degrees of freedom
/// has a standard error sqrt(2/420/R): 1 +- 4 of them (R = 60: 0.036).
#[test]
fn where_joint_noise_dominates_the_eiv_estimators_are_efficient_unbiased_and_honest() {
    for (kind, planes, runs, ols_scatter) in [("position", 0, 60, 1.6), ("plane", 3, 40, 1.15)] {
        let t0 = std::time::Instant::now();
        let mc = monte_carlo(kind, planes, runs);
        let (ols, w, il) = (&mc[0], &mc[1], &mc[2]);
        let ratio = scatter_ratio(ols, il);
        eprintln!(
            "{kind} ({runs} runs, {:.1} s): OLS scatter / implicit-loop's {ratio:.2}, weighted's / implicit-loop's {:.3}; z RMS OLS {:.2}, weighted {:.3}, implicit-loop {:.3}; largest bias (MC std errors) OLS {:.1}, weighted {:.1}, implicit-loop {:.1}; variance factor OLS {:.1}, weighted {:.3}, implicit-loop {:.3}",
            t0.elapsed().as_secs_f64(),
            scatter_ratio(w, il),
            z_rms(ols),
            z_rms(w),
            z_rms(il),
            largest_bias(ols),
            largest_bias(w),
            largest_bias(il),
            support::mean(&ols.variance_factor),
            support::mean(&w.variance_factor),
            support::mean(&il.variance_factor)
        );
        assert!(ratio > ols_scatter, "{kind}: OLS scatter only {ratio:.2} x implicit-loop's");
        assert!(
            (scatter_ratio(w, il) - 1.0).abs() < 0.05,
            "{kind}: weighted and implicit-loop scatter alike"
        );
        assert!(z_rms(ols) > 3.0, "{kind}: OLS's a priori standard errors understate its spread");
        let r = runs as f64;
        let (tol, tol_z, tol_vf) = (4.0 / r.sqrt(), 3.0 / (8.0 * r).sqrt(), 4.0 * (2.0 / 420.0 / r).sqrt());
        for (name, m) in [("weighted", w), ("implicit-loop", il)] {
            let z = z_rms(m);
            assert!((z - 1.0).abs() < tol_z, "{kind} {name}: z RMS {z:.3} (tolerance {tol_z:.3})");
            let b = largest_bias(m);
            assert!(
                b < 4.0,
                "{kind} {name}: a parameter's mean error is {b:.1} Monte Carlo standard errors (> {tol:.2} in z)"
            );
            let vf = support::mean(&m.variance_factor);
            assert!(
                (vf - 1.0).abs() < tol_vf,
                "{kind} {name}: variance factor {vf:.3} (tolerance {tol_vf:.3})"
            );
        }
    }
}

/// Priors so wide that they add nothing leave the plain fit (noisy joints); a tight prior
/// on one parameter holds it near its mean, as in `weighted` with the same prior.
#[test]
fn wide_priors_leave_the_plain_fit_and_a_tight_one_holds_its_parameter() {
    let plain = with_estimator(&puma("position", 3e-4, ""), "implicit-loop");
    let wide = with_estimator(
        &puma("position", 3e-4, "[priors]\nsigma_length = 1.0e6\nsigma_angle = 1.0e6\n"),
        "implicit-loop",
    );
    let sim = simulate(
        &plain.spec,
        &SimOptions {
            poses: 80,
            seed: 4,
            ..Default::default()
        },
    );
    let (a, b) = (fit(&plain, &sim), fit(&wide, &sim));
    let d = support::largest_difference(&a, &b);
    assert!(d < 1e-6, "wide priors moved the implicit-loop fit by {d:.2e} std");
    let a2 = a.layout.index_of("a2").unwrap();
    let nominal = a.layout.params[a2].nominal;
    let tight = "[priors.parameters]\na2 = { sigma = 1.0e-7 }\n";
    let t = fit(&with_estimator(&puma("position", 3e-4, tight), "implicit-loop"), &sim);
    let tw = fit(&with_estimator(&puma("position", 3e-4, tight), "weighted"), &sim);
    assert!(
        (t.estimate[a2] - nominal).abs() < 5e-7,
        "a2 {} vs its prior mean {nominal}",
        t.estimate[a2]
    );
    let bound = 1e-7 * t.covariance.variance_factor.sqrt();
    assert!(
        t.std[a2] <= bound * 1.001,
        "a2's std {} is at most its prior sigma (scaled: {bound})",
        t.std[a2]
    );
    let d = support::largest_difference(&t, &tw);
    assert!(d < 0.05, "with the prior, implicit-loop and weighted differ by {d:.2e} std");
}

/// The corrected readings meet the calibrated model's loop equations: the tracker's point
/// at the corrected joints is the corrected point (to rounding); a plane's touch leaves its
/// equation error, and with noise-free joints the corrections are the residuals alone.
#[test]
fn the_corrected_readings_close_the_loops() {
    let s = with_estimator(&puma("position", 3e-4, ""), "implicit-loop");
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: 50,
            seed: 6,
            ..Default::default()
        },
    );
    let o = fit(&s, &sim);
    let corrected = o.solve.corrected.as_ref().expect("corrections");
    assert_eq!(corrected.len(), sim.calibration.len());
    let errors = o.loops.pose_errors(&*o.model, &o.estimate, corrected);
    let worst = errors.iter().map(|e| e.position).fold(0.0, f64::max);
    assert!(worst < 1e-10, "the corrected readings leave a loop error of {worst} m");
    let moved = corrected
        .iter()
        .zip(&sim.calibration)
        .map(|(c, p)| c.q.iter().zip(&p.q).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max);
    assert!(
        moved > 1e-4 && moved < 3e-3,
        "joint corrections of up to {moved} rad for 0.3 mrad noise"
    );
    for js in [0.0, 3e-4] {
        let s = with_estimator(&puma("plane", js, ""), "implicit-loop");
        let sim = simulate(
            &s.spec,
            &SimOptions {
                poses: 60,
                planes: 2,
                seed: 6,
                ..Default::default()
            },
        );
        let o = fit(&s, &sim);
        let corrected = o.solve.corrected.as_ref().expect("corrections");
        let moved = corrected
            .iter()
            .zip(&sim.calibration)
            .map(|(c, p)| c.q.iter().zip(&p.q).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max))
            .fold(0.0, f64::max);
        if js == 0.0 {
            assert_eq!(moved, 0.0, "noise-free joints are not corrected");
        } else {
            assert!(moved > 1e-4, "noisy joints are corrected ({moved} rad)");
        }
    }
}

/// A pose whose loop equations cannot be met by correcting its readings (an orientation
/// a quarter turn from the model's, with noise-free joints: the rotation rows lose rank in
/// the reading) is named, not a panic.
#[test]
fn a_pose_whose_readings_cannot_be_corrected_is_named() {
    let (s, mut sim) = pose_campaign_for_implicit_loop();
    quarter_turn(&mut sim.calibration[6]);
    let e = calibrate(&s.spec, &Campaign::of(sim.calibration.clone()), None).unwrap_err();
    let m = e.to_string();
    assert!(m.contains("pose `7`") && m.contains("rank 5, not 6"), "{m}");
    assert!(matches!(e, loopcal_core::Error::Input { .. }), "{e:?}");
    // (At a quarter turn s(R R_m^T) = sin(angle) u is stationary in the angle: no reading,
    // joints included, moves it to first order.) Ordinary least squares takes the data.
    let lm = with_estimator(&s, "lm");
    if let Err(e) = calibrate(&lm.spec, &Campaign::of(sim.calibration), None) {
        panic!("lm: {e}");
    }
}

/// Under a robust loss (reweighting around the estimator, each pose's share of chi^2) the
/// implicit loop method down-weights the planted gross errors as `weighted` does, and
/// reaches the same estimate.
#[test]
fn under_a_huber_loss_it_downweights_the_planted_outliers_like_weighted() {
    use loopcal_core::estimate::robust::{Loss, RobustLoss};
    use loopcal_core::sim::GrossErrors;
    let mut s = with_estimator(&puma("position", 3e-4, ""), "implicit-loop");
    s.spec.options.loss = RobustLoss {
        loss: Loss::Huber,
        scale: 3.0,
    };
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: 100,
            seed: 8,
            outliers: Some(GrossErrors {
                fraction: 0.05,
                size: 5e-3,
            }),
            ..Default::default()
        },
    );
    let il = fit(&s, &sim);
    let w = fit(&with_estimator(&s, "weighted"), &sim);
    assert!(il.solve.converged, "{}", il.solve.termination);
    let weights = &il.robust.as_ref().expect("robust fit").weights;
    for id in &sim.planted_outliers {
        let i = sim.calibration.iter().position(|p| p.id == id).unwrap();
        assert!(weights[i] < 0.2, "planted outlier {id} keeps weight {}", weights[i]);
    }
    let d = support::largest_difference(&w, &il);
    assert!(d < 0.05, "implicit-loop and weighted under Huber differ by {d:.2e} std");
}

/// The solve reports each linearisation to the progress hook (the command's spinner).
#[test]
fn each_linearisation_is_reported_to_the_progress_hook() {
    use std::sync::{Arc, Mutex};
    let mut s = with_estimator(&puma("position", 3e-4, ""), "implicit-loop");
    let seen = Arc::new(Mutex::new(Vec::<String>::new()));
    let log = seen.clone();
    s.spec.options.progress = loopcal_core::calibrate::Progress::new(move |m| log.lock().unwrap().push(m.to_string()));
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: 40,
            seed: 9,
            ..Default::default()
        },
    );
    fit(&s, &sim);
    let seen = seen.lock().unwrap();
    let steps: Vec<&String> = seen.iter().filter(|m| m.starts_with("implicit-loop linearisation")).collect();
    assert!(steps.len() >= 2, "{seen:?}");
    assert!(steps[0].starts_with("implicit-loop linearisation 1: chi^2"), "{}", steps[0]);
}

/// Every loop kind end to end (the bundled PUMA example closed by it, a known base where the
/// kind cannot register one): with noise-free joints implicit-loop is `lm` (to 1e-6 std;
/// kinds that compose rotations to 1e-3 std, where the maximum-likelihood correction and
/// the residual differ at third order in the angle); with noisy joints it converges and its
/// corrected readings close every sensed loop (a passive constraint's equation keeps its
/// own error).
#[test]
fn every_loop_kind_calibrates_and_with_noise_free_joints_is_ordinary_least_squares() {
    let example =
        std::fs::read_to_string(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/puma560/setup.toml")).unwrap();
    for kind in KINDS {
        let k = loopcal_core::loops::registry::find(kind).unwrap();
        let mut text = example.replace("kind = \"position\"", &format!("kind = \"{kind}\"\nsigma_angle = 1.0e-4"));
        if !k.flags().registers_base {
            text = text.replace(
                "[robot.tool]",
                "[robot.base]\nxyz = [1.2, 0.3, -0.2]\nrpy = [0.0, 0.0, 2.5]\n\n[robot.tool]",
            );
        }
        for js in [0.0, 2e-4] {
            let s = setup::parse(
                &text.replace("joint_sigma = 0.0", &format!("joint_sigma = {js:e}")),
                &setup_file("kind.toml"),
            )
            .unwrap_or_else(|e| panic!("{kind}: {e}"));
            let sim = simulate(
                &s.spec,
                &SimOptions {
                    poses: 60,
                    seed: 31,
                    ..Default::default()
                },
            );
            let il = fit(&with_estimator(&s, "implicit-loop"), &sim);
            assert!(il.solve.converged, "{kind} joint_sigma {js}: {}", il.solve.termination);
            let corrected = il.solve.corrected.as_ref().unwrap();
            assert_eq!(corrected.len(), sim.calibration.len(), "{kind}");
            if js == 0.0 {
                let lm = fit(&s, &sim);
                let d = support::largest_difference(&lm, &il);
                let tol = if k.flags().orientation && k.end_joint().sensed > 0 {
                    1e-3
                } else {
                    1e-6
                };
                eprintln!("{kind}: implicit-loop - lm {d:.2e} std");
                assert!(d < tol, "{kind}: implicit-loop differs from lm by {d:.2e} std");
            } else if k.end_joint().sensed > 0 {
                let worst = support::worst_position_error(&il, corrected);
                assert!(worst < 1e-9, "{kind}: the corrected readings leave {worst} m");
            }
        }
    }
}

/// A campaign mixing a tracker and plane touches (two blocks, each pose corrected in its
/// own block's readings): `lm` with noise-free joints, converged with noisy ones.
#[test]
fn a_mixed_campaign_is_corrected_block_by_block() {
    let text = std::fs::read_to_string(setup_file("puma560_dh.toml")).unwrap().replace(
        "[measurement]\nkind = \"position\"\nsigma = 2.0e-5\n",
        "[measurement]\nkind = \"mixed\"\n",
    ) + "\n[[measurement.blocks]]\nname = \"tracker\"\nkind = \"position\"\nsigma = 2.0e-5\n\n[[measurement.blocks]]\nname = \"table\"\nkind = \"plane\"\nsigma = 2.0e-5\n";
    for js in [0.0, 3e-4] {
        let s = setup::parse(
            &text.replace("joint_sigma = 0.0", &format!("joint_sigma = {js:e}")),
            &setup_file("mixed.toml"),
        )
        .unwrap();
        let sim = simulate(
            &s.spec,
            &SimOptions {
                poses: 100,
                planes: 2,
                seed: 8,
                ..Default::default()
            },
        );
        let il = fit(&with_estimator(&s, "implicit-loop"), &sim);
        assert!(il.solve.converged, "joint_sigma {js}: {}", il.solve.termination);
        assert_eq!(il.solve.corrected.as_ref().unwrap().len(), sim.calibration.len());
        if js == 0.0 {
            let d = support::largest_difference(&fit(&s, &sim), &il);
            assert!(d < 1e-6, "mixed: implicit-loop differs from lm by {d:.2e} std");
        } else {
            let w = fit(&with_estimator(&s, "weighted"), &sim);
            let d = support::largest_difference(&w, &il);
            assert!(d < 0.05, "mixed: implicit-loop and weighted differ by {d:.2e} std");
        }
    }
}
