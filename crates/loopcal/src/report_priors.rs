//! The report's "Priors" table (seed 000, section 5: a priori estimates in the objective):
//! each prior on an estimated (or prior-fixed) parameter with its mean, sigma, the
//! estimate, its posterior std and how far it moved against the prior, in sigmas. A
//! parameter whose posterior std is above 0.9 of its prior sigma is flagged "determined by
//! the prior, not the data" (element id `priors`, flagged rows of class `prior-dominated`).

use std::fmt::Write;

use loopcal_core::calibrate::priors::PriorRow;
use loopcal_core::io::text::escape_markup as esc;
use loopcal_core::params::Quantity;

use crate::display::show_std;

/// The quantity of a row by its unit.
fn quantity(unit: &str) -> Quantity {
    match unit {
        "m" => Quantity::Length,
        "rad" => Quantity::Angle,
        _ => Quantity::Ratio,
    }
}

/// A value in the report's display units (mm, degrees).
fn value(v: f64, q: Quantity) -> String {
    match q {
        Quantity::Length => format!("{:.6} mm", v * 1e3),
        Quantity::Angle => format!("{:.6} °", v.to_degrees()),
        Quantity::Ratio => format!("{v:.6e}"),
        Quantity::Compliance => format!("{v:.6e} rad/(N m)"),
        Quantity::LinearCompliance => format!("{v:.6e} m/N"),
    }
}

/// The "Priors" subsection (HTML), empty without priors.
pub fn table(rows: &[PriorRow]) -> String {
    if rows.is_empty() {
        return String::new();
    }
    let dominated = rows.iter().filter(|r| r.prior_dominated).count();
    let mut h = format!(
        "<h3 id=\"sec-priors\">Priors</h3>\n<p>The a priori estimates of <code>[priors]</code>, each a pseudo-observation \
(estimate − mean) / σ of the fit; \"moved\" is that ratio at the estimate. A parameter whose posterior std is above \
0.9 of its prior σ ({dominated} of {}) is determined by the prior, not the data; a σ of zero fixes the parameter at \
its mean.</p>\n<table id=\"priors\"><tr><th class=\"l\">name</th><th>mean</th><th>σ</th><th>estimate</th>\
<th>std (1σ)</th><th>moved (σ)</th><th class=\"l\">information</th></tr>\n",
        rows.len()
    );
    for r in rows {
        let q = quantity(r.unit);
        let (class, what) = if r.sigma == 0.0 {
            (" class=\"fixed\"", "fixed at the prior mean")
        } else if r.prior_dominated {
            (
                " class=\"prior-dominated\"",
                "<span class=\"bad\">determined by the prior, not the data</span>",
            )
        } else {
            ("", "from the data")
        };
        let _ = writeln!(
            h,
            "<tr{class}><td class=\"l\">{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{:+.3}</td><td class=\"l\">{what}</td></tr>",
            esc(&r.name),
            value(r.mean, q),
            show_std(r.sigma, q),
            value(r.estimate, q),
            if r.sigma == 0.0 { "—".into() } else { show_std(r.std, q) },
            r.moved_sigmas
        );
    }
    h += "</table>\n";
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(name: &str, sigma: f64, std: f64, dominated: bool) -> PriorRow {
        PriorRow {
            name: name.into(),
            mean: 0.5,
            sigma,
            estimate: 0.5 + sigma,
            std,
            moved_sigmas: if sigma > 0.0 { 1.0 } else { 0.0 },
            prior_dominated: dominated,
            unit: "m",
        }
    }

    #[test]
    fn flags_prior_dominated_and_fixed_rows() {
        assert_eq!(table(&[]), "");
        let h = table(&[
            row("d1", 1e-3, 0.99e-3, true),
            row("a2", 1e-3, 1e-5, false),
            row("a3", 0.0, 0.0, false),
        ]);
        assert!(h.contains("id=\"priors\""));
        assert_eq!(h.matches("determined by the prior, not the data</span>").count(), 1);
        assert!(h.contains("<tr class=\"prior-dominated\"><td class=\"l\">d1</td>"));
        assert!(h.contains("<tr class=\"fixed\"><td class=\"l\">a3</td>") && h.contains("fixed at the prior mean"));
        assert!(h.contains("(1 of 3)"));
        assert!(h.contains("+1.000"));
    }
}
