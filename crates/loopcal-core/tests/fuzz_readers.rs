//! Fuzz harness of the readers (issue 12, "Hostile and messy input"): seeded proptest
//! mutations of the repository's own files, and generated files, fed to the setup TOML
//! reader, the measurement CSV reader, the candidate and target CSV readers, the mechanism
//! reader and the URDF reader. Properties: no panic, no hang (each case runs in its own
//! thread against a time budget), and every refusal is the crate's input error naming the
//! file and a line or a field. Allocation is capped per request (the global allocator
//! below), so a declared size that would allocate without bound aborts the binary.
//!
//! `cargo fuzz` (libFuzzer) needs a nightly toolchain, which this project's machines cannot
//! fetch: there are no cargo-fuzz targets, and this bounded, deterministic harness (fixed
//! seeds, fixed case counts) runs in `cargo test --release` instead.

mod fuzzing;
mod support;

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::{Path, PathBuf};

use fuzzing::guard::{guarded, READER_BUDGET};
use fuzzing::mutate::{apply_all, mutations, Mutation};
use fuzzing::{config, scratch, shape};
use loopcal_core::io::data::{self, Columns};
use loopcal_core::io::setup::{self, Setup};
use loopcal_core::io::units::Units;
use loopcal_core::io::{mechanism, plan, targets, urdf};
use loopcal_core::sim::{simulate, SimOptions};
use loopcal_core::Error;
use proptest::prelude::*;
use proptest::test_runner::{TestCaseError, TestRunner};

/// Largest single allocation allowed (bytes): the inputs are kilobytes, so a request this
/// large means a declared size was trusted; it aborts the test binary (a failure).
const MAX_ALLOCATION: usize = 256 << 20;

struct Capped;

// SAFETY: forwards to the system allocator, refusing (null) requests above the cap.
unsafe impl GlobalAlloc for Capped {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if layout.size() > MAX_ALLOCATION {
            return std::ptr::null_mut();
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if new_size > MAX_ALLOCATION {
            return std::ptr::null_mut();
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: Capped = Capped;

/// A reader's answer: accepted, or refused with an error of the right shape.
fn judge<T>(what: &str, r: Result<T, Error>, files: &[PathBuf]) -> Result<Option<T>, TestCaseError> {
    match r {
        Ok(v) => Ok(Some(v)),
        Err(e) => shape::check(&e, files)
            .map(|_| None)
            .map_err(|m| TestCaseError::fail(format!("{what}: {m}"))),
    }
}

/// `f` under the guard, a panic or hang failing the case.
fn run<T: Send + 'static>(what: &str, f: impl FnOnce() -> T + Send + 'static) -> Result<T, TestCaseError> {
    guarded(what, READER_BUDGET, f).map_err(TestCaseError::fail)
}

/// Runs `cases` cases of `test` over (seed index, mutations) from a fixed seed.
fn fuzz(cases: u32, seed: u64, seeds: usize, test: impl Fn(usize, &[Mutation]) -> Result<(), TestCaseError>) {
    let mut runner = TestRunner::new(config(cases, seed));
    runner
        .run(&(0..seeds, mutations(4)), |(k, ms)| test(k, &ms))
        .unwrap_or_else(|e| panic!("{e}"));
}

/// The first `rows` data rows of a CSV (header kept).
fn head(bytes: &[u8], rows: usize) -> Vec<u8> {
    let text = String::from_utf8_lossy(bytes);
    text.lines()
        .take(rows + 1)
        .map(|l| format!("{l}\n"))
        .collect::<String>()
        .into_bytes()
}

// ----- setup TOML -----------------------------------------------------------------------

/// Setup seeds: (name, text) with every relative path made absolute except the PUMA
/// example's data files, which sit beside the mutated copy.
fn setup_seeds(dir: &Path) -> Vec<Vec<u8>> {
    scratch::write(
        dir,
        "calibration.csv",
        &head(&scratch::read("examples/puma560/calibration.csv"), 20),
    );
    scratch::write(dir, "validation.csv", &head(&scratch::read("examples/puma560/validation.csv"), 8));
    let models = scratch::repo("crates/loopcal-core/tests/data/models");
    let real = scratch::repo("crates/loopcal-core/tests/data/real/tiago-qualisys");
    let fix = |path: &str| {
        let t = String::from_utf8(scratch::read(path)).unwrap();
        t.replace("\"../models/", &format!("\"{}/", models.display()))
            .replace("\"../../models/", &format!("\"{}/", models.display()))
            .replace("\"training_", &format!("\"{}/training_", real.display()))
            .replace("\"validation_", &format!("\"{}/validation_", real.display()))
            .into_bytes()
    };
    let mut seeds = vec![scratch::read("examples/puma560/setup.toml")];
    for f in [
        "panda_mdh_pose.toml",
        "puma560_dh.toml",
        "sarcos5_dh_cpa.toml",
        "ur5_mm_deg_gains.toml",
    ] {
        seeds.push(fix(&format!("crates/loopcal-core/tests/data/setups/{f}")));
    }
    seeds.push(fix("crates/loopcal-core/tests/data/real/tiago-qualisys/setup_offsets.toml"));
    seeds
}

/// Reads a setup file and its data; every refusal names the setup, a data file or the URDF.
fn read_setup(path: &Path) -> Result<(), TestCaseError> {
    let p = path.to_path_buf();
    let (loaded, data) = run("setup::load", move || {
        let s = setup::load(&p);
        let d = s.as_ref().ok().map(|s| s.load_data().map(|_| ()));
        (s, d)
    })?;
    // The setup, and the URDF files the seeds name (a URDF's own errors name it).
    let models = scratch::repo("crates/loopcal-core/tests/data/models");
    let mut files = vec![path.to_path_buf()];
    files.extend(std::fs::read_dir(&models).unwrap().map(|e| models.join(e.unwrap().file_name())));
    if let Ok(s) = &loaded {
        files.extend([Some(s.data.clone()), s.validation.clone(), s.urdf.clone()].into_iter().flatten());
    }
    if let Some(d) = data {
        judge("load_data", d, &files)?;
    }
    judge("setup::load", loaded.map(|_| ()), &files)?;
    Ok(())
}

#[test]
fn setup_reader_survives_mutations() {
    let dir = scratch::dir("setup");
    let seeds = setup_seeds(&dir);
    fuzz(2000, 0x5e7u64, seeds.len(), |k, ms| {
        let path = scratch::write(&dir, "setup.toml", &apply_all(&seeds[k], ms));
        read_setup(&path)
    });
}

/// A generated DH joint: each value a plain number or a hostile one.
fn joint_toml() -> impl Strategy<Value = String> {
    let value = prop_oneof![
        4 => (-2.0f64..2.0).prop_map(|v| format!("{v:?}")),
        1 => prop::sample::select(vec!["1e308", "-1e15", "nan", "inf", "-inf", "1e9", "0", "1e-320"]).prop_map(String::from),
    ];
    (
        prop::sample::select(vec!["revolute", "prismatic", "spherical"]),
        prop::collection::vec(value, 5),
        prop::option::of((-4.0f64..4.0, -4.0f64..4.0)),
    )
        .prop_map(|(t, v, lim)| {
            let mut s = format!(
                "[[robot.joints]]\ntype = \"{t}\"\na = {}\nalpha = {}\nd = {}\ntheta = {}\ngain = {}\n",
                v[0], v[1], v[2], v[3], v[4]
            );
            if let Some((lo, hi)) = lim {
                s += &format!("limits = [{lo:?}, {hi:?}]\n");
            }
            s
        })
}

/// A generated setup: units, a DH/MDH table of 0 to 8 joints, a kind and its noise.
fn setup_toml() -> impl Strategy<Value = String> {
    (
        prop::sample::select(vec!["m", "mm", "cm", "um", "km"]),
        prop::sample::select(vec!["rad", "deg", "grad"]),
        prop::sample::select(vec!["dh", "mdh", "xyz"]),
        prop::collection::vec(joint_toml(), 0..8),
        prop::sample::select(vec!["position", "pose", "distance", "plane", "ballbar", "line", "mixed", "nope"]),
        prop::sample::select(vec!["2.0e-5", "0", "-1", "nan", "1e308"]),
        prop::sample::select(vec!["[1]", "[1, 2]", "[0]", "[]", "[1000000000]", "[9223372036854775807]"]),
        prop::sample::select(vec!["200", "0", "18446744073709551615", "-1"]),
    )
        .prop_map(|(l, a, conv, joints, kind, sigma, markers, iters)| {
            format!(
                "[units]\nlength = \"{l}\"\nangle = \"{a}\"\n\n[robot]\nconvention = \"{conv}\"\n{}\n\
                 [measurement]\nkind = \"{kind}\"\nsigma = {sigma}\nsigma_angle = 1e-4\nmarkers = {markers}\ndata = \"calibration.csv\"\n\n\
                 [method]\nmax_iterations = {iters}\n",
                joints.join("\n")
            )
        })
}

#[test]
fn setup_reader_survives_generated_setups() {
    let dir = scratch::dir("setup-generated");
    scratch::write(
        &dir,
        "calibration.csv",
        &head(&scratch::read("examples/puma560/calibration.csv"), 5),
    );
    let mut runner = TestRunner::new(config(1000, 0x6e7));
    runner
        .run(&setup_toml(), |text| {
            let path = scratch::write(&dir, "setup.toml", text.as_bytes());
            read_setup(&path)
        })
        .unwrap_or_else(|e| panic!("{e}"));
}

// ----- measurement CSV ------------------------------------------------------------------

/// A setup parsed from text (its data files are not read).
fn setup_of(path: &str, edit: impl Fn(String) -> String) -> Setup {
    let text = edit(String::from_utf8(scratch::read(path)).unwrap());
    setup::parse(&text, &scratch::repo(path)).unwrap()
}

/// The PUMA tracker setup with one more block of `kind`: a mixed campaign.
fn puma_mixed(kind: &str) -> Setup {
    setup_of("crates/loopcal-core/tests/data/setups/puma560_dh.toml", |t| {
        support::tracker_and(&t, kind)
    })
}

/// CSV seeds: (columns, units, valid CSV text) of a position, a pose, a two-marker, a
/// mixed and a millimetre-and-degree campaign, a few rows each.
fn csv_seeds() -> Vec<(Columns, Units, Vec<u8>)> {
    let mut out = Vec::new();
    let puma = setup_of("examples/puma560/setup.toml", |t| t);
    out.push((
        puma.columns(),
        puma.units,
        head(&scratch::read("examples/puma560/calibration.csv"), 6),
    ));
    let two = setup_of("crates/loopcal-core/tests/data/setups/puma560_dh.toml", |t| {
        t.replace("data = \"unused.csv\"", "markers = [1, 2]\ndata = \"unused.csv\"")
            .replace("[robot.tool]", "[robot.tool2]\nxyz = [0.0, 0.05, 0.1]\n\n[robot.tool]")
    });
    let planes = puma_mixed("plane");
    let mm = setup_of("crates/loopcal-core/tests/data/setups/ur5_mm_deg_gains.toml", |t| t);
    let pose = setup_of("crates/loopcal-core/tests/data/setups/panda_mdh_pose.toml", |t| t);
    for s in [two, planes, mm, pose] {
        let sim = simulate(
            &s.spec,
            &SimOptions {
                poses: 6,
                validation_poses: 0,
                seed: 3,
                ..Default::default()
            },
        );
        let text = loopcal_core::io::campaign::csv_text(&s, &sim.calibration);
        out.push((s.columns(), s.units, text.into_bytes()));
    }
    out
}

#[test]
fn measurement_csv_reader_survives_mutations() {
    let dir = scratch::dir("csv");
    let seeds = csv_seeds();
    fuzz(5000, 0xc5f, seeds.len(), |k, ms| {
        let path = scratch::write(&dir, "data.csv", &apply_all(&seeds[k].2, ms));
        let (cols, units, p) = (seeds[k].0.clone(), seeds[k].1, path.clone());
        let r = run("data::load", move || data::load(&p, &cols, &units).map(|_| ()))?;
        judge("data::load", r, &[path]).map(|_| ())
    });
}

// ----- candidates and targets -----------------------------------------------------------

/// (setup, candidate CSV, target CSV) seeds: the PUMA (q columns, seeded pose targets) and
/// a mixed campaign (a `block` column).
fn plan_seeds() -> Vec<(Setup, Vec<u8>, Vec<u8>)> {
    let mut out = Vec::new();
    for s in [setup_of("examples/puma560/setup.toml", |t| t), puma_mixed("plane")] {
        let sim = simulate(
            &s.spec,
            &SimOptions {
                poses: 5,
                validation_poses: 0,
                seed: 4,
                ..Default::default()
            },
        );
        let configs: Vec<(usize, Vec<f64>)> = sim.calibration.iter().map(|p| (p.block, p.q.to_vec())).collect();
        let candidates = plan::targets_csv(&s, &configs);
        let mut t = String::from("id,x,y,z,qw,qx,qy,qz,q1,q2,q3,q4,q5,q6\n");
        for (i, p) in sim.calibration.iter().enumerate() {
            let q: Vec<String> = p.q.iter().map(|v| v.to_string()).collect();
            t += &format!(
                "t{i},0.5,0.1,{},0.7071067811865476,0,0.7071067811865476,0,{}\n",
                0.3 + 0.01 * i as f64,
                q.join(",")
            );
        }
        out.push((s, candidates.into_bytes(), t.into_bytes()));
    }
    out
}

#[test]
fn candidate_and_target_readers_survive_mutations() {
    let dir = scratch::dir("plan");
    let seeds = plan_seeds();
    fuzz(3000, 0x91a, seeds.len() * 2, |k, ms| {
        let (s, candidates, targets) = &seeds[k / 2];
        let s = s.clone();
        if k % 2 == 0 {
            let path = scratch::write(&dir, "candidates.csv", &apply_all(candidates, ms));
            let p = path.clone();
            let r = run("read_candidates", move || plan::read_candidates(&p, &s).map(|_| ()))?;
            judge("read_candidates", r, &[path]).map(|_| ())
        } else {
            let path = scratch::write(&dir, "targets.csv", &apply_all(targets, ms));
            let p = path.clone();
            let r = run("read_targets", move || targets::read_targets(&p, &s).map(|_| ()))?;
            judge("read_targets", r, &[path]).map(|_| ())
        }
    });
}

// ----- mechanism files ------------------------------------------------------------------

/// Reads a mechanism file and, when it is accepted, computes and describes its index.
fn read_mechanism(path: &Path) -> Result<(), TestCaseError> {
    let p = path.to_path_buf();
    let r = run("mechanism::load", move || {
        mechanism::load(&p).map(|m| {
            let idx = m.index();
            let _ = (idx.describe(), idx.min_poses(usize::MAX), idx.min_poses(30));
        })
    })?;
    judge("mechanism::load", r, &[path.to_path_buf()]).map(|_| ())
}

fn mechanism_seeds() -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    for dir in ["examples/mechanisms", "crates/loopcal-core/tests/data/mechanisms"] {
        let mut files: Vec<PathBuf> = std::fs::read_dir(scratch::repo(dir))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "toml"))
            .collect();
        files.sort();
        out.extend(files.iter().map(|p| std::fs::read(p).unwrap()));
    }
    assert!(out.len() > 20, "mechanism seeds missing: {}", out.len());
    out
}

#[test]
fn mechanism_reader_survives_mutations() {
    let dir = scratch::dir("mechanism");
    let seeds = mechanism_seeds();
    fuzz(3000, 0x3ec, seeds.len(), |k, ms| {
        read_mechanism(&scratch::write(&dir, "mechanism.toml", &apply_all(&seeds[k], ms)))
    });
}

/// A generated mechanism file: any space, link count (huge ones included), joints and
/// parameter count.
fn mechanism_toml() -> impl Strategy<Value = String> {
    let count = prop_oneof![
        4 => (0i64..8).prop_map(|v| v.to_string()),
        1 => prop::sample::select(vec!["1000000000", "4611686018427387904", "9223372036854775807", "-1", "1.5", "\"3\""]).prop_map(String::from),
    ];
    let joint = (
        prop::sample::select(vec![
            "revolute",
            "prismatic",
            "spherical",
            "universal",
            "cylindrical",
            "planar",
            "free",
            "rigid",
            "weld",
        ]),
        prop::option::of(0i64..8),
        (0i64..8, 0i64..8),
        prop_oneof![3 => (0i64..7).prop_map(|v| v.to_string()), 1 => Just("9223372036854775807".to_string())],
    )
        .prop_map(|(t, f, (a, b), s)| match f {
            Some(f) if f % 2 == 0 => format!("[[mechanism.joints]]\nfreedom = {f}\nbetween = [{a}, {b}]\nsensed = {s}\n"),
            _ => format!("[[mechanism.joints]]\ntype = \"{t}\"\nbetween = [{a}, {b}]\nsensed = {s}\n"),
        });
    (
        prop::sample::select(vec!["spatial", "planar", "spherical", "curved"]),
        count.clone(),
        prop::option::of(count),
        prop::collection::vec(joint, 0..10),
    )
        .prop_map(|(space, links, params, joints)| {
            let params = params.map(|p| format!("parameters = {p}\n")).unwrap_or_default();
            format!("[mechanism]\nspace = \"{space}\"\nlinks = {links}\n{params}\n{}", joints.join("\n"))
        })
}

#[test]
fn mechanism_reader_survives_generated_files() {
    let dir = scratch::dir("mechanism-generated");
    let mut runner = TestRunner::new(config(3000, 0x3ed));
    runner
        .run(&mechanism_toml(), |text| {
            read_mechanism(&scratch::write(&dir, "mechanism.toml", text.as_bytes()))
        })
        .unwrap_or_else(|e| panic!("{e}"));
}

// ----- URDF -----------------------------------------------------------------------------

/// URDF seeds: (file, base link, tip link).
const URDF_SEEDS: [(&str, &str, &str); 4] = [
    ("ur5_robot.urdf", "base_link", "tool0"),
    ("panda.urdf", "panda_link0", "panda_link8"),
    ("puma560_robot.urdf", "link1", "link7"),
    ("irb140.urdf", "base_link", "tool0"),
];

#[test]
fn urdf_reader_survives_mutations() {
    let dir = scratch::dir("urdf");
    let seeds: Vec<Vec<u8>> = URDF_SEEDS
        .iter()
        .map(|(f, _, _)| scratch::read(&format!("crates/loopcal-core/tests/data/models/{f}")))
        .collect();
    fuzz(2000, 0x0d4f, seeds.len(), |k, ms| {
        let path = scratch::write(&dir, "robot.urdf", &apply_all(&seeds[k], ms));
        let (_, base, tip) = URDF_SEEDS[k];
        let p = path.clone();
        let r = run("urdf::load_chain", move || {
            let chain = urdf::load_chain(&p, base, tip)?;
            // The calibrated copy of an accepted file: its origins moved a little.
            let origins: Vec<(String, [f64; 3], [f64; 3])> =
                chain.movable().map(|j| (j.name.clone(), j.xyz.map(|v| v + 1e-4), j.rpy)).collect();
            let text = std::fs::read_to_string(&p).expect("accepted, so UTF-8");
            urdf::write_calibrated(&text, &p, &origins).map(|_| ())
        })?;
        judge("urdf::load_chain", r, &[path]).map(|_| ())
    });
}
