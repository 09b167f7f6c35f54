//! SVG plots for the report: charts drawn with plotters' SVG backend (no fonts needed) and
//! a hand-written correlation heat map (so that every cell can carry a tooltip).

use std::fmt::Write;

use nalgebra::DMatrix;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use loopcal_core::io::text::escape_markup as esc;

/// Most poses a per-pose error plot draws (each as a before and an after point).
pub const MAX_POSES: usize = 1200;
/// Most points each series of a small scatter plot (error against a joint) draws.
pub const MAX_SCATTER: usize = 300;
/// Most order statistics a normal probability plot draws.
pub const MAX_QUANTILES: usize = 1500;

/// Colour of calibrated / calibration-data series.
pub const BLUE: RGBColor = RGBColor(31, 119, 180);
/// Colour of nominal (before) series and reference lines.
pub const RED: RGBColor = RGBColor(214, 39, 40);
/// Colour of validation-data series.
pub const ORANGE: RGBColor = RGBColor(255, 127, 14);

/// The CSS form of a colour, for legends written in HTML.
pub fn css(c: RGBColor) -> String {
    format!("#{:02x}{:02x}{:02x}", c.0, c.1, c.2)
}

const CAPTION: u32 = 17;
const LABEL: u32 = 14;
const DESC: u32 = 15;
/// Faint grid lines between two labelled ones (plotters draws up to 10 by default, about
/// 80 of a chart's 100 SVG elements of grid; one keeps a finer grid to read values by).
const LIGHT_LINES: usize = 1;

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

/// Top of a value axis: 8 % above the largest value (1 when there is none).
pub fn upper(v: f64) -> f64 {
    if v > 0.0 && v.is_finite() {
        v * 1.08
    } else {
        1.0
    }
}

/// Which elements of a long series a plot draws, so that the report stays small for large
/// campaigns: every `step`-th element (the first and the last included) and, for each key,
/// the `largest` elements with the largest key (the worst errors stay visible).
#[derive(Debug, Clone, PartialEq)]
pub struct Decimation {
    /// The elements drawn, ascending.
    pub indices: Vec<usize>,
    /// Length of the series.
    pub n: usize,
    /// Spacing of the evenly spaced elements (1: all are drawn).
    pub step: usize,
    /// Elements with the largest key added per key (0 when all are drawn).
    pub largest: usize,
}

impl Decimation {
    /// Whether some elements are left out.
    pub fn thinned(&self) -> bool {
        self.indices.len() < self.n
    }
}

/// At most `cap` of the `n` elements of a series, deterministic: a tenth of `cap` shared by
/// the keys' largest values (NaN counts as smallest), the rest evenly spaced.
pub fn decimate(n: usize, cap: usize, keys: &[&[f64]]) -> Decimation {
    let keys: Vec<Box<dyn Fn(usize) -> f64 + '_>> = keys
        .iter()
        .map(|key| Box::new(move |i: usize| key.get(i).copied().unwrap_or(f64::NAN)) as Box<dyn Fn(usize) -> f64>)
        .collect();
    decimate_by(n, cap, &keys)
}

/// [`decimate`] with keys given as functions of the element's index (no key vector).
pub fn decimate_by(n: usize, cap: usize, keys: &[Box<dyn Fn(usize) -> f64 + '_>]) -> Decimation {
    if n <= cap || cap < 20 {
        return Decimation {
            indices: (0..n).collect(),
            n,
            step: 1,
            largest: 0,
        };
    }
    let largest = cap / 10 / keys.len().max(1);
    // Evenly spaced, then the last element: at most cap - 10 % of cap.
    let step = n.div_ceil(cap - cap / 10 - 1);
    let mut indices: Vec<usize> = (0..n).step_by(step).chain([n - 1]).collect();
    for key in keys {
        indices.extend(largest_of(n, largest, |i| {
            let v = key(i);
            if v.is_nan() {
                f64::NEG_INFINITY
            } else {
                v
            }
        }));
    }
    indices.sort_unstable();
    indices.dedup();
    Decimation { indices, n, step, largest }
}

/// The `k` indices of `0..n` with the largest `value` (ties to the lower index), through a
/// heap of `k` (memory independent of `n`).
fn largest_of(n: usize, k: usize, value: impl Fn(usize) -> f64) -> Vec<usize> {
    use std::cmp::{Ordering, Reverse};
    use std::collections::BinaryHeap;
    /// An index ranked by its value, then the lower index first.
    struct Ranked(f64, usize);
    impl Ord for Ranked {
        fn cmp(&self, o: &Self) -> Ordering {
            self.0.total_cmp(&o.0).then(o.1.cmp(&self.1))
        }
    }
    impl PartialOrd for Ranked {
        fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
            Some(self.cmp(o))
        }
    }
    impl PartialEq for Ranked {
        fn eq(&self, o: &Self) -> bool {
            self.cmp(o) == Ordering::Equal
        }
    }
    impl Eq for Ranked {}
    if k == 0 {
        return Vec::new();
    }
    // The smallest kept on top, replaced by any better.
    let mut heap: BinaryHeap<Reverse<Ranked>> = BinaryHeap::with_capacity(k + 1);
    for i in 0..n {
        let r = Ranked(value(i), i);
        if heap.len() < k {
            heap.push(Reverse(r));
        } else if heap.peek().is_some_and(|top| r > top.0) {
            heap.pop();
            heap.push(Reverse(r));
        }
    }
    heap.into_iter().map(|r| r.0 .1).collect()
}

/// Tick label: the shortest decimal form (up to 6 decimals), no "-0".
fn tick(v: &f64) -> String {
    let s = format!("{v:.6}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.into()
    }
}

/// Tick label of an integer axis: blank between integers.
fn int_tick(v: &f64) -> String {
    if (v - v.round()).abs() < 1e-9 {
        format!("{}", v.round() as i64)
    } else {
        String::new()
    }
}

type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Axes, tick labels and a light grid.
fn mesh(chart: &mut Chart, xdesc: &str, ydesc: &str, xfmt: &dyn Fn(&f64) -> String, labels: (usize, usize)) {
    chart
        .configure_mesh()
        .x_desc(xdesc)
        .y_desc(ydesc)
        .x_labels(labels.0)
        .y_labels(labels.1)
        .x_label_formatter(xfmt)
        .y_label_formatter(&tick)
        .label_style(("sans-serif", LABEL))
        .axis_desc_style(("sans-serif", DESC))
        .bold_line_style(RGBColor(215, 215, 215))
        .light_line_style(RGBColor(242, 242, 242))
        .max_light_lines(LIGHT_LINES)
        .draw()
        .ok();
}

/// The markers of dense point series, written into the SVG directly: plotters' SVG backend
/// formats seven attributes a circle (about 6,000 instructions), and a report of 1000 poses
/// draws about 8,000 of them. Our own few lines, not a replacement for the backend: each
/// series is one group holding its colour, its circles carry only centre and radius, and
/// the groups go after everything plotters drew (the legend boxes have head room above
/// the points, so they do not overlap).
#[derive(Default)]
struct Dots {
    svg: String,
}

impl Dots {
    /// Circles of `radius` pixels at `points` (chart coordinates), filled with `color`.
    fn series(&mut self, chart: &Chart, points: &[(f64, f64)], radius: u32, color: RGBAColor) {
        if points.is_empty() {
            return;
        }
        let _ = write!(
            self.svg,
            "<g fill=\"#{:02X}{:02X}{:02X}\" fill-opacity=\"{}\" stroke=\"none\">",
            color.0, color.1, color.2, color.3
        );
        // Integers by itoa: `write!` would take most of the time here.
        let mut digits = itoa::Buffer::new();
        let r = digits.format(radius).to_string();
        for p in points {
            let (x, y) = chart.backend_coord(p);
            self.svg.push_str("<circle cx=\"");
            self.svg.push_str(digits.format(x));
            self.svg.push_str("\" cy=\"");
            self.svg.push_str(digits.format(y));
            self.svg.push_str("\" r=\"");
            self.svg.push_str(&r);
            self.svg.push_str("\"/>");
        }
        self.svg.push_str("</g>\n");
    }

    /// `svg` with the markers placed before its closing tag (nothing to place, or no
    /// chart: `svg` as it is).
    fn placed_in(self, mut svg: String) -> String {
        if let Some(end) = svg.rfind("</svg>").filter(|_| !self.svg.is_empty()) {
            svg.insert_str(end, &self.svg);
        }
        svg
    }
}

/// [`chart`] whose `body` may also draw markers through [`Dots`].
fn chart_with_dots(
    title: &str,
    frame: Frame,
    ranges: (std::ops::Range<f64>, std::ops::Range<f64>),
    legend: Option<SeriesLabelPosition>,
    body: impl FnOnce(&mut Chart, &mut Dots),
) -> String {
    let mut dots = Dots::default();
    let svg = chart(title, frame, ranges, legend, |c| body(c, &mut dots));
    dots.placed_in(svg)
}

/// A legend entry for a series drawn as [`Dots`]: an empty series carrying the label.
fn dot_legend(chart: &mut Chart, label: &str, radius: i32, color: RGBColor) {
    let empty = std::iter::empty::<Circle<(f64, f64), i32>>();
    if let Ok(a) = chart.draw_series(empty) {
        a.label(label).legend(move |(x, y)| Circle::new((x + 8, y), radius, color.filled()));
    }
}

/// Size and margins of a chart: canvas (width, height), outer margin, width of the y label
/// area.
struct Frame {
    size: (u32, u32),
    margin: u32,
    y_area: u32,
}

/// An SVG chart: the canvas, caption and axes ranges set up, then `body` draws on it and the
/// series' legend box goes at `legend` (an empty string if plotters cannot build the axes).
fn chart(
    title: &str,
    frame: Frame,
    (x, y): (std::ops::Range<f64>, std::ops::Range<f64>),
    legend: Option<SeriesLabelPosition>,
    body: impl FnOnce(&mut Chart),
) -> String {
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, frame.size).into_drawing_area();
        root.fill(&WHITE).ok();
        let chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", CAPTION))
            .margin(frame.margin)
            .margin_right(24)
            .x_label_area_size(40)
            .y_label_area_size(frame.y_area)
            .build_cartesian_2d(x, y);
        let Ok(mut chart) = chart else {
            return String::new();
        };
        body(&mut chart);
        if let Some(position) = legend {
            chart
                .configure_series_labels()
                .position(position)
                .label_font(("sans-serif", LABEL))
                .border_style(RGBColor(160, 160, 160))
                .background_style(WHITE.mix(0.9))
                .draw()
                .ok();
        }
    }
    s
}

/// Per-pose error before and after calibration, one point pair per pose (at most
/// [`MAX_POSES`] poses: see [`decimate`]; points on one pixel drawn once), and which poses
/// it draws.
pub fn per_pose_errors(title: &str, before: &[f64], after: &[f64]) -> (String, Decimation) {
    let max = before.iter().chain(after).cloned().fold(0.0, f64::max);
    let (f, unit) = length_unit(max);
    let drawn = decimate(before.len().max(after.len()), MAX_POSES, &[before, after]);
    let keep = &drawn.indices;
    let n = before.len().max(1) as f64;
    // Head room above the largest error keeps the legend off the points.
    let top = if max > 0.0 && max.is_finite() { max * f * 1.35 } else { 1.0 };
    let frame = Frame {
        size: (760, 300),
        margin: 10,
        y_area: 60,
    };
    let svg = chart_with_dots(
        title,
        frame,
        (0.0..n + 1.0, 0.0..top),
        Some(SeriesLabelPosition::UpperRight),
        |chart, dots| {
            mesh(chart, "pose", &format!("position error ({unit})"), &int_tick, (10, 6));
            let series = [(before, RED, "before (nominal)"), (after, BLUE, "after (calibrated)")];
            for (data, color, label) in series {
                let pts: Vec<(f64, f64)> = keep.iter().filter_map(|&i| data.get(i).map(|&v| ((i + 1) as f64, v * f))).collect();
                dots.series(chart, &one_per_pixel(chart, pts), 3, color.to_rgba());
                dot_legend(chart, label, 4, color);
            }
        },
    );
    (svg, drawn)
}

/// The standardised residual z of each pose (poses with z above `threshold` red, the
/// others blue) with the threshold as a dashed line; decimated like
/// [`per_pose_errors`] (the largest z always drawn).
pub fn standardized_residuals(title: &str, z: &[f64], threshold: f64) -> (String, Decimation) {
    let finite = |v: f64| if v.is_finite() { v } else { 0.0 };
    // Head room above the largest keeps the legend off the points.
    let top = z.iter().cloned().map(finite).fold(threshold, f64::max) * 1.45;
    let bottom = z.iter().cloned().map(finite).fold(0.0, f64::min).min(-1.0) * 1.15;
    let drawn = decimate(z.len(), MAX_POSES, &[z]);
    let n = z.len().max(1) as f64;
    let frame = Frame {
        size: (760, 300),
        margin: 10,
        y_area: 50,
    };
    let svg = chart_with_dots(
        title,
        frame,
        (0.0..n + 1.0, bottom..top),
        Some(SeriesLabelPosition::UpperRight),
        |chart, dots| {
            mesh(chart, "pose", "standardised residual z", &int_tick, (10, 6));
            for (above, color, label) in [(false, BLUE, "below the threshold"), (true, RED, "flagged")] {
                let pts: Vec<(f64, f64)> = drawn
                    .indices
                    .iter()
                    .filter_map(|&i| z.get(i).map(|&v| ((i + 1) as f64, v)))
                    .filter(|p| p.1.is_finite() && (p.1 > threshold) == above)
                    .collect();
                dots.series(chart, &one_per_pixel(chart, pts), 3, color.to_rgba());
                dot_legend(chart, label, 4, color);
            }
            let dashes = (0..60).map(|i| {
                let (a, b) = (n * i as f64 / 60.0, n * (i as f64 + 0.5) / 60.0);
                PathElement::new([(a, threshold), (b, threshold)], RED.stroke_width(1))
            });
            chart.draw_series(dashes).ok();
        },
    );
    (svg, drawn)
}

/// The points of one opaque series that land on distinct pixels (the first of each):
/// drawing the others would not change the picture.
fn one_per_pixel(chart: &Chart, pts: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    let mut seen = std::collections::HashSet::new();
    pts.into_iter().filter(|p| seen.insert(chart.backend_coord(p))).collect()
}

/// An axis range for `values`: theirs padded by 6 % of it on each side; when they are all
/// one value v, v -/+ `flat_pad(v)`; (-1, 1) when there are none.
fn padded_range(values: &[f64], flat_pad: impl Fn(f64) -> f64) -> (f64, f64) {
    let (lo, hi) = values
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    if !lo.is_finite() {
        (-1.0, 1.0)
    } else if hi > lo {
        let pad = 0.06 * (hi - lo);
        (lo - pad, hi + pad)
    } else {
        let pad = flat_pad(lo);
        (lo - pad, hi + pad)
    }
}

/// A line plot on a log-10 y axis (convergence, singular values). The x axis counts from
/// `first` in steps of one.
pub fn log_line(title: &str, xlabel: &str, ylabel: &str, values: &[f64], first: usize) -> String {
    let logs: Vec<f64> = values.iter().map(|v| v.max(1e-300).log10()).collect();
    let (lo, hi) = padded_range(&logs, |_| 1.0);
    let x0 = first as f64;
    let x1 = (first + values.len().max(2) - 1) as f64;
    let frame = Frame {
        size: (520, 300),
        margin: 12,
        y_area: 58,
    };
    chart(title, frame, (x0 - 0.3..x1 + 0.3, lo..hi), None, |chart| {
        let nx = values.len().clamp(2, 10);
        mesh(chart, xlabel, &format!("log10 {ylabel}"), &int_tick, (nx, 6));
        let pts: Vec<(f64, f64)> = logs.iter().enumerate().map(|(i, &v)| (x0 + i as f64, v)).collect();
        chart.draw_series(LineSeries::new(pts.iter().cloned(), BLUE.stroke_width(2))).ok();
        chart.draw_series(pts.iter().map(|&p| Circle::new(p, 3, BLUE.filled()))).ok();
    })
}

/// Range of the residual histogram (whitened residuals outside are not drawn).
pub const HISTOGRAM_RANGE: f64 = 4.5;

/// A histogram of values with the standard normal density overlaid (whitened residuals).
pub fn residual_histogram(title: &str, values: &[f64]) -> String {
    let bins = 30;
    let (lo, hi) = (-HISTOGRAM_RANGE, HISTOGRAM_RANGE);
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
    let frame = Frame {
        size: (520, 340),
        margin: 12,
        y_area: 55,
    };
    chart(title, frame, (lo..hi, 0.0..top), None, |chart| {
        mesh(chart, "whitened residual", "density", &tick, (10, 6));
        chart
            .draw_series(dens.iter().enumerate().map(|(i, &d)| {
                let x0 = lo + i as f64 * w;
                Rectangle::new([(x0, 0.0), (x0 + w, d)], BLUE.mix(0.6).filled())
            }))
            .ok();
        let normal = (0..=200).map(|i| {
            let x = lo + (hi - lo) * i as f64 / 200.0;
            (x, (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt())
        });
        chart.draw_series(LineSeries::new(normal, RED.stroke_width(2))).ok();
    })
}

/// Quantile function of the standard normal distribution (Acklam's rational
/// approximation, relative error below 1.2e-9), for 0 < p < 1.
pub fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.38357751867269e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [7.784695709041462e-3, 3.224671290700398e-1, 2.445134137142996, 3.754408661907416];
    if p <= 0.0 {
        return f64::NEG_INFINITY;
    }
    if p >= 1.0 {
        return f64::INFINITY;
    }
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5]) / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < 0.02425 {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - 0.02425 {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// Normal probability (Q–Q) plot: sorted values against standard normal quantiles at Blom's
/// plotting positions (i - 3/8) / (n + 1/4), with the line y = x; at most
/// [`MAX_QUANTILES`] order statistics (the largest in magnitude among them, see
/// [`decimate`]; points on one pixel drawn once), and which it draws.
pub fn normal_qq(title: &str, mut v: Vec<f64>) -> (String, Decimation) {
    v.retain(|x| x.is_finite());
    // Unstable is the same order (total_cmp ties only identical values) without a buffer.
    v.sort_unstable_by(f64::total_cmp);
    let n = v.len();
    let drawn = decimate_by(n, MAX_QUANTILES, &[Box::new(|i| v[i].abs())]);
    let pts: Vec<(f64, f64)> = drawn
        .indices
        .iter()
        .map(|&i| (normal_quantile((i as f64 + 0.625) / (n as f64 + 0.25)), v[i]))
        .collect();
    let lim = pts.iter().fold(3.5f64, |m, &(x, y)| m.max(x.abs()).max(y.abs())) * 1.05;
    let frame = Frame {
        size: (420, 340),
        margin: 12,
        y_area: 50,
    };
    let svg = chart_with_dots(
        title,
        frame,
        (-lim..lim, -lim..lim),
        Some(SeriesLabelPosition::UpperLeft),
        |chart, dots| {
            mesh(chart, "standard normal quantile", "whitened residual", &tick, (8, 8));
            if let Ok(a) = chart.draw_series(LineSeries::new([(-lim, -lim), (lim, lim)], RED.stroke_width(2))) {
                a.label("y = x")
                    .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], RED.stroke_width(2)));
            }
            dots.series(chart, &one_per_pixel(chart, pts), 2, BLUE.to_rgba());
            dot_legend(chart, "residuals", 3, BLUE);
        },
    );
    (svg, drawn)
}

/// One series of a scatter plot, in display units (already decimated: every point is drawn).
pub struct Series<'a> {
    /// Points (x, y).
    pub points: &'a [(f64, f64)],
    /// Colour.
    pub color: RGBColor,
}

/// A small scatter plot over the given ranges (the legend is the caller's, in HTML).
pub fn scatter(title: &str, xdesc: &str, ydesc: &str, x: (f64, f64), y: (f64, f64), series: &[Series]) -> String {
    let frame = Frame {
        size: (360, 250),
        margin: 10,
        y_area: 55,
    };
    chart_with_dots(title, frame, (x.0..x.1, y.0..y.1), None, |chart, dots| {
        mesh(chart, xdesc, ydesc, &tick, (6, 5));
        for se in series {
            // Lighter markers where they crowd, so that their density shows.
            dots.series(chart, se.points, 2, se.color.mix(if se.points.len() > 300 { 0.55 } else { 0.85 }));
        }
    })
}

/// Colour of a correlation coefficient in -1..1 (diverging blue–white–red, ColorBrewer RdBu).
/// A line of values against integers (planned poses K against predicted error), with a
/// dashed vertical line at `mark` (the least K the calibration index allows).
pub fn line_with_mark(title: &str, xdesc: &str, ydesc: &str, points: &[(f64, f64)], mark: Option<f64>) -> String {
    let (x0, x1) = points
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.0), b.max(p.0)));
    let x0 = mark.map_or(x0, |m| x0.min(m));
    let (x0, x1) = if x1 > x0 { (x0, x1) } else { (x0 - 1.0, x0 + 1.0) };
    let top = upper(points.iter().map(|p| p.1).fold(0.0, f64::max));
    let frame = Frame {
        size: (520, 300),
        margin: 12,
        y_area: 58,
    };
    chart(title, frame, (x0 - 0.5..x1 + 0.5, 0.0..top), None, |chart| {
        mesh(chart, xdesc, ydesc, &int_tick, (10, 6));
        chart
            .draw_series(LineSeries::new(points.iter().cloned(), BLUE.stroke_width(2)))
            .ok();
        chart.draw_series(points.iter().map(|&p| Circle::new(p, 3, BLUE.filled()))).ok();
        if let Some(m) = mark {
            let dashes = (0..20).map(|i| {
                let (a, b) = (top * i as f64 / 20.0, top * (i as f64 + 0.5) / 20.0);
                PathElement::new([(m, a), (m, b)], RED.stroke_width(2))
            });
            chart.draw_series(dashes).ok();
        }
    })
}

/// A signed value against the iteration (an estimator's parameter history, seed 002
/// Figures 12 and 16): iterations 1..n on x, the value in `ydesc` units on y (the range
/// padded to the values'; at most [`MAX_POSES`] points drawn, evenly thinned).
pub fn history(title: &str, ydesc: &str, values: &[f64]) -> String {
    let (lo, hi) = padded_range(values, |v| v.abs().max(1e-12) * 0.1);
    let n = values.len().max(2);
    let frame = Frame {
        size: (360, 240),
        margin: 10,
        y_area: 64,
    };
    let step = values.len().div_ceil(MAX_POSES).max(1);
    chart(title, frame, (0.5..n as f64 + 0.5, lo..hi), None, |chart| {
        mesh(chart, "iteration", ydesc, &int_tick, (6, 5));
        let pts = values.iter().enumerate().step_by(step).map(|(i, &v)| ((i + 1) as f64, v));
        chart.draw_series(LineSeries::new(pts, BLUE.stroke_width(2))).ok();
    })
}

/// Horizontal bars of positive values, one per label (values in display units, written at
/// each bar's end), on a logarithmic axis (decades) when they span more than `LOG_SPAN`.
pub fn bars(title: &str, xdesc: &str, labels: &[String], values: &[f64]) -> String {
    const LOG_SPAN: f64 = 30.0;
    let n = labels.len().max(1);
    let finite: Vec<f64> = values.iter().cloned().filter(|v| v.is_finite() && *v > 0.0).collect();
    let (lo, hi) = (
        finite.iter().cloned().fold(f64::INFINITY, f64::min),
        finite.iter().cloned().fold(0.0, f64::max),
    );
    let log = !finite.is_empty() && hi / lo > LOG_SPAN;
    // Axis coordinate of a value: the value, or its decade exponent.
    let at = |v: f64| if log { v.log10() } else { v };
    let (left, right) = if log {
        (lo.log10().floor(), hi.log10().ceil() + 0.35)
    } else {
        (0.0, upper(hi) * 1.15)
    };
    let frame = Frame {
        size: (660, 60 + 38 * n as u32),
        margin: 10,
        y_area: 130,
    };
    let top = n as f64 - 0.5;
    chart(title, frame, (left..right, -0.5..top), None, |chart| {
        let decade = |x: &f64| {
            if (x - x.round()).abs() < 1e-9 {
                tick(&10f64.powi(x.round() as i32))
            } else {
                String::new()
            }
        };
        let label = |y: &f64| {
            let k = y.round();
            if (y - k).abs() < 1e-9 && k >= 0.0 && (k as usize) < n {
                labels.get(n - 1 - k as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        };
        let mut mesh = chart.configure_mesh();
        mesh.x_desc(xdesc)
            .y_labels(n * 2 + 1)
            .y_label_formatter(&label)
            .label_style(("sans-serif", LABEL))
            .axis_desc_style(("sans-serif", DESC))
            .disable_y_mesh()
            .bold_line_style(RGBColor(215, 215, 215))
            .light_line_style(RGBColor(242, 242, 242))
            .max_light_lines(LIGHT_LINES);
        if log {
            mesh.x_labels(((right - left).ceil() as usize + 1) * 4).x_label_formatter(&decade);
        } else {
            mesh.x_label_formatter(&tick);
        }
        mesh.draw().ok();
        for (i, &v) in values.iter().enumerate().filter(|(_, v)| v.is_finite() && **v > 0.0) {
            let y = (n - 1 - i) as f64;
            chart
                .draw_series([Rectangle::new([(left, y - 0.3), (at(v), y + 0.3)], BLUE.mix(0.8).filled())])
                .ok();
            let text = Text::new(
                format!(" {}", tick(&((v * 100.0).round() / 100.0))),
                (at(v), y + 0.15),
                ("sans-serif", LABEL),
            );
            chart.draw_series([text]).ok();
        }
    })
}

/// The diverging colour scale from +1 (top) to -1 (bottom) as a 16-wide bar of 40 bands at
/// `x`, from `top` down `height` (the heat maps' colour bars).
fn diverging_bar(s: &mut String, x: f64, top: f64, height: f64) {
    let steps = 40;
    let bh = height / steps as f64;
    for k in 0..steps {
        let t = 1.0 - 2.0 * (k as f64 + 0.5) / steps as f64;
        let (cr, cg, cb) = diverging(t);
        let _ = writeln!(
            s,
            "<rect x=\"{x}\" y=\"{:.2}\" width=\"16\" height=\"{:.2}\" fill=\"#{cr:02x}{cg:02x}{cb:02x}\"/>",
            top + k as f64 * bh,
            bh + 0.3
        );
    }
}

pub fn diverging(r: f64) -> (u8, u8, u8) {
    const STOPS: [(u8, u8, u8); 7] = [
        (33, 102, 172),
        (103, 169, 207),
        (209, 229, 240),
        (247, 247, 247),
        (253, 219, 199),
        (239, 138, 98),
        (178, 24, 43),
    ];
    if !r.is_finite() {
        return (190, 190, 190);
    }
    let t = (r.clamp(-1.0, 1.0) + 1.0) * 3.0;
    let k = (t.floor() as usize).min(5);
    let u = t - k as f64;
    let (a, b) = (STOPS[k], STOPS[k + 1]);
    let mix = |x: u8, y: u8| (x as f64 + (y as f64 - x as f64) * u).round() as u8;
    (mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Lower-case hexadecimal digits.
const HEX: &[u8; 16] = b"0123456789abcdef";

/// Heat map of a correlation matrix with `names` on both axes, a colour bar -1..1 and a
/// tooltip per cell. `breaks[k]` draws a separator before row/column k (parameter groups).
pub fn correlation_heatmap(title: &str, names: &[String], breaks: &[bool], rho: &DMatrix<f64>) -> String {
    let n = names.len();
    let cell = (560 / n.max(1)).clamp(8, 28) as f64;
    let fs = (cell * 0.75).clamp(7.0, 12.0);
    let longest = names.iter().map(|s| s.chars().count()).max().unwrap_or(1) as f64;
    let label = (longest * fs * 0.62 + 10.0).ceil();
    let (left, top) = (label, 34.0);
    let side = cell * n as f64;
    let bar_x = left + side + 28.0;
    let (w, h) = ((bar_x + 16.0 + 48.0).ceil(), (top + side + label + 6.0).ceil());
    let mut s = String::new();
    let _ = write!(
        s,
        "<svg width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" xmlns=\"http://www.w3.org/2000/svg\" \
font-family=\"sans-serif\"><rect x=\"0\" y=\"0\" width=\"{w}\" height=\"{h}\" fill=\"#ffffff\"/>\n\
<text x=\"{}\" y=\"20\" text-anchor=\"middle\" font-size=\"13.7\">{}</text>\n",
        left + side / 2.0,
        esc(title)
    );
    // n^2 cells: the names escaped once, and the coordinates (whole pixels: `cell`, `left`
    // and `top` are integers) written by itoa, the same text as `{}` of their f64 values.
    let escaped: Vec<String> = names.iter().map(|name| esc(name)).collect();
    let whole = |v: f64| (v.fract() == 0.0 && v.abs() < 1e15).then_some(v as i64);
    let mut digits = itoa::Buffer::new();
    let size = format!("\" width=\"{cell}\" height=\"{cell}\" fill=\"#");
    for i in 0..n {
        for j in 0..n {
            let r = rho[(i, j)];
            let (cr, cg, cb) = diverging(r);
            let (x, y) = (left + j as f64 * cell, top + i as f64 * cell);
            s.push_str("<rect x=\"");
            match whole(x) {
                Some(v) => s.push_str(digits.format(v)),
                None => {
                    let _ = write!(s, "{x}");
                }
            }
            s.push_str("\" y=\"");
            match whole(y) {
                Some(v) => s.push_str(digits.format(v)),
                None => {
                    let _ = write!(s, "{y}");
                }
            }
            s.push_str(&size);
            for byte in [cr, cg, cb] {
                s.push(HEX[usize::from(byte >> 4)] as char);
                s.push(HEX[usize::from(byte & 15)] as char);
            }
            s.push_str("\"><title>");
            s.push_str(&escaped[i]);
            s.push_str(" / ");
            s.push_str(&escaped[j]);
            s.push_str(": ");
            if r.is_finite() {
                let _ = write!(s, "ρ = {r:+.4}");
            } else {
                s.push_str("not available");
            }
            s.push_str("</title></rect>\n");
        }
    }
    // Parameter-group separators and the frame.
    for (k, _) in breaks.iter().enumerate().filter(|(k, b)| **b && *k > 0 && *k < n) {
        let p = k as f64 * cell;
        let _ = writeln!(
            s,
            "<line x1=\"{left}\" y1=\"{y}\" x2=\"{x2}\" y2=\"{y}\" stroke=\"#555\" stroke-width=\"0.8\"/>\
<line x1=\"{x}\" y1=\"{top}\" x2=\"{x}\" y2=\"{y2}\" stroke=\"#555\" stroke-width=\"0.8\"/>",
            y = top + p,
            x2 = left + side,
            x = left + p,
            y2 = top + side
        );
    }
    let _ = writeln!(
        s,
        "<rect x=\"{left}\" y=\"{top}\" width=\"{side}\" height=\"{side}\" fill=\"none\" stroke=\"#333\" stroke-width=\"1\"/>"
    );
    for (i, name) in names.iter().enumerate() {
        let c = (i as f64 + 0.5) * cell;
        let _ = writeln!(
            s,
            "<text x=\"{}\" y=\"{}\" dy=\"0.35em\" text-anchor=\"end\" font-size=\"{fs}\">{}</text>\
<text transform=\"translate({},{}) rotate(-90)\" dy=\"0.35em\" text-anchor=\"end\" font-size=\"{fs}\">{}</text>",
            left - 4.0,
            top + c,
            esc(name),
            left + c,
            top + side + 4.0,
            esc(name)
        );
    }
    // Colour bar.
    diverging_bar(&mut s, bar_x, top, side);
    let _ = writeln!(
        s,
        "<rect x=\"{bar_x}\" y=\"{top}\" width=\"16\" height=\"{side}\" fill=\"none\" stroke=\"#333\" stroke-width=\"0.8\"/>\
<text x=\"{}\" y=\"{}\" text-anchor=\"middle\" font-size=\"12\">ρ</text>",
        bar_x + 8.0,
        top - 6.0
    );
    for r in [1.0, 0.5, 0.0, -0.5, -1.0] {
        let y = top + (1.0 - r) / 2.0 * side;
        let _ = writeln!(
            s,
            "<line x1=\"{}\" y1=\"{y}\" x2=\"{}\" y2=\"{y}\" stroke=\"#333\"/>\
<text x=\"{}\" y=\"{y}\" dy=\"0.35em\" font-size=\"11\">{}</text>",
            bar_x + 16.0,
            bar_x + 20.0,
            bar_x + 23.0,
            tick(&r)
        );
    }
    s += "</svg>\n";
    s
}

/// One labelled line of [`lines`], in display units.
pub struct Line<'a> {
    /// Legend label.
    pub label: &'a str,
    /// Colour.
    pub color: RGBColor,
    /// Points (x, y), in drawing order.
    pub points: &'a [(f64, f64)],
}

/// Several lines on common axes with a legend (trajectory errors along a path, error
/// against a sweep variable), at most [`MAX_POSES`] points per line. `log_x` draws x on a log10 axis (values must be positive).
pub fn lines(title: &str, xdesc: &str, ydesc: &str, series: &[Line], log_x: bool) -> String {
    let fx = |x: f64| if log_x { x.max(1e-300).log10() } else { x };
    let all = series.iter().flat_map(|l| l.points.iter());
    let (x0, x1, top) = all.fold((f64::INFINITY, f64::NEG_INFINITY, 0.0f64), |(a, b, t), p| {
        (a.min(fx(p.0)), b.max(fx(p.0)), if p.1.is_finite() { t.max(p.1) } else { t })
    });
    let (x0, x1) = if x1 > x0 { (x0, x1) } else { (x0 - 1.0, x0 + 1.0) };
    let top = upper(top) * 1.25;
    let frame = Frame {
        size: (620, 330),
        margin: 12,
        y_area: 62,
    };
    let xfmt = move |v: &f64| if log_x { tick(&10f64.powf(*v)) } else { tick(v) };
    chart(title, frame, (x0..x1, 0.0..top), Some(SeriesLabelPosition::UpperRight), |chart| {
        mesh(chart, xdesc, ydesc, &xfmt, (8, 6));
        for l in series {
            let c = l.color;
            // At most MAX_POSES points a line (every k-th, the last included).
            let step = l.points.len().div_ceil(MAX_POSES).max(1);
            let mut pts: Vec<(f64, f64)> = l
                .points
                .iter()
                .step_by(step)
                .map(|p| (fx(p.0), p.1))
                .filter(|p| p.1.is_finite())
                .collect();
            if let Some(last) = l.points.last().filter(|_| (l.points.len() - 1) % step != 0) {
                pts.push((fx(last.0), last.1));
            }
            if let Ok(s) = chart.draw_series(LineSeries::new(pts, c.stroke_width(2))) {
                s.label(l.label)
                    .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], c.stroke_width(2)));
            }
        }
    })
}

/// A heat map of `values[i * x.len() + j]` (row i at `y[i]`, column j at `x[j]`) on a
/// log10 colour scale centred on 1 (white: the reference value 1; red above, blue below,
/// saturating at `span` decades), at most 60 cells per side (every k-th row and
/// column drawn), with a colour bar; each cell's tooltip gives its coordinates and value.
pub fn log_heatmap(title: &str, xdesc: &str, ydesc: &str, x: &[f64], y: &[f64], values: &[f64], span: f64) -> String {
    const MAX_CELLS: usize = 60;
    let (nx, ny) = (x.len(), y.len());
    if nx == 0 || ny == 0 || values.len() != nx * ny {
        return String::new();
    }
    let (sx, sy) = (nx.div_ceil(MAX_CELLS), ny.div_ceil(MAX_CELLS));
    let cols: Vec<usize> = (0..nx).step_by(sx).collect();
    let rows: Vec<usize> = (0..ny).step_by(sy).collect();
    let cell = (420.0 / cols.len().max(rows.len()) as f64).clamp(3.0, 40.0);
    let (left, top) = (70.0, 34.0);
    let (w_side, h_side) = (cell * cols.len() as f64, cell * rows.len() as f64);
    let bar_x = left + w_side + 24.0;
    let (w, h) = ((bar_x + 16.0 + 60.0).ceil(), (top + h_side + 52.0).ceil());
    let colour = |v: f64| diverging(if v > 0.0 { v.log10() / span } else { f64::NAN });
    let mut s = String::new();
    let _ = write!(
        s,
        "<svg width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" xmlns=\"http://www.w3.org/2000/svg\" \
font-family=\"sans-serif\"><rect x=\"0\" y=\"0\" width=\"{w}\" height=\"{h}\" fill=\"#ffffff\"/>\n\
<text x=\"{}\" y=\"20\" text-anchor=\"middle\" font-size=\"13.7\">{}</text>\n",
        left + w_side / 2.0,
        esc(title)
    );
    for (r, &i) in rows.iter().enumerate() {
        for (c, &j) in cols.iter().enumerate() {
            let v = values[i * nx + j];
            let (cr, cg, cb) = colour(v);
            let _ = writeln!(
                s,
                "<rect x=\"{:.2}\" y=\"{:.2}\" width=\"{:.2}\" height=\"{:.2}\" fill=\"#{cr:02x}{cg:02x}{cb:02x}\"><title>{} = {}, {} = {}: {:.4}</title></rect>",
                left + c as f64 * cell,
                top + h_side - (r + 1) as f64 * cell,
                cell + 0.2,
                cell + 0.2,
                esc(xdesc),
                tick(&x[j]),
                esc(ydesc),
                tick(&y[i]),
                v
            );
        }
    }
    let _ = writeln!(
        s,
        "<rect x=\"{left}\" y=\"{top}\" width=\"{w_side}\" height=\"{h_side}\" fill=\"none\" stroke=\"#333\"/>"
    );
    // Axis end labels and descriptions.
    let _ = writeln!(
        s,
        "<text x=\"{left}\" y=\"{}\" font-size=\"11\">{}</text><text x=\"{}\" y=\"{}\" font-size=\"11\" text-anchor=\"end\">{}</text>\
<text x=\"{}\" y=\"{}\" font-size=\"12\" text-anchor=\"middle\">{}</text>",
        top + h_side + 14.0,
        tick(&x[0]),
        left + w_side,
        top + h_side + 14.0,
        tick(&x[nx - 1]),
        left + w_side / 2.0,
        top + h_side + 34.0,
        esc(xdesc)
    );
    let _ = writeln!(
        s,
        "<text x=\"{}\" y=\"{}\" font-size=\"11\" text-anchor=\"end\">{}</text><text x=\"{}\" y=\"{}\" font-size=\"11\" text-anchor=\"end\">{}</text>\
<text transform=\"translate(16,{}) rotate(-90)\" font-size=\"12\" text-anchor=\"middle\">{}</text>",
        left - 4.0,
        top + h_side,
        tick(&y[0]),
        left - 4.0,
        top + 10.0,
        tick(&y[ny - 1]),
        top + h_side / 2.0,
        esc(ydesc)
    );
    diverging_bar(&mut s, bar_x, top, h_side);
    for t in [1.0, 0.0, -1.0] {
        let yb = top + (1.0 - t) / 2.0 * h_side;
        let _ = writeln!(
            s,
            "<text x=\"{}\" y=\"{yb}\" dy=\"0.35em\" font-size=\"11\">{}</text>",
            bar_x + 20.0,
            tick(&((10f64.powf(t * span) * 1000.0).round() / 1000.0))
        );
    }
    s += "</svg>\n";
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_quantile_matches_known_values() {
        for (p, z) in [
            (0.5, 0.0),
            (0.975, 1.959963984540054),
            (0.025, -1.959963984540054),
            (0.8413447460685429, 1.0),
            (0.001, -3.090232306167813),
            (0.999, 3.090232306167813),
        ] {
            assert!((normal_quantile(p) - z).abs() < 1e-8, "p = {p}: {} vs {z}", normal_quantile(p));
        }
    }

    #[test]
    fn decimation_keeps_ends_largest_and_cap() {
        let short = decimate(5, 100, &[]);
        assert_eq!((short.thinned(), short.step, short.indices), (false, 1, vec![0, 1, 2, 3, 4]));
        // Errors growing with the index except two spikes off the even grid.
        let mut e: Vec<f64> = (0..100_000).map(|i| i as f64 * 1e-9).collect();
        e[12_345] = 1.0;
        e[54_321] = f64::NAN;
        e[67_891] = 0.5;
        let d = decimate(e.len(), MAX_POSES, &[&e]);
        assert!(d.thinned() && d.indices.len() <= MAX_POSES, "{} drawn", d.indices.len());
        assert_eq!((d.indices[0], *d.indices.last().unwrap()), (0, 99_999));
        assert!(d.indices.windows(2).all(|w| w[0] < w[1]));
        assert!(d.indices.contains(&12_345) && d.indices.contains(&67_891));
        assert!(!d.indices.contains(&54_321), "NaN is not among the largest");
        // Every step-th element is there.
        assert!((0..e.len()).step_by(d.step).all(|i| d.indices.binary_search(&i).is_ok()));
        assert_eq!(d, decimate(e.len(), MAX_POSES, &[&e]), "deterministic");
    }

    #[test]
    fn colour_scale_ends() {
        assert_eq!(diverging(-1.0), (33, 102, 172));
        assert_eq!(diverging(0.0), (247, 247, 247));
        assert_eq!(diverging(1.0), (178, 24, 43));
        assert_eq!(diverging(f64::NAN), (190, 190, 190));
    }

    #[test]
    fn ticks_are_short() {
        assert_eq!(tick(&0.30000000004), "0.3");
        assert_eq!(tick(&-0.0), "0");
        assert_eq!(tick(&150.0), "150");
        assert_eq!(int_tick(&2.5), "");
        assert_eq!(int_tick(&3.0), "3");
    }

    #[test]
    fn log_heatmap_thins_and_colours_about_one() {
        let x: Vec<f64> = (0..250).map(|j| j as f64).collect();
        let y: Vec<f64> = (0..3).map(|i| i as f64).collect();
        let v: Vec<f64> = (0..750).map(|k| if k % 250 == 0 { 1.0 } else { 10.0 }).collect();
        let s = log_heatmap("mu <x>", "dl", "dth", &x, &y, &v, 1.0);
        assert_eq!(s.matches("<title>").count(), 3 * 50, "every fifth column of 250");
        assert!(s.contains("#f7f7f7") && s.contains("mu &lt;x&gt;"));
        let l = lines(
            "t",
            "x",
            "y",
            &[Line {
                label: "a",
                color: BLUE,
                points: &[(1.0, 1.0), (10.0, 2.0)],
            }],
            true,
        );
        assert!(l.contains("<svg") && l.contains(">\na\n</text>"), "the legend names the line");
    }

    #[test]
    fn heatmap_escapes_names() {
        let rho = DMatrix::from_row_slice(2, 2, &[1.0, 0.5, 0.5, 1.0]);
        let s = correlation_heatmap("t", &["a<b".into(), "c&d".into()], &[true, true], &rho);
        assert!(s.contains("a&lt;b") && s.contains("c&amp;d") && !s.contains("a<b"));
        assert_eq!(s.matches("<title>").count(), 4);
    }
}
