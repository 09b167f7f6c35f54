//! Non-geometric joint terms through the command line: `simulate` plants eccentricity and
//! compliance named in `[identify] extra`, `calibrate` reports them and writes them into
//! `calibrated.toml`, which calibrates again; bad terms exit 2 naming file and field.

use std::path::{Path, PathBuf};

use serde_json::Value;
use tempfile::TempDir;

mod support;
use support::{describe, run, s};

const MASS: &str = "\n[[robot.masses]]\nlink = 2\nmass = 8.0\ncom = [-0.2, 0.0, 0.05]\n";

/// The PUMA example's nominal setup with `extra` in `[identify]`, joint 3's `gear_ratio`
/// and `tail`, written into `tmp`.
fn setup(tmp: &TempDir, extra: &str, ratio3: &str, tail: &str) -> PathBuf {
    let nominal = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/puma560/nominal.toml");
    let text = std::fs::read_to_string(&nominal)
        .unwrap()
        .replace("parameters = \"auto\"", &format!("parameters = \"auto\"\nextra = [{extra}]"))
        .replace(
            "limits = [-3.926990817, 0.7853981634]",
            &format!("limits = [-3.926990817, 0.7853981634]\ngear_ratio = {ratio3}"),
        );
    assert!(text.contains("gear_ratio"), "joint 3's limits found");
    let path = tmp.path().join("nominal.toml");
    std::fs::write(&path, text + tail).unwrap();
    path
}

#[test]
fn planted_terms_are_reported_and_written_back() {
    let tmp = TempDir::new().unwrap();
    let nominal = setup(&tmp, "\"ecc3.s\", \"ecc3.c\", \"compliance2\"", "2.0", MASS);
    let sim = tmp.path().join("sim");
    let o = run(&["simulate", s(&nominal), "--poses", "80", "--seed", "3", "--out", s(&sim)]);
    assert_eq!(o.status.code(), Some(0), "{}", describe(&o));
    let truth: Value = serde_json::from_str(&std::fs::read_to_string(sim.join("truth.json")).unwrap()).unwrap();
    let out = tmp.path().join("res");
    let o = run(&["calibrate", s(&sim.join("setup.toml")), "--out", s(&out)]);
    assert!(matches!(o.status.code(), Some(0) | Some(1)), "{}", describe(&o));
    let r: Value = serde_json::from_str(&std::fs::read_to_string(out.join("result.json")).unwrap()).unwrap();
    for name in ["ecc3.s", "ecc3.c", "compliance2"] {
        let p = r["parameters"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["name"] == name)
            .unwrap_or_else(|| panic!("{name} in result.json"));
        let (est, std, t) = (
            p["estimate"].as_f64().unwrap(),
            p["std"].as_f64().unwrap(),
            truth[name].as_f64().unwrap(),
        );
        eprintln!("{name}: truth {t:.4e}, estimate {est:.4e}, std {std:.2e}");
        assert!(t != 0.0 && std > 0.0 && (est - t).abs() < 4.0 * std, "{name}: {p}");
    }
    let calibrated = std::fs::read_to_string(out.join("calibrated.toml")).unwrap();
    assert!(calibrated.contains("ecc =") && calibrated.contains("compliance =") && calibrated.contains("gear_ratio"));
    let again = tmp.path().join("again");
    let o = run(&["calibrate", s(&out.join("calibrated.toml")), "--out", s(&again)]);
    assert!(matches!(o.status.code(), Some(0) | Some(1)), "{}", describe(&o));
}

/// Exit 2, one message naming the setup file and `needle`, no panic.
fn refused(nominal: &Path, needle: &str) {
    let tmp = TempDir::new().unwrap();
    let o = run(&["calibrate", s(nominal), "--out", s(&tmp.path().join("out"))]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    assert!(err.contains("nominal.toml") && err.contains(needle), "{needle}: {err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn bad_terms_exit_2_naming_the_field() {
    let tmp = TempDir::new().unwrap();
    refused(&setup(&tmp, "\"compliance2\"", "1.0", ""), "robot.masses");
    refused(&setup(&tmp, "\"ecc3.s\"", "0.0", ""), "robot.joints[3].gear_ratio");
    refused(&setup(&tmp, "\"ecc3.s\"", "nan", ""), "robot.joints[3].gear_ratio");
    refused(&setup(&tmp, "\"ecc7.s\"", "1.0", ""), "identify.extra[1]");
}
