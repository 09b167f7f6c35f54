//! `[method] estimator = "implicit-loop"` through the command line (seed 000, section 5.2):
//! `corrections.csv` has one row per calibration pose in the measurement CSV's columns; with
//! noise-free joints the joint values are the readings and the instrument values are the
//! calibrated model's predictions (the readings plus errors.csv's residual); a pose whose
//! readings cannot be corrected exits 2 naming it.

use std::path::{Path, PathBuf};

use tempfile::TempDir;

mod support;
#[path = "../../loopcal-core/tests/support/uncorrectable.rs"]
mod uncorrectable;
use support::{assert_success, describe, repo_file, run, s, simulate};

/// A CSV file as its header and rows of cells.
fn csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(String::from).collect();
    (header, lines.map(|l| l.split(',').map(String::from).collect()).collect())
}

fn cell(header: &[String], row: &[String], name: &str) -> f64 {
    let at = header.iter().position(|h| h == name).unwrap_or_else(|| panic!("no column {name}"));
    row[at].parse().unwrap_or_else(|e| panic!("{name} = {:?}: {e}", row[at]))
}

/// A simulated PUMA tracker campaign (joint noise `joint_sigma`, rad) in `tmp/sim`
/// calibrated by implicit-loop into `tmp/res`; returns (sim, res).
fn calibrated(tmp: &TempDir, joint_sigma: f64, poses: usize) -> (PathBuf, PathBuf) {
    let nominal = repo_file("examples/puma560/nominal.toml");
    let text = std::fs::read_to_string(nominal)
        .unwrap()
        .replace("joint_sigma = 0.0", &format!("joint_sigma = {joint_sigma:e}"))
        + "\n[method]\nestimator = \"implicit-loop\"\n";
    let setup = tmp.path().join("nominal.toml");
    std::fs::write(&setup, text).unwrap();
    let sim = tmp.path().join("sim");
    simulate(&setup, &["--poses", &poses.to_string(), "--seed", "5"], &sim);
    let res = tmp.path().join("res");
    let o = run(&["calibrate", s(&sim.join("setup.toml")), "--out", s(&res)]);
    assert_success(&o);
    assert!(String::from_utf8_lossy(&o.stdout).contains("corrections.csv"), "{}", describe(&o));
    (sim, res)
}

#[test]
fn corrections_csv_has_a_row_per_pose_and_reduces_to_the_readings_with_noise_free_joints() {
    let tmp = TempDir::new().unwrap();
    let (sim, res) = calibrated(&tmp, 0.0, 30);
    let (h, rows) = csv(&res.join("corrections.csv"));
    assert_eq!(h, ["id", "q1", "q2", "q3", "q4", "q5", "q6", "x", "y", "z"]);
    let (hc, data) = csv(&sim.join("calibration.csv"));
    let (he, errors) = csv(&res.join("errors.csv"));
    assert_eq!(rows.len(), 30);
    assert_eq!(rows.len(), data.len());
    for ((r, d), e) in rows.iter().zip(&data).zip(&errors) {
        assert_eq!(r[0], d[0], "ids in order");
        for j in 1..=6 {
            let q = format!("q{j}");
            assert_eq!(cell(&h, r, &q), cell(&hc, d, &q), "pose {}: {q} is its reading", r[0]);
        }
        // The corrected point is the calibrated model's: reading + (predicted - measured).
        for (c, dc) in [("x", "dx_after"), ("y", "dy_after"), ("z", "dz_after")] {
            let want = cell(&hc, d, c) + cell(&he, e, dc);
            let got = cell(&h, r, c);
            assert!((got - want).abs() < 1e-10, "pose {} {c}: {got} vs {want}", r[0]);
        }
    }
    let result = std::fs::read_to_string(res.join("result.json")).unwrap();
    assert!(
        result.contains("scaled post facto by chi^2 / dof"),
        "result.json notes the post facto scaling"
    );
}

#[test]
fn with_noisy_joints_the_joint_values_are_corrected_by_about_their_noise() {
    let tmp = TempDir::new().unwrap();
    let (sim, res) = calibrated(&tmp, 3e-4, 40);
    let (h, rows) = csv(&res.join("corrections.csv"));
    let (hc, data) = csv(&sim.join("calibration.csv"));
    let d: Vec<f64> = rows
        .iter()
        .zip(&data)
        .flat_map(|(r, c)| (1..=6).map(move |j| (r, c, format!("q{j}"))))
        .map(|(r, c, q)| cell(&h, r, &q) - cell(&hc, c, &q))
        .collect();
    let rms = (d.iter().map(|v| v * v).sum::<f64>() / d.len() as f64).sqrt();
    // The corrections take up the part of the joint noise the loop equations see.
    assert!(
        rms > 0.3 * 3e-4 && rms < 1.5 * 3e-4,
        "RMS joint correction {rms} rad for 0.3 mrad noise"
    );
}

/// A pose whose orientation is a quarter turn from the model's with noise-free joints: no
/// correction of its readings closes its loop to first order; exit 2 naming the pose.
#[test]
fn a_pose_whose_readings_cannot_be_corrected_exits_2_naming_it() {
    use loopcal_core::io::setup;
    use loopcal_core::sim::{simulate, SimOptions};
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../loopcal-core/tests/data/setups");
    let text = uncorrectable::implicit_loop_pose_text(&std::fs::read_to_string(dir.join("puma560_dh.toml")).unwrap());
    let tmp = TempDir::new().unwrap();
    let path = tmp.path().join("pose.toml");
    std::fs::write(&path, &text).unwrap();
    let st = setup::load(&path).unwrap();
    let mut sim = simulate(
        &st.spec,
        &SimOptions {
            poses: 30,
            validation_poses: 2,
            seed: 2,
            noise_free: true,
            perturb_only: Some(vec![]),
            ..Default::default()
        },
    );
    uncorrectable::quarter_turn(&mut sim.calibration[6]);
    let out = tmp.path().join("sim");
    loopcal_core::io::campaign::write(&st, &sim, &out).unwrap();
    let o = run(&["calibrate", s(&out.join("setup.toml")), "--out", s(&tmp.path().join("res"))]);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("calibration.csv") && err.contains("line 8"),
        "names the file and line: {err}"
    );
    assert!(err.contains("pose `7`") && err.contains("rank 5, not 6"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

/// A passive constraint (touches of two planes, noisy joints): corrections.csv keeps the
/// measurement CSV's columns, the plane label as read, and corrects the joints.
#[test]
fn a_plane_campaigns_corrections_keep_its_columns_and_labels() {
    let tmp = TempDir::new().unwrap();
    let nominal = repo_file("examples/puma560/nominal.toml");
    let text = std::fs::read_to_string(nominal)
        .unwrap()
        .replace("kind = \"position\"", "kind = \"plane\"")
        .replace("joint_sigma = 0.0", "joint_sigma = 3.0e-4")
        .replace(
            "[robot.tool]",
            "[robot.base]\nxyz = [1.2, 0.3, -0.2]\nrpy = [0.0, 0.0, 2.5]\n\n[robot.tool]",
        )
        + "\n[method]\nestimator = \"implicit-loop\"\n";
    let setup = tmp.path().join("plane.toml");
    std::fs::write(&setup, text).unwrap();
    let sim = tmp.path().join("sim");
    simulate(&setup, &["--poses", "60", "--planes", "2", "--seed", "3"], &sim);
    let res = tmp.path().join("res");
    let o = run(&["calibrate", s(&sim.join("setup.toml")), "--out", s(&res)]);
    assert!(matches!(o.status.code(), Some(0) | Some(1)), "{}", describe(&o));
    let (h, rows) = csv(&res.join("corrections.csv"));
    let (hc, data) = csv(&sim.join("calibration.csv"));
    assert_eq!(h, hc, "the measurement CSV's columns");
    assert_eq!(h.last().map(String::as_str), Some("plane"));
    assert_eq!(rows.len(), data.len());
    let mut moved = 0.0f64;
    for (r, d) in rows.iter().zip(&data) {
        assert_eq!((&r[0], r.last()), (&d[0], d.last()), "id and plane as read");
        for j in 1..=6 {
            let q = format!("q{j}");
            moved = moved.max((cell(&h, r, &q) - cell(&hc, d, &q)).abs());
        }
    }
    assert!(
        moved > 1e-4 && moved < 3e-3,
        "largest joint correction {moved} rad for 0.3 mrad noise"
    );
}
