//! The report's "Parameter selection" subsection (`[identify] selection = "data"`): the
//! cross-validation curve, held-out RMS residual against the number of parameters of each
//! candidate set (figure id `fig-selection`), and the table of the candidates (element id
//! `selection`, the chosen row of class `chosen`).

use std::fmt::Write;

use loopcal_core::calibrate::Outcome;
use loopcal_core::io::text::escape_markup as esc;

/// The subsection's text and table, and the curve's SVG with its caption; `None` when the
/// data did not choose (no candidates to compare).
pub fn section(o: &Outcome) -> Option<(String, String, String)> {
    let s = o.selection.as_ref().filter(|s| s.sets.len() > 1)?;
    let chosen = &s.sets[s.chosen];
    let mut h = format!(
        "<h3 id=\"sec-selection\">Parameter selection</h3>\n<p><code>auto</code> chose {} parameters from the \
calibration data alone by {}-fold cross-validation over poses, among the {} sets the noise bound keeps for any noise \
level (the largest set whose held-out mean square is within one standard error of the least; sets kept only below the \
noise the residuals show are not candidates). The stated sigma does not enter; the noise bound at the stated sigma \
would have kept {}.</p>\n<table id=\"selection\"><tr><th>parameters</th><th>held-out RMS</th><th>noise levels kept at</th>\
<th>fitted</th><th class=\"l\">differs from the next smaller by</th></tr>\n",
        chosen.free.len(),
        s.folds,
        s.sets.len(),
        s.stated_size
    );
    for (i, c) in s.sets.iter().enumerate() {
        let diff: Vec<String> = s.differs_by(i).into_iter().map(|k| esc(&o.layout.params[k].name)).collect();
        let _ = writeln!(
            h,
            "<tr{}><td>{}</td><td>{}</td><td>{} – {} mm</td><td>{}</td><td class=\"l\">{}</td></tr>",
            if i == s.chosen { " class=\"chosen\"" } else { "" },
            c.free.len(),
            c.score.map_or("—".into(), |v| format!("{:.4} mm", v * 1e3)),
            show_mm(c.noise.0),
            show_mm(c.noise.1),
            if c.fitted { "yes" } else { "linearised" },
            diff.join(", ")
        );
    }
    h += "</table>\n";
    // The region near the least score is what matters: sets scoring above five times it
    // (far too few parameters) stay in the table only.
    let least = s.sets.iter().filter_map(|c| c.score).fold(f64::INFINITY, f64::min);
    let points: Vec<(f64, f64)> = s
        .sets
        .iter()
        .filter_map(|c| c.score.filter(|&v| v <= 5.0 * least).map(|v| (c.free.len() as f64, v * 1e3)))
        .collect();
    let off = s.sets.iter().filter(|c| c.score.is_some_and(|v| v > 5.0 * least)).count();
    let svg = crate::plots::line_with_mark(
        "Cross-validation",
        "parameters",
        "held-out RMS residual (mm)",
        &points,
        Some(chosen.free.len() as f64),
    );
    let caption = format!(
        "Held-out RMS residual per equation against the number of parameters of each candidate set ({}-fold \
cross-validation on the calibration poses); the dashed line marks the chosen set.{}",
        s.folds,
        if off > 0 {
            format!(" {off} smaller sets scoring above five times the least are in the table only.")
        } else {
            String::new()
        }
    );
    Some((h, svg, caption))
}

/// A noise level in mm, compactly.
fn show_mm(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else {
        format!("{:.2e}", v * 1e3)
    }
}
