//! Benchmark: reading a mechanism file and computing its calibration index for a serial
//! chain of 1,000 and 16,000 sensed revolute joints. Target: linear in the number of joints
//! (16,000 joints took 28 s when every field's line was counted from the file's start; the
//! line index makes it about 0.1 s).

use criterion::{criterion_group, criterion_main, Criterion};
use loopcal_core::io::mechanism;

/// A serial chain of `n` sensed revolute joints, as a mechanism file.
fn chain(n: usize) -> String {
    let mut s = format!("[mechanism]\nname = \"chain\"\nspace = \"spatial\"\nlinks = {}\n\n", n + 1);
    for i in 0..n {
        s += &format!(
            "[[mechanism.joints]]\ntype = \"revolute\"\nbetween = [{i}, {}]\nsensed = 1\n\n",
            i + 1
        );
    }
    s
}

fn bench(c: &mut Criterion) {
    let path = std::path::Path::new("chain.toml");
    let mut group = c.benchmark_group("index");
    group.sample_size(10);
    for n in [1_000, 16_000] {
        let text = chain(n);
        group.bench_function(format!("{n} joints"), |b| {
            b.iter(|| mechanism::parse(&text, path).expect("a valid chain").index())
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
