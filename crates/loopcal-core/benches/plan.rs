//! Benchmark: planning. Selecting 50 of 10,000 candidate poses (greedy D-optimal start and
//! DETMAX exchange) for the 34-parameter Panda pose model, target under 1 s on 2 cores; and
//! building that candidate pool (drawing, the rank test, every candidate's Jacobian).

use criterion::{criterion_group, criterion_main, Criterion};
use loopcal_core::analysis::observability::Criterion as Optimality;
use loopcal_core::io::setup;
use loopcal_core::plan::{pool, select, PlanOptions};

fn bench(c: &mut Criterion) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/setups/panda_mdh_pose.toml");
    let s = setup::load(&path).expect("the Panda setup");
    let opts = PlanOptions {
        candidates: 10_000,
        ..Default::default()
    };
    let p = pool(&s.spec, &opts).expect("a pool");
    assert!(p.free.len() >= 30, "{} parameters", p.free.len());
    let mut g = c.benchmark_group("plan");
    g.sample_size(10);
    g.bench_function("select_50_of_10000_candidates", |b| {
        b.iter(|| select(&p, 50, Optimality::DOptimal).expect("a plan"))
    });
    g.bench_function("pool_of_10000_candidates", |b| b.iter(|| pool(&s.spec, &opts).expect("a pool")));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
