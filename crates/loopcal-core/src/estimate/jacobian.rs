//! `jacobian`: the Jacobian measurement method (seed 003, section 2; exchange format
//! "Jacobian measurement"). At each configuration (rows sharing `config`) the arm's
//! Jacobian at the sensor origin, in the sensor frame, is measured from joint torques and
//! endpoint wrenches, or joint rates and endpoint twists ([`super::jacobian_measure`]); its
//! columns are the joints' screw axes, which give the DH/MDH parameters
//! ([`crate::model::axes`]). The sensor frame at the first configuration is the measurement
//! frame: the base is derived in it and the tool point is the sensor origin, both at the
//! first configuration's readings q1.
//!
//! Further configurations: the sensor frame at configuration c is the endpoint moved by
//! g_c = exp(ξ_1 Δ_1) ⋯ exp(ξ_n Δ_n) (twists at q1, Δ = q_c - q1), so an axis j measured
//! there in its sensor frame is, at q1, exp(ξ_j Δ_j) ⋯ exp(ξ_n Δ_n) applied to it; the
//! configurations' axes are combined with information weights.
//!
//! Uncertainty: every noisy input value's effect on J ([`Measured::inputs`]) carried to the
//! parameters through the chain J -> lines at q1 -> parameters (each link by central
//! differences: the axes' combination with its weights held, then the axes-to-parameters
//! assembly), so the covariance holds the columns' correlations and, with several
//! configurations, their combination.

use nalgebra::{DMatrix, DVector, Isometry3, Matrix4, Matrix6, Vector3, Vector4, Vector6};

use super::cpa::{combine, motion_about, propagated, Line};
use super::jacobian_measure::{axis_of_column, from_twists, from_wrenches, Measured};
use super::sweeps::drift_limit;
use super::{AxisEstimate, DeriveInput, Derived, Estimator, Input, JacobianEstimate, Report};
use crate::error::{Error, Location, Result, Source};
use crate::geometry::rotation::perpendicular_pair;
use crate::loops::statics::{CONFIG, PER_JOINT, SIX};
use crate::model::axes::{JointAxis, DIFFERENCE_STEP};
use crate::model::rebuild::Rebuildable;
use crate::model::JointType;
use crate::params::Quantity;

/// The `jacobian` estimator.
#[derive(Debug)]
pub struct JacobianMeasurement;

impl Estimator for JacobianMeasurement {
    fn name(&self) -> &'static str {
        "jacobian"
    }
    /// Not called by the pipeline (the derived values are the answer): the start values.
    fn estimate(&self, input: &Input) -> Report {
        Report::at_start(input.problem)
    }
    fn derive(&self, input: &DeriveInput) -> Result<Option<Derived>> {
        derive(input).map(Some)
    }
    fn refines(&self) -> bool {
        false
    }
}

/// One configuration's rows.
struct Config {
    label: i64,
    q: Vec<f64>,
    first_line: usize,
    measured: Measured,
}

/// A noise key of the setup.
fn sigma(input: &DeriveInput, key: &str) -> Result<f64> {
    input
        .instrument_sigmas
        .iter()
        .find(|(k, _)| k == key)
        .map(|(_, v)| *v)
        .ok_or_else(|| Error::input(Location::of(Source::Setup).field(format!("measurement.{key}")), "missing"))
}

/// The configurations of the data, each measured.
fn configurations(input: &DeriveInput, types: &[JointType]) -> Result<Vec<Config>> {
    let data = Location::of(Source::Calibration);
    let kind = input.loops.blocks[0].kind.name();
    let n = types.len();
    let mut order: Vec<i64> = Vec::new();
    let mut groups: std::collections::HashMap<i64, Vec<&crate::campaign::PoseRecord>> = std::collections::HashMap::new();
    for p in input.poses {
        let label = p.reading.values[CONFIG] as i64;
        if !groups.contains_key(&label) {
            order.push(label);
        }
        groups.entry(label).or_default().push(p);
    }
    let mut out = Vec::with_capacity(order.len());
    for label in order {
        let rows = &groups[&label];
        let first = rows[0];
        for r in rows.iter().skip(1) {
            for k in 0..n {
                let limit = drift_limit(input.joint_sigma.get(k).copied().unwrap_or(0.0), rows.len());
                if (r.q[k] - first.q[k]).abs() > limit {
                    return Err(Error::input(
                        data.clone().line(r.line()).field(format!("q{}", k + 1)),
                        format!(
                            "configuration {label}: joint {} reads {} here but {} on line {} (rows of one configuration must share the joint readings, within {limit:.1e})",
                            k + 1,
                            r.q[k],
                            first.q[k],
                            first.line
                        ),
                    ));
                }
            }
        }
        let q: Vec<f64> = (0..n)
            .map(|k| rows.iter().map(|r| r.q[k]).sum::<f64>() / rows.len() as f64)
            .collect();
        let pairs: Vec<(DVector<f64>, Vector6<f64>)> = rows
            .iter()
            .map(|r| {
                let v = &r.reading.values;
                (DVector::from_fn(n, |k, _| v[PER_JOINT + k]), Vector6::from_fn(|i, _| v[SIX + i]))
            })
            .collect();
        let measured = if kind == "wrench" {
            let (f, m) = (sigma(input, "sigma_force")?, sigma(input, "sigma_moment")?);
            from_wrenches(&pairs, sigma(input, "sigma_torque")?, &Vector6::new(f, f, f, m, m, m))
        } else {
            let (rev, pri) = (sigma(input, "sigma_rate")?, sigma(input, "sigma_rate_prismatic")?);
            let sq: Vec<f64> = types.iter().map(|t| if *t == JointType::Revolute { rev } else { pri }).collect();
            let (v, w) = (sigma(input, "sigma_velocity")?, sigma(input, "sigma_angular_velocity")?);
            // Rows are (rates, twist): the rates are the regressors.
            from_twists(&pairs, &sq, &Vector6::new(v, v, v, w, w, w))
        }
        .map_err(|e| {
            Error::input(
                data.clone().line(first.line()).field("config"),
                format!("configuration {label}: {e}"),
            )
        })?;
        out.push(Config {
            label,
            q,
            first_line: first.line(),
            measured,
        });
    }
    Ok(out)
}

/// Covariances of each joint's line per configuration (before the move to q1), the
/// combination's information weights.
type LineWeights = Vec<Vec<Matrix4<f64>>>;

/// The axes at q1 from every configuration's Jacobian (module documentation), and the
/// covariance of each (joint, configuration) line before its move to q1.
fn axes_at_first(js: &[DMatrix<f64>], configs: &[Config], types: &[JointType]) -> Result<(Vec<Line>, LineWeights)> {
    let first = first_axes(js, configs, types)?;
    let mut lines = Vec::with_capacity(types.len());
    let mut covariances = Vec::with_capacity(types.len());
    for k in 0..types.len() {
        let carried = carried_lines(k, js, configs, types, &first, None)?;
        let used = carried.iter().map(|(_, w, _)| *w).collect();
        let line = combine(&carried.into_iter().map(|(l, _, _)| l).collect::<Vec<_>>());
        lines.push(line);
        covariances.push(used);
    }
    Ok((lines, covariances))
}

/// The axis in column `k` of `j`, measured at `config`.
fn column_axis(j: &DMatrix<f64>, k: usize, config: &Config, types: &[JointType]) -> Result<JointAxis> {
    axis_of_column(&Vector6::from_column_slice(j.column(k).as_slice()), types[k]).ok_or_else(|| {
        Error::input(
            Location::of(Source::Calibration).line(config.first_line).field("config"),
            format!(
                "configuration {}: joint {}'s column of the measured Jacobian is zero",
                config.label,
                k + 1
            ),
        )
    })
}

/// The axes of the first configuration (the twists that move the others to q1).
fn first_axes(js: &[DMatrix<f64>], configs: &[Config], types: &[JointType]) -> Result<Vec<JointAxis>> {
    (0..types.len()).map(|k| column_axis(&js[0], k, &configs[0], types)).collect()
}

/// A joint's line carried to q1, its weight (covariance before the move) and the motion.
type Carried = (Line, Matrix4<f64>, Isometry3<f64>);

/// Joint `k`'s axis in each configuration carried to q1 (module documentation; combined,
/// its line at q1), with the covariance used as its weight and the motion that carried it.
/// `weights` gives those covariances instead of computing them (held at the centre's
/// values for the differences).
fn carried_lines(
    k: usize,
    js: &[DMatrix<f64>],
    configs: &[Config],
    types: &[JointType],
    first: &[JointAxis],
    weights: Option<&[Matrix4<f64>]>,
) -> Result<Vec<Carried>> {
    let q1 = &configs[0].q;
    let mut out = Vec::with_capacity(configs.len());
    for (c, (config, j)) in configs.iter().zip(js).enumerate() {
        let axis = column_axis(j, k, config, types)?;
        let covariance = match weights {
            Some(w) => w[c],
            None => line_covariance(
                &Vector6::from_column_slice(j.column(k).as_slice()),
                &config.measured.column_covariance[k],
                types[k],
            ),
        };
        // exp(ξ_k Δ_k) ⋯ exp(ξ_n Δ_n) with the twists at q1.
        let t = (k..types.len()).fold(Isometry3::identity(), |t, i| t * motion_about(&first[i], config.q[i] - q1[i]));
        out.push((Line { axis, covariance }.moved(&t), covariance, t));
    }
    Ok(out)
}

/// Line coordinates of `a` about `centre` (as [`Line::perturbed`] takes them, to first
/// order): the direction's tilt along `centre`'s perpendicular pair, and where `a` crosses
/// the plane through `centre`'s point perpendicular to it.
fn line_coords(centre: &JointAxis, a: &JointAxis) -> Vector4<f64> {
    let [e1, e2] = perpendicular_pair(&centre.direction);
    let d = if a.direction.dot(&centre.direction) < 0.0 {
        -a.direction
    } else {
        a.direction
    };
    let along = (centre.point - a.point).dot(&centre.direction) / d.dot(&centre.direction);
    let x = a.point + d * along - centre.point;
    Vector4::new(d.dot(&e1), d.dot(&e2), x.dot(&e1), x.dot(&e2))
}

/// Covariance of the line coordinates of a column's axis (as [`Line`]) from the column's
/// covariance, by central differences.
fn line_covariance(column: &Vector6<f64>, cov: &Matrix6<f64>, joint_type: JointType) -> Matrix4<f64> {
    let Some(centre) = axis_of_column(column, joint_type) else {
        return Matrix4::from_diagonal_element(f64::INFINITY);
    };
    let h = 1e-7;
    let mut g = nalgebra::Matrix4x6::zeros();
    for i in 0..6 {
        let step = h * column.norm().max(1e-3);
        let (mut a, mut b) = (*column, *column);
        a[i] += step;
        b[i] -= step;
        let (Some(pa), Some(pb)) = (axis_of_column(&a, joint_type), axis_of_column(&b, joint_type)) else {
            continue;
        };
        g.set_column(i, &((line_coords(&centre, &pa) - line_coords(&centre, &pb)) / (2.0 * step)));
    }
    g * cov * g.transpose()
}

/// The values of the arm with `axes` at q1 and its tool point at the sensor origin, and
/// the notes; `verify` checks that it reproduces them (the centre; not its differences).
fn arm_at(axes: &[JointAxis], configs: &[Config], nominal: Rebuildable, verify: bool) -> Result<(Vec<f64>, Vec<String>)> {
    nominal
        .rebuild(axes, &configs[0].q, &[Vector3::zeros()], verify)
        .map_err(|e| Error::unsolvable(Location::of(Source::Calibration), format!("the measured axes give no arm: {e}")))
}

/// The Jacobian measurement method on `input` (module documentation).
pub fn derive(input: &DeriveInput) -> Result<Derived> {
    let setup = Location::of(Source::Setup);
    let Some(nominal) = Rebuildable::of(input.robot) else {
        return Err(Error::input(
            setup.field("method.estimator"),
            Rebuildable::refusal(input.robot, "the Jacobian measurement method"),
        ));
    };
    let kind = input.loops.blocks[0].kind.name();
    if kind != "wrench" && kind != "twist" {
        return Err(Error::input(
            setup.field("measurement.kind"),
            "the Jacobian measurement method needs `wrench` or `twist` data",
        ));
    }
    if nominal.tools() != 1 {
        return Err(Error::input(
            setup.field("measurement.markers"),
            "the Jacobian measurement method has one endpoint (the sensor origin): give one tool",
        ));
    }
    let types: Vec<JointType> = nominal.joint_types();
    let poses: Vec<crate::campaign::PoseRecord> = input.poses.iter().filter(|p| p.block == 0).cloned().collect();
    let input = &DeriveInput { poses: &poses, ..*input };
    let configs = configurations(input, &types)?;
    let js: Vec<DMatrix<f64>> = configs.iter().map(|c| c.measured.j.clone()).collect();
    let (lines, weights) = axes_at_first(&js, &configs, &types)?;
    let (centre, mut notes) = arm_at(&lines.iter().map(|l| l.axis).collect::<Vec<_>>(), &configs, nominal, true)?;
    let (_, arm_layout) = nominal.chain();
    let axes: Vec<JointAxis> = lines.iter().map(|l| l.axis).collect();
    let n = types.len();
    // First-order propagation by the chain J -> lines at q1 -> parameters, each link by
    // central differences.
    let h = DIFFERENCE_STEP;
    let wrap = |k: usize, d: f64| {
        if arm_layout.params[k].quantity == Quantity::Angle {
            (d + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
        } else {
            d
        }
    };
    // d parameters / d line coordinates (4 per joint).
    let mut by_line = DMatrix::zeros(centre.len(), 4 * n);
    for j in 0..n {
        for i in 0..4 {
            let (mut plus, mut minus) = (axes.clone(), axes.clone());
            plus[j] = Line::perturbed(&axes[j], &(Vector4::ith(i, h)));
            minus[j] = Line::perturbed(&axes[j], &(Vector4::ith(i, -h)));
            let vp = arm_at(&plus, &configs, nominal, false)?.0;
            let vm = arm_at(&minus, &configs, nominal, false)?.0;
            for p in 0..centre.len() {
                by_line[(p, 4 * j + i)] = wrap(p, vp[p] - vm[p]) / (2.0 * h);
            }
        }
    }
    // d line coordinates / d entries of each configuration's J (column-major, 6 n). An
    // entry of column k moves joint k's line, and in the first configuration also the
    // twists that carry joints 1..k's axes to q1.
    let first = first_axes(&js, &configs, &types)?;
    let carried: Vec<Vec<Carried>> = (0..n)
        .map(|k| carried_lines(k, &js, &configs, &types, &first, Some(&weights[k])))
        .collect::<Result<_>>()?;
    let mut by_entry = Vec::with_capacity(configs.len());
    let mut moved = js.clone();
    for c in 0..configs.len() {
        let mut g = DMatrix::zeros(4 * n, 6 * n);
        for e in 0..6 * n {
            let (row, col) = (e % 6, e / 6);
            let step = h * js[c].column(col).norm().max(1e-3);
            let touched = if c == 0 { 0..col + 1 } else { col..col + 1 };
            let mut side = |by: f64| -> Result<Vec<Vector4<f64>>> {
                moved[c][(row, col)] = js[c][(row, col)] + by;
                let out = if c == 0 {
                    let mut first_moved = first.clone();
                    first_moved[col] = column_axis(&moved[0], col, &configs[0], &types)?;
                    touched
                        .clone()
                        .map(|k| {
                            let carried = carried_lines(k, &moved, &configs, &types, &first_moved, Some(&weights[k]))?;
                            let lines: Vec<Line> = carried.into_iter().map(|(l, _, _)| l).collect();
                            Ok(line_coords(&axes[k], &combine(&lines).axis))
                        })
                        .collect()
                } else {
                    // Only this configuration's axis of joint `col` moves; the motions stay.
                    let (_, weight, t) = &carried[col][c];
                    let axis = column_axis(&moved[c], col, &configs[c], &types)?;
                    let mut lines: Vec<Line> = carried[col].iter().map(|(l, _, _)| l.clone()).collect();
                    lines[c] = Line { axis, covariance: *weight }.moved(t);
                    Ok(vec![line_coords(&axes[col], &combine(&lines).axis)])
                };
                moved[c][(row, col)] = js[c][(row, col)];
                out
            };
            let (plus, minus) = (side(step)?, side(-step)?);
            for (k, (p, m)) in touched.clone().zip(plus.iter().zip(&minus)) {
                g.fixed_view_mut::<4, 1>(4 * k, e).copy_from(&((p - m) / (2.0 * step)));
            }
        }
        by_entry.push(&by_line * g);
    }
    // Each noisy input value moves J by dJ per unit: its effect on the parameters.
    let mut columns: Vec<(Vec<f64>, f64)> = Vec::new();
    for (c, config) in configs.iter().enumerate() {
        for (dj, sigma) in &config.measured.inputs {
            let col = &by_entry[c] * DVector::from_column_slice(dj.as_slice());
            columns.push((col.iter().cloned().collect(), sigma * sigma));
        }
    }
    let (values, params, covariance) = propagated(input.layout, &arm_layout, &centre, &columns);
    let axes = lines
        .iter()
        .enumerate()
        .map(|(k, l)| {
            let c = &l.covariance;
            AxisEstimate {
                joint: k + 1,
                direction: l.axis.direction.into(),
                point: l.axis.point.into(),
                radius: (l.axis.point - l.axis.direction * l.axis.direction.dot(&l.axis.point)).norm(),
                rms: 0.0,
                poses: configs.len(),
                std_direction: (c[(0, 0)] + c[(1, 1)]).max(0.0).sqrt(),
                std_point: (c[(2, 2)] + c[(3, 3)]).max(0.0).sqrt(),
            }
        })
        .collect();
    let jacobians = configs
        .iter()
        .map(|c| JacobianEstimate {
            config: c.label,
            matrix: (0..6).map(|i| c.measured.j.row(i).iter().cloned().collect()).collect(),
            std: (0..6)
                .map(|i| {
                    (0..types.len())
                        .map(|k| c.measured.column_covariance[k][(i, i)].max(0.0).sqrt())
                        .collect()
                })
                .collect(),
        })
        .collect();
    for c in &configs {
        let mut s = format!(
            "configuration {}: Jacobian from {} independent directions (condition {:.1}), residual RMS {:.3e}",
            c.label, c.measured.rank, c.measured.condition, c.measured.rms
        );
        if let Some(g) = &c.measured.gravity {
            s += &format!(
                "; gravity torques [{}]",
                g.iter().map(|v| format!("{v:.4}")).collect::<Vec<_>>().join(", ")
            );
        }
        if let Some(d) = &c.measured.dependent {
            let top = d.iter().cloned().fold(0.0, |a: f64, b| a.max(b.abs()));
            let can: Vec<String> = d
                .iter()
                .enumerate()
                .filter(|(_, v)| v.abs() > 0.05 * top)
                .map(|(k, _)| (k + 1).to_string())
                .collect();
            s += &format!(
                "; redundant arm: the torques' null direction involves joints {} (any of them can be the dependent torque, section 2.3)",
                can.join(", ")
            );
        }
        notes.push(s);
    }
    notes.push("the measurement frame is the sensor frame at the first configuration; the tool point is the sensor origin".into());
    Ok(Derived {
        values,
        params,
        covariance,
        axes,
        jacobians,
        notes,
    })
}
