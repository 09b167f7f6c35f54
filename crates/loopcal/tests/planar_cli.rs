//! The heavy-load planar arm through the command line: `simulate` and `calibrate` end to
//! end (result.json with the objective, a calibrated.toml that loads back and predicts the
//! same, errors.csv, report.html), `aco` with its history, `compensate` by the closed-form
//! inverse kinematics, and each bad input (exit 2, the file and field or line named).

use std::path::{Path, PathBuf};
use std::process::Output;

use serde_json::Value;
use tempfile::TempDir;

mod support;
use support::{assert_success, describe, read_json as json, repo_file, run, simulate};

fn nominal() -> PathBuf {
    repo_file("examples/planar3/nominal.toml")
}

/// A simulated 150-pose planar campaign in `tmp/sim`.
fn campaign(tmp: &TempDir) -> PathBuf {
    let out = tmp.path().join("sim");
    simulate(&nominal(), &["--poses", "150", "--seed", "3"], &out);
    out
}

fn calibrate(setup: &Path, out: &Path) -> Output {
    run(&["calibrate", setup.to_str().unwrap(), "--out", out.to_str().unwrap(), "-q"])
}

fn estimate(r: &Value, name: &str) -> (f64, f64) {
    let p = r["parameters"].as_array().unwrap().iter().find(|p| p["name"] == name).expect(name);
    (p["estimate"].as_f64().unwrap(), p["std"].as_f64().unwrap())
}

/// simulate -> calibrate: the truth recovered within four standard errors (dth3 too, with
/// the lifted start's note), the objective in result.json, errors.csv and report.html
/// written; calibrated.toml loads back and its model predicts the same errors.
#[test]
fn simulate_calibrate_and_reload() {
    let tmp = TempDir::new().unwrap();
    let sim = campaign(&tmp);
    let out = tmp.path().join("res");
    let o = calibrate(&sim.join("setup.toml"), &out);
    assert_success(&o);
    let r = json(&out.join("result.json"));
    let truth = json(&sim.join("truth.json"));
    for name in ["dl1", "dl2", "dl3", "dth1", "dth2", "dth3"] {
        let (e, s) = estimate(&r, name);
        let t = truth[name].as_f64().unwrap();
        assert!(((e - t) / s).abs() < 4.0, "{name}: {e} vs {t} (std {s})");
    }
    assert!(r["objective"].as_f64().unwrap() > 0.0);
    assert!(r["history"].is_null(), "lm has no colony history");
    assert!(r["notes"].to_string().contains("2-vector (u, v)"));
    assert!(out.join("errors.csv").exists());
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("id=\"objective\""));
    // calibrated.toml: the errors folded into lengths and offsets; it loads back and,
    // re-calibrated, starts where the first ended.
    let text = std::fs::read_to_string(out.join("calibrated.toml")).unwrap();
    assert!(text.contains("offsets") && text.contains("planar3"), "{text}");
    let again = tmp.path().join("again");
    let o = calibrate(&out.join("calibrated.toml"), &again);
    assert_success(&o);
    let r2 = json(&again.join("result.json"));
    let before = r2["calibration"]["rms_before"].as_f64().unwrap();
    let after = r["calibration"]["rms_after"].as_f64().unwrap();
    assert!((before - after).abs() < 1e-12, "{before} vs {after}");
}

/// `aco` through the command line: result.json's history (one best objective per
/// iteration, ending at the objective), the report's parameter histories.
#[test]
fn aco_writes_its_history() {
    let tmp = TempDir::new().unwrap();
    let sim = campaign(&tmp);
    let text = std::fs::read_to_string(sim.join("setup.toml")).unwrap();
    let setup = sim.join("aco.toml");
    std::fs::write(
        &setup,
        format!("{text}\n[method]\nestimator = \"aco\"\nants = 200\niterations = 40\nseed = 3\nbounds = {{ dl = 0.005, dth = 0.05 }}\n"),
    )
    .unwrap();
    let out = tmp.path().join("aco");
    let o = calibrate(&setup, &out);
    assert_success(&o);
    let r = json(&out.join("result.json"));
    let h: Vec<f64> = r["history"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert_eq!(h.len(), 40);
    assert!((h[39] - r["objective"].as_f64().unwrap()).abs() < 1e-12);
    assert_eq!(r["estimator"], "aco");
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("id=\"parameter-history\""));
}

/// `compensate` on a planar setup: targets (x, y) reached exactly by the closed-form
/// inverse kinematics; a target outside the annulus exits 2 naming it.
#[test]
fn compensate_by_closed_form_inverse() {
    let tmp = TempDir::new().unwrap();
    let targets = tmp.path().join("targets.csv");
    std::fs::write(&targets, "id,x,y\nA,0.3,0.2\nB,-0.1,0.4\n").unwrap();
    let out = tmp.path().join("commands.csv");
    let o = run(&[
        "compensate",
        nominal().to_str().unwrap(),
        targets.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "-q",
    ]);
    assert_success(&o);
    let text = std::fs::read_to_string(&out).unwrap();
    for line in text.lines().skip(1) {
        let residual: f64 = line.rsplit(',').next().unwrap().parse().unwrap();
        assert!(residual < 1e-12, "{line}");
    }
    std::fs::write(&targets, "id,x,y\nA,0.3,0.2\nfar,0.9,0.0\n").unwrap();
    let o = run(&[
        "compensate",
        nominal().to_str().unwrap(),
        targets.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("targets.csv") && e.contains("`far`") && e.contains("annulus"), "{e}");
}

/// Bad planar input, each refused with exit 2 and the file and field named.
#[test]
fn bad_planar_inputs_exit_2() {
    let tmp = TempDir::new().unwrap();
    let sim = campaign(&tmp);
    let text = std::fs::read_to_string(sim.join("setup.toml")).unwrap();
    let case = |name: &str, setup: String, expect: &[&str]| {
        let path = sim.join(format!("{name}.toml"));
        std::fs::write(&path, setup).unwrap();
        let o = calibrate(&path, &tmp.path().join(name));
        assert_eq!(o.status.code(), Some(2), "{name}: {}", describe(&o));
        let e = String::from_utf8_lossy(&o.stderr);
        for x in expect {
            assert!(e.contains(x), "{name}: `{x}` not in {e}");
        }
    };
    case(
        "lengths",
        text.replace("lengths = [0.35, 0.35, 0.0]", "lengths = [0.35, 0.35, 0.0, 0.1]"),
        &["lengths.toml", "robot.lengths", "3 values"],
    );
    let aco = |extra: &str| format!("{text}\n[method]\nestimator = \"aco\"\n{extra}\n");
    case("zero_bounds", aco("bounds = { dl = 0.0, dth = 0.05 }"), &["method.bounds.dl"]);
    case(
        "negative_bounds",
        aco("bounds = { dl = 0.005, dth = -0.05 }"),
        &["method.bounds.dth"],
    );
    case("zero_ants", aco("ants = 0"), &["method.ants"]);
    // A CSV without `y`.
    let csv = std::fs::read_to_string(sim.join("calibration.csv")).unwrap();
    let no_y: String = csv.lines().map(|l| l.rsplit_once(',').unwrap().0.to_string() + "\n").collect();
    std::fs::write(sim.join("no_y.csv"), no_y).unwrap();
    case(
        "missing_y",
        text.replace("data = \"calibration.csv\"", "data = \"no_y.csv\""),
        &["no_y.csv", "line 1", "`y`"],
    );
}
