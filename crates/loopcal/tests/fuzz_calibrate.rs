//! Fuzz harness downstream of the readers (issue 12): small simulated campaigns whose data
//! are edited into values the readers accept but no robot gives (1e9, 5e-324, repeated
//! rows, constant joints, one or two rows), calibrated through `commands::calibrate_campaign`
//! into an output folder (result.json, calibrated.toml, errors.csv and the HTML report with
//! its plots). Properties: no panic, no hang (each case against a time budget), and a
//! refusal is the core's error naming a file. Seeded proptest, a bounded number of cases.
//!
//! `cargo fuzz` needs a nightly toolchain, which this project's machines cannot fetch:
//! there are no cargo-fuzz targets; this harness runs in `cargo test --release`.

#[path = "../../loopcal-core/tests/fuzzing/guard.rs"]
mod guard;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use guard::{guarded, CALIBRATE_BUDGET};
use loopcal::commands::calibrate_campaign;
use loopcal_core::io::{campaign, setup};
use loopcal_core::sim::{simulate, SimOptions};
use loopcal_core::Error;
use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::{Config, FileFailurePersistence, RngAlgorithm, RngSeed, TestCaseError, TestRunner};
use tempfile::TempDir;

/// Values every reader accepts (at most 1e9 in magnitude) but no campaign holds.
const EXTREME: &[&str] = &[
    "1e9",
    "-1e9",
    "999999999.9",
    "1e-300",
    "5e-324",
    "0",
    "-0",
    "1e8",
    "-3e5",
    "12345.678",
];

/// One edit of an accepted campaign.
#[derive(Debug, Clone)]
enum Edit {
    /// A cell (row, column) replaced by an extreme value.
    Cell(Index, Index, usize),
    /// A column set to one value in every row.
    Column(Index, usize),
    /// A row repeated `n` times.
    Repeat(Index, usize),
    /// Only the first `n` rows kept.
    Keep(usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        4 => (any::<Index>(), any::<Index>(), 0..EXTREME.len()).prop_map(|(r, c, v)| Edit::Cell(r, c, v)),
        1 => (any::<Index>(), 0..EXTREME.len()).prop_map(|(c, v)| Edit::Column(c, v)),
        1 => (any::<Index>(), 1usize..20).prop_map(|(r, n)| Edit::Repeat(r, n)),
        1 => (1usize..4).prop_map(Edit::Keep),
    ]
}

/// `csv` with `edits` applied to its data rows (the `id` column, first, is kept).
fn apply(csv: &str, edits: &[Edit]) -> String {
    let mut lines = csv.lines();
    let header = lines.next().unwrap_or("").to_string();
    let mut rows: Vec<Vec<String>> = lines.map(|l| l.split(',').map(String::from).collect()).collect();
    let width = header.split(',').count();
    for e in edits {
        if rows.is_empty() {
            break;
        }
        match e {
            Edit::Cell(r, c, v) => {
                let r = r.index(rows.len());
                rows[r][1 + c.index(width - 1)] = EXTREME[*v].into();
            }
            Edit::Column(c, v) => {
                let c = 1 + c.index(width - 1);
                rows.iter_mut().for_each(|row| row[c] = EXTREME[*v].into());
            }
            Edit::Repeat(r, n) => {
                let r = r.index(rows.len());
                let row = rows[r].clone();
                rows.splice(r..r, std::iter::repeat_n(row, *n));
            }
            Edit::Keep(n) => rows.truncate(*n),
        }
    }
    let body: String = rows.iter().map(|r| r.join(",") + "\n").collect();
    format!("{header}\n{body}")
}

/// A simulated campaign of `setup` (repository path) in `dir`: (setup.toml, calibration
/// CSV text, validation CSV text).
fn campaign_of(setup_file: &str, dir: &Path, poses: usize) -> (PathBuf, String, String) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(setup_file);
    let s = setup::load(&path).expect("test setup");
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses,
            validation_poses: 6,
            seed: 12,
            ..Default::default()
        },
    );
    campaign::write(&s, &sim, dir).expect("campaign written");
    let read = |f: &str| std::fs::read_to_string(dir.join(f)).unwrap();
    (dir.join("setup.toml"), read("calibration.csv"), read("validation.csv"))
}

/// Cases that calibrated and wrote a whole report (the rest were refused).
static REPORTED: AtomicUsize = AtomicUsize::new(0);

/// Calibrates the campaign in `dir` with its data replaced; a refusal must name a file.
fn calibrate_edited(setup_path: &Path, calibration: String, validation: String) -> Result<(), TestCaseError> {
    let dir = setup_path.parent().unwrap().to_path_buf();
    std::fs::write(dir.join("calibration.csv"), calibration).unwrap();
    std::fs::write(dir.join("validation.csv"), validation).unwrap();
    let p = setup_path.to_path_buf();
    let out = dir.join("out");
    let r: Result<bool, Error> = guarded("calibrate", CALIBRATE_BUDGET, move || {
        let s = setup::load(&p)?;
        let (calib, valid) = s.load_data()?;
        calibrate_campaign(&s, &calib, valid.as_ref(), Some(&out)).map(|_| {
            let report = std::fs::read_to_string(out.join("report.html")).unwrap_or_default();
            report.contains("</html>")
        })
    })
    .map_err(TestCaseError::fail)?;
    match r {
        Ok(true) => {
            REPORTED.fetch_add(1, Ordering::Relaxed);
            Ok(())
        }
        Ok(false) => Err(TestCaseError::fail("report.html missing or cut short")),
        Err(e) => {
            let text = e.to_string();
            if e.location().file.is_none() || text.contains('\n') {
                return Err(TestCaseError::fail(format!(
                    "a refusal that names no file, or spans lines: {text:?}"
                )));
            }
            Ok(())
        }
    }
}

fn config(cases: u32, seed: u64) -> Config {
    Config {
        cases,
        rng_seed: RngSeed::Fixed(seed),
        rng_algorithm: RngAlgorithm::ChaCha,
        failure_persistence: Some(Box::new(FileFailurePersistence::Off)),
        max_shrink_iters: 32,
        ..Config::default()
    }
}

/// Cases of the harness.
const CASES: u32 = 160;

/// The PUMA tracker campaign and the UR5 pose campaign in mm and degrees, edited.
#[test]
fn calibrate_and_report_survive_extreme_accepted_data() {
    let tmp = TempDir::new().unwrap();
    let mut campaigns = Vec::new();
    for (k, (file, poses)) in [
        ("examples/puma560/nominal.toml", 20),
        ("crates/loopcal/tests/data/ur5_pose.toml", 12),
    ]
    .into_iter()
    .enumerate()
    {
        let dir = tmp.path().join(format!("c{k}"));
        campaigns.push(campaign_of(file, &dir, poses));
    }
    let mut runner = TestRunner::new(config(CASES, 0xca1));
    let strategy = (0..campaigns.len(), prop::collection::vec(edit(), 1..5), any::<bool>());
    runner
        .run(&strategy, |(k, edits, both)| {
            let (setup_path, calib, valid) = &campaigns[k];
            let valid = if both { apply(valid, &edits) } else { valid.clone() };
            calibrate_edited(setup_path, apply(calib, &edits), valid)
        })
        .unwrap_or_else(|e| panic!("{e}"));
    // Most edits leave a campaign that calibrates: the cases must reach the report.
    let reported = REPORTED.load(Ordering::Relaxed);
    assert!(
        reported >= CASES as usize / 3,
        "only {reported} of {CASES} cases reached the report"
    );
}

/// A calibration CSV whose last line is cut mid-row: exit status 2 and one `error:` line
/// naming the file and that line, never a panic.
#[test]
fn a_campaign_cut_mid_row_exits_2_naming_file_and_line() {
    let tmp = TempDir::new().unwrap();
    let (setup_path, calib, _) = campaign_of("examples/puma560/nominal.toml", tmp.path(), 12);
    let data = tmp.path().join("calibration.csv");
    let rows = calib.lines().count();
    let cut = calib.trim_end().rsplit_once(',').unwrap().0.to_string();
    std::fs::write(&data, &cut).unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_loopcal"))
        .args(["--quiet", "calibrate"])
        .arg(&setup_path)
        .arg("--out")
        .arg(tmp.path().join("out"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(lines.len(), 1, "{err}");
    let needle = format!("{}, line {rows}", data.display());
    assert!(lines[0].contains(&needle) && lines[0].contains("cut short"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}
