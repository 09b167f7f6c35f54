//! SVG plots for the report (plotters, SVG backend, no fonts needed).

use plotters::prelude::*;

/// Scales to a "nice" unit for display: returns (factor, unit name) for lengths in m.
pub fn length_unit(max_m: f64) -> (f64, &'static str) {
    if max_m >= 0.1 {
        (1.0, "m")
    } else if max_m >= 1e-4 {
        (1e3, "mm")
    } else {
        (1e6, "µm")
    }
}

fn upper(v: f64) -> f64 {
    if v > 0.0 && v.is_finite() {
        v * 1.08
    } else {
        1.0
    }
}

/// Per-pose error before and after calibration, one bar pair per pose.
pub fn per_pose_errors(title: &str, before: &[f64], after: &[f64]) -> String {
    let mut s = String::new();
    let max = before.iter().chain(after).cloned().fold(0.0, f64::max);
    let (f, unit) = length_unit(max);
    {
        let root = SVGBackend::with_string(&mut s, (760, 300)).into_drawing_area();
        root.fill(&WHITE).ok();
        let n = before.len().max(1) as f64;
        let chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..n + 1.0, 0.0..upper(max * f));
        let Ok(mut chart) = chart else { return String::new() };
        chart.configure_mesh().x_desc("pose").y_desc(format!("error ({unit})")).draw().ok();
        let series = [(before, RGBColor(214, 39, 40), "before (nominal)"), (after, RGBColor(31, 119, 180), "after (calibrated)")];
        for (data, color, label) in series {
            if let Ok(a) = chart.draw_series(
                data.iter()
                    .enumerate()
                    .map(|(i, &v)| Circle::new(((i + 1) as f64, v * f), 3, color.filled())),
            ) {
                a.label(label).legend(move |(x, y)| Circle::new((x + 8, y), 4, color.filled()));
            }
        }
        chart.configure_series_labels().border_style(BLACK).background_style(WHITE.mix(0.8)).draw().ok();
    }
    s
}

/// A line plot on a log-10 y axis (convergence, singular values).
pub fn log_line(title: &str, xlabel: &str, ylabel: &str, values: &[f64]) -> String {
    let mut s = String::new();
    let logs: Vec<f64> = values.iter().map(|v| v.max(1e-300).log10()).collect();
    let (lo, hi) = logs.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    let (lo, hi) = if lo.is_finite() && hi > lo { (lo - 0.2, hi + 0.2) } else { (lo - 1.0, lo + 1.0) };
    {
        let root = SVGBackend::with_string(&mut s, (520, 280)).into_drawing_area();
        root.fill(&WHITE).ok();
        let chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..(values.len().max(2) - 1) as f64, lo..hi);
        let Ok(mut chart) = chart else { return String::new() };
        chart
            .configure_mesh()
            .x_desc(xlabel)
            .y_desc(format!("log10 {ylabel}"))
            .draw()
            .ok();
        let color = RGBColor(31, 119, 180);
        chart
            .draw_series(LineSeries::new(logs.iter().enumerate().map(|(i, &v)| (i as f64, v)), color.stroke_width(2)))
            .ok();
        chart
            .draw_series(logs.iter().enumerate().map(|(i, &v)| Circle::new((i as f64, v), 3, color.filled())))
            .ok();
    }
    s
}

/// A histogram of values with the standard normal density overlaid (whitened residuals).
pub fn residual_histogram(title: &str, values: &[f64]) -> String {
    let mut s = String::new();
    let bins = 30;
    let (lo, hi) = (-4.5f64, 4.5f64);
    let w = (hi - lo) / bins as f64;
    let mut counts = vec![0usize; bins];
    for &v in values {
        let b = ((v - lo) / w).floor();
        if b >= 0.0 && (b as usize) < bins {
            counts[b as usize] += 1;
        }
    }
    let n = values.len().max(1) as f64;
    let dens: Vec<f64> = counts.iter().map(|&c| c as f64 / (n * w)).collect();
    let top = dens.iter().cloned().fold(0.4, f64::max) * 1.1;
    {
        let root = SVGBackend::with_string(&mut s, (520, 280)).into_drawing_area();
        root.fill(&WHITE).ok();
        let chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(50)
            .build_cartesian_2d(lo..hi, 0.0..top);
        let Ok(mut chart) = chart else { return String::new() };
        chart.configure_mesh().x_desc("whitened residual").y_desc("density").draw().ok();
        let color = RGBColor(31, 119, 180);
        chart
            .draw_series(dens.iter().enumerate().map(|(i, &d)| {
                let x0 = lo + i as f64 * w;
                Rectangle::new([(x0, 0.0), (x0 + w, d)], color.mix(0.6).filled())
            }))
            .ok();
        let normal = (0..=200).map(|i| {
            let x = lo + (hi - lo) * i as f64 / 200.0;
            (x, (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt())
        });
        chart.draw_series(LineSeries::new(normal, RGBColor(214, 39, 40).stroke_width(2))).ok();
    }
    s
}
