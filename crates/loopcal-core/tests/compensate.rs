//! Compensated commands: joint commands computed by the calibrated model reach targets on
//! the true arm to the calibration's accuracy, where the nominal model's miss by millimetres.

mod support;

use loopcal_core::control::{command, Target};
use loopcal_core::sim::{simulate, SimOptions};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use support::{load_setup, rms, run};

#[test]
fn commands_of_the_calibrated_model_reach_targets_on_the_true_arm() {
    let s = load_setup("puma560_dh.toml");
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: 150,
            validation_poses: 100,
            seed: 12,
            ..Default::default()
        },
    );
    let o = run(&s, &sim);
    let n = o.model.num_params();
    let truth = &sim.truth[..n];
    let nominal = o.layout.nominal();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (mut calibrated_miss, mut nominal_miss) = (Vec::new(), Vec::new());
    for i in 0..40 {
        // A configuration of the robot program, the point the true arm reaches there.
        let q: Vec<f64> = s
            .spec
            .limits
            .iter()
            .map(|&(lo, hi)| 0.5 * (lo + hi) + 0.3 * (hi - lo) * rng.random_range(-1.0..1.0))
            .collect();
        let target = Target {
            position: o.model.tool_frame(truth, &q, 0).translation.vector,
            orientation: None,
            seed: Some(q.clone()),
        };
        for (phi, out) in [(&o.estimate[..n], &mut calibrated_miss), (&nominal[..n], &mut nominal_miss)] {
            let c = command(&*o.model, phi, 0, &target, &s.spec.limits, i);
            assert!(c.residual < 1e-9, "the model reaches its own target: {c:?}");
            out.push((o.model.tool_frame(truth, &c.q, 0).translation.vector - target.position).norm());
        }
    }
    let (cal, nom) = (rms(&calibrated_miss), rms(&nominal_miss));
    let accuracy = o.validation.as_ref().unwrap().1.rms;
    eprintln!(
        "true arm's miss: calibrated commands {:.2} um, nominal commands {:.3} mm (validation error {:.2} um)",
        cal * 1e6,
        nom * 1e3,
        accuracy * 1e6
    );
    assert!(cal < 3.0 * accuracy, "calibrated commands miss by {cal} m");
    assert!(cal < 0.05 * nom, "calibrated {cal} vs nominal {nom}");
}
