//! `loopcal compensate`: joint commands that reach target tool positions or poses by the
//! calibrated model (`loopcal_core::control`); the planar arm's by its closed-form inverse
//! kinematics, where a target outside the reachable annulus is refused.

use std::path::Path;
use std::process::ExitCode;

use loopcal_core::control::{command, planar3_command};
use loopcal_core::io::output::write_file;
use loopcal_core::io::setup;
use loopcal_core::io::targets::{commands_csv, read_targets};
use loopcal_core::model::planar3::Planar3Arm;
use loopcal_core::{Error, Location};

/// A command's miss above which the target counts as not reached.
const REACHED: f64 = 1e-6;

/// Runs `loopcal compensate`.
pub fn run(calibrated: &Path, targets: &Path, out: &Path, quiet: bool) -> Result<ExitCode, Error> {
    crate::commands::writable_file(out)?;
    let s = setup::load(calibrated)?;
    let list = read_targets(targets, &s)?;
    let (model, layout) = s.spec.robot.build();
    let phi = layout.nominal();
    let planar = s.spec.robot.as_any().downcast_ref::<Planar3Arm>();
    let rows: Vec<(Option<String>, loopcal_core::control::Command)> = match planar {
        // The planar arm: closed-form inverse kinematics; an unreachable target is an error.
        Some(arm) => list
            .iter()
            .enumerate()
            .map(|(i, (id, t))| {
                planar3_command(&arm.model, &phi, t, &s.spec.limits)
                    .map(|c| (id.clone(), c))
                    .map_err(|e| {
                        let name = id.clone().map_or(format!("row {}", i + 1), |id| format!("target `{id}`"));
                        Error::input(Location::file(targets).line(i + 2), format!("{name}: {e}"))
                    })
            })
            .collect::<Result<_, Error>>()?,
        None => list
            .iter()
            .enumerate()
            .map(|(i, (id, t))| (id.clone(), command(&*model, &phi, 0, t, &s.spec.limits, i as u64)))
            .collect(),
    };
    write_file(out, &commands_csv(&s, &rows))?;
    let missed: Vec<String> = rows
        .iter()
        .enumerate()
        .filter(|(_, r)| r.1.residual > REACHED || !r.1.within_limits)
        .map(|(i, r)| r.0.clone().unwrap_or_else(|| format!("row {}", i + 1)))
        .collect();
    if !missed.is_empty() {
        eprintln!(
            "warning: {} of {} targets not reached within {REACHED} m inside the joint limits ({})",
            missed.len(),
            rows.len(),
            missed.iter().take(10).cloned().collect::<Vec<_>>().join(", ")
        );
    }
    if !quiet {
        let worst = rows.iter().map(|r| r.1.residual).fold(0.0, f64::max);
        println!(
            "{}: {} joint commands by the calibrated model, largest miss {:.3e} m; wrote {}",
            s.name,
            rows.len(),
            worst,
            out.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}
