//! The loop-closure equations of every kind, for one pose, with their derivatives with
//! respect to the tool point p, the tool orientation (world-frame rotation ω) and the
//! block's own parameters θ. The chain rule through the robot's Jacobian is applied by
//! [`super::Block`]. Residuals here are raw (m or rad); each row says which.
//!
//! Equations (seed 000, section 4.1.1; exchange format "Closed-loop kinds"), with z the tool
//! z axis, û = u / |u| a unit direction, e_1, e_2 a fixed orthonormal pair perpendicular to
//! the block's start direction (or to the measured direction for `pose5`):
//!
//! | kind | residual | C |
//! |---|---|---|
//! | position | p - p_m | 3 |
//! | pose | p - p_m, s(R R_m^T) | 6 |
//! | pose5 | p - p_m, e_i . (z - u_m) | 5 |
//! | distance | \|p - c\| - offset - d_m | 1 |
//! | ballbar | \|p - c\| - L | 1 |
//! | plane | n̂ . p - offset | 1 |
//! | line | e_i . (v - (v.û) û), v = p - c | 2 |
//! | point | p - c | 3 |
//! | line-orientation | line rows, e_i . (z - û) | 4 |
//! | hinge | line-orientation rows, (p - c) . û | 5 |
//! | rigid | p - t_f, s(R R_f^T) | 6 |
//! | theodolite | pan(p) - pan_m, tilt(p) - tilt_m | 2 |

use nalgebra::{Isometry3, Matrix3, UnitQuaternion, Vector3};

use crate::io::data::{Measured, PoseRecord};
use crate::io::setup::Kind;
use crate::model::rotation_error;

/// Most rows of any kind.
pub const MAX_ROWS: usize = 6;

/// One pose's residual rows and their local derivatives.
#[derive(Debug, Clone, Default)]
pub struct Local {
    /// Number of rows.
    pub rows: usize,
    /// Raw residuals.
    pub r: [f64; MAX_ROWS],
    /// Whether each row is an angle (rad) rather than a length (m).
    pub angular: [bool; MAX_ROWS],
    /// d r_i / d p.
    pub dp: [Vector3<f64>; MAX_ROWS],
    /// d r_i / d ω (world-frame rotation of the tool).
    pub dw: [Vector3<f64>; MAX_ROWS],
    /// Indices (into the full parameter vector) of the block parameters this pose uses.
    pub theta: [usize; MAX_ROWS],
    /// How many of `theta` are used.
    pub ntheta: usize,
    /// d r_i / d θ_j.
    pub dtheta: [[f64; MAX_ROWS]; MAX_ROWS],
    /// Length that converts this pose's angular rows to metres (tool length, or the
    /// instrument distance for a theodolite).
    pub lever: f64,
}

/// Geometry a block needs besides its parameter values.
#[derive(Debug, Clone, PartialEq)]
pub struct BlockGeometry {
    /// Indices of the block's own parameters in the full vector (planes: 4 per plane).
    pub own: Vec<usize>,
    /// Plane ids, in the order of their parameter quadruples in `own`.
    pub planes: Vec<usize>,
    /// Fixed orthonormal pair perpendicular to the start direction (line kinds).
    pub basis: [Vector3<f64>; 2],
    /// Tool length used to express angular rows in metres.
    pub tool_length: f64,
}

/// An orthonormal pair perpendicular to unit vector `u`.
pub fn perpendicular_pair(u: &Vector3<f64>) -> [Vector3<f64>; 2] {
    let a = if u.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let e1 = (a - u * u.dot(&a)).normalize();
    [e1, u.cross(&e1)]
}

fn v3(phi: &[f64], k: &[usize]) -> Vector3<f64> {
    Vector3::new(phi[k[0]], phi[k[1]], phi[k[2]])
}

impl Local {
    fn new(rows: usize, lever: f64) -> Self {
        Local {
            rows,
            lever,
            ..Default::default()
        }
    }
    fn set_theta(&mut self, idx: &[usize]) {
        self.ntheta = idx.len();
        self.theta[..idx.len()].copy_from_slice(idx);
    }
    /// Rows 0..2 of `p - target` (with d/dθ = -I on `theta` 0..2 when `own_target`).
    fn point_rows(&mut self, row0: usize, p: &Vector3<f64>, target: &Vector3<f64>, own_target: bool) {
        for i in 0..3 {
            self.r[row0 + i] = p[i] - target[i];
            self.dp[row0 + i] = Vector3::ith(i, 1.0);
            if own_target {
                self.dtheta[row0 + i][i] = -1.0;
            }
        }
    }
    /// The two perpendicular-offset rows of a line (c = θ 0..2, u = θ 3..5).
    fn line_rows(&mut self, row0: usize, p: &Vector3<f64>, c: &Vector3<f64>, u: &Vector3<f64>, basis: &[Vector3<f64>; 2]) {
        let nu = u.norm();
        let uh = u / nu;
        let proj = Matrix3::identity() - uh * uh.transpose();
        let v = p - c;
        let w = v - uh * v.dot(&uh);
        for (i, e) in basis.iter().enumerate() {
            let row = row0 + i;
            self.r[row] = e.dot(&w);
            let dp = proj * e;
            self.dp[row] = dp;
            let du = -(proj * (v * e.dot(&uh) + e * v.dot(&uh))) / nu;
            for j in 0..3 {
                self.dtheta[row][j] = -dp[j];
                self.dtheta[row][3 + j] = du[j];
            }
        }
    }
    /// Two angular rows e_i . (z - û) (û from θ 3..5 when `own_dir`).
    fn direction_rows(&mut self, row0: usize, z: &Vector3<f64>, target: &Vector3<f64>, basis: &[Vector3<f64>; 2], own_dir: bool) {
        let nu = target.norm();
        let uh = target / nu;
        let proj = Matrix3::identity() - uh * uh.transpose();
        for (i, e) in basis.iter().enumerate() {
            let row = row0 + i;
            self.r[row] = e.dot(&(z - uh));
            self.angular[row] = true;
            self.dw[row] = z.cross(e);
            if own_dir {
                let du = -(proj * e) / nu;
                for j in 0..3 {
                    self.dtheta[row][3 + j] = du[j];
                }
            }
        }
    }
}

/// Residual rows and local derivatives of one pose of a `kind` block.
pub fn evaluate(kind: Kind, geo: &BlockGeometry, phi: &[f64], frame: &Isometry3<f64>, pose: &PoseRecord) -> Local {
    let p = frame.translation.vector;
    let rot = frame.rotation;
    let z = rot * Vector3::z();
    let own = &geo.own;
    let lever = geo.tool_length;
    match (kind, &pose.measured) {
        (Kind::Pose, Measured::Pose(pm, qm)) => {
            let mut l = Local::new(6, lever);
            l.point_rows(0, &p, pm, false);
            let (s, d) = rotation_error(&rot, qm);
            for i in 0..3 {
                l.r[3 + i] = s[i];
                l.angular[3 + i] = true;
                l.dw[3 + i] = d.row(i).transpose();
            }
            l
        }
        (Kind::Pose5, Measured::Pose5(pm, um)) => {
            let mut l = Local::new(5, lever);
            l.point_rows(0, &p, pm, false);
            l.direction_rows(3, &z, um, &perpendicular_pair(um), false);
            l
        }
        (Kind::Distance | Kind::Ballbar, m) => {
            let mut l = Local::new(1, lever);
            l.set_theta(&own[..4]);
            let c = v3(phi, &own[..3]);
            let v = p - c;
            let d = v.norm().max(f64::MIN_POSITIVE);
            let reading = if let Measured::Distance(dm) = m { *dm } else { 0.0 };
            l.r[0] = d - phi[own[3]] - reading;
            l.dp[0] = v / d;
            for j in 0..3 {
                l.dtheta[0][j] = -v[j] / d;
            }
            l.dtheta[0][3] = -1.0;
            l
        }
        (Kind::Plane, Measured::Plane(id)) => {
            let mut l = Local::new(1, lever);
            let k = geo.planes.iter().position(|x| x == id).unwrap_or(0);
            let idx = &own[4 * k..4 * k + 4];
            l.set_theta(idx);
            let n = v3(phi, &idx[..3]);
            let nn = n.norm().max(f64::MIN_POSITIVE);
            let nh = n / nn;
            l.r[0] = nh.dot(&p) - phi[idx[3]];
            l.dp[0] = nh;
            let dn = (p - nh * nh.dot(&p)) / nn;
            for j in 0..3 {
                l.dtheta[0][j] = dn[j];
            }
            l.dtheta[0][3] = -1.0;
            l
        }
        (Kind::Line, _) => {
            let mut l = Local::new(2, lever);
            l.set_theta(&own[..6]);
            l.line_rows(0, &p, &v3(phi, &own[..3]), &v3(phi, &own[3..6]), &geo.basis);
            l
        }
        (Kind::Point, _) => {
            let mut l = Local::new(3, lever);
            l.set_theta(&own[..3]);
            l.point_rows(0, &p, &v3(phi, &own[..3]), true);
            l
        }
        (Kind::LineOrientation | Kind::Hinge, _) => {
            let rows = if kind == Kind::Hinge { 5 } else { 4 };
            let mut l = Local::new(rows, lever);
            l.set_theta(&own[..6]);
            let (c, u) = (v3(phi, &own[..3]), v3(phi, &own[3..6]));
            l.line_rows(0, &p, &c, &u, &geo.basis);
            l.direction_rows(2, &z, &u, &geo.basis, true);
            if kind == Kind::Hinge {
                let nu = u.norm();
                let uh = u / nu;
                let v = p - c;
                l.r[4] = v.dot(&uh);
                l.dp[4] = uh;
                let du = (v - uh * v.dot(&uh)) / nu;
                for j in 0..3 {
                    l.dtheta[4][j] = -uh[j];
                    l.dtheta[4][3 + j] = du[j];
                }
            }
            l
        }
        (Kind::Rigid, _) => {
            let mut l = Local::new(6, lever);
            l.set_theta(&own[..6]);
            l.point_rows(0, &p, &v3(phi, &own[..3]), true);
            let (roll, pitch, yaw) = (phi[own[3]], phi[own[4]], phi[own[5]]);
            let rf = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
            let (s, d) = rotation_error(&rot, &rf);
            let e = (rot * rf.inverse()).to_rotation_matrix().into_inner();
            let dmeas = -(Matrix3::identity() * e.trace() - e.transpose()) * 0.5;
            // World angular rates of Rz(yaw) Ry(pitch) Rx(roll) per unit roll, pitch, yaw.
            let rz = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
            let ry = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), pitch);
            let rates = [rz * ry * Vector3::x(), rz * Vector3::y(), Vector3::z()];
            for i in 0..3 {
                l.r[3 + i] = s[i];
                l.angular[3 + i] = true;
                l.dw[3 + i] = d.row(i).transpose();
                for (j, w) in rates.iter().enumerate() {
                    l.dtheta[3 + i][3 + j] = (dmeas.row(i) * w)[0];
                }
            }
            l
        }
        (Kind::Theodolite, Measured::Angles(pan_m, tilt_m)) => {
            let mut l = Local::new(2, p.norm());
            let rho2 = p.x * p.x + p.y * p.y;
            let rho = rho2.sqrt().max(f64::MIN_POSITIVE);
            let r2 = (rho2 + p.z * p.z).max(f64::MIN_POSITIVE);
            let pan = p.y.atan2(p.x);
            let tilt = p.z.atan2(rho);
            let mut dpan = pan - pan_m;
            dpan -= (dpan / std::f64::consts::TAU).round() * std::f64::consts::TAU;
            l.r[0] = dpan;
            l.r[1] = tilt - tilt_m;
            l.angular = [true; MAX_ROWS];
            l.dp[0] = Vector3::new(-p.y / rho2.max(f64::MIN_POSITIVE), p.x / rho2.max(f64::MIN_POSITIVE), 0.0);
            l.dp[1] = Vector3::new(-p.x * p.z / (rho * r2), -p.y * p.z / (rho * r2), rho / r2);
            l
        }
        // Position, and any reading that does not match its kind (rejected on input).
        (_, m) => {
            let mut l = Local::new(3, lever);
            let target = m.position().unwrap_or(p);
            l.point_rows(0, &p, &target, false);
            l
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(measured: Measured) -> PoseRecord {
        PoseRecord {
            id: "1".into(),
            line: 2,
            q: vec![],
            measured,
            tool: 0,
            block: 0,
        }
    }

    /// Every kind's local derivatives against central differences in p, ω and θ.
    #[test]
    fn local_derivatives_match_central_differences() {
        let frame = Isometry3::new(Vector3::new(0.4, -0.3, 0.6), Vector3::new(0.3, -0.5, 0.2));
        let phi: Vec<f64> = vec![0.1, 0.2, -0.1, 0.3, -0.4, 0.8, 0.05];
        let own: Vec<usize> = (0..6).collect();
        let geo = BlockGeometry {
            own: own.clone(),
            planes: vec![0],
            basis: perpendicular_pair(&Vector3::new(0.3, -0.4, 0.8).normalize()),
            tool_length: 0.1,
        };
        let geo_d = BlockGeometry {
            own: vec![0, 1, 2, 6],
            ..geo.clone()
        };
        let geo_p = BlockGeometry {
            own: vec![3, 4, 5, 6],
            ..geo.clone()
        };
        let cases: Vec<(Kind, Measured, &BlockGeometry)> = vec![
            (Kind::Position, Measured::Position(Vector3::new(0.1, 0.0, 0.5)), &geo),
            (
                Kind::Pose,
                Measured::Pose(Vector3::new(0.1, 0.0, 0.5), UnitQuaternion::from_euler_angles(0.2, -0.4, 0.3)),
                &geo,
            ),
            (
                Kind::Pose5,
                Measured::Pose5(Vector3::new(0.1, 0.0, 0.5), Vector3::new(0.2, -0.3, 0.9).normalize()),
                &geo,
            ),
            (Kind::Distance, Measured::Distance(0.4), &geo_d),
            (Kind::Ballbar, Measured::Constraint, &geo_d),
            (Kind::Plane, Measured::Plane(0), &geo_p),
            (Kind::Line, Measured::Constraint, &geo),
            (Kind::Point, Measured::Constraint, &geo),
            (Kind::LineOrientation, Measured::Constraint, &geo),
            (Kind::Hinge, Measured::Constraint, &geo),
            (Kind::Rigid, Measured::Constraint, &geo),
            (Kind::Theodolite, Measured::Angles(-0.5, 0.7), &geo),
        ];
        let h = 1e-6;
        for (kind, m, g) in cases {
            let pr = pose(m);
            let l = evaluate(kind, g, &phi, &frame, &pr);
            assert_eq!(l.rows, kind.equations(), "{kind:?}");
            for a in 0..3 {
                let mut d = Vector3::zeros();
                d[a] = h;
                let fp = Isometry3::from_parts((frame.translation.vector + d).into(), frame.rotation);
                let fm = Isometry3::from_parts((frame.translation.vector - d).into(), frame.rotation);
                let wp = Isometry3::from_parts(frame.translation, UnitQuaternion::from_scaled_axis(d) * frame.rotation);
                let wm = Isometry3::from_parts(frame.translation, UnitQuaternion::from_scaled_axis(-d) * frame.rotation);
                let (lp, lm) = (evaluate(kind, g, &phi, &fp, &pr), evaluate(kind, g, &phi, &fm, &pr));
                let (lwp, lwm) = (evaluate(kind, g, &phi, &wp, &pr), evaluate(kind, g, &phi, &wm, &pr));
                for i in 0..l.rows {
                    let fd = (lp.r[i] - lm.r[i]) / (2.0 * h);
                    assert!((fd - l.dp[i][a]).abs() < 1e-7, "{kind:?} row {i} dp{a}: {fd} vs {}", l.dp[i][a]);
                    let fd = (lwp.r[i] - lwm.r[i]) / (2.0 * h);
                    assert!((fd - l.dw[i][a]).abs() < 1e-7, "{kind:?} row {i} dw{a}: {fd} vs {}", l.dw[i][a]);
                }
            }
            for j in 0..l.ntheta {
                let k = l.theta[j];
                let (mut a, mut b) = (phi.clone(), phi.clone());
                a[k] += h;
                b[k] -= h;
                let (la, lb) = (evaluate(kind, g, &a, &frame, &pr), evaluate(kind, g, &b, &frame, &pr));
                for i in 0..l.rows {
                    let fd = (la.r[i] - lb.r[i]) / (2.0 * h);
                    assert!(
                        (fd - l.dtheta[i][j]).abs() < 1e-7,
                        "{kind:?} row {i} theta{j}: {fd} vs {}",
                        l.dtheta[i][j]
                    );
                }
            }
        }
    }
}
