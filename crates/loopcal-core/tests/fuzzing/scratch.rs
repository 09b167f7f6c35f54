//! Scratch folders for mutated files (one per test, under the system's temporary folder).

use std::path::{Path, PathBuf};

/// A fresh folder `loopcal-fuzz-<pid>-<name>` in the temporary folder.
pub fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("loopcal-fuzz-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch folder");
    d
}

/// Writes `bytes` to `dir/name` and returns the path.
pub fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).expect("scratch file");
    p
}

/// A file of the repository, by path from its root.
pub fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(path)
}

/// The bytes of a repository file.
pub fn read(path: &str) -> Vec<u8> {
    std::fs::read(repo(path)).unwrap_or_else(|e| panic!("{path}: {e}"))
}
