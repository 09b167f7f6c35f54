//! A block's own parameters: their names (exchange format "Closed-loop kinds") and start
//! values, fitted to the nominal model's predictions when the user gives no guess:
//! planes and lines by principal axes of the predicted tool points, points by their
//! centroid, pivots and ball-bar lengths by an algebraic sphere fit, fixtures by the mean
//! tool frame.

use nalgebra::{DMatrix, DVector, Matrix3, UnitQuaternion, Vector3};

use crate::io::data::{Measured, PoseRecord};
use crate::io::setup::Kind;
use crate::model::Chain;
use crate::params::Quantity;

/// Short names (after the prefix) and quantities of a kind's own parameters, with the prefix.
fn names(kind: Kind) -> (&'static str, &'static [(&'static str, Quantity)]) {
    use Quantity::*;
    const LINE: &[(&str, Quantity)] = &[
        ("px", Length),
        ("py", Length),
        ("pz", Length),
        ("ux", Ratio),
        ("uy", Ratio),
        ("uz", Ratio),
    ];
    match kind {
        Kind::Distance | Kind::Ballbar => ("pivot", &[("x", Length), ("y", Length), ("z", Length)]),
        Kind::Plane => ("plane", &[("nx", Ratio), ("ny", Ratio), ("nz", Ratio), ("offset", Length)]),
        Kind::Line | Kind::LineOrientation => ("line", LINE),
        Kind::Hinge => ("hinge", LINE),
        Kind::Point => ("point", &[("x", Length), ("y", Length), ("z", Length)]),
        Kind::Rigid => (
            "fixture",
            &[
                ("x", Length),
                ("y", Length),
                ("z", Length),
                ("roll", Angle),
                ("pitch", Angle),
                ("yaw", Angle),
            ],
        ),
        _ => ("", &[]),
    }
}

/// Full names and quantities of a kind's own parameters (`planes`: the plane ids).
pub fn parameter_names(kind: Kind, planes: &[usize]) -> Vec<(String, Quantity)> {
    let (prefix, list) = names(kind);
    let mut out: Vec<(String, Quantity)> = Vec::new();
    if kind == Kind::Plane {
        for id in planes {
            out.extend(list.iter().map(|(n, q)| (format!("plane{id}.{n}"), *q)));
        }
        return out;
    }
    out.extend(list.iter().map(|(n, q)| (format!("{prefix}.{n}"), *q)));
    match kind {
        Kind::Distance => out.push(("distance.offset".into(), Quantity::Length)),
        Kind::Ballbar => out.push(("ballbar.length".into(), Quantity::Length)),
        _ => {}
    }
    out
}

/// The quantity of `name` if it is a parameter of `kind` (for checking user guesses).
pub fn guess_quantity(kind: Kind, name: &str) -> Option<Quantity> {
    if kind == Kind::Plane {
        let rest = name.strip_prefix("plane")?;
        let (id, short) = rest.split_once('.')?;
        id.parse::<usize>().ok()?;
        return names(kind).1.iter().find(|(n, _)| *n == short).map(|(_, q)| *q);
    }
    parameter_names(kind, &[]).into_iter().find(|(n, _)| n == name).map(|(_, q)| q)
}

/// Plane ids in the data, sorted.
pub fn plane_ids(poses: &[PoseRecord]) -> Vec<usize> {
    let mut ids: Vec<usize> = poses
        .iter()
        .filter_map(|p| if let Measured::Plane(k) = p.measured { Some(k) } else { None })
        .collect();
    ids.sort_unstable();
    ids.dedup();
    ids
}

fn centroid(points: &[Vector3<f64>]) -> Vector3<f64> {
    points.iter().sum::<Vector3<f64>>() / points.len().max(1) as f64
}

/// Principal axes of points: (centroid, eigenvectors sorted by decreasing spread).
fn principal_axes(points: &[Vector3<f64>]) -> (Vector3<f64>, [Vector3<f64>; 3]) {
    let c = centroid(points);
    let mut s = Matrix3::zeros();
    for p in points {
        s += (p - c) * (p - c).transpose();
    }
    let eig = s.symmetric_eigen();
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let v = |i: usize| eig.eigenvectors.column(idx[i]).into_owned();
    (c, [v(0), v(1), v(2)])
}

/// Algebraic sphere fit |p|^2 = 2 c.p + k: centre and radius.
fn sphere_fit(points: &[Vector3<f64>]) -> Option<(Vector3<f64>, f64)> {
    let n = points.len();
    if n < 4 {
        return None;
    }
    let a = DMatrix::from_fn(n, 4, |i, j| if j < 3 { 2.0 * points[i][j] } else { 1.0 });
    let b = DVector::from_fn(n, |i, _| points[i].norm_squared());
    let x = a.svd(true, true).solve(&b, 1e-12).ok()?;
    let c = Vector3::new(x[0], x[1], x[2]);
    let r2 = x[3] + c.norm_squared();
    (r2 > 0.0 && r2.is_finite()).then(|| (c, r2.sqrt()))
}

/// Start values of a kind's own parameters (in [`parameter_names`] order), from the tool
/// frames the model `phi` predicts for `poses`.
pub fn start_values(kind: Kind, planes: &[usize], chain: &Chain, phi: &[f64], poses: &[PoseRecord]) -> Vec<f64> {
    let frames: Vec<_> = poses.iter().map(|p| chain.tool_frame(phi, &p.q, p.tool)).collect();
    let pts: Vec<Vector3<f64>> = frames.iter().map(|f| f.translation.vector).collect();
    let zs: Vector3<f64> = frames.iter().map(|f| f.rotation * Vector3::z()).sum();
    let mean_z = if zs.norm() > 0.0 { zs.normalize() } else { Vector3::z() };
    match kind {
        Kind::Plane => {
            let mut out = Vec::new();
            for id in planes {
                let own: Vec<Vector3<f64>> = poses
                    .iter()
                    .zip(&pts)
                    .filter(|(p, _)| p.measured == Measured::Plane(*id))
                    .map(|(_, x)| *x)
                    .collect();
                let (c, axes) = principal_axes(&own);
                let n = axes[2];
                out.extend([n.x, n.y, n.z, n.dot(&c)]);
            }
            out
        }
        Kind::Line | Kind::LineOrientation | Kind::Hinge => {
            let (c, axes) = principal_axes(&pts);
            let mut u = if kind == Kind::Line { axes[0] } else { mean_z };
            if u.dot(&mean_z) < 0.0 && kind != Kind::Line {
                u = -u;
            }
            vec![c.x, c.y, c.z, u.x, u.y, u.z]
        }
        Kind::Point => {
            let c = centroid(&pts);
            vec![c.x, c.y, c.z]
        }
        Kind::Distance | Kind::Ballbar => {
            let (c, r) = sphere_fit(&pts).unwrap_or((centroid(&pts) + Vector3::new(0.0, 0.0, 0.3), 0.3));
            let last = if kind == Kind::Ballbar {
                r
            } else {
                let d: f64 = poses
                    .iter()
                    .zip(&pts)
                    .map(|(p, x)| (x - c).norm() - if let Measured::Distance(d) = p.measured { d } else { 0.0 })
                    .sum();
                d / poses.len().max(1) as f64
            };
            vec![c.x, c.y, c.z, last]
        }
        Kind::Rigid => {
            let c = centroid(&pts);
            let r = frames.first().map(|f| f.rotation).unwrap_or_else(UnitQuaternion::identity);
            let (roll, pitch, yaw) = r.euler_angles();
            vec![c.x, c.y, c.z, roll, pitch, yaw]
        }
        _ => vec![],
    }
}
