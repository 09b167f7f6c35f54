//! The heavy-load planar arm from the command line: `loopcal pattern` (targets, joint
//! angles, bad input) and `loopcal study heavy-load --quick` (the study's figures, and that
//! calibration and feedforward reduce the error).

use std::path::Path;
use std::process::Output;

use serde_json::Value;
use tempfile::TempDir;

mod support;
use support::{run, stderr};

fn rows(path: &Path) -> Vec<Vec<f64>> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|c| c.parse().unwrap()).collect())
        .collect()
}

const SETUP: &str = "[robot]\nmodel = \"planar3\"\nlengths = [0.3, 0.3, 0.0]\n\n[measurement]\nkind = \"position\"\nsigma = 2.0e-5\n";

/// `loopcal pattern` for the paper's concentric targets (dr = 0.05 m, dtheta = 20 degrees
/// inside a 0.6 m circle).
const PAPER_CONCENTRIC: [&str; 8] = ["pattern", "concentric", "--radius", "0.6", "--dr", "0.05", "--dtheta", "20"];

/// A good invocation: exit 0 (else its stderr is shown).
fn succeeds(args: &[&str]) -> Output {
    let o = run(args);
    assert!(o.status.success(), "{args:?}: {}", stderr(&o));
    o
}

/// A bad invocation: exit 2 and one `error:` line containing every word of `words`.
fn fails(args: &[&str], words: &[&str]) {
    let o = run(args);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
    assert!(e.starts_with("error: ") && e.lines().count() == 1, "{args:?}: {e}");
    for w in words {
        assert!(e.contains(w), "{args:?}: `{w}` not in {e}");
    }
    assert!(!e.contains("panicked"), "{e}");
}

#[test]
fn concentric_pattern_has_the_papers_216_targets_and_joint_angles_reach_them() {
    let dir = TempDir::new().unwrap();
    let out = dir.path().join("c.csv");
    succeeds(&[&PAPER_CONCENTRIC[..], &["--out", out.to_str().unwrap()]].concat());
    assert!(std::fs::read_to_string(&out).unwrap().starts_with("x,y\n"));
    assert_eq!(rows(&out).len(), 216);
    let setup = dir.path().join("s.toml");
    std::fs::write(&setup, SETUP).unwrap();
    succeeds(
        &[
            &PAPER_CONCENTRIC[..],
            &["--from-origin", "--setup", setup.to_str().unwrap(), "--out", out.to_str().unwrap()],
        ]
        .concat(),
    );
    let r = rows(&out);
    assert_eq!(r.len(), 432);
    assert!(std::fs::read_to_string(&out).unwrap().starts_with("x,y,q1,q2,q3\n"));
    // Equation 1 at the written angles gives the written targets.
    for row in &r {
        let (x, y) = (0.3 * row[2].sin() + 0.3 * row[3].sin(), 0.3 * row[2].cos() + 0.3 * row[3].cos());
        assert!((x - row[0]).abs() < 1e-9 && (y - row[1]).abs() < 1e-9, "{row:?}");
    }
    for (kind, extra) in [("chessboard", ["--step", "0.1"]), ("triangle", ["--step", "0.1"])] {
        succeeds(&[
            "pattern",
            kind,
            "--radius",
            "0.6",
            extra[0],
            extra[1],
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(rows(&out).iter().all(|p| p[0].hypot(p[1]) <= 0.6 + 1e-9));
    }
    succeeds(&[
        "pattern",
        "trajectory",
        "--centre",
        "-0.3,0",
        "--radius",
        "0.2",
        "--points",
        "36",
        "--setup",
        setup.to_str().unwrap(),
        "--elbow",
        "negative",
        "--out",
        out.to_str().unwrap(),
    ]);
    let r = rows(&out);
    assert_eq!(r.len(), 36);
    // On the circle, and on the negative elbow: sin(q2 - q1) <= 0.
    assert!(
        r.iter()
            .all(|p| ((p[0] + 0.3).hypot(p[1]) - 0.2).abs() < 1e-12 && (p[3] - p[2]).sin() <= 1e-12),
        "{r:?}"
    );
}

#[test]
fn bad_pattern_input_fails_with_one_clear_error() {
    let dir = TempDir::new().unwrap();
    let out = dir.path().join("p.csv");
    let o = out.to_str().unwrap();
    // Each size of the concentric pattern must be positive.
    for (radius, dr, dtheta, size) in [
        ("0.6", "0", "20", "--dr"),
        ("0.6", "-0.05", "20", "--dr"),
        ("0.6", "0.05", "0", "--dtheta"),
        ("0.6", "0.05", "-20", "--dtheta"),
        ("-0.6", "0.05", "20", "--radius"),
        ("0", "0.05", "20", "--radius"),
    ] {
        let args = [
            "pattern",
            "concentric",
            "--radius",
            radius,
            "--dr",
            dr,
            "--dtheta",
            dtheta,
            "--out",
            o,
        ];
        fails(&args, &[size, "positive"]);
    }
    fails(
        &["pattern", "chessboard", "--radius", "0.6", "--step", "0", "--out", o],
        &["--step"],
    );
    fails(
        &[
            "pattern",
            "trajectory",
            "--centre",
            "0.3",
            "--radius",
            "0.2",
            "--points",
            "10",
            "--out",
            o,
        ],
        &["--centre", "X,Y"],
    );
    fails(
        &[
            "pattern",
            "trajectory",
            "--centre",
            "0.3,0",
            "--radius",
            "0.2",
            "--points",
            "0",
            "--out",
            o,
        ],
        &["--points"],
    );
    let setup = dir.path().join("s.toml");
    std::fs::write(&setup, SETUP).unwrap();
    let s = setup.to_str().unwrap();
    // The circle's first point (0.8, 0) is beyond the 0.6 m reach: row 1 is named.
    fails(
        &[
            "pattern",
            "trajectory",
            "--centre",
            "0.5,0",
            "--radius",
            "0.3",
            "--points",
            "8",
            "--setup",
            s,
            "--out",
            o,
        ],
        &[
            "s.toml",
            "robot.lengths",
            "pattern row 1",
            "target (0.8",
            "outside the reachable annulus",
        ],
    );
    fails(
        &[
            "pattern",
            "trajectory",
            "--centre",
            "0.3,0",
            "--radius",
            "0.2",
            "--points",
            "8",
            "--setup",
            s,
            "--elbow",
            "up",
            "--out",
            o,
        ],
        &["--elbow"],
    );
    // A setup with two lengths.
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, SETUP.replace("[0.3, 0.3, 0.0]", "[0.3, 0.3]")).unwrap();
    fails(
        &[&PAPER_CONCENTRIC[..], &["--setup", bad.to_str().unwrap(), "--out", o]].concat(),
        &["bad.toml", "robot.lengths", "needs 3 values", "got 2"],
    );
    // The output folder cannot be made: its parent is a file.
    let file = dir.path().join("plain");
    std::fs::write(&file, "x").unwrap();
    let inside = file.join("p.csv");
    fails(
        &[&PAPER_CONCENTRIC[..], &["--out", inside.to_str().unwrap()]].concat(),
        &["cannot write this output file", "plain"],
    );
    assert!(!out.exists(), "nothing written by a failed command");
}

#[test]
fn quick_study_has_every_figure_and_calibration_reduces_the_error() {
    let dir = TempDir::new().unwrap();
    let out = dir.path().join("study");
    let o = succeeds(&[
        "study",
        "heavy-load",
        "--quick",
        "--seed",
        "3",
        "--out",
        out.to_str().unwrap(),
        "--json",
        "--quiet",
    ]);
    let j: Value = serde_json::from_slice(&o.stdout).expect("study.json on stdout");
    let file: Value = serde_json::from_str(&std::fs::read_to_string(out.join("study.json")).unwrap()).unwrap();
    assert_eq!(j, file);
    assert_eq!(j["sensitivity"].as_array().unwrap().len(), 3);
    // Figure 5's setting: the length errors dominate (mu < 1); Figure 6's: the angles (mu > 1).
    assert!(j["sensitivity"][0]["mu"][0].as_f64().unwrap() < 1.0);
    assert!(j["sensitivity"][1]["mu"][0].as_f64().unwrap() > 1.0);
    assert_eq!(j["mu_grid"]["size"], serde_json::json!([24, 24]));
    assert_eq!(j["patterns"]["concentric"]["targets"], 216);
    assert_eq!(j["patterns"]["concentric"]["points_from_origin"], 432);
    let cals = j["calibrations"].as_array().unwrap();
    let objective = |est: &str, pattern: &serde_json::Value| {
        cals.iter()
            .find(|c| c["estimator"] == est && &c["pattern"] == pattern)
            .map(|c| c["objective_m"].as_f64().unwrap())
            .unwrap()
    };
    for c in cals {
        // lm reaches the least-squares minimum; the quick colony only approaches it.
        let share = if c["estimator"] == "aco" { 0.5 } else { 0.1 };
        assert!(
            c["objective_m"].as_f64().unwrap() < share * c["objective_before_m"].as_f64().unwrap(),
            "{c}"
        );
        // On the paper's own objective (the sum of distances) lm with the distance loss
        // is at the minimum: no lower than least squares, and than the colony.
        let best = objective("lm-distance", &c["pattern"]);
        assert!(best <= objective("lm", &c["pattern"]) * (1.0 + 1e-9), "{c}");
        assert!(best <= objective("aco", &c["pattern"]), "{c}");
    }
    assert_eq!(cals.len(), 9, "three calibrations by each estimator");
    let global = j["global_validation"].as_array().unwrap();
    assert_eq!(global.len(), 12);
    for r in global {
        assert!(
            r["calibrated"]["mean_m"].as_f64().unwrap() < r["original"]["mean_m"].as_f64().unwrap(),
            "{r}"
        );
    }
    let local = j["local_validation"][0]["rows"].as_array().unwrap();
    assert_eq!(local.len(), 3);
    assert!(local[2]["errors"]["mean_m"].as_f64().unwrap() < local[0]["errors"]["mean_m"].as_f64().unwrap());
    assert_eq!(j["servo"]["example"]["rows"].as_array().unwrap().len(), 3);
    assert_eq!(j["servo"]["sweep"].as_array().unwrap().len(), 7);
    assert!(j["repeatability"]["r_error_magnitude"].as_f64().unwrap() > 0.9);
    let ff = j["feedforward"]["rows"].as_array().unwrap();
    let mean = |cal: &str, k: f64| {
        ff.iter()
            .find(|r| r["calibration"] == cal && r["k"].as_f64() == Some(k))
            .map(|r| r["errors"]["mean_m"].as_f64().unwrap())
            .unwrap()
    };
    // Full feedforward lowers the uncalibrated error (how much depends on the rounding drift
    // of the corrected commands: see the report).
    assert!(mean("none", 1.0) < mean("none", 0.0));
    assert!(j["reductions_percent"]["global"].as_f64().unwrap() > 0.0);
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    for fig in [
        "Figure 5(a)",
        "Figure 7(b)",
        "Figure 8(b)",
        "Table II",
        "Table IV",
        "Table V",
        "Figure 20",
        "Figure 21",
        "Figure 24(b)",
        "Figure 25(d)",
        "Compared with the paper",
    ] {
        assert!(html.contains(fig), "{fig} missing from the report");
    }
    assert!(html.matches("<svg").count() >= 20);
}

/// A setup that names no data file (the spec's planar example) serves `pattern --setup`;
/// `calibrate` on it fails naming `measurement.data`.
#[test]
fn a_setup_without_data_serves_patterns_and_calibrate_names_the_missing_field() {
    let dir = TempDir::new().unwrap();
    let setup = dir.path().join("s.toml");
    std::fs::write(&setup, SETUP).unwrap();
    let out = dir.path().join("out");
    fails(
        &["calibrate", setup.to_str().unwrap(), "--out", out.to_str().unwrap()],
        &["s.toml", "measurement.data", "names no calibration data file"],
    );
}

/// A pattern's joint angles drive the simulator (`simulate --configurations`), and the
/// simulated campaign calibrates; a file without the joint columns is refused.
#[test]
fn a_pattern_drives_the_simulator() {
    let dir = TempDir::new().unwrap();
    let setup = dir.path().join("s.toml");
    std::fs::write(&setup, SETUP).unwrap();
    let pat = dir.path().join("pat.csv");
    let s = setup.to_str().unwrap();
    let p = pat.to_str().unwrap();
    succeeds(&[
        "pattern", "triangle", "--radius", "0.55", "--step", "0.1", "--setup", s, "--out", p, "--quiet",
    ]);
    let n = rows(&pat).len();
    let sim = dir.path().join("sim");
    succeeds(&[
        "simulate",
        s,
        "--configurations",
        p,
        "--seed",
        "4",
        "--out",
        sim.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(rows(&sim.join("calibration.csv")).len(), n, "one pose per pattern row");
    let out = dir.path().join("out");
    succeeds(&[
        "calibrate",
        sim.join("setup.toml").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    let xy = dir.path().join("xy.csv");
    succeeds(&[
        "pattern",
        "triangle",
        "--radius",
        "0.55",
        "--step",
        "0.1",
        "--out",
        xy.to_str().unwrap(),
        "--quiet",
    ]);
    fails(
        &[
            "simulate",
            s,
            "--configurations",
            xy.to_str().unwrap(),
            "--out",
            sim.to_str().unwrap(),
        ],
        &["xy.csv", "q1", "missing joint column"],
    );
}
