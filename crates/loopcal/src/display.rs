//! How the report and the command line show quantities.

use loopcal_core::params::Quantity;

/// Formats a standard error in display units for its quantity.
pub fn show_std(v: f64, q: Quantity) -> String {
    match q {
        Quantity::Length => format!("{:.3e} mm", v * 1e3),
        Quantity::Angle => format!("{:.3e} °", v.to_degrees()),
        Quantity::Ratio => format!("{v:.3e}"),
        Quantity::Compliance => format!("{v:.3e} rad/(N m)"),
        Quantity::LinearCompliance => format!("{v:.3e} m/N"),
    }
}
