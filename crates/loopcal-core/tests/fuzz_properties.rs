//! Property tests of the exchange format (issue 12), on small simulated campaigns from
//! seeded proptest draws: (a) a setup round-trips through `calibrated.toml` (the values to
//! printed precision, and calibrating again starts at the solution); (b) permuted CSV
//! columns, CRLF line endings, cells padded with blanks and a UTF-8 byte-order mark give the same campaign and the
//! same calibration; (c) the same data in m/rad and in mm/deg give the same result to
//! rounding.

mod fuzzing;

use std::f64::consts::PI;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use fuzzing::{config, scratch};
use loopcal_core::calibrate::spec::SelectionMethod;
use loopcal_core::calibrate::{calibrate, Outcome};
use loopcal_core::campaign::{Campaign, PoseRecord};
use loopcal_core::io::setup::{self, Setup};
use loopcal_core::io::{campaign, data, output};
use loopcal_core::sim::{simulate, SimOptions, Simulated};
use proptest::prelude::*;
use proptest::test_runner::{TestCaseError, TestRunner};

/// One DH row in SI: (a, alpha, d, theta).
type Row = (f64, f64, f64, f64);

/// A random 4- to 6-joint revolute DH arm whose lengths are 0.05 to 0.5 m, with twists
/// near 0 or ±90 degrees (arms that the simulator and the estimator handle).
fn arm() -> impl Strategy<Value = Vec<Row>> {
    let row = (
        0.05f64..0.5,
        prop::sample::select(vec![0.0, PI / 2.0, -PI / 2.0]),
        -0.02f64..0.02,
        0.05f64..0.5,
        -0.3f64..0.3,
    )
        .prop_map(|(a, alpha, tilt, d, theta)| (a, alpha + tilt, d, theta));
    prop::collection::vec(row, 4..=6)
}

/// The setup text of `rows` (SI) with a tracker, written in `mm`/`deg` when `milli`.
fn arm_toml(rows: &[Row], milli: bool) -> String {
    let (l, a) = if milli { (1e3, 180.0 / PI) } else { (1.0, 1.0) };
    let mut t = String::new();
    if milli {
        t += "[units]\nlength = \"mm\"\nangle = \"deg\"\n\n";
    }
    t += "[robot]\nname = \"random\"\nconvention = \"dh\"\n\n";
    for &(ra, ralpha, rd, rtheta) in rows {
        t += &format!(
            "[[robot.joints]]\ntype = \"revolute\"\na = {}\nalpha = {}\nd = {}\ntheta = {}\nlimits = [{}, {}]\n\n",
            ra * l,
            ralpha * a,
            rd * l,
            rtheta * a,
            -2.5 * a,
            2.5 * a
        );
    }
    t += &format!(
        "[robot.tool]\nxyz = [{}, {}, {}]\n\n[measurement]\nkind = \"position\"\nsigma = {}\ndata = \"calibration.csv\"\n\n[validation]\ndata = \"validation.csv\"\n",
        0.03 * l,
        -0.02 * l,
        0.1 * l,
        2e-5 * l
    );
    t
}

/// A small campaign of `s`.
fn campaign_of(s: &Setup, seed: u64) -> Simulated {
    simulate(
        &s.spec,
        &SimOptions {
            poses: 30,
            validation_poses: 10,
            seed,
            ..Default::default()
        },
    )
}

fn fit(s: &Setup, calib: &Campaign, valid: &Campaign) -> Result<Outcome, TestCaseError> {
    calibrate(&s.spec, calib, Some(valid)).map_err(|e| TestCaseError::fail(format!("calibrate: {e}")))
}

/// `|x - y|` within `rel` of the larger magnitude (or of `floor`).
fn close(x: f64, y: f64, rel: f64, floor: f64) -> bool {
    (x - y).abs() <= rel * x.abs().max(y.abs()).max(floor)
}

// ----- (a) round trip through calibrated.toml -------------------------------------------

/// Setups of the round trip: the bundled PUMA (unknown base), the UR5 in mm/deg with joint
/// gains, the Panda measured in pose; any of them, or a random arm.
const ROUND_TRIP: [&str; 3] = [
    "crates/loopcal-core/tests/data/setups/puma560_dh.toml",
    "crates/loopcal-core/tests/data/setups/ur5_mm_deg_gains.toml",
    "crates/loopcal-core/tests/data/setups/panda_mdh_pose.toml",
];

/// Calibrates a campaign of the setup `text`, writes `calibrated.toml`, reads it back and
/// calibrates again from it.
fn round_trip(text: &str, seed: u64, dir: &Path) -> Result<(), TestCaseError> {
    let s0 = setup::parse(text, &dir.join("in.toml")).map_err(|e| TestCaseError::fail(e.to_string()))?;
    let sim = campaign_of(&s0, seed);
    campaign::write(&s0, &sim, dir).map_err(|e| TestCaseError::fail(e.to_string()))?;
    let mut s = setup::load(&dir.join("setup.toml")).map_err(|e| TestCaseError::fail(e.to_string()))?;
    // The second fit starts from values fitted to these same data, which a
    // cross-validation would take for knowledge independent of them (the held-out poses
    // already informed them) and so keep nearly everything at them: both fits choose by
    // the noise bound, the same rule on the same data.
    s.spec.options.selection_method = SelectionMethod::NoiseBound;
    let (calib, valid) = s.load_data().map_err(|e| TestCaseError::fail(e.to_string()))?;
    let valid = valid.expect("validation data");
    let o = fit(&s, &calib, &valid)?;
    prop_assert!(o.solve.converged, "first fit did not converge");
    let out = dir.join("out");
    output::write_calibrated_toml(&s, &o, &out).map_err(|e| TestCaseError::fail(e.to_string()))?;
    let mut back = setup::load(&out.join("calibrated.toml")).map_err(|e| TestCaseError::fail(format!("calibrated.toml: {e}")))?;
    back.spec.options.selection_method = SelectionMethod::NoiseBound;
    // Read back: every robot parameter's start value is the estimate (printed in the
    // shortest form that parses back, then divided by the unit: one rounding).
    let (calib2, valid2) = back.load_data().map_err(|e| TestCaseError::fail(e.to_string()))?;
    let o2 = fit(&back, &calib2, &valid2.expect("validation data"))?;
    let mut compared = 0;
    for (k, p) in o.layout.params.iter().enumerate() {
        let Some(j) = o2.layout.index_of(&p.name) else { continue };
        compared += 1;
        let start = o2.layout.params[j].nominal;
        prop_assert!(
            close(start, o.estimate[k], 1e-14, 1e-9),
            "{}: read back {start:e}, estimate {:e}",
            p.name,
            o.estimate[k]
        );
    }
    prop_assert!(compared >= o.free.len(), "only {compared} parameters compared");
    // Calibrating again starts at the solution: its first cost is the first fit's last,
    // and when it estimates the same parameters they stay there, within a thousandth of
    // their standard error. (It may free others: `auto` judges the dependencies at its
    // start, here the solution, and the base it now knows; those move, and the cost drops.)
    let names = |o: &Outcome| o.free.iter().map(|&k| o.layout.params[k].name.clone()).collect::<Vec<_>>();
    if names(&o) != names(&o2) {
        return Ok(());
    }
    SAME_FREE.fetch_add(1, Ordering::Relaxed);
    for &k in &o.free {
        let p = &o.layout.params[k];
        let j = o2.layout.index_of(&p.name).expect("same free parameters");
        prop_assert!(
            (o2.estimate[j] - o.estimate[k]).abs() <= 1e-3 * o.std[k],
            "{}: moved from {:e} to {:e} (std {:e})",
            p.name,
            o.estimate[k],
            o2.estimate[j],
            o.std[k]
        );
    }
    Ok(())
}

/// Round trips whose second fit estimated the same parameters as the first.
static SAME_FREE: AtomicUsize = AtomicUsize::new(0);

#[test]
fn a_setup_round_trips_through_calibrated_toml() {
    let dir = scratch::dir("round-trip");
    let fixed: Vec<String> = ROUND_TRIP
        .iter()
        .map(|p| {
            String::from_utf8(scratch::read(p))
                .unwrap()
                .replace("unused.csv", "calibration.csv")
        })
        .collect();
    let setups = prop_oneof![
        (0..fixed.len()).prop_map(move |k| fixed[k].clone()),
        (arm(), any::<bool>()).prop_map(|(rows, milli)| arm_toml(&rows, milli)),
    ];
    let mut runner = TestRunner::new(config(48, 0xa));
    runner
        .run(&(setups, 1u64..1000), |(text, seed)| round_trip(&text, seed, &dir))
        .unwrap_or_else(|e| panic!("{e}"));
    let same = SAME_FREE.load(Ordering::Relaxed);
    assert!(same >= 4, "only {same} round trips estimated the same parameters twice");
}

// ----- (b) column order, CRLF, byte-order mark ------------------------------------------

/// `csv` with its columns in `order` (indices of the original columns), each cell padded
/// with blanks and a tab when `pad` (cells are read trimmed).
fn permuted(csv: &str, order: &[usize], pad: bool) -> String {
    csv.lines()
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            let cell = |i: usize| if pad { format!(" \t{} ", cells[i]) } else { cells[i].to_string() };
            order.iter().map(|&i| cell(i)).collect::<Vec<_>>().join(",") + "\n"
        })
        .collect()
}

/// `text` with CRLF line endings and a byte-order mark, as asked.
fn dressed(text: &str, crlf: bool, bom: bool) -> String {
    let t = if crlf { text.replace('\n', "\r\n") } else { text.to_string() };
    if bom {
        format!("\u{feff}{t}")
    } else {
        t
    }
}

/// What the calibration reads of a pose, line numbers aside.
fn key(p: &PoseRecord) -> (String, Vec<u64>, Vec<u64>, usize, usize) {
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<u64>>();
    (p.id.to_string(), bits(&p.q), bits(&p.reading.values), p.tool, p.block)
}

#[test]
fn column_order_crlf_bom_and_padded_cells_do_not_change_the_result() {
    let dir = scratch::dir("dress");
    let path = scratch::repo("crates/loopcal-core/tests/data/setups/puma560_dh.toml");
    let s = setup::load(&path).unwrap();
    let text = String::from_utf8(scratch::read("crates/loopcal-core/tests/data/setups/puma560_dh.toml")).unwrap();
    let sim = campaign_of(&s, 21);
    let csv = campaign::csv_text(&s, &sim.calibration);
    let valid = Campaign::of(sim.validation.clone());
    let width = csv.lines().next().unwrap().split(',').count();
    let plain = data::parse(&csv, Path::new("c.csv"), &s.columns(), &s.units).unwrap();
    let reference = fit(&s, &plain, &valid).unwrap();
    let strategy = (
        Just((0..width).collect::<Vec<usize>>()).prop_shuffle(),
        any::<bool>(),
        any::<bool>(),
        any::<bool>(),
        any::<bool>(),
    );
    let mut runner = TestRunner::new(config(64, 0xb));
    runner
        .run(&strategy, |(order, crlf, bom, setup_too, pad)| {
            // Through the files, as the command reads them.
            let file = scratch::write(&dir, "c.csv", dressed(&permuted(&csv, &order, pad), crlf, bom).as_bytes());
            let setup_file = scratch::write(&dir, "s.toml", dressed(&text, crlf && setup_too, bom && setup_too).as_bytes());
            let s2 = setup::load(&setup_file).map_err(|e| TestCaseError::fail(format!("setup: {e}")))?;
            let c = data::load(&file, &s2.columns(), &s2.units).map_err(|e| TestCaseError::fail(format!("data: {e}")))?;
            prop_assert!(c.warnings.is_empty(), "{:?}", c.warnings);
            let (a, b): (Vec<_>, Vec<_>) = (plain.poses.iter().map(key).collect(), c.poses.iter().map(key).collect());
            prop_assert_eq!(a, b);
            let o = fit(&s2, &c, &valid)?;
            for (k, p) in reference.layout.params.iter().enumerate() {
                prop_assert!(
                    close(o.estimate[k], reference.estimate[k], 1e-12, 1e-12),
                    "{}: {:e} against {:e}",
                    p.name,
                    o.estimate[k],
                    reference.estimate[k]
                );
            }
            Ok(())
        })
        .unwrap_or_else(|e| panic!("{e}"));
}

// ----- (c) m/rad against mm/deg ---------------------------------------------------------

/// Both setups of `rows`, read from `dir` (their data files are not read).
fn both_units(rows: &[Row], dir: &Path) -> Result<(Setup, Setup), TestCaseError> {
    let read = |name: &str, milli: bool| -> Result<Setup, TestCaseError> {
        let p: PathBuf = scratch::write(dir, name, arm_toml(rows, milli).as_bytes());
        setup::load(&p).map_err(|e| TestCaseError::fail(format!("{name}: {e}")))
    };
    Ok((read("m.toml", false)?, read("mm.toml", true)?))
}

/// Arms that both units calibrated (rather than both refused).
static BOTH_FITTED: AtomicUsize = AtomicUsize::new(0);

#[test]
fn the_same_data_in_m_rad_and_mm_deg_give_the_same_result() {
    let dir = scratch::dir("units");
    const CASES: u32 = 48;
    let mut runner = TestRunner::new(config(CASES, 0xc));
    runner
        .run(&(arm(), 1u64..1000), |(rows, seed)| {
            let (m, mm) = both_units(&rows, &dir)?;
            // The same robot and noise, to the rounding of the printed numbers.
            let (nm, nmm) = (m.spec.robot.build().1.nominal(), mm.spec.robot.build().1.nominal());
            prop_assert_eq!(nm.len(), nmm.len());
            for (x, y) in nm.iter().zip(&nmm) {
                prop_assert!(close(*x, *y, 1e-14, 1e-12), "nominal {x:e} against {y:e}");
            }
            prop_assert!(close(m.spec.blocks[0].noise.sigma, mm.spec.blocks[0].noise.sigma, 1e-14, 0.0));
            let sim = campaign_of(&m, seed);
            let read = |s: &Setup, poses: &[PoseRecord], name: &str| {
                let text = campaign::csv_text(s, poses);
                data::parse(&text, Path::new(name), &s.columns(), &s.units).map_err(|e| TestCaseError::fail(format!("{name}: {e}")))
            };
            let (cm, cmm) = (read(&m, &sim.calibration, "m.csv")?, read(&mm, &sim.calibration, "mm.csv")?);
            let (vm, vmm) = (read(&m, &sim.validation, "vm.csv")?, read(&mm, &sim.validation, "vmm.csv")?);
            for (p, q) in cm.poses.iter().zip(&cmm.poses) {
                for (x, y) in p.q.iter().chain(&p.reading.values).zip(q.q.iter().chain(&q.reading.values)) {
                    prop_assert!(close(*x, *y, 1e-14, 1e-12), "reading {x:e} against {y:e}");
                }
            }
            let (a, b) = (calibrate(&m.spec, &cm, Some(&vm)), calibrate(&mm.spec, &cmm, Some(&vmm)));
            let (a, b) = match (a, b) {
                (Ok(a), Ok(b)) => (a, b),
                (Err(_), Err(_)) => return Ok(()), // the same refusal, in both units

                (a, b) => return Err(TestCaseError::fail(format!("m/rad {:?}, mm/deg {:?}", a.err(), b.err()))),
            };
            BOTH_FITTED.fetch_add(1, Ordering::Relaxed);
            prop_assert_eq!(&a.free, &b.free);
            for &k in &a.free {
                let d = (a.estimate[k] - b.estimate[k]).abs();
                prop_assert!(
                    d <= 1e-6 * a.std[k] + 1e-12,
                    "{}: {:e} against {:e} (std {:e})",
                    a.layout.params[k].name,
                    a.estimate[k],
                    b.estimate[k],
                    a.std[k]
                );
            }
            let (va, vb) = (a.validation.unwrap().1.rms, b.validation.unwrap().1.rms);
            prop_assert!(close(va, vb, 1e-6, 1e-12), "validation rms {va:e} against {vb:e}");
            Ok(())
        })
        .unwrap_or_else(|e| panic!("{e}"));
    let fitted = BOTH_FITTED.load(Ordering::Relaxed);
    assert!(fitted >= CASES as usize / 2, "only {fitted} of {CASES} arms calibrated");
}
