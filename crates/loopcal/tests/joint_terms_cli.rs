//! Non-geometric joint terms through the command line: `simulate` plants eccentricity,
//! compliance and backlash (with its `dir{i}` columns) named in `[identify] extra`, `calibrate` reports them and writes them into
//! `calibrated.toml`, which calibrates again; bad terms exit 2 naming file and field.

use std::path::{Path, PathBuf};

use serde_json::Value;
use tempfile::TempDir;

mod support;
use support::{describe, parameter, read_json, repo_file, run, s, simulate};

const MASS: &str = "\n[[robot.masses]]\nlink = 2\nmass = 8.0\ncom = [-0.2, 0.0, 0.05]\n";

/// The PUMA example's nominal setup with `extra` in `[identify]`, joint 3's `gear_ratio`
/// and `tail`, written into `tmp`.
fn setup(tmp: &TempDir, extra: &str, ratio3: &str, tail: &str) -> PathBuf {
    let text = std::fs::read_to_string(repo_file("examples/puma560/nominal.toml"))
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

/// Simulates `nominal` (`poses`, `seed`) into `tmp/sim` and calibrates it into `tmp/res`
/// (exit 0 or 1): the campaign folder, the results folder, truth.json and result.json.
fn simulate_and_calibrate(tmp: &TempDir, nominal: &Path, poses: &str, seed: &str) -> (PathBuf, PathBuf, Value, Value) {
    let sim = tmp.path().join("sim");
    simulate(nominal, &["--poses", poses, "--seed", seed], &sim);
    let truth = read_json(&sim.join("truth.json"));
    let out = tmp.path().join("res");
    let o = run(&["calibrate", s(&sim.join("setup.toml")), "--out", s(&out)]);
    assert!(matches!(o.status.code(), Some(0) | Some(1)), "{}", describe(&o));
    let result = read_json(&out.join("result.json"));
    (sim, out, truth, result)
}

/// Asserts each term of `names` has a positive std and is estimated within four of them
/// of its value in `truth`, which `planted` accepts (the simulation did plant it).
fn assert_recovered(result: &Value, truth: &Value, names: &[&str], planted: impl Fn(f64) -> bool) {
    for name in names {
        let p = parameter(result, name);
        let (est, std, t) = (
            p["estimate"].as_f64().unwrap(),
            p["std"].as_f64().unwrap(),
            truth[name].as_f64().unwrap(),
        );
        eprintln!("{name}: truth {t:.4e}, estimate {est:.4e}, std {std:.2e}");
        assert!(planted(t) && std > 0.0 && (est - t).abs() < 4.0 * std, "{name}: {p}");
    }
}

#[test]
fn planted_terms_are_reported_and_written_back() {
    let tmp = TempDir::new().unwrap();
    let nominal = setup(&tmp, "\"ecc3.s\", \"ecc3.c\", \"compliance2\"", "2.0", MASS);
    let (_, out, truth, r) = simulate_and_calibrate(&tmp, &nominal, "80", "3");
    assert_recovered(&r, &truth, &["ecc3.s", "ecc3.c", "compliance2"], |t| t != 0.0);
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

/// `simulate` writes the `dir{i}` column of each joint with backlash (+1 or -1 per row),
/// `calibrate` recovers the planted backlash from it.
#[test]
fn planted_backlash_is_read_from_the_dir_columns() {
    let tmp = TempDir::new().unwrap();
    let nominal = setup(&tmp, "\"backlash2\", \"backlash3\"", "1.0", "");
    let (sim, out, truth, r) = simulate_and_calibrate(&tmp, &nominal, "60", "4");
    let csv = std::fs::read_to_string(sim.join("calibration.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let (c2, c3) = (
        header.iter().position(|h| *h == "dir2").expect("dir2 column"),
        header.iter().position(|h| *h == "dir3").expect("dir3 column"),
    );
    assert!(!header.contains(&"dir1"), "{header:?}");
    let cells: Vec<&str> = csv
        .lines()
        .skip(1)
        .flat_map(|l| [l.split(',').nth(c2).unwrap(), l.split(',').nth(c3).unwrap()])
        .collect();
    assert!(cells.iter().all(|c| *c == "1" || *c == "-1") && cells.contains(&"1") && cells.contains(&"-1"));
    assert_recovered(&r, &truth, &["backlash2", "backlash3"], |t| t > 0.0);
    let calibrated = std::fs::read_to_string(out.join("calibrated.toml")).unwrap();
    assert!(calibrated.contains("backlash ="), "{calibrated}");
}

/// Exit 2 on bad direction data: a missing `dir{i}` column, a value that is not +1 or -1,
/// NaN; each names the CSV file, the line and the column.
#[test]
fn bad_directions_exit_2_naming_file_line_and_column() {
    let tmp = TempDir::new().unwrap();
    let nominal = setup(&tmp, "\"backlash2\"", "1.0", "");
    let sim = tmp.path().join("sim");
    simulate(&nominal, &["--poses", "30", "--seed", "4"], &sim);
    let csv = std::fs::read_to_string(sim.join("calibration.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let c = header.iter().position(|h| *h == "dir2").unwrap();
    let edit = |f: &dyn Fn(usize, Vec<String>) -> Vec<String>| -> String {
        csv.lines()
            .enumerate()
            .map(|(i, l)| f(i, l.split(',').map(String::from).collect()).join(","))
            .collect::<Vec<_>>()
            .join("\n")
            + "\n"
    };
    let cases: Vec<(String, &str, Vec<&str>)> = vec![
        (
            edit(&|_, mut cells| {
                cells.remove(c);
                cells
            }),
            "missing",
            vec!["calibration.csv", "line 1", "dir2"],
        ),
        (
            edit(&|i, mut cells| {
                if i == 4 {
                    cells[c] = "0.5".into();
                }
                cells
            }),
            "0.5",
            vec!["calibration.csv", "line 5", "dir2", "+1 or -1"],
        ),
        (
            edit(&|i, mut cells| {
                if i == 7 {
                    cells[c] = "NaN".into();
                }
                cells
            }),
            "NaN",
            vec!["calibration.csv", "line 8", "dir2", "+1 or -1"],
        ),
    ];
    for (text, what, needles) in cases {
        std::fs::write(sim.join("calibration.csv"), text).unwrap();
        let o = run(&["calibrate", s(&sim.join("setup.toml")), "--out", s(&tmp.path().join("out"))]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{what}: {}", describe(&o));
        assert!(!err.contains("panicked"), "{err}");
        for n in needles {
            assert!(err.contains(n), "{what}: `{n}` in {err}");
        }
    }
}

/// A URDF robot (the UR5) with terms named after its joints: `simulate` writes the
/// `dir.J` column, `calibrate` recovers the terms (compliance from the URDF's own masses)
/// and writes them under `[robot.joint_terms.J]`, which calibrates again; a missing
/// `dir.J` column and a bad term name exit 2 naming the file.
#[test]
fn urdf_terms_through_the_command_line() {
    let tmp = TempDir::new().unwrap();
    let urdf = Path::new(env!("CARGO_MANIFEST_DIR")).join("../loopcal-core/tests/data/models/ur5_robot.urdf");
    std::fs::copy(&urdf, tmp.path().join("ur5_robot.urdf")).unwrap();
    let text = |extra: &str| {
        format!(
            "[robot]\nurdf = \"ur5_robot.urdf\"\nbase_link = \"base_link\"\ntip_link = \"tool0\"\n\n\
             [robot.tool]\nxyz = [0.05, 0.02, 0.08]\n\n\
             [identify]\nparameters = \"auto\"\nextra = [{extra}]\n\n\
             [measurement]\nkind = \"position\"\nsigma = 2.0e-5\ndata = \"unused.csv\"\n"
        )
    };
    let nominal = tmp.path().join("nominal.toml");
    std::fs::write(&nominal, text("\"elbow_joint.backlash\", \"shoulder_lift_joint.compliance\"")).unwrap();
    let (sim, out, truth, r) = simulate_and_calibrate(&tmp, &nominal, "80", "5");
    let csv = std::fs::read_to_string(sim.join("calibration.csv")).unwrap();
    let header = csv.lines().next().unwrap().to_string();
    assert!(header.split(',').any(|h| h == "dir.elbow_joint"), "{header}");
    assert_recovered(&r, &truth, &["elbow_joint.backlash", "shoulder_lift_joint.compliance"], |t| {
        t != 0.0
    });
    let calibrated = std::fs::read_to_string(out.join("calibrated.toml")).unwrap();
    assert!(calibrated.contains("[robot.joint_terms.elbow_joint]"), "{calibrated}");
    assert!(out.join("calibrated.urdf").exists());
    let again = tmp.path().join("again");
    let o = run(&["calibrate", s(&out.join("calibrated.toml")), "--out", s(&again)]);
    assert!(matches!(o.status.code(), Some(0) | Some(1)), "{}", describe(&o));
    // No direction column: exit 2 naming the CSV, line 1 and the column.
    let cut: String = csv
        .lines()
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            let c = header.split(',').position(|h| h == "dir.elbow_joint").unwrap();
            cells
                .iter()
                .enumerate()
                .filter(|(i, _)| *i != c)
                .map(|(_, v)| *v)
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect::<Vec<_>>()
        .join("\n");
    std::fs::write(sim.join("calibration.csv"), cut + "\n").unwrap();
    let o = run(&["calibrate", s(&sim.join("setup.toml")), "--out", s(&tmp.path().join("bad"))]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    assert!(
        err.contains("calibration.csv") && err.contains("line 1") && err.contains("dir.elbow_joint"),
        "{err}"
    );
    // A term the joint cannot take.
    std::fs::write(&nominal, text("\"elbow_joint.ecc\"")).unwrap();
    refused(&nominal, "identify.extra[1]");
}
