//! `loopcal methods`: every calibration method of seed 000, section 4.1.1, on the same
//! simulated arm (the bundled PUMA 560) and noise level, compared as the paper does:
//! the loop's calibration index C, the parameters it identifies, the least number of
//! poses that needs, and the accuracy reached on noise-free validation poses.

use std::process::ExitCode;

use indicatif::{ProgressBar, ProgressStyle};
use loopcal_core::calibrate::calibrate;
use loopcal_core::io::data::Campaign;
use loopcal_core::io::setup::{self, Kind};
use loopcal_core::{sim, Error};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::bench::EXAMPLE_SETUP;

/// The methods compared (a rigid fixture needs a redundant arm, or several fixtures, and
/// is left out for the 6-DOF PUMA).
const KINDS: [Kind; 11] = [
    Kind::Pose,
    Kind::Pose5,
    Kind::Position,
    Kind::Point,
    Kind::LineOrientation,
    Kind::Hinge,
    Kind::Line,
    Kind::Theodolite,
    Kind::Distance,
    Kind::Ballbar,
    Kind::Plane,
];

/// The example setup closed by `kind` (with a known base where it cannot be registered).
fn setup_text(kind: Kind) -> String {
    let mut t = EXAMPLE_SETUP.replace("kind = \"position\"", &format!("kind = \"{}\"\nsigma_angle = 1.0e-4", kind.name()));
    if !kind.measures_positions() {
        t = t.replace(
            "[robot.tool]",
            "[robot.base]\nxyz = [1.2, 0.3, -0.2]\nrpy = [0.0, 0.0, 2.5]\n\n[robot.tool]",
        );
    }
    t
}

/// Runs the comparison and prints a Markdown table.
pub fn run(poses: usize, seeds: u64, quiet: bool) -> Result<ExitCode, Error> {
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(KINDS.len() as u64 * seeds)
    };
    bar.set_style(ProgressStyle::with_template("{bar:40} {pos}/{len} {msg}").expect("template"));
    let mut rows = Vec::new();
    for kind in KINDS {
        let s = setup::parse(&setup_text(kind), std::path::Path::new("examples/puma560/setup.toml"))?;
        let (mut val, mut cal, mut acc, mut free) = (Vec::new(), Vec::new(), Vec::new(), 0);
        for seed in 0..seeds {
            bar.set_message(kind.name());
            let c = sim::simulate(
                &s,
                &sim::SimOptions {
                    poses,
                    validation_poses: 50,
                    seed: 7000 + seed,
                    ..Default::default()
                },
            );
            let campaign = |p| Campaign {
                poses: p,
                warnings: vec![],
            };
            let truth = c.truth.clone();
            let o = calibrate(&s, &campaign(c.calibration), Some(&campaign(c.validation)))?;
            // Position accuracy of the calibrated model against the true robot, over
            // configurations spread through the joint limits.
            let mut rng = ChaCha8Rng::seed_from_u64(99 + seed);
            let sq: f64 = (0..200)
                .map(|_| {
                    let q: Vec<f64> = s.limits.iter().map(|&(lo, hi)| rng.random_range(lo..hi)).collect();
                    let a = o.chain.tool_frame(&o.estimate, &q, 0).translation.vector;
                    let b = o.chain.tool_frame(&truth, &q, 0).translation.vector;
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
        rows.push((kind, c, free, free.div_ceil(c) + 1, mean(&cal), mean(&val), mean(&acc)));
    }
    bar.finish_and_clear();
    println!("PUMA 560, {poses} poses per campaign, sigma 20 um (lengths) and 0.1 mrad (angles), mean of {seeds} seeded campaigns; validation on 50 noise-free poses.\n");
    println!("| method | C | identified parameters | least poses | calibration residual RMS (um) | validation residual RMS (um) | position accuracy RMS (um) |");
    println!("|---|---:|---:|---:|---:|---:|---:|");
    for (kind, c, free, least, cal, val, acc) in rows {
        println!(
            "| {} | {c} | {free} | {least} | {:.1} | {:.2} | {:.1} |",
            kind.name(),
            cal * 1e6,
            val * 1e6,
            acc * 1e6
        );
    }
    println!("\nResiduals are each loop's own closure error in metres (angles at the tool length); position accuracy compares the calibrated and the true tool point over 200 configurations spread through the joint limits. Loops without a length reference hold the longest link at nominal, so their accuracy includes that link's own error.");
    Ok(ExitCode::SUCCESS)
}
