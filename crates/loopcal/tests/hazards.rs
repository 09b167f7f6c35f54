//! Numerical hazards through the command line (issue 12): a degenerate campaign is refused
//! with exit status 2 and one `error:` line naming the data file, and a hazard warning
//! reaches stderr and `result.json` `warnings`.

use std::path::{Path, PathBuf};
use std::process::Command;

use loopcal_core::io::campaign;
use loopcal_core::io::setup::{self, Setup};
use loopcal_core::sim::{simulate, SimOptions};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn puma(edit: impl Fn(String) -> String) -> Setup {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../loopcal-core/tests/data/setups/puma560_dh.toml");
    setup::parse(&edit(std::fs::read_to_string(&path).unwrap()), &path).unwrap()
}

/// Writes a campaign of `s` at seeded random configurations edited by `f` into `dir`;
/// returns the written setup.
fn write_campaign(s: &Setup, dir: &Path, f: impl Fn(&mut Vec<f64>)) -> PathBuf {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let configs: Vec<(usize, Vec<f64>)> = (0..60)
        .map(|_| {
            let mut q: Vec<f64> = s.spec.limits.iter().map(|&(lo, hi)| rng.random_range(lo..hi)).collect();
            f(&mut q);
            (0, q)
        })
        .collect();
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: configs.len(),
            validation_poses: 10,
            seed: 3,
            configurations: Some(configs),
            ..Default::default()
        },
    );
    campaign::write(s, &sim, dir).unwrap();
    dir.join("setup.toml")
}

fn calibrate(setup: &Path, out: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_loopcal"))
        .args(["calibrate", setup.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .output()
        .unwrap()
}

#[test]
fn coincident_tool_points_exit_2_with_one_line_naming_the_data() {
    let tmp = tempfile::tempdir().unwrap();
    let s = puma(|t| t.replace("xyz = [0.03, -0.02, 0.12]", "xyz = [0.0, 0.0, 0.12]"));
    let setup = write_campaign(&s, tmp.path(), |q| q[..5].copy_from_slice(&[0.1, 0.3, 0.5, 0.7, 0.9]));
    let o = calibrate(&setup, &tmp.path().join("out"));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(lines[0].starts_with("error:") && lines[0].contains("calibration.csv"), "{err}");
    assert!(
        lines[0].contains("coincide") && lines[0].contains("only joint 6 (q6) moves"),
        "{err}"
    );
}

#[test]
fn a_still_joint_is_warned_on_stderr_and_in_result_json() {
    let tmp = tempfile::tempdir().unwrap();
    let setup = write_campaign(&puma(|t| t), tmp.path(), |q| q[2] = 0.3);
    let out = tmp.path().join("out");
    let o = calibrate(&setup, &out);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    let needle = "joint 3 (q3) never moves in the calibration data";
    assert!(err.contains(needle), "{err}");
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("result.json")).unwrap()).unwrap();
    let warned = r["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .any(|w| w.as_str().unwrap().contains(needle));
    assert!(warned, "{}", r["warnings"]);
    assert!(
        r["unidentifiable"].as_array().unwrap().iter().any(|n| n == "theta3"),
        "{}",
        r["unidentifiable"]
    );
}
