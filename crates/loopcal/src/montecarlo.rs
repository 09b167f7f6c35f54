//! `loopcal simulate --monte-carlo R`: the campaign repeated R times (seeded, in parallel),
//! each calibrated: every parameter's observed scatter against its reported standard error
//! and the Cramér–Rao bound, and the tool-point accuracy against the prediction.

use std::path::Path;
use std::process::ExitCode;

use loopcal_core::io::output::write_file;
use loopcal_core::io::setup;
use loopcal_core::plan::{pool, predict, PlanOptions};
use loopcal_core::sim::{monte_carlo, SimOptions};
use loopcal_core::{Error, Location};

use crate::progress;
use crate::report::show_std;

/// Runs the Monte Carlo and prints (or writes) its table.
pub fn run(setup_path: &Path, opts: &SimOptions, runs: usize, out: Option<&Path>, json: bool, quiet: bool) -> Result<ExitCode, Error> {
    if let Some(dir) = out {
        crate::commands::writable_dir(dir)?;
    }
    let s = setup::load(setup_path)?;
    if runs == 0 || opts.poses == 0 {
        let field = if runs == 0 { "--monte-carlo" } else { "--poses" };
        return Err(Error::input(Location::default().field(field), "must be at least 1"));
    }
    // The bound of one random campaign of this size (the prediction for a typical run).
    let p = pool(
        &s.spec,
        &PlanOptions {
            candidates: opts.poses,
            seed: opts.seed,
            planes: opts.planes,
            ..Default::default()
        },
    )
    .map_err(|e| s.locate(e))?;
    let all: Vec<usize> = (0..p.jacobians.len()).collect();
    let bound = predict(&p, &all, &s.spec.limits, opts.seed);
    let bar = progress::bar(runs as u64, "{bar:40} {pos}/{len} runs {eta}", quiet);
    let t0 = std::time::Instant::now();
    let mc = monte_carlo(&s.spec, opts, runs, &|| bar.inc(1));
    let seconds = t0.elapsed().as_secs_f64();
    bar.finish_and_clear();
    let rows: Vec<serde_json::Value> = mc
        .parameters
        .iter()
        .map(|sc| {
            let crb = p
                .free
                .iter()
                .position(|&k| p.layout.params[k].name == sc.name)
                .map(|i| bound.std[i]);
            serde_json::json!({"name": sc.name, "observed": sc.observed, "reported": sc.reported, "bound": crb, "runs": sc.runs})
        })
        .collect();
    let summary = serde_json::json!({
        "runs": mc.runs,
        "failed": mc.failed,
        "poses": opts.poses,
        "seconds": seconds,
        "variance_factor": mc.variance_factor,
        "position_rms": {"observed": mc.position_rms, "predicted": bound.position_rms},
        "validation_rms": mc.validation_rms,
        "parameters": rows,
    });
    let text = serde_json::to_string_pretty(&summary).expect("json");
    if let Some(dir) = out {
        write_file(&dir.join("monte-carlo.json"), &(text.clone() + "\n"))?;
    }
    if json {
        println!("{text}");
    } else if !quiet {
        println!(
            "{}: {} runs of {} poses ({} failed) in {seconds:.1} s; mean variance factor {:.3}",
            s.name, mc.runs, opts.poses, mc.failed, mc.variance_factor
        );
        println!(
            "tool-point accuracy over the workspace: observed {:.2} um RMS, predicted {:.2} um (Cramér–Rao of one such campaign)",
            mc.position_rms * 1e6,
            bound.position_rms * 1e6
        );
        println!(
            "| parameter | observed RMS error | mean reported std | Cramér–Rao std | observed / reported |\n|---|---:|---:|---:|---:|"
        );
        for sc in &mc.parameters {
            let q = p
                .layout
                .index_of(&sc.name)
                .map_or(loopcal_core::params::Quantity::Ratio, |k| p.layout.params[k].quantity);
            let crb = p
                .free
                .iter()
                .position(|&k| p.layout.params[k].name == sc.name)
                .map_or("-".into(), |i| show_std(bound.std[i], q));
            println!(
                "| {} | {} | {} | {crb} | {:.3} |",
                sc.name,
                show_std(sc.observed, q),
                show_std(sc.reported, q),
                sc.observed / sc.reported
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
