//! `loopcal methods`: every calibration method of seed 000, section 4.1.1, on the same
//! simulated arm (the bundled PUMA 560) and noise level, compared as the paper does:
//! the loop's calibration index C, the parameters it identifies, the least number of
//! poses that needs, and the accuracy reached on noise-free validation poses.

use std::process::ExitCode;

use loopcal_core::calibrate::calibrate;
use loopcal_core::campaign::Campaign;
use loopcal_core::io::setup;
use loopcal_core::loops::{registry, LoopKind};
use loopcal_core::{sim, Error};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::bench::EXAMPLE_SETUP;
use crate::progress;

/// The order of the table's rows, by loop kind; kinds registered beside these follow. A
/// rigid fixture needs a redundant arm, or several fixtures, and is left out for the 6-DOF
/// PUMA.
const ORDER: [&str; 11] = [
    "pose",
    "pose5",
    "position",
    "point",
    "line-orientation",
    "hinge",
    "line",
    "theodolite",
    "distance",
    "ballbar",
    "plane",
];

/// The loop kinds compared, in table order.
fn kinds() -> Vec<&'static dyn LoopKind> {
    let all = registry::all();
    let mut out: Vec<&'static dyn LoopKind> = ORDER.iter().filter_map(|n| registry::find(n)).collect();
    out.extend(all.into_iter().filter(|k| !ORDER.contains(&k.name()) && k.name() != "rigid"));
    out
}

/// The example setup closed by `kind` (with a known base where it cannot be registered).
fn setup_text(kind: &dyn LoopKind) -> String {
    let mut t = EXAMPLE_SETUP.replace("kind = \"position\"", &format!("kind = \"{}\"\nsigma_angle = 1.0e-4", kind.name()));
    if !kind.flags().registers_base {
        t = t.replace(
            "[robot.tool]",
            "[robot.base]\nxyz = [1.2, 0.3, -0.2]\nrpy = [0.0, 0.0, 2.5]\n\n[robot.tool]",
        );
    }
    t
}

/// Runs the comparison and prints a Markdown table.
pub fn run(poses: usize, seeds: u64, quiet: bool) -> Result<ExitCode, Error> {
    let kinds = kinds();
    let bar = progress::bar(kinds.len() as u64 * seeds, "{bar:40} {pos}/{len} {msg}", quiet);
    let mut rows = Vec::new();
    for kind in kinds {
        let s = setup::parse(&setup_text(kind), std::path::Path::new("examples/puma560/setup.toml"))?;
        let (mut val, mut cal, mut acc, mut free) = (Vec::new(), Vec::new(), Vec::new(), 0);
        for seed in 0..seeds {
            bar.set_message(kind.name());
            let c = sim::simulate(
                &s.spec,
                &sim::SimOptions {
                    poses,
                    validation_poses: 50,
                    seed: 7000 + seed,
                    ..Default::default()
                },
            );
            let truth = c.truth.clone();
            let o = calibrate(&s.spec, &Campaign::of(c.calibration), Some(&Campaign::of(c.validation))).map_err(|e| s.locate(e))?;
            // Position accuracy of the calibrated model against the true robot, over
            // configurations spread through the joint limits.
            let mut rng = ChaCha8Rng::seed_from_u64(99 + seed);
            let sq: f64 = (0..200)
                .map(|_| {
                    let q: Vec<f64> = s.spec.limits.iter().map(|&(lo, hi)| rng.random_range(lo..hi)).collect();
                    let a = o.model.tool_frame(&o.estimate, &q, 0).translation.vector;
                    let b = o.model.tool_frame(&truth, &q, 0).translation.vector;
                    (a - b).norm_squared()
                })
                .sum();
            acc.push((sq / 200.0).sqrt());
            free = o.free.len();
            cal.push(o.calibration.1.rms);
            val.push(o.validation.as_ref().map_or(f64::NAN, |v| v.1.rms));
            bar.inc(1);
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let c = kind.equations();
        rows.push((kind.name(), c, free, free.div_ceil(c) + 1, mean(&cal), mean(&val), mean(&acc)));
    }
    bar.finish_and_clear();
    println!("PUMA 560, {poses} poses per campaign, sigma 20 um (lengths) and 0.1 mrad (angles), mean of {seeds} seeded campaigns; validation on 50 noise-free poses.\n");
    println!("| method | C | identified parameters | least poses | calibration residual RMS (um) | validation residual RMS (um) | position accuracy RMS (um) |");
    println!("|---|---:|---:|---:|---:|---:|---:|");
    for (kind, c, free, least, cal, val, acc) in rows {
        println!(
            "| {} | {c} | {free} | {least} | {:.1} | {:.2} | {:.1} |",
            kind,
            cal * 1e6,
            val * 1e6,
            acc * 1e6
        );
    }
    println!("\nResiduals are each loop's own closure error in metres (angles at the tool length); position accuracy compares the calibrated and the true tool point over 200 configurations spread through the joint limits. Loops without a length reference hold the longest link at nominal, so their accuracy includes that link's own error.");
    Ok(ExitCode::SUCCESS)
}
