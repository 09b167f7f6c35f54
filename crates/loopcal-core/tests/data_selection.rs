//! `auto`'s data-driven selection (`[identify] selection = "data"`): the linearised k-fold
//! cross-validation score of a candidate set equals the one from refitting every fold with
//! the set by the full nonlinear solve; the candidates do not depend on the stated sigma;
//! noise-free data keep the largest set.

mod support;

use loopcal_core::calibrate::cross_validation::fold_of_each;
use loopcal_core::calibrate::{calibrate, whitened_residuals, Selection};
use loopcal_core::campaign::Campaign;
use loopcal_core::io::setup::{self, Setup};
use loopcal_core::sim::{simulate, SimOptions};
use support::setup_file;

fn puma() -> Setup {
    setup::load(&setup_file("puma560_dh.toml")).expect("setup")
}

fn campaign(s: &Setup, poses: usize, seed: u64, noise_free: bool) -> (Campaign, Campaign) {
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses,
            validation_poses: 20,
            seed,
            noise_free,
            ..Default::default()
        },
    );
    (Campaign::of(sim.calibration), Campaign::of(sim.validation))
}

/// The exact k-fold score of the parameter set `names`: each fold's poses predicted by the
/// full calibration on the other folds, as the RMS residual per equation (m).
fn refitted_score(s: &Setup, calib: &Campaign, names: &[String]) -> f64 {
    let mut spec = s.spec.clone();
    spec.options.selection = Selection::List(names.to_vec());
    let (fold, folds) = fold_of_each(&calib.poses);
    let sigma = s.spec.blocks[0].noise.sigma;
    let (mut squares, mut rows) = (0.0, 0usize);
    for f in 0..folds {
        let part = |inside: bool| {
            Campaign::of(
                calib
                    .poses
                    .iter()
                    .zip(&fold)
                    .filter(|(_, &g)| (g == f) != inside)
                    .map(|(p, _)| p.clone())
                    .collect(),
            )
        };
        let (train, held) = (part(true), part(false));
        let o = calibrate(&spec, &train, None).expect("fold fit");
        let r = whitened_residuals(&*o.model, &o.loops, &o.estimate, &held.poses);
        squares += r.norm_squared() * sigma * sigma;
        rows += r.len();
    }
    (squares / rows as f64).sqrt()
}

#[test]
fn linearised_cross_validation_equals_refitting_every_fold() {
    let s = puma();
    let (calib, valid) = campaign(&s, 40, 31, false);
    let o = calibrate(&s.spec, &calib, Some(&valid)).expect("calibrates");
    let sel = o.selection.as_ref().expect("a data-driven selection");
    assert!(sel.sets.len() >= 3, "{} candidates", sel.sets.len());
    // The chosen set (scored about its own fit) and the next two smaller (linearised
    // about it).
    for i in sel.chosen..(sel.chosen + 3).min(sel.sets.len()) {
        let c = &sel.sets[i];
        let names: Vec<String> = c.free.iter().map(|&k| o.layout.params[k].name.clone()).collect();
        let exact = refitted_score(&s, &calib, &names);
        let linear = c.score.expect("scored");
        eprintln!(
            "{} parameters: linearised {:.4} um, refitted {:.4} um",
            c.free.len(),
            linear * 1e6,
            exact * 1e6
        );
        assert!(
            (linear - exact).abs() <= 0.03 * exact,
            "{} parameters: {linear} vs {exact}",
            c.free.len()
        );
    }
}

#[test]
fn the_candidates_and_the_choice_do_not_depend_on_the_stated_sigma() {
    let s = puma();
    let (calib, _) = campaign(&s, 40, 32, false);
    let run = |factor: f64| {
        let mut t = s.clone();
        t.spec.blocks[0].noise.sigma *= factor;
        let o = calibrate(&t.spec, &calib, None).expect("calibrates");
        let sel = o.selection.clone().expect("a data-driven selection");
        let sizes: Vec<usize> = sel.sets.iter().map(|c| c.free.len()).collect();
        (o.free.clone(), sizes, sel.stated_size)
    };
    let (free, sizes, _) = run(1.0);
    for factor in [0.1, 10.0, 100.0] {
        let (f, z, stated) = run(factor);
        assert_eq!(f, free, "stated sigma x {factor}");
        assert_eq!(z, sizes, "stated sigma x {factor}");
        eprintln!("x {factor}: the noise bound would keep {stated}, the data choose {}", f.len());
    }
}

#[test]
fn noise_free_data_keep_every_identifiable_parameter() {
    let s = puma();
    let (calib, valid) = campaign(&s, 40, 33, true);
    let o = calibrate(&s.spec, &calib, Some(&valid)).expect("calibrates");
    let sel = o.selection.as_ref().expect("a data-driven selection");
    assert_eq!(
        sel.chosen,
        0,
        "sizes {:?}",
        sel.sets.iter().map(|c| c.free.len()).collect::<Vec<_>>()
    );
    assert!(o.validation.as_ref().unwrap().1.rms < 1e-9);
}
