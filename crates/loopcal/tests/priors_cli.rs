//! `[priors]` through the command line (seed 000, section 5: a priori estimates in the
//! objective): a simulated PUMA 560 campaign calibrated with priors writes them, with how
//! far each estimate moved, to result.json and the report; a bad prior exits 2.

use std::path::PathBuf;

use serde_json::Value;
use tempfile::TempDir;

mod support;
use support::{describe, repo_file, run, s, simulate};

/// A simulated PUMA campaign in `tmp/sim`, its setup with `priors` appended.
fn campaign(tmp: &TempDir, priors: &str) -> PathBuf {
    let out = tmp.path().join("sim");
    simulate(
        &repo_file("examples/puma560/nominal.toml"),
        &["--poses", "40", "--seed", "12"],
        &out,
    );
    let setup = out.join("setup.toml");
    let text = std::fs::read_to_string(&setup).unwrap() + "\n" + priors;
    std::fs::write(&setup, text).unwrap();
    setup
}

#[test]
fn a_setup_with_priors_calibrates_and_reports_them() {
    let tmp = TempDir::new().unwrap();
    let setup = campaign(
        &tmp,
        "[priors]\nsigma_angle = 0.01\n[priors.parameters]\nd1 = { sigma = 2.0e-3 }\na3 = { mean = 0.0203, sigma = 0.0 }\n",
    );
    let out = tmp.path().join("res");
    let o = run(&["calibrate", s(&setup), "--out", s(&out)]);
    assert!(matches!(o.status.code(), Some(0) | Some(1)), "{}", describe(&o));
    let r: Value = serde_json::from_str(&std::fs::read_to_string(out.join("result.json")).unwrap()).unwrap();
    let priors = r["priors"].as_array().expect("result.json has `priors`");
    let find = |n: &str| {
        priors
            .iter()
            .find(|p| p["name"] == n)
            .unwrap_or_else(|| panic!("no prior row {n}: {priors:?}"))
    };
    let d1 = find("d1");
    for key in ["mean", "sigma", "estimate", "std", "moved_sigmas"] {
        assert!(d1[key].is_number(), "{key} in {d1}");
    }
    assert_eq!(d1["sigma"].as_f64(), Some(2e-3));
    assert_eq!(
        d1["prior_dominated"],
        Value::Bool(true),
        "d1 (= base.z) is known from its prior only: {d1}"
    );
    let a3 = find("a3");
    assert_eq!((a3["estimate"].as_f64(), a3["std"].as_f64()), (Some(0.0203), Some(0.0)));
    assert!(find("theta1")["sigma"].as_f64() == Some(0.01));
    let report = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(report.contains("id=\"priors\"") && report.contains("determined by the prior, not the data"));
}

#[test]
fn a_prior_on_an_unknown_parameter_exits_2() {
    let tmp = TempDir::new().unwrap();
    let setup = campaign(&tmp, "[priors.parameters]\nzz9 = { sigma = 1.0e-3 }\n");
    let o = run(&["calibrate", s(&setup), "--out", s(&tmp.path().join("res"))]);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("setup.toml") && err.contains("priors.parameters.zz9") && err.contains("line"),
        "{err}"
    );
}
