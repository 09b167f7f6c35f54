//! The commands' work without their printing, for the command line and the Python
//! package: calibrate a setup and write its files, simulate a campaign, compute a
//! mechanism's calibration index.

use std::path::Path;

use loopcal_core::analysis::stats::{closing_poses, ErrorStats};
use loopcal_core::calibrate::samples::average;
use loopcal_core::calibrate::{calibrate, Outcome};
use loopcal_core::campaign::{Campaign, PoseRecord};
use loopcal_core::io::decimal::push_f64;
use loopcal_core::io::output::ResultJson;
use loopcal_core::io::{campaign, mechanism, output, setup};
use loopcal_core::loops::PoseError;
use loopcal_core::{sim, Error, Location};

use crate::report;

/// A calibration and what it wrote.
pub struct Calibrated {
    /// The outcome.
    pub outcome: Outcome,
    /// `result.json`'s contents.
    pub result: ResultJson,
    /// Warnings of the data and the calibration, in order.
    pub warnings: Vec<String>,
    /// Wall time (s) of the two tasks run side by side when the files are written: the
    /// other files, and the report's drawing.
    pub writing_times: Option<(f64, f64)>,
}

/// Creates the output folder.
pub fn make_dir(out: &Path) -> Result<(), Error> {
    std::fs::create_dir_all(out).map_err(|e| Error::input(Location::file(out), format!("cannot create output folder: {e}")))
}

/// Creates folder `dir` and writes and removes a probe file in it.
fn probe(dir: &Path) -> std::io::Result<()> {
    if dir.exists() && !dir.is_dir() {
        return Err(std::io::Error::other("it is a file, not a folder"));
    }
    if let Some(file) = dir.ancestors().skip(1).find(|a| a.exists()).filter(|a| !a.is_dir()) {
        return Err(std::io::Error::other(format!("{} is a file, not a folder", file.display())));
    }
    std::fs::create_dir_all(dir)?;
    // Unique per process and call: batches probe folders from several threads.
    static CALLS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let k = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let probe = dir.join(format!(".loopcal-write-check-{}-{k}", std::process::id()));
    std::fs::write(&probe, b"")?;
    std::fs::remove_file(&probe)
}

/// Creates the output folder `out` and checks that files can be written into it, so that
/// a command fails before it computes anything rather than after.
pub fn writable_dir(out: &Path) -> Result<(), Error> {
    probe(out).map_err(|e| Error::input(Location::file(out), format!("cannot write into this output folder: {e}")))
}

/// Checks, before any work, that the output file `path` can be written: it is not a folder
/// and its folder (created if missing) takes files.
pub fn writable_file(path: &Path) -> Result<(), Error> {
    let fail = |why: String| Error::input(Location::file(path), format!("cannot write this output file: {why}"));
    if path.is_dir() {
        return Err(fail("it is a folder".into()));
    }
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    probe(dir).map_err(|e| fail(format!("folder {}: {e}", dir.display())))
}

/// Calibrates `s` on `calib` (validated on `valid`) and, when `out` is given, writes
/// `result.json`, `calibrated.toml`, `errors.csv` and `report.html` there (`out` is checked
/// first, before the calibration). The stages go to `s.spec.options.progress`.
pub fn calibrate_campaign(s: &setup::Setup, calib: &Campaign, valid: Option<&Campaign>, out: Option<&Path>) -> Result<Calibrated, Error> {
    if let Some(out) = out {
        writable_dir(out)?;
    }
    let mut warnings: Vec<String> = calib
        .warnings
        .iter()
        .chain(valid.iter().flat_map(|v| v.warnings.iter()))
        .cloned()
        .collect();
    let mut o = calibrate(&s.spec, calib, valid).map_err(|e| s.locate(e))?;
    // The report takes the solver's residuals where they are the plain whitened residuals
    // (no pass of its own); no other output reads them: released before the files are
    // written (24 MB at a million position poses).
    let plain_residuals = o.take_plain_residuals();
    o.solve.residuals = nalgebra::DVector::zeros(0);
    warnings.extend(o.warnings.iter().cloned());
    let r = output::result_json(&o);
    let mut writing_times = None;
    if let Some(out) = out {
        let progress = &s.spec.options.progress;
        progress.stage("writing result.json, calibrated.toml, errors.csv");
        // The poses as the calibration saw them: repeated samples averaged.
        let kinds: Vec<_> = s.spec.blocks.iter().map(|b| b.kind).collect();
        let calib = match o.repeated {
            Some(_) => average(&kinds, &calib.poses).0,
            None => std::borrow::Cow::Borrowed(&calib.poses[..]),
        };
        let valid = valid.map(|v| average(&kinds, &v.poses).0);
        // The report (plots) is drawn while the other files are written.
        let ((files, files_time), (html, report_time)) = rayon::join(
            || {
                timed(|| {
                    output::write_result_json(out, &r)?;
                    output::write_calibrated_toml(s, &o, out)?;
                    write_errors_csv(&out.join("errors.csv"), s, &o, &calib, valid.as_deref())?;
                    if let Some(corrected) = &o.solve.corrected {
                        write_corrections_csv(&out.join(CORRECTIONS_CSV), s, corrected)?;
                    }
                    Ok::<_, Error>(())
                })
            },
            || timed(|| report::html(s, &o, &r, &calib, valid.as_deref(), plain_residuals)),
        );
        files?;
        writing_times = Some((files_time, report_time));
        progress.stage("writing report.html");
        output::write_file(&out.join("report.html"), &html)?;
    }
    Ok(Calibrated {
        outcome: o,
        result: r,
        warnings,
        writing_times,
    })
}

/// `f`'s value and its wall time (s).
fn timed<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let t0 = std::time::Instant::now();
    let v = f();
    (v, t0.elapsed().as_secs_f64())
}

/// Most rows (poses x samples x markers) and planes `simulate` writes: far beyond any
/// campaign, and what the machine's memory allows.
pub const MAX_SIMULATED_ROWS: usize = 20_000_000;
/// See [`MAX_SIMULATED_ROWS`].
pub const MAX_PLANES: usize = 1000;

/// Default size of a planted gross error (m).
pub const DEFAULT_OUTLIER_SIZE: f64 = 5e-3;

/// `simulate --outliers F --outlier-size S`: the share `fraction` (0..1) of calibration poses
/// given a gross error of `size` (the setup's length unit; default 5 mm), checked.
pub fn gross_errors(fraction: f64, size: Option<f64>, units: &loopcal_core::io::units::Units) -> Result<sim::GrossErrors, Error> {
    if !(0.0..=1.0).contains(&fraction) {
        return Err(Error::input(
            Location::default().field("--outliers"),
            format!("is a share of the poses, between 0 and 1; got {fraction}"),
        ));
    }
    let size = match size {
        None => DEFAULT_OUTLIER_SIZE,
        Some(v) if v.is_finite() && v > 0.0 && v < 1e6 => v * units.length,
        Some(v) => {
            return Err(Error::input(
                Location::default().field("--outlier-size"),
                format!("must be a positive length in {}; got {v}", units.length_name),
            ))
        }
    };
    Ok(sim::GrossErrors { fraction, size })
}

/// Simulates a campaign of `s` into `out` (the command's files) and returns the summary
/// `simulate --json` prints, with a warning when a constraint took fewer poses.
pub fn simulate_into(s: &setup::Setup, opts: &sim::SimOptions, out: &Path) -> Result<(serde_json::Value, Option<String>), Error> {
    if opts.poses == 0 {
        return Err(Error::input(Location::default().field("--poses"), "must be at least 1"));
    }
    // Sizes checked before anything is drawn or allocated.
    let rows = opts
        .poses
        .saturating_mul(opts.samples.max(1))
        .saturating_mul(s.markers.len().max(1));
    for (field, value, most, what) in [
        ("--poses", rows, MAX_SIMULATED_ROWS, " rows (poses x samples x markers)"),
        ("--validation-poses", opts.validation_poses, MAX_SIMULATED_ROWS, ""),
        ("--planes", opts.planes, MAX_PLANES, ""),
    ] {
        if value > most {
            return Err(Error::input(
                Location::default().field(field),
                format!("{value}{what} is more than loopcal simulates (at most {most})"),
            ));
        }
    }
    writable_dir(out)?;
    let simulated = sim::simulate(&s.spec, opts);
    campaign::write(s, &simulated, out)?;
    let passive: Vec<&str> = s
        .spec
        .blocks
        .iter()
        .filter(|b| b.kind.end_joint().sensed == 0)
        .map(|b| b.kind.name())
        .collect();
    let warning = (simulated.calibration.len() < opts.poses * s.markers.len().max(1) && !passive.is_empty()).then(|| {
        format!(
            "only {} of {} poses could be placed on the `{}` constraint",
            simulated.calibration.len(),
            opts.poses,
            passive.join("+")
        )
    });
    if opts.outliers.is_some() {
        let planted = serde_json::json!({
            "ids": simulated.planted_outliers,
            "size": opts.outliers.map(|g| g.size / s.units.length),
            "unit": s.units.length_name,
        });
        output::write_file(
            &out.join("outliers.json"),
            &(serde_json::to_string_pretty(&planted).expect("json") + "\n"),
        )?;
    }
    let summary = serde_json::json!({
        "planted_outliers": simulated.planted_outliers.len(),
        "setup": out.join("setup.toml"),
        "calibration_poses": simulated.calibration.len() / s.markers.len().max(1),
        "validation_poses": simulated.validation.len() / s.markers.len().max(1),
        "seed": opts.seed,
        "truth": out.join("truth.json"),
    });
    Ok((summary, warning))
}

/// The calibration index of the mechanism file `path`, as `index --json` prints it (with
/// `parameters` and `min_poses` when `parameters` is given), and its description.
pub fn index_of(path: &Path, parameters: Option<usize>) -> Result<(serde_json::Value, String), Error> {
    let m = mechanism::load(path)?;
    let idx = m.index();
    let mut v = serde_json::to_value(&idx).expect("json");
    let mut text = idx.describe();
    if let Some(n) = parameters {
        if let Some(obj) = v.as_object_mut() {
            obj.insert("parameters".into(), serde_json::json!(n));
            obj.insert("min_poses".into(), serde_json::json!(idx.min_poses(n)));
        }
        text += &match idx.min_poses(n) {
            Some(p) => format!("\n{n} parameters need at least {p} poses"),
            None => format!("\nC <= 0: no number of poses identifies {n} parameters"),
        };
    }
    Ok((v, text))
}

/// The file of an errors-in-variables estimator's corrected readings.
pub const CORRECTIONS_CSV: &str = "corrections.csv";

/// Writes `corrections.csv`: the calibration poses with the estimated true readings
/// (`implicit-loop`), in the measurement CSV's own columns and units (one row per pose,
/// its `id`; seed 000, section 5.2).
fn write_corrections_csv(path: &Path, s: &setup::Setup, corrected: &[PoseRecord]) -> Result<(), Error> {
    output::write_file(path, &campaign::csv_text(s, corrected))
}

/// Poses of errors.csv formatted per parallel work item.
const ERROR_ROWS_CHUNK: usize = 2048;

/// Writes `errors.csv` (see [`errors_csv`]) through a buffer, formatting blocks of rows in
/// parallel, so that memory does not grow with the number of poses.
fn write_errors_csv(path: &Path, s: &setup::Setup, o: &Outcome, calib: &[PoseRecord], valid: Option<&[PoseRecord]>) -> Result<(), Error> {
    use std::io::Write;
    let fail = |e: std::io::Error| Error::input(Location::file(path), format!("cannot write file: {e}"));
    let file = output::create_afresh(path).map_err(fail)?;
    let mut w = std::io::BufWriter::with_capacity(1 << 20, file);
    errors_csv(&mut w, s, o, calib, valid).map_err(fail)?;
    w.flush().map_err(fail)
}

/// Per-pose errors (m, rad) before and after calibration, with the joint readings, for
/// plots of error against each joint outside loopcal; dx, dy, dz are the predicted minus
/// the measured tool point for kinds that measure one.
fn errors_csv(
    w: &mut (impl std::io::Write + Send),
    s: &setup::Setup,
    o: &Outcome,
    calib: &[PoseRecord],
    valid: Option<&[PoseRecord]>,
) -> std::io::Result<()> {
    use rayon::prelude::*;
    use std::fmt::Write as _;
    let cols = s.spec.robot.joint_columns();
    writeln!(
        w,
        "set,id,tool,{},error_before,error_after,angle_before,angle_after,dx_before,dy_before,dz_before,dx_after,dy_after,dz_after",
        cols.join(",")
    )?;
    let row = |t: &mut String, name: &str, p: &PoseRecord, b: &PoseError, a: &PoseError| {
        let _ = write!(t, "{name},{},{}", p.id, p.tool + 1);
        for &v in p.q.iter() {
            t.push(',');
            push_f64(t, v);
        }
        if p.q.is_empty() {
            t.push(',');
        }
        for v in [b.position, a.position] {
            t.push(',');
            push_f64(t, v);
        }
        for e in [b, a] {
            t.push(',');
            if let Some(v) = e.angle {
                push_f64(t, v);
            }
        }
        for e in [b, a] {
            match e.delta {
                Some(d) => {
                    for v in [d.x, d.y, d.z] {
                        t.push(',');
                        push_f64(t, v);
                    }
                }
                None => t.push_str(",,,"),
            }
        }
        t.push('\n');
    };
    // The full errors are those the scoring kept, or, for a set too large for them to be
    // kept, recomputed a block of chunks at a time; the chunks are formatted in parallel,
    // each block written while the next is computed.
    let nominal = o.layout.nominal();
    let mut rows = |name: &str, poses: &[PoseRecord], scored: &(ErrorStats, ErrorStats)| -> std::io::Result<()> {
        let poses = closing_poses(&o.loops, poses);
        let whole = |e: &ErrorStats| e.errors.len() == poses.len();
        let kept = (whole(&scored.0) && whole(&scored.1)).then_some((&scored.0.errors[..], &scored.1.errors[..]));
        // One chunk per thread in flight: the text held at once stays about two MiB.
        let per_block = rayon::current_num_threads().max(1) * ERROR_ROWS_CHUNK;
        let text_of = |start: usize, block: &[PoseRecord]| -> Vec<String> {
            let computed;
            let (before, after) = match kept {
                Some((b, a)) => (&b[start..start + block.len()], &a[start..start + block.len()]),
                None => {
                    computed = (
                        o.loops.pose_errors(&*o.model, &nominal, block),
                        o.loops.pose_errors(&*o.model, &o.estimate, block),
                    );
                    (&computed.0[..], &computed.1[..])
                }
            };
            block
                .par_chunks(ERROR_ROWS_CHUNK)
                .zip(before.par_chunks(ERROR_ROWS_CHUNK))
                .zip(after.par_chunks(ERROR_ROWS_CHUNK))
                .map(|((poses, before), after)| {
                    let mut t = String::with_capacity(poses.len() * 400);
                    for ((p, b), a) in poses.iter().zip(before).zip(after) {
                        row(&mut t, name, p, b, a);
                    }
                    t
                })
                .collect()
        };
        let mut pending: Vec<String> = Vec::new();
        for (k, block) in poses.chunks(per_block).enumerate() {
            let (written, next) = rayon::join(
                || pending.iter().try_for_each(|t| w.write_all(t.as_bytes())),
                || text_of(k * per_block, block),
            );
            written?;
            pending = next;
        }
        pending.iter().try_for_each(|t| w.write_all(t.as_bytes()))
    };
    rows("calibration", calib, &o.calibration)?;
    if let (Some(v), Some(scored)) = (valid, &o.validation) {
        rows("validation", v, scored)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// errors.csv from the errors the scoring kept is the file recomputed from the model,
    /// byte for byte, with repeated samples averaged, a validation set, and more poses than
    /// one block of the writing holds.
    #[test]
    fn errors_csv_from_kept_errors_is_the_recomputed_file() {
        let s = setup::parse(crate::bench::EXAMPLE_SETUP, Path::new("examples/puma560/setup.toml")).expect("setup");
        let poses = 2 * rayon::current_num_threads().max(1) * ERROR_ROWS_CHUNK + 7;
        let opts = sim::SimOptions {
            poses,
            validation_poses: 15,
            samples: 2,
            seed: 5,
            ..Default::default()
        };
        let c = sim::simulate(&s.spec, &opts);
        let (calib, valid) = (Campaign::of(c.calibration), Campaign::of(c.validation));
        let mut o = calibrate(&s.spec, &calib, Some(&valid)).expect("calibrates");
        assert!(o.repeated.is_some(), "the samples are averaged");
        let kinds: Vec<_> = s.spec.blocks.iter().map(|b| b.kind).collect();
        let (calib, valid) = (average(&kinds, &calib.poses).0, average(&kinds, &valid.poses).0);
        let file = |o: &Outcome| {
            let mut text = Vec::new();
            errors_csv(&mut text, &s, o, &calib, Some(&valid)).expect("written");
            String::from_utf8(text).expect("UTF-8")
        };
        assert_eq!(o.calibration.0.errors.len(), poses, "the scoring keeps a small set's errors");
        let kept = file(&o);
        for stats in [&mut o.calibration.0, &mut o.calibration.1] {
            stats.errors.clear();
        }
        if let Some((before, after)) = &mut o.validation {
            before.errors.clear();
            after.errors.clear();
        }
        let recomputed = file(&o);
        assert_eq!(kept.lines().count(), 1 + poses + 15);
        assert_eq!(kept, recomputed);
    }
}
