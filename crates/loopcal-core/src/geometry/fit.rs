//! Fits of point sets: centroid, principal axes (total least squares planes and lines) and
//! an algebraic sphere.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

/// Mean of points (the origin for none).
pub fn centroid(points: &[Vector3<f64>]) -> Vector3<f64> {
    points.iter().sum::<Vector3<f64>>() / points.len().max(1) as f64
}

/// Median of values (0 for none): the middle order statistic, or the mean of the two.
pub fn median(mut v: Vec<f64>) -> f64 {
    let n = v.len();
    if n == 0 {
        return 0.0;
    }
    let (below, mid, _) = v.select_nth_unstable_by(n / 2, f64::total_cmp);
    let mid = *mid;
    if n % 2 == 1 {
        mid
    } else {
        0.5 * (below.iter().cloned().max_by(f64::total_cmp).unwrap_or(mid) + mid)
    }
}

/// Principal axes of points: (centroid, eigenvectors of the scatter matrix sorted by
/// decreasing spread). The first is the total-least-squares line direction, the last the
/// total-least-squares plane normal.
pub fn principal_axes(points: &[Vector3<f64>]) -> (Vector3<f64>, [Vector3<f64>; 3]) {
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

/// Algebraic sphere fit |p|^2 = 2 c.p + k: centre and radius (`None` for fewer than four
/// points or a degenerate set).
pub fn sphere_fit(points: &[Vector3<f64>]) -> Option<(Vector3<f64>, f64)> {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sphere_and_plane_of_exact_points() {
        let c = Vector3::new(0.3, -0.2, 0.5);
        let pts: Vec<Vector3<f64>> = (0..12)
            .map(|i| {
                let (a, b) = (i as f64 * 0.7, i as f64 * 0.31 - 1.0);
                c + Vector3::new(a.cos() * b.cos(), a.sin() * b.cos(), b.sin()) * 0.4
            })
            .collect();
        let (cf, r) = sphere_fit(&pts).unwrap();
        assert!((cf - c).norm() < 1e-12 && (r - 0.4).abs() < 1e-12);
        let flat: Vec<Vector3<f64>> = (0..10).map(|i| Vector3::new(i as f64, (i * i) as f64 * 0.1, 2.0)).collect();
        let (_, axes) = principal_axes(&flat);
        assert!((axes[2].z.abs() - 1.0).abs() < 1e-12);
    }
}
