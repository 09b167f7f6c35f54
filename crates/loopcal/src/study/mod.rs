//! `loopcal study`: simulated studies that reproduce a paper's comparison.
//!
//! `screw-axis` (seed 003, Table 5): open loop, the Jacobian measurement method and circle
//! point analysis on the same true Sarcos-like arms, first with the paper's sensors, then
//! with every sensor equally good.
//!
//! `heavy-load` (seed 002): the heavy-load planar arm's sensitivity, patterns, global and
//! local calibration, servo rounding, repeatability and feedforward, on a simulated arm.

pub mod heavy_load;
mod screw_axis;
mod sensors;

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Subcommand};
use loopcal_core::io::output::write_file;
use loopcal_core::Error;
use rayon::prelude::*;

use crate::plots;
use screw_axis::{Method, Score, ARMS};
use sensors::Sensors;

/// The studies.
#[derive(Subcommand)]
pub enum Study {
    /// Seed 003's Table 5, simulated: open loop, Jacobian and circle point analysis on the
    /// same true Sarcos-like 5-DOF and 7-DOF arms, with the paper's sensors and with every
    /// sensor equally good. Writes report.html and study.json into --out.
    #[command(after_help = "Example:\n  loopcal study screw-axis --seed 1 --out out/study-screw-axis")]
    ScrewAxis(ScrewAxisArgs),
    /// Seed 002's whole study on a simulated heavy-load planar arm: sensitivity (Figures
    /// 5-8), patterns, global and local calibration (Tables II, IV), servo rounding (Table
    /// V, Figures 19-20), repeatability and feedforward (Table VI, Figures 24-25). Writes
    /// report.html and study.json into --out.
    #[command(after_help = "Example:\n  loopcal study heavy-load --seed 1 --out out/study-heavy-load")]
    HeavyLoad(heavy_load::HeavyLoadArgs),
}

/// Options of `study screw-axis`.
#[derive(Args)]
pub struct ScrewAxisArgs {
    /// Seed of the true arms and of every campaign.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Seeded true arms per table row (the mean is reported).
    #[arg(long, default_value_t = 20)]
    runs: u64,
    /// Output folder (created if missing).
    #[arg(long, default_value = "out/study-screw-axis")]
    out: PathBuf,
}

/// Runs a study.
pub fn run(study: &Study, quiet: bool) -> Result<ExitCode, Error> {
    match study {
        Study::ScrewAxis(a) => screw_axis_study(a, quiet),
        Study::HeavyLoad(a) => heavy_load::run(a, quiet),
    }
}

/// One table row: an arm, a sensor set, a method, and its runs' scores (or why it failed).
struct Row {
    arm: &'static str,
    sensors: usize,
    method: Method,
    scores: Vec<Result<Score, String>>,
}

impl Row {
    fn ok(&self) -> Vec<Score> {
        self.scores.iter().filter_map(|s| s.as_ref().ok().copied()).collect()
    }
    fn mean(&self, f: fn(&Score) -> f64) -> f64 {
        let ok = self.ok();
        ok.iter().map(f).sum::<f64>() / ok.len() as f64
    }
    /// Standard deviation over the runs.
    fn sd(&self, f: fn(&Score) -> f64) -> f64 {
        let ok = self.ok();
        let m = self.mean(f);
        (ok.iter().map(|s| (f(s) - m).powi(2)).sum::<f64>() / (ok.len().max(2) - 1) as f64).sqrt()
    }
    fn failures(&self) -> Vec<&str> {
        self.scores.iter().filter_map(|s| s.as_ref().err().map(|e| e.as_str())).collect()
    }
}

/// The paper's Table 5 (measured on the real arm against the manufacturer's table):
/// method, length RMS (mm), angle RMS (deg).
const PAPER: [(&str, f64, f64); 3] = [("open loop", 2.0, 0.3), ("Jacobian", 17.0, 0.4), ("CPA", 45.0, 1.2)];

fn screw_axis_study(a: &ScrewAxisArgs, quiet: bool) -> Result<ExitCode, Error> {
    crate::commands::writable_dir(&a.out)?;
    let sets = [Sensors::paper(), Sensors::equal()];
    let runs = a.runs.max(1);
    // The true arms, one per (arm, run), shared by every method and sensor set.
    let truths: Vec<Vec<Vec<(String, f64)>>> = ARMS
        .iter()
        .enumerate()
        .map(|(i, (_, text))| {
            (0..runs)
                .map(|r| screw_axis::truth_for(text, a.seed * 1000 + 100 * i as u64 + r))
                .collect()
        })
        .collect::<Result<_, _>>()?;
    let mut jobs = Vec::new();
    for (i, _) in ARMS.iter().enumerate() {
        for s in 0..sets.len() {
            for method in Method::ALL {
                for r in 0..runs {
                    jobs.push((i, s, method, r));
                }
            }
        }
    }
    let bar = crate::progress::bar(jobs.len() as u64, "{bar:40} {pos}/{len} campaigns {elapsed}", quiet);
    let scores: Vec<Result<Score, String>> = jobs
        .par_iter()
        .map(|&(i, s, method, r)| {
            let seed = a.seed * 1_000_000 + 10_000 * i as u64 + 1000 * s as u64 + r;
            let out = screw_axis::run(ARMS[i].1, method, &sets[s], &truths[i][r as usize], seed).map_err(|e| e.to_string());
            bar.inc(1);
            out
        })
        .collect();
    bar.finish_and_clear();
    let mut rows: Vec<Row> = Vec::new();
    for (job, score) in jobs.iter().zip(scores) {
        let (i, s, method, _) = *job;
        match rows.last_mut() {
            Some(row) if row.arm == ARMS[i].0 && row.sensors == s && row.method == method => row.scores.push(score),
            _ => rows.push(Row {
                arm: ARMS[i].0,
                sensors: s,
                method,
                scores: vec![score],
            }),
        }
    }
    let nominal: Vec<(f64, f64)> = ARMS
        .iter()
        .enumerate()
        .map(|(i, (_, text))| {
            let all: Vec<(f64, f64)> = truths[i]
                .iter()
                .map(|t| screw_axis::nominal_score(text, t))
                .collect::<Result<_, _>>()?;
            let m = all.len() as f64;
            Ok((all.iter().map(|x| x.0).sum::<f64>() / m, all.iter().map(|x| x.1).sum::<f64>() / m))
        })
        .collect::<Result<_, Error>>()?;
    let text = terminal(&rows, &sets, &nominal, runs);
    println!("{text}");
    let html = html(&rows, &sets, &nominal, runs, a.seed);
    let page = a.out.join("report.html");
    write_file(&page, &html)?;
    let json = serde_json::json!({
        "study": "screw-axis",
        "seed": a.seed,
        "runs": runs,
        "paper_table_5": PAPER.iter().map(|(m, l, an)| serde_json::json!({"method": m, "length_rms_mm": l, "angle_rms_deg": an})).collect::<Vec<_>>(),
        "nominal": ARMS.iter().zip(&nominal).map(|((arm, _), (l, an))| serde_json::json!({"arm": arm, "length_rms_m": l, "angle_rms_rad": an})).collect::<Vec<_>>(),
        "rows": rows.iter().map(|r| serde_json::json!({
            "arm": r.arm,
            "sensors": sets[r.sensors].label,
            "method": r.method.name(),
            "protocol": r.method.protocol(),
            "length_rms_m": r.mean(|s| s.length),
            "angle_rms_rad": r.mean(|s| s.angle),
            "validation_rms_m": r.mean(|s| s.validation),
            "length_rms_sd_m": r.sd(|s| s.length),
            "angle_rms_sd_rad": r.sd(|s| s.angle),
            "validation_rms_sd_m": r.sd(|s| s.validation),
            "runs": r.ok().len(),
            "failures": r.failures(),
        })).collect::<Vec<_>>(),
    });
    let file = a.out.join("study.json");
    write_file(&file, &serde_json::to_string_pretty(&json).expect("JSON"))?;
    if !quiet {
        eprintln!("wrote {} and {}", page.display(), file.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// `v` in mm with three significant figures at most.
fn mm(v: f64) -> String {
    if !v.is_finite() {
        return "-".into();
    }
    let mm = v * 1e3;
    if mm >= 10.0 {
        format!("{mm:.1}")
    } else if mm >= 0.1 {
        format!("{mm:.3}")
    } else {
        format!("{mm:.2e}")
    }
}

fn deg(v: f64) -> String {
    if !v.is_finite() {
        return "-".into();
    }
    let d = v.to_degrees();
    if d >= 0.01 {
        format!("{d:.3}")
    } else {
        format!("{d:.2e}")
    }
}

/// A row's three figures (mean and, over several runs, the runs' standard deviation), or
/// its failure.
fn figures(r: &Row) -> [String; 3] {
    if r.ok().is_empty() {
        let why = r.failures().first().copied().unwrap_or("no run").to_string();
        return [format!("failed: {why}"), "-".into(), "-".into()];
    }
    let several = r.ok().len() > 1;
    let show = |f: fn(&Score) -> f64, fmt: fn(f64) -> String| {
        if several {
            format!("{} ({})", fmt(r.mean(f)), fmt(r.sd(f)))
        } else {
            fmt(r.mean(f))
        }
    };
    let mut out = [show(|s| s.length, mm), show(|s| s.angle, deg), show(|s| s.validation, mm)];
    let failed = r.failures().len();
    if failed > 0 {
        out[0] += &format!(" [{failed} of {} runs failed: {}]", r.scores.len(), r.failures()[0]);
    }
    out
}

fn terminal(rows: &[Row], sets: &[Sensors], nominal: &[(f64, f64)], runs: u64) -> String {
    let mut t = String::new();
    let _ = writeln!(
        t,
        "Screw-axis study (seed 003, Table 5): RMS error of the DH length (dl) and angle (da) parameters the axes determine, against the true arm (equation 16), and position RMS on 50 noise-free validation poses; mean (standard deviation) over {runs} true arms per row."
    );
    for (s, set) in sets.iter().enumerate() {
        let _ = writeln!(t, "\n{}:\n", set.label);
        let _ = writeln!(
            t,
            "| arm | method | dl (mm) | da (deg) | validation (mm) |\n|---|---|---:|---:|---:|"
        );
        for (i, (arm, _)) in ARMS.iter().enumerate() {
            let _ = writeln!(t, "| {arm} | nominal table | {} | {} | - |", mm(nominal[i].0), deg(nominal[i].1));
            for r in rows.iter().filter(|r| r.sensors == s && r.arm == *arm) {
                let [l, a, v] = figures(r);
                let _ = writeln!(t, "| {arm} | {} | {l} | {a} | {v} |", r.method.name());
            }
        }
    }
    let _ = writeln!(
        t,
        "\nThe paper (real 5-DOF arm, against the manufacturer's table): open loop 2 mm / 0.3 deg, Jacobian 17 mm / 0.4 deg, CPA 45 mm / 1.2 deg."
    );
    t
}

fn html(rows: &[Row], sets: &[Sensors], nominal: &[(f64, f64)], runs: u64, seed: u64) -> String {
    let mut h = String::new();
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>loopcal screw-axis study</title>\
<style>{}</style></head><body>\n<h1>Screw-axis measurement compared (seed 003, Table 5, simulated)</h1>\n",
        crate::report::STYLE
    );
    let _ = write!(
        h,
        "<p>Each row calibrates the same {runs} true arms (seed {seed}; the truth departs from the nominal table by 1 mm and 2 mrad per parameter), \
one campaign per arm and method. <b>dl</b> and <b>da</b> are equation 16 of the paper: the RMS error of the DH length (a, d) and angle (alpha, theta) \
parameters that the joint axes determine (DH a_j, alpha_j for j &lt; n, d_j, theta_j for 1 &lt; j &lt; n; the paper's n/a terms depend on the base and \
end-effector fixtures), against the truth. <b>validation</b> is the position RMS of the calibrated model on 50 noise-free random poses of that campaign's \
own endpoint.</p>\n<h2>Protocols</h2>\n<table><tr><th>method</th><th>protocol</th></tr>\n"
    );
    for m in Method::ALL {
        let _ = writeln!(
            h,
            "<tr><td>{}</td><td style=\"text-align:left\">{}</td></tr>",
            m.name(),
            m.protocol()
        );
    }
    h.push_str("</table>\n");
    h.push_str(
        "<p><b>Where each method's error comes from.</b> Open loop fits every pose's tracker reading and joint readings: the trackers' error \
averages over 250 poses, but the joint angle sensors' nonlinearity enters every equation and is partly absorbed into the parameters. Circle point \
analysis takes each axis from the tracker's points alone (the joint readings of a moving joint are not used), and the joint readings only at the \
measurement configuration for the offsets (theta), so a nonlinear angle sensor costs it an offset error per joint. The Jacobian method takes the axes \
from a few torque and wrench readings at three configurations: the wrist sensor's coupling error is systematic, and its noise averages over far fewer \
readings. The validation error is measured through the same joint angle sensors, so it includes their nonlinearity, which no kinematic model \
represents; the second set of sensors shows the methods' own ordering.</p>\n",
    );
    let mut figure = 0;
    for (s, set) in sets.iter().enumerate() {
        let _ = write!(h, "<h2>{}</h2>\n<p>{}</p>\n", capitalised(set.label), sensor_line(set));
        h.push_str("<table><tr><th>arm</th><th>method</th><th>dl (mm)</th><th>da (deg)</th><th>validation (mm)</th></tr>\n");
        let (mut labels, mut lengths, mut angles) = (Vec::new(), Vec::new(), Vec::new());
        for (i, (arm, _)) in ARMS.iter().enumerate() {
            let _ = writeln!(
                h,
                "<tr><td>{arm}</td><td>nominal table</td><td>{}</td><td>{}</td><td>-</td></tr>",
                mm(nominal[i].0),
                deg(nominal[i].1)
            );
            for r in rows.iter().filter(|r| r.sensors == s && r.arm == *arm) {
                let [l, a, v] = figures(r);
                let _ = writeln!(
                    h,
                    "<tr><td>{arm}</td><td>{}</td><td>{l}</td><td>{a}</td><td>{v}</td></tr>",
                    r.method.name()
                );
                labels.push(format!("{} {}", arm.trim_start_matches("Sarcos-like "), r.method.name()));
                lengths.push(r.mean(|s| s.length) * 1e3);
                angles.push(r.mean(|s| s.angle).to_degrees());
            }
        }
        h.push_str("</table>\n");
        for (what, unit, values) in [("length", "dl (mm)", &lengths), ("angle", "da (deg)", &angles)] {
            figure += 1;
            let svg = plots::bars(&format!("RMS {what} parameter error, {}", set.label), unit, &labels, values);
            let _ = writeln!(
                h,
                "<figure>{svg}<figcaption><b>Figure {figure}.</b> Equation 16's {what} figure per arm and method, {}.</figcaption></figure>",
                set.label
            );
        }
    }
    h.push_str("<h2>The paper</h2>\n<table><tr><th>method</th><th>dl (mm)</th><th>da (deg)</th></tr>\n");
    for (m, l, a) in PAPER {
        let _ = writeln!(h, "<tr><td>{m}</td><td>{l}</td><td>{a}</td></tr>");
    }
    h.push_str(
        "</table>\n<p>The paper's figures are measured on the real 5-DOF arm against the manufacturer's table (itself not the truth); the study's are against the simulated truth.</p>\n",
    );
    let _ = write!(
        h,
        "<footer>Written by loopcal {}.</footer>\n</body></html>",
        env!("CARGO_PKG_VERSION")
    );
    h
}

fn capitalised(s: &str) -> String {
    let mut c = s.chars();
    c.next()
        .map_or(String::new(), |f| f.to_uppercase().collect::<String>() + c.as_str())
}

/// The sensor set in one sentence.
fn sensor_line(s: &Sensors) -> String {
    format!(
        "Optical tracker {} mm per marker (noise {} mm per sample); magnetic tracker {} mm and {} deg; wrist force/torque sensor: coupling {} % of full scale, noise {} % of full scale; \
joint torque sensors: noise {} % of full scale; joint angle sensors: {}-bit with {} counts of noise and {} % linearity.",
        s.optical.0 * 1e3,
        s.optical.1 * 1e3,
        s.magnetic.0 * 1e3,
        s.magnetic.1.to_degrees(),
        s.ft.0 * 100.0,
        s.ft.1 * 100.0,
        s.torque * 100.0,
        s.encoder.bits,
        s.encoder_noise_counts,
        s.encoder.linearity * 100.0
    )
}
