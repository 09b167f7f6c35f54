//! Benchmark: the whole calibration (registration, identifiability, solve, covariance; no
//! file I/O) of the bundled PUMA 560 example arm with 1000 simulated position poses and an
//! unknown tracker pose, from the nominal start. Target: under 20 ms on 2 cores.
//! Scaling from 100 to 100,000 poses and peak memory: `loopcal bench`.

use criterion::{criterion_group, criterion_main, Criterion};
use loopcal_core::calibrate::calibrate;
use loopcal_core::campaign::Campaign;
use loopcal_core::io::setup;
use loopcal_core::sim::{simulate, SimOptions};

fn bench(c: &mut Criterion) {
    let text = include_str!("../../../examples/puma560/setup.toml");
    let s = setup::parse(text, std::path::Path::new("examples/puma560/setup.toml")).expect("example setup");
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: 1000,
            validation_poses: 0,
            seed: 42,
            ..Default::default()
        },
    );
    let campaign = Campaign {
        poses: sim.calibration,
        warnings: vec![],
        marker_fit: None,
    };
    let mut g = c.benchmark_group("calibrate");
    g.sample_size(30);
    g.bench_function("puma560_position_1000_poses", |b| {
        b.iter(|| calibrate(&s.spec, &campaign, None).expect("calibrates"))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
