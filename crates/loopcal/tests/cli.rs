//! End-to-end tests of the `loopcal` binary: a simulated campaign is calibrated through the
//! command line, the outputs are checked against the exchange format, and bad inputs (built
//! by editing a simulated campaign's text) must fail with exit status 2 and one clear
//! `error:` line on stderr naming the file and the line or field at fault.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Output;
use std::sync::{Mutex, OnceLock};

use serde_json::Value;
use tempfile::TempDir;

mod support;
use support::{assert_success, describe, read, read_json, repo_file, run, s, stderr, stdout};

// ---------------------------------------------------------------------------------------
// Helpers
// ---------------------------------------------------------------------------------------

fn puma_nominal() -> PathBuf {
    repo_file("examples/puma560/nominal.toml")
}

fn pose_setup() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/ur5_pose.toml")
}

/// Simulated campaigns shared by the tests: each (setup text, poses, seed) is simulated
/// once per test run, then copied into every test's own folder.
fn fixtures() -> &'static Mutex<(TempDir, HashMap<String, PathBuf>)> {
    static FIXTURES: OnceLock<Mutex<(TempDir, HashMap<String, PathBuf>)>> = OnceLock::new();
    FIXTURES.get_or_init(|| {
        let dir = TempDir::new_in(env!("CARGO_TARGET_TMPDIR")).expect("fixture folder");
        Mutex::new((dir, HashMap::new()))
    })
}

/// A simulated campaign of `setup` in `tmp/name` (from the shared fixtures).
fn simulate(tmp: &TempDir, setup: &Path, poses: usize, seed: u64, name: &str) -> PathBuf {
    let key = format!("{poses} {seed}\n{}", read(setup));
    let source = {
        let mut f = fixtures().lock().unwrap_or_else(|e| e.into_inner());
        let next = f.1.len();
        match f.1.get(&key) {
            Some(p) => p.clone(),
            None => {
                // The setup's own folder holds what it refers to (a URDF): simulate from there.
                let out = f.0.path().join(next.to_string());
                simulate_into(setup, poses, seed, &out);
                f.1.insert(key, out.clone());
                out
            }
        }
    };
    let out = tmp.path().join(name);
    std::fs::create_dir_all(&out).unwrap();
    for e in std::fs::read_dir(&source).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), out.join(e.file_name())).unwrap();
    }
    out
}

/// `loopcal simulate SETUP --poses N --seed S --out OUT`.
fn simulate_into(setup: &Path, poses: usize, seed: u64, out: &Path) {
    let o = run(&[
        "simulate",
        s(setup),
        "--poses",
        &poses.to_string(),
        "--seed",
        &seed.to_string(),
        "--out",
        s(out),
    ]);
    assert_eq!(o.status.code(), Some(0), "simulate failed: {}", describe(&o));
    for f in ["setup.toml", "calibration.csv", "validation.csv", "truth.json"] {
        assert!(out.join(f).is_file(), "simulate did not write {f}");
    }
}

/// A simulated PUMA 560 campaign (position measurements, unknown base).
fn puma_campaign(tmp: &TempDir) -> PathBuf {
    simulate(tmp, &puma_nominal(), 40, 11, "sim")
}

/// A simulated UR5 campaign of pose measurements.
fn pose_campaign(tmp: &TempDir) -> PathBuf {
    simulate(tmp, &pose_setup(), 30, 8, "sim")
}

fn calibrate(setup: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["calibrate", s(setup), "--out", s(out)];
    args.extend_from_slice(extra);
    run(&args)
}

/// Simulates a campaign with `campaign`, lets `edit` change its file `name` (`setup.toml`,
/// `calibration.csv`, …) and calibrates it: the run and the edited file's path.
fn calibrate_edited(campaign: impl FnOnce(&TempDir) -> PathBuf, name: &str, edit: impl FnOnce(&Path)) -> (Output, PathBuf) {
    let tmp = TempDir::new().unwrap();
    let sim = campaign(&tmp);
    let file = sim.join(name);
    edit(&file);
    let o = calibrate(&sim.join("setup.toml"), &tmp.path().join("out"), &[]);
    (o, file)
}

/// The 1-based number of the first line of `file` that `is_it` picks.
fn line_number(file: &Path, is_it: impl Fn(&str) -> bool) -> usize {
    read(file).lines().position(is_it).expect("the line") + 1
}

fn write(p: &Path, text: &str) {
    std::fs::write(p, text).unwrap_or_else(|e| panic!("cannot write {}: {e}", p.display()))
}

/// Replaces the `n`-th (1-based) occurrence of `from` in `text` by `to`.
fn replace_nth(text: &str, from: &str, to: &str, n: usize) -> String {
    let (pos, _) = text
        .match_indices(from)
        .nth(n - 1)
        .unwrap_or_else(|| panic!("`{from}` does not occur {n} times in:\n{text}"));
    format!("{}{}{}", &text[..pos], to, &text[pos + from.len()..])
}

fn replace_once(text: &str, from: &str, to: &str) -> String {
    assert_eq!(text.matches(from).count(), 1, "`{from}` must occur exactly once in:\n{text}");
    text.replacen(from, to, 1)
}

/// Edits a setup file in place.
fn edit_setup(setup: &Path, f: impl FnOnce(&str) -> String) {
    let t = read(setup);
    write(setup, &f(&t));
}

/// CSV text as a header and rows of cells (the simulated files have no quoting).
fn split_csv(text: &str) -> (Vec<String>, Vec<Vec<String>>) {
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let header: Vec<String> = lines.next().expect("header").split(',').map(str::to_string).collect();
    let rows = lines.map(|l| l.split(',').map(str::to_string).collect()).collect();
    (header, rows)
}

fn join_csv(header: &[String], rows: &[Vec<String>]) -> String {
    let mut out = header.join(",") + "\n";
    for r in rows {
        out += &(r.join(",") + "\n");
    }
    out
}

fn col(header: &[String], name: &str) -> usize {
    header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column `{name}` in {header:?}"))
}

/// Sets the cell of data row `row` (1-based; the file line is row + 1) in column `name`.
fn set_cell(csv: &Path, row: usize, name: &str, value: &str) {
    let (header, mut rows) = split_csv(&read(csv));
    let c = col(&header, name);
    rows[row - 1][c] = value.to_string();
    write(csv, &join_csv(&header, &rows));
}

/// Removes column `name` from a CSV file.
fn drop_column(csv: &Path, name: &str) {
    let (mut header, mut rows) = split_csv(&read(csv));
    let c = col(&header, name);
    header.remove(c);
    for r in &mut rows {
        r.remove(c);
    }
    write(csv, &join_csv(&header, &rows));
}

/// Asserts the run failed cleanly with bad input: exit status 2 (not a panic), exactly one
/// non-empty stderr line, starting with `error:`, containing `file` and every `needle`.
fn assert_bad_input(o: &Output, file: &Path, needles: &[&str]) -> String {
    let err = stderr(o);
    assert_ne!(o.status.code(), Some(101), "loopcal panicked: {}", describe(o));
    assert!(!err.contains("panicked"), "loopcal panicked: {}", describe(o));
    assert_eq!(o.status.code(), Some(2), "expected exit status 2: {}", describe(o));
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "expected exactly one line on stderr: {}", describe(o));
    let line = lines[0];
    assert!(line.starts_with("error:"), "stderr line must start with `error:`: {}", describe(o));
    assert!(line.len() > "error:".len() + 1, "empty error message: {}", describe(o));
    let f = file.display().to_string();
    assert!(line.contains(&f), "error message does not name the file `{f}`: {}", describe(o));
    for n in needles {
        assert!(line.contains(n), "error message does not contain `{n}`: {}", describe(o));
    }
    // Shown with `--nocapture`, to read the messages.
    println!("{line}");
    line.to_string()
}

fn num(v: &Value, path: &str) -> f64 {
    v.pointer(path)
        .and_then(Value::as_f64)
        .unwrap_or_else(|| panic!("missing number {path} in {v:#}"))
}

/// Checks an error summary (`calibration` or `validation`) of result.json.
fn check_summary(r: &Value, key: &str, poses: u64) {
    let sum = r.get(key).unwrap_or_else(|| panic!("result.json has no `{key}`"));
    assert_eq!(sum["poses"].as_u64(), Some(poses), "{key}.poses");
    for f in ["rms_before", "rms_after", "max_after"] {
        let v = num(sum, &format!("/{f}"));
        assert!(v.is_finite() && v >= 0.0, "{key}.{f} = {v}");
    }
    let (before, after, max) = (num(sum, "/rms_before"), num(sum, "/rms_after"), num(sum, "/max_after"));
    assert!(after < before, "{key}: calibration did not reduce the error ({before} -> {after})");
    assert!(max >= after, "{key}: max_after {max} < rms_after {after}");
}

/// Checks every field of result.json named by the exchange format.
fn check_result_json(r: &Value, calib_poses: u64, valid_poses: u64) {
    assert!(r["converged"].is_boolean(), "converged: {r:#}");
    assert_eq!(r["converged"], Value::Bool(true));
    assert!(r["iterations"].is_u64(), "iterations");
    assert_eq!(r["estimator"].as_str(), Some("lm"));
    let params = r["parameters"].as_array().expect("parameters array");
    assert!(!params.is_empty());
    let mut fixed = Vec::new();
    for p in params {
        let name = p["name"].as_str().unwrap_or_else(|| panic!("parameter without name: {p}"));
        for f in ["nominal", "estimate", "std"] {
            let v = p[f].as_f64().unwrap_or_else(|| panic!("{name}.{f} is not a number: {p}"));
            assert!(v.is_finite(), "{name}.{f} = {v}");
        }
        let std = p["std"].as_f64().unwrap();
        assert!(std >= 0.0, "{name}: negative std");
        match p["status"].as_str() {
            Some("identified") => {}
            Some("fixed") => {
                assert_eq!(std, 0.0, "fixed parameter {name} must have std 0");
                assert_eq!(p["estimate"], p["nominal"], "fixed parameter {name} must keep its nominal value");
                fixed.push(name.to_string());
            }
            other => panic!("{name}: bad status {other:?}"),
        }
    }
    let unid = r["unidentifiable"].as_array().expect("unidentifiable array");
    for u in unid {
        let u = u.as_str().expect("unidentifiable names are strings");
        assert!(fixed.iter().any(|f| f == u), "unidentifiable `{u}` is not a fixed parameter");
    }
    let obs = &r["observability"];
    let rank = obs["rank"].as_u64().expect("observability.rank");
    let identified = params.iter().filter(|p| p["status"] == "identified").count() as u64;
    assert_eq!(rank, identified, "rank should equal the number of identified parameters");
    let cond = num(obs, "/condition_number");
    assert!(cond.is_finite() && cond >= 1.0, "condition_number {cond}");
    check_summary(r, "calibration", calib_poses);
    check_summary(r, "validation", valid_poses);
}

// ---------------------------------------------------------------------------------------
// 1. Happy path
// ---------------------------------------------------------------------------------------

#[test]
fn happy_path_puma560_position() {
    let tmp = TempDir::new().unwrap();
    let sim = simulate(&tmp, &puma_nominal(), 60, 3, "sim");
    let out = tmp.path().join("out");
    let o = calibrate(&sim.join("setup.toml"), &out, &[]);
    assert_success(&o);
    assert!(!stdout(&o).trim().is_empty(), "a normal run prints a summary");

    let r = read_json(&out.join("result.json"));
    // simulate's default: half the calibration poses, at least 10.
    check_result_json(&r, 60, 30);
    // The base was unknown: it is reported among the parameters.
    let names: Vec<&str> = r["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    for b in ["base.x", "base.y", "base.z", "base.roll", "base.pitch", "base.yaw"] {
        assert!(names.contains(&b), "{b} missing from parameters {names:?}");
    }
    // The noise is 20 um per coordinate: the fit must get near it.
    assert!(num(&r, "/calibration/rms_after") < 2e-4, "{r:#}");

    let report = read(&out.join("report.html"));
    assert!(report.contains("<svg"), "report.html has no SVG plot");

    // calibrated.toml feeds back in and starts at the estimate.
    let cal = out.join("calibrated.toml");
    assert!(cal.is_file());
    let out2 = tmp.path().join("out2");
    let o2 = calibrate(&cal, &out2, &[]);
    assert_success(&o2);
    let r2 = read_json(&out2.join("result.json"));
    let after1 = num(&r, "/calibration/rms_after");
    let before2 = num(&r2, "/calibration/rms_before");
    assert!(
        (after1 - before2).abs() <= 1e-9 * after1.abs().max(1e-12),
        "rms_before of the recalibration {before2} != rms_after of the first run {after1}"
    );
    assert_eq!(r2["calibration"]["poses"].as_u64(), Some(60));
    assert!(num(&r2, "/calibration/rms_after") <= before2 * (1.0 + 1e-9));
}

#[test]
fn json_flag_prints_result_json() {
    let tmp = TempDir::new().unwrap();
    let sim = puma_campaign(&tmp);
    let out = tmp.path().join("out");
    let o = calibrate(&sim.join("setup.toml"), &out, &["--json"]);
    assert_success(&o);
    let printed: Value = serde_json::from_str(&stdout(&o)).unwrap_or_else(|e| panic!("stdout is not JSON ({e}): {}", describe(&o)));
    check_result_json(&printed, 40, 20);
    assert_eq!(
        printed,
        read_json(&out.join("result.json")),
        "--json output differs from result.json"
    );
}

/// `--timings` lists every stage once, in order, with a time, and their sum is at most the
/// whole (the side-by-side writing tasks each at most their stage).
#[test]
fn timings_flag_lists_the_stages() {
    let tmp = TempDir::new().unwrap();
    let sim = puma_campaign(&tmp);
    let o = calibrate(&sim.join("setup.toml"), &tmp.path().join("out"), &["--quiet", "--timings"]);
    assert_success(&o);
    assert_eq!(stdout(&o), "", "--timings wrote on stdout");
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    let rows: Vec<(f64, String)> = err
        .lines()
        .skip_while(|l| !l.starts_with("timings"))
        .skip(1)
        .map(|l| {
            let (t, name) = l
                .trim_start()
                .split_once("  ")
                .unwrap_or_else(|| panic!("not a timing row: {l:?}\n{err}"));
            (t.parse().unwrap_or_else(|_| panic!("no time in {l:?}")), name.to_string())
        })
        .collect();
    let names: Vec<&str> = rows.iter().map(|(_, n)| n.trim()).collect();
    let at = |needle: &str| {
        names
            .iter()
            .position(|n| n.starts_with(needle))
            .unwrap_or_else(|| panic!("no stage {needle:?} in\n{err}"))
    };
    assert!(
        names[0].starts_with("reading ") && names[0].ends_with("setup.toml"),
        "the setup first:\n{err}"
    );
    let order = [
        "reading the data",
        "registering",
        "identifying",
        "solving",
        "covariance",
        "scoring",
        "writing result.json",
        "writing report.html",
        "in all",
    ];
    let places: Vec<usize> = order.iter().map(|n| at(n)).collect();
    assert!(places.windows(2).all(|w| w[0] < w[1]), "stages out of order:\n{err}");
    let (total, _) = rows.last().unwrap();
    let stages: f64 = rows
        .iter()
        .filter(|(_, n)| !n.starts_with(' ') && !n.starts_with("in all"))
        .map(|(t, _)| t)
        .sum();
    assert!(
        rows.iter().all(|(t, _)| *t >= 0.0) && stages <= total + 1e-3,
        "stages sum to {stages} ms of {total}:\n{err}"
    );
    let writing = rows[at("writing result.json")].0;
    let parts: Vec<f64> = rows
        .iter()
        .filter(|(_, n)| n.trim_start().starts_with("of which"))
        .map(|(t, _)| *t)
        .collect();
    assert_eq!(parts.len(), 2, "the two writing tasks:\n{err}");
    assert!(
        parts.iter().all(|p| *p <= writing + 1e-3),
        "a writing task outlasts its stage:\n{err}"
    );
}

#[test]
fn quiet_flag_prints_nothing() {
    let tmp = TempDir::new().unwrap();
    let out = tmp.path().join("sim");
    let o = run(&[
        "--quiet",
        "simulate",
        s(&puma_nominal()),
        "--poses",
        "40",
        "--seed",
        "5",
        "--out",
        s(&out),
    ]);
    assert_success(&o);
    assert_eq!(stdout(&o), "", "simulate --quiet printed on stdout");
    let res = tmp.path().join("out");
    let o = calibrate(&out.join("setup.toml"), &res, &["--quiet"]);
    assert_success(&o);
    assert_eq!(stdout(&o), "", "calibrate --quiet printed on stdout");
    assert!(res.join("result.json").is_file());
    let o = calibrate(&out.join("setup.toml"), &res, &["-q"]);
    assert_success(&o);
    assert_eq!(stdout(&o), "", "calibrate -q printed on stdout");
}

// ---------------------------------------------------------------------------------------
// 2. Pose measurements
// ---------------------------------------------------------------------------------------

#[test]
fn pose_campaign_reports_angle_errors() {
    let tmp = TempDir::new().unwrap();
    let sim = simulate(&tmp, &pose_setup(), 40, 4, "sim");
    let header = read(&sim.join("calibration.csv")).lines().next().unwrap().to_string();
    for c in ["qw", "qx", "qy", "qz"] {
        assert!(header.split(',').any(|h| h == c), "pose CSV lacks `{c}`: {header}");
    }
    let out = tmp.path().join("out");
    let o = calibrate(&sim.join("setup.toml"), &out, &[]);
    assert_success(&o);
    let r = read_json(&out.join("result.json"));
    check_result_json(&r, 40, 20);
    for key in ["calibration", "validation"] {
        let b = num(&r, &format!("/{key}/rms_angle_before"));
        let a = num(&r, &format!("/{key}/rms_angle_after"));
        assert!(a.is_finite() && b.is_finite() && a >= 0.0 && a < b, "{key}: rms_angle {b} -> {a}");
    }
    // The tool orientation is visible to a pose measurement.
    let names: Vec<&str> = r["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert!(names.contains(&"tool.roll"), "{names:?}");
}

#[test]
fn units_mm_deg_campaign() {
    let tmp = TempDir::new().unwrap();
    let setup = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/ur5_mm_deg.toml");
    let sim = simulate(&tmp, &setup, 40, 9, "sim");
    let out = tmp.path().join("out");
    let o = calibrate(&sim.join("setup.toml"), &out, &[]);
    assert_success(&o);
    let r = read_json(&out.join("result.json"));
    check_result_json(&r, 40, 20);
    // Outputs are SI: a2 = -425 mm, alpha1 = 90 deg; the noise is 0.02 mm.
    let p = |name: &str| {
        r["parameters"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["name"] == name)
            .unwrap_or_else(|| panic!("no {name}"))
            .clone()
    };
    assert!((num(&p("a2"), "/nominal") + 0.425).abs() < 1e-12, "{}", p("a2"));
    assert!(
        (num(&p("alpha1"), "/nominal") - std::f64::consts::FRAC_PI_2).abs() < 1e-12,
        "{}",
        p("alpha1")
    );
    assert!(num(&r, "/calibration/rms_after") < 2e-4, "{r:#}");
    // calibrated.toml keeps the file units and feeds back in.
    let cal = out.join("calibrated.toml");
    assert!(read(&cal).contains("mm"), "calibrated.toml lost its [units]");
    let out2 = tmp.path().join("out2");
    let o = calibrate(&cal, &out2, &[]);
    assert_success(&o);
    let r2 = read_json(&out2.join("result.json"));
    let (a, b) = (num(&r, "/calibration/rms_after"), num(&r2, "/calibration/rms_before"));
    assert!((a - b).abs() <= 1e-9 * a, "{a} vs {b}");
}

// ---------------------------------------------------------------------------------------
// 3. Bad input: exit status 2, one `error:` line naming the file and line or field
// ---------------------------------------------------------------------------------------

#[test]
fn missing_setup_file() {
    let tmp = TempDir::new().unwrap();
    let setup = tmp.path().join("no-such-setup.toml");
    let o = calibrate(&setup, &tmp.path().join("out"), &[]);
    assert_bad_input(&o, &setup, &[]);
    let o = run(&["simulate", s(&setup), "--out", s(&tmp.path().join("sim"))]);
    assert_bad_input(&o, &setup, &[]);
}

#[test]
fn missing_data_file() {
    let (o, setup) = calibrate_edited(puma_campaign, "setup.toml", |setup| {
        edit_setup(setup, |t| replace_once(t, "data = \"calibration.csv\"", "data = \"missing.csv\""))
    });
    assert_bad_input(&o, &setup.with_file_name("missing.csv"), &["measurement.data", "setup.toml"]);
}

#[test]
fn missing_validation_file() {
    let (o, csv) = calibrate_edited(puma_campaign, "validation.csv", |csv| std::fs::remove_file(csv).unwrap());
    assert_bad_input(&o, &csv, &[]);
}

#[test]
fn toml_syntax_error_names_the_line() {
    let mut line = 0;
    let (o, setup) = calibrate_edited(puma_campaign, "setup.toml", |setup| {
        line = line_number(setup, |l| l.starts_with("sigma = "));
        edit_setup(setup, |t| replace_once(t, "sigma = 0.00002", "sigma = 0.00002 0.1"));
    });
    assert_bad_input(&o, &setup, &[&format!("line {line}")]);
}

#[test]
fn toml_unclosed_table_header_names_the_line() {
    let mut line = 0;
    let (o, setup) = calibrate_edited(puma_campaign, "setup.toml", |setup| {
        line = line_number(setup, |l| l == "[robot.tool]");
        edit_setup(setup, |t| replace_once(t, "[robot.tool]", "[robot.tool"));
    });
    assert_bad_input(&o, &setup, &[&format!("line {line}")]);
}

#[test]
fn unknown_joint_type_names_the_field() {
    let (o, setup) = calibrate_edited(puma_campaign, "setup.toml", |setup| {
        edit_setup(setup, |t| replace_nth(t, "type = \"revolute\"", "type = \"spherical\"", 2))
    });
    assert_bad_input(&o, &setup, &["robot.joints[2].type", "spherical"]);
}

#[test]
fn unknown_convention_names_the_field() {
    let (o, setup) = calibrate_edited(puma_campaign, "setup.toml", |setup| {
        edit_setup(setup, |t| replace_once(t, "convention = \"dh\"", "convention = \"craig\""))
    });
    assert_bad_input(&o, &setup, &["robot.convention", "craig"]);
}

#[test]
fn unknown_measurement_kind_names_the_field() {
    let (o, setup) = calibrate_edited(puma_campaign, "setup.toml", |setup| {
        edit_setup(setup, |t| replace_once(t, "kind = \"position\"", "kind = \"sonar\""))
    });
    assert_bad_input(&o, &setup, &["measurement.kind", "sonar"]);
}

#[test]
fn negative_sigma_names_the_field() {
    let (o, setup) = calibrate_edited(puma_campaign, "setup.toml", |setup| {
        edit_setup(setup, |t| replace_once(t, "sigma = 0.00002", "sigma = -0.00002"))
    });
    assert_bad_input(&o, &setup, &["measurement.sigma"]);
}

#[test]
fn csv_missing_measurement_column() {
    let (o, csv) = calibrate_edited(puma_campaign, "calibration.csv", |csv| drop_column(csv, "z"));
    assert_bad_input(&o, &csv, &["`z`", "line 1"]);
}

#[test]
fn csv_non_numeric_cell() {
    let (o, csv) = calibrate_edited(puma_campaign, "calibration.csv", |csv| set_cell(csv, 5, "q3", "abc"));
    assert_bad_input(&o, &csv, &["line 6", "q3", "abc"]);
}

#[test]
fn csv_nan_cell() {
    let (o, csv) = calibrate_edited(puma_campaign, "calibration.csv", |csv| set_cell(csv, 7, "y", "NaN"));
    assert_bad_input(&o, &csv, &["line 8", "`y`"]);
}

#[test]
fn csv_inf_cell() {
    let (o, csv) = calibrate_edited(puma_campaign, "calibration.csv", |csv| set_cell(csv, 2, "q1", "inf"));
    assert_bad_input(&o, &csv, &["line 3", "q1"]);
}

#[test]
fn csv_bad_cell_in_validation_file() {
    let (o, csv) = calibrate_edited(puma_campaign, "validation.csv", |csv| set_cell(csv, 3, "x", "1.0.0"));
    assert_bad_input(&o, &csv, &["line 4", "`x`"]);
}

#[test]
fn csv_extra_joint_column() {
    let (o, csv) = calibrate_edited(puma_campaign, "calibration.csv", |csv| {
        let (mut header, mut rows) = split_csv(&read(csv));
        let at = col(&header, "q6") + 1;
        header.insert(at, "q7".into());
        for r in &mut rows {
            r.insert(at, "0.1".into());
        }
        write(csv, &join_csv(&header, &rows));
    });
    assert_bad_input(&o, &csv, &["q7", "6 joints"]);
}

#[test]
fn csv_missing_joint_column() {
    let (o, csv) = calibrate_edited(puma_campaign, "calibration.csv", |csv| drop_column(csv, "q6"));
    assert_bad_input(&o, &csv, &["q6", "6 joints"]);
}

#[test]
fn too_few_poses() {
    let (o, csv) = calibrate_edited(puma_campaign, "calibration.csv", |csv| {
        let (header, rows) = split_csv(&read(csv));
        write(csv, &join_csv(&header, &rows[..3]));
    });
    assert_bad_input(&o, &csv, &["poses"]);
}

#[test]
fn header_only_csv() {
    let (o, csv) = calibrate_edited(puma_campaign, "calibration.csv", |csv| {
        let (header, _) = split_csv(&read(csv));
        write(csv, &join_csv(&header, &[]));
    });
    assert_bad_input(&o, &csv, &[]);
}

#[test]
fn pose_quaternion_far_from_unit_norm() {
    let row = 4;
    let (o, csv) = calibrate_edited(pose_campaign, "calibration.csv", |csv| {
        let (header, mut rows) = split_csv(&read(csv));
        for c in ["qw", "qx", "qy", "qz"] {
            let k = col(&header, c);
            let v: f64 = rows[row - 1][k].parse().unwrap();
            rows[row - 1][k] = format!("{}", v * 1.2);
        }
        write(csv, &join_csv(&header, &rows));
    });
    assert_bad_input(&o, &csv, &[&format!("line {}", row + 1), "norm"]);
}

#[test]
fn pose_setup_without_sigma_angle() {
    let (o, setup) = calibrate_edited(pose_campaign, "setup.toml", |setup| {
        let text = read(setup);
        let line = text
            .lines()
            .find(|l| l.starts_with("sigma_angle"))
            .expect("sigma_angle line")
            .to_string();
        edit_setup(setup, |t| replace_once(t, &format!("{line}\n"), ""));
    });
    assert_bad_input(&o, &setup, &["measurement.sigma_angle"]);
}

#[test]
fn explicit_list_with_unobservable_pair() {
    let (o, setup) = calibrate_edited(puma_campaign, "setup.toml", |setup| {
        // Axes 2 and 3 of the PUMA are parallel: d2 and d3 move the tool along the same line.
        edit_setup(setup, |t| {
            replace_once(t, "parameters = \"auto\"", "parameters = [\"a2\", \"d2\", \"d3\"]")
        });
    });
    let line = assert_bad_input(&o, &setup, &["identify.parameters", "unobservable"]);
    assert!(
        line.contains("d2") || line.contains("d3"),
        "the message should name d2 or d3: {line}"
    );
}

#[test]
fn explicit_list_with_unknown_parameter() {
    let (o, setup) = calibrate_edited(puma_campaign, "setup.toml", |setup| {
        edit_setup(setup, |t| replace_once(t, "parameters = \"auto\"", "parameters = [\"a2\", \"d9\"]"));
    });
    assert_bad_input(&o, &setup, &["identify.parameters", "d9"]);
}

#[test]
fn degenerate_data_for_unknown_base() {
    let (o, csv) = calibrate_edited(puma_campaign, "calibration.csv", |csv| {
        let (header, mut rows) = split_csv(&read(csv));
        let first = rows[0].clone();
        for r in rows.iter_mut() {
            for j in 1..=6 {
                let k = col(&header, &format!("q{j}"));
                r[k] = first[k].clone();
            }
        }
        write(csv, &join_csv(&header, &rows));
    });
    assert_bad_input(&o, &csv, &[]);
}

#[test]
fn simulate_zero_poses_is_bad_input() {
    let tmp = TempDir::new().unwrap();
    let o = run(&["simulate", s(&puma_nominal()), "--poses", "0", "--out", s(&tmp.path().join("sim"))]);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    let err = stderr(&o);
    assert!(err.starts_with("error:") && err.contains("--poses"), "{}", describe(&o));
}

#[test]
fn nan_in_setup_names_the_field() {
    let (o, setup) = calibrate_edited(puma_campaign, "setup.toml", |setup| {
        edit_setup(setup, |t| replace_once(t, "a = 0.4318", "a = nan"))
    });
    assert_bad_input(&o, &setup, &["robot.joints[2].a"]);
}

#[test]
fn negative_joint_sigma_names_the_field() {
    let (o, setup) = calibrate_edited(puma_campaign, "setup.toml", |setup| {
        edit_setup(setup, |t| replace_once(t, "joint_sigma = 0.0", "joint_sigma = -1.0e-5"))
    });
    assert_bad_input(&o, &setup, &["measurement.joint_sigma"]);
}

#[test]
fn unknown_setup_key_names_the_line() {
    let mut line = 0;
    let (o, setup) = calibrate_edited(puma_campaign, "setup.toml", |setup| {
        line = line_number(setup, |l| l.starts_with("sigma = "));
        edit_setup(setup, |t| replace_once(t, "sigma = 0.00002", "sigmaa = 0.00002"));
    });
    assert_bad_input(&o, &setup, &[&format!("line {line}"), "sigmaa"]);
}

#[test]
fn missing_required_setup_field() {
    let (o, setup) = calibrate_edited(puma_campaign, "setup.toml", |setup| {
        edit_setup(setup, |t| replace_once(t, "sigma = 0.00002\n", ""))
    });
    assert_bad_input(&o, &setup, &["sigma"]);
}

#[test]
fn empty_setup_file() {
    let tmp = TempDir::new().unwrap();
    let setup = tmp.path().join("empty.toml");
    write(&setup, "");
    let o = calibrate(&setup, &tmp.path().join("out"), &[]);
    assert_bad_input(&o, &setup, &[]);
}

#[test]
fn robot_without_joints() {
    let tmp = TempDir::new().unwrap();
    let setup = tmp.path().join("setup.toml");
    write(
        &setup,
        "[robot]\nconvention = \"dh\"\n\n[measurement]\nkind = \"position\"\nsigma = 1e-5\ndata = \"c.csv\"\n",
    );
    let o = calibrate(&setup, &tmp.path().join("out"), &[]);
    assert_bad_input(&o, &setup, &["robot.joints"]);
}

#[test]
fn csv_row_with_missing_cells() {
    let (o, csv) = calibrate_edited(puma_campaign, "calibration.csv", |csv| {
        let (header, mut rows) = split_csv(&read(csv));
        rows[9].pop();
        write(csv, &join_csv(&header, &rows));
    });
    assert_bad_input(&o, &csv, &["line 11"]);
}

#[test]
fn csv_empty_cell() {
    let (o, csv) = calibrate_edited(puma_campaign, "calibration.csv", |csv| set_cell(csv, 12, "x", ""));
    assert_bad_input(&o, &csv, &["line 13", "`x`"]);
}

#[test]
fn empty_csv_file() {
    let (o, csv) = calibrate_edited(puma_campaign, "calibration.csv", |csv| write(csv, ""));
    assert_bad_input(&o, &csv, &[]);
}

#[test]
fn pose_csv_nan_quaternion() {
    let (o, csv) = calibrate_edited(pose_campaign, "calibration.csv", |csv| {
        set_cell(csv, 6, "qz", "nan");
    });
    assert_bad_input(&o, &csv, &["line 7", "qz"]);
}

#[test]
fn pose_csv_zero_quaternion() {
    let (o, csv) = calibrate_edited(pose_campaign, "calibration.csv", |csv| {
        for c in ["qw", "qx", "qy", "qz"] {
            set_cell(csv, 6, c, "0");
        }
    });
    assert_bad_input(&o, &csv, &["line 7"]);
}

#[test]
fn too_few_poses_with_known_base() {
    // calibrated.toml has a known base, so registration does not catch the shortage.
    let tmp = TempDir::new().unwrap();
    let sim = puma_campaign(&tmp);
    let out = tmp.path().join("out");
    let o = calibrate(&sim.join("setup.toml"), &out, &[]);
    assert_success(&o);
    let csv = sim.join("calibration.csv");
    let (header, rows) = split_csv(&read(&csv));
    write(&csv, &join_csv(&header, &rows[..3]));
    let o = calibrate(&out.join("calibrated.toml"), &tmp.path().join("out2"), &[]);
    // calibrated.toml refers to the data relative to its folder (`../sim/calibration.csv`),
    // so the message may name the file through that path.
    let line = assert_bad_input(&o, Path::new("calibration.csv"), &["poses"]);
    assert!(line.contains("sim"), "{line}");
}

#[test]
fn unwritable_output_folder() {
    let tmp = TempDir::new().unwrap();
    let sim = puma_campaign(&tmp);
    let blocker = tmp.path().join("a-file");
    write(&blocker, "not a folder");
    let out = blocker.join("out");
    let o = calibrate(&sim.join("setup.toml"), &out, &[]);
    assert_bad_input(&o, &out, &[]);
}

#[test]
fn unknown_csv_column_is_a_warning() {
    let (o, _) = calibrate_edited(puma_campaign, "calibration.csv", |csv| {
        let (mut header, mut rows) = split_csv(&read(csv));
        header.push("temperature".into());
        for r in &mut rows {
            r.push("21.5".into());
        }
        write(csv, &join_csv(&header, &rows));
    });
    assert_success(&o);
    let err = stderr(&o);
    assert!(
        err.lines().any(|l| l.starts_with("warning:") && l.contains("temperature")),
        "{}",
        describe(&o)
    );
}

#[test]
fn columns_in_any_order() {
    let tmp = TempDir::new().unwrap();
    let sim = puma_campaign(&tmp);
    let reference = tmp.path().join("ref");
    let o = calibrate(&sim.join("setup.toml"), &reference, &[]);
    assert_success(&o);
    let csv = sim.join("calibration.csv");
    let (header, rows) = split_csv(&read(&csv));
    let order: Vec<usize> = (0..header.len()).rev().collect();
    let pick = |r: &Vec<String>| order.iter().map(|&k| r[k].clone()).collect::<Vec<_>>();
    let rows: Vec<Vec<String>> = rows.iter().map(pick).collect();
    write(&csv, &join_csv(&pick(&header), &rows));
    let out = tmp.path().join("out");
    let o = calibrate(&sim.join("setup.toml"), &out, &[]);
    assert_success(&o);
    let (a, b) = (read_json(&reference.join("result.json")), read_json(&out.join("result.json")));
    let (ra, rb) = (num(&a, "/calibration/rms_after"), num(&b, "/calibration/rms_after"));
    assert!((ra - rb).abs() <= 1e-9 * ra, "{ra} vs {rb}");
}

#[test]
fn index_missing_mechanism_file() {
    let tmp = TempDir::new().unwrap();
    let m = tmp.path().join("no-such-mechanism.toml");
    let o = run(&["index", s(&m), "--json"]);
    assert_bad_input(&o, &m, &[]);
}

// ---------------------------------------------------------------------------------------
// 4. Help
// ---------------------------------------------------------------------------------------

fn assert_help_has_example(args: &[&str]) {
    let o = run(args);
    assert_eq!(o.status.code(), Some(0), "loopcal {args:?}: {}", describe(&o));
    assert!(stdout(&o).contains("Example"), "loopcal {args:?} has no Example: {}", describe(&o));
}

#[test]
fn top_level_help_has_example() {
    assert_help_has_example(&["--help"]);
}

#[test]
fn subcommand_help_has_examples() {
    for sub in ["calibrate", "simulate", "index", "convert", "methods", "bench"] {
        assert_help_has_example(&[sub, "--help"]);
    }
}

// ---- Closed-loop kinds and mixed campaigns: bad input ----

/// A setup closing the PUMA with `kind` (known base), simulated into `tmp/name`.
fn closed_campaign(tmp: &TempDir, kind: &str, poses: usize, name: &str) -> PathBuf {
    let text = read(&puma_nominal())
        .replace("kind = \"position\"", &format!("kind = \"{kind}\"\nsigma_angle = 1.0e-4"))
        .replace(
            "[robot.tool]",
            "[robot.base]\nxyz = [1.2, 0.3, -0.2]\nrpy = [0.0, 0.0, 2.5]\n\n[robot.tool]",
        );
    let setup = tmp.path().join(format!("{name}.toml"));
    write(&setup, &text);
    simulate(tmp, &setup, poses, 3, name)
}

/// The PUMA with a laser tracker and a touch table in one campaign.
fn mixed_campaign(tmp: &TempDir) -> PathBuf {
    let text = read(&puma_nominal()).replace(
        "kind = \"position\"\nsigma = 2.0e-5",
        "kind = \"mixed\"\n\n[[measurement.blocks]]\nname = \"tracker\"\nkind = \"position\"\nsigma = 2.0e-5\n\n[[measurement.blocks]]\nname = \"table\"\nkind = \"plane\"\nsigma = 2.0e-5\n\n[measurement.x]",
    );
    // Move the remaining [measurement] keys above the blocks.
    let text = text.replace(
        "kind = \"mixed\"",
        "kind = \"mixed\"\njoint_sigma = 0.0\ndata = \"calibration.csv\"",
    );
    let text = text.replace("\n\n[measurement.x]\njoint_sigma = 0.0\ndata = \"calibration.csv\"", "");
    let setup = tmp.path().join("mixed.toml");
    write(&setup, &text);
    simulate(tmp, &setup, 40, 5, "mixed")
}

#[test]
fn mixed_campaign_calibrates() {
    let tmp = TempDir::new().unwrap();
    let sim = mixed_campaign(&tmp);
    let out = tmp.path().join("out");
    let o = calibrate(&sim.join("setup.toml"), &out, &[]);
    assert_success(&o);
    let r = read_json(&out.join("result.json"));
    assert_eq!(r["kind"], "position+plane");
    assert_eq!(r["equations_per_pose"]["blocks"][1]["measured"], 1);
}

#[test]
fn unknown_block_kind_names_the_field() {
    let (o, setup) = calibrate_edited(mixed_campaign, "setup.toml", |setup| {
        edit_setup(setup, |t| replace_once(t, "kind = \"plane\"", "kind = \"sphere\""))
    });
    assert_bad_input(&o, &setup, &["measurement.blocks[2].kind", "sphere"]);
}

#[test]
fn mixed_row_in_no_block_names_the_line() {
    let (o, csv) = calibrate_edited(mixed_campaign, "calibration.csv", |csv| set_cell(csv, 3, "block", "camera"));
    assert_bad_input(&o, &csv, &["line 4", "`camera`", "no block"]);
}

#[test]
fn mixed_campaign_without_block_column() {
    let (o, csv) = calibrate_edited(mixed_campaign, "calibration.csv", |csv| drop_column(csv, "block"));
    assert_bad_input(&o, &csv, &["`block`"]);
}

#[test]
fn block_data_lacking_its_columns() {
    for (kind, name, column) in [("distance", "lvdt", "distance"), ("theodolite", "theo", "tilt")] {
        let (o, csv) = calibrate_edited(
            |tmp| closed_campaign(tmp, kind, 30, name),
            "calibration.csv",
            |csv| drop_column(csv, column),
        );
        assert_bad_input(&o, &csv, &[&format!("missing column `{column}`")]);
    }
}

#[test]
fn constraint_with_too_few_poses_for_its_own_parameters() {
    let tmp = TempDir::new().unwrap();
    // A line has 6 parameters of its own; 2 poses give 4 equations.
    let sim = closed_campaign(&tmp, "line", 2, "line");
    let o = calibrate(&sim.join("setup.toml"), &tmp.path().join("out"), &[]);
    assert_bad_input(
        &o,
        &sim.join("calibration.csv"),
        &["too few poses for the `line` block's own geometry"],
    );
}

#[test]
fn unknown_guess_of_a_block_parameter() {
    let (o, setup) = calibrate_edited(
        |tmp| closed_campaign(tmp, "point", 30, "point"),
        "setup.toml",
        |setup| edit_setup(setup, |t| t.replace("[measurement]\n", "[measurement]\npivot.x = 0.5\n")),
    );
    assert_bad_input(&o, &setup, &["pivot.x", "not a parameter of a `point` measurement"]);
}

#[test]
fn closed_loop_calibrated_toml_feeds_back_with_its_geometry() {
    let tmp = TempDir::new().unwrap();
    let sim = closed_campaign(&tmp, "plane", 60, "plane");
    let out = tmp.path().join("out");
    let o = calibrate(&sim.join("setup.toml"), &out, &[]);
    assert_success(&o);
    let cal = read(&out.join("calibrated.toml"));
    assert!(cal.contains("[measurement.plane0]"), "the plane's estimate is written back:\n{cal}");
    let out2 = tmp.path().join("out2");
    let o = calibrate(&out.join("calibrated.toml"), &out2, &[]);
    assert_success(&o);
    let (a, b) = (read_json(&out.join("result.json")), read_json(&out2.join("result.json")));
    let after = num(&a, "/calibration/rms_after");
    assert!((num(&b, "/calibration/rms_before") - after).abs() < 1e-9 + 1e-6 * after);
    assert_eq!(
        b["warnings"]
            .as_array()
            .map(|w| w.iter().any(|x| x.as_str().unwrap().contains("no length reference"))),
        Some(true)
    );
}

#[test]
fn convert_dh_to_urdf_and_back() {
    let tmp = TempDir::new().unwrap();
    let urdf = tmp.path().join("puma.urdf");
    let o = run(&["convert", s(&puma_nominal()), "--out", s(&urdf)]);
    assert_success(&o);
    assert!(read(&urdf).contains("<robot name=\"puma560\">"));
    let o = run(&[
        "convert",
        s(&urdf),
        "--base-link",
        "base_link",
        "--tip-link",
        "tool0",
        "--convention",
        "mdh",
    ]);
    assert_success(&o);
    let table = stdout(&o);
    assert!(
        table.contains("convention = \"mdh\"") && table.matches("[[robot.joints]]").count() == 6,
        "{table}"
    );
    // The table reads back as a setup (with a measurement section added).
    let setup = tmp.path().join("back.toml");
    write(
        &setup,
        &format!("{table}\n[measurement]\nkind = \"position\"\nsigma = 2.0e-5\ndata = \"none.csv\"\n"),
    );
    let o = run(&["simulate", s(&setup), "--poses", "20", "--out", s(&tmp.path().join("sim"))]);
    assert_success(&o);
    let o = run(&["convert", s(&urdf)]);
    assert_bad_input(&o, Path::new("--base-link"), &["--base-link"]);
}

#[test]
fn weighted_estimator_without_joint_noise_names_the_field() {
    let (o, setup) = calibrate_edited(puma_campaign, "setup.toml", |setup| {
        edit_setup(setup, |t| format!("{t}\n[method]\nestimator = \"weighted\"\n"))
    });
    assert_bad_input(&o, &setup, &["method.estimator", "joint_sigma"]);
}

#[test]
fn block_in_validation_only_names_the_validation_file() {
    let (o, csv) = calibrate_edited(mixed_campaign, "calibration.csv", |csv| {
        let (header, rows) = split_csv(&read(csv));
        let b = col(&header, "block");
        let tracker: Vec<Vec<String>> = rows.into_iter().filter(|r| r[b] == "tracker").collect();
        write(csv, &join_csv(&header, &tracker));
    });
    assert_bad_input(
        &o,
        &csv.with_file_name("validation.csv"),
        &["`table` block", "no calibration poses"],
    );
}

#[test]
fn one_sided_prior_is_accepted() {
    let (o, _) = calibrate_edited(
        |tmp| closed_campaign(tmp, "plane", 60, "plane"),
        "setup.toml",
        |setup| edit_setup(setup, |t| t.replace("[identify]\n", "[identify]\nprior_length = 0.002\n")),
    );
    assert_success(&o);
}

// ---- Planning and compensation ----

#[test]
fn plan_writes_joint_targets_and_predicts() {
    let tmp = TempDir::new().unwrap();
    let out = tmp.path().join("plan.csv");
    let o = run(&[
        "plan",
        s(&puma_nominal()),
        "--poses",
        "20",
        "--candidates",
        "500",
        "--out",
        s(&out),
        "--json",
        "--how-many",
    ]);
    assert_success(&o);
    let v: Value = serde_json::from_str(&stdout(&o)).unwrap_or_else(|e| panic!("plan --json is not JSON: {e}\n{}", describe(&o)));
    assert_eq!(v["poses"], 20);
    assert_eq!(v["criterion"], "d-optimal");
    let rms = num(&v, "/predicted/position_rms");
    assert!(rms > 0.0 && rms < 1e-3, "{rms}");
    assert!(v["predicted"]["std"]["a2"].as_f64().unwrap() > 0.0);
    let (header, rows) = split_csv(&read(&out));
    assert_eq!(header, ["q1", "q2", "q3", "q4", "q5", "q6"]);
    assert_eq!(rows.len(), 20);
    assert!(tmp.path().join("plan.how-many.svg").is_file());
    assert!(v["how_many"].as_array().is_some_and(|rows| !rows.is_empty()), "{v}");
    // Candidates from a workspace box, by inverse kinematics.
    let o = run(&[
        "plan",
        s(&puma_nominal()),
        "--poses",
        "15",
        "--workspace-box=-0.5,-0.5,0.3,0.5,0.5,0.9",
        "--out",
        s(&out),
    ]);
    assert_success(&o);
    assert!(stdout(&o).contains("box points reached"), "{}", describe(&o));
    assert_eq!(split_csv(&read(&out)).1.len(), 15);
    // The plan's targets read back as candidates.
    let o = run(&[
        "plan",
        s(&puma_nominal()),
        "--poses",
        "12",
        "--candidates-file",
        s(&out),
        "--out",
        s(&tmp.path().join("p2.csv")),
    ]);
    assert_success(&o);
}

/// The instrument comparison: every instrument gets a row; two position trackers on the same
/// poses differ in predicted accuracy by exactly their noise ratio (the bound scales with
/// sigma), and the Monte Carlo agrees with the prediction for the laser tracker.
#[test]
fn plan_compares_instruments() {
    let tmp = TempDir::new().unwrap();
    let out = tmp.path().join("plan.csv");
    let o = run(&[
        "plan",
        s(&puma_nominal()),
        "--poses",
        "20",
        "--candidates",
        "400",
        "--out",
        s(&out),
        "--json",
        "--compare-instruments",
        "--monte-carlo",
        "4",
    ]);
    assert_success(&o);
    let v: Value = serde_json::from_str(&stdout(&o)).unwrap();
    let rows = v["instruments"].as_array().unwrap();
    let names: Vec<&str> = rows.iter().map(|r| r["instrument"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        ["laser tracker", "optical tracker", "magnetic tracker", "ball bar", "plane probe"]
    );
    let pred = |i: usize| rows[i]["predicted_position_rms"].as_f64().unwrap_or_else(|| panic!("{}", rows[i]));
    let ratio = pred(1) / pred(0);
    assert!((ratio - 125.0 / 20.0).abs() < 0.01 * ratio, "optical / laser {ratio}");
    assert!(pred(2) > pred(1));
    let observed = rows[0]["observed_position_rms"].as_f64().unwrap();
    assert!(observed > 0.5 * pred(0) && observed < 2.0 * pred(0), "{observed} vs {}", pred(0));
    let svg = read(&tmp.path().join("plan.instruments.svg"));
    assert!(svg.contains("<svg") && svg.contains("magnetic tracker"), "{svg}");
}

#[test]
fn plan_bad_input() {
    let tmp = TempDir::new().unwrap();
    let out = tmp.path().join("plan.csv");
    // Fewer poses than the calibration index allows: say how many are needed.
    let o = run(&["plan", s(&puma_nominal()), "--poses", "5", "--candidates", "300", "--out", s(&out)]);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    let e = stderr(&o);
    assert!(
        e.starts_with("error:") && e.contains("--poses") && e.contains("at least 9 poses"),
        "{e}"
    );
    // An unknown criterion.
    let o = run(&["plan", s(&puma_nominal()), "--criterion", "a-optimal", "--out", s(&out)]);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    assert!(
        stderr(&o).contains("--criterion") && stderr(&o).contains("a-optimal"),
        "{}",
        describe(&o)
    );
    // Candidates with the wrong joint columns.
    let cand = tmp.path().join("cand.csv");
    write(&cand, "q1,q2,q3,q4,q5\n0,0,0,0,0\n");
    let o = run(&["plan", s(&puma_nominal()), "--candidates-file", s(&cand), "--out", s(&out)]);
    assert_bad_input(&o, &cand, &["q6"]);
    write(&cand, "q1,q2,q3,q4,q5,q6,q7\n0,0,0,0,0,0,0\n");
    let o = run(&["plan", s(&puma_nominal()), "--candidates-file", s(&cand), "--out", s(&out)]);
    assert_bad_input(&o, &cand, &["q7"]);
    // A malformed, an inverted and an unreachable workspace box.
    for (b, says) in [
        ("0,0,0,1,1", "six"),
        ("0,0,x,1,1,1", "six finite"),
        ("0,0,1,1,1,0.5", "zmin"),
        ("5,5,5,6,6,6", "reaches none"),
    ] {
        let o = run(&["plan", s(&puma_nominal()), &format!("--workspace-box={b}"), "--out", s(&out)]);
        assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
        let e = stderr(&o);
        assert!(
            e.starts_with("error:") && e.contains("--workspace-box") && e.contains(says),
            "{b}: {e}"
        );
    }
    // Every candidate at the wrist singularity (q5 = 0 aligns joints 4 and 6).
    let rows: String = (0..40)
        .map(|i| format!("{},{},{},{},0,{}\n", 0.05 * i as f64, 0.5, -0.4, 0.3, 0.2))
        .collect();
    write(&cand, &format!("q1,q2,q3,q4,q5,q6\n{rows}"));
    let o = run(&[
        "plan",
        s(&puma_nominal()),
        "--poses",
        "10",
        "--candidates-file",
        s(&cand),
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    assert!(stderr(&o).contains("near-singular"), "{}", describe(&o));
}

#[test]
fn compensated_commands_and_monte_carlo() {
    let tmp = TempDir::new().unwrap();
    let sim = puma_campaign(&tmp);
    let res = tmp.path().join("res");
    let o = calibrate(&sim.join("setup.toml"), &res, &[]);
    assert_success(&o);
    // Targets: the measured validation points, with their joint readings as seeds.
    let (header, rows) = split_csv(&read(&sim.join("validation.csv")));
    let targets = tmp.path().join("targets.csv");
    write(&targets, &join_csv(&header, &rows));
    let commands = tmp.path().join("commands.csv");
    let compensate = || run(&["compensate", s(&res.join("calibrated.toml")), s(&targets), "--out", s(&commands)]);
    let o = compensate();
    assert_success(&o);
    let (h, c) = split_csv(&read(&commands));
    assert_eq!(h, ["id", "q1", "q2", "q3", "q4", "q5", "q6", "residual"]);
    assert_eq!(c.len(), rows.len());
    for r in &c {
        assert!(r[7].parse::<f64>().unwrap() < 1e-9, "{r:?}");
    }
    // Without an `id` column, the commands have none either (the exchange format's columns).
    drop_column(&targets, "id");
    let o = compensate();
    assert_success(&o);
    assert_eq!(split_csv(&read(&commands)).0, ["q1", "q2", "q3", "q4", "q5", "q6", "residual"]);
    // A target file without z.
    drop_column(&targets, "z");
    let o = compensate();
    assert_bad_input(&o, &targets, &["`z`"]);
    // Monte Carlo of the campaign.
    let o = run(&["simulate", s(&puma_nominal()), "--poses", "40", "--monte-carlo", "8", "--json"]);
    assert_success(&o);
    let v: Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(v["runs"], 8);
    let (obs, pred) = (num(&v, "/position_rms/observed"), num(&v, "/position_rms/predicted"));
    assert!(obs > 0.3 * pred && obs < 3.0 * pred, "{obs} vs {pred}");
    let o = run(&["simulate", s(&puma_nominal()), "--monte-carlo", "0"]);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
}

/// Circle point analysis through the command line: `simulate` sweeps each joint alone for a
/// `cpa` setup (a `joint` column), `calibrate` writes the axes of the exchange format, and
/// data CPA cannot use are refused with the file, line and joint.
#[test]
fn circle_point_analysis_end_to_end() {
    let tmp = TempDir::new().unwrap();
    let setup = tmp.path().join("cpa.toml");
    let text = read(&puma_nominal()).replace("[identify]", "[method]\nestimator = \"cpa\"\n\n[identify]");
    write(&setup, &text);
    let sim = simulate(&tmp, &setup, 120, 4, "sim");
    let (header, rows) = split_csv(&read(&sim.join("calibration.csv")));
    assert_eq!(header[1], "joint", "{header:?}");
    let res = tmp.path().join("res");
    let o = calibrate(&sim.join("setup.toml"), &res, &[]);
    assert_success(&o);
    let r = read_json(&res.join("result.json"));
    assert_eq!(r["estimator"], "cpa");
    let axes = r["axes"].as_array().unwrap();
    assert_eq!(axes.len(), 6);
    for (j, a) in axes.iter().enumerate() {
        assert_eq!(a["joint"], j + 1);
        let d: Vec<f64> = a["direction"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        assert!((d.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-12);
        for key in ["point", "radius", "rms", "poses", "std_direction", "std_point"] {
            assert!(!a[key].is_null(), "axis {j}: {key}");
        }
        assert!(a["std_direction"].as_f64().unwrap() > 0.0 && a["rms"].as_f64().unwrap() < 1e-4);
    }
    assert!(num(&r, "/validation/rms_after") < 5e-4, "{}", r["validation"]);
    assert!(read(&res.join("report.html")).contains("id=\"axes\""));
    // Without joint 3's sweep: refused, naming the joint.
    let jcol = col(&header, "joint");
    let kept: Vec<Vec<String>> = rows.iter().filter(|r| r[jcol] != "3").cloned().collect();
    let data = sim.join("calibration.csv");
    write(&data, &join_csv(&header, &kept));
    let o = calibrate(&sim.join("setup.toml"), &res, &[]);
    assert_bad_input(&o, &data, &["joint 3 never moves alone"]);
    // A joint number out of range in the `joint` column.
    let mut bad = rows.clone();
    bad[4][jcol] = "9".into();
    write(&data, &join_csv(&header, &bad));
    let o = calibrate(&sim.join("setup.toml"), &res, &[]);
    assert_bad_input(&o, &data, &["line 6", "joint", "1 to 6"]);
}

/// The Jacobian measurement method through the command line: `simulate` writes torques and
/// wrenches per configuration and validation tool points, `calibrate` writes `jacobians`
/// and `axes`, and a missing torque column is named.
#[test]
fn jacobian_measurement_end_to_end() {
    let tmp = TempDir::new().unwrap();
    let setup = tmp.path().join("wrench.toml");
    let text = read(&puma_nominal());
    let start = text.find("[measurement]").unwrap();
    let end = text.find("[validation]").unwrap();
    let text = format!(
        "{}[measurement]\nkind = \"wrench\"\nsigma_torque = 0.05\nsigma_force = 0.5\nsigma_moment = 0.05\ndata = \"calibration.csv\"\n\n[method]\nestimator = \"jacobian\"\n\n{}",
        &text[..start],
        &text[end..]
    );
    write(&setup, &text);
    let sim = simulate(&tmp, &setup, 36, 5, "sim");
    let (header, rows) = split_csv(&read(&sim.join("calibration.csv")));
    for c in ["config", "fx", "mz", "tau1", "tau6"] {
        assert!(header.iter().any(|h| h == c), "{c} in {header:?}");
    }
    assert!(!header.iter().any(|h| h == "x"), "{header:?}");
    let res = tmp.path().join("res");
    let o = calibrate(&sim.join("setup.toml"), &res, &[]);
    assert_success(&o);
    let r = read_json(&res.join("result.json"));
    assert_eq!(r["estimator"], "jacobian");
    let jac = r["jacobians"].as_array().unwrap();
    assert_eq!(jac.len(), 3);
    assert_eq!(jac[0]["matrix"].as_array().unwrap().len(), 6);
    assert_eq!(jac[0]["matrix"][0].as_array().unwrap().len(), 6);
    assert!(jac[0]["std"][5][5].as_f64().unwrap() > 0.0);
    assert_eq!(r["axes"].as_array().unwrap().len(), 6);
    assert!(num(&r, "/validation/rms_after") < num(&r, "/validation/rms_before"));
    // A torque column missing.
    drop_column(&sim.join("calibration.csv"), "tau3");
    let o = calibrate(&sim.join("setup.toml"), &res, &[]);
    assert_bad_input(&o, &sim.join("calibration.csv"), &["`tau3`"]);
    let _ = rows;
    // A setup without the torque noise.
    write(&setup, &text.replace("sigma_torque = 0.05\n", ""));
    let o = calibrate(&setup, &res, &[]);
    assert_bad_input(&o, &setup, &["sigma_torque"]);
}

/// `loopcal study screw-axis`: every (arm, sensors, method) row runs, the report and the
/// JSON are written, calibration helps where the sensors allow it (with every sensor at
/// 1 part in 10^4 each method beats the nominal table on the 7-DOF arm), and the methods'
/// own ordering shows: open loop, which fits every reading, is the most accurate.
#[test]
fn screw_axis_study_end_to_end() {
    let tmp = TempDir::new().unwrap();
    let out = tmp.path().join("study");
    let o = run(&["study", "screw-axis", "--runs", "3", "--seed", "2", "--out", s(&out)]);
    assert_success(&o);
    let text = stdout(&o);
    assert!(text.contains("| Sarcos-like 7-DOF | CPA |"), "{text}");
    assert!(read(&out.join("report.html")).contains("<svg"));
    let j = read_json(&out.join("study.json"));
    let rows = j["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2 * 2 * 3);
    let get = |arm: &str, sensors: &str, method: &str, key: &str| -> f64 {
        let r = rows
            .iter()
            .find(|r| r["arm"].as_str().unwrap().contains(arm) && r["sensors"].as_str().unwrap().contains(sensors) && r["method"] == method)
            .unwrap_or_else(|| panic!("{arm} {sensors} {method}"));
        assert_eq!(r["failures"].as_array().unwrap().len(), 0, "{r}");
        r[key].as_f64().unwrap()
    };
    for arm in ["5-DOF", "7-DOF"] {
        for method in ["open loop", "CPA", "Jacobian"] {
            for sensors in ["paper", "equally"] {
                let v = get(arm, sensors, method, "length_rms_m");
                assert!(v.is_finite() && v > 0.0, "{arm} {method} {sensors}: {v}");
            }
            // Better sensors, better parameters.
            assert!(
                get(arm, "equally", method, "length_rms_m") < get(arm, "paper", method, "length_rms_m"),
                "{arm} {method}"
            );
        }
        let open = get(arm, "equally", "open loop", "length_rms_m");
        assert!(open < get(arm, "equally", "CPA", "length_rms_m") && open < get(arm, "equally", "Jacobian", "length_rms_m"));
        assert!(open < 1e-4, "{arm}: open loop with 0.1 mm sensors {open}");
    }
    let nominal = j["nominal"]
        .as_array()
        .unwrap()
        .iter()
        .find(|n| n["arm"].as_str().unwrap().contains("7-DOF"))
        .unwrap()["length_rms_m"]
        .as_f64()
        .unwrap();
    for method in ["open loop", "CPA", "Jacobian"] {
        assert!(
            get("7-DOF", "equally", method, "length_rms_m") < nominal,
            "{method} against nominal {nominal}"
        );
    }
}

/// `simulate` on a URDF setup whose `urdf` path is relative to the setup: the written
/// setup.toml refers to the same URDF from the output folder, so the try-it flow
/// (simulate, then calibrate the written setup) works for URDF robots (issue 12's finding).
#[test]
fn simulated_urdf_setups_find_their_urdf() {
    let tmp = TempDir::new().unwrap();
    let urdf = repo_file("crates/loopcal-core/tests/data/models/ur5_robot.urdf");
    std::fs::copy(&urdf, tmp.path().join("ur5_robot.urdf")).unwrap();
    let setup = tmp.path().join("setup.toml");
    write(
        &setup,
        "[robot]\nurdf = \"ur5_robot.urdf\"\nbase_link = \"base_link\"\ntip_link = \"tool0\"\n\n[robot.tool]\nxyz = [0.05, 0.02, 0.08]\n\n\
         [measurement]\nkind = \"position\"\nsigma = 2.0e-5\ndata = \"calibration.csv\"\n",
    );
    let sim = tmp.path().join("nested/sim");
    simulate_into(&setup, 60, 3, &sim);
    assert!(
        read(&sim.join("setup.toml")).contains("urdf = \"../../ur5_robot.urdf\""),
        "{}",
        read(&sim.join("setup.toml"))
    );
    let o = calibrate(&sim.join("setup.toml"), &tmp.path().join("res"), &[]);
    assert_success(&o);
}

/// Data files that cannot be what loopcal reads (issue 12's findings): a column named
/// twice, another separator, a comment line, bytes that are not UTF-8, a device instead
/// of a file. One line each, naming the file (and line and field where there is one).
#[test]
fn unreadable_data_files_are_named() {
    let tmp = TempDir::new().unwrap();
    let sim = puma_campaign(&tmp);
    let data = sim.join("calibration.csv");
    let good = read(&data);
    let header = good.lines().next().unwrap().to_string();
    let body: Vec<&str> = good.lines().skip(1).collect();
    let mut latin1 = format!("{header}\n{}", body[0]).into_bytes();
    latin1.extend_from_slice(b"\xff\n");
    let duplicate = format!(
        "{header},x\n{}\n",
        body.iter().map(|r| format!("{r},0")).collect::<Vec<_>>().join("\n")
    );
    let cases: Vec<(Vec<u8>, Vec<&str>)> = vec![
        (duplicate.into_bytes(), vec!["line 1", "`x` appears twice"]),
        (good.replace(',', ";").into_bytes(), vec!["line 1", "`;`"]),
        (format!("# exported by hand\n{good}").into_bytes(), vec!["line 1", "comment"]),
        (latin1, vec!["line 2", "UTF-8"]),
    ];
    for (bytes, needles) in cases {
        std::fs::write(&data, &bytes).unwrap();
        let o = calibrate(&sim.join("setup.toml"), &tmp.path().join("out"), &[]);
        assert_bad_input(&o, &data, &needles);
    }
    std::fs::write(&data, &good).unwrap();
    edit_setup(&sim.join("setup.toml"), |t| {
        replace_once(t, "data = \"calibration.csv\"", "data = \"/dev/zero\"")
    });
    let o = calibrate(&sim.join("setup.toml"), &tmp.path().join("out"), &[]);
    assert_bad_input(&o, Path::new("/dev/zero"), &["not a regular file"]);
}

/// A fit that does not converge exits 1 and says so on stderr in an `error:` line, with
/// the results written; `bench --poses 0` names the option.
#[test]
fn exit_one_says_why_and_bench_sizes_are_checked() {
    let tmp = TempDir::new().unwrap();
    let sim = puma_campaign(&tmp);
    let setup = sim.join("setup.toml");
    edit_setup(&setup, |t| format!("{t}\n[method]\nmax_iterations = 1\n"));
    let out = tmp.path().join("out");
    let o = calibrate(&setup, &out, &[]);
    assert_eq!(o.status.code(), Some(1), "{}", describe(&o));
    assert!(
        stderr(&o).lines().any(|l| l.starts_with("error: the estimator did not converge")),
        "{}",
        describe(&o)
    );
    assert!(out.join("result.json").is_file());
    let o = run(&["bench", "--poses", "0"]);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    assert!(stderr(&o).contains("field `--poses`"), "{}", describe(&o));
}

/// Sizes are checked before anything is allocated (a billion poses, a million planes used to
/// abort), and `convert --convention` is checked for every input.
#[test]
fn oversized_simulations_and_unknown_conventions_are_refused() {
    let tmp = TempDir::new().unwrap();
    let nominal = puma_nominal();
    let out = tmp.path().join("sim");
    for (args, field) in [
        (vec!["--poses", "1000000000"], "--poses"),
        (vec!["--poses", "10", "--planes", "1000000"], "--planes"),
        (vec!["--poses", "100000", "--samples", "1000"], "--poses"),
    ] {
        let mut all = vec!["simulate", s(&nominal), "--out", s(&out)];
        all.extend(args);
        let o = run(&all);
        assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
        assert!(stderr(&o).contains(&format!("field `{field}`")), "{}", describe(&o));
    }
    assert!(!out.exists(), "nothing is written for a refused simulation");
    let o = run(&["convert", s(&repo_file("examples/puma560/setup.toml")), "--convention", "xyz"]);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    assert!(stderr(&o).contains("field `--convention`"), "{}", describe(&o));
}

/// `convert` keeps the joint limits both ways (the setup's limits into the URDF, the URDF's
/// into the table) and writes round-off as 0, not as 9.9e-40.
#[test]
fn convert_keeps_limits_and_writes_no_round_off() {
    let o = run(&["convert", s(&repo_file("examples/puma560/setup.toml"))]);
    assert_success(&o);
    let urdf = stdout(&o);
    assert!(urdf.contains("<limit lower=\"-0.7853981634\" upper=\"3.926990817\""), "{urdf}");
    let ur5 = repo_file("crates/loopcal-core/tests/data/models/ur5_robot.urdf");
    let o = run(&["convert", s(&ur5), "--base-link", "base_link", "--tip-link", "tool0"]);
    assert_success(&o);
    let table = stdout(&o);
    // The UR5 URDF: the elbow within ±pi, the others within ±2 pi.
    assert_eq!(table.matches("limits = [-6.28318530718, 6.28318530718]").count(), 5, "{table}");
    assert_eq!(table.matches("limits = [-3.14159265359, 3.14159265359]").count(), 1, "{table}");
    assert!(
        !table.contains("e-1") && !table.contains("e-2") && !table.contains("e-3"),
        "round-off written: {table}"
    );
}

// ---------------------------------------------------------------------------------------
// Batches (`calibrate FOLDER`), output folders checked before computing, progress output
// ---------------------------------------------------------------------------------------

/// A folder of setups: `good` names copies of the simulated PUMA campaign's setup (beside
/// its CSV files), `broken` names setups whose `[measurement]` data file is missing.
fn batch_folder(tmp: &TempDir, good: &[&str], broken: &[&str]) -> PathBuf {
    let sim = puma_campaign(tmp);
    let dir = tmp.path().join("setups");
    std::fs::create_dir_all(&dir).unwrap();
    for f in ["calibration.csv", "validation.csv"] {
        std::fs::copy(sim.join(f), dir.join(f)).unwrap();
    }
    let text = read(&sim.join("setup.toml"));
    for name in good {
        write(&dir.join(format!("{name}.toml")), &text);
    }
    for name in broken {
        write(
            &dir.join(format!("{name}.toml")),
            &replace_once(&text, "calibration.csv", "missing.csv"),
        );
    }
    dir
}

/// summary.csv's rows by name.
fn summary_rows(out: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    split_csv(&read(&out.join("summary.csv")))
}

#[test]
fn batch_with_a_broken_setup_fails_its_row_only() {
    let tmp = TempDir::new().unwrap();
    let dir = batch_folder(&tmp, &["arm_a", "arm_c"], &["arm_b"]);
    let out = tmp.path().join("out");
    let o = calibrate(&dir, &out, &[]);
    assert_ne!(o.status.code(), Some(101), "panicked: {}", describe(&o));
    assert_eq!(o.status.code(), Some(2), "the worst row is an input error: {}", describe(&o));
    for name in ["arm_a", "arm_c"] {
        let r = read_json(&out.join(name).join("result.json"));
        check_result_json(&r, 40, 20);
        for f in ["calibrated.toml", "errors.csv", "report.html"] {
            assert!(out.join(name).join(f).is_file(), "{name}/{f} missing: {}", describe(&o));
        }
    }
    assert!(!out.join("arm_b").exists(), "a setup that could not be read leaves no folder");
    let (header, rows) = summary_rows(&out);
    assert_eq!(
        header.join(","),
        "name,status,poses,rms_before,rms_after,validation_rms,seconds,message"
    );
    let names: Vec<&str> = rows.iter().map(|r| r[0].as_str()).collect();
    assert_eq!(names, ["arm_a", "arm_b", "arm_c"], "one row per setup, sorted by name");
    let cell = |row: &[String], c: &str| row[col(&header, c)].clone();
    let r = read_json(&out.join("arm_a").join("result.json"));
    for row in [&rows[0], &rows[2]] {
        assert_eq!(cell(row, "status"), "ok");
        assert_eq!(cell(row, "poses"), "40");
        assert_eq!(cell(row, "message"), "");
        // The same numbers as result.json, in metres.
        for (c, key) in [
            ("rms_before", "/calibration/rms_before"),
            ("rms_after", "/calibration/rms_after"),
            ("validation_rms", "/validation/rms_after"),
        ] {
            let v: f64 = cell(row, c).parse().unwrap_or_else(|e| panic!("{c} = {:?}: {e}", cell(row, c)));
            assert!(
                (v - num(&r, key)).abs() <= 1e-9 * num(&r, key).abs(),
                "{c}: {v} vs {}",
                num(&r, key)
            );
        }
        assert!(cell(row, "seconds").parse::<f64>().unwrap() > 0.0);
    }
    let b = &rows[1];
    assert_eq!(cell(b, "status"), "error");
    assert!(cell(b, "message").contains("missing.csv"), "{b:?}");
    for c in ["poses", "rms_before", "rms_after", "validation_rms"] {
        assert_eq!(cell(b, c), "", "{c} of a failed row");
    }
    // One line per setup as it finishes, then the table; one error line on stderr.
    let text = stdout(&o);
    for l in ["arm_a: ok, 40 poses", "arm_c: ok, 40 poses", "arm_b: error:", "| arm_b | error |"] {
        assert!(text.contains(l), "stdout lacks `{l}`: {}", describe(&o));
    }
    let err = stderr(&o);
    let err: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(err.len(), 1, "{}", describe(&o));
    assert!(err[0].starts_with("error: 1 of 3 setups failed (arm_b)"), "{}", describe(&o));
}

#[test]
fn batch_of_good_setups_succeeds_and_quiet_prints_nothing() {
    let tmp = TempDir::new().unwrap();
    let dir = batch_folder(&tmp, &["one", "two"], &[]);
    let out = tmp.path().join("out");
    let o = run(&["--quiet", "calibrate", s(&dir), "--out", s(&out)]);
    assert_success(&o);
    assert_eq!((stdout(&o).as_str(), stderr(&o).as_str()), ("", ""), "{}", describe(&o));
    let (_, rows) = summary_rows(&out);
    assert_eq!(rows.len(), 2);
    assert!(rows.iter().all(|r| r[1] == "ok"), "{rows:?}");
}

#[test]
fn batch_of_a_folder_without_setups() {
    let tmp = TempDir::new().unwrap();
    let dir = tmp.path().join("empty");
    std::fs::create_dir_all(&dir).unwrap();
    let out = tmp.path().join("out");
    let o = calibrate(&dir, &out, &[]);
    assert_bad_input(&o, &dir, &["no *.toml setup files"]);
    // Other files are not setups.
    write(&dir.join("calibration.csv"), "q1\n0\n");
    write(&dir.join("notes.toml.bak"), "");
    let o = calibrate(&dir, &out, &[]);
    assert_bad_input(&o, &dir, &["no *.toml setup files"]);
    assert!(!out.join("summary.csv").exists());
}

#[test]
fn batch_with_an_unwritable_setup_folder_fails_that_row_before_computing() {
    let tmp = TempDir::new().unwrap();
    let dir = batch_folder(&tmp, &["arm_a", "arm_b"], &[]);
    let out = tmp.path().join("out");
    std::fs::create_dir_all(&out).unwrap();
    write(&out.join("arm_a"), "a file where the folder would go");
    let o = calibrate(&dir, &out, &[]);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    let (header, rows) = summary_rows(&out);
    let a = &rows[0];
    assert_eq!(a[col(&header, "status")], "error");
    let msg = &a[col(&header, "message")];
    assert!(msg.contains(s(&out.join("arm_a"))) && msg.contains("output folder"), "{msg}");
    assert_eq!(read(&out.join("arm_a")), "a file where the folder would go", "nothing overwritten");
    assert_eq!(rows[1][col(&header, "status")], "ok");
}

/// The calibration's own failure (too few poses) would be reported if it ran first.
fn too_few_poses_campaign(tmp: &TempDir) -> PathBuf {
    let sim = puma_campaign(tmp);
    let csv = sim.join("calibration.csv");
    let (header, rows) = split_csv(&read(&csv));
    write(&csv, &join_csv(&header, &rows[..3]));
    sim.join("setup.toml")
}

#[test]
fn unwritable_output_is_refused_before_computing() {
    let tmp = TempDir::new().unwrap();
    let setup = too_few_poses_campaign(&tmp);
    let file = tmp.path().join("a-file");
    write(&file, "not a folder");
    // --out is a file, or lies below one; for one setup and for a batch.
    for out in [file.clone(), file.join("out")] {
        let o = calibrate(&setup, &out, &[]);
        let line = assert_bad_input(&o, &out, &["output folder"]);
        assert!(!line.contains("poses"), "the output was checked after calibrating: {line}");
        let o = calibrate(setup.parent().unwrap(), &out, &[]);
        assert_bad_input(&o, &out, &["output folder"]);
    }
    assert_eq!(read(&file), "not a folder");
}

#[test]
fn other_commands_refuse_an_unwritable_output_first() {
    let tmp = TempDir::new().unwrap();
    let file = tmp.path().join("a-file");
    write(&file, "not a folder");
    let below = file.join("x");
    let nominal = puma_nominal();
    let folder_cases: [Vec<&str>; 3] = [
        vec!["simulate", s(&nominal), "--poses", "20", "--out", s(&file)],
        vec!["simulate", s(&nominal), "--poses", "20", "--monte-carlo", "3", "--out", s(&file)],
        vec!["study", "screw-axis", "--out", s(&file)],
    ];
    for args in &folder_cases {
        assert_bad_input(&run(args), &file, &["output folder"]);
    }
    let plan_out = below.join("plan.csv");
    assert_bad_input(
        &run(&["plan", s(&nominal), "--poses", "20", "--out", s(&plan_out)]),
        &plan_out,
        &["output file"],
    );
    // An output file that is a folder.
    assert_bad_input(
        &run(&["plan", s(&nominal), "--poses", "20", "--out", s(tmp.path())]),
        tmp.path(),
        &["is a folder"],
    );
}

#[test]
fn no_progress_output_when_stderr_is_not_a_terminal() {
    let tmp = TempDir::new().unwrap();
    let sim = puma_campaign(&tmp);
    let o = calibrate(&sim.join("setup.toml"), &tmp.path().join("out"), &[]);
    assert_success(&o);
    // A clean campaign: no warnings, so stderr must be empty (no bar, spinner or stage).
    assert_eq!(stderr(&o), "", "{}", describe(&o));
    assert!(!stdout(&o).contains('\r') && !stdout(&o).contains('\u{1b}'), "{}", describe(&o));
    let dir = batch_folder(&tmp, &["arm"], &[]);
    let o = calibrate(&dir, &tmp.path().join("batch"), &[]);
    assert_success(&o);
    assert_eq!(stderr(&o), "", "{}", describe(&o));
    assert!(!stdout(&o).contains('\r') && !stdout(&o).contains('\u{1b}'), "{}", describe(&o));
}

/// `bench --stages` times every stage of the calibration (the profile the README quotes):
/// each stage appears once per size with a positive time.
#[test]
fn bench_stages_lists_every_calibration_stage() {
    let o = run(&["bench", "--poses", "60", "--repeat", "3", "--stages", "--quiet"]);
    assert!(o.status.success(), "{}", describe(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    for stage in ["registering the instrument", "identifying", "solving", "covariance", "scoring"] {
        let line = text
            .lines()
            .find(|l| l.starts_with(&format!("| {stage} |")))
            .unwrap_or_else(|| panic!("no `{stage}` row in\n{text}"));
        let ms: f64 = line.split('|').nth(2).unwrap().trim().parse().unwrap();
        assert!(ms > 0.0, "{line}");
    }
}

/// `bench --setup` times the setup's own campaign in-process: one row with its pose
/// count, parameters and iterations as `calibrate` reports them; a missing setup is bad
/// input naming the file.
#[test]
fn bench_setup_times_the_setups_own_campaign() {
    let tmp = TempDir::new().unwrap();
    let sim = puma_campaign(&tmp);
    let setup = sim.join("setup.toml");
    let o = run(&["bench", "--setup", s(&setup), "--repeat", "3", "--stages", "--quiet"]);
    assert!(o.status.success(), "{}", describe(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    let row: Vec<String> = text
        .lines()
        .find(|l| l.starts_with("| 40 |"))
        .unwrap_or_else(|| panic!("no row of the 40 poses in\n{text}"))
        .split('|')
        .map(|c| c.trim().to_string())
        .collect();
    let c = calibrate(&setup, &tmp.path().join("out"), &["--json"]);
    assert_success(&c);
    let r: Value = serde_json::from_str(&stdout(&c)).unwrap();
    assert_eq!(row[3], r["iterations"].to_string(), "iterations:\n{text}");
    assert!(row[4].parse::<f64>().unwrap() > 0.0, "{text}");
    assert!(text.contains("| scoring |"), "stages:\n{text}");
    let missing = tmp.path().join("none.toml");
    let o = run(&["bench", "--setup", s(&missing)]);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    assert!(String::from_utf8_lossy(&o.stderr).contains("none.toml"), "{}", describe(&o));
}
