//! What the command-line tests share: running the binary, describing what it did, and
//! reading the files it writes.
// Each test file compiles this module on its own and uses part of it.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

/// Runs `loopcal` with `args`.
pub fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_loopcal"))
        .args(args)
        .output()
        .expect("run loopcal")
}

/// The run's standard output as text.
pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The run's standard error as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Status and both output streams, for assertion messages.
pub fn describe(o: &Output) -> String {
    format!(
        "status {:?}\n--- stdout ---\n{}\n--- stderr ---\n{}",
        o.status.code(),
        stdout(o),
        stderr(o)
    )
}

/// Asserts the run exited with status 0.
pub fn assert_success(o: &Output) {
    assert_eq!(o.status.code(), Some(0), "{}", describe(o));
}

/// `loopcal simulate SETUP ARGS… --out OUT`, which must succeed.
pub fn simulate(setup: &Path, args: &[&str], out: &Path) {
    let mut all = vec!["simulate", s(setup)];
    all.extend_from_slice(args);
    all.extend_from_slice(&["--out", s(out)]);
    assert_success(&run(&all));
}

/// A path as an argument.
pub fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// A file of the repository by its path from the repository's root.
pub fn repo_file(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(path)
}

/// A text file's contents (the file is named if it cannot be read).
pub fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("cannot read {}: {e}", p.display()))
}

/// A JSON file's contents.
pub fn read_json(p: &Path) -> Value {
    serde_json::from_str(&read(p)).unwrap_or_else(|e| panic!("{} is not JSON: {e}", p.display()))
}

/// The entry of result.json's `parameters` named `name`.
pub fn parameter<'a>(result: &'a Value, name: &str) -> &'a Value {
    result["parameters"]
        .as_array()
        .expect("parameters array")
        .iter()
        .find(|p| p["name"] == name)
        .unwrap_or_else(|| panic!("{name} in result.json"))
}
