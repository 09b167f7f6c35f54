//! Rotations: roll-pitch-yaw in the URDF convention, the rotation-error vector used by
//! pose residuals, and a fixed orthonormal pair perpendicular to a direction.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// `Rz(yaw) * Ry(pitch) * Rx(roll)` for `rpy = [roll, pitch, yaw]`.
pub fn rotation_from_rpy(rpy: [f64; 3]) -> UnitQuaternion<f64> {
    let [r, p, y] = rpy;
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), y)
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), p)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), r)
}

/// Roll, pitch, yaw (URDF convention `R = Rz(yaw) Ry(pitch) Rx(roll)`) of a rotation matrix.
///
/// Pitch is in `[-pi/2, pi/2]`, roll and yaw in `[-pi, pi]`. Yaw is taken from the first
/// column and pitch from `atan2`, never `asin`; roll is then solved from the rotation with
/// the yaw removed, so that the three angles reproduce `r` to rounding even at and near
/// pitch = ±pi/2, where only `yaw ∓ roll` is determined.
pub fn rpy_from_rotation(r: &Rotation3<f64>) -> [f64; 3] {
    let m = r.matrix();
    let yaw = m[(1, 0)].atan2(m[(0, 0)]);
    let pitch = (-m[(2, 0)]).atan2(m[(0, 0)].hypot(m[(1, 0)]));
    let (sy, cy) = yaw.sin_cos();
    // Rz(-yaw) * R = Ry(pitch) * Rx(roll), whose row 1 is (0, cos roll, -sin roll).
    let roll = (sy * m[(0, 2)] - cy * m[(1, 2)]).atan2(cy * m[(1, 1)] - sy * m[(0, 1)]);
    [roll, pitch, yaw]
}

/// Roll, pitch, yaw of a unit quaternion ([`rpy_from_rotation`]).
pub fn rpy_of(q: &UnitQuaternion<f64>) -> [f64; 3] {
    rpy_from_rotation(&q.to_rotation_matrix())
}

/// The rotation-error vector of R_pred against R_meas: s(E) = vee(E - E^T) / 2 with
/// E = R_pred R_meas^T. It equals the rotation vector to first order, and under a
/// world-frame perturbation R_pred -> exp(\[δ\]) R_pred it changes by (tr(E) I - E) δ / 2.
pub fn rotation_error(pred: &UnitQuaternion<f64>, meas: &UnitQuaternion<f64>) -> (Vector3<f64>, Matrix3<f64>) {
    let e = (pred * meas.inverse()).to_rotation_matrix().into_inner();
    let s = Vector3::new(e[(2, 1)] - e[(1, 2)], e[(0, 2)] - e[(2, 0)], e[(1, 0)] - e[(0, 1)]) * 0.5;
    let d = (Matrix3::identity() * e.trace() - e) * 0.5;
    (s, d)
}

/// d s(E) / d δ for a world-frame perturbation of the *second* rotation of
/// [`rotation_error`], R_meas -> exp(\[δ\]) R_meas: -(tr(E) I - E^T) / 2.
pub fn rotation_error_wrt_reference(pred: &UnitQuaternion<f64>, meas: &UnitQuaternion<f64>) -> Matrix3<f64> {
    let e = (pred * meas.inverse()).to_rotation_matrix().into_inner();
    -(Matrix3::identity() * e.trace() - e.transpose()) * 0.5
}

/// An orthonormal pair perpendicular to unit vector `u`: e1 = (a - u (u.a)) / |...| with
/// a = x (or y when u is near x), e2 = u x e1.
pub fn perpendicular_pair(u: &Vector3<f64>) -> [Vector3<f64>; 2] {
    let a = if u.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let e1 = (a - u * u.dot(&a)).normalize();
    [e1, u.cross(&e1)]
}

/// Directional derivatives of [`perpendicular_pair`] at unit `u` along `h`:
/// de1 = (I - e1 e1^T) dw / |w| with w = a - u (u.a), dw = -h (u.a) - u (h.a); de2 = h x e1 + u x de1.
pub fn perpendicular_pair_derivative(u: &Vector3<f64>, h: &Vector3<f64>) -> [Vector3<f64>; 2] {
    let a = if u.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let w = a - u * u.dot(&a);
    let nw = w.norm();
    let e1 = w / nw;
    let dw = -h * u.dot(&a) - u * h.dot(&a);
    let de1 = (dw - e1 * e1.dot(&dw)) / nw;
    [de1, h.cross(&e1) + u.cross(&de1)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_error_derivatives_match_central_differences() {
        let pred = UnitQuaternion::from_euler_angles(0.3, -0.2, 0.5);
        let meas = UnitQuaternion::from_euler_angles(0.31, -0.18, 0.52);
        let (_, d) = rotation_error(&pred, &meas);
        let dm = rotation_error_wrt_reference(&pred, &meas);
        let h = 1e-6;
        for k in 0..3 {
            let mut dv = Vector3::zeros();
            dv[k] = h;
            let pa = UnitQuaternion::from_scaled_axis(dv) * pred;
            let pb = UnitQuaternion::from_scaled_axis(-dv) * pred;
            let col = (rotation_error(&pa, &meas).0 - rotation_error(&pb, &meas).0) / (2.0 * h);
            assert!((col - d.column(k)).norm() < 1e-8);
            let ma = UnitQuaternion::from_scaled_axis(dv) * meas;
            let mb = UnitQuaternion::from_scaled_axis(-dv) * meas;
            let col = (rotation_error(&pred, &ma).0 - rotation_error(&pred, &mb).0) / (2.0 * h);
            assert!((col - dm.column(k)).norm() < 1e-8);
        }
        // Small errors: s equals the rotation vector to first order.
        let small = UnitQuaternion::from_scaled_axis(Vector3::new(1e-4, -2e-4, 3e-4));
        let (s, _) = rotation_error(&(small * meas), &meas);
        assert!((s - Vector3::new(1e-4, -2e-4, 3e-4)).norm() < 1e-11);
    }

    #[test]
    fn perpendicular_pair_derivative_matches_central_differences() {
        for u in [Vector3::new(0.3, -0.4, 0.8), Vector3::new(0.95, 0.1, 0.2)] {
            let u = u.normalize();
            let [e1, _] = perpendicular_pair(&u);
            let h = u.cross(&e1) * 0.7 + e1 * 0.3;
            let t = 1e-6;
            let pa = perpendicular_pair(&(u + h * t).normalize());
            let pb = perpendicular_pair(&(u - h * t).normalize());
            let d = perpendicular_pair_derivative(&u, &h);
            for i in 0..2 {
                assert!(((pa[i] - pb[i]) / (2.0 * t) - d[i]).norm() < 1e-8);
            }
        }
    }

    #[test]
    fn rpy_round_trips() {
        for rpy in [[0.1, -0.2, 0.3], [2.0, 1.2, -2.5], [0.0, std::f64::consts::FRAC_PI_2, 0.4]] {
            let q = rotation_from_rpy(rpy);
            let back = rotation_from_rpy(rpy_of(&q));
            assert!(q.angle_to(&back) < 1e-12);
        }
    }
}
