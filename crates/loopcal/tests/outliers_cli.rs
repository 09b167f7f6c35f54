//! Outliers through the command line: `simulate --outliers`, `[method] loss` and `refit`,
//! the `outliers` of result.json, the report's section, and the bad inputs of each.

use std::path::{Path, PathBuf};

use tempfile::TempDir;

mod support;
use support::{assert_success, describe, read_json as json, repo_file, run, simulate};

/// A 120-pose PUMA campaign with 5 % outliers of 3 mm, in `tmp/sim`.
fn campaign(tmp: &TempDir) -> PathBuf {
    let out = tmp.path().join("sim");
    let args = ["--poses", "120", "--seed", "4", "--outliers", "0.05", "--outlier-size", "0.003"];
    simulate(&repo_file("examples/puma560/nominal.toml"), &args, &out);
    out
}

fn with_method(setup: &Path, method: &str) -> PathBuf {
    let text = std::fs::read_to_string(setup).unwrap();
    let path = setup.with_file_name("robust.toml");
    std::fs::write(&path, format!("{text}\n[method]\n{method}\n")).unwrap();
    path
}

#[test]
fn planted_outliers_are_flagged_and_refit_away() {
    let tmp = TempDir::new().unwrap();
    let sim = campaign(&tmp);
    let planted: Vec<String> = json(&sim.join("outliers.json"))["ids"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect();
    assert_eq!(planted.len(), 6);
    let setup = with_method(&sim.join("setup.toml"), "loss = \"huber\"\nrefit = true");
    let out = tmp.path().join("cal");
    let o = run(&["calibrate", setup.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_success(&o);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("6 pose(s) look like outliers"), "{stderr}");
    let r = json(&out.join("result.json"));
    let mut flagged: Vec<String> = r["outliers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["id"].as_str().unwrap().to_string())
        .collect();
    flagged.sort();
    let mut expected = planted.clone();
    expected.sort();
    assert_eq!(flagged, expected);
    for f in r["outliers"].as_array().unwrap() {
        // Simulated ids are the data rows.
        assert_eq!(f["row"].as_u64().unwrap().to_string(), f["id"].as_str().unwrap());
        assert!(f["standardized"].as_f64().unwrap() > r["outlier_threshold"].as_f64().unwrap());
    }
    assert_eq!(r["refit"]["poses"], 114);
    assert_eq!(r["loss"]["name"], "huber");
    assert_eq!(r["loss"]["downweighted"], 6, "the first fit down-weighted the outliers");
    // The validation error is the clean campaign's order (noise 20 um), not the outliers'.
    let va = r["validation"]["rms_after"].as_f64().unwrap();
    assert!(va < 3e-5, "validation rms {va}");
    let report = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(report.contains("id=\"fig-outliers\"") && report.contains("id=\"outlier-count\">6<"));
    assert!(report.contains("id=\"refit\""));
}

#[test]
fn plain_least_squares_flags_and_suggests_a_robust_loss() {
    let tmp = TempDir::new().unwrap();
    let sim = campaign(&tmp);
    let out = tmp.path().join("cal");
    let o = run(&[
        "calibrate",
        sim.join("setup.toml").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_success(&o);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("consider `[method] loss = \"huber\"`"), "{stderr}");
    assert_eq!(json(&out.join("result.json"))["outliers"].as_array().unwrap().len(), 6);
}

#[test]
fn bad_loss_settings_exit_2_naming_the_field() {
    let tmp = TempDir::new().unwrap();
    let sim = campaign(&tmp);
    for (method, field) in [
        ("loss = \"tukey\"", "method.loss"),
        ("loss = \"huber\"\nloss_scale = -1.0", "method.loss_scale"),
        ("loss = \"huber\"\nestimator = \"cpa\"", "method.loss"),
        ("refit = true\nestimator = \"cpa\"", "method.refit"),
    ] {
        let setup = with_method(&sim.join("setup.toml"), method);
        let o = run(&[
            "calibrate",
            setup.to_str().unwrap(),
            "--out",
            tmp.path().join("x").to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(2), "{method}: {}", describe(&o));
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(stderr.contains(field) && stderr.lines().count() == 1, "{method}: {stderr}");
    }
    for (flag, value) in [("--outliers", "1.5"), ("--outlier-size", "-3")] {
        let mut args: Vec<String> = vec![
            "simulate".into(),
            repo_file("examples/puma560/nominal.toml").to_str().unwrap().to_string(),
            "--out".into(),
        ];
        args.push(tmp.path().join("s2").to_str().unwrap().to_string());
        args.push("--outliers".into());
        args.push(if flag == "--outliers" { value.into() } else { "0.1".into() });
        if flag == "--outlier-size" {
            args.push(format!("--outlier-size={value}"));
        }
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = run(&args);
        assert_eq!(o.status.code(), Some(2), "{flag} {value}: {}", describe(&o));
        assert!(String::from_utf8_lossy(&o.stderr).contains(flag), "{}", describe(&o));
    }
}
