//! Benchmark: screw-axis measurement on the 6-joint PUMA 560 (seed 003). Circle point
//! analysis of 25 points per joint sweep (150 poses) and the Jacobian measurement method on
//! 3 configurations (36 torque/wrench rows), each the whole calibration (axes, parameters,
//! their covariance, residuals) from records in memory; target well under a millisecond of
//! the closed-form part beside file reading.

use criterion::{criterion_group, criterion_main, Criterion};
use loopcal_core::calibrate::calibrate;
use loopcal_core::campaign::Campaign;
use loopcal_core::estimate::registry;
use loopcal_core::io::setup;
use loopcal_core::sim::{simulate, SimOptions};

fn bench(c: &mut Criterion) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/setups/puma560_dh.toml");
    let mut cpa = setup::load(&path).expect("the PUMA setup");
    cpa.spec.options.estimator = registry::find("cpa").expect("cpa");
    let sweeps = simulate(
        &cpa.spec,
        &SimOptions {
            poses: 150,
            validation_poses: 0,
            seed: 1,
            ..Default::default()
        },
    );
    let sweeps = Campaign::of(sweeps.calibration);
    let text = std::fs::read_to_string(&path).expect("the PUMA setup").replace(
        "kind = \"position\"",
        "kind = \"wrench\"\nsigma_torque = 0.05\nsigma_force = 0.5\nsigma_moment = 0.05",
    ) + "\n[method]\nestimator = \"jacobian\"\n";
    let jac = setup::parse(&text, &path).expect("the PUMA wrench setup");
    let statics = simulate(
        &jac.spec,
        &SimOptions {
            poses: 36,
            validation_poses: 0,
            seed: 1,
            ..Default::default()
        },
    );
    let statics = Campaign::of(statics.calibration);
    let o = calibrate(&jac.spec, &statics, None).expect("a Jacobian calibration");
    assert_eq!(o.jacobians.len(), 3);
    let mut g = c.benchmark_group("screw_axis");
    g.bench_function("cpa_6_joints_25_points_per_sweep", |b| {
        b.iter(|| calibrate(&cpa.spec, &sweeps, None).expect("a CPA calibration"))
    });
    g.bench_function("jacobian_6_joints_3_configurations", |b| {
        b.iter(|| calibrate(&jac.spec, &statics, None).expect("a Jacobian calibration"))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
