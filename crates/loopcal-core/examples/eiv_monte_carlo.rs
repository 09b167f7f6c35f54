//! Errors in variables, the evidence: a seeded Monte Carlo of two PUMA 560 campaigns whose
//! joint encoders are noisier than the instrument (a 20 um laser tracker with 0.3 mrad
//! joint noise, some 15 times the tracker's at the arm's reach; a plane constraint
//! likewise; 150 poses), each calibrated by ordinary least squares (`lm`),
//! input-noise weighting (`weighted`) and the implicit loop method (`implicit-loop`, seed
//! 000, section 5.2), all with the a priori covariance (the stated sigmas trusted). Per
//! estimator: the scatter of the estimates about the truth relative to implicit-loop's
//! (geometric mean over the parameters), the bias (RMS over the parameters of the mean
//! error in Monte Carlo standard errors: about 1 without bias), the z-score RMS (error over
//! the reported std: 1 when the standard errors are honest) and the mean variance factor
//! chi^2 / dof. Campaigns the simulator cannot make usable (a plane it reached too rarely,
//! a listed parameter the rank test dropped) are drawn again. Then implicit-loop's time beside lm's on the 1000-pose benchmark campaign
//! (the bundled PUMA example) with the same joint noise, and on it measured at three
//! markers: weighted and implicit-loop with a row's markers tied (one whitening or
//! elimination per row) beside each marker's record weighted or eliminated on its own (the
//! records on lines of their own). Run with
//! `cargo run --release -p loopcal-core --example eiv_monte_carlo [RUNS [JOINT_SIGMA]]`
//! (default 40 runs, 3e-4 rad); exit status 1 when the tables do not show OLS scattering
//! more (x 1.1) with an understated spread (z RMS > 2) and honest errors-in-variables
//! estimators (z RMS 0.8-1.25).

use std::time::Instant;

use loopcal_core::calibrate::{calibrate, Outcome, Selection};
use loopcal_core::campaign::Campaign;
use loopcal_core::estimate::registry;
use loopcal_core::io::setup::{self, Setup};
use loopcal_core::sim::{simulate, SimOptions};

const ESTIMATORS: [&str; 3] = ["lm", "weighted", "implicit-loop"];
const JOINT_SIGMA: f64 = 3.0e-4;

fn joint_sigma() -> f64 {
    std::env::args().nth(2).and_then(|v| v.parse().ok()).unwrap_or(JOINT_SIGMA)
}

fn setup_of(kind: &str) -> Setup {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/setups");
    let text = std::fs::read_to_string(dir.join("puma560_dh.toml"))
        .expect("test setup")
        .replace("kind = \"position\"", &format!("kind = \"{kind}\""))
        .replace("joint_sigma = 0.0", &format!("joint_sigma = {:e}", joint_sigma()))
        + "\n[method]\ncovariance = \"a-priori\"\n";
    setup::parse(&text, &dir.join("eiv.toml")).expect("setup parses")
}

fn with_estimator(s: &Setup, name: &str) -> Setup {
    let mut s = s.clone();
    s.spec.options.estimator = registry::find(name).expect("estimator");
    s
}

/// One estimator's runs: per identified parameter the errors and reported stds, and the
/// variance factors.
#[derive(Default)]
struct Runs {
    errors: Vec<Vec<f64>>,
    std: Vec<Vec<f64>>,
    variance_factor: Vec<f64>,
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn campaign(kind: &str, planes: usize, runs: u64) -> Vec<Runs> {
    let s = setup_of(kind);
    let opts = |seed| SimOptions {
        poses: 150,
        planes,
        seed,
        ..Default::default()
    };
    let probe = calibrate(&s.spec, &Campaign::of(simulate(&s.spec, &opts(1)).calibration), None).expect("calibrates");
    let free: Vec<String> = probe.free.iter().map(|&k| probe.layout.params[k].name.clone()).collect();
    // The same parameters every run (the rank test could drop a weak one in some runs),
    // with the plane loop's scale reference, held at nominal (and not perturbed).
    let mut s = s;
    let reference = probe.unidentifiable.iter().filter(|u| u.reason.contains("scale reference"));
    let listed = free
        .iter()
        .cloned()
        .chain(reference.map(|u| probe.layout.params[u.index].name.clone()));
    s.spec.options.selection = Selection::List(listed.collect());
    let mut out: Vec<Runs> = ESTIMATORS.iter().map(|_| Runs::default()).collect();
    let (mut done, mut seed) = (0, 9000);
    while done < runs {
        seed += 1;
        let sim = simulate(
            &s.spec,
            &SimOptions {
                perturb_only: Some(free.clone()),
                ..opts(seed)
            },
        );
        let data = Campaign::of(sim.calibration.clone());
        // A campaign whose constraint geometry the poses do not determine (a plane the
        // simulator could reach only once) is drawn again.
        let Ok(fits) = ESTIMATORS
            .iter()
            .map(|name| calibrate(&with_estimator(&s, name).spec, &data, None))
            .collect::<Result<Vec<Outcome>, _>>()
        else {
            continue;
        };
        // (And one where the rank test dropped a listed parameter.)
        if fits.iter().any(|o| o.free.len() != free.len()) {
            continue;
        }
        done += 1;
        for (runs, o) in out.iter_mut().zip(fits) {
            if runs.errors.is_empty() {
                runs.errors = vec![Vec::new(); o.free.len()];
                runs.std = vec![Vec::new(); o.free.len()];
            }
            assert_eq!(o.free.len(), runs.errors.len(), "the same parameters every run");
            for (c, &k) in o.free.iter().enumerate() {
                runs.errors[c].push(o.estimate[k] - sim.truth[k]);
                runs.std[c].push(o.std[k]);
            }
            runs.variance_factor.push(o.covariance.variance_factor);
        }
    }
    out
}

/// Prints the Monte Carlo table of `kind`; returns whether it shows what it should (OLS
/// scatters more and understates its spread, the errors-in-variables estimators' z-score
/// RMS within 0.8-1.25).
fn table(kind: &str, planes: usize, runs: u64) -> bool {
    let t0 = Instant::now();
    let res = campaign(kind, planes, runs);
    let il = &res[2];
    println!(
        "\n{kind}, 150 poses, sigma 20 um, joint_sigma {} rad, {runs} runs ({:.1} s):\n",
        joint_sigma(),
        t0.elapsed().as_secs_f64()
    );
    println!("| estimator | scatter / implicit-loop's | bias (MC std errors, RMS) | z RMS | variance factor |");
    println!("|---|---:|---:|---:|---:|");
    let mut ok = true;
    for (e, name) in ESTIMATORS.iter().enumerate() {
        let r = &res[e];
        let n = r.errors.len();
        let ratio = (0..n).map(|c| (rms(&r.errors[c]) / rms(&il.errors[c])).ln()).sum::<f64>() / n as f64;
        let bias: Vec<f64> = (0..n)
            .map(|c| mean(&r.errors[c]) / (rms(&r.errors[c]) / (runs as f64).sqrt()))
            .collect();
        let z: Vec<f64> = (0..n)
            .flat_map(|c| r.errors[c].iter().zip(&r.std[c]).map(|(e, s)| e / s).collect::<Vec<_>>())
            .collect();
        println!(
            "| {name} | {:.2} | {:.2} | {:.2} | {:.2} |",
            ratio.exp(),
            rms(&bias),
            rms(&z),
            mean(&r.variance_factor)
        );
        ok &= match *name {
            "lm" => ratio.exp() > 1.1 && rms(&z) > 2.0,
            _ => rms(&z) > 0.8 && rms(&z) < 1.25,
        };
    }
    ok
}

/// Median of `k` timings of calibrating `data` with `s`.
fn time(s: &Setup, data: &Campaign, k: usize) -> (f64, usize) {
    let mut t = Vec::new();
    let mut iterations = 0;
    for _ in 0..k {
        let t0 = Instant::now();
        let o = calibrate(&s.spec, data, None).expect("calibrates");
        t.push(t0.elapsed().as_secs_f64() * 1e3);
        iterations = o.solve.iterations;
    }
    t.sort_by(f64::total_cmp);
    (t[k / 2], iterations)
}

fn main() -> std::process::ExitCode {
    let runs: u64 = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(40);
    let ok = table("position", 0, runs) & table("plane", 3, runs);
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/puma560/setup.toml");
    let mut s = setup::load(&path).expect("bundled example");
    s.spec.joint_sigma = vec![joint_sigma(); s.spec.joint_sigma.len()];
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: 1000,
            seed: 42,
            ..Default::default()
        },
    );
    let data = Campaign::of(sim.calibration);
    println!(
        "\n1000-pose benchmark campaign (bundled PUMA example, joint_sigma {} rad), whole calibration, median of 5:\n",
        joint_sigma()
    );
    println!("| estimator | time (ms) | iterations | x lm |");
    println!("|---|---:|---:|---:|");
    let mut lm = f64::NAN;
    for name in ESTIMATORS {
        let (t, it) = time(&with_estimator(&s, name), &data, 5);
        if name == "lm" {
            lm = t;
        }
        println!("| {name} | {t:.1} | {it} | {:.2} |", t / lm);
    }
    markers_benchmark(&path);
    if ok {
        std::process::ExitCode::SUCCESS
    } else {
        eprintln!("the Monte Carlo does not show what it should (see the tables)");
        std::process::ExitCode::FAILURE
    }
}

/// The benchmark campaign measured at three markers (1000 rows, 3000 records): lm, and
/// weighted and implicit-loop with each row's markers tied (one unit per row), and untied
/// (each record on its own line).
fn markers_benchmark(path: &std::path::Path) {
    use loopcal_core::campaign::PoseRecord;
    let text = std::fs::read_to_string(path)
        .expect("bundled example")
        .replace("data = \"calibration.csv\"", "markers = [1, 2, 3]\ndata = \"calibration.csv\"")
        .replace(
            "[robot.tool]",
            "[robot.tool2]\nxyz = [0.0, 0.08, 0.1]\n\n[robot.tool3]\nxyz = [0.07, -0.05, 0.12]\n\n[robot.tool]",
        );
    let mut s = setup::parse(&text, path).expect("three-marker setup");
    s.spec.joint_sigma = vec![joint_sigma(); s.spec.joint_sigma.len()];
    let sim = simulate(
        &s.spec,
        &SimOptions {
            poses: 1000,
            seed: 42,
            ..Default::default()
        },
    );
    let untied: Vec<PoseRecord> = sim
        .calibration
        .iter()
        .map(|p| PoseRecord {
            line: p.line * 4 + p.tool as u32,
            ..p.clone()
        })
        .collect();
    println!("\nThe same campaign at three markers (1000 rows, 3000 records), median of 5:\n");
    println!("| estimator | time (ms) | iterations | x lm |");
    println!("|---|---:|---:|---:|");
    let tied = Campaign::of(sim.calibration);
    let (lm, it) = time(&with_estimator(&s, "lm"), &tied, 5);
    println!("| lm | {lm:.1} | {it} | 1.00 |");
    let untied = Campaign::of(untied);
    for estimator in ["weighted", "implicit-loop"] {
        let e = with_estimator(&s, estimator);
        for (how, data) in [("tied", &tied), ("untied", &untied)] {
            let (t, it) = time(&e, data, 5);
            println!("| {estimator}, {how} | {t:.1} | {it} | {:.2} |", t / lm);
        }
    }
}
