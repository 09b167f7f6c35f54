//! Total least squares plane and line fits to 3-D points.
//!
//! Both minimise the sum of squared orthogonal distances. With the centroid c and the
//! centred points stacked as the rows of P - 1 c^T = U S V^T (singular value decomposition;
//! equivalently the eigenvectors of the scatter matrix, [`super::fit::principal_axes`]),
//! the plane passes through c with normal v_3 (smallest singular value) and the line passes
//! through c along v_1 (largest): Pearson (1901), "On lines and planes of closest fit to
//! systems of points in space", and Golub & Van Loan, Matrix Computations, section 6.3
//! (total least squares). The RMS orthogonal distance is s_3 / sqrt(n) for the plane and
//! sqrt(s_2^2 + s_3^2) / sqrt(n) for the line; it is computed here from the distances
//! themselves.

use nalgebra::Vector3;

use crate::error::{Error, Location, Result};
use crate::geometry::fit::principal_axes;

/// Relative spread below which points count as coincident (against their distance from
/// the origin) or as collinear (the second principal spread against the first).
const DEGENERATE: f64 = 1e-10;

/// A total least squares plane: the points p with `normal . p = offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaneFit {
    /// Unit normal, oriented so that `offset >= 0`.
    pub normal: Vector3<f64>,
    /// Distance of the plane from the origin along `normal`.
    pub offset: f64,
    /// The centroid of the points (a point of the plane).
    pub centroid: Vector3<f64>,
    /// RMS orthogonal distance of the points from the plane.
    pub rms: f64,
}

impl PlaneFit {
    /// Signed distance of `p` from the plane (positive on the side `normal` points to).
    pub fn distance(&self, p: &Vector3<f64>) -> f64 {
        self.normal.dot(p) - self.offset
    }
}

/// A total least squares line: the points `point + t direction`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineFit {
    /// The centroid of the points (a point of the line).
    pub point: Vector3<f64>,
    /// Unit direction, oriented so that its largest component (in magnitude) is positive.
    pub direction: Vector3<f64>,
    /// RMS orthogonal distance of the points from the line.
    pub rms: f64,
}

impl LineFit {
    /// Orthogonal distance of `p` from the line.
    pub fn distance(&self, p: &Vector3<f64>) -> f64 {
        let d = p - self.point;
        (d - self.direction * self.direction.dot(&d)).norm()
    }
}

fn unsolvable(message: String) -> Error {
    Error::unsolvable(Location::default(), message)
}

/// Root sum of squares of the centred points' components along each axis (the singular
/// values of the centred point matrix), and the size of the set (the largest |p|).
fn spreads(points: &[Vector3<f64>], c: &Vector3<f64>, axes: &[Vector3<f64>; 3]) -> ([f64; 3], f64) {
    let mut s = [0.0; 3];
    let mut size = 0.0f64;
    for p in points {
        let d = p - c;
        for (k, a) in axes.iter().enumerate() {
            s[k] += a.dot(&d).powi(2);
        }
        size = size.max(p.norm());
    }
    (s.map(f64::sqrt), size)
}

fn check_finite(points: &[Vector3<f64>], what: &str) -> Result<()> {
    match points.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        Some(i) => Err(unsolvable(format!("{what} fit: point {i} is not finite"))),
        None => Ok(()),
    }
}

/// The total least squares plane of `points` (sum of squared orthogonal distances minimal).
///
/// Errors (`Error::Unsolvable`) for fewer than 3 points, non-finite points, coincident
/// points, or collinear points (second principal spread below 1e-10 of the first), for
/// which the plane is not unique.
pub fn fit_plane(points: &[Vector3<f64>]) -> Result<PlaneFit> {
    if points.len() < 3 {
        return Err(unsolvable(format!("plane fit needs at least 3 points, got {}", points.len())));
    }
    check_finite(points, "plane")?;
    let (c, axes) = principal_axes(points);
    let (s, size) = spreads(points, &c, &axes);
    if s[0] <= DEGENERATE * size || s[0] == 0.0 {
        return Err(unsolvable("plane fit: the points coincide".to_string()));
    }
    if s[1] <= DEGENERATE * s[0] {
        return Err(unsolvable(
            "plane fit: the points are collinear, the plane is not unique".to_string(),
        ));
    }
    let mut normal = axes[2].normalize();
    let mut offset = normal.dot(&c);
    if offset < 0.0 {
        normal = -normal;
        offset = -offset;
    }
    let fit = PlaneFit {
        normal,
        offset,
        centroid: c,
        rms: 0.0,
    };
    let ss: f64 = points.iter().map(|p| fit.distance(p).powi(2)).sum();
    Ok(PlaneFit {
        rms: (ss / points.len() as f64).sqrt(),
        ..fit
    })
}

/// The total least squares line of `points` (sum of squared orthogonal distances minimal).
///
/// Errors (`Error::Unsolvable`) for fewer than 2 points, non-finite points, or coincident
/// points, for which the direction is undefined.
pub fn fit_line(points: &[Vector3<f64>]) -> Result<LineFit> {
    if points.len() < 2 {
        return Err(unsolvable(format!("line fit needs at least 2 points, got {}", points.len())));
    }
    check_finite(points, "line")?;
    let (c, axes) = principal_axes(points);
    let (s, size) = spreads(points, &c, &axes);
    if s[0] <= DEGENERATE * size || s[0] == 0.0 {
        return Err(unsolvable("line fit: the points coincide".to_string()));
    }
    let mut direction = axes[0].normalize();
    let k = direction.iamax();
    if direction[k] < 0.0 {
        direction = -direction;
    }
    let fit = LineFit {
        point: c,
        direction,
        rms: 0.0,
    };
    let ss: f64 = points.iter().map(|p| fit.distance(p).powi(2)).sum();
    Ok(LineFit {
        rms: (ss / points.len() as f64).sqrt(),
        ..fit
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, Unit};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal, Uniform};

    /// An orthonormal frame (u, v, n) with n the given unit vector.
    fn frame(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        let t = if n.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
        let u = n.cross(&t).normalize();
        (u, n.cross(&u))
    }

    #[test]
    fn exact_plane_is_recovered() {
        let n = Vector3::new(0.3, -0.5, 0.81).normalize();
        let d = 0.72;
        let (u, v) = frame(&n);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let uni = Uniform::new(-1.5, 1.5).unwrap();
        let pts: Vec<_> = (0..40)
            .map(|_| n * d + u * uni.sample(&mut rng) + v * uni.sample(&mut rng))
            .collect();
        let fit = fit_plane(&pts).unwrap();
        assert!((fit.normal - n).norm() < 1e-12, "{}", (fit.normal - n).norm());
        assert!((fit.offset - d).abs() < 1e-12);
        assert!(fit.rms < 1e-12);
        // the same plane with the normal pointing at the origin comes back oriented
        let flipped: Vec<_> = pts.iter().map(|p| -p).collect();
        let f2 = fit_plane(&flipped).unwrap();
        assert!((f2.normal + n).norm() < 1e-12 && (f2.offset - d).abs() < 1e-12);
    }

    #[test]
    fn exact_line_is_recovered() {
        let dir = Vector3::new(-0.2, 0.9, 0.4).normalize();
        let p0 = Vector3::new(1.0, -2.0, 0.5);
        let pts: Vec<_> = (0..9).map(|i| p0 + dir * (i as f64 * 0.37 - 1.1)).collect();
        let fit = fit_line(&pts).unwrap();
        assert!((fit.direction - dir).norm() < 1e-12);
        assert!(fit.distance(&p0) < 1e-12);
        assert!(fit.rms < 1e-12);
        // two points suffice
        let two = fit_line(&pts[..2]).unwrap();
        assert!((two.direction - dir).norm() < 1e-12);
    }

    /// A known plane offset plus off-plane noise: the plane's RMS distance is the
    /// perpendicular spread, and the line's includes the in-plane spread across the line.
    #[test]
    fn rms_distance_is_the_orthogonal_spread() {
        let pts = [
            Vector3::new(0.0, 0.0, 0.1),
            Vector3::new(1.0, 0.0, -0.1),
            Vector3::new(0.0, 1.0, -0.1),
            Vector3::new(1.0, 1.0, 0.1),
        ];
        let fit = fit_plane(&pts).unwrap();
        assert!((fit.normal - Vector3::z()).norm() < 1e-12);
        assert!((fit.rms - 0.1).abs() < 1e-12);
        assert!(fit.offset.abs() < 1e-12);
    }

    /// Expected angle error of the normal: with in-plane spreads s_u, s_v (RMS about the
    /// centroid) and orthogonal noise sigma over n points, the normal tilts about each
    /// in-plane axis with variance sigma^2 / (n s^2), so E|dn|^2 = sigma^2/n (1/s_u^2 + 1/s_v^2).
    #[test]
    fn noisy_normal_error_scales_as_predicted() {
        let n = Vector3::new(0.1, 0.2, 0.97).normalize();
        let (u, v) = frame(&n);
        let npts = 50;
        let (su, sv) = (1.0, 0.5);
        for &sigma in &[1e-4, 1e-3] {
            let mut rng = ChaCha8Rng::seed_from_u64(20260 + (sigma * 1e4) as u64);
            let gauss = Normal::new(0.0, 1.0).unwrap();
            let trials = 400;
            let mut sum = 0.0;
            let mut predicted = 0.0;
            for _ in 0..trials {
                let raw: Vec<(f64, f64)> = (0..npts)
                    .map(|_| (su * gauss.sample(&mut rng), sv * gauss.sample(&mut rng)))
                    .collect();
                let ma = raw.iter().map(|r| r.0).sum::<f64>() / npts as f64;
                let mb = raw.iter().map(|r| r.1).sum::<f64>() / npts as f64;
                let s2u = raw.iter().map(|r| (r.0 - ma).powi(2)).sum::<f64>() / npts as f64;
                let s2v = raw.iter().map(|r| (r.1 - mb).powi(2)).sum::<f64>() / npts as f64;
                let pts: Vec<_> = raw
                    .iter()
                    .map(|&(a, b)| n * 0.3 + u * a + v * b + n * sigma * gauss.sample(&mut rng))
                    .collect();
                let fit = fit_plane(&pts).unwrap();
                sum += (fit.normal - n).norm_squared();
                predicted += sigma * sigma / npts as f64 * (1.0 / s2u + 1.0 / s2v);
            }
            let ratio = (sum / predicted).sqrt();
            assert!((ratio - 1.0).abs() < 0.1, "sigma {sigma}: RMS error / predicted = {ratio}");
        }
    }

    #[test]
    fn fits_are_invariant_under_rigid_motion() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let g = Normal::new(0.0, 1.0).unwrap();
        let pts: Vec<_> = (0..30)
            .map(|_| Vector3::new(g.sample(&mut rng), 0.5 * g.sample(&mut rng), 0.05 * g.sample(&mut rng)))
            .collect();
        let rot = Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::new(0.3, -1.0, 0.4)), 1.1);
        let t = Vector3::new(0.4, -2.0, 3.0);
        let moved: Vec<_> = pts.iter().map(|p| rot * p + t).collect();
        let (a, b) = (fit_plane(&pts).unwrap(), fit_plane(&moved).unwrap());
        let n = rot * a.normal;
        assert!((n - b.normal).norm().min((n + b.normal).norm()) < 1e-12);
        assert!((b.distance(&(rot * a.centroid + t))).abs() < 1e-12);
        assert!((a.rms - b.rms).abs() < 1e-12 * a.rms.max(1.0));
        let (la, lb) = (fit_line(&pts).unwrap(), fit_line(&moved).unwrap());
        let d = rot * la.direction;
        assert!((d - lb.direction).norm().min((d + lb.direction).norm()) < 1e-12);
        assert!(lb.distance(&(rot * la.point + t)) < 1e-12);
        assert!((la.rms - lb.rms).abs() < 1e-12);
    }

    #[test]
    fn degenerate_sets_are_refused() {
        let p = Vector3::new(1.0, 2.0, 3.0);
        let msg = |r: Result<PlaneFit>| r.unwrap_err().to_string();
        assert!(msg(fit_plane(&[p, p * 2.0])).contains("at least 3"));
        assert!(msg(fit_plane(&[p, p, p, p])).contains("coincide"));
        assert!(msg(fit_plane(&[p, p * 2.0, p * -1.5, p * 0.25])).contains("collinear"));
        assert!(msg(fit_plane(&[p, Vector3::new(f64::NAN, 0.0, 0.0), p * 2.0])).contains("not finite"));
        assert!(fit_line(&[p]).unwrap_err().to_string().contains("at least 2"));
        assert!(fit_line(&[p, p, p]).unwrap_err().to_string().contains("coincide"));
        assert!(fit_line(&[Vector3::zeros(); 2]).unwrap_err().to_string().contains("coincide"));
    }
}
