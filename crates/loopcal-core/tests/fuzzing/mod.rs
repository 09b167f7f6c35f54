//! Shared by the fuzz harness (`fuzz_readers`), the property tests (`fuzz_properties`) and
//! the regression tests of what the harness found (`fuzz_regressions`): seeded mutations of
//! valid files, a panic and time guard, scratch folders and the check of an error's shape.
#![allow(dead_code)]

pub mod guard;
pub mod mutate;
pub mod scratch;
pub mod shape;

use proptest::test_runner::{Config, FileFailurePersistence, RngAlgorithm, RngSeed};

/// A deterministic proptest configuration: `cases` cases from a fixed seed, bounded
/// shrinking, nothing persisted (CI reproduces a failure from the seed alone).
pub fn config(cases: u32, seed: u64) -> Config {
    Config {
        cases,
        rng_seed: RngSeed::Fixed(seed),
        rng_algorithm: RngAlgorithm::ChaCha,
        failure_persistence: Some(Box::new(FileFailurePersistence::Off)),
        max_shrink_iters: 64,
        max_shrink_time: 20_000,
        max_global_rejects: 64,
        ..Config::default()
    }
}
