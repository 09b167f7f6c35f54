//! Rigid point-set registration (Kabsch / Umeyama without scale): the rotation R and
//! translation t minimising sum_i |R a_i + t - b_i|^2, from the SVD of the cross-covariance
//! H = sum (a_i - a_bar)(b_i - b_bar)^T: R = V diag(1, 1, det(V U^T)) U^T, t = b_bar - R a_bar.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Why a registration is impossible.
#[derive(Debug, Clone, PartialEq)]
pub enum RegistrationError {
    /// Fewer than three points.
    TooFewPoints(usize),
    /// The points are (nearly) collinear, so a rotation about their line is free.
    Collinear,
}

/// Registers points `a` (model frame) onto `b` (measurement frame): b ≈ T a.
pub fn register(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> Result<Isometry3<f64>, RegistrationError> {
    let n = a.len().min(b.len());
    if n < 3 {
        return Err(RegistrationError::TooFewPoints(n));
    }
    let ca = a.iter().sum::<Vector3<f64>>() / n as f64;
    let cb = b.iter().sum::<Vector3<f64>>() / n as f64;
    let mut h = Matrix3::zeros();
    let mut spread = Matrix3::zeros();
    for (p, q) in a.iter().zip(b) {
        h += (p - ca) * (q - cb).transpose();
        spread += (p - ca) * (p - ca).transpose();
    }
    // The second singular value of the model points' scatter tells collinearity.
    let sv = spread.svd(false, false).singular_values;
    let mut s: Vec<f64> = sv.iter().cloned().collect();
    s.sort_by(|x, y| y.total_cmp(x));
    if s[0] <= 0.0 || s[1] <= 1e-12 * s[0] {
        return Err(RegistrationError::Collinear);
    }
    let svd = h.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return Err(RegistrationError::Collinear);
    };
    let v = vt.transpose();
    let dsign = (v * u.transpose()).determinant().signum();
    let r = v * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, dsign)) * u.transpose();
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let t = cb - rot * ca;
    Ok(Isometry3::from_parts(Translation3::from(t), rot))
}

/// The rotation the points `a` determine least: the smallest eigenvalue λ (m²) of their
/// inertia tensor about the centroid, M = sum (|r_i|² I - r_i r_i^T), r_i = a_i - a_bar,
/// and its axis. A small rotation δ about unit axis u moves the points by
/// sum |δ u x r_i|² = δ² u^T M u, so with residuals of s per coordinate the registered
/// rotation about that axis is uncertain by about s / sqrt(λ); collinear points have λ = 0
/// about their line. Also returns the largest eigenvalue (the best-determined rotation).
pub fn weakest_rotation(a: &[Vector3<f64>]) -> (f64, Vector3<f64>, f64) {
    let n = a.len().max(1) as f64;
    let c = a.iter().sum::<Vector3<f64>>() / n;
    let mut m = Matrix3::zeros();
    for p in a {
        let r = p - c;
        m += Matrix3::identity() * r.norm_squared() - r * r.transpose();
    }
    let eig = m.symmetric_eigen();
    let (i, l) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .fold((0, f64::INFINITY), |acc, (i, &l)| if l < acc.1 { (i, l) } else { acc });
    let top = eig.eigenvalues.iter().cloned().fold(0.0, f64::max);
    (l.max(0.0), eig.eigenvectors.column(i).into_owned(), top)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_known_rigid_transform() {
        let truth = Isometry3::new(Vector3::new(1.0, -2.0, 0.5), Vector3::new(0.3, 2.0, -0.7));
        let a: Vec<Vector3<f64>> = (0..10)
            .map(|i| Vector3::new((i as f64).sin(), (i as f64 * 0.7).cos(), i as f64 * 0.1))
            .collect();
        let b: Vec<Vector3<f64>> = a.iter().map(|p| truth * nalgebra::Point3::from(*p)).map(|p| p.coords).collect();
        let t = register(&a, &b).unwrap();
        assert!((t.to_homogeneous() - truth.to_homogeneous()).norm() < 1e-12);
    }

    #[test]
    fn collinear_points_are_refused() {
        let a: Vec<Vector3<f64>> = (0..5).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect();
        assert_eq!(register(&a, &a), Err(RegistrationError::Collinear));
        assert_eq!(register(&a[..2], &a[..2]), Err(RegistrationError::TooFewPoints(2)));
    }

    /// Points on a line leave the rotation about it free; a circle determines every
    /// rotation, least the one about its own axis (inertia n r² / 2 about a diameter).
    #[test]
    fn the_weakest_rotation_is_about_a_line_of_points() {
        let line: Vec<Vector3<f64>> = (0..5).map(|i| Vector3::new(1.0, 2.0, 3.0) * i as f64).collect();
        let (l, u, top) = weakest_rotation(&line);
        assert!(
            l < 1e-12
                && (top - 140.0).abs() < 1e-9
                && (u.normalize().dot(&Vector3::new(1.0, 2.0, 3.0).normalize()).abs() - 1.0).abs() < 1e-9
        );
        let circle: Vec<Vector3<f64>> = (0..8)
            .map(|i| Vector3::new((i as f64 * 0.785).cos(), (i as f64 * 0.785).sin(), 0.0))
            .collect();
        let (l, u, _) = weakest_rotation(&circle);
        assert!((l - 4.0).abs() < 1e-2 && u.z.abs() < 1e-6, "{l} {u}");
    }
}
