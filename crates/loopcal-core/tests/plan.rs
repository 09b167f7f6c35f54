//! Pose planning: planned sets beat random ones, the Cramér–Rao prediction matches the
//! observed errors and scatter, and bad plans are refused.

mod support;

use loopcal_core::analysis::observability::Criterion;
use loopcal_core::calibrate::calibrate;
use loopcal_core::campaign::Campaign;
use loopcal_core::plan::{pool, predict, select, PlanOptions, Pool};
use loopcal_core::sim::{monte_carlo, simulate, SimOptions};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use support::{load_setup, mean};

/// Mean over seeded true robots of the validation error (noise-free poses, so the model's
/// own position error) of campaigns at the configurations of `set`.
fn observed_error(s: &loopcal_core::io::setup::Setup, pool: &Pool, set: &[usize], truths: u64) -> f64 {
    let configs: Vec<(usize, Vec<f64>)> = set.iter().map(|&i| pool.configs[i].clone()).collect();
    let sq: Vec<f64> = (0..truths)
        .map(|seed| {
            let sim = simulate(
                &s.spec,
                &SimOptions {
                    seed: 900 + seed,
                    validation_poses: 200,
                    configurations: Some(configs.clone()),
                    ..Default::default()
                },
            );
            let o = calibrate(&s.spec, &Campaign::of(sim.calibration), Some(&Campaign::of(sim.validation))).unwrap();
            o.validation.unwrap().1.rms.powi(2)
        })
        .collect();
    mean(&sq).sqrt()
}

/// Planned (D-optimal) sets against random ones on `setup`: at K = 30 and at 1.5 times the
/// least K the calibration index allows, each with the largest planned / random ratio
/// (predicted, observed). The predicted errors (Cramér–Rao) and the observed ones (the mean
/// over seeded true robots of the validation error) both favour the plan; the prediction
/// matches the observed error within 25%.
fn planned_beats_random(setup: &str, bounds: [(f64, f64); 2]) {
    let s = load_setup(setup);
    let opts = PlanOptions {
        candidates: 10_000,
        ..Default::default()
    };
    let p = pool(&s.spec, &opts).unwrap();
    eprintln!(
        "{setup}: {} parameters, {} candidates, at least {} poses",
        p.free.len(),
        p.jacobians.len(),
        p.min_poses
    );
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let predicted = |set: &[usize]| predict(&p, set, &s.spec.limits, 1).position_rms;
    for (k, bound) in [30, (p.min_poses * 3).div_ceil(2)].into_iter().zip(bounds) {
        let planned = select(&p, k, Criterion::DOptimal).unwrap();
        let (pred, got) = (predicted(&planned), observed_error(&s, &p, &planned, 24));
        let sets: Vec<Vec<usize>> = (0..25)
            .map(|_| {
                let mut all: Vec<usize> = (0..p.jacobians.len()).collect();
                all.shuffle(&mut rng);
                all[..k].to_vec()
            })
            .collect();
        let median = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let random_pred = median(sets.iter().map(|set| predicted(set)).collect());
        let random_got = median(sets.iter().map(|set| observed_error(&s, &p, set, 24)).collect());
        eprintln!(
            "{setup} K = {k}: planned {:.2} um observed ({:.2} predicted), random median {:.2} um ({:.2}): ratio {:.2} observed, {:.2} predicted",
            got * 1e6,
            pred * 1e6,
            random_got * 1e6,
            random_pred * 1e6,
            got / random_got,
            pred / random_pred
        );
        assert!(pred <= bound.0 * random_pred, "K = {k}: predicted {pred} vs random {random_pred}");
        assert!(got <= bound.1 * random_got, "K = {k}: observed {got} vs random {random_got}");
        assert!((pred / got - 1.0).abs() < 0.25, "K = {k}: predicted {pred} vs observed {got}");
    }
}

/// The PUMA 560 with a laser tracker (position, 26 parameters).
#[test]
fn planned_sets_beat_random_ones_on_the_puma() {
    planned_beats_random("puma560_dh.toml", [(0.9, 0.93), (0.75, 0.8)]);
}

/// The UR5 in mm and degrees with joint gains (position).
#[test]
fn planned_sets_beat_random_ones_on_the_ur5() {
    planned_beats_random("ur5_mm_deg_gains.toml", [(0.9, 0.93), (0.75, 0.8)]);
}

/// The Panda, 7 joints, full pose measurements (MDH).
#[test]
fn planned_sets_beat_random_ones_on_the_panda() {
    planned_beats_random("panda_mdh_pose.toml", [(0.9, 0.93), (0.75, 0.8)]);
}

/// At fixed (planned) configurations, 200 seeded campaigns: each parameter's observed
/// scatter against the Cramér–Rao bound of the plan.
#[test]
fn cramer_rao_bound_matches_monte_carlo_scatter() {
    let s = load_setup("puma560_dh.toml");
    let p = pool(&s.spec, &PlanOptions::default()).unwrap();
    let set = select(&p, 30, Criterion::DOptimal).unwrap();
    let bound = predict(&p, &set, &s.spec.limits, 1);
    let mc = monte_carlo(
        &s.spec,
        &SimOptions {
            seed: 4000,
            validation_poses: 200,
            configurations: Some(set.iter().map(|&i| p.configs[i].clone()).collect()),
            ..Default::default()
        },
        200,
        &|| {},
    );
    assert_eq!(mc.failed, 0);
    let mut ratios = Vec::new();
    for (k, &f) in p.free.iter().enumerate() {
        let name = p.layout.params[f].name.as_str();
        let sc = mc
            .parameters
            .iter()
            .find(|x| x.name == name)
            .unwrap_or_else(|| panic!("{name} identified in the runs"));
        let r = sc.observed / bound.std[k];
        assert!(r > 0.75 && r < 1.3, "{name}: observed {} vs bound {}", sc.observed, bound.std[k]);
        ratios.push(r);
    }
    let rms = support::rms(&ratios);
    eprintln!(
        "{} parameters: observed / Cramér–Rao std, RMS {rms:.3}; validation {:.2} um vs predicted {:.2} um",
        ratios.len(),
        mc.validation_rms * 1e6,
        bound.position_rms * 1e6
    );
    assert!((rms - 1.0).abs() < 0.1, "RMS ratio {rms}");
    assert!((mc.validation_rms / bound.position_rms - 1.0).abs() < 0.1);
}

/// Candidates from a workspace box: each reaches its box point inside the joint limits (the
/// nominal forward kinematics puts the tool point inside the box), and a box beyond the arm's
/// reach yields none.
#[test]
fn workspace_box_candidates_lie_in_the_box() {
    use loopcal_core::plan::box_candidates;
    let s = load_setup("puma560_dh.toml");
    let (lo, hi) = ([-0.4, -0.5, 0.3], [0.5, 0.4, 0.9]);
    let (list, missed) = box_candidates(&s.spec, lo, hi, 300, 5);
    eprintln!("{} of 300 reached, {missed} missed", list.len());
    assert_eq!(list.len() + missed, 300);
    assert!(list.len() > 200, "{} reached", list.len());
    let (model, layout) = s.spec.robot.build();
    let phi = layout.nominal();
    for (_, q) in &list {
        let p = model.tool_frame(&phi, q, 0).translation.vector;
        assert!((0..3).all(|k| p[k] >= lo[k] - 1e-7 && p[k] <= hi[k] + 1e-7), "{p:?}");
        assert!(q.iter().zip(&s.spec.limits).all(|(v, (a, b))| v >= a && v <= b));
    }
    // The configurations differ (branches and orientations vary), not one start repeated.
    let spread = (0..6)
        .map(|j| {
            let v: Vec<f64> = list.iter().map(|c| c.1[j]).collect();
            let m = mean(&v);
            (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
        })
        .fold(f64::INFINITY, f64::min);
    assert!(spread > 0.3, "smallest joint spread {spread} rad");
    let (far, missed) = box_candidates(&s.spec, [3.0, 3.0, 3.0], [3.5, 3.5, 3.5], 50, 5);
    assert!(far.is_empty() && missed == 50);
    // The planner takes them as given candidates.
    let opts = PlanOptions {
        given: Some(list),
        poses: 20,
        ..Default::default()
    };
    let p = pool(&s.spec, &opts).unwrap();
    assert_eq!(select(&p, 20, Criterion::DOptimal).unwrap().len(), 20);
}

/// Every registered loop kind that closes a loop plans (the others are refused): candidates on its constraint, a set of 1.5 times the
/// least K, and a prediction that improves on random sets of the same size.
#[test]
fn every_loop_kind_plans() {
    use loopcal_core::calibrate::BlockSpec;
    use loopcal_core::loops::{registry, Noise};
    let s = load_setup("puma560_dh.toml");
    for kind in registry::all() {
        let mut spec = s.spec.clone();
        spec.blocks = vec![BlockSpec {
            name: kind.name().into(),
            kind,
            noise: Noise {
                sigma: 2e-5,
                sigma_angle: 1e-4,
            },
        }];
        spec.guesses.clear();
        // An instrument that cannot be registered (theodolite) stands where the base says.
        spec.base_known |= kind.flags().needs_base;
        let opts = PlanOptions {
            candidates: 600,
            planes: 2,
            ..Default::default()
        };
        if kind.equations() == 0 {
            // The Jacobian method's data: refused by name.
            let e = pool(&spec, &opts).err().map(|e| e.to_string()).unwrap_or_default();
            assert!(e.contains(kind.name()) && e.contains("Jacobian"), "{e}");
            continue;
        }
        let p = pool(&spec, &opts).unwrap_or_else(|e| panic!("{}: {e}", kind.name()));
        let k = (p.min_poses * 3).div_ceil(2);
        let set = select(&p, k, Criterion::DOptimal).unwrap_or_else(|e| panic!("{}: {e}", kind.name()));
        let planned = predict(&p, &set, &spec.limits, 1).position_rms;
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let mut random: Vec<f64> = (0..9)
            .map(|_| {
                let mut all: Vec<usize> = (0..p.jacobians.len()).collect();
                all.shuffle(&mut rng);
                predict(&p, &all[..k], &spec.limits, 1).position_rms
            })
            .collect();
        random.sort_by(f64::total_cmp);
        eprintln!(
            "{}: {} parameters, K = {k}: predicted {:.2} um planned, {:.2} um random median",
            kind.name(),
            p.free.len(),
            planned * 1e6,
            random[4] * 1e6
        );
        assert_eq!(set.len(), k, "{}", kind.name());
        assert!(planned.is_finite() && planned > 0.0 && planned < random[4], "{}", kind.name());
    }
}

/// The user's `[priors]` count as information in the plan (seed 000, section 5): a prior
/// on one parameter adds 1/sigma^2 to its marginal precision, so at the same poses its
/// predicted variance is exactly (1/s0^2 + 1/sigma^2)^-1, s0 the prediction without it.
#[test]
fn a_users_prior_counts_in_the_prediction() {
    let path = support::setup_file("puma560_dh.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let plain = loopcal_core::io::setup::parse(&text, &path).unwrap();
    let prior = 2.0e-6;
    let with = loopcal_core::io::setup::parse(&(text + &format!("\n[priors.parameters]\na2 = {{ sigma = {prior:e} }}\n")), &path).unwrap();
    let p0 = pool(&plain.spec, &PlanOptions::default()).unwrap();
    let p1 = pool(&with.spec, &PlanOptions::default()).unwrap();
    assert_eq!(p0.free, p1.free);
    assert_eq!(p0.configs, p1.configs);
    let set = select(&p0, 30, Criterion::DOptimal).unwrap();
    let (s0, s1) = (
        predict(&p0, &set, &plain.spec.limits, 1).std,
        predict(&p1, &set, &with.spec.limits, 1).std,
    );
    let k = p0
        .free
        .iter()
        .position(|&f| p0.layout.params[f].name == "a2")
        .expect("a2 estimated");
    let expected = (1.0 / (s0[k] * s0[k]) + 1.0 / (prior * prior)).powf(-0.5);
    eprintln!(
        "a2: {:.4e} m without the prior, {:.4e} m with a {prior:e} m prior (closed form {expected:.4e})",
        s0[k], s1[k]
    );
    assert!((s1[k] / expected - 1.0).abs() < 1e-6, "{} vs {expected}", s1[k]);
    // The others gain only through their correlation with a2: never lose.
    for c in 0..s0.len() {
        assert!(s1[c] <= s0[c] * (1.0 + 1e-9), "{}", p0.layout.params[p0.free[c]].name);
    }
}
