//! `loopcal calibrate FOLDER --out DIR`: every `*.toml` setup in FOLDER (not recursive,
//! sorted by name) calibrated in parallel into `DIR/<setup name>/`, with one row per setup
//! in `DIR/summary.csv`. A setup that fails fails its own row only; the exit status is the
//! worst of the setups' (0 ok, 1 not converged or degenerate, 2 bad input or unsolvable).

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use loopcal_core::io::output::write_file;
use loopcal_core::io::setup;
use loopcal_core::{Error, Location};
use rayon::prelude::*;

use crate::commands::{calibrate_campaign, writable_dir};
use crate::progress;

/// Header of `summary.csv` (errors in metres, time in seconds).
pub const SUMMARY_HEADER: &str = "name,status,poses,rms_before,rms_after,validation_rms,seconds,message";

/// How one setup of a batch ended, from best to worst.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Status {
    /// Converged; results written.
    Ok,
    /// The estimator did not converge (results written; exit 1).
    NotConverged,
    /// A suspected degenerate exact fit (results written; exit 1).
    Degenerate,
    /// Bad input, an unsolvable problem or an unwritable folder (nothing or part written; exit 2).
    Error,
}

impl Status {
    /// The `status` cell of `summary.csv`.
    pub fn name(self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::NotConverged => "not_converged",
            Status::Degenerate => "degenerate",
            Status::Error => "error",
        }
    }

    /// The exit status a single `calibrate` of this setup would have.
    pub fn exit_code(self) -> u8 {
        match self {
            Status::Ok => 0,
            Status::NotConverged | Status::Degenerate => 1,
            Status::Error => 2,
        }
    }
}

/// One row of `summary.csv`.
#[derive(Debug, Clone)]
pub struct Row {
    /// The setup file's stem (its output folder's name).
    pub name: String,
    /// How it ended.
    pub status: Status,
    /// Calibration poses (none when the setup failed before calibrating).
    pub poses: Option<usize>,
    /// RMS error of the calibration data before and after calibration (m); none where the
    /// kind has no tool-point error.
    pub rms_before: Option<f64>,
    /// See `rms_before`.
    pub rms_after: Option<f64>,
    /// RMS error of the validation data after calibration (m), when it has some.
    pub validation_rms: Option<f64>,
    /// Wall time of reading, calibrating and writing (s).
    pub seconds: f64,
    /// Why the status is not `ok` (one line), else empty.
    pub message: String,
    /// Warnings of the data and the calibration (in its result.json).
    pub warnings: usize,
}

/// The `*.toml` files in `folder` (not recursive), sorted by name.
pub fn setups(folder: &Path) -> Result<Vec<PathBuf>, Error> {
    let fail = |e: std::io::Error| Error::input(Location::file(folder), format!("cannot read the folder of setups: {e}"));
    let mut files: Vec<PathBuf> = std::fs::read_dir(folder)
        .map_err(fail)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml") && p.is_file())
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(Error::input(
            Location::file(folder),
            "no *.toml setup files in this folder (a batch calibrates every one of them)",
        ));
    }
    Ok(files)
}

/// The setup's name: its file stem.
fn name_of(path: &Path) -> String {
    path.file_stem().map_or_else(String::new, |s| s.to_string_lossy().into_owned())
}

/// Finite values only (NaN stands for "no tool-point error").
fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// Reads, calibrates and writes one setup into `out`; every failure, a panic too, becomes
/// its row.
fn calibrate_one(path: &Path, out: &Path) -> Row {
    let t0 = Instant::now();
    let mut row = Row {
        name: name_of(path),
        status: Status::Error,
        poses: None,
        rms_before: None,
        rms_after: None,
        validation_rms: None,
        seconds: 0.0,
        message: String::new(),
        warnings: 0,
    };
    // Read first (a broken setup leaves no folder), then the folder is checked before the
    // calibration (by calibrate_campaign).
    let run = || -> Result<_, Error> {
        let s = setup::load(path)?;
        let (calib, valid) = s.load_data()?;
        calibrate_campaign(&s, &calib, valid.as_ref(), Some(out))
    };
    match catch_unwind(AssertUnwindSafe(run)) {
        Ok(Ok(c)) => {
            let r = &c.result;
            row.poses = Some(r.calibration.poses);
            row.rms_before = finite(r.calibration.rms_before);
            row.rms_after = finite(r.calibration.rms_after);
            row.validation_rms = r.validation.as_ref().and_then(|v| finite(v.rms_after));
            row.warnings = c.warnings.len();
            (row.status, row.message) = if !r.converged {
                (Status::NotConverged, format!("the estimator did not converge ({})", r.termination))
            } else if r.degenerate {
                (Status::Degenerate, "the fit is a suspected degenerate exact solution".into())
            } else {
                (Status::Ok, String::new())
            };
        }
        Ok(Err(e)) => row.message = e.to_string(),
        Err(_) => row.message = "internal error (a bug in loopcal): the calibration panicked".into(),
    }
    row.message = row.message.replace(['\n', '\r'], " ");
    row.seconds = t0.elapsed().as_secs_f64();
    row
}

/// A CSV cell: quoted when it holds a comma, quote or line break.
fn cell(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// `summary.csv`: [`SUMMARY_HEADER`], then one row per setup (empty cells for what a row
/// lacks).
pub fn summary_csv(rows: &[Row]) -> String {
    let num = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:e}"));
    let mut t = format!("{SUMMARY_HEADER}\n");
    for r in rows {
        t += &format!(
            "{},{},{},{},{},{},{:.3},{}\n",
            cell(&r.name),
            r.status.name(),
            r.poses.map_or(String::new(), |p| p.to_string()),
            num(r.rms_before),
            num(r.rms_after),
            num(r.validation_rms),
            r.seconds,
            cell(&r.message)
        );
    }
    t
}

/// Millimetres for the terminal, "-" where there is no value.
fn mm(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{:.4}", v * 1e3))
}

/// The line printed when a setup finishes.
fn line(r: &Row) -> String {
    let time = format!("{:.2} s", r.seconds);
    match r.status {
        Status::Error => format!("{}: error: {} ({time})", r.name, r.message),
        _ => {
            let mut l = format!("{}: {}", r.name, r.status.name());
            if let Some(p) = r.poses {
                l += &format!(", {p} poses, rms {} mm -> {} mm", mm(r.rms_before), mm(r.rms_after));
            }
            if r.validation_rms.is_some() {
                l += &format!(", validation {} mm", mm(r.validation_rms));
            }
            if r.warnings > 0 {
                l += &format!(", {} warning(s) in its result.json", r.warnings);
            }
            if !r.message.is_empty() {
                l += &format!(": {}", r.message);
            }
            format!("{l} ({time})")
        }
    }
}

/// The summary table printed at the end.
fn table(rows: &[Row]) -> String {
    let mut t = String::from(
        "| setup | status | poses | rms before (mm) | rms after (mm) | validation rms (mm) | seconds |\n|---|---|---:|---:|---:|---:|---:|\n",
    );
    for r in rows {
        t += &format!(
            "| {} | {} | {} | {} | {} | {} | {:.2} |\n",
            r.name,
            r.status.name(),
            r.poses.map_or("-".into(), |p| p.to_string()),
            mm(r.rms_before),
            mm(r.rms_after),
            mm(r.validation_rms),
            r.seconds
        );
    }
    t
}

/// The rows as `--json` prints them.
fn json(rows: &[Row]) -> serde_json::Value {
    let rows: Vec<_> = rows
        .iter()
        .map(|r| {
            serde_json::json!({
                "name": r.name, "status": r.status.name(), "poses": r.poses, "rms_before": r.rms_before,
                "rms_after": r.rms_after, "validation_rms": r.validation_rms, "seconds": r.seconds,
                "message": r.message,
            })
        })
        .collect();
    serde_json::Value::Array(rows)
}

/// Runs the batch: prints a line per setup as it finishes and the summary table (or, with
/// `json`, the rows), writes `out/summary.csv`, and exits with the worst setup's status.
pub fn run(folder: &Path, out: &Path, json_out: bool, quiet: bool) -> Result<ExitCode, Error> {
    let files = setups(folder)?;
    writable_dir(out)?;
    let bar = progress::bar(files.len() as u64, "{bar:40} {pos}/{len} setups [{elapsed}] {msg}", quiet);
    let rows: Vec<Row> = files
        .par_iter()
        .map(|f| {
            let row = calibrate_one(f, &out.join(name_of(f)));
            if !quiet && !json_out {
                bar.suspend(|| println!("{}", line(&row)));
            }
            bar.set_message(row.name.clone());
            bar.inc(1);
            row
        })
        .collect();
    bar.finish_and_clear();
    let summary = out.join("summary.csv");
    write_file(&summary, &summary_csv(&rows))?;
    if json_out {
        println!("{}", serde_json::to_string_pretty(&json(&rows)).expect("json"));
    } else if !quiet {
        print!("{}", table(&rows));
        println!("wrote {} and a folder per setup", summary.display());
    }
    let worst = rows.iter().map(|r| r.status).max().unwrap_or(Status::Ok);
    let failed: Vec<&str> = rows.iter().filter(|r| r.status != Status::Ok).map(|r| r.name.as_str()).collect();
    if !failed.is_empty() {
        eprintln!(
            "error: {} of {} setups failed ({}); see {}",
            failed.len(),
            rows.len(),
            failed.join(", "),
            summary.display()
        );
    }
    Ok(ExitCode::from(worst.exit_code()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_with_commas_or_quotes_are_quoted() {
        assert_eq!(cell("plain"), "plain");
        assert_eq!(cell("a, b"), "\"a, b\"");
        assert_eq!(cell("say \"x\""), "\"say \"\"x\"\"\"");
    }

    #[test]
    fn worst_status_sets_the_exit_code() {
        let worst = [Status::Ok, Status::Error, Status::NotConverged].into_iter().max();
        assert_eq!(worst.map(Status::exit_code), Some(2));
        assert_eq!(Status::Degenerate.exit_code(), 1);
        assert_eq!(Status::Ok.exit_code(), 0);
    }
}
