//! `loopcal`: kinematic calibration of robots from the command line.
//!
//! Exit status: 0 on success; 2 for bad input or a problem that cannot be solved (one
//! message on stderr naming the file and the line or field at fault); 1 when the
//! estimator did not converge or the solution is a suspected degenerate exact fit (the
//! results are still written).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use loopcal::{batch, bench, bench_planar, commands, compensate, convert, methods, montecarlo, pattern, plan, progress, study};
use loopcal_core::io::setup;
use loopcal_core::{sim, Error, Location};

/// Kinematic calibration of robots: every calibration is a closed loop.
#[derive(Parser)]
#[command(
    name = "loopcal",
    version,
    about,
    long_about = None,
    after_help = "Example:\n  loopcal calibrate examples/puma560/setup.toml --out out/puma560\n  loopcal simulate examples/puma560/nominal.toml --poses 200 --seed 7 --out sim\n\nExit status: 0 success; 1 estimator did not converge or the fit is degenerate (results written); 2 bad input or unsolvable problem."
)]
struct Cli {
    /// Print nothing but errors.
    #[arg(long, short, global = true)]
    quiet: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Calibrate a robot: writes result.json, calibrated.toml, errors.csv and report.html into
    /// --out; given a folder, calibrates every *.toml setup in it (in parallel) into
    /// --out/<setup name>/ and writes --out/summary.csv.
    #[command(
        after_help = "Examples:\n  loopcal calibrate examples/puma560/setup.toml --out out/puma560\n  loopcal calibrate setups/ --out out/batch\n\nA batch's exit status is the worst of its setups'."
    )]
    Calibrate {
        /// Setup file (TOML, exchange format v1), or a folder of them (a batch).
        setup: PathBuf,
        /// Output folder (created if missing).
        #[arg(long, default_value = "loopcal-out")]
        out: PathBuf,
        /// Print result.json on stdout (a batch: its summary rows).
        #[arg(long)]
        json: bool,
        /// Print on stderr how long each stage took (wall time), from reading the setup to
        /// writing the report.
        #[arg(long)]
        timings: bool,
    },
    /// Write a synthetic campaign (perturbed truth, noisy calibration data, noise-free
    /// validation data) that `calibrate` accepts.
    #[command(
        after_help = "Example:\n  loopcal simulate examples/puma560/setup.toml --poses 200 --seed 7 --out sim\n  loopcal calibrate sim/setup.toml --out sim/result"
    )]
    Simulate {
        /// Setup file giving the nominal robot and the noise.
        setup: PathBuf,
        /// Calibration poses.
        #[arg(long, default_value_t = 100)]
        poses: usize,
        /// Calibration configurations from a CSV with the setup's joint columns (a `loopcal
        /// plan` or `loopcal pattern --setup` file; other columns ignored) instead of random
        /// ones: one calibration pose per row (--poses is then the row count).
        #[arg(long)]
        configurations: Option<PathBuf>,
        /// Validation poses (default: half the calibration poses, at least 10).
        #[arg(long)]
        validation_poses: Option<usize>,
        /// Seed of every random draw.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Add instrument noise to the validation data too.
        #[arg(long)]
        validation_noise: bool,
        /// Write the calibration data without noise (exact-recovery checks).
        #[arg(long)]
        noise_free: bool,
        /// Planes of a `plane` campaign (touches alternate between them).
        #[arg(long, default_value_t = 1)]
        planes: usize,
        /// Samples per calibration pose (rows sharing an id, each with its own noise; the
        /// calibration averages them).
        #[arg(long, default_value_t = 1)]
        samples: usize,
        /// Share of the calibration poses given a gross error (planted outliers, 0 to 1);
        /// their ids go to outliers.json.
        #[arg(long)]
        outliers: Option<f64>,
        /// Size of each gross error, in the setup's length unit (default 5 mm).
        #[arg(long)]
        outlier_size: Option<f64>,
        /// Print a JSON summary on stdout.
        #[arg(long)]
        json: bool,
        /// Repeat the campaign this many times (seeds S, S+1, ...; in parallel), calibrate
        /// each, and report the observed scatter against the prediction.
        #[arg(long)]
        monte_carlo: Option<usize>,
        /// Output folder (the campaign; with --monte-carlo, its summary).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Mobility and calibration index C = S - M of a mechanism (Hollerbach & Wampler).
    #[command(after_help = "Example:\n  loopcal index examples/mechanisms/serial_full_pose.toml --json")]
    Index {
        /// Mechanism file (TOML).
        mechanism: PathBuf,
        /// Print JSON.
        #[arg(long)]
        json: bool,
        /// Also give the least number of poses for this many parameters.
        #[arg(long)]
        parameters: Option<usize>,
    },
    /// Convert a DH/MDH setup to URDF, or a URDF chain to a DH/MDH `[robot]` table.
    #[command(
        after_help = "Examples:\n  loopcal convert examples/puma560/setup.toml --out puma560.urdf\n  loopcal convert robot.urdf --base-link base_link --tip-link tool0 --convention mdh"
    )]
    Convert {
        /// A setup TOML (DH/MDH robot) or a URDF file.
        input: PathBuf,
        /// Output file (default: standard output).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Base link of the URDF chain.
        #[arg(long)]
        base_link: Option<String>,
        /// Tip link of the URDF chain.
        #[arg(long)]
        tip_link: Option<String>,
        /// The link the table's last frame sits at (a link after the last movable joint;
        /// default that joint's own link): fixed joints after it stay in the tool.
        #[arg(long)]
        flange_link: Option<String>,
        /// Convention of the table made from a URDF: dh or mdh.
        #[arg(long, default_value = "dh")]
        convention: String,
    },
    /// Compare every calibration method (instrument or constraint) on the same simulated arm.
    #[command(after_help = "Example:\n  loopcal methods --poses 100 --seeds 5")]
    Methods {
        /// Poses per campaign.
        #[arg(long, default_value_t = 100)]
        poses: usize,
        /// Seeded campaigns per method (the mean is reported).
        #[arg(long, default_value_t = 5)]
        seeds: u64,
    },
    /// Plan a campaign: choose the poses, predict the accuracy, compare instruments.
    #[command(
        after_help = "Examples:\n  loopcal plan examples/puma560/setup.toml --poses 30 --out plan.csv\n  loopcal plan examples/puma560/setup.toml --poses 30 --out plan.csv --how-many --compare-instruments --monte-carlo 50\n  loopcal plan examples/puma560/setup.toml --poses 30 --out plan.csv --workspace-box=-0.6,-0.6,0.2,0.6,0.6,1.0\n\nCriteria: d-optimal (default), o1, o3, o4, o5, workspace (least predicted tool-point error over the workspace)."
    )]
    Plan(plan::Request),
    /// Joint commands that reach target tool positions (or poses) by a calibrated model.
    #[command(
        after_help = "Example:\n  loopcal compensate out/puma560/calibrated.toml targets.csv --out commands.csv\n\nTARGETS.csv: x, y, z (and qw, qx, qy, qz for poses) in the measurement frame, in the setup's units; optional id and the setup's joint columns as the seed of each row (the branch the robot program uses). COMMANDS.csv: id, the joint columns, residual (m) and angle (rad, poses)."
    )]
    Compensate {
        /// The calibrated setup (calibrated.toml).
        calibrated: PathBuf,
        /// Target tool positions or poses (CSV).
        targets: PathBuf,
        /// Joint commands to write (CSV).
        #[arg(long)]
        out: PathBuf,
    },
    /// Calibration point patterns of the heavy-load planar arm (seed 002): concentric
    /// circles, chessboard, triangle, trajectory; a CSV of targets x, y and, with --setup,
    /// the joint angles q1..q3 of the nominal inverse kinematics.
    #[command(subcommand)]
    Pattern(pattern::Pattern),
    /// Simulated studies that reproduce a paper's comparison.
    #[command(subcommand)]
    Study(study::Study),
    /// Time the calibration of a simulated 6-DOF arm for several campaign sizes.
    #[command(
        after_help = "Examples:\n  loopcal bench --poses 100,1000,10000,100000\n  loopcal bench --poses 1000 --monte-carlo 1000\n  loopcal bench --planar --ants 10000 --iterations 1000"
    )]
    Bench {
        /// Campaign sizes (poses), comma separated.
        #[arg(long, value_delimiter = ',', default_value = "100,1000,10000,100000")]
        poses: Vec<usize>,
        /// Repetitions per size (the median is reported).
        #[arg(long, default_value_t = 5)]
        repeat: usize,
        /// Instead, time an R-run Monte Carlo of the first size on one thread and on every
        /// core (the speed-up).
        #[arg(long)]
        monte_carlo: Option<usize>,
        /// Instead, `lm` against `aco` on the heavy-load planar arm of seed 002 (the paper's
        /// 432 points; aco on 1 and 2 threads).
        #[arg(long)]
        planar: bool,
        /// Ants of `--planar`'s colony (the paper's 10,000).
        #[arg(long, default_value_t = 10_000)]
        ants: usize,
        /// Iterations of `--planar`'s colony (the paper's 1,000).
        #[arg(long, default_value_t = 1_000)]
        iterations: usize,
        /// Also print how long each stage of the calibration took (median per size).
        #[arg(long)]
        stages: bool,
        /// Instead, time the calibration of this setup's own data in-process (read once;
        /// no output files), for the ratio of `calibrate`'s whole process to it.
        #[arg(long)]
        setup: Option<PathBuf>,
    },
}

/// glibc's allocator raises its mmap threshold to the size of each large block freed, so
/// that the next ones come from the heap, which does not shrink: a million-pose run's
/// transient buffers (tens of MB each) then pile up in the resident set. A fixed threshold
/// keeps every block of a megabyte or more mapped on its own and returned when freed.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn large_blocks_mapped() {
    // SAFETY: mallopt only sets an allocator parameter; called before any other thread.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 20);
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn large_blocks_mapped() {}

/// `calibrate --timings`: each stage's wall time on stderr, the side-by-side writing
/// tasks under the stage that runs them.
fn print_timings(clock: &progress::StageClock, writing: Option<(f64, f64)>) {
    let (stages, total) = clock.durations();
    eprintln!("timings (wall ms):");
    for (name, t) in stages {
        eprintln!("{:>10.3}  {name}", t * 1e3);
        if let (true, Some((files, report))) = (name.starts_with("writing result.json"), writing) {
            eprintln!("{:>10.3}    of which result.json, calibrated.toml, errors.csv", files * 1e3);
            eprintln!("{:>10.3}    of which drawing the report, beside them", report * 1e3);
        }
    }
    eprintln!("{:>10.3}  in all, since the command's arguments were read", total * 1e3);
}

fn main() -> ExitCode {
    large_blocks_mapped();
    let cli = Cli::parse();
    let quiet = cli.quiet;
    let result = match cli.command {
        Command::Calibrate { setup, out, json, .. } if setup.is_dir() => batch::run(&setup, &out, json, quiet),
        Command::Calibrate { setup, out, json, timings } => run_calibrate(&setup, &out, json, timings, quiet),
        Command::Simulate {
            setup,
            poses,
            configurations,
            validation_poses,
            seed,
            validation_noise,
            noise_free,
            planes,
            samples,
            outliers,
            outlier_size,
            json,
            monte_carlo,
            out,
        } => (|| {
            let configs = match &configurations {
                Some(file) => Some(loopcal_core::io::plan::read_candidates(file, &setup::load(&setup)?)?),
                None => None,
            };
            let poses = configs.as_ref().map_or(poses, Vec::len);
            let opts = sim::SimOptions {
                poses,
                configurations: configs,
                validation_poses: validation_poses.unwrap_or((poses / 2).max(10)),
                seed,
                validation_noise,
                noise_free,
                planes,
                samples: samples.max(1),
                ..Default::default()
            };
            let planted = outliers.map(|f| (f, outlier_size));
            match (monte_carlo, out) {
                (Some(_), _) if planted.is_some() => Err(Error::input(
                    Location::default().field("--outliers"),
                    "planted outliers are for a single campaign, not with --monte-carlo",
                )),
                (Some(runs), out) => montecarlo::run(&setup, &opts, runs, out.as_deref(), json, quiet),
                (None, Some(out)) => run_simulate(&setup, &opts, planted, &out, quiet, json),
                (None, None) => Err(Error::input(Location::default().field("--out"), "give the output folder")),
            }
        })(),
        Command::Index {
            mechanism,
            json,
            parameters,
        } => run_index(&mechanism, json, parameters),
        Command::Bench {
            planar: true,
            ants,
            iterations,
            ..
        } => bench_planar::run(ants, iterations, quiet),
        Command::Bench { poses, .. } if poses.contains(&0) => Err(Error::input(
            Location::default().field("--poses"),
            "each campaign size must be at least 1 pose",
        )),
        Command::Bench {
            poses,
            repeat: _,
            monte_carlo: Some(runs),
            ..
        } => bench::monte_carlo(poses.first().copied().unwrap_or(1000).max(1), runs.max(1), quiet),
        Command::Bench {
            setup: Some(setup),
            repeat,
            stages,
            ..
        } => bench::run_setup(&setup, repeat.max(1), stages, quiet),
        Command::Bench { poses, repeat, stages, .. } => bench::run(&poses, repeat.max(1), stages, quiet),
        Command::Convert {
            input,
            out,
            base_link,
            tip_link,
            flange_link,
            convention,
        } => convert::run(
            &input,
            out.as_deref(),
            (base_link.as_deref(), tip_link.as_deref(), flange_link.as_deref()),
            &convention,
        ),
        Command::Methods { poses, seeds } => methods::run(poses, seeds.max(1), quiet),
        Command::Compensate { calibrated, targets, out } => compensate::run(&calibrated, &targets, &out, quiet),
        Command::Plan(req) => plan::run(&req, quiet),
        Command::Pattern(which) => pattern::run(&which, quiet),
        Command::Study(which) => study::run(&which, quiet),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

fn run_calibrate(setup_path: &Path, out: &Path, json: bool, timings: bool, quiet: bool) -> Result<ExitCode, Error> {
    let clock = progress::StageClock::start();
    // The output folder first: nothing is read or computed for results that cannot be kept.
    commands::writable_dir(out)?;
    let stages = progress::spinner(quiet);
    let observer = progress::stages_timed(&stages, clock.clone());
    let done = (|| {
        observer.stage(&format!("reading {}", setup_path.display()));
        let mut s = setup::load(setup_path)?;
        observer.stage("reading the data");
        let (calib, valid) = s.load_data()?;
        s.spec.options.progress = observer.clone();
        let c = commands::calibrate_campaign(&s, &calib, valid.as_ref(), Some(out))?;
        Ok::<_, Error>((s, calib, c))
    })();
    stages.finish_and_clear();
    let (s, calib, c) = done?;
    if timings {
        print_timings(&clock, c.writing_times);
    }
    for w in &c.warnings {
        eprintln!("warning: {w}");
    }
    let (o, r) = (&c.outcome, &c.result);
    if json {
        println!("{}", serde_json::to_string_pretty(r).expect("json"));
    } else if !quiet {
        println!(
            "{}: {} after {} iterations ({}); {} identified, {} unidentifiable",
            s.name,
            if r.converged { "converged" } else { "NOT converged" },
            r.iterations,
            r.termination,
            o.free.len(),
            r.unidentifiable.len()
        );
        if r.calibration.rms_after.is_nan() {
            println!(
                "calibration: {} rows of {} data (no tool-point errors: see the notes in result.json)",
                calib.poses.len(),
                s.spec.blocks[0].kind.name()
            );
        } else {
            println!(
                "calibration: {} poses, rms {:.4} mm -> {:.4} mm (max {:.4} mm)",
                r.calibration.poses,
                r.calibration.rms_before * 1e3,
                r.calibration.rms_after * 1e3,
                r.calibration.max_after * 1e3
            );
        }
        if let Some(v) = &r.validation {
            println!(
                "validation:  {} poses, rms {:.4} mm -> {:.4} mm (max {:.4} mm)",
                v.poses,
                v.rms_before * 1e3,
                v.rms_after * 1e3,
                v.max_after * 1e3
            );
        }
        let corrections = if o.solve.corrected.is_some() {
            format!(", {}", commands::CORRECTIONS_CSV)
        } else {
            String::new()
        };
        println!(
            "wrote {}/result.json, calibrated.toml, errors.csv{corrections}, report.html",
            out.display()
        );
    }
    if !r.converged {
        eprintln!(
            "error: the estimator did not converge ({}); the results are written to {} but are not a solution",
            r.termination,
            out.display()
        );
    } else if r.degenerate {
        eprintln!(
            "error: the fit is a suspected degenerate exact solution (see the warnings); the results are written to {}",
            out.display()
        );
    }
    Ok(if r.converged && !r.degenerate {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

fn run_simulate(
    setup_path: &Path,
    opts: &sim::SimOptions,
    planted: Option<(f64, Option<f64>)>,
    out: &Path,
    quiet: bool,
    json: bool,
) -> Result<ExitCode, Error> {
    let s = setup::load(setup_path)?;
    let opts = &sim::SimOptions {
        outliers: planted.map(|(f, size)| commands::gross_errors(f, size, &s.units)).transpose()?,
        ..opts.clone()
    };
    let (summary, warning) = commands::simulate_into(&s, opts, out)?;
    if let Some(w) = warning {
        eprintln!("warning: {w}");
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&summary).expect("json"));
    } else if !quiet {
        println!(
            "wrote {}/setup.toml with {} calibration and {} validation poses (seed {}); the truth is in truth.toml and truth.json",
            out.display(),
            opts.poses,
            opts.validation_poses,
            opts.seed
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn run_index(path: &Path, json: bool, parameters: Option<usize>) -> Result<ExitCode, Error> {
    let (v, text) = commands::index_of(path, parameters)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&v).expect("json"));
    } else {
        println!("{text}");
    }
    Ok(ExitCode::SUCCESS)
}
