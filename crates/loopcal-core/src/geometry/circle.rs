//! Joint axes from the paths of a marker: circle point analysis (CPA; Hollerbach et al.
//! 1993, Mooring, Roth & Driels, "Fundamentals of manipulator calibration", 1991).
//!
//! One joint is moved alone while a marker on the moving link is measured. For a revolute
//! joint the marker traces an arc of a circle whose plane is perpendicular to the joint's
//! axis and whose centre lies on it; [`fit_circle`] fits a total-least-squares (TLS) plane,
//! then a circle (an algebraic start, refined geometrically in 3-D), and returns the axis as
//! a line: the unit normal of the circle's plane and the circle's centre. For a prismatic
//! joint the marker moves along a line parallel to the joint's axis; [`fit_line`] fits that
//! line. Both report 1-sigma uncertainties of the axis ([`AxisFit`]). All lengths are in
//! metres, all angles in radians.

use std::f64::consts::PI;

use nalgebra::{DMatrix, DVector, Matrix3, Matrix4, Vector2, Vector3};

use crate::geometry::fit::{centroid, principal_axes};
use crate::geometry::rotation::perpendicular_pair;
use crate::lm::{levenberg_marquardt, LeastSquares, LmOptions};

/// Smallest arc (rad, 10 degrees) that [`fit_circle`] accepts: over shorter arcs the
/// centre and radius are so poorly determined (their standard deviations grow like
/// sigma / arc^2) that the fit is better not trusted; move the joint farther instead.
pub const MIN_ARC: f64 = 10.0 * PI / 180.0;

/// With a given sigma, [`fit_circle`] rejects points whose RMS distance from their TLS plane
/// (the `planarity`) exceeds `PLANARITY_FACTOR * sigma` (error [`CircleError::NotPlanar`]).
/// For points with isotropic noise sigma on a plane the planarity is about
/// sigma sqrt((N - 3) / N) < sigma, so a factor 5 is only exceeded by a systematic
/// out-of-plane motion (another joint moving, a loose marker, a wrong sigma).
pub const PLANARITY_FACTOR: f64 = 5.0;

/// Points whose second principal spread (RMS extent along the second principal axis) is at
/// most this fraction of the first are collinear for [`fit_circle`].
pub const COLLINEAR_RATIO: f64 = 1e-9;

/// Points whose RMS spread is at most this fraction of their centroid's distance from the
/// origin (or zero) coincide for [`fit_line`].
const COINCIDENT_RATIO: f64 = 1e-12;

/// A joint axis fitted to the positions of a marker: a line (unit direction and a point)
/// with its fit statistics and 1-sigma uncertainties.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisFit {
    /// Unit direction of the axis. For a circle the normal of its plane, oriented so that
    /// the points, in the order given, turn positively (right-hand rule) about it; for a
    /// line the direction from the first point towards the last.
    pub direction: Vector3<f64>,
    /// A point of the axis (m): the circle's centre (revolute), or the points' centroid
    /// (prismatic).
    pub point: Vector3<f64>,
    /// Radius of the circle (m); 0 for a line.
    pub radius: f64,
    /// RMS 3-D distance of the points from the fitted circle (or line) (m).
    pub rms: f64,
    /// Number of points fitted.
    pub points: usize,
    /// 1-sigma angular uncertainty of the direction (rad): sqrt(var(a) + var(b)) for the two
    /// small rotations a, b of the direction about two axes perpendicular to it.
    pub std_direction: f64,
    /// 1-sigma uncertainty of the point (m): the square root of the trace of the covariance
    /// of the point's two components perpendicular to the direction. The position of the
    /// point along the axis carries no information about the axis (any point of the line
    /// would do) and is not included.
    pub std_point: f64,
    /// Angle subtended by the points about the centre (rad): 2 pi minus the largest gap
    /// between the sorted angles of the points about the centre (so 2 pi (1 - 1/N) for N
    /// points evenly spread over a full turn); 0 for a line.
    pub arc: f64,
    /// RMS distance of the points from their TLS plane (m).
    pub planarity: f64,
    /// Covariance of the line's four coordinates, in the basis (e1, e2) =
    /// [`perpendicular_pair`] of `direction`: the direction's small rotations towards e1
    /// and towards e2 (rad), then the shifts of `point` along e1 and along e2 (m). The
    /// partial arc of a sweep makes it far from isotropic.
    pub covariance: Matrix4<f64>,
}

/// Why a joint axis could not be fitted.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum CircleError {
    /// Too few points.
    #[error("{got} points given but at least {need} are needed to fit the axis and its uncertainty: measure more joint positions")]
    TooFewPoints {
        /// Points given.
        got: usize,
        /// Points needed.
        need: usize,
    },
    /// A coordinate is NaN or infinite, or so large that its square overflows.
    #[error("a point coordinate is not a finite number (or is too large to square): check the measurements")]
    NonFinite,
    /// The given sigma is not a positive finite number.
    #[error("the measurement noise sigma = {sigma} m must be a positive finite number (or left out, to be estimated from the residuals)")]
    InvalidSigma {
        /// The sigma given.
        sigma: f64,
    },
    /// All points are at one place (line fit).
    #[error("all points coincide: the joint did not move, or the marker did not move with it")]
    Coincident,
    /// The points lie on a line (or coincide), so that no circle plane is defined.
    #[error(
        "the points lie on a straight line (or coincide), so they define no circle: move a revolute joint through a larger \
         angle or mount the marker off its axis; for a prismatic joint fit a line instead"
    )]
    Collinear,
    /// The points span too short an arc about the fitted centre.
    #[error(
        "the points span an arc of only {:.2} degrees about the fitted centre, at least {:.2} degrees are needed for a reliable \
         centre and radius: move the joint through a larger angle",
        .arc.to_degrees(),
        .min.to_degrees()
    )]
    ShortArc {
        /// Arc spanned (rad).
        arc: f64,
        /// Minimum arc (rad), [`MIN_ARC`].
        min: f64,
    },
    /// The points are farther from a plane than the noise allows.
    #[error(
        "the points are not on a plane: their RMS distance from the best-fit plane is {planarity:.3e} m, more than the \
         {allowed:.3e} m allowed ({PLANARITY_FACTOR} times sigma): check that only this joint moved, that the marker is rigid \
         and that sigma is right"
    )]
    NotPlanar {
        /// RMS out-of-plane distance (m).
        planarity: f64,
        /// The largest accepted planarity (m), `PLANARITY_FACTOR * sigma`.
        allowed: f64,
    },
    /// The geometric refinement of the circle did not converge.
    #[error("the geometric circle fit did not converge (the points are probably far from any circle)")]
    NoConvergence,
}

/// Unit vectors u, v perpendicular to the unit vector `n` with u x v = n.
fn in_plane_basis(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let a = if n.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let u = (a - n * n.dot(&a)).normalize();
    (u, n.cross(&u))
}

/// Checks shared by both fits: finite points whose scatter does not overflow, a valid sigma
/// and at least `need` points.
fn check_input(points: &[Vector3<f64>], sigma: Option<f64>, need: usize) -> Result<(), CircleError> {
    if let Some(s) = sigma {
        if !(s.is_finite() && s > 0.0) {
            return Err(CircleError::InvalidSigma { sigma: s });
        }
    }
    if !points.iter().all(|p| p.iter().all(|v| v.is_finite())) {
        return Err(CircleError::NonFinite);
    }
    if points.len() < need {
        return Err(CircleError::TooFewPoints { got: points.len(), need });
    }
    let c = centroid(points);
    let scatter: f64 = points.iter().map(|p| (p - c).norm_squared()).sum();
    if !scatter.is_finite() {
        return Err(CircleError::NonFinite);
    }
    Ok(())
}

/// Angle subtended by points about `centre` in the plane with normal `n` (rad): 2 pi minus
/// the largest gap between their sorted angles about the centre (including the gap across
/// the wrap from the last angle back to the first).
fn arc_about(points: &[Vector3<f64>], centre: &Vector3<f64>, n: &Vector3<f64>) -> f64 {
    let (u, v) = in_plane_basis(n);
    let mut angles: Vec<f64> = points
        .iter()
        .map(|p| {
            let d = p - centre;
            d.dot(&v).atan2(d.dot(&u))
        })
        .collect();
    angles.sort_by(f64::total_cmp);
    let (Some(first), Some(last)) = (angles.first(), angles.last()) else {
        return 0.0;
    };
    let wrap = 2.0 * PI - (last - first);
    let gap = angles.windows(2).map(|w| w[1] - w[0]).fold(wrap, f64::max);
    (2.0 * PI - gap).max(0.0)
}

/// Algebraic (Kåsa) circle fit in 2-D: the least-squares solution (a, b, k) of
///
/// ```text
///     x_k^2 + y_k^2 = 2 a x_k + 2 b y_k + k      (k = r^2 - a^2 - b^2)
/// ```
///
/// (linear in a, b, k), giving the centre (a, b) and the radius sqrt(k + a^2 + b^2). Exact
/// for points on a circle; biased towards smaller circles for noisy short arcs, which is
/// why it is only the start of the geometric fit. `None` for a degenerate set.
fn kasa(xy: &[Vector2<f64>]) -> Option<(Vector2<f64>, f64)> {
    let n = xy.len();
    if n < 3 {
        return None;
    }
    // Scale to unit RMS for conditioning.
    let mean = xy.iter().sum::<Vector2<f64>>() / n as f64;
    let scale = (xy.iter().map(|p| (p - mean).norm_squared()).sum::<f64>() / n as f64).sqrt();
    if !(scale > 0.0 && scale.is_finite()) {
        return None;
    }
    let q: Vec<Vector2<f64>> = xy.iter().map(|p| (p - mean) / scale).collect();
    let a = DMatrix::from_fn(n, 3, |i, j| match j {
        0 => 2.0 * q[i].x,
        1 => 2.0 * q[i].y,
        _ => 1.0,
    });
    let b = DVector::from_fn(n, |i, _| q[i].norm_squared());
    let sol = a.svd(true, true).solve(&b, 1e-12).ok()?;
    let centre = Vector2::new(sol[0], sol[1]);
    let r2 = sol[2] + centre.norm_squared();
    (r2 > 0.0 && r2.is_finite() && centre.iter().all(|v| v.is_finite())).then(|| (mean + centre * scale, r2.sqrt() * scale))
}

/// Start of [`fit_circle`]'s refinement: the TLS plane of the points (through their
/// centroid, normal = least principal axis) and the Kåsa circle ([`kasa`]) of the points
/// projected onto it, as (centre, unit normal, radius). `None` for a degenerate set.
fn algebraic_circle(points: &[Vector3<f64>]) -> Option<(Vector3<f64>, Vector3<f64>, f64)> {
    let (c, axes) = principal_axes(points);
    let n = axes[2].try_normalize(0.0)?;
    let (u, v) = in_plane_basis(&n);
    let xy: Vec<Vector2<f64>> = points
        .iter()
        .map(|p| {
            let d = p - c;
            Vector2::new(d.dot(&u), d.dot(&v))
        })
        .collect();
    let (centre, radius) = kasa(&xy)?;
    Some((c + u * centre.x + v * centre.y, n, radius))
}

/// The geometric circle fit in 3-D as a least-squares problem. Parameters
/// x = (dc (3), a, b, r): the centre c = origin + dc, the normal
///
/// ```text
///     n(a, b) = (n0 + a u + b v) / sqrt(1 + a^2 + b^2)
/// ```
///
/// ((u, v, n0) right-handed orthonormal; to first order a and b are rotations of n0 about v
/// and -u) and the radius r. Residuals, two per point p_k, with d = p_k - c:
///
/// ```text
///     h_k = n . d,       rho_k = |d - n h_k| - r
/// ```
///
/// (distance from the plane, radial distance in the plane from the circle: together the
/// point's 3-D distance from the circle). Jacobian, with e = d - n h, e^ = e / |e| and
/// n_a = dn/da = (u - n (n . u)) / s, n_b = (v - n (n . v)) / s, s = sqrt(1 + a^2 + b^2):
///
/// ```text
///     dh/dc = -n,    dh/da = d . n_a,          dh/db = d . n_b,          dh/dr = 0
///     drho/dc = -e^, drho/da = -h (e^ . n_a),  drho/db = -h (e^ . n_b),  drho/dr = -1
/// ```
struct CircleRefinement<'a> {
    points: &'a [Vector3<f64>],
    origin: Vector3<f64>,
    u: Vector3<f64>,
    v: Vector3<f64>,
    n0: Vector3<f64>,
}

impl<'a> CircleRefinement<'a> {
    /// The problem linearised about the circle (centre, unit normal).
    fn about(points: &'a [Vector3<f64>], centre: Vector3<f64>, normal: Vector3<f64>) -> Self {
        let (u, v) = in_plane_basis(&normal);
        CircleRefinement {
            points,
            origin: centre,
            u,
            v,
            n0: normal,
        }
    }

    /// Centre, normal, dn/da, dn/db and radius at x.
    #[allow(clippy::type_complexity)]
    fn circle(&self, x: &DVector<f64>) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>, Vector3<f64>, f64) {
        let c = self.origin + Vector3::new(x[0], x[1], x[2]);
        let m = self.n0 + self.u * x[3] + self.v * x[4];
        let s = m.norm();
        let n = m / s;
        let na = (self.u - n * n.dot(&self.u)) / s;
        let nb = (self.v - n * n.dot(&self.v)) / s;
        (c, n, na, nb, x[5])
    }
}

impl LeastSquares for CircleRefinement<'_> {
    fn num_residuals(&self) -> usize {
        2 * self.points.len()
    }
    fn num_params(&self) -> usize {
        6
    }
    fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) -> bool {
        let (c, n, _, _, radius) = self.circle(x);
        for (k, p) in self.points.iter().enumerate() {
            let d = p - c;
            let h = n.dot(&d);
            r[2 * k] = h;
            r[2 * k + 1] = (d - n * h).norm() - radius;
        }
        r.iter().all(|v| v.is_finite())
    }
    fn jacobian(&self, x: &DVector<f64>, jac: &mut DMatrix<f64>) {
        let (c, n, na, nb, _) = self.circle(x);
        for (k, p) in self.points.iter().enumerate() {
            let d = p - c;
            let h = n.dot(&d);
            let e = d - n * h;
            let rho = e.norm();
            // At the centre the radial distance has a kink; any subgradient will do.
            let eh = if rho > 0.0 { e / rho } else { Vector3::zeros() };
            let (i, j) = (2 * k, 2 * k + 1);
            for a in 0..3 {
                jac[(i, a)] = -n[a];
                jac[(j, a)] = -eh[a];
            }
            jac[(i, 3)] = d.dot(&na);
            jac[(i, 4)] = d.dot(&nb);
            jac[(i, 5)] = 0.0;
            jac[(j, 3)] = -h * eh.dot(&na);
            jac[(j, 4)] = -h * eh.dot(&nb);
            jac[(j, 5)] = -1.0;
        }
    }
}

/// Fits a circle to points in 3-D (circle point analysis of a revolute joint) and returns
/// the joint's axis: the unit normal of the circle's plane and its centre.
///
/// 1. TLS plane through the centroid p^ of the points, normal n0 = the eigenvector of the
///    scatter matrix sum (p_k - p^)(p_k - p^)^T with the least eigenvalue; `planarity` =
///    sqrt(sum (n0 . (p_k - p^))^2 / N).
/// 2. Start: the algebraic (Kåsa) circle x^2 + y^2 = 2 a x + 2 b y + k of the points in
///    plane coordinates, solved by linear least squares.
/// 3. Geometric refinement by Levenberg–Marquardt ([`crate::lm`]) of the centre c (3), two
///    small rotations of the normal (2) and the radius r (1), minimising
///
///    ```text
///        S = sum_k (n . (p_k - c))^2 + (|p_k - c - n (n . (p_k - c))| - r)^2
///    ```
///
///    (the sum of the squared 3-D distances of the points from the circle; analytic
///    Jacobian). The centre's position along the normal is fixed by the plane residuals;
///    the axis point is the centre.
/// 4. Covariance C = s^2 (J^T J)^-1 at the solution (J the Jacobian of the 2N residuals),
///    with s = `sigma` (the noise of each coordinate, m) if given, else the residual
///    estimate s = sqrt(S / (2N - 6)). `std_direction` = sqrt(C_aa + C_bb) for the two
///    small rotations of the normal about axes perpendicular to it; `std_point` =
///    sqrt(tr(P C_cc P)) with P = I - n n^T (the centre's covariance perpendicular to the
///    axis). An unidentifiable fit (singular J^T J) reports infinite uncertainties.
/// 5. Orientation: n is flipped if sum_k ((p_k - c) x (p_{k+1} - c)) . n < 0, so that the
///    points in the order given (increasing joint reading) turn positively about n.
///
/// `rms` = sqrt(S / N). Errors: non-finite input ([`CircleError::NonFinite`],
/// [`CircleError::InvalidSigma`]), fewer than 4 points (3 define a circle but leave no
/// residual degrees of freedom for its uncertainty), collinear points (second principal
/// spread at most [`COLLINEAR_RATIO`] times the first), a plane farther from the points
/// than [`PLANARITY_FACTOR`] times a given sigma, an arc (of the start or of the final fit)
/// shorter than [`MIN_ARC`], and a refinement that does not converge.
pub fn fit_circle(points: &[Vector3<f64>], sigma: Option<f64>) -> Result<AxisFit, CircleError> {
    fit_circle_with(points, sigma, &LmOptions::default())
}

/// [`fit_circle`] with the given Levenberg–Marquardt options.
fn fit_circle_with(points: &[Vector3<f64>], sigma: Option<f64>, opts: &LmOptions) -> Result<AxisFit, CircleError> {
    check_input(points, sigma, 4)?;
    let count = points.len();
    let nf = count as f64;
    // Principal spreads: RMS extents along the principal axes.
    let (mean, axes) = principal_axes(points);
    let spread = |a: &Vector3<f64>| (points.iter().map(|p| a.dot(&(p - mean)).powi(2)).sum::<f64>() / nf).sqrt();
    let (s0, s1, planarity) = (spread(&axes[0]), spread(&axes[1]), spread(&axes[2]));
    if !(s0 > 0.0 && s1 > COLLINEAR_RATIO * s0) {
        return Err(CircleError::Collinear);
    }
    if let Some(s) = sigma {
        let allowed = PLANARITY_FACTOR * s;
        if planarity > allowed {
            return Err(CircleError::NotPlanar { planarity, allowed });
        }
    }
    let (c0, n0, r0) = algebraic_circle(points).ok_or(CircleError::Collinear)?;
    let arc0 = arc_about(points, &c0, &n0);
    if arc0 < MIN_ARC {
        return Err(CircleError::ShortArc { arc: arc0, min: MIN_ARC });
    }

    // Geometric refinement.
    let problem = CircleRefinement::about(points, c0, n0);
    let x0 = DVector::from_vec(vec![0.0, 0.0, 0.0, 0.0, 0.0, r0]);
    let report = levenberg_marquardt(&problem, &x0, opts);
    if !report.converged() || !report.x.iter().all(|v| v.is_finite()) {
        return Err(CircleError::NoConvergence);
    }
    let (centre, normal, _, _, radius) = problem.circle(&report.x);
    if !(radius > 0.0 && radius.is_finite()) {
        return Err(CircleError::NoConvergence);
    }

    // Orientation by the turning sense of the points.
    let turn: f64 = points
        .windows(2)
        .map(|w| (w[0] - centre).cross(&(w[1] - centre)).dot(&normal))
        .sum();
    let normal = if turn < 0.0 { -normal } else { normal };
    let arc = arc_about(points, &centre, &normal);
    if arc < MIN_ARC {
        return Err(CircleError::ShortArc { arc, min: MIN_ARC });
    }

    // Covariance about the solution: re-linearised there, so that a and b are the small
    // rotations of the final normal.
    let at = CircleRefinement::about(points, centre, normal);
    let x = DVector::from_vec(vec![0.0, 0.0, 0.0, 0.0, 0.0, radius]);
    let mut r = DVector::zeros(2 * count);
    if !at.residuals(&x, &mut r) {
        return Err(CircleError::NoConvergence);
    }
    let ssr = r.norm_squared();
    let mut jac = DMatrix::zeros(2 * count, 6);
    at.jacobian(&x, &mut jac);
    let s = sigma.unwrap_or_else(|| (ssr / (2 * count - 6) as f64).sqrt());
    let [e1, e2] = perpendicular_pair(&normal);
    let (std_direction, std_point, covariance) = match (jac.transpose() * &jac).cholesky() {
        Some(ch) => {
            let cov = ch.inverse() * (s * s);
            let ccc = Matrix3::from_fn(|i, j| cov[(i, j)]);
            let p = Matrix3::identity() - normal * normal.transpose();
            // Line coordinates from (centre, a, b, radius): the normal moves by a u + b v.
            let g = nalgebra::SMatrix::<f64, 4, 6>::from_row_slice(&[
                0.0,
                0.0,
                0.0,
                at.u.dot(&e1),
                at.v.dot(&e1),
                0.0, //
                0.0,
                0.0,
                0.0,
                at.u.dot(&e2),
                at.v.dot(&e2),
                0.0, //
                e1.x,
                e1.y,
                e1.z,
                0.0,
                0.0,
                0.0, //
                e2.x,
                e2.y,
                e2.z,
                0.0,
                0.0,
                0.0,
            ]);
            let cov6 = nalgebra::SMatrix::<f64, 6, 6>::from_fn(|i, j| cov[(i, j)]);
            (
                (cov[(3, 3)] + cov[(4, 4)]).max(0.0).sqrt(),
                (p * ccc * p).trace().max(0.0).sqrt(),
                g * cov6 * g.transpose(),
            )
        }
        None => (f64::INFINITY, f64::INFINITY, Matrix4::from_diagonal_element(f64::INFINITY)),
    };
    Ok(AxisFit {
        direction: normal,
        point: centre,
        radius,
        rms: (ssr / nf).sqrt(),
        points: count,
        std_direction,
        std_point,
        arc,
        planarity,
        covariance,
    })
}

/// Fits a line to points in 3-D (the path of a marker on a prismatic joint) and returns the
/// joint's axis: the TLS line through the centroid.
///
/// The direction d is the eigenvector of the scatter matrix sum (p_k - p^)(p_k - p^)^T with
/// the largest eigenvalue (p^ the centroid), oriented from the first point towards the last
/// (precisely: so that the coordinates t_k = d . (p_k - p^) along the line increase with the
/// index k in the least-squares sense, sum (k - k^) t_k > 0). The point is the centroid.
/// With the perpendicular residuals e_k = p_k - p^ - d t_k and S = sum |e_k|^2:
///
/// ```text
///     rms = sqrt(S / N)
///     s = sigma, or the estimate sqrt(S / (2N - 4))
///     var of each of the two perpendicular components of d:   s^2 / sum_k t_k^2
///     var of each of the two perpendicular components of p^:  s^2 / N
///     std_direction = s sqrt(2 / sum_k t_k^2),   std_point = s sqrt(2 / N)
/// ```
///
/// (sum t_k = 0 about the centroid, so the direction and the point are uncorrelated). The
/// radius and the arc are 0; `planarity` is the RMS distance of the points from their TLS
/// plane (the spread along the least principal axis). Errors: non-finite input, fewer than
/// 3 points, and points that all coincide ([`CircleError::Coincident`]).
pub fn fit_line(points: &[Vector3<f64>], sigma: Option<f64>) -> Result<AxisFit, CircleError> {
    check_input(points, sigma, 3)?;
    let count = points.len();
    let nf = count as f64;
    let (mean, axes) = principal_axes(points);
    let d = axes[0].try_normalize(0.0).ok_or(CircleError::Coincident)?;
    let mut t: Vec<f64> = points.iter().map(|p| d.dot(&(p - mean))).collect();
    let stt: f64 = t.iter().map(|v| v * v).sum();
    let spread = (stt / nf).sqrt();
    if !(spread > 0.0 && spread > COINCIDENT_RATIO * mean.norm()) {
        return Err(CircleError::Coincident);
    }
    let kbar = (nf - 1.0) / 2.0;
    let slope: f64 = t.iter().enumerate().map(|(k, tk)| (k as f64 - kbar) * tk).sum();
    let d = if slope < 0.0 {
        t.iter_mut().for_each(|v| *v = -*v);
        -d
    } else {
        d
    };
    let ssr: f64 = points.iter().zip(&t).map(|(p, tk)| (p - mean - d * *tk).norm_squared()).sum();
    let planarity = (points.iter().map(|p| axes[2].dot(&(p - mean)).powi(2)).sum::<f64>() / nf).sqrt();
    let s = sigma.unwrap_or_else(|| (ssr / (2 * count - 4) as f64).sqrt());
    let (vd, vp) = (s * s / stt, s * s / nf);
    Ok(AxisFit {
        direction: d,
        point: mean,
        radius: 0.0,
        rms: (ssr / nf).sqrt(),
        points: count,
        std_direction: s * (2.0 / stt).sqrt(),
        std_point: s * (2.0 / nf).sqrt(),
        arc: 0.0,
        planarity,
        covariance: Matrix4::from_diagonal(&nalgebra::Vector4::new(vd, vd, vp, vp)),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    fn random_unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
        loop {
            let v = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            let n = v.norm();
            if n > 0.1 && n <= 1.0 {
                return v / n;
            }
        }
    }

    fn gaussian(rng: &mut ChaCha8Rng, sigma: f64) -> Vector3<f64> {
        let mut g = || -> f64 { StandardNormal.sample(&mut *rng) };
        Vector3::new(g(), g(), g()) * sigma
    }

    /// Points on the circle (centre, axis, radius) at angles start + sense * arc * k / (n - 1)
    /// (k / n for a full turn) in a basis (a, b) perpendicular to the axis that is rotated by
    /// `phase` from the one `fit_circle` uses, so that the test does not share its frame.
    fn arc_points(centre: Vector3<f64>, axis: Vector3<f64>, radius: f64, arc: f64, n: usize, sense: f64, phase: f64) -> Vec<Vector3<f64>> {
        let (u, v) = in_plane_basis(&axis);
        let a = u * phase.cos() + v * phase.sin();
        let b = axis.cross(&a);
        let steps = if (arc - 2.0 * PI).abs() < 1e-12 { n } else { n - 1 } as f64;
        (0..n)
            .map(|k| {
                let th = 0.3 + sense * arc * k as f64 / steps;
                centre + (a * th.cos() + b * th.sin()) * radius
            })
            .collect()
    }

    /// Exact arcs of many radii, arcs, orientations and sizes, turning either way: the axis,
    /// its sense, the centre and the radius are recovered to 1e-9.
    #[test]
    fn exact_arcs_are_recovered_with_their_sense() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let radii = [0.05, 0.1, 0.3, 0.6, 1.0];
        let arcs = [30.0_f64, 45.0, 90.0, 180.0, 270.0, 360.0];
        let counts = [8, 12, 20, 50];
        let mut cases = 0;
        for &radius in &radii {
            for &arc_deg in &arcs {
                for &n in &counts {
                    for sense in [1.0, -1.0] {
                        let axis = random_unit(&mut rng);
                        let centre = Vector3::new(
                            rng.random_range(-1.0..1.0),
                            rng.random_range(-1.0..1.0),
                            rng.random_range(-1.0..1.0),
                        );
                        let arc = arc_deg.to_radians();
                        let pts = arc_points(centre, axis, radius, arc, n, sense, rng.random_range(0.0..6.0));
                        let fit = fit_circle(&pts, None).unwrap_or_else(|e| panic!("r {radius} arc {arc_deg} n {n}: {e}"));
                        let want = axis * sense;
                        assert!((fit.direction - want).norm() < 1e-9, "direction {fit:?} vs {want:?}");
                        assert!((fit.point - centre).norm() < 1e-9, "centre {fit:?} vs {centre:?}");
                        assert!((fit.radius - radius).abs() < 1e-9, "radius {fit:?}");
                        assert!(fit.rms < 1e-12 && fit.planarity < 1e-12, "{fit:?}");
                        let want_arc = if arc_deg == 360.0 { arc * (1.0 - 1.0 / n as f64) } else { arc };
                        assert!((fit.arc - want_arc).abs() < 1e-9, "arc {} vs {want_arc}", fit.arc);
                        assert_eq!(fit.points, n);
                        assert!(fit.std_direction < 1e-9 && fit.std_point < 1e-9, "{fit:?}");
                        cases += 1;
                    }
                }
            }
        }
        assert_eq!(cases, 240);
    }

    /// The analytic Jacobian of the refinement's residuals matches central differences, at a
    /// point away from the start (non-zero centre offset and rotations) on noisy data.
    #[test]
    fn refinement_jacobian_matches_central_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let axis = random_unit(&mut rng);
        let centre = Vector3::new(0.2, -0.4, 0.9);
        let mut pts = arc_points(centre, axis, 0.3, 1.5, 15, 1.0, 0.4);
        for p in &mut pts {
            *p += gaussian(&mut rng, 1e-3);
        }
        let problem = CircleRefinement::about(&pts, centre + Vector3::new(0.01, 0.0, -0.02), random_unit(&mut rng));
        let x = DVector::from_vec(vec![1e-3, -2e-3, 5e-4, 0.02, -0.03, 0.31]);
        let m = problem.num_residuals();
        let mut jac = DMatrix::zeros(m, 6);
        problem.jacobian(&x, &mut jac);
        let scale = jac.amax();
        assert!(scale > 0.1);
        let h = 1e-6;
        let (mut rp, mut rm) = (DVector::zeros(m), DVector::zeros(m));
        let mut worst: f64 = 0.0;
        for j in 0..6 {
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[j] += h;
            xm[j] -= h;
            assert!(problem.residuals(&xp, &mut rp) && problem.residuals(&xm, &mut rm));
            let col = (&rp - &rm) / (2.0 * h);
            worst = worst.max((col - jac.column(j)).amax());
        }
        assert!(worst < 1e-7 * scale, "worst column error {worst:e}, scale {scale}");
    }

    /// The algebraic start alone is exact on exact points (its equations have a zero residual
    /// there), for the plane, the centre and the radius.
    #[test]
    fn algebraic_start_is_exact_on_exact_points() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for (radius, arc) in [(0.05, 0.6), (0.3, 1.5), (1.0, 4.0), (0.7, 2.0 * PI)] {
            let axis = random_unit(&mut rng);
            let centre = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            let pts = arc_points(centre, axis, radius, arc, 10, 1.0, 0.0);
            let (c, n, r) = algebraic_circle(&pts).expect("a start");
            assert!((c - centre).norm() < 1e-11, "{c} vs {centre}");
            assert!(n.dot(&axis).abs() > 1.0 - 1e-14);
            assert!((r - radius).abs() < 1e-11);
        }
        // In 2-D directly.
        let xy: Vec<Vector2<f64>> = (0..5)
            .map(|k| Vector2::new(3.0, -2.0) + Vector2::new((k as f64).cos(), (k as f64).sin()) * 0.25)
            .collect();
        let (c, r) = kasa(&xy).expect("a circle");
        assert!((c - Vector2::new(3.0, -2.0)).norm() < 1e-13 && (r - 0.25).abs() < 1e-13);
    }

    /// Statistics of `runs` noisy fits: RMS of (direction error / std_direction), RMS of
    /// (perpendicular point error / std_point), mean and standard deviation of the radius
    /// error.
    struct Stats {
        direction_ratio: f64,
        point_ratio: f64,
        radius_mean: f64,
        radius_sd: f64,
    }

    fn circle_monte_carlo(runs: usize, sigma_given: bool) -> Stats {
        let (sigma, radius, arc, n) = (1e-4, 0.3, 90f64.to_radians(), 20);
        let mut rng = ChaCha8Rng::seed_from_u64(2024);
        let (mut sd, mut sp, mut sr, mut srr) = (0.0, 0.0, 0.0, 0.0);
        for _ in 0..runs {
            let axis = random_unit(&mut rng);
            let centre = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            let sense = if rng.random_range(0.0..1.0) < 0.5 { 1.0 } else { -1.0 };
            let mut pts = arc_points(centre, axis, radius, arc, n, sense, rng.random_range(0.0..6.0));
            for p in &mut pts {
                *p += gaussian(&mut rng, sigma);
            }
            let fit = fit_circle(&pts, sigma_given.then_some(sigma)).expect("a fit");
            let want = axis * sense;
            assert!(fit.direction.dot(&want) > 0.99, "sense");
            let ang = fit.direction.cross(&want).norm().atan2(fit.direction.dot(&want));
            let perp = (fit.point - centre) - want * want.dot(&(fit.point - centre));
            sd += (ang / fit.std_direction).powi(2);
            sp += (perp.norm() / fit.std_point).powi(2);
            sr += fit.radius - radius;
            srr += (fit.radius - radius).powi(2);
        }
        let nf = runs as f64;
        let mean = sr / nf;
        Stats {
            direction_ratio: (sd / nf).sqrt(),
            point_ratio: (sp / nf).sqrt(),
            radius_mean: mean,
            radius_sd: ((srr / nf - mean * mean) * nf / (nf - 1.0)).sqrt(),
        }
    }

    /// 500 noisy arcs (sigma 1e-4 m, radius 0.3 m, 90 degrees, 20 points): the reported
    /// uncertainties match the actual errors (RMS ratio within 0.85-1.15), with sigma given
    /// and estimated, and the radius is unbiased within 3 standard errors.
    #[test]
    fn monte_carlo_uncertainties_match_errors() {
        for given in [true, false] {
            let st = circle_monte_carlo(500, given);
            println!(
                "circle MC (sigma {}): direction ratio {:.4}, point ratio {:.4}, radius bias {:.3e} +- {:.3e} (sd {:.3e})",
                if given { "given" } else { "estimated" },
                st.direction_ratio,
                st.point_ratio,
                st.radius_mean,
                st.radius_sd / 500f64.sqrt(),
                st.radius_sd
            );
            assert!(
                (0.85..=1.15).contains(&st.direction_ratio),
                "direction ratio {}",
                st.direction_ratio
            );
            assert!((0.85..=1.15).contains(&st.point_ratio), "point ratio {}", st.point_ratio);
            assert!(st.radius_sd > 0.0);
            assert!(
                st.radius_mean.abs() < 3.0 * st.radius_sd / 500f64.sqrt(),
                "radius bias {} sd {}",
                st.radius_mean,
                st.radius_sd
            );
        }
    }

    /// Exact points on a line, unevenly spaced: direction (first to last), a point on the
    /// line, zero residual and the reported shape of the uncertainty.
    #[test]
    fn line_fit_recovers_exact_lines() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..20 {
            let d = random_unit(&mut rng);
            let origin = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            let sign = if rng.random_range(0.0..1.0) < 0.5 { 1.0 } else { -1.0 };
            let n = rng.random_range(3..30);
            let mut t = 0.0;
            let pts: Vec<Vector3<f64>> = (0..n)
                .map(|_| {
                    t += rng.random_range(0.001..0.1);
                    origin + d * (sign * t)
                })
                .collect();
            let fit = fit_line(&pts, Some(1e-4)).expect("a line");
            assert!((fit.direction - d * sign).norm() < 1e-9, "{fit:?}");
            let off = fit.point - origin;
            assert!((off - d * d.dot(&off)).norm() < 1e-9, "{fit:?}");
            assert!((fit.point - centroid(&pts)).norm() < 1e-15);
            assert!(fit.rms < 1e-12 && fit.radius == 0.0 && fit.arc == 0.0 && fit.points == n);
            let stt: f64 = pts.iter().map(|p| d.dot(&(p - fit.point)).powi(2)).sum();
            assert!((fit.std_direction - 1e-4 * (2.0 / stt).sqrt()).abs() < 1e-12 * fit.std_direction.max(1.0));
            assert!((fit.std_point - 1e-4 * (2.0 / n as f64).sqrt()).abs() < 1e-15);
            // Estimated sigma of exact points: no uncertainty.
            let fit = fit_line(&pts, None).expect("a line");
            assert!(fit.std_direction < 1e-9 && fit.std_point < 1e-12);
        }
    }

    /// 500 noisy lines (sigma 1e-4 m, 20 points over 0.5 m): the RMS ratios of the actual
    /// direction and point errors to the reported uncertainties are within 0.85-1.15.
    #[test]
    fn line_monte_carlo_uncertainties_match_errors() {
        let (sigma, n, runs) = (1e-4, 20, 500);
        for given in [true, false] {
            let mut rng = ChaCha8Rng::seed_from_u64(99);
            let (mut sd, mut sp) = (0.0, 0.0);
            for _ in 0..runs {
                let d = random_unit(&mut rng);
                let origin = Vector3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                );
                let pts: Vec<Vector3<f64>> = (0..n)
                    .map(|k| origin + d * (0.5 * k as f64 / (n - 1) as f64) + gaussian(&mut rng, sigma))
                    .collect();
                let fit = fit_line(&pts, given.then_some(sigma)).expect("a line");
                assert!(fit.direction.dot(&d) > 0.99, "first to last");
                let ang = fit.direction.cross(&d).norm().atan2(fit.direction.dot(&d));
                let off = fit.point - origin;
                let perp = off - d * d.dot(&off);
                sd += (ang / fit.std_direction).powi(2);
                sp += (perp.norm() / fit.std_point).powi(2);
            }
            let (rd, rp) = ((sd / runs as f64).sqrt(), (sp / runs as f64).sqrt());
            println!(
                "line MC (sigma {}): direction ratio {rd:.4}, point ratio {rp:.4}",
                if given { "given" } else { "estimated" }
            );
            assert!((0.85..=1.15).contains(&rd), "direction ratio {rd}");
            assert!((0.85..=1.15).contains(&rp), "point ratio {rp}");
        }
    }

    /// Every error variant comes from a suitable input, with a message that names the numbers.
    #[test]
    fn each_error_has_its_input() {
        let axis = Vector3::new(0.2, -0.3, 0.9).normalize();
        let c = Vector3::new(0.1, 0.2, 0.3);
        let good = arc_points(c, axis, 0.3, 1.5, 12, 1.0, 0.0);
        assert!(fit_circle(&good, Some(1e-5)).is_ok());

        // Too few points.
        assert_eq!(fit_circle(&good[..3], None), Err(CircleError::TooFewPoints { got: 3, need: 4 }));
        assert_eq!(fit_line(&good[..2], None), Err(CircleError::TooFewPoints { got: 2, need: 3 }));
        assert!(fit_circle(&[], None).is_err() && fit_line(&[], None).is_err());

        // Non-finite input and invalid sigma.
        let mut bad = good.clone();
        bad[4].y = f64::NAN;
        assert_eq!(fit_circle(&bad, None), Err(CircleError::NonFinite));
        assert_eq!(fit_line(&bad, None), Err(CircleError::NonFinite));
        bad[4].y = f64::INFINITY;
        assert_eq!(fit_circle(&bad, None), Err(CircleError::NonFinite));
        let huge: Vec<Vector3<f64>> = good.iter().map(|p| p * 1e160).collect();
        assert_eq!(fit_circle(&huge, None), Err(CircleError::NonFinite));
        assert_eq!(fit_line(&huge, None), Err(CircleError::NonFinite));
        for s in [0.0, -1e-4, f64::NAN, f64::INFINITY] {
            assert!(matches!(fit_circle(&good, Some(s)), Err(CircleError::InvalidSigma { .. })), "{s}");
            assert!(matches!(fit_line(&good, Some(s)), Err(CircleError::InvalidSigma { .. })), "{s}");
        }

        // Collinear and coincident points.
        let line: Vec<Vector3<f64>> = (0..10).map(|k| c + axis * (0.05 * k as f64)).collect();
        assert_eq!(fit_circle(&line, None), Err(CircleError::Collinear));
        let same = vec![c; 6];
        assert_eq!(fit_circle(&same, None), Err(CircleError::Collinear));
        assert_eq!(fit_line(&same, None), Err(CircleError::Coincident));
        assert!(fit_line(&line, None).is_ok());

        // A 5 degree arc.
        let short = arc_points(c, axis, 0.3, 5f64.to_radians(), 20, 1.0, 0.0);
        match fit_circle(&short, None) {
            Err(e @ CircleError::ShortArc { arc, min }) => {
                assert!((arc - 5f64.to_radians()).abs() < 1e-6 && min == MIN_ARC);
                let msg = e.to_string();
                assert!(msg.contains("5.00 degrees") && msg.contains("10.00 degrees"), "{msg}");
            }
            other => panic!("{other:?}"),
        }
        assert!(fit_circle(&arc_points(c, axis, 0.3, 12f64.to_radians(), 20, 1.0, 0.0), None).is_ok());

        // Points 1 mm alternately above and below the plane, with sigma 10 um.
        let wavy: Vec<Vector3<f64>> = good
            .iter()
            .enumerate()
            .map(|(k, p)| p + axis * if k % 2 == 0 { 1e-3 } else { -1e-3 })
            .collect();
        match fit_circle(&wavy, Some(1e-5)) {
            Err(e @ CircleError::NotPlanar { planarity, allowed }) => {
                assert!(
                    (planarity - 1e-3).abs() < 1e-4 && allowed == PLANARITY_FACTOR * 1e-5,
                    "{planarity} {allowed}"
                );
                let msg = e.to_string();
                assert!(msg.contains(&format!("{planarity:.3e} m")) && msg.contains("5.000e-5 m"), "{msg}");
            }
            other => panic!("{other:?}"),
        }
        assert!(fit_circle(&wavy, Some(1e-3)).is_ok() && fit_circle(&wavy, None).is_ok());

        // A refinement stopped before it converged.
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let noisy: Vec<Vector3<f64>> = arc_points(c, axis, 0.3, 0.5, 12, 1.0, 0.0)
            .into_iter()
            .map(|p| p + gaussian(&mut rng, 1e-3))
            .collect();
        let opts = LmOptions {
            max_iterations: 0,
            ..LmOptions::default()
        };
        assert_eq!(fit_circle_with(&noisy, None, &opts), Err(CircleError::NoConvergence));
        assert!(fit_circle(&noisy, None).is_ok());

        // Every message is a sentence with advice.
        for e in [
            CircleError::TooFewPoints { got: 2, need: 4 },
            CircleError::NonFinite,
            CircleError::InvalidSigma { sigma: -1.0 },
            CircleError::Coincident,
            CircleError::Collinear,
            CircleError::NoConvergence,
        ] {
            assert!(e.to_string().len() > 30, "{e}");
        }
    }
}
