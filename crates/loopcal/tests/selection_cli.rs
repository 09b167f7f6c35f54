//! `[identify] selection` through the command line: `auto` chooses its parameter set from
//! the calibration data by cross-validation (the default, `"data"`), writes the candidates'
//! scores to result.json and the curve to the report, and chooses the same set whatever
//! sigma the setup states; `"noise-bound"` keeps the bound from the stated sigma; an
//! unknown method exits 2 naming the field.

use std::path::{Path, PathBuf};

use serde_json::Value;
use tempfile::TempDir;

mod support;
use support::{describe, read_json, repo_file, run, s, simulate};

/// A simulated PUMA campaign in `tmp/sim` (20 um noise), its `[identify]` section given by
/// `identify` and its stated sigma by `sigma`.
fn campaign(tmp: &TempDir, identify: &str, sigma: &str) -> PathBuf {
    let out = tmp.path().join("sim");
    if !out.join("setup.toml").is_file() {
        simulate(
            &repo_file("examples/puma560/nominal.toml"),
            &["--poses", "40", "--seed", "12"],
            &out,
        );
    }
    let text = std::fs::read_to_string(out.join("setup.toml"))
        .unwrap()
        .replace("[identify]\nparameters = \"auto\"\n", identify)
        .replace("sigma = 0.00002", &format!("sigma = {sigma}"));
    let setup = out.join(format!("setup_{}.toml", sigma.replace('.', "_")));
    std::fs::write(&setup, text).unwrap();
    setup
}

fn calibrate(setup: &Path, out: &Path) -> Value {
    let o = run(&["calibrate", s(setup), "--out", s(out)]);
    assert!(matches!(o.status.code(), Some(0) | Some(1)), "{}", describe(&o));
    read_json(&out.join("result.json"))
}

fn identified(r: &Value) -> Vec<String> {
    r["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| p["status"] == "identified")
        .map(|p| p["name"].as_str().unwrap().to_string())
        .collect()
}

#[test]
fn data_selection_reports_its_candidates_and_ignores_the_stated_sigma() {
    let tmp = TempDir::new().unwrap();
    let auto = "[identify]\nparameters = \"auto\"\n";
    let mut chosen = None;
    for sigma in ["0.00002", "0.0002", "0.000005"] {
        let out = tmp.path().join(format!("res{sigma}"));
        let r = calibrate(&campaign(&tmp, auto, sigma), &out);
        let sel = &r["selection"];
        assert_eq!(sel["method"], "data", "{sel:#}");
        let cands = sel["candidates"].as_array().expect("candidates");
        assert!(cands.len() > 2, "{sel:#}");
        let picked: Vec<&Value> = cands.iter().filter(|c| c["chosen"] == true).collect();
        assert_eq!(picked.len(), 1);
        let names = identified(&r);
        assert_eq!(picked[0]["parameters"].as_u64(), Some(names.len() as u64));
        assert_eq!(sel["chosen"].as_u64(), Some(names.len() as u64));
        // Scores in metres, largest set first, the chosen one fitted.
        assert_eq!(picked[0]["fitted"], true);
        let sizes: Vec<u64> = cands.iter().map(|c| c["parameters"].as_u64().unwrap()).collect();
        assert!(sizes.windows(2).all(|w| w[0] >= w[1]), "{sizes:?}");
        let best = picked[0]["score"].as_f64().unwrap();
        assert!(best > 1e-6 && best < 1e-4, "held-out RMS {best} m for 20 um noise");
        let report = std::fs::read_to_string(out.join("report.html")).unwrap();
        assert!(report.contains("id=\"fig-selection\"") && report.contains("<svg"));
        assert!(report.contains("id=\"selection\"") && report.contains("class=\"chosen\""));
        match &chosen {
            None => chosen = Some(names),
            Some(c) => assert_eq!(c, &names, "stated sigma {sigma}"),
        }
    }
}

#[test]
fn noise_bound_selection_is_kept_on_request() {
    let tmp = TempDir::new().unwrap();
    let setup = campaign(&tmp, "[identify]\nparameters = \"auto\"\nselection = \"noise-bound\"\n", "0.00002");
    let r = calibrate(&setup, &tmp.path().join("res"));
    assert_eq!(r["selection"]["method"], "noise-bound");
    assert!(r["selection"].get("candidates").is_none());
    assert_eq!(r["selection"]["chosen"].as_u64(), Some(identified(&r).len() as u64));
}

#[test]
fn an_unknown_selection_method_is_an_input_error() {
    let tmp = TempDir::new().unwrap();
    let setup = campaign(&tmp, "[identify]\nparameters = \"auto\"\nselection = \"aic\"\n", "0.00002");
    let o = run(&["calibrate", s(&setup), "--out", s(&tmp.path().join("res"))]);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.starts_with("error:") && err.contains("identify.selection") && err.contains("noise-bound") && err.contains(s(&setup)),
        "{err}"
    );
}
