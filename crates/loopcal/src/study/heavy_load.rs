//! `loopcal study heavy-load`: the whole study of seed 002 (Wang, Xie, Jiang, He, Chen
//! 2024) on the simulated heavy-load arm of `loopcal_core::planar::sim`: sensitivity
//! (Figures 5-8), patterns (Figures 9, 15), global and local calibration validated on the
//! paper's circles (Tables II and IV), servo rounding (Figures 19-20, Table V),
//! repeatability (equation 20) and feedforward (Figures 24-25, Table VI).
//!
//! Identification is pluggable: every entry of [`estimators`] is a function from the
//! calibration poses to the six error sources, and the calibration tables get one row per
//! estimator: `lm` (the core's Levenberg–Marquardt on the six sources, reflector offset as
//! a 2-vector) and `aco` (the paper's ant colony, the core's `aco` estimator through the
//! whole calibration pipeline on a `planar3` setup).

use std::f64::consts::PI;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use clap::Args;
use loopcal_core::io::output::write_file;
use loopcal_core::planar::identify::{identify_lm, sum_of_distances, Pose};
use loopcal_core::planar::repeat::{correlation, feedforward, mean_points};
use loopcal_core::planar::sensitivity::{global_coefficients, linspace, mu, mu_grid, MuGrid, Workspace};
use loopcal_core::planar::servo::{stats, sweep, trajectory_error, Circle, ErrorStats, Rounding, SweepRow};
use loopcal_core::planar::sim::HeavyArm;
use loopcal_core::planar::{patterns, Arm, ERROR_NAMES};
use loopcal_core::Error;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Value};

use crate::plots::{self, Line, BLUE, ORANGE, RED};

/// Options of `study heavy-load`.
#[derive(Args)]
pub struct HeavyLoadArgs {
    /// Seed of the simulated arm and of every run.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output folder (created if missing).
    #[arg(long, default_value = "out/study-heavy-load")]
    out: PathBuf,
    /// Print study.json on stdout (instead of the summary).
    #[arg(long)]
    json: bool,
    /// Small grids (mu 24 x 24, coarse dT sweep) for a fast check; the paper's settings
    /// otherwise.
    #[arg(long)]
    quick: bool,
    /// Ants of the `aco` colony (the paper's 10,000; --quick: at most 1,000).
    #[arg(long, default_value_t = 10_000)]
    ants: usize,
    /// Iterations of the `aco` colony (the paper's 1,000; --quick: at most 100).
    #[arg(long, default_value_t = 1_000)]
    iterations: usize,
}

/// The colony of a quick run: (ants, iterations).
const QUICK_COLONY: (usize, usize) = (1000, 100);

/// An identification method: the six error sources ([`ERROR_NAMES`] order) of the arm with
/// the given nominal lengths from calibration poses.
pub type Estimator = Box<dyn Fn([f64; 3], &[Pose]) -> Result<[f64; 6], Error> + Sync>;

/// The estimator whose models the feedforward figures and the comparison with the paper use.
const FIRST: &str = "lm";

fn lm(lengths: [f64; 3], poses: &[Pose]) -> Result<[f64; 6], Error> {
    identify_lm(lengths, poses).map(|i| i.errors)
}

/// The estimators the study compares: `lm` first (least squares), `lm-distance` (the
/// core's `lm` with `loss = "distance"`: the paper's objective, the sum of distances,
/// by reweighting) and the paper's ant colony with `ants` ants for `iterations`
/// iterations (seeded by `seed`), both through the whole calibration pipeline.
pub fn estimators(ants: usize, iterations: usize, sigma: f64, seed: u64, quiet: bool) -> Vec<(&'static str, Estimator)> {
    let colony = format!("estimator = \"aco\"\nants = {ants}\niterations = {iterations}\nseed = {seed}");
    vec![
        (FIRST, Box::new(lm)),
        (
            "lm-distance",
            Box::new(move |lengths, poses| pipeline(lengths, poses, sigma, "estimator = \"lm\"\nloss = \"distance\"", quiet)),
        ),
        (
            "aco",
            Box::new(move |lengths, poses| pipeline(lengths, poses, sigma, &colony, quiet)),
        ),
    ]
}

/// The six sources by the core's calibration of a `planar3` setup (tracker noise `sigma`,
/// the tracker in the arm's frame, `auto` identifiability: a local pattern's unobservable
/// sources stay 0) with `method` as its `[method]` table (seed 002, section 4.2).
fn pipeline(lengths: [f64; 3], poses: &[Pose], sigma: f64, method: &str, quiet: bool) -> Result<[f64; 6], Error> {
    use loopcal_core::campaign::{Campaign, PoseRecord, Reading};
    let text = format!(
        "[robot]\nmodel = \"planar3\"\nlengths = [{}, {}, {}]\n[robot.base]\nxyz = [0.0, 0.0, 0.0]\nrpy = [0.0, 0.0, 0.0]\n\
         [measurement]\nkind = \"position\"\nsigma = {sigma:e}\ndata = \"poses.csv\"\n\
         [identify]\nparameters = \"auto\"\nfixed = [\"base.x\", \"base.y\", \"base.yaw\"]\n\
         [method]\n{method}\n",
        lengths[0], lengths[1], lengths[2]
    );
    let mut s = loopcal_core::io::setup::parse(&text, std::path::Path::new("study heavy-load"))?;
    let records: Vec<PoseRecord> = poses
        .iter()
        .enumerate()
        .map(|(i, p)| PoseRecord::new((i + 1).to_string(), 0, p.theta.as_slice(), Reading::new(p.measured.to_vec())))
        .collect();
    let spinner = crate::progress::spinner(quiet);
    s.spec.options.progress = crate::progress::stages(&spinner);
    let o = loopcal_core::calibrate::calibrate(&s.spec, &Campaign::of(records), None);
    spinner.finish_and_clear();
    let o = o?;
    let mut errors = [0.0; 6];
    for (e, name) in errors.iter_mut().zip(ERROR_NAMES) {
        let k = o
            .layout
            .params
            .iter()
            .position(|p| p.name == name)
            .ok_or_else(|| Error::input(loopcal_core::Location::default().field(name), "the aco fit has no such parameter"))?;
        *e = o.estimate[k];
    }
    Ok(errors)
}

/// The paper's arm (section 3.3): l1 = l2 = 0.3 m, l3 = 0.
const LENGTHS: [f64; 3] = [0.3, 0.3, 0.0];
/// The folded home pose at the origin, where every run starts and every calibration point
/// is visited from.
const HOME: [f64; 3] = [0.0, PI, 0.0];
/// Points per validation trajectory (dT = 0.1 s at 6 rpm, the paper's p1..p100).
const NODES: usize = 100;
/// The paper's error settings of Figures 5-7: (length error m, angle error rad). Figure
/// 7's caption says 0.01 rad, its text 0.001 rad; the text is used.
const SETTINGS: [(f64, f64); 3] = [(1e-3, 1e-3), (1e-3, 1e-2), (1e-4, 1e-3)];
/// The paper's validation circles of Table II (centre, radius) and its local one (Table IV).
const GLOBAL_CIRCLES: [([f64; 2], f64); 4] = [([0.3, 0.0], 0.2), ([0.0, 0.3], 0.2), ([-0.3, 0.0], 0.2), ([0.0, -0.3], 0.2)];
const LOCAL_CIRCLE: ([f64; 2], f64) = ([0.0, 0.3], 0.3);
/// Section 5.5's feedforward circle.
const FF_CIRCLE: ([f64; 2], f64) = ([0.3, 0.0], 0.3);
/// Feedforward coefficients of Figure 24 (k > 1 overcompensates).
const KS: [f64; 4] = [0.0, 0.5, 1.0, 1.5];
/// Earlier runs averaged for the feedforward.
const EARLIER_RUNS: usize = 3;
/// The paper's reductions of the mean error: global (conclusions; Table II averages
/// 44.1 %), local (Table IV), feedforward without calibration (conclusions).
const PAPER_REDUCTION: [(&str, f64); 3] = [
    ("global calibration", 45.6),
    ("local calibration", 65.8),
    ("feedforward (k = 1, no calibration)", 77.9),
];

/// Grid sizes.
struct Sizes {
    mu: usize,
    mu_cells: usize,
    sens_cells: usize,
    intervals: Vec<usize>,
    samples: usize,
}

impl Sizes {
    fn new(quick: bool) -> Self {
        if quick {
            Sizes {
                mu: 24,
                mu_cells: 16,
                sens_cells: 40,
                intervals: vec![10, 20, 50, 100, 200, 500, 1000],
                samples: 2001,
            }
        } else {
            Sizes {
                mu: 500,
                mu_cells: 41,
                sens_cells: 101,
                intervals: (10..=1000).collect(),
                samples: 10_001,
            }
        }
    }
}

/// Commands for `targets` by `model`'s inverse kinematics, each the solution nearest the
/// previous command (the paper's rule, section 4.3), from `HOME`; the origin is the home
/// pose; targets the model cannot reach are moved to the nearest point it reaches. Returns
/// the commands and how many targets were moved.
fn command_path(model: &Arm, targets: &[[f64; 2]]) -> (Vec<[f64; 3]>, usize) {
    let mut prev = HOME;
    let mut moved = 0;
    let cmds = targets
        .iter()
        .map(|t| {
            let q = if t[0] == 0.0 && t[1] == 0.0 && model.errors == [0.0; 6] {
                HOME
            } else {
                let (q, m) = model.ik_from_clamped(*t, prev, 0.0);
                moved += m as usize;
                q
            };
            prev = q;
            q
        })
        .collect();
    (cmds, moved)
}

/// Distances of `measured` from `targets`.
fn misses(measured: &[[f64; 2]], targets: &[[f64; 2]]) -> Vec<f64> {
    measured
        .iter()
        .zip(targets)
        .map(|(m, t)| (m[0] - t[0]).hypot(m[1] - t[1]))
        .collect()
}

fn reduction(before: f64, after: f64) -> f64 {
    100.0 * (before - after) / before
}

/// One identification.
struct Calibration {
    label: String,
    estimator: &'static str,
    errors: [f64; 6],
    /// Equation 11 at zero errors and at the estimate, and the estimate's share on the
    /// targets and on the origin visits.
    objective: (f64, f64, f64, f64),
    points: usize,
    seconds: f64,
}

/// Calibrates on `targets` visited from the origin. A global pattern's commands are each
/// target's solution nearest the home pose; a local pattern (`along`) takes the commands
/// the trajectory itself uses (each nearest the previous point's), so that the
/// calibration sees the configurations of the motion it is for.
fn calibrate(
    arm: &HeavyArm,
    label: &str,
    targets: &[[f64; 2]],
    along: bool,
    seed: u64,
    estimator: &(&'static str, Estimator),
) -> Result<Calibration, Error> {
    let nominal = Arm::nominal(LENGTHS);
    let cmds: Vec<[f64; 3]> = if along {
        command_path(&nominal, targets).0.into_iter().flat_map(|c| [HOME, c]).collect()
    } else {
        command_path(&nominal, &patterns::from_origin(targets)).0
    };
    let measured = arm.run(HOME, &cmds, &mut ChaCha8Rng::seed_from_u64(seed));
    let poses: Vec<Pose> = cmds.iter().zip(&measured).map(|(c, m)| Pose { theta: *c, measured: *m }).collect();
    let t0 = Instant::now();
    let errors = (estimator.1)(LENGTHS, &poses)?;
    let seconds = t0.elapsed().as_secs_f64();
    let origins: Vec<Pose> = poses.iter().step_by(2).copied().collect();
    let points: Vec<Pose> = poses.iter().skip(1).step_by(2).copied().collect();
    Ok(Calibration {
        label: label.into(),
        estimator: estimator.0,
        errors,
        objective: (
            sum_of_distances(LENGTHS, [0.0; 6], &poses),
            sum_of_distances(LENGTHS, errors, &poses),
            sum_of_distances(LENGTHS, errors, &points),
            sum_of_distances(LENGTHS, errors, &origins),
        ),
        points: poses.len(),
        seconds,
    })
}

/// A validation run of `model`'s commands along a circle: errors per point.
fn trajectory_run(arm: &HeavyArm, model: &Arm, circle: ([f64; 2], f64), seed: u64) -> Result<(Vec<f64>, usize), Error> {
    let targets = patterns::trajectory(circle.0, circle.1, NODES)?;
    let (cmds, moved) = command_path(model, &targets);
    let measured = arm.run(HOME, &cmds, &mut ChaCha8Rng::seed_from_u64(seed));
    Ok((misses(&measured, &targets), moved))
}

/// Mean and standard deviation of a run's errors.
fn ms(e: &[f64]) -> ErrorStats {
    stats(e)
}

/// One row of Table VI: a calibration, a coefficient and the run's errors.
struct FfRow {
    calibration: String,
    k: f64,
    errors: Vec<f64>,
}

/// Runs the study.
pub fn run(a: &HeavyLoadArgs, quiet: bool) -> Result<ExitCode, Error> {
    crate::commands::writable_dir(&a.out)?;
    let sizes = Sizes::new(a.quick);
    let arm = HeavyArm::new(LENGTHS, a.seed);
    let nominal = Arm::nominal(LENGTHS);
    let seed = a.seed.wrapping_mul(1_000_003);

    // Sensitivity (Figures 5-7) and mu (Figure 8).
    let ws = Workspace::paper(sizes.sens_cells);
    let sens: Vec<[[f64; 6]; 2]> = SETTINGS
        .iter()
        .map(|&(l, t)| global_coefficients(LENGTHS, &ws, &[l, l, l, t, t, t]))
        .collect();
    let bar = crate::progress::bar(sizes.mu as u64, "{bar:40} {pos}/{len} rows of the mu grid {elapsed}", quiet);
    let t0 = Instant::now();
    let grid = mu_grid(
        LENGTHS,
        &Workspace::paper(sizes.mu_cells),
        &linspace(1e-4, 2e-3, sizes.mu),
        &linspace(1e-3, 2e-2, sizes.mu),
        &|| bar.inc(1),
    );
    bar.finish_and_clear();
    let mu_seconds = t0.elapsed().as_secs_f64();

    // Patterns.
    let concentric = patterns::concentric(0.6, 0.05, 20f64.to_radians())?;
    let chessboard = patterns::chessboard(0.6, 0.1)?;
    let triangle = patterns::triangle(0.6, 0.1)?;
    let local_pattern = patterns::trajectory(LOCAL_CIRCLE.0, LOCAL_CIRCLE.1, NODES)?;
    let ff_pattern = patterns::trajectory(FF_CIRCLE.0, FF_CIRCLE.1, NODES)?;

    // Calibrations, one set per estimator.
    let mut calibrations = Vec::new();
    let (ants, iterations) = if a.quick {
        (QUICK_COLONY.0.min(a.ants), QUICK_COLONY.1.min(a.iterations))
    } else {
        (a.ants, a.iterations)
    };
    let estimators = estimators(ants, iterations, arm.tracker_noise, seed, quiet);
    for est in &estimators {
        calibrations.push(calibrate(
            &arm,
            "global (concentric, 216 targets)",
            &concentric,
            false,
            seed + 1,
            est,
        )?);
        calibrations.push(calibrate(
            &arm,
            "local (circle (0, 0.3), r 0.3 m)",
            &local_pattern,
            true,
            seed + 2,
            est,
        )?);
        calibrations.push(calibrate(
            &arm,
            "local (circle (0.3, 0), r 0.3 m)",
            &ff_pattern,
            true,
            seed + 3,
            est,
        )?);
    }
    let model = |c: &Calibration| Arm::with_errors(LENGTHS, c.errors);

    // Table II: global calibration on the four circles (first estimator's model per row
    // group; every estimator gets its own rows).
    let mut table2 = Vec::new();
    for (e, &(name, _)) in estimators.iter().enumerate() {
        let global = model(&calibrations[3 * e]);
        for (i, &circle) in GLOBAL_CIRCLES.iter().enumerate() {
            let (orig, _) = trajectory_run(&arm, &nominal, circle, seed + 10 + i as u64)?;
            let (cal, moved) = trajectory_run(&arm, &global, circle, seed + 20 + i as u64)?;
            table2.push((name, circle, ms(&orig), ms(&cal), moved, orig, cal));
        }
    }
    // Table IV: original, global and local on the local circle.
    let mut table4 = Vec::new();
    for (e, &(name, _)) in estimators.iter().enumerate() {
        let (orig, _) = trajectory_run(&arm, &nominal, LOCAL_CIRCLE, seed + 30)?;
        let (glob, mg) = trajectory_run(&arm, &model(&calibrations[3 * e]), LOCAL_CIRCLE, seed + 31)?;
        let (loc, ml) = trajectory_run(&arm, &model(&calibrations[3 * e + 1]), LOCAL_CIRCLE, seed + 32)?;
        table4.push((name, vec![("original", orig, 0), ("global", glob, mg), ("local", loc, ml)]));
    }

    // Servo rounding (Table V, Figures 19-20): the paper's example on the nominal arm.
    let circle = Circle::paper();
    let servo = arm.servo;
    let example: Vec<(Rounding, Vec<f64>)> = [Rounding::None, Rounding::PerInterval, Rounding::CarriedOver]
        .into_iter()
        .map(|r| trajectory_error(&nominal, &circle, 100, sizes.samples, &servo, r).map(|e| (r, e)))
        .collect::<Result<_, _>>()?;
    let t0 = Instant::now();
    let swept = sweep(&nominal, &circle, &sizes.intervals, sizes.samples, &servo)?;
    let sweep_seconds = t0.elapsed().as_secs_f64();
    let best = swept
        .iter()
        .cloned()
        .min_by(|a, b| a.rounded.total_cmp(&b.rounded))
        .expect("a sweep row");

    // Repeatability (equation 20) on the paper's circle (0.3, 0), r 0.2.
    let rep_targets = patterns::trajectory([0.3, 0.0], 0.2, NODES)?;
    let (rep_cmds, _) = command_path(&nominal, &rep_targets);
    let runs: Vec<Vec<[f64; 2]>> = (0..2)
        .map(|k| arm.run(HOME, &rep_cmds, &mut ChaCha8Rng::seed_from_u64(seed + 40 + k)))
        .collect();
    let systematic = arm.systematic(HOME, &rep_cmds);
    let e1 = misses(&runs[0], &rep_targets);
    let e2 = misses(&runs[1], &rep_targets);
    let comp = |run: &[[f64; 2]], k: usize, base: &[[f64; 2]]| -> Vec<f64> { run.iter().zip(base).map(|(m, t)| m[k] - t[k]).collect() };
    let r_mag = correlation(&e1, &e2);
    let r_x = correlation(&comp(&runs[0], 0, &rep_targets), &comp(&runs[1], 0, &rep_targets));
    let r_y = correlation(&comp(&runs[0], 1, &rep_targets), &comp(&runs[1], 1, &rep_targets));
    let r_random = correlation(&comp(&runs[0], 0, &systematic), &comp(&runs[1], 0, &systematic));

    // Feedforward (Table VI, Figures 24-25) on section 5.5's circle.
    let mut table6: Vec<FfRow> = Vec::new();
    let ff_models: Vec<(String, Arm)> = {
        let mut v = vec![("none".to_string(), nominal)];
        for (e, &(name, _)) in estimators.iter().enumerate() {
            v.push((format!("global ({name})"), model(&calibrations[3 * e])));
            v.push((format!("local ({name})"), model(&calibrations[3 * e + 2])));
        }
        v
    };
    for (m, (label, mdl)) in ff_models.iter().enumerate() {
        let (cmds, _) = command_path(mdl, &ff_pattern);
        let earlier: Vec<Vec<[f64; 2]>> = (0..EARLIER_RUNS)
            .map(|k| arm.run(HOME, &cmds, &mut ChaCha8Rng::seed_from_u64(seed + 100 + 10 * m as u64 + k as u64)))
            .collect();
        let avg = mean_points(&earlier);
        for (j, &k) in KS.iter().enumerate() {
            let ff = feedforward(mdl, &cmds, &avg, k);
            let measured = arm.run(
                HOME,
                &ff.commands,
                &mut ChaCha8Rng::seed_from_u64(seed + 200 + 10 * m as u64 + j as u64),
            );
            table6.push(FfRow {
                calibration: label.clone(),
                k,
                errors: misses(&measured, &ff_pattern),
            });
        }
    }

    // Reductions compared with the paper (first estimator).
    let global_red = table2
        .iter()
        .filter(|r| r.0 == FIRST)
        .map(|r| reduction(r.2.mean, r.3.mean))
        .sum::<f64>()
        / GLOBAL_CIRCLES.len() as f64;
    let t4 = &table4[0].1;
    let local_red = reduction(ms(&t4[0].1).mean, ms(&t4[2].1).mean);
    let ff_none0 = ms(&table6.iter().find(|r| r.calibration == "none" && r.k == 0.0).expect("k = 0").errors).mean;
    let ff_none1 = ms(&table6.iter().find(|r| r.calibration == "none" && r.k == 1.0).expect("k = 1").errors).mean;
    let ff_red = reduction(ff_none0, ff_none1);
    let ours = [global_red, local_red, ff_red];

    let study = Study {
        a,
        sizes: &sizes,
        arm: &arm,
        sens: &sens,
        grid: &grid,
        mu_seconds,
        patterns: [&concentric, &chessboard, &triangle, &local_pattern],
        calibrations: &calibrations,
        table2: &table2,
        table4: &table4,
        example: &example,
        swept: &swept,
        best,
        sweep_seconds,
        repeat: (r_mag, r_x, r_y, r_random, &e1, &e2),
        table6: &table6,
        ours,
        colony: format!(
            "{ants} ants, {iterations} iterations{}",
            if (ants, iterations) == (10_000, 1_000) {
                ", the paper's settings"
            } else {
                ""
            }
        ),
    };
    let json = study.json();
    let page = a.out.join("report.html");
    write_file(&page, &study.html())?;
    let file = a.out.join("study.json");
    let text = serde_json::to_string_pretty(&json).expect("JSON");
    write_file(&file, &text)?;
    if a.json {
        println!("{text}");
    } else if !quiet {
        println!("{}", study.summary());
    }
    if !quiet {
        eprintln!("wrote {} and {}", page.display(), file.display());
    }
    Ok(ExitCode::SUCCESS)
}

type Table2Row = (&'static str, ([f64; 2], f64), ErrorStats, ErrorStats, usize, Vec<f64>, Vec<f64>);
/// Equation 20's coefficients (error size, x, y, random part in x) and the two runs' errors.
type Repeat<'a> = (Option<f64>, Option<f64>, Option<f64>, Option<f64>, &'a [f64], &'a [f64]);
type Table4 = (&'static str, Vec<(&'static str, Vec<f64>, usize)>);

/// Everything the study measured, for the report, the JSON and the summary.
struct Study<'a> {
    a: &'a HeavyLoadArgs,
    sizes: &'a Sizes,
    arm: &'a HeavyArm,
    sens: &'a [[[f64; 6]; 2]],
    grid: &'a MuGrid,
    mu_seconds: f64,
    patterns: [&'a Vec<[f64; 2]>; 4],
    calibrations: &'a [Calibration],
    table2: &'a [Table2Row],
    table4: &'a [Table4],
    example: &'a [(Rounding, Vec<f64>)],
    swept: &'a [SweepRow],
    best: SweepRow,
    sweep_seconds: f64,
    repeat: Repeat<'a>,
    table6: &'a [FfRow],
    ours: [f64; 3],
    /// The colony's size, in words.
    colony: String,
}

fn named(v: &[f64; 6]) -> Value {
    Value::Object(ERROR_NAMES.iter().zip(v).map(|(n, x)| (n.to_string(), json!(x))).collect())
}

fn st(s: &ErrorStats) -> Value {
    json!({"mean_m": s.mean, "std_m": s.std, "max_m": s.max})
}

fn rounding_name(r: Rounding) -> &'static str {
    match r {
        Rounding::None => "no rounding",
        Rounding::PerInterval => "rounded per interval",
        Rounding::CarriedOver => "rounding carried over",
    }
}

/// mm with three decimals.
fn mm(v: f64) -> String {
    if v.is_finite() {
        format!("{:.4}", v * 1e3)
    } else {
        "-".into()
    }
}

fn pct(v: f64) -> String {
    format!("{v:.1}")
}

fn opt(v: Option<f64>) -> String {
    v.map_or("-".into(), |r| format!("{r:.4}"))
}

impl Study<'_> {
    /// Every `stride`-th row and column of a mu grid, at most 100 per side.
    fn thinned(&self, v: &[f64]) -> (usize, Vec<Vec<f64>>) {
        let n = self.grid.dth.len();
        let stride = n.div_ceil(100).max(1);
        let rows = (0..self.grid.dl.len())
            .step_by(stride)
            .map(|i| (0..n).step_by(stride).map(|j| v[i * n + j]).collect())
            .collect();
        (stride, rows)
    }

    fn json(&self) -> Value {
        let (stride, mx) = self.thinned(&self.grid.mu_x);
        let (_, my) = self.thinned(&self.grid.mu_y);
        let finite = |v: &[f64]| {
            v.iter()
                .cloned()
                .filter(|x| x.is_finite())
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)))
        };
        let (minx, maxx) = finite(&self.grid.mu_x);
        let (miny, maxy) = finite(&self.grid.mu_y);
        json!({
            "study": "heavy-load",
            "seed": self.a.seed,
            "quick": self.a.quick,
            "colony": self.colony,
            "arm": {
                "lengths_m": LENGTHS,
                "truth": named(&self.arm.truth.errors),
                "drive": self.arm.drive,
                "elbow_load_rad": self.arm.elbow_load,
                "run_noise_rad": self.arm.run_noise,
                "tracker_noise_m": self.arm.tracker_noise,
                "servo_resolution_rad": self.arm.servo.resolution,
            },
            "sensitivity": SETTINGS.iter().zip(self.sens).map(|((l, t), k)| json!({
                "length_error_m": l, "angle_error_rad": t,
                "workspace_cells": self.sizes.sens_cells,
                "K_x": named(&k[0]), "K_y": named(&k[1]),
                "mu": mu(k),
            })).collect::<Vec<_>>(),
            "mu_grid": {
                "size": [self.grid.dl.len(), self.grid.dth.len()],
                "workspace_cells": self.sizes.mu_cells,
                "seconds": self.mu_seconds,
                "stride": stride,
                "dl_m": self.grid.dl.iter().step_by(stride).collect::<Vec<_>>(),
                "dth_rad": self.grid.dth.iter().step_by(stride).collect::<Vec<_>>(),
                "mu_x": mx, "mu_y": my,
                "mu_x_range": [minx, maxx], "mu_y_range": [miny, maxy],
            },
            "patterns": {
                "concentric": {"targets": self.patterns[0].len(), "points_from_origin": patterns::from_origin(self.patterns[0]).len()},
                "chessboard": self.patterns[1].len(),
                "triangle": self.patterns[2].len(),
                "local": self.patterns[3].len(),
            },
            "calibrations": self.calibrations.iter().map(|c| {
                let diff: Vec<f64> = (0..6).map(|i| c.errors[i] - self.arm.truth.errors[i]).collect();
                json!({
                    "pattern": c.label, "estimator": c.estimator, "points": c.points,
                    "errors": named(&c.errors),
                    "minus_truth": named(&[diff[0], diff[1], diff[2], diff[3], diff[4], diff[5]]),
                    "objective_before_m": c.objective.0, "objective_m": c.objective.1,
                    "objective_targets_m": c.objective.2, "objective_origins_m": c.objective.3,
                    "seconds": c.seconds,
                })
            }).collect::<Vec<_>>(),
            "global_validation": self.table2.iter().map(|r| json!({
                "estimator": r.0, "centre": r.1.0, "radius": r.1.1,
                "original": st(&r.2), "calibrated": st(&r.3),
                "original_per_point_m": r.5, "calibrated_per_point_m": r.6,
                "reduction_percent": reduction(r.2.mean, r.3.mean), "clamped_targets": r.4,
            })).collect::<Vec<_>>(),
            "local_validation": self.table4.iter().map(|(e, rows)| json!({
                "estimator": e, "centre": LOCAL_CIRCLE.0, "radius": LOCAL_CIRCLE.1,
                "rows": rows.iter().map(|(m, v, moved)| json!({
                    "method": m, "errors": st(&ms(v)), "per_point_m": v,
                    "reduction_percent": reduction(ms(&rows[0].1).mean, ms(v).mean), "clamped_targets": moved,
                })).collect::<Vec<_>>(),
            })).collect::<Vec<_>>(),
            "servo": {
                "resolution_rad": self.arm.servo.resolution,
                "example": {"centre": [0.3, 0.0], "radius": 0.2, "rpm": 6.0, "dt_s": 0.1,
                    "rows": self.example.iter().map(|(r, e)| json!({"rounding": rounding_name(*r), "errors": st(&stats(e))})).collect::<Vec<_>>()},
                "sweep": self.swept.iter().map(|r| json!({"dt_s": r.dt, "exact_m": r.exact, "rounded_m": r.rounded, "carried_m": r.carried})).collect::<Vec<_>>(),
                "best_dt_s": self.best.dt, "best_rounded_m": self.best.rounded,
                "seconds": self.sweep_seconds,
            },
            "repeatability": {
                "centre": [0.3, 0.0], "radius": 0.2,
                "r_error_magnitude": self.repeat.0, "r_x": self.repeat.1, "r_y": self.repeat.2,
                "r_random_part_x": self.repeat.3,
                "run_1_per_point_m": self.repeat.4, "run_2_per_point_m": self.repeat.5,
            },
            "feedforward": {
                "centre": FF_CIRCLE.0, "radius": FF_CIRCLE.1, "earlier_runs": EARLIER_RUNS,
                "rows": self.table6.iter().map(|r| json!({"calibration": r.calibration, "k": r.k, "errors": st(&ms(&r.errors)), "per_point_m": r.errors})).collect::<Vec<_>>(),
            },
            "reductions_percent": {
                "global": self.ours[0], "local": self.ours[1], "feedforward": self.ours[2],
                "paper": {"global": PAPER_REDUCTION[0].1, "local": PAPER_REDUCTION[1].1, "feedforward": PAPER_REDUCTION[2].1},
            },
        })
    }

    fn summary(&self) -> String {
        let mut t = String::new();
        let _ = writeln!(t, "Heavy-load arm study (seed 002), simulated arm seed {}:", self.a.seed);
        for c in self.calibrations {
            let _ = writeln!(
                t,
                "  {} by {}: objective (eq. 11) {} -> {} mm over {} points",
                c.label,
                c.estimator,
                mm(c.objective.0),
                mm(c.objective.1),
                c.points
            );
        }
        for (i, (what, paper)) in PAPER_REDUCTION.iter().enumerate() {
            let _ = writeln!(t, "  mean error reduction, {what}: {:.1} % (paper {paper} %)", self.ours[i]);
        }
        let _ = writeln!(
            t,
            "  repeatability r_XY = {}; servo: best dT {:.3} s (mean {} mm with rounding)",
            opt(self.repeat.0),
            self.best.dt,
            mm(self.best.rounded)
        );
        t
    }

    fn html(&self) -> String {
        let mut h = String::new();
        let _ = write!(
            h,
            "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>loopcal heavy-load study</title>\
<style>{}</style></head><body>\n<h1>Heavy-load planar arm (seed 002, simulated)</h1>\n",
            crate::report::STYLE
        );
        self.arm_section(&mut h);
        self.sensitivity_section(&mut h);
        self.pattern_section(&mut h);
        self.calibration_section(&mut h);
        self.servo_section(&mut h);
        self.feedforward_section(&mut h);
        self.comparison_section(&mut h);
        let _ = write!(
            h,
            "<footer>Written by loopcal {}.</footer>\n</body></html>",
            env!("CARGO_PKG_VERSION")
        );
        h
    }

    fn arm_section(&self, h: &mut String) {
        let e = &self.arm.truth.errors;
        let _ = write!(
            h,
            "<h2>The simulated arm</h2>\n<p>The paper's arm (l1 = l2 = 0.3 m, l3 = 0, angles absolute from the y axis, equations 1-4) with seed {}: \
true dl1, dl2, dl3 = {}, {}, {} mm and dth1, dth2, dth3 = {:.5}, {:.5}, {:.5} rad; servo {:.3e} rad per pulse (24-bit encoder, electronic gear ratio 20,000, \
reduction 30, each move rounded to whole pulses); a repeatable configuration-dependent joint-driving error a sin(q + p) + b sin(2q + r) per joint (a 2-5e-4 rad, \
b 1-2e-4 rad) plus {:.0e} rad sin(q2 - q1) on joint 2; random joint error {:.0e} rad per point and run; tracker noise {:.0e} m per coordinate. Every run starts \
at the folded home pose at the origin (q = 0, pi, 0); joint 3 is held at 0. {}</p>\n",
            self.a.seed,
            mm(e[0]),
            mm(e[1]),
            mm(e[2]),
            e[3],
            e[4],
            e[5],
            self.arm.servo.resolution,
            self.arm.elbow_load,
            self.arm.run_noise,
            self.arm.tracker_noise,
            if self.a.quick {
                "<b>Quick run</b>: small grids (--quick)."
            } else {
                ""
            }
        );
    }

    fn sensitivity_section(&self, h: &mut String) {
        let _ = write!(
            h,
            "<h2>Sensitivity (sections 3.2-3.3, Figures 5-8)</h2>\n<p>Global coefficients K (equation 8) of the local coefficients |dx(source)/dx| \
(equations 5-7) averaged over the workspace -0.4..0.4 m in x and y ({n} x {n} cells, elbow positive). Because dx vanishes along curves of the workspace \
and the mean of 1/|dx| near such a curve diverges logarithmically, K depends on the integration grid there: the paper's \"peaks and valleys\" of Figure 8(b).</p>\n",
            n = self.sizes.sens_cells
        );
        let labels: Vec<String> = ["l1", "l2", "l3", "θ1", "θ2", "θ3"].iter().map(|s| s.to_string()).collect();
        h.push_str("<table><tr><th>setting</th><th>axis</th>");
        for n in ERROR_NAMES {
            let _ = write!(h, "<th>K({n})</th>");
        }
        h.push_str("<th>mu</th></tr>\n");
        for (s, ((l, t), k)) in SETTINGS.iter().zip(self.sens).enumerate() {
            let m = mu(k);
            for (r, axis) in ["x", "y"].iter().enumerate() {
                let _ = write!(h, "<tr><td>Fig. {} ({} m, {} rad)</td><td>{axis}</td>", 5 + s, l, t);
                for v in k[r] {
                    let _ = write!(h, "<td>{v:.4}</td>");
                }
                let _ = writeln!(h, "<td>{:.3}</td></tr>", m[r]);
            }
        }
        h.push_str("</table>\n");
        for (s, ((l, t), k)) in SETTINGS.iter().zip(self.sens).enumerate() {
            for (r, axis) in ["x", "y"].iter().enumerate() {
                let svg = plots::bars(
                    &format!("K of each source on d{axis} ({l} m, {t} rad)"),
                    "global sensitivity coefficient",
                    &labels,
                    &k[r],
                );
                let _ = writeln!(
                    h,
                    "<figure>{svg}<figcaption><b>Figure {}({}).</b> Global sensitivity coefficients on d{axis}, length errors {l} m, angle errors {t} rad.</figcaption></figure>",
                    5 + s,
                    if r == 0 { "a" } else { "b" }
                );
            }
        }
        let g = self.grid;
        let dl_mm: Vec<f64> = g.dl.iter().map(|v| v * 1e3).collect();
        let _ = writeln!(
            h,
            "<p>Figure 8: mu = sum K(angle sources) / sum K(length sources) (equation 9) over {} x {} magnitudes (length 0.1-2 mm, angle 0.001-0.02 rad), \
workspace {c} x {c} cells, {:.1} s. White is mu = 1 (the paper's reference plane), red: the angle errors dominate.</p>",
            g.dl.len(),
            g.dth.len(),
            self.mu_seconds,
            c = self.sizes.mu_cells
        );
        // Heat maps with dth across and dl up: transpose to rows of dl.
        for (v, axis) in [(&g.mu_x, "x"), (&g.mu_y, "y")] {
            let svg = plots::log_heatmap(
                &format!("mu({axis})"),
                "angle error (rad)",
                "length error (mm)",
                &g.dth,
                &dl_mm,
                v,
                2.0,
            );
            let _ = writeln!(
                h,
                "<figure>{svg}<figcaption><b>Figure 8({}).</b> mu({axis}) against the angle and length error magnitudes (log colour scale, 0.01-100).</figcaption></figure>",
                if axis == "x" { "a" } else { "b" }
            );
        }
    }

    fn pattern_section(&self, h: &mut String) {
        let names = [
            "concentric (R 0.6 m, dr 0.05 m, dθ 20°)",
            "chessboard (step 0.1 m)",
            "triangle (side 0.1 m)",
            "local: circle (0, 0.3), r 0.3 m",
        ];
        let _ = write!(
            h,
            "<h2>Calibration patterns (sections 4.1, 4.3)</h2>\n<p>The concentric pattern has {} targets (12 circles of 18 points); visited from the origin \
(O → P → O ...) that is {} measured points, the paper's 432. Chessboard {} and triangle {} points inside the working circle; the local pattern is the {} points \
of the trajectory. <code>loopcal pattern</code> writes each as CSV.</p>\n",
            self.patterns[0].len(),
            2 * self.patterns[0].len(),
            self.patterns[1].len(),
            self.patterns[2].len(),
            self.patterns[3].len()
        );
        for (p, name) in self.patterns.iter().zip(names) {
            let pts: Vec<(f64, f64)> = p.iter().map(|q| (q[0], q[1])).collect();
            let svg = plots::scatter(
                name,
                "x (m)",
                "y (m)",
                (-0.65, 0.65),
                (-0.65, 0.65),
                &[plots::Series { points: &pts, color: BLUE }],
            );
            let _ = writeln!(h, "<figure>{svg}</figure>");
        }
    }

    /// What the estimators reach on the global pattern's objective, and what that says of
    /// the colony's "convergence limit".
    fn estimator_comparison(&self, h: &mut String) {
        let global = |est: &str| {
            self.calibrations
                .iter()
                .find(|c| c.estimator == est && c.label.starts_with("global"))
        };
        let (Some(ls), Some(dist), Some(aco)) = (global(FIRST), global("lm-distance"), global("aco")) else {
            return;
        };
        let _ = writeln!(
            h,
            "<p><b>Estimators compared on the global pattern.</b> <b>lm</b> minimises the sum of squares and reaches a sum of distances of {} mm in {:.2} ms; \
<b>lm-distance</b> (the core's <code>lm</code> with <code>loss = \"distance\"</code>, reweighted least squares on the paper's own objective) reaches its minimum, \
{} mm, in {:.1} ms; <b>aco</b> ({}) reaches {} mm in {:.1} s, {:.2} % above that minimum. The colony's \"convergence limit\" is its search: its local step \
shrinks as w/t and it keeps only moves that lower an ant's fit, so it stalls near, not at, the minimum, and dth3 (the angle of a reflector offset of about \
1 mm) is where it stays furthest from the truth. The residual errors that remain after any of them are not a convergence limit but what six geometric \
sources cannot describe: servo rounding, the configuration-dependent driving error and the noise.</p>",
            mm(ls.objective.1),
            ls.seconds * 1e3,
            mm(dist.objective.1),
            dist.seconds * 1e3,
            self.colony,
            mm(aco.objective.1),
            aco.seconds,
            100.0 * (aco.objective.1 / dist.objective.1 - 1.0)
        );
    }

    fn calibration_section(&self, h: &mut String) {
        let _ = write!(
            h,
            "<h2>Identification (section 4)</h2>\n<p>Each pattern is visited from the origin with the nominal inverse kinematics (the solution nearest the previous \
command, the paper's rule: for the global pattern nearest the home pose, for a local pattern the commands of the trajectory itself); the commanded angles and the tracker's readings are the poses. The estimator is pluggable; <b>lm</b> is the core's \
Levenberg–Marquardt on the sum of squares. With l3 = 0, dth3 has no first-order effect at dl3 = 0, so the reflector link is identified as the 2-vector \
(u, v) = (l3 + dl3)(sin dth3, cos dth3) in the third link's frame (linear in the model) and dl3 = |(u, v)| - l3, dth3 = atan2(u, v) are reported from it. \
The objective is the paper's equation 11 (sum of Euclidean errors, mm), at zero errors and at the estimate, split into the targets and the origin visits \
as in section 4.1.</p>\n<table><tr><th>pattern</th><th>estimator</th>"
        );
        for n in ERROR_NAMES {
            let _ = write!(h, "<th>{n}</th>");
        }
        h.push_str("<th>objective before (mm)</th><th>after (mm)</th><th>targets / origins (mm)</th><th>time (ms)</th></tr>\n<tr><td>truth</td><td>-</td>");
        for (i, v) in self.arm.truth.errors.iter().enumerate() {
            let _ = write!(h, "<td>{}</td>", if i < 3 { mm(*v) } else { format!("{v:.5}") });
        }
        h.push_str("<td>-</td><td>-</td><td>-</td><td>-</td></tr>\n");
        for c in self.calibrations {
            let _ = write!(h, "<tr><td>{}</td><td>{}</td>", c.label, c.estimator);
            for (i, v) in c.errors.iter().enumerate() {
                let _ = write!(h, "<td>{}</td>", if i < 3 { mm(*v) } else { format!("{v:.5}") });
            }
            let _ = writeln!(
                h,
                "<td>{}</td><td>{}</td><td>{} / {}</td><td>{:.3}</td></tr>",
                mm(c.objective.0),
                mm(c.objective.1),
                mm(c.objective.2),
                mm(c.objective.3),
                c.seconds * 1e3
            );
        }
        h.push_str("</table>\n<p>Lengths dl in mm, angles dth in rad.</p>\n");
        self.estimator_comparison(h);
        // Table II.
        h.push_str("<h3>Global calibration on the paper's circles (Table II)</h3>\n<table><tr><th>estimator</th><th>circle</th><th>original mean (mm)</th><th>std (mm)</th><th>calibrated mean (mm)</th><th>std (mm)</th><th>reduction (%)</th></tr>\n");
        let mut figure = 14;
        for r in self.table2 {
            let _ = writeln!(
                h,
                "<tr><td>{}</td><td>({}, {}), r {}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                r.0,
                r.1 .0[0],
                r.1 .0[1],
                r.1 .1,
                mm(r.2.mean),
                mm(r.2.std),
                mm(r.3.mean),
                mm(r.3.std),
                pct(reduction(r.2.mean, r.3.mean))
            );
        }
        h.push_str("</table>\n");
        for r in self.table2.iter().filter(|r| r.0 == FIRST) {
            let a: Vec<(f64, f64)> = r.5.iter().enumerate().map(|(i, v)| (i as f64 + 1.0, v * 1e3)).collect();
            let b: Vec<(f64, f64)> = r.6.iter().enumerate().map(|(i, v)| (i as f64 + 1.0, v * 1e3)).collect();
            let svg = plots::lines(
                &format!("circle ({}, {}), r {} m", r.1 .0[0], r.1 .0[1], r.1 .1),
                "point",
                "error (mm)",
                &[
                    Line {
                        label: "original",
                        color: RED,
                        points: &a,
                    },
                    Line {
                        label: "global calibration",
                        color: BLUE,
                        points: &b,
                    },
                ],
                false,
            );
            let _ = writeln!(h, "<figure>{svg}<figcaption><b>Figure {figure}.</b> Trajectory errors, original and after global calibration.</figcaption></figure>");
        }
        figure = 17;
        h.push_str("<h3>Local calibration on the circle (0, 0.3), r 0.3 m (Table IV)</h3>\n<table><tr><th>estimator</th><th>method</th><th>mean (mm)</th><th>std (mm)</th><th>reduction (%)</th><th>targets clamped</th></tr>\n");
        for (e, rows) in self.table4 {
            let base = ms(&rows[0].1).mean;
            for (m, v, moved) in rows {
                let s = ms(v);
                let _ = writeln!(
                    h,
                    "<tr><td>{e}</td><td>{m}</td><td>{}</td><td>{}</td><td>{}</td><td>{moved}</td></tr>",
                    mm(s.mean),
                    mm(s.std),
                    pct(reduction(base, s.mean))
                );
            }
        }
        let (cmds, _) = command_path(&Arm::nominal(LENGTHS), self.patterns[3]);
        let t1: Vec<f64> = cmds
            .iter()
            .zip(self.patterns[3].iter())
            .filter(|(_, p)| p[0].hypot(p[1]) > 1e-9)
            .map(|(c, _)| c[0])
            .collect();
        let span = t1.iter().cloned().fold(f64::NEG_INFINITY, f64::max) - t1.iter().cloned().fold(f64::INFINITY, f64::min);
        let _ = writeln!(
            h,
            "</table>\n<p>The circle passes through the origin (where l1 = l2 folds the arm) and (0, 0.6) on the workspace edge; a calibrated model that cannot \
reach a target is commanded to the nearest point it reaches (counted as clamped). <b>Why local calibration does worse here than in the paper:</b> the circle \
has the arm's reach as its diameter and passes through the base, so (Thales) the first link keeps one direction along it: theta1 spans {span:.2e} rad over \
its points. Then dl1, dth1 and the reflector offset all move the end point by one constant vector, and the local data cannot tell them apart (the estimate \
takes one of the equivalent combinations: see the identification table). The local model then commands theta1 increments that the nominal commands do not \
have, and their per-interval rounding drifts along the trajectory.</p>"
        );
        if let Some((_, rows)) = self.table4.first() {
            let cols = [RED, ORANGE, BLUE];
            let pts: Vec<Vec<(f64, f64)>> = rows
                .iter()
                .map(|(_, v, _)| v.iter().enumerate().map(|(i, x)| (i as f64 + 1.0, x * 1e3)).collect())
                .collect();
            let lines: Vec<Line> = rows
                .iter()
                .zip(&pts)
                .zip(cols)
                .map(|(((m, _, _), p), c)| Line {
                    label: m,
                    color: c,
                    points: p,
                })
                .collect();
            let svg = plots::lines("circle (0, 0.3), r 0.3 m", "point", "error (mm)", &lines, false);
            let _ = writeln!(
                h,
                "<figure>{svg}<figcaption><b>Figure {figure}.</b> Trajectory errors of the calibration methods.</figcaption></figure>"
            );
        }
    }

    fn servo_section(&self, h: &mut String) {
        let _ = write!(
            h,
            "<h2>Servo rounding (sections 5.1-5.2, Table V, Figures 19-20)</h2>\n<p>The paper's example on the nominal arm: circle (0.3, 0), r 0.2 m, 6 rpm \
(10 s), dT = 0.1 s (100 intervals), joint angles interpolated linearly between nodes (equation 15), error e(t) of equation 16 at {} times. Pulses per \
interval (equation 18) at Res = 2 pi G / (2^24 N) = {:.4e} rad (G = 20,000 read as encoder counts per command pulse, N = 30), rounded per interval \
(equation 19) or with the remainder carried over. The paper reports 0.0631 mm without and 0.2023 mm with rounding.</p>\n\
<p><b>Table V.</b> Trajectory error statistics.</p>\n<table><tr><th>case</th><th>mean (mm)</th><th>std (mm)</th><th>max (mm)</th></tr>\n",
            self.sizes.samples,
            self.arm.servo.resolution
        );
        for (r, e) in self.example {
            let s = stats(e);
            let _ = writeln!(
                h,
                "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                rounding_name(*r),
                mm(s.mean),
                mm(s.std),
                mm(s.max)
            );
        }
        h.push_str("</table>\n");
        let cols = [BLUE, RED, ORANGE];
        let n = self.sizes.samples;
        let pts: Vec<Vec<(f64, f64)>> = self
            .example
            .iter()
            .map(|(_, e)| {
                e.iter()
                    .enumerate()
                    .map(|(k, v)| (10.0 * k as f64 / (n - 1) as f64, v * 1e3))
                    .collect()
            })
            .collect();
        let lines: Vec<Line> = self
            .example
            .iter()
            .zip(&pts)
            .zip(cols)
            .map(|(((r, _), p), c)| Line {
                label: rounding_name(*r),
                color: c,
                points: p,
            })
            .collect();
        let svg = plots::lines("trajectory error, dT = 0.1 s", "t (s)", "e (mm)", &lines, false);
        let _ = writeln!(
            h,
            "<figure>{svg}<figcaption><b>Figure 19.</b> Trajectory error with and without rounding.</figcaption></figure>"
        );
        let series: Vec<[Vec<(f64, f64)>; 1]> = [|r: &SweepRow| r.exact, |r: &SweepRow| r.rounded, |r: &SweepRow| r.carried]
            .iter()
            .map(|f| [self.swept.iter().map(|r| (1.0 / r.dt, f(r) * 1e3)).collect()])
            .collect();
        let labels = ["no rounding", "rounded per interval", "rounding carried over"];
        let lines: Vec<Line> = series
            .iter()
            .zip(labels)
            .zip(cols)
            .map(|((p, l), c)| Line {
                label: l,
                color: c,
                points: &p[0],
            })
            .collect();
        let svg = plots::lines("mean trajectory error against 1/dT", "1/dT (1/s)", "mean e (mm)", &lines, true);
        let _ = writeln!(
            h,
            "<figure>{svg}<figcaption><b>Figure 20.</b> dT from {:.2} to {:.2} s ({} values, {:.1} s). With rounding per interval the least mean error is {} mm at dT = {:.4} s.</figcaption></figure>",
            self.swept.iter().map(|r| r.dt).fold(f64::INFINITY, f64::min),
            self.swept.iter().map(|r| r.dt).fold(0.0, f64::max),
            self.swept.len(),
            self.sweep_seconds,
            mm(self.best.rounded),
            self.best.dt
        );
    }

    fn feedforward_section(&self, h: &mut String) {
        let (r, rx, ry, rr, e1, e2) = self.repeat;
        let _ = write!(
            h,
            "<h2>Repeatability and feedforward (sections 5.3-5.5)</h2>\n<p>Two runs of the circle (0.3, 0), r 0.2 m with the nominal commands: \
the correlation of their error sequences (equation 20) is r_XY = {} for the error size, {} for the x errors and {} for the y errors (the paper: 0.9558): \
the error is mostly systematic. The random parts alone (each run minus the arm's noise-free systematic path) correlate at {} in x.</p>\n",
            opt(r),
            opt(rx),
            opt(ry),
            opt(rr)
        );
        let a: Vec<(f64, f64)> = e1.iter().enumerate().map(|(i, v)| (i as f64 + 1.0, v * 1e3)).collect();
        let b: Vec<(f64, f64)> = e2.iter().enumerate().map(|(i, v)| (i as f64 + 1.0, v * 1e3)).collect();
        let svg = plots::lines(
            "repeated runs",
            "point",
            "error (mm)",
            &[
                Line {
                    label: "run 1",
                    color: RED,
                    points: &a,
                },
                Line {
                    label: "run 2",
                    color: BLUE,
                    points: &b,
                },
            ],
            false,
        );
        let _ = writeln!(
            h,
            "<figure>{svg}<figcaption><b>Figure 21.</b> Trajectory errors of two repeated runs.</figcaption></figure>"
        );
        let _ = write!(
            h,
            "<p>Feedforward on the circle (0.3, 0), r 0.3 m (section 5.5): {EARLIER_RUNS} earlier runs of each model's commands are averaged; the joint \
input errors of the model's inverse kinematics at the measured points give the corrections of equations 21-22 with coefficient k, and a new run is measured. \
\"local\" is calibrated on this circle's own points. The circle reaches (0.6, 0) on the workspace edge, the paper's spike.</p>\n\
<p><b>Table VI.</b> Mean and standard deviation of the errors per calibration and feedforward coefficient.</p>\n<table><tr><th>calibration</th><th>k</th><th>mean (mm)</th><th>std (mm)</th><th>max (mm)</th><th>reduction (%)</th></tr>\n"
        );
        let base = self
            .table6
            .iter()
            .find(|r| r.calibration == "none" && r.k == 0.0)
            .map(|r| ms(&r.errors).mean)
            .unwrap_or(f64::NAN);
        for row in self.table6 {
            let s = ms(&row.errors);
            let _ = writeln!(
                h,
                "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                row.calibration,
                row.k,
                mm(s.mean),
                mm(s.std),
                mm(s.max),
                pct(reduction(base, s.mean))
            );
        }
        h.push_str("</table>\n");
        let cols = [RED, ORANGE, BLUE, plotters::style::RGBColor(44, 160, 44)];
        for (fig, cal) in [("24(a)", "none"), ("24(b)", &*format!("local ({})", FIRST))] {
            let rows: Vec<&FfRow> = self.table6.iter().filter(|r| r.calibration == cal).collect();
            let pts: Vec<Vec<(f64, f64)>> = rows
                .iter()
                .map(|r| r.errors.iter().enumerate().map(|(i, v)| (i as f64 + 1.0, v * 1e3)).collect())
                .collect();
            let labels: Vec<String> = rows.iter().map(|r| format!("k = {}", r.k)).collect();
            let lines: Vec<Line> = labels
                .iter()
                .zip(&pts)
                .zip(cols)
                .map(|((l, p), c)| Line {
                    label: l,
                    color: c,
                    points: p,
                })
                .collect();
            let svg = plots::lines(&format!("feedforward, calibration: {cal}"), "point", "error (mm)", &lines, false);
            let _ = writeln!(h, "<figure>{svg}<figcaption><b>Figure {fig}.</b> Trajectory errors with different feedforward coefficients, calibration: {cal}.</figcaption></figure>");
        }
        for (fig, k) in [("25(a)", 0.0), ("25(d)", 1.0)] {
            let rows: Vec<&FfRow> = self.table6.iter().filter(|r| r.k == k).collect();
            let pts: Vec<Vec<(f64, f64)>> = rows
                .iter()
                .map(|r| r.errors.iter().enumerate().map(|(i, v)| (i as f64 + 1.0, v * 1e3)).collect())
                .collect();
            let lines: Vec<Line> = rows
                .iter()
                .zip(&pts)
                .zip(cols)
                .map(|((r, p), c)| Line {
                    label: &r.calibration,
                    color: c,
                    points: p,
                })
                .collect();
            let svg = plots::lines(&format!("calibrations with k = {k}"), "point", "error (mm)", &lines, false);
            let _ = writeln!(h, "<figure>{svg}<figcaption><b>Figure {fig}.</b> Trajectory errors of the calibrations, feedforward coefficient {k}.</figcaption></figure>");
        }
    }

    fn comparison_section(&self, h: &mut String) {
        h.push_str(
            "<h2>Compared with the paper</h2>\n<table><tr><th>mean error reduction</th><th>loopcal (%)</th><th>paper (%)</th></tr>\n",
        );
        for (i, (what, paper)) in PAPER_REDUCTION.iter().enumerate() {
            let _ = writeln!(h, "<tr><td>{what}</td><td>{}</td><td>{paper}</td></tr>", pct(self.ours[i]));
        }
        h.push_str(
            "</table>\n<p><b>Why they differ.</b> The simulated arm's geometric error is exactly the model's six sources, and least squares finds their \
minimum to rounding, so calibration removes almost all of the geometric error (joint offsets of 0.005-0.02 rad are several millimetres at 0.6 m reach): \
what remains is what no constant offset represents, the servo rounding that accumulates along a trajectory, the configuration-dependent driving error, \
the random run-to-run error and the tracker noise. The paper's reductions are smaller because its arm's errors include what its six sources cannot \
represent (load-dependent bending, backlash, thermal drift) and because its ant colony stops at what it calls a convergence limit: an objective that the \
least-squares minimum of the same model would lower. Feedforward compensates the repeatable part on one trajectory, including the rounding drift, so it \
beats calibration there, as in the paper; it cannot compensate the random error, nor the rounding of the corrected commands, which differ from the \
commands whose errors were measured. That last limit is large: with each interval rounded on its own, smooth increments leave remainders of the same \
sign interval after interval, so the rounding drifts systematically along the trajectory; the corrections change every increment's fractional part and \
with it the drift (with a fine servo, full feedforward removes the simulated error almost entirely). So the feedforward reduction varies from seed to \
seed, and k = 1 is not always the best coefficient, as the paper found with calibration.</p>\n",
        );
    }
}
