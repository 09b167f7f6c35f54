//! `loopcal bench --planar`: `lm` against `aco` on the heavy-load planar arm of seed 002
//! (section 4.1): the paper's 432 points (216 targets on concentric circles, dr = 0.05 m,
//! dtheta = 20 degrees, inside a 0.6 m working circle, each preceded by the origin point
//! O, the folded arm), commanded by the nominal inverse kinematics, measured on a simulated
//! arm with true errors of the paper's magnitude and 20 um tracker noise. It times the
//! estimators alone on the same problem (`lm` and `lm` on the paper's objective by IRLS
//! from the lifted start, `aco` from the nominal on 1 and 2 threads) and reports the
//! objective each reached (sum of Euclidean position errors, equation 11), the largest
//! parameter error against the truth and the largest standard error.

use std::process::ExitCode;
use std::time::Instant;

use loopcal_core::calibrate::calibrate;
use loopcal_core::campaign::Campaign;
use loopcal_core::estimate::aco::{objective, AcoOptions};
use loopcal_core::estimate::robust::{self, Loss, RobustLoss};
use loopcal_core::estimate::{registry, Input};
use loopcal_core::io::setup;
use loopcal_core::model::planar3::{Elbow, Planar3Arm};
use loopcal_core::problem::CalibrationProblem;
use loopcal_core::{sim, Error, Location};

use crate::progress;

/// The benchmark's setup: the paper's arm (0.35 m links so that the 0.6 m circle is
/// inside the annulus), tracker in the arm's frame, the six error sources.
pub const SETUP: &str = r#"
[robot]
name = "heavy-load planar arm (seed 002)"
model = "planar3"
lengths = [0.35, 0.35, 0.0]
[robot.base]
xyz = [0.0, 0.0, 0.0]
rpy = [0.0, 0.0, 0.0]
[measurement]
kind = "position"
sigma = 2.0e-5
data = "data.csv"
[identify]
parameters = ["dl1", "dl2", "dl3", "dth1", "dth2", "dth3"]
"#;

/// True errors (links about 1 mm, joints 0.005-0.02 rad, as the issue asks).
pub const TRUTH: [(&str, f64); 6] = [
    ("dl1", 1.1e-3),
    ("dl2", -0.8e-3),
    ("dl3", 1.2e-3),
    ("dth1", 0.006),
    ("dth2", -0.012),
    ("dth3", 0.02),
];

/// The paper's 432 configurations: per target P_ij = (i dr sin(j dtheta), i dr cos(j
/// dtheta)), i = 1..12, j = 0..17, first the origin O (the folded arm), then P_ij, each by
/// the nominal inverse kinematics (elbow up, th3 = j dtheta).
pub fn paper_configurations(arm: &Planar3Arm) -> Result<Vec<(usize, Vec<f64>)>, Error> {
    let (model, layout) = (arm.model.clone(), loopcal_core::model::RobotModel::build(arm).1);
    let phi = layout.nominal();
    let mut out = Vec::new();
    for i in 1..=12 {
        for j in 0..18 {
            let (r, a) = (0.05 * i as f64, (20.0 * j as f64).to_radians());
            for (k, t) in [[0.0, 0.0], [r * a.sin(), r * a.cos()]].into_iter().enumerate() {
                let q = model.inverse(&phi, t, a, Elbow::Up).map_err(|e| {
                    Error::input(
                        Location::default().field("--planar"),
                        format!("point {}: {e}", 2 * out.len() + k + 1),
                    )
                })?;
                out.push((0, q.to_vec()));
            }
        }
    }
    Ok(out)
}

/// One estimator's row.
struct Row {
    name: String,
    threads: usize,
    seconds: f64,
    objective: f64,
    /// Largest error against the truth of the lengths (m) and of the angles (rad).
    error: (f64, f64),
    /// Largest standard error of the lengths and of the angles.
    std: (f64, f64),
}

/// Runs the benchmark with a colony of `ants` over `iterations` and prints the table.
pub fn run(ants: usize, iterations: usize, quiet: bool) -> Result<ExitCode, Error> {
    if ants == 0 || iterations == 0 {
        return Err(Error::input(
            Location::default().field(if ants == 0 { "--ants" } else { "--iterations" }),
            "must be at least 1",
        ));
    }
    let s = setup::parse(SETUP, std::path::Path::new("bench-planar.toml"))?;
    let arm = s.spec.robot.as_any().downcast_ref::<Planar3Arm>().expect("a planar3 setup").clone();
    let configs = paper_configurations(&arm)?;
    let simulated = sim::simulate(
        &s.spec,
        &sim::SimOptions {
            poses: configs.len(),
            validation_poses: 0,
            seed: 2024,
            configurations: Some(configs),
            truth: TRUTH.iter().map(|(n, v)| (n.to_string(), *v)).collect(),
            ..Default::default()
        },
    );
    let data = Campaign::of(simulated.calibration.clone());
    // The pipeline once, for the model, loops, free parameters and the lifted start.
    let o = calibrate(&s.spec, &data, None)?;
    let (model, loops, free) = (&*o.model, &o.loops, o.free.clone());
    let nominal = o.layout.nominal();
    let points: Vec<(&[f64], nalgebra::Vector3<f64>)> = data
        .poses
        .iter()
        .map(|p| (p.q.as_slice(), loops.block(p).kind.measured_point(&p.reading).expect("points")))
        .collect();
    let lifted = model.lift_start(&nominal, &free, &points).unwrap_or_else(|| nominal.clone());
    let truth = &simulated.truth;
    let is_length = |k: usize| o.layout.params[k].quantity == loopcal_core::params::Quantity::Length;
    let split = |v: &mut dyn Iterator<Item = (usize, f64)>| {
        v.fold(
            (0.0f64, 0.0f64),
            |(l, a), (k, x)| if is_length(k) { (l.max(x), a) } else { (l, a.max(x)) },
        )
    };
    let score = |name: &str, threads: usize, seconds: f64, est: &[f64], std: Vec<f64>| Row {
        name: name.to_string(),
        threads,
        seconds,
        objective: objective(model, loops, &data.poses, est).unwrap_or(f64::NAN),
        error: split(&mut free.iter().map(|&k| (k, (est[k] - truth[k]).abs()))),
        std: split(&mut free.iter().zip(std).map(|(&k, s)| (k, s))),
    };
    let std_of = |_: &CalibrationProblem, r: &loopcal_core::estimate::Report| {
        let cov = loopcal_core::analysis::covariance::covariance_parts(&r.data_factor, r.data_rows, r.data_cost(), 0, true);
        cov.std
    };
    let quiet_progress = |_: &str| {};
    let mut rows = Vec::new();
    let lm = registry::find("lm").expect("lm");
    for (label, loss) in [("lm", Loss::Linear), ("lm, distance loss (IRLS)", Loss::Distance)] {
        let p = CalibrationProblem::new(model, loops, &data.poses, lifted.clone(), free.clone());
        let aco = AcoOptions::default();
        let input = Input {
            problem: &p,
            joint_sigma: &s.spec.joint_sigma,
            max_iterations: 200,
            layout: &o.layout,
            aco: &aco,
            progress: &quiet_progress,
        };
        // Median of 21 runs (the solve takes well under a millisecond).
        let mut times = Vec::new();
        let mut report = None;
        for _ in 0..21 {
            let t0 = Instant::now();
            let r = robust::solve(lm, &input, RobustLoss { loss, scale: 3.0 });
            times.push(t0.elapsed().as_secs_f64());
            report = Some(r);
        }
        times.sort_by(f64::total_cmp);
        let r = report.expect("one run");
        rows.push(score(label, 1, times[10], &r.estimate, std_of(&p, &r)));
    }
    let aco_est = registry::find("aco").expect("aco");
    let opts = AcoOptions {
        ants,
        iterations,
        ..AcoOptions::default()
    };
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| Error::input(Location::default().field("--planar"), format!("no thread pool: {e}")))?;
        let p = CalibrationProblem::new(model, loops, &data.poses, nominal.clone(), free.clone());
        let bar = progress::bar(iterations as u64, "{bar:40} {pos}/{len} aco iterations {msg}", quiet);
        bar.set_message(format!("{threads} thread(s)"));
        let tick = |_: &str| bar.inc(1);
        let input = Input {
            problem: &p,
            joint_sigma: &s.spec.joint_sigma,
            max_iterations: 200,
            layout: &o.layout,
            aco: &opts,
            progress: &tick,
        };
        let t0 = Instant::now();
        let r = pool.install(|| aco_est.estimate(&input));
        let t = t0.elapsed().as_secs_f64();
        bar.finish_and_clear();
        rows.push(score("aco", threads, t, &r.estimate, std_of(&p, &r)));
    }
    println!(
        "planar arm, {} points, aco with {ants} ants x {iterations} iterations ({:.1e} objective evaluations)",
        data.poses.len(),
        (ants * (iterations + 1)) as f64
    );
    println!("| estimator | threads | time (ms) | objective sum\\|e\\| (mm) | worst length error (um) | worst angle error (urad) | largest length std (um) | largest angle std (urad) |");
    println!("|---|---:|---:|---:|---:|---:|---:|---:|");
    for r in &rows {
        println!(
            "| {} | {} | {:.3} | {:.4} | {:.2} | {:.1} | {:.2} | {:.1} |",
            r.name,
            r.threads,
            r.seconds * 1e3,
            r.objective * 1e3,
            r.error.0 * 1e6,
            r.error.1 * 1e6,
            r.std.0 * 1e6,
            r.std.1 * 1e6
        );
    }
    if let [.., one, two] = &rows[..] {
        println!("aco speed-up from 1 to 2 threads: {:.2}", one.seconds / two.seconds);
    }
    Ok(ExitCode::SUCCESS)
}
