//! `loopcal plan`: which poses, how many, and what accuracy an instrument will give, before
//! the campaign (exchange format "Planning"). The poses come from `loopcal_core::plan`; this
//! module prints them, writes the joint targets and the plots.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use loopcal_core::analysis::observability::Criterion;
use loopcal_core::calibrate::BlockSpec;
use loopcal_core::io::output::write_file;
use loopcal_core::io::plan::{read_candidates, targets_csv};
use loopcal_core::io::setup::{self, Setup};
use loopcal_core::loops::{registry, Noise};
use loopcal_core::plan::{box_candidates, how_many, plan, pool, predict, select, PlanOptions};
use loopcal_core::sim::{monte_carlo, SimOptions};
use loopcal_core::{Error, Location};

use crate::{plots, progress};

/// What `loopcal plan` was asked (its command-line arguments).
#[derive(Debug, clap::Args)]
pub struct Request {
    /// Setup file (its data files need not exist).
    pub setup: PathBuf,
    /// Poses to plan (K).
    #[arg(long, default_value_t = 30)]
    pub poses: usize,
    /// Joint targets to write (CSV).
    #[arg(long)]
    pub out: PathBuf,
    /// Random candidate configurations within the joint limits.
    #[arg(long, default_value_t = 2000)]
    pub candidates: usize,
    /// A CSV of candidate configurations (the setup's joint columns) instead.
    #[arg(long)]
    pub candidates_file: Option<PathBuf>,
    /// Candidates reaching random points of this box by inverse kinematics instead:
    /// `xmin,ymin,zmin,xmax,ymax,zmax` in the setup's length unit.
    #[arg(long, allow_hyphen_values = true)]
    pub workspace_box: Option<String>,
    /// Criterion to maximise.
    #[arg(long, default_value = "d-optimal")]
    pub criterion: String,
    /// Seed of every draw.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
    /// Also the predicted error against the number of poses (table and SVG).
    #[arg(long)]
    pub how_many: bool,
    /// Also every instrument on this arm with the same pose budget (table and SVG).
    #[arg(long)]
    pub compare_instruments: bool,
    /// Monte Carlo runs per instrument for --compare-instruments (0: prediction only).
    #[arg(long, default_value_t = 0)]
    pub monte_carlo: usize,
    /// Planes of a `plane` campaign.
    #[arg(long, default_value_t = 1)]
    pub planes: usize,
}

/// The box `xmin,ymin,zmin,xmax,ymax,zmax` in `unit` metres, as SI corners.
fn parse_box(text: &str, unit: f64) -> Result<([f64; 3], [f64; 3]), Error> {
    let bad = |why: String| Error::input(Location::default().field("--workspace-box"), why);
    let v: Vec<f64> = text
        .split(',')
        .map(|t| t.trim().parse::<f64>().ok().filter(|x| x.is_finite()))
        .collect::<Option<Vec<f64>>>()
        .ok_or_else(|| bad(format!("`{text}` is not six finite numbers xmin,ymin,zmin,xmax,ymax,zmax")))?;
    if v.len() != 6 {
        return Err(bad(format!(
            "`{text}` has {} numbers, expected six: xmin,ymin,zmin,xmax,ymax,zmax",
            v.len()
        )));
    }
    for (k, axis) in ["x", "y", "z"].iter().enumerate() {
        if v[k] >= v[k + 3] {
            return Err(bad(format!("{axis}min {} is not below {axis}max {}", v[k], v[k + 3])));
        }
    }
    Ok(([v[0] * unit, v[1] * unit, v[2] * unit], [v[3] * unit, v[4] * unit, v[5] * unit]))
}

/// A file beside `out` with `suffix` instead of its extension.
fn beside(out: &Path, suffix: &str) -> PathBuf {
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "plan".into());
    out.with_file_name(format!("{stem}{suffix}"))
}

fn um(v: f64) -> String {
    format!("{:.2} um", v * 1e6)
}

/// Runs `loopcal plan`.
pub fn run(req: &Request, quiet: bool) -> Result<ExitCode, Error> {
    crate::commands::writable_file(&req.out)?;
    let s = setup::load(&req.setup)?;
    let criterion = Criterion::from_name(&req.criterion).ok_or_else(|| {
        let names: Vec<&str> = Criterion::ALL.iter().map(|c| c.name()).collect();
        Error::input(
            Location::default().field("--criterion"),
            format!("unknown criterion `{}` (expected one of {})", req.criterion, names.join(", ")),
        )
    })?;
    if req.candidates == 0 {
        return Err(Error::input(Location::default().field("--candidates"), "must be at least 1"));
    }
    if req.candidates_file.is_some() && req.workspace_box.is_some() {
        return Err(Error::input(
            Location::default().field("--workspace-box"),
            "give --candidates-file or --workspace-box, not both",
        ));
    }
    let mut notes = Vec::new();
    let given = match (&req.candidates_file, &req.workspace_box) {
        (Some(f), _) => Some(read_candidates(f, &s)?),
        (None, Some(b)) => {
            let (lo, hi) = parse_box(b, s.units.length)?;
            let (list, missed) = box_candidates(&s.spec, lo, hi, req.candidates, req.seed);
            if list.is_empty() {
                return Err(Error::input(
                    Location::default().field("--workspace-box"),
                    format!(
                        "the arm reaches none of {} points drawn in the box within its joint limits",
                        req.candidates
                    ),
                ));
            }
            notes.push(format!(
                "{} of {} box points reached by inverse kinematics of the nominal model ({missed} out of reach)",
                list.len(),
                req.candidates
            ));
            Some(list)
        }
        (None, None) => None,
    };
    let opts = PlanOptions {
        poses: req.poses,
        candidates: req.candidates,
        given,
        criterion,
        seed: req.seed,
        planes: req.planes,
    };
    let p = plan(&s.spec, &opts).map_err(|e| s.locate(e))?;
    let configs: Vec<(usize, Vec<f64>)> = p.chosen.iter().map(|&i| p.pool.configs[i].clone()).collect();
    write_file(&req.out, &targets_csv(&s, &configs))?;
    let names: Vec<String> = p.pool.free.iter().map(|&k| p.pool.layout.params[k].name.clone()).collect();
    let pr = &p.prediction;
    let (curve, curve_text) = if req.how_many {
        how_many_table(&s, &opts, &p.pool, req, quiet)?
    } else {
        (Vec::new(), String::new())
    };
    let (instruments, instruments_text) = if req.compare_instruments {
        compare(&s, &opts, req, quiet)?
    } else {
        (Vec::new(), String::new())
    };
    if req.json {
        let std: serde_json::Map<String, serde_json::Value> =
            names.iter().zip(&pr.std).map(|(n, v)| (n.clone(), serde_json::json!(v))).collect();
        let v = serde_json::json!({
            "poses": configs.len(),
            "criterion": criterion.name(),
            "predicted": {"std": std, "position_rms": pr.position_rms},
            "observability": pr.indices,
            "min_poses": p.pool.min_poses,
            "candidates": p.pool.jacobians.len(),
            "out": req.out,
            "how_many": curve.iter().map(|(k, e)| serde_json::json!({"poses": k, "position_rms": e})).collect::<Vec<_>>(),
            "instruments": instruments,
        });
        println!("{}", serde_json::to_string_pretty(&v).expect("json"));
    } else if !quiet {
        let (singular, outside) = p.pool.left_out;
        println!(
            "{}: {} poses planned from {} candidates by {} ({singular} near-singular and {outside} outside the limits left out); at least {} poses needed",
            s.name,
            configs.len(),
            p.pool.jacobians.len(),
            criterion.name(),
            p.pool.min_poses
        );
        for n in notes.iter().chain(&p.pool.notes) {
            println!("note: {n}");
        }
        println!(
            "predicted (Cramér–Rao, stated noise): tool-point error over the workspace {} RMS; O1 {:.3e}, O3 {:.3e}, O4 {:.3e}, O5 {:.3e}, D {:.3e}",
            um(pr.position_rms),
            pr.indices.o1,
            pr.indices.o3,
            pr.indices.o4,
            pr.indices.o5,
            pr.indices.d_optimality
        );
        println!("| parameter | predicted std |\n|---|---:|");
        for (n, (k, v)) in names.iter().zip(p.pool.free.iter().zip(&pr.std)) {
            let q = p.pool.layout.params[*k].quantity;
            println!("| {n} | {} |", crate::report::show_std(*v, q));
        }
        println!("wrote {}", req.out.display());
    }
    if !req.json && !quiet {
        print!("{curve_text}{instruments_text}");
    }
    Ok(ExitCode::SUCCESS)
}

/// The predicted error against K (K, RMS), its table, and `<out>.how-many.svg`.
fn how_many_table(
    s: &Setup,
    opts: &PlanOptions,
    pool: &loopcal_core::plan::Pool,
    req: &Request,
    quiet: bool,
) -> Result<(Vec<(usize, f64)>, String), Error> {
    let min = pool.min_poses;
    let top = (3 * min).max(opts.poses).max(min + 4);
    let step = ((top - min) / 12).max(1);
    let ks: Vec<usize> = (min..=top).filter(|k| *k == opts.poses || (k - min) % step == 0).collect();
    let spinner = progress::spinner(quiet);
    spinner.set_message(format!("planning and predicting {} campaign sizes", ks.len()));
    let curve = how_many(pool, &ks, opts.criterion, &s.spec.limits, opts.seed);
    spinner.finish_and_clear();
    let mut text = String::from("\n| poses K | predicted tool-point error (RMS) | |\n|---:|---:|---|\n");
    for (k, e) in &curve {
        let mark = match (*k == min, *k == opts.poses) {
            (true, _) => "least K of the calibration index",
            (_, true) => "planned",
            _ => "",
        };
        text += &format!("| {k} | {} | {mark} |\n", um(*e));
    }
    let pts: Vec<(f64, f64)> = curve.iter().map(|&(k, e)| (k as f64, e * 1e6)).collect();
    let svg = plots::line_with_mark(
        "Predicted error against the number of poses",
        "planned poses K",
        "tool-point error RMS (um)",
        &pts,
        Some(min as f64),
    );
    let file = beside(&req.out, ".how-many.svg");
    write_file(&file, &svg)?;
    text += &format!("wrote {} (dashed: the least K, {min})\n", file.display());
    Ok((curve, text))
}

/// An instrument of the comparison: name, loop kind, sigma (m) and angle sigma (rad).
const INSTRUMENTS: [(&str, &str, f64, f64); 5] = [
    ("laser tracker", "position", 2.0e-5, 0.0),
    ("optical tracker", "position", 1.25e-4, 0.0),
    ("magnetic tracker", "pose", 2.5e-3, 0.5 * std::f64::consts::PI / 180.0),
    ("ball bar", "ballbar", 1.0e-6, 0.0),
    ("plane probe", "plane", 5.0e-6, 0.0),
];

/// Every instrument on the setup's arm with the same pose budget: the predicted (and with
/// `--monte-carlo`, observed) tool-point accuracy, as JSON rows, a table and
/// `<out>.instruments.svg`.
fn compare(s: &Setup, opts: &PlanOptions, req: &Request, quiet: bool) -> Result<(Vec<serde_json::Value>, String), Error> {
    let bar = progress::bar(
        (INSTRUMENTS.len() * req.monte_carlo) as u64,
        "{bar:40} {pos}/{len} {msg}",
        quiet || req.monte_carlo == 0,
    );
    let mut rows = Vec::new();
    for (name, kind, sigma, sigma_angle) in INSTRUMENTS {
        let mut spec = s.spec.clone();
        spec.blocks = vec![BlockSpec {
            name: kind.into(),
            kind: registry::find(kind).expect("a built-in kind"),
            noise: Noise { sigma, sigma_angle },
        }];
        spec.guesses.clear();
        let o = PlanOptions {
            given: None,
            ..opts.clone()
        };
        let result = pool(&spec, &o).and_then(|p| {
            let set = select(&p, opts.poses, opts.criterion)?;
            let pred = predict(&p, &set, &spec.limits, opts.seed);
            let configs: Vec<(usize, Vec<f64>)> = set.iter().map(|&i| p.configs[i].clone()).collect();
            Ok((p.free.len(), pred, configs, p.geometry()))
        });
        let (free, pred, configs, geometry) = match result {
            Ok(r) => r,
            Err(e) => {
                rows.push((name, kind, sigma, sigma_angle, None, e.to_string()));
                continue;
            }
        };
        let observed = (req.monte_carlo > 0).then(|| {
            bar.set_message(name);
            // The campaign the plan was made for: its constraint, and the robot's base where
            // the loop cannot see an instrument frame.
            let mut spec = spec.clone();
            spec.base_known |= !spec.blocks.iter().any(|b| b.kind.flags().registers_base);
            let sim = SimOptions {
                seed: opts.seed.wrapping_mul(1000),
                validation_poses: 100,
                configurations: Some(configs.clone()),
                geometry,
                planes: opts.planes,
                ..Default::default()
            };
            monte_carlo(&spec, &sim, req.monte_carlo, &|| bar.inc(1)).position_rms
        });
        rows.push((
            name,
            kind,
            sigma,
            sigma_angle,
            Some((free, pred.position_rms, observed)),
            String::new(),
        ));
    }
    bar.finish_and_clear();
    let mut text = format!(
        "\n{} poses per instrument, planned by {}; accuracy is the calibrated tool point against the true one over the workspace (RMS).\n\
| instrument | kind | noise | identified parameters | predicted accuracy | observed accuracy ({} runs) |\n|---|---|---|---:|---:|---:|\n",
        opts.poses,
        opts.criterion.name(),
        req.monte_carlo
    );
    let mut json = Vec::new();
    for (name, kind, sigma, sa, r, why) in &rows {
        let noise = if *sa > 0.0 {
            format!("{:.3} mm, {:.2} deg", sigma * 1e3, sa.to_degrees())
        } else {
            format!("{:.3} mm", sigma * 1e3)
        };
        match r {
            Some((free, pred, obs)) => {
                text += &format!(
                    "| {name} | {kind} | {noise} | {free} | {} | {} |\n",
                    um(*pred),
                    obs.map_or("-".into(), um)
                );
                json.push(
                    serde_json::json!({"instrument": name, "kind": kind, "sigma": sigma, "sigma_angle": sa,
                    "parameters": free, "predicted_position_rms": pred, "observed_position_rms": obs}),
                );
            }
            None => {
                text += &format!("| {name} | {kind} | {noise} | - | {why} | - |\n");
                json.push(serde_json::json!({"instrument": name, "kind": kind, "error": why}));
            }
        }
    }
    text += "Loops without a length reference (ball bar, plane) hold the longest link at nominal: their predicted accuracy leaves out that link's own error, which the observed accuracy includes.\n";
    let labels: Vec<String> = rows.iter().map(|r| r.0.to_string()).collect();
    let values: Vec<f64> = rows
        .iter()
        .map(|r| r.4.map_or(f64::NAN, |(_, pred, obs)| obs.unwrap_or(pred) * 1e6))
        .collect();
    let what = if req.monte_carlo > 0 { "observed" } else { "predicted" };
    let svg = plots::bars(
        &format!("Tool-point accuracy by instrument ({what}, {} poses)", opts.poses),
        "RMS error (um)",
        &labels,
        &values,
    );
    let file = beside(&req.out, ".instruments.svg");
    write_file(&file, &svg)?;
    text += &format!("wrote {}\n", file.display());
    Ok((json, text))
}
