//! The human-readable calibration report: one self-contained HTML file with inline SVG
//! (no scripts, no external resources).
//!
//! Key numbers carry element ids for tools and tests: `converged`, `iterations`,
//! `identified-count`, `unidentifiable-count`, `{calibration,validation}-{rms,max}-{before,after}`,
//! `variance-factor`, `condition-number`, `rank`, `o1`; the strongly correlated pairs are
//! the table `strong-correlations`.

use std::fmt::Write;

use rayon::prelude::*;

use loopcal_core::analysis::covariance::correlation;
use loopcal_core::calibrate::{whitened_residuals, Outcome, Status};
use loopcal_core::campaign::PoseRecord;
use loopcal_core::io::output::{ErrorSummary, ResultJson};
use loopcal_core::io::setup::Setup;
use loopcal_core::io::text::escape_markup as esc;
use loopcal_core::model::JointType;
use loopcal_core::params::Quantity;

use crate::plots;

/// |ρ| above which a pair of identified parameters is listed as strongly correlated.
pub const STRONG_CORRELATION: f64 = 0.9;

/// Most strongly correlated pairs listed.
const MAX_PAIRS: usize = 25;

/// Formats a value in display units for its quantity.
fn show(v: f64, q: Quantity) -> String {
    match q {
        Quantity::Length => format!("{:.6} mm", v * 1e3),
        Quantity::Angle => format!("{:.6} °", v.to_degrees()),
        Quantity::Ratio => format!("{v:.3e}"),
        Quantity::Compliance => format!("{v:.3e} rad/(N m)"),
        Quantity::LinearCompliance => format!("{v:.3e} m/N"),
    }
}

pub use crate::display::show_std;

/// A length in m as shown in the report (and by the command line): "0.0105 mm".
pub fn mm(v: f64) -> String {
    format!("{:.4} mm", v * 1e3)
}

/// Three lengths (m) in millimetres: x, y, z.
fn triple(v: [f64; 3]) -> String {
    format!("{:.4}, {:.4}, {:.4} mm", v[0] * 1e3, v[1] * 1e3, v[2] * 1e3)
}

pub const STYLE: &str = "\
body{font-family:sans-serif;max-width:1120px;margin:2em auto;padding:0 1em;color:#222;line-height:1.4}\
h1{font-size:1.6em}h2{margin-top:1.8em;border-bottom:1px solid #ddd;padding-bottom:.2em}\
table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}\
th{background:#f0f0f0}td.l,th.l{text-align:left}tr.fixed td{color:#888}.ok{color:#080}.bad{color:#b00}\
nav.toc{display:inline-block;border:1px solid #ddd;background:#fafafa;padding:.4em 1.2em .4em .6em}\
nav.toc ol{margin:.3em 0}nav.toc a{text-decoration:none}\
figure{margin:1em 0}figcaption{font-size:.92em;color:#444;max-width:60em;margin-top:.3em}\
svg{max-width:100%;height:auto}.row{display:flex;flex-wrap:wrap;gap:16px;align-items:flex-start}\
.row figure{margin:0;display:table}.row figcaption{display:table-caption;caption-side:bottom}.grid{display:grid;grid-template-columns:repeat(3,minmax(0,1fr));gap:8px}\
.legend{margin:.4em 0 0 1em;font-size:.92em}.sw{display:inline-block;width:.8em;height:.8em;border-radius:50%;margin:0 .3em 0 1em;vertical-align:middle}\
code{font-size:.95em}footer{margin-top:3em;color:#888;font-size:.85em}";

/// The report's sections: (anchor, heading), in order; the table of contents lists them.
const SECTIONS: [(&str, &str); 9] = [
    ("sec-summary", "Summary"),
    ("sec-errors", "Error per pose"),
    ("sec-outliers", "Outliers"),
    ("sec-joints", "Error against joint readings"),
    ("sec-parameters", "Parameters"),
    ("sec-unidentifiable", "Unidentifiable parameters"),
    ("sec-correlation", "Parameter correlations"),
    ("sec-observability", "Observability"),
    ("sec-residuals", "Residuals"),
];

/// The HTML of a section being written.
struct Doc {
    h: String,
}

impl Doc {
    fn section(&mut self, id: &str) {
        let (k, (_, title)) = SECTIONS.iter().enumerate().find(|(_, (a, _))| *a == id).expect("known section");
        let _ = writeln!(self.h, "<h2 id=\"{id}\">{}. {title}</h2>", k + 1);
    }

    /// A numbered figure; `body` is SVG or HTML, `caption` HTML. The number is a
    /// placeholder until [`number_figures`] (sections are written in parallel).
    fn figure(&self, id: &str, body: &str, caption: &str) -> String {
        format!("<figure id=\"{id}\">{body}<figcaption><b>Figure {FIGURE_NUMBER}.</b> {caption}</figcaption></figure>\n")
    }
}

/// Stands for a figure's number while sections are written: markup, which no text from
/// the data can form (their `<` is always escaped), and never left in the report.
const FIGURE_NUMBER: &str = "<figure-number/>";

/// The sections' HTML in order, each placeholder replaced by the next figure number: the
/// figures are numbered in document order.
fn number_figures(parts: &[String]) -> String {
    let mut out = String::with_capacity(parts.iter().map(String::len).sum::<usize>() + 64);
    let mut next = 0;
    for part in parts {
        for (k, piece) in part.split(FIGURE_NUMBER).enumerate() {
            if k > 0 {
                next += 1;
                let _ = write!(out, "{next}");
            }
            out.push_str(piece);
        }
    }
    out
}

/// "1st", "2nd", "75th".
fn ordinal(k: usize) -> String {
    let suffix = match (k % 10, k % 100) {
        (_, 11..=13) => "th",
        (1, _) => "st",
        (2, _) => "nd",
        (3, _) => "rd",
        _ => "th",
    };
    format!("{k}{suffix}")
}

/// Caption note of a decimated series: "every k-th of the N `what` is drawn, with the M
/// `largest`" (empty when every element is drawn).
fn drawn(d: &plots::Decimation, what: &str, largest: &str) -> String {
    if !d.thinned() {
        return String::new();
    }
    format!(
        " For size, every {} of the {} {what} is drawn, with the {} {largest} ({} in all).",
        ordinal(d.step),
        d.n,
        d.largest,
        d.indices.len()
    )
}

/// Caption note of a plot that draws points on one pixel once.
const ONE_PER_PIXEL: &str = " Points that fall on one pixel are drawn once.";

/// The report for a calibration on the calibration data `poses`; `residuals`, when given,
/// are their whitened residuals at the estimate ([`Outcome::take_plain_residuals`]),
/// otherwise computed here.
pub fn html(
    setup: &Setup,
    o: &Outcome,
    r: &ResultJson,
    poses: &[PoseRecord],
    valid: Option<&[PoseRecord]>,
    residuals: Option<Vec<f64>>,
) -> String {
    let mut d = Doc { h: String::new() };
    let title = format!("loopcal calibration report: {}", esc(&setup.name));
    let _ = write!(
        d.h,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\"><title>{title}</title>\n\
<style>{STYLE}</style></head><body>\n<h1>{title}</h1>\n<nav class=\"toc\"><b>Contents</b><ol>\n"
    );
    for (id, t) in SECTIONS {
        let _ = writeln!(d.h, "<li><a href=\"#{id}\">{t}</a></li>");
    }
    d.h += "</ol></nav>\n";
    // The sections (most of the time is their SVG plots) are written in parallel.
    let plain = std::sync::Mutex::new(residuals);
    type Section<'s> = Box<dyn Fn(&mut Doc) + Send + Sync + 's>;
    let sections: [Section; 9] = [
        Box::new(|d| summary(d, setup, o, r)),
        Box::new(|d| per_pose(d, o)),
        Box::new(|d| outliers(d, o, r)),
        Box::new(|d| joints(d, setup, o, poses, valid)),
        Box::new(|d| parameters(d, o)),
        Box::new(|d| unidentifiable(d, o)),
        Box::new(|d| correlations(d, o)),
        Box::new(|d| observability(d, o, r)),
        Box::new(|d| residuals_section(d, o, r, poses, &plain)),
    ];
    let mut parts: Vec<String> = vec![std::mem::take(&mut d.h)];
    parts.par_extend(sections.par_iter().map(|write_section| {
        let mut part = Doc { h: String::new() };
        write_section(&mut part);
        part.h
    }));
    let mut h = number_figures(&parts);
    let _ = writeln!(
        h,
        "<footer>Written by loopcal {}. Lengths in mm, angles in degrees unless stated.</footer>\n</body></html>",
        env!("CARGO_PKG_VERSION")
    );
    h
}

fn summary(d: &mut Doc, setup: &Setup, o: &Outcome, r: &ResultJson) {
    d.section("sec-summary");
    let conv = if r.converged {
        format!(
            "<span class=\"ok\" id=\"converged\">converged</span> in <span id=\"iterations\">{}</span> iterations ({})",
            r.iterations,
            esc(&r.termination)
        )
    } else {
        format!(
            "<span class=\"bad\" id=\"converged\">NOT converged</span> after <span id=\"iterations\">{}</span> iterations ({})",
            r.iterations,
            esc(&r.termination)
        )
    };
    let n_id = o.status.iter().filter(|s| **s == Status::Identified).count();
    let _ = writeln!(
        d.h,
        "<p>Setup <code>{}</code>; measurement <b>{}</b> ({} equations per pose), {} calibration poses; \
estimator <b>{}</b> {conv}. <span id=\"identified-count\">{n_id}</span> parameters identified, \
<span id=\"unidentifiable-count\">{}</span> unidentifiable. {}</p>",
        esc(&setup.path.display().to_string()),
        o.loops.kind_names(),
        o.loops
            .blocks
            .iter()
            .map(|b| b.equations().to_string())
            .collect::<Vec<_>>()
            .join(" or "),
        o.poses,
        esc(&r.estimator),
        r.unidentifiable.len(),
        if o.base_registered {
            "The instrument pose was unknown: it was registered from the data, then estimated jointly."
        } else {
            ""
        }
    );
    d.h += "<table id=\"errors\"><tr><th class=\"l\">data</th><th>poses</th><th>RMS before</th>\
<th>RMS after</th><th>max before</th><th>max after</th></tr>\n";
    let mut row = |name: &str, e: &ErrorSummary| {
        let _ = writeln!(
            d.h,
            "<tr><td class=\"l\">{name}</td><td>{}</td><td id=\"{name}-rms-before\">{}</td>\
<td id=\"{name}-rms-after\"><b>{}</b></td><td id=\"{name}-max-before\">{}</td><td id=\"{name}-max-after\">{}</td></tr>",
            e.poses,
            mm(e.rms_before),
            mm(e.rms_after),
            mm(e.max_before),
            mm(e.max_after)
        );
    };
    row("calibration", &r.calibration);
    if let Some(v) = &r.validation {
        row("validation", v);
    }
    d.h += "</table>\n";
    if let Some(v) = &r.validation {
        if let Some(p) = v.predicted_rms_after {
            let _ = writeln!(
                d.h,
                "<p>Validation error after calibration: predicted <span id=\"validation-predicted\">{}</span> from \
the parameters' covariance (the error their uncertainty leaves at the validation poses), achieved {}. \
Noise in the validation data adds to the achieved figure; a much larger achieved error points to an \
error the model lacks.</p>",
                mm(p),
                mm(v.rms_after)
            );
        }
    }
    if r.validation.is_none() {
        d.h += "<p>No validation data: the errors above are on the data used for fitting and \
say little about accuracy elsewhere in the workspace.</p>\n";
    }
    if let Some(a) = r.calibration.rms_angle_after {
        let _ = writeln!(
            d.h,
            "<p>Orientation RMS on calibration data: {:.5}° before, {:.5}° after.</p>",
            r.calibration.rms_angle_before.unwrap_or(0.0).to_degrees(),
            a.to_degrees()
        );
    }
    let _ = writeln!(
        d.h,
        "<p>Expected calibration RMS for the stated noise (σ√3 per point): {}. A posteriori variance factor \
s² = <span id=\"variance-factor\">{:.4}</span> on {} degrees of freedom (1 means the residuals match the \
stated noise); standard errors are {}.</p>",
        mm(setup.spec.blocks[0].noise.sigma * 3f64.sqrt()),
        r.variance_factor,
        r.degrees_of_freedom,
        if r.std_scaled_by_variance_factor {
            "scaled by s²"
        } else {
            "a priori (not scaled)"
        }
    );
    let blocks = &r.equations_per_pose.blocks;
    let eq: Vec<String> = blocks
        .iter()
        .map(|b| format!("{} `{}`: C = {}, measured {}", b.name, b.kind, b.index, b.measured))
        .collect();
    let _ = writeln!(
        d.h,
        "<p>Loop equations per pose (calibration index C = S − M, and the independent equations measured from the Jacobian rank): {}.{}</p>",
        esc(&eq.join("; ")),
        if r.scale_observable { "" } else { " The loop has no length reference: lengths are relative to the scale reference named below." }
    );
    for (set, iso) in [("calibration", &r.iso9283.calibration), ("validation", &r.iso9283.validation)] {
        let Some(iso) = iso else { continue };
        let _ = writeln!(
            d.h,
            "<p>ISO 9283 on the {set} data ({} commanded poses visited repeatedly): pose accuracy AP {} before, \
<span id=\"{set}-ap-after\">{}</span> after (largest {}; mean |APx|, |APy|, |APz| {}); repeatability RP <span id=\"{set}-rp\">{}</span> (largest {}; RPx, RPy, RPz {}).</p>\n\
<table><tr><th class=\"l\">target</th><th>visits</th><th>AP before</th><th>AP after</th><th>APx, APy, APz after</th><th>RP</th><th>RPx, RPy, RPz</th></tr>",
            iso.targets.len(),
            mm(iso.ap_before),
            mm(iso.ap_after),
            mm(iso.ap_after_max),
            triple(iso.ap_axes_after),
            mm(iso.rp),
            mm(iso.rp_max),
            triple(iso.rp_axes)
        );
        for tg in &iso.targets {
            let _ = writeln!(
                d.h,
                "<tr><td class=\"l\">{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                esc(&tg.target),
                tg.visits,
                mm(tg.ap_before),
                mm(tg.ap_after),
                triple(tg.ap_axes_after),
                mm(tg.rp),
                triple(tg.rp_axes)
            );
        }
        d.h += "</table>\n";
    }
    if let Some(obj) = r.objective {
        let _ = writeln!(
            d.h,
            "<p>Objective (sum of Euclidean position errors over the {} calibration poses, seed 002 equation 11): <span id=\"objective\">{}</span> mm.</p>",
            o.poses,
            mm(obj)
        );
    }
    if !r.warnings.is_empty() {
        d.h += "<div id=\"warnings\" class=\"bad\"><b>Warnings</b><ul>\n";
        for w in &r.warnings {
            let _ = writeln!(d.h, "<li>{}</li>", esc(w));
        }
        d.h += "</ul></div>\n";
    }
}

fn per_pose(d: &mut Doc, o: &Outcome) {
    d.section("sec-errors");
    let (before, after) = (&o.calibration.0.positions, &o.calibration.1.positions);
    let (svg, kept) = plots::per_pose_errors("Calibration data: position error per pose", before, after);
    let cap = format!(
        "Position error of each calibration pose with the nominal model (red) and the calibrated model (blue).{}{ONE_PER_PIXEL}",
        drawn(&kept, "poses", "largest errors before and after calibration each")
    );
    let fig = d.figure("fig-errors-calibration", &svg, &cap);
    d.h += &fig;
    if let Some((b, a)) = &o.validation {
        let (svg, kept) = plots::per_pose_errors(
            "Validation data (not used for fitting): position error per pose",
            &b.positions,
            &a.positions,
        );
        let cap = format!(
            "Position error of each validation pose, which the fit did not see: the honest measure of accuracy.{}{ONE_PER_PIXEL}",
            drawn(&kept, "poses", "largest errors before and after calibration each")
        );
        let fig = d.figure("fig-errors-validation", &svg, &cap);
        d.h += &fig;
    }
}

/// The outlier diagnostics: each pose's standardised residual against the threshold, the
/// flagged poses, the loss and the refit.
fn outliers(d: &mut Doc, o: &Outcome, r: &ResultJson) {
    d.section("sec-outliers");
    let x = &o.outliers;
    if x.standardized.iter().all(|z| z.is_nan()) {
        d.h += "<p>No residual per pose to judge (the data close no loop equation, or too few rows).</p>\n";
        return;
    }
    let _ = writeln!(
        d.h,
        "<p>Loss <b id=\"loss\">{}</b>{}. A pose is flagged when its standardised residual z (the normal score of its \
chi-square tail probability, with the residuals' robust scale, here {:.3} times the stated noise) exceeds \
<span id=\"outlier-threshold\">{:.2}</span> (Bonferroni over the {} poses: a clean campaign has a 5 % chance of one false flag). \
<b id=\"outlier-count\">{}</b> pose(s) flagged.</p>",
        r.loss.name,
        if r.loss.name == "linear" {
            String::new()
        } else {
            format!(
                " (scale {} sigmas, {} reweighting rounds, {} poses below half weight)",
                r.loss.scale, r.loss.rounds, r.loss.downweighted
            )
        },
        x.scale,
        x.threshold,
        x.standardized.iter().filter(|z| !z.is_nan()).count(),
        x.flagged.len()
    );
    let (svg, kept) = plots::standardized_residuals("Calibration data: standardised residual per pose", &x.standardized, x.threshold);
    let cap = format!(
        "Standardised residual z of each calibration pose (N(0, 1) for a good pose) and the flagging threshold (dashed).{}{ONE_PER_PIXEL}",
        drawn(&kept, "poses", "largest")
    );
    let fig = d.figure("fig-outliers", &svg, &cap);
    d.h += &fig;
    if !x.flagged.is_empty() {
        d.h += "<table id=\"outliers\"><tr><th class=\"l\">id</th><th>data row</th><th>z</th></tr>\n";
        for f in x.flagged.iter().take(200) {
            let _ = writeln!(
                d.h,
                "<tr><td class=\"l\">{}</td><td>{}</td><td>{:.2}</td></tr>",
                esc(&f.id),
                f.row,
                f.standardized
            );
        }
        d.h += "</table>\n";
        if x.flagged.len() > 200 {
            let _ = writeln!(
                d.h,
                "<p>The first 200 of {} are listed; result.json lists all.</p>",
                x.flagged.len()
            );
        }
    }
    match &o.refit {
        Some(rf) => {
            let _ = writeln!(
                d.h,
                "<p id=\"refit\">The estimates are from a refit without the {} flagged pose(s), on {} poses; the refit flags {} more (not dropped again). The error figures above cover every pose.</p>",
                rf.dropped.len(),
                rf.poses,
                rf.flagged_after.len()
            );
        }
        None if !x.flagged.is_empty() => {
            d.h += "<p>The flagged poses stay in the fit (<code>[method] refit = true</code> refits without them).</p>\n";
        }
        None => {}
    }
}

fn joints(d: &mut Doc, setup: &Setup, o: &Outcome, poses: &[PoseRecord], valid: Option<&[PoseRecord]>) {
    d.section("sec-joints");
    let valid = valid.filter(|v| o.validation.as_ref().is_some_and(|(_, a)| a.positions.len() == v.len()));
    let cal_err: &[f64] = &o.calibration.1.positions;
    let val_err: &[f64] = match (&valid, &o.validation) {
        (Some(_), Some((_, a))) => &a.positions,
        _ => &[],
    };
    let max = cal_err.iter().chain(val_err).cloned().fold(0.0, f64::max);
    let (f, unit) = plots::length_unit(max);
    // The same poses in every joint's plot: evenly spaced and the largest errors.
    let cal_kept = plots::decimate(cal_err.len(), plots::MAX_SCATTER, &[cal_err]);
    let val_kept = plots::decimate(val_err.len(), plots::MAX_SCATTER, &[val_err]);
    let ytop = plots::upper(max * f);
    let mut body = String::from("<div class=\"grid\">");
    let names = setup.spec.robot.joint_columns();
    for (i, jt) in setup.spec.robot.joint_types().into_iter().enumerate() {
        let (scale, ju) = match jt {
            JointType::Revolute => (180.0 / std::f64::consts::PI, "°"),
            JointType::Prismatic => (1e3, "mm"),
        };
        let pts = |ps: &[PoseRecord], err: &[f64], kept: &plots::Decimation| -> Vec<(f64, f64)> {
            kept.indices
                .iter()
                .filter_map(|&k| Some((ps.get(k)?.q.get(i)? * scale, err.get(k)? * f)))
                .collect()
        };
        let cal = pts(poses, cal_err, &cal_kept);
        let val = valid.map(|v| pts(v, val_err, &val_kept)).unwrap_or_default();
        // The x axis spans the joint limits, widened to the data if they go beyond.
        let (mut lo, mut hi) = setup
            .spec
            .limits
            .get(i)
            .map(|&(a, b)| (a * scale, b * scale))
            .unwrap_or((f64::INFINITY, f64::NEG_INFINITY));
        for &(x, _) in cal.iter().chain(&val) {
            lo = lo.min(x);
            hi = hi.max(x);
        }
        if !(lo.is_finite() && hi > lo) {
            (lo, hi) = (lo.min(0.0) - 1.0, hi.max(0.0) + 1.0);
        }
        let pad = 0.03 * (hi - lo);
        let series = [
            plots::Series {
                points: &cal,
                color: plots::BLUE,
            },
            plots::Series {
                points: &val,
                color: plots::ORANGE,
            },
        ];
        body += &plots::scatter(
            &format!("joint {}: {}", i + 1, names[i]),
            &format!("{} ({ju})", names[i]),
            &format!("error ({unit})"),
            (lo - pad, hi + pad),
            (0.0, ytop),
            &series,
        );
    }
    body += "</div>";
    let sw = |c, what| format!("<span class=\"sw\" style=\"background:{}\"></span>{what}", plots::css(c));
    let mut legend = format!("<div class=\"legend\">{}", sw(plots::BLUE, "calibration data"));
    if valid.is_some() {
        legend += &sw(plots::ORANGE, "validation data");
    }
    legend += "</div>";
    let body = legend + &body;
    let cap = format!(
        "Position error after calibration of each pose against each joint reading (calibration data blue{}); \
the x axis spans the joint limits of the setup. With a complete model the errors scatter evenly over every \
joint's range; a trend, a step or a periodic pattern along one joint points to an error the model lacks there \
(joint compliance under gravity, gear or encoder eccentricity, backlash, a wrong joint offset or scale).{}",
        if valid.is_some() { ", validation data orange" } else { "" },
        drawn(&cal_kept, "calibration poses", "largest errors after calibration")
            + &drawn(&val_kept, "validation poses", "largest errors after calibration")
    );
    let fig = d.figure("fig-joint-errors", &body, &cap);
    d.h += &fig;
}

fn parameters(d: &mut Doc, o: &Outcome) {
    d.section("sec-parameters");
    d.h += "<table id=\"parameters\"><tr><th class=\"l\">name</th><th>nominal</th><th>estimate</th>\
<th>change</th><th>std (1σ)</th><th class=\"l\">status</th></tr>\n";
    for (k, p) in o.layout.params.iter().enumerate() {
        let fixed = o.status[k] == Status::Fixed;
        let _ = writeln!(
            d.h,
            "<tr{}><td class=\"l\">{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td class=\"l\">{}</td></tr>",
            if fixed { " class=\"fixed\"" } else { "" },
            esc(&p.name),
            show(p.nominal, p.quantity),
            show(o.estimate[k], p.quantity),
            show(o.estimate[k] - p.nominal, p.quantity),
            if fixed { "—".into() } else { show_std(o.std[k], p.quantity) },
            if fixed { "fixed" } else { "identified" }
        );
    }
    d.h += "</table>\n";
    d.h += &crate::report_priors::table(&o.priors);
    if let Some((text, svg, caption)) = crate::report_selection::section(o) {
        d.h += &text;
        let fig = d.figure("fig-selection", &svg, &caption);
        d.h += &fig;
    }
    screw_axes(d, o);
}

/// The measured screw axes of a screw-axis method, and what its derivation chose.
fn screw_axes(d: &mut Doc, o: &Outcome) {
    if !o.axes.is_empty() {
        d.h += "<p>The joints' screw axes measured by the method, in the measurement frame (point: the fitted \
circle's centre, or the sweep's centroid for a prismatic joint), from which the parameters above are derived.</p>\n\
<table id=\"axes\"><tr><th>joint</th><th>direction</th><th>point (mm)</th><th>radius</th><th>fit RMS</th>\
<th>points</th><th>std direction</th><th>std point</th></tr>\n";
        for a in &o.axes {
            let [ux, uy, uz] = a.direction;
            let [px, py, pz] = a.point;
            let _ = writeln!(
                d.h,
                "<tr><td>{}</td><td>{ux:.6}, {uy:.6}, {uz:.6}</td><td>{:.3}, {:.3}, {:.3}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                a.joint,
                px * 1e3,
                py * 1e3,
                pz * 1e3,
                mm(a.radius),
                mm(a.rms),
                a.poses,
                show_std(a.std_direction, Quantity::Angle),
                mm(a.std_point)
            );
        }
        d.h += "</table>\n";
    }
    if !o.notes.is_empty() {
        d.h += "<p>How the parameters were derived:</p>\n<ul id=\"notes\">\n";
        for n in &o.notes {
            let _ = writeln!(d.h, "<li>{}</li>", esc(n));
        }
        d.h += "</ul>\n";
    }
}

fn unidentifiable(d: &mut Doc, o: &Outcome) {
    d.section("sec-unidentifiable");
    if o.unidentifiable.is_empty() {
        d.h += "<p>None: every candidate parameter is separable in these data.</p>\n";
    } else {
        d.h += "<p>These are kept at their nominal values. Each line gives the combination of identified \
parameters that moves the measurements exactly as the parameter does, which is why the data cannot tell them \
apart.</p>\n<ul id=\"unidentifiable\">\n";
        for u in &o.unidentifiable {
            let _ = writeln!(d.h, "<li><code>{}</code></li>", esc(&u.reason));
        }
        d.h += "</ul>\n";
    }
}

fn correlations(d: &mut Doc, o: &Outcome) {
    d.section("sec-correlation");
    let n = o.free.len();
    if n < 2 {
        d.h += "<p>Fewer than two parameters identified: no correlations.</p>\n";
        return;
    }
    let rho = correlation(&o.covariance.covariance);
    let names: Vec<String> = o.free.iter().map(|&k| o.layout.params[k].name.clone()).collect();
    let breaks: Vec<bool> = (0..n)
        .map(|c| c == 0 || o.layout.params[o.free[c]].group != o.layout.params[o.free[c - 1]].group)
        .collect();
    let svg = plots::correlation_heatmap("Correlation of the identified parameters", &names, &breaks, &rho);
    let cap = "Correlation coefficients ρ of the estimates from their covariance at the solution (rows and \
columns in solve order, lines between parameter groups; hover a cell for its value). Strongly correlated \
parameters are estimated mostly as a combination: each one's standard error is large compared with that \
combination's, and their values trade against each other if the data change.";
    let fig = d.figure("fig-correlation", &svg, cap);
    let mut pairs: Vec<(usize, usize, f64)> = Vec::new();
    for i in 0..n {
        for j in i + 1..n {
            let r = rho[(i, j)];
            if r.is_finite() && r.abs() > STRONG_CORRELATION {
                pairs.push((i, j, r));
            }
        }
    }
    pairs.sort_by(|a, b| b.2.abs().total_cmp(&a.2.abs()));
    let max_abs = (0..n)
        .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
        .map(|(i, j)| rho[(i, j)].abs())
        .filter(|r| r.is_finite())
        .fold(0.0, f64::max);
    let mut list = String::new();
    if pairs.is_empty() {
        let _ = writeln!(
            list,
            "<p id=\"strong-correlations\">No pair of identified parameters has |ρ| &gt; {STRONG_CORRELATION} \
(largest |ρ| = {max_abs:.4}).</p>"
        );
    } else {
        strong_pairs(&mut list, &pairs, &names);
    }
    let _ = writeln!(d.h, "<div class=\"row\">{fig}<div>{list}</div></div>");
}

/// The table of strongly correlated pairs (strongest first).
fn strong_pairs(list: &mut String, pairs: &[(usize, usize, f64)], names: &[String]) {
    let _ = writeln!(
        list,
        "<p>{} pair{} of identified parameters with |ρ| &gt; {STRONG_CORRELATION}{}:</p>\n\
<table id=\"strong-correlations\"><tr><th class=\"l\">parameter</th><th class=\"l\">parameter</th><th>ρ</th></tr>",
        pairs.len(),
        if pairs.len() == 1 { "" } else { "s" },
        if pairs.len() > MAX_PAIRS {
            format!(", the {MAX_PAIRS} strongest shown")
        } else {
            String::new()
        }
    );
    for &(i, j, r) in pairs.iter().take(MAX_PAIRS) {
        let _ = writeln!(
            list,
            "<tr><td class=\"l\">{}</td><td class=\"l\">{}</td><td>{r:+.4}</td></tr>",
            esc(&names[i]),
            esc(&names[j])
        );
    }
    *list += "</table>\n";
}

fn observability(d: &mut Doc, o: &Outcome, r: &ResultJson) {
    d.section("sec-observability");
    let ob = &r.observability;
    let _ = writeln!(
        d.h,
        "<p>Column-scaled identification Jacobian of the {} identified parameters at the solution: \
rank <span id=\"rank\">{}</span>, condition number <span id=\"condition-number\">{:.4e}</span>, \
observability index O1 = <span id=\"o1\">{:.4e}</span>.</p>",
        o.free.len(),
        ob.rank,
        ob.condition_number,
        ob.o1
    );
    let _ = writeln!(
        d.h,
        "<table id=\"observability-indices\"><tr><th class=\"l\">index</th><th>value</th><th class=\"l\">definition (σ: singular values, n parameters, m rows)</th></tr>\n\
<tr><td class=\"l\">O1 (Borm and Menq)</td><td>{:.4e}</td><td class=\"l\">(σ<sub>1</sub> … σ<sub>n</sub>)<sup>1/n</sup> / √m</td></tr>\n\
<tr><td class=\"l\">O3 (Nahvi et al.)</td><td id=\"o3\">{:.4e}</td><td class=\"l\">σ<sub>n</sub>, the smallest singular value</td></tr>\n\
<tr><td class=\"l\">O4 (Nahvi and Hollerbach)</td><td id=\"o4\">{:.4e}</td><td class=\"l\">σ<sub>n</sub>² / σ<sub>1</sub>, noise amplification</td></tr>\n\
<tr><td class=\"l\">O5 (Driels and Pathre)</td><td id=\"o5\">{:.4e}</td><td class=\"l\">σ<sub>n</sub> / σ<sub>1</sub>, inverse condition number</td></tr>\n\
<tr><td class=\"l\">D-optimality</td><td id=\"d-optimality\">{:.4e}</td><td class=\"l\">det(JᵀJ)<sup>1/n</sup></td></tr></table>",
        ob.o1, ob.o3, ob.o4, ob.o5, ob.d_optimality
    );
    let sv = plots::log_line(
        "Singular values of the scaled Jacobian",
        "index",
        "singular value",
        &r.observability.singular_values,
        1,
    );
    if let Some(t) = &o.solve.trace {
        return colony_history(d, o, t, &sv);
    }
    let conv = plots::log_line("Convergence", "accepted step", "residual sum of squares", &o.solve.history, 0);
    let a = d.figure(
        "fig-singular-values",
        &sv,
        "Singular values of the column-scaled Jacobian, largest first. A sudden drop marks directions the \
poses hardly excite; their ratio is the condition number.",
    );
    let b = d.figure(
        "fig-convergence",
        &conv,
        "Sum of squared whitened residuals after each accepted Levenberg–Marquardt step.",
    );
    let _ = writeln!(d.h, "<div class=\"row\">{a}{b}</div>");
}

/// Poses whose whitened residuals the report computes at once.
const RESIDUAL_POSES: usize = 1 << 16;

/// The residuals section: the histogram and normal probability plot of the whitened
/// residuals at the estimate (`plain`'s, taken, or computed a block of poses at a time: no
/// second copy while they are computed).
fn residuals_section(d: &mut Doc, o: &Outcome, r: &ResultJson, poses: &[PoseRecord], plain: &std::sync::Mutex<Option<Vec<f64>>>) {
    d.section("sec-residuals");
    let given = plain.lock().unwrap_or_else(|e| e.into_inner()).take();
    let v = given.unwrap_or_else(|| {
        let rows = poses.iter().map(|p| o.loops.block(p).equations()).sum();
        let mut v: Vec<f64> = Vec::with_capacity(rows);
        for block in poses.chunks(RESIDUAL_POSES) {
            v.extend(whitened_residuals(&*o.model, &o.loops, &o.estimate, block).iter());
        }
        v
    });
    let outside = v.iter().filter(|x| x.abs() >= plots::HISTOGRAM_RANGE).count();
    let hist = d.figure(
        "fig-residual-histogram",
        &plots::residual_histogram("Whitened residuals", &v),
        &format!(
            "Histogram of the {} whitened residuals (residual / stated σ) at the solution against the standard \
normal density (red).{}",
            v.len(),
            if outside > 0 {
                format!(" {outside} beyond ±{} are not drawn.", plots::HISTOGRAM_RANGE)
            } else {
                String::new()
            }
        ),
    );
    let (qq_svg, kept) = plots::normal_qq("Normal probability plot", v);
    let qq = d.figure(
        "fig-residual-qq",
        &qq_svg,
        &format!(
            "Sorted whitened residuals against standard normal quantiles. On the line y = x they are Gaussian \
with the stated σ; a straight line of another slope means σ is off by that factor (here √s² = {:.3}); \
bent tails mean outliers or unmodelled errors.{}{ONE_PER_PIXEL}",
            r.variance_factor.sqrt(),
            drawn(&kept, "order statistics", "largest in magnitude")
        ),
    );
    let _ = writeln!(d.h, "<div class=\"row\">{hist}{qq}</div>");
}

/// The observability figures of a derivative-free estimator (`aco`): the singular values,
/// then its best objective and each free parameter per iteration (seed 002, Figures 12 and
/// 16).
fn colony_history(d: &mut Doc, o: &Outcome, t: &loopcal_core::estimate::Trace, sv: &str) {
    let a = d.figure(
        "fig-singular-values",
        sv,
        "Singular values of the column-scaled Jacobian at the estimate, largest first.",
    );
    let fit: Vec<f64> = t.objective.iter().map(|v| v * 1e3).collect();
    let conv = plots::log_line("Best objective per iteration", "iteration", "sum |e| (mm)", &fit, 1);
    let b = d.figure(
        "fig-convergence",
        &conv,
        &format!(
            "`{}`: the best objective (the sum of Euclidean position errors over the calibration poses, mm) after each iteration; {:.4} mm at the end.",
            esc(o.estimator),
            fit.last().copied().unwrap_or(f64::NAN)
        ),
    );
    let _ = writeln!(d.h, "<div class=\"row\">{a}{b}</div>");
    let mut grid = String::from("<div class=\"grid\" id=\"parameter-history\">");
    for (c, &k) in o.free.iter().enumerate() {
        let p = &o.layout.params[k];
        let (scale, unit) = match p.quantity {
            Quantity::Length => (1e3, "mm"),
            Quantity::Angle => (1.0, "rad"),
            Quantity::Ratio => (1.0, "1"),
            Quantity::Compliance => (1.0, "rad/(N m)"),
            Quantity::LinearCompliance => (1.0, "m/N"),
        };
        let v: Vec<f64> = t.params.iter().map(|x| x[c] * scale).collect();
        grid += &plots::history(&p.name, unit, &v);
    }
    grid += "</div>";
    let f = d.figure(
        "fig-parameter-history",
        &grid,
        "Each identified parameter of the best ant after each iteration (lengths in mm, angles in rad).",
    );
    d.h += &f;
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Figures are numbered in document order across the sections, and no placeholder is
    /// left; text that merely looks alike (escaped) is kept.
    #[test]
    fn figures_are_numbered_in_document_order() {
        let f = FIGURE_NUMBER;
        let parts = [
            "head".to_string(),
            format!("<b>Figure {f}.</b> a &lt;figure-number/&gt;"),
            String::new(),
            format!("<b>Figure {f}.</b><b>Figure {f}.</b>"),
        ];
        assert_eq!(
            number_figures(&parts),
            "head<b>Figure 1.</b> a &lt;figure-number/&gt;<b>Figure 2.</b><b>Figure 3.</b>"
        );
    }
}
