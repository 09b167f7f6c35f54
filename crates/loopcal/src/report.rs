//! The human-readable calibration report: one self-contained HTML file with inline SVG.

use std::fmt::Write;

use loopcal_core::calibrate::{whitened_residuals, Outcome, Status};
use loopcal_core::io::data::PoseRecord;
use loopcal_core::io::output::ResultJson;
use loopcal_core::io::setup::Setup;
use loopcal_core::params::Quantity;

use crate::plots;

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

/// Formats a value in display units for its quantity.
fn show(v: f64, q: Quantity) -> String {
    match q {
        Quantity::Length => format!("{:.6} mm", v * 1e3),
        Quantity::Angle => format!("{:.6} °", v.to_degrees()),
        Quantity::Ratio => format!("{v:.3e}"),
    }
}

fn show_std(v: f64, q: Quantity) -> String {
    match q {
        Quantity::Length => format!("{:.3e} mm", v * 1e3),
        Quantity::Angle => format!("{:.3e} °", v.to_degrees()),
        Quantity::Ratio => format!("{v:.3e}"),
    }
}

fn mm(v: f64) -> String {
    format!("{:.4} mm", v * 1e3)
}

/// The report for a calibration.
pub fn html(setup: &Setup, o: &Outcome, r: &ResultJson, poses: &[PoseRecord]) -> String {
    let mut h = String::new();
    let title = format!("loopcal calibration report: {}", esc(&setup.name));
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{title}</title>\n<style>\
body{{font-family:sans-serif;max-width:1000px;margin:2em auto;color:#222}}table{{border-collapse:collapse;margin:1em 0}}\
td,th{{border:1px solid #ccc;padding:3px 8px;text-align:right}}th{{background:#f0f0f0}}td.l{{text-align:left}}\
tr.fixed td{{color:#888}}.ok{{color:#080}}.bad{{color:#b00}}figure{{margin:1em 0}}</style></head><body>\n<h1>{title}</h1>\n"
    );
    let conv = if r.converged {
        format!("<span class=\"ok\" id=\"converged\">converged</span> in {} iterations ({})", r.iterations, esc(&r.termination))
    } else {
        format!("<span class=\"bad\" id=\"converged\">NOT converged</span> after {} iterations ({})", r.iterations, esc(&r.termination))
    };
    let n_id = o.status.iter().filter(|s| **s == Status::Identified).count();
    let _ = write!(
        h,
        "<p>Setup <code>{}</code>; measurement <b>{}</b> ({} equations per pose), {} calibration poses; \
estimator <b>{}</b> {conv}. {} parameters identified, {} unidentifiable. \
{}</p>\n",
        esc(&setup.path.display().to_string()),
        setup.measurement.kind.name(),
        o.block.equations(),
        o.poses,
        esc(&r.estimator),
        n_id,
        r.unidentifiable.len(),
        if o.base_registered { "The instrument pose was unknown: it was registered from the data, then estimated jointly." } else { "" }
    );
    // Errors.
    h += "<h2>Error before and after</h2>\n<table id=\"errors\"><tr><th>data</th><th>poses</th><th>RMS before</th><th>RMS after</th><th>max before</th><th>max after</th></tr>\n";
    let mut row = |name: &str, e: &loopcal_core::io::output::ErrorSummary| {
        let _ = writeln!(
            h,
            "<tr><td class=\"l\">{name}</td><td>{}</td><td>{}</td><td id=\"{name}-rms-after\">{}</td><td>{}</td><td>{}</td></tr>",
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
    h += "</table>\n";
    if let Some(a) = r.calibration.rms_angle_after {
        let _ = writeln!(
            h,
            "<p>Orientation RMS on calibration data: {:.5}° before, {:.5}° after.</p>",
            r.calibration.rms_angle_before.unwrap_or(0.0).to_degrees(),
            a.to_degrees()
        );
    }
    let _ = writeln!(
        h,
        "<p>Expected calibration RMS for the stated noise (σ√{} per point): {}. A posteriori variance factor s² = {:.4} \
on {} degrees of freedom (1 means the residuals match the stated noise); standard errors are {}.</p>",
        3,
        mm(setup.measurement.sigma * 3f64.sqrt()),
        r.variance_factor,
        r.degrees_of_freedom,
        if r.std_scaled_by_variance_factor { "scaled by s²" } else { "a priori (not scaled)" }
    );
    let before: Vec<f64> = o.calibration.0.errors.iter().map(|e| e.position).collect();
    let after: Vec<f64> = o.calibration.1.errors.iter().map(|e| e.position).collect();
    h += "<figure>";
    h += &plots::per_pose_errors("Calibration data: position error per pose", &before, &after);
    h += "</figure>\n";
    if let Some((b, a)) = &o.validation {
        let before: Vec<f64> = b.errors.iter().map(|e| e.position).collect();
        let after: Vec<f64> = a.errors.iter().map(|e| e.position).collect();
        h += "<figure>";
        h += &plots::per_pose_errors("Validation data (not used for fitting): position error per pose", &before, &after);
        h += "</figure>\n";
    }
    // Parameters.
    h += "<h2>Parameters</h2>\n<table id=\"parameters\"><tr><th>name</th><th>nominal</th><th>estimate</th><th>change</th><th>std (1σ)</th><th>status</th></tr>\n";
    for (k, p) in o.layout.params.iter().enumerate() {
        let fixed = o.status[k] == Status::Fixed;
        let _ = writeln!(
            h,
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
    h += "</table>\n";
    // Unidentifiable.
    h += "<h2>Unidentifiable parameters</h2>\n";
    if o.unidentifiable.is_empty() {
        h += "<p>None: every candidate parameter is separable in these data.</p>\n";
    } else {
        h += "<p>These are kept at their nominal values. Each line gives the combination of identified parameters that \
moves the measurements exactly as the parameter does, which is why the data cannot tell them apart.</p>\n<ul id=\"unidentifiable\">\n";
        for u in &o.unidentifiable {
            let _ = writeln!(h, "<li><code>{}</code></li>", esc(&u.reason));
        }
        h += "</ul>\n";
    }
    // Observability.
    let _ = writeln!(
        h,
        "<h2>Observability</h2>\n<p>Column-scaled identification Jacobian of the {} identified parameters at the solution: \
rank {}, condition number {:.4e}, observability index O1 = {:.4e}.</p>",
        o.free.len(),
        r.observability.rank,
        r.observability.condition_number,
        r.observability.o1
    );
    h += "<figure>";
    h += &plots::log_line("Singular values of the scaled Jacobian", "index", "singular value", &r.observability.singular_values);
    h += &plots::log_line("Convergence", "accepted step", "residual sum of squares", &o.lm.history);
    h += "</figure>\n";
    h += &residual_section(o, poses);
    h += "</body></html>\n";
    h
}

/// Whitened residuals at the solution for the histogram.
fn residual_section(o: &Outcome, poses: &[PoseRecord]) -> String {
    let r = whitened_residuals(&o.chain, &o.block, &o.estimate, poses);
    let v: Vec<f64> = r.iter().cloned().collect();
    format!(
        "<h2>Residuals</h2>\n<p>Whitened residuals (residual / stated σ) at the solution against the standard normal density.</p>\n<figure>{}</figure>\n",
        plots::residual_histogram("Whitened residuals", &v)
    )
}
