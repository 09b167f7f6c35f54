//! `loopcal bench`: time the whole calibration (registration, identifiability, solve,
//! covariance; no file I/O) of a simulated 6-DOF arm with position measurements and an
//! unknown base, for several campaign sizes, and the process's peak memory; with
//! `--monte-carlo R`, an R-run Monte Carlo of one campaign size on one thread and on every
//! core, and the speed-up.

use std::process::ExitCode;
use std::time::Instant;

use loopcal_core::calibrate::calibrate;
use loopcal_core::campaign::Campaign;
use loopcal_core::io::setup;
use loopcal_core::{sim, Error};

use crate::progress;

/// The bundled example's setup (a PUMA 560 with a laser tracker).
pub const EXAMPLE_SETUP: &str = include_str!("../../../examples/puma560/setup.toml");

/// Peak resident memory of this process (VmHWM), in MiB, where /proc tells it.
fn peak_memory_mib() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// Times an R-run Monte Carlo of a `poses`-pose campaign on one thread and on every core.
pub fn monte_carlo(poses: usize, runs: usize, quiet: bool) -> Result<ExitCode, Error> {
    let s = setup::parse(EXAMPLE_SETUP, std::path::Path::new("examples/puma560/setup.toml"))?;
    let opts = sim::SimOptions {
        poses,
        validation_poses: 50,
        seed: 42,
        ..Default::default()
    };
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut rows = Vec::new();
    for threads in [1, cores] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().map_err(|e| {
            Error::input(
                loopcal_core::Location::default().field("--monte-carlo"),
                format!("no thread pool: {e}"),
            )
        })?;
        let bar = progress::bar(runs as u64, "{bar:40} {pos}/{len} runs {msg}", quiet);
        bar.set_message(format!("{threads} thread(s)"));
        let t0 = Instant::now();
        let mc = pool.install(|| sim::monte_carlo(&s.spec, &opts, runs, &|| bar.inc(1)));
        bar.finish_and_clear();
        rows.push((threads, t0.elapsed().as_secs_f64(), mc.position_rms, mc.failed));
        if cores == 1 {
            break;
        }
    }
    println!("| runs | poses | threads | seconds | speed-up | accuracy RMS (um) | failed runs |");
    println!("|---:|---:|---:|---:|---:|---:|---:|");
    let one = rows[0].1;
    for (threads, t, acc, failed) in rows {
        println!(
            "| {runs} | {poses} | {threads} | {t:.2} | {:.2} | {:.3} | {failed} |",
            one / t,
            acc * 1e6
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// The pseudo-stage marked after each calibration: it ends the last stage, and the time
/// until the next calibration's first is no stage's.
const END: &str = "end";

/// Runs the benchmark and prints a table (and, with `stages`, each stage's median time).
pub fn run(sizes: &[usize], repeat: usize, stages: bool, quiet: bool) -> Result<ExitCode, Error> {
    let mut s = setup::parse(EXAMPLE_SETUP, std::path::Path::new("examples/puma560/setup.toml"))?;
    let clock = progress::StageClock::start();
    if stages {
        s.spec.options.progress = clock.observer();
    }
    let mut sorted = sizes.to_vec();
    sorted.sort_unstable();
    let bar = progress::bar((sorted.len() * repeat) as u64, "{bar:40} {pos}/{len} {msg}", quiet);
    let mut rows = Vec::new();
    for &n in &sorted {
        let opts = sim::SimOptions {
            poses: n,
            validation_poses: 0,
            seed: 42,
            ..Default::default()
        };
        let c = sim::simulate(&s.spec, &opts);
        let campaign = Campaign {
            poses: c.calibration,
            warnings: vec![],
            marker_fit: None,
        };
        bar.set_message(format!("{n} poses"));
        rows.push(time_calibrations(&s.spec, &campaign, None, repeat, &bar, &clock)?);
    }
    bar.finish_and_clear();
    print_rows(&rows, stages);
    Ok(ExitCode::SUCCESS)
}

/// `bench --setup`: the in-process calibration of a setup's own data (read once, validated
/// as `calibrate` does, no files written), the median of `repeat` runs.
pub fn run_setup(path: &std::path::Path, repeat: usize, stages: bool, quiet: bool) -> Result<ExitCode, Error> {
    let mut s = setup::load(path)?;
    let (calib, valid) = s.load_data()?;
    let clock = progress::StageClock::start();
    if stages {
        s.spec.options.progress = clock.observer();
    }
    let bar = progress::bar(repeat as u64, "{bar:40} {pos}/{len} {msg}", quiet);
    bar.set_message(format!("{}", path.display()));
    let row = time_calibrations(&s.spec, &calib, valid.as_ref(), repeat, &bar, &clock).map_err(|e| s.locate(e))?;
    bar.finish_and_clear();
    print_rows(&[row], stages);
    Ok(ExitCode::SUCCESS)
}

/// One size's figures: its median calibration and median stage times.
struct Timed {
    poses: usize,
    params: usize,
    iterations: usize,
    median: f64,
    memory: Option<f64>,
    stages: Vec<(String, f64)>,
}

/// The median of `repeat` in-process calibrations of `calib` (validated on `valid`), with
/// the median of each stage `clock` marks (when it is the spec's progress observer).
fn time_calibrations(
    spec: &loopcal_core::calibrate::Spec,
    calib: &Campaign,
    valid: Option<&Campaign>,
    repeat: usize,
    bar: &indicatif::ProgressBar,
    clock: &progress::StageClock,
) -> Result<Timed, Error> {
    let mut times = Vec::new();
    clock.clear();
    let (mut iterations, mut params) = (0, 0);
    for _ in 0..repeat {
        let t0 = Instant::now();
        let o = calibrate(spec, calib, valid)?;
        clock.mark(END);
        times.push(t0.elapsed().as_secs_f64());
        iterations = o.solve.iterations;
        params = o.free.len();
        bar.inc(1);
    }
    times.sort_by(f64::total_cmp);
    Ok(Timed {
        poses: calib.poses.len(),
        params,
        iterations,
        median: times[times.len() / 2],
        memory: peak_memory_mib(),
        stages: median_by_stage(&clock.durations().0),
    })
}

/// The table of `rows` (and, with `stages`, each size's stage medians).
fn print_rows(rows: &[Timed], stages: bool) {
    println!("| poses | parameters | iterations | whole calibration (ms) | per iteration (ms) | peak memory so far (MiB) |");
    println!("|---:|---:|---:|---:|---:|---:|");
    for r in rows {
        let mem = r.memory.map_or("n/a".to_string(), |m| format!("{m:.0}"));
        let per_iteration = r.median / r.iterations.max(1) as f64;
        println!(
            "| {} | {} | {} | {:.2} | {:.3} | {mem} |",
            r.poses,
            r.params,
            r.iterations,
            r.median * 1e3,
            per_iteration * 1e3
        );
    }
    if stages {
        for r in rows {
            println!();
            println!("| stage ({} poses) | median (ms) |", r.poses);
            println!("|---|---:|");
            for (name, t) in &r.stages {
                println!("| {name} | {:.3} |", t * 1e3);
            }
        }
    }
}

/// Per stage (in order of first appearance, named without its details, [`END`] left out),
/// the median of its durations in `times`.
fn median_by_stage(times: &[(String, f64)]) -> Vec<(String, f64)> {
    // "solving (26 parameters)" and its like: the stage's name without the details.
    let times: Vec<(&str, f64)> = times
        .iter()
        .filter(|(name, _)| name != END)
        .map(|(name, t)| (name.split(" (").next().unwrap_or(name), *t))
        .collect();
    let mut names: Vec<&str> = Vec::new();
    for &(name, _) in &times {
        if !names.contains(&name) {
            names.push(name);
        }
    }
    names
        .into_iter()
        .map(|name| {
            let mut v: Vec<f64> = times.iter().filter(|(n, _)| *n == name).map(|(_, t)| *t).collect();
            v.sort_by(f64::total_cmp);
            (name.to_string(), v[v.len() / 2])
        })
        .collect()
}
