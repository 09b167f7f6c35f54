//! Robust losses and outlier flagging on simulated campaigns with 5 % gross outliers
//! (issue "Outliers, batches"): the validation error of each loss against the clean
//! campaign's, and the flagged poses against the planted ones.

mod support;

use loopcal_core::calibrate::{calibrate, Outcome};
use loopcal_core::campaign::Campaign;
use loopcal_core::estimate::robust::{Loss, RobustLoss};
use loopcal_core::io::setup::Setup;
use loopcal_core::sim::{simulate, GrossErrors, SimOptions};
use support::{load_setup, z_check, z_scores};

/// The PUMA 560 tracker setup under `loss`, refitting or not.
fn setup(loss: Loss, refit: bool) -> Setup {
    let mut s = load_setup("puma560_dh.toml");
    s.spec.options.loss = RobustLoss { loss, scale: 3.0 };
    s.spec.options.refit = refit;
    s
}

fn options(seed: u64, outliers: bool) -> SimOptions {
    SimOptions {
        poses: 200,
        validation_poses: 100,
        seed,
        outliers: outliers.then_some(GrossErrors {
            fraction: 0.05,
            size: 3e-3,
        }),
        ..Default::default()
    }
}

fn fit(s: &Setup, sim: &loopcal_core::sim::Simulated) -> Outcome {
    calibrate(
        &s.spec,
        &Campaign::of(sim.calibration.clone()),
        Some(&Campaign::of(sim.validation.clone())),
    )
    .expect("calibrates")
}

fn validation_rms(o: &Outcome) -> f64 {
    o.validation.as_ref().expect("validation data").1.rms
}

/// Precision and recall of the flagged ids against the planted ones.
fn precision_recall(flagged: &[String], planted: &[String]) -> (f64, f64) {
    let hits = flagged.iter().filter(|f| planted.contains(f)).count() as f64;
    (hits / flagged.len().max(1) as f64, hits / planted.len().max(1) as f64)
}

#[test]
fn robust_losses_and_refit_recover_the_clean_result() {
    for seed in [11, 12, 13] {
        let clean_sim = simulate(&setup(Loss::Linear, false).spec, &options(seed, false));
        let sim = simulate(&setup(Loss::Linear, false).spec, &options(seed, true));
        assert_eq!(sim.planted_outliers.len(), 10);
        let clean = validation_rms(&fit(&setup(Loss::Linear, false), &clean_sim));
        let linear = fit(&setup(Loss::Linear, false), &sim);
        let huber = fit(&setup(Loss::Huber, false), &sim);
        let cauchy = fit(&setup(Loss::Cauchy, false), &sim);
        let refit = fit(&setup(Loss::Huber, true), &sim);
        let (l, h, c, r) = (
            validation_rms(&linear),
            validation_rms(&huber),
            validation_rms(&cauchy),
            validation_rms(&refit),
        );
        eprintln!(
            "seed {seed}: validation RMS clean {:.2} um, linear {:.2}, huber {:.2}, cauchy {:.2}, huber+refit {:.2}",
            clean * 1e6,
            l * 1e6,
            h * 1e6,
            c * 1e6,
            r * 1e6
        );
        assert!(l > 4.0 * clean, "plain least squares should suffer: {l} vs clean {clean}");
        assert!(h < 1.5 * clean, "huber {h} vs clean {clean}");
        assert!(c < 1.5 * clean, "cauchy {c} vs clean {clean}");
        assert!(r < 1.2 * clean, "huber + refit {r} vs clean {clean}");
        // Flagged after the robust fit: the planted poses.
        let ids: Vec<String> = huber.outliers.flagged.iter().map(|o| o.id.clone()).collect();
        let (precision, recall) = precision_recall(&ids, &sim.planted_outliers);
        eprintln!(
            "  flagged {} (threshold z > {:.2}): precision {precision:.2}, recall {recall:.2}",
            ids.len(),
            huber.outliers.threshold
        );
        assert!(precision > 0.9 && recall > 0.9, "precision {precision}, recall {recall}");
        // The refit dropped exactly those and says so.
        let refit_info = refit.refit.as_ref().expect("a refit was made");
        assert_eq!(refit_info.dropped.len(), ids.len());
        assert_eq!(refit_info.poses, 200 - ids.len());
    }
}

#[test]
fn moderate_outliers_in_small_campaigns_are_flagged() {
    // 10 % outliers of 0.3 mm (15 sigmas) among 60 poses for 26 parameters (high leverage),
    // and of 1 mm among 100: flagged after the robust fit, with a scale from the median
    // residual that the outliers do not inflate.
    let ids = |o: &Outcome| o.outliers.flagged.iter().map(|f| f.id.clone()).collect::<Vec<_>>();
    for (poses, size, seed) in [(60, 3e-4, 21), (60, 3e-4, 22), (100, 1e-3, 23)] {
        let opts = SimOptions {
            poses,
            outliers: Some(GrossErrors { fraction: 0.1, size }),
            ..options(seed, true)
        };
        let sim = simulate(&setup(Loss::Linear, false).spec, &opts);
        for loss in [Loss::Huber, Loss::Cauchy] {
            let o = fit(&setup(loss, false), &sim);
            let (p, r) = precision_recall(&ids(&o), &sim.planted_outliers);
            eprintln!("{poses} poses, {size} m, {loss:?}: precision {p:.2}, recall {r:.2}");
            assert!(p > 0.9 && r > 0.9, "{poses} poses, {size} m, {loss:?}: precision {p}, recall {r}");
        }
    }
}

#[test]
fn clean_campaigns_flag_almost_nothing_and_lose_nothing() {
    // Bonferroni at 5 %: over 10 clean campaigns the expected number of false flags is
    // about 0.5; allow 3. The Huber fit equals the plain one closely on clean data.
    let mut false_flags = 0;
    for seed in 31..41 {
        let sim = simulate(&setup(Loss::Linear, false).spec, &options(seed, false));
        let linear = fit(&setup(Loss::Linear, false), &sim);
        let huber = fit(&setup(Loss::Huber, false), &sim);
        false_flags += huber.outliers.flagged.len();
        let (a, b) = (validation_rms(&linear), validation_rms(&huber));
        assert!((a - b).abs() < 0.05 * a, "clean data: huber {b} vs linear {a}");
        assert!((huber.outliers.scale - 1.0).abs() < 0.2, "robust scale {}", huber.outliers.scale);
    }
    eprintln!("{false_flags} false flags over 10 clean campaigns");
    assert!(false_flags <= 3, "{false_flags} false flags over 10 clean campaigns");
}

#[test]
fn robust_standard_errors_match_the_scatter_with_outliers() {
    // Under the Huber loss with planted outliers, the reported standard errors (from the
    // final weights, the variance factor from the unflagged poses) against the scatter of
    // the estimates about the noise-free fit of the same poses without the outliers.
    let s = setup(Loss::Huber, false);
    let z = z_scores(25, |r| {
        let noisy = simulate(&s.spec, &options(100 + r, true));
        let exact = simulate(
            &s.spec,
            &SimOptions {
                noise_free: true,
                ..options(100 + r, false)
            },
        );
        (fit(&s, &noisy), fit(&setup(Loss::Linear, false), &exact))
    });
    let (_, overall) = z_check(&z);
    assert!(overall > 0.85 && overall < 1.2, "overall z RMS {overall}");
}

#[test]
fn robust_loss_works_through_the_weighted_estimator() {
    // Noisy joints (the errors-in-variables weights) and outliers together: the robust
    // weights multiply the input-noise weights.
    let with = |loss| {
        let mut s = setup(loss, false);
        s.spec.joint_sigma = vec![2e-5; 6];
        s.spec.options.estimator = loopcal_core::estimate::registry::find("weighted").expect("weighted");
        s
    };
    let clean = validation_rms(&fit(&with(Loss::Linear), &simulate(&with(Loss::Linear).spec, &options(41, false))));
    let sim = simulate(&with(Loss::Linear).spec, &options(41, true));
    let (l, c) = (
        validation_rms(&fit(&with(Loss::Linear), &sim)),
        validation_rms(&fit(&with(Loss::Cauchy), &sim)),
    );
    eprintln!(
        "weighted: clean {:.2} um, linear {:.2}, cauchy {:.2}",
        clean * 1e6,
        l * 1e6,
        c * 1e6
    );
    assert!(l > 4.0 * clean && c < 1.5 * clean, "clean {clean}, linear {l}, cauchy {c}");
}
