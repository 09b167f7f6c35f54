//! The arm's Jacobian measured at one configuration (seed 003, section 2), and the screw
//! axes in its columns.
//!
//! Statics (`wrench` data): tau_i = J^T w_i + g with g the unknown gravity torque, constant
//! at the configuration. With r = min(n, 6) the number of independent wrenches the joints
//! can generate, the wrenches span an r-dimensional subspace S (all of wrench space for 6 or
//! more joints; the range of J for 5 or fewer, section 2.2, where the pseudoinverse solution
//! keeps J's columns in S). S is estimated from the wrenches whitened by their noise and
//! centred (SVD, rank r, refused when its condition exceeds [`MAX_CONDITION`]); with B a
//! basis of S, J_k = B c_k, and per joint k the rows tau_ik = c_k . (B^T w_i) + g_k are
//! solved by least squares, which eliminates gravity as the paper's ± differences do, for
//! any set of applications. A redundant arm's torques then lie in an r-dimensional subspace
//! too (section 2.3): the joints that take part in its null direction are the ones that
//! can serve as the dependent torque, found from the data.
//!
//! Velocities (`twist` data): [v; w]_i = J qd_i, per twist component a least-squares row
//! of J from the joint rates (no constant term).
//!
//! The regressors (wrenches, rates) are noisy too, so plain least squares would shrink J
//! towards zero (attenuation bias); corrected least squares subtracts their known noise
//! from the normal equations, (A^T A - m Σ_a)^-1 A^T y (Fuller, "Measurement error models",
//! 1987, section 2.2), unbiased to first order.
//!
//! Uncertainty: every input value's stated noise (each torque, wrench component, rate and
//! twist component of every row) propagated to first order through the whole estimate
//! ([`Measured::inputs`]): in closed form where the estimate is a corrected least squares
//! on fixed regressors, by central differences for the wrenches of 5 or fewer joints (their
//! subspace moves with them, and its uncertainty dominates there); the correlation of the
//! columns through shared wrench noise is included either way.
//!
//! Axes: for a revolute joint the column is [w_k × (o - p_k); w_k] at the sensor origin o
//! = 0, so the direction is w_k / |w_k| and the axis point nearest the origin is
//! w_k × v_k / |w_k|²; for a prismatic joint [d_k; 0] gives the direction only.

use nalgebra::{DMatrix, DVector, Matrix6, Vector3, Vector6};

use crate::model::axes::JointAxis;
use crate::model::JointType;

/// Largest condition number accepted of the whitened, centred wrenches (or joint rates)
/// over the subspace they must span.
pub const MAX_CONDITION: f64 = 1e6;

/// A measured Jacobian.
#[derive(Debug, Clone)]
pub struct Measured {
    /// J (6 x n): rows vx, vy, vz, wx, wy, wz of the endpoint twist per unit joint rate.
    pub j: DMatrix<f64>,
    /// Covariance of each column of J.
    pub column_covariance: Vec<Matrix6<f64>>,
    /// The gravity torque estimated at the configuration (statics only).
    pub gravity: Option<DVector<f64>>,
    /// RMS residual of the rows (N m for torques; m/s and rad/s for twists).
    pub rms: f64,
    /// Dimension of the wrench (or rate) subspace used.
    pub rank: usize,
    /// Its condition number.
    pub condition: f64,
    /// For redundant arms (statics): the unit null direction of the torques, per joint.
    pub dependent: Option<DVector<f64>>,
    /// Per noisy input value: dJ/dx and the value's standard deviation (first-order
    /// propagation: cov(vec J) = sum dJ dJ^T sigma²).
    pub inputs: Vec<(DMatrix<f64>, f64)>,
}

/// Rows of one configuration: per-joint values (torques or rates) and six components
/// (wrench or twist).
pub type Rows = [(DVector<f64>, Vector6<f64>)];

/// How the estimate moves with its inputs where that is closed-form: the corrected least
/// squares x = G^-1 A^T y (G = A^T A - m Σ_a) has dx/dy_i = G^-1 a_i and, for a regressor
/// entry A_il, dx = G^-1 (e_l r_i - a_i x_l) (r = y - A x).
struct Sensitivity {
    /// G^-1 A^T ((p x m), p unknowns per least-squares problem).
    solve: DMatrix<f64>,
    /// G^-1 (p x p).
    ginv: DMatrix<f64>,
    /// A (m x p).
    a: DMatrix<f64>,
    /// Solutions x (p) and residuals r (m), one per least-squares problem.
    solutions: Vec<(DVector<f64>, DVector<f64>)>,
    /// Statics: the map B (6 x r) from coefficients to J's columns, when the regressors are
    /// a fixed linear image of the wrenches (r = 6: J does not depend on the basis of S);
    /// velocities: `None`.
    map: Option<DMatrix<f64>>,
    /// Statics with fewer than 6 joints: the wrench subspace moves with the wrenches, so
    /// their derivatives are taken by differences.
    wrench_by_differences: bool,
}

impl Sensitivity {
    /// dx for a unit change of regressor A_il, for every problem.
    fn regressor(&self, i: usize, by: &DVector<f64>) -> Vec<DVector<f64>> {
        // dA = e_i by^T: dx = G^-1 (by r_i - a_i (by . x)).
        let a_i = self.a.row(i).transpose();
        self.solutions
            .iter()
            .map(|(x, r)| &self.ginv * (by * r[i] - &a_i * by.dot(x)))
            .collect()
    }

    /// dJ / d(input c of row i) in closed form, or `None` where it is taken by differences:
    /// statics inputs are the n torques then the 6 wrench components, velocities the n rates
    /// then the 6 twist components.
    fn derivative(&self, i: usize, c: usize, n: usize) -> Option<DMatrix<f64>> {
        let mut dj = DMatrix::zeros(6, n);
        match &self.map {
            Some(map) => {
                let r = map.ncols();
                if c < n {
                    // Torque tau_ic: the right-hand side of joint c's problem.
                    let dx = self.solve.column(i).rows(0, r).into_owned();
                    dj.set_column(c, &(map * dx));
                } else {
                    if self.wrench_by_differences {
                        return None;
                    }
                    // Wrench component l: z_i = B^T w_i moves by B[l, :].
                    let mut by = DVector::zeros(r + 1);
                    by.rows_mut(0, r).copy_from(&map.row(c - n).transpose());
                    for (k, dx) in self.regressor(i, &by).iter().enumerate() {
                        dj.set_column(k, &(map * dx.rows(0, r)));
                    }
                }
            }
            None => {
                if c < n {
                    // Rate qd_ic: regressor A_ic of every twist component's row.
                    let by = DVector::from_fn(n, |k, _| if k == c { 1.0 } else { 0.0 });
                    for (l, dx) in self.regressor(i, &by).iter().enumerate() {
                        dj.set_row(l, &dx.transpose());
                    }
                } else {
                    // Twist component l: the right-hand side of row l.
                    dj.set_row(c - n, &self.solve.column(i).transpose());
                }
            }
        }
        Some(dj)
    }
}

/// An estimate with its closed-form sensitivity.
type Estimate = Result<(Measured, Sensitivity), MeasureError>;

/// dJ/dx of input `c` of row `i` by central differences of `estimate` (step `h`).
fn difference<F>(rows: &Rows, i: usize, c: usize, h: f64, estimate: &F) -> Result<DMatrix<f64>, MeasureError>
where
    F: Fn(&Rows) -> Estimate,
{
    let n = rows[i].0.len();
    let shifted = |by: f64| {
        let mut r = rows.to_vec();
        if c < n {
            r[i].0[c] += by;
        } else {
            r[i].1[c - n] += by;
        }
        estimate(&r).map(|m| m.0.j)
    };
    Ok((shifted(h)? - shifted(-h)?) / (2.0 * h))
}

/// `estimate` on `rows` with each input value's derivative dJ/dx (closed-form where
/// [`Sensitivity`] has it, else central differences with steps of 1e-3 sigma), and the
/// column covariances from them.
fn with_inputs<F>(rows: &Rows, sigma_joint: &[f64], sigma_six: &Vector6<f64>, estimate: F) -> Result<Measured, MeasureError>
where
    F: Fn(&Rows) -> Estimate,
{
    let (mut out, sensitivity) = estimate(rows)?;
    let n = out.j.ncols();
    let mut inputs = Vec::new();
    for i in 0..rows.len() {
        for c in 0..n + 6 {
            let sigma = if c < n {
                sigma_joint.get(c).copied().unwrap_or(0.0)
            } else {
                sigma_six[c - n]
            };
            if sigma <= 0.0 {
                continue;
            }
            let d = match sensitivity.derivative(i, c, n) {
                Some(d) => d,
                None => difference(rows, i, c, 1e-3 * sigma, &estimate)?,
            };
            inputs.push((d, sigma));
        }
    }
    out.column_covariance = (0..n)
        .map(|k| {
            inputs.iter().fold(Matrix6::zeros(), |acc, (d, s)| {
                let v = Vector6::from_column_slice(d.column(k).as_slice());
                acc + v * v.transpose() * (s * s)
            })
        })
        .collect();
    out.inputs = inputs;
    Ok(out)
}

/// Why a configuration's Jacobian cannot be measured.
#[derive(Debug, Clone, PartialEq)]
pub enum MeasureError {
    /// Fewer rows than unknowns per joint (or twist component).
    TooFew {
        /// Rows given.
        rows: usize,
        /// Rows needed.
        need: usize,
    },
    /// The wrenches (or rates) do not span the subspace they must.
    Singular {
        /// Dimension needed.
        need: usize,
        /// Singular values of the whitened, centred wrenches (largest first).
        singular_values: Vec<f64>,
    },
}

impl std::fmt::Display for MeasureError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            MeasureError::TooFew { rows, need } => write!(f, "{rows} rows, but at least {need} are needed (independent applications, plus one for gravity)"),
            MeasureError::Singular { need, singular_values } => write!(
                f,
                "the applied wrenches (or rates) do not span the {need} independent directions needed: singular values {} (condition above {MAX_CONDITION:.0e}); the configuration is singular or the applications repeat each other",
                singular_values.iter().map(|s| format!("{s:.3e}")).collect::<Vec<_>>().join(", ")
            ),
        }
    }
}

/// An orthonormal basis (columns) of the `r` leading left singular vectors of `m`, with all
/// singular values, checked for the condition over those `r`.
fn leading(m: &DMatrix<f64>, r: usize) -> Result<(DMatrix<f64>, Vec<f64>), MeasureError> {
    let svd = m.clone().svd(true, false);
    let u = svd.u.ok_or(MeasureError::Singular {
        need: r,
        singular_values: vec![],
    })?;
    let mut order: Vec<usize> = (0..svd.singular_values.len()).collect();
    order.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]));
    let sv: Vec<f64> = order.iter().map(|&i| svd.singular_values[i]).collect();
    if sv.len() < r || !(sv[r - 1] > 0.0 && sv[0] / sv[r - 1] <= MAX_CONDITION) {
        return Err(MeasureError::Singular {
            need: r,
            singular_values: sv,
        });
    }
    let basis = DMatrix::from_fn(m.nrows(), r, |i, c| u[(i, order[c])]);
    Ok((basis, sv))
}

/// The Jacobian from rows (torques tau_i, wrench w_i) at one configuration (module
/// documentation); `sigma_w` per wrench component (N, N, N, N m, N m, N m).
pub fn from_wrenches(rows: &Rows, sigma_tau: f64, sigma_w: &Vector6<f64>) -> Result<Measured, MeasureError> {
    let n = rows.first().map_or(0, |r| r.0.len());
    with_inputs(rows, &vec![sigma_tau; n], sigma_w, |r| estimate_wrenches(r, sigma_tau, sigma_w))
}

/// The estimate of [`from_wrenches`], with the analytic column covariance of fixed
/// regressors.
fn estimate_wrenches(rows: &Rows, sigma_tau: f64, sigma_w: &Vector6<f64>) -> Estimate {
    let m = rows.len();
    let n = rows.first().map_or(0, |r| r.0.len());
    let r = n.min(6);
    if m < r + 1 {
        return Err(MeasureError::TooFew { rows: m, need: r + 1 });
    }
    let scale = sigma_w.map(|s| if s > 0.0 { s } else { 1.0 });
    let mean = rows.iter().map(|x| x.1).sum::<Vector6<f64>>() / m as f64;
    let centred = DMatrix::from_fn(6, m, |i, c| (rows[c].1[i] - mean[i]) / scale[i]);
    let (u, sv) = leading(&centred, r)?;
    // The wrench subspace S = D S~ (D = diag(sigma_w), S~ = span(U) of the whitened
    // wrenches); J_k = D U c_k lies in it, and J_k^T w = c_k . z with z = U^T D w.
    let map = DMatrix::from_fn(6, r, |i, c| scale[i] * u[(i, c)]);
    let z: Vec<DVector<f64>> = rows
        .iter()
        .map(|x| map.transpose() * DVector::from_column_slice(x.1.as_slice()))
        .collect();
    let a = DMatrix::from_fn(m, r + 1, |i, c| if c < r { z[i][c] } else { 1.0 });
    let sigma_w2 = Matrix6::from_diagonal(&sigma_w.map(|s| s * s));
    // Corrected least squares: the regressors' own noise (Σ_z = map^T Σ_w map per row)
    // removed from A^T A, which takes out the attenuation bias of errors in variables.
    let sw = DMatrix::from_fn(6, 6, |i, l| sigma_w2[(i, l)]);
    let sigma_z = map.transpose() * sw * &map;
    let mut gram = a.transpose() * &a;
    gram.view_mut((0, 0), (r, r)).zip_apply(&sigma_z, |g, s| *g -= m as f64 * s);
    let ata_inv = gram.try_inverse().ok_or(MeasureError::Singular {
        need: r,
        singular_values: sv.clone(),
    })?;
    let solve = &ata_inv * a.transpose();
    let mut j = DMatrix::zeros(6, n);
    let mut gravity = DVector::zeros(n);
    let mut column_covariance = Vec::with_capacity(n);
    let mut solutions = Vec::with_capacity(n);
    let mut ss = 0.0;
    for k in 0..n {
        let y = DVector::from_fn(m, |i, _| rows[i].0[k]);
        let x = &solve * &y;
        let c = x.rows(0, r).into_owned();
        let jk = &map * &c;
        let res = &y - &a * &x;
        ss += res.norm_squared();
        let jk6 = Vector6::from_column_slice(jk.as_slice());
        let s2 = sigma_tau * sigma_tau + (jk6.transpose() * sigma_w2 * jk6)[0];
        let cov_c = ata_inv.view((0, 0), (r, r)) * s2;
        let cov = &map * cov_c * map.transpose();
        column_covariance.push(Matrix6::from_fn(|i, l| cov[(i, l)]));
        j.set_column(k, &jk);
        gravity[k] = x[r];
        solutions.push((x, res));
    }
    // A redundant arm's torques: their null direction (minus gravity).
    let dependent = (n > 6).then(|| {
        let tmean = rows.iter().map(|x| x.0.clone()).fold(DVector::zeros(n), |a, b| a + b) / m as f64;
        let t = DMatrix::from_fn(n, m, |i, c| rows[c].0[i] - tmean[i]);
        let svd = t.svd(true, false);
        let u = svd.u.unwrap_or_else(|| DMatrix::identity(n, n));
        let (imin, _) = svd
            .singular_values
            .iter()
            .enumerate()
            .fold((0, f64::INFINITY), |acc, (i, &s)| if s < acc.1 { (i, s) } else { acc });
        u.column(imin).into_owned()
    });
    let measured = Measured {
        j,
        column_covariance,
        gravity: Some(gravity),
        rms: (ss / (m * n).max(1) as f64).sqrt(),
        rank: r,
        condition: sv[0] / sv[r - 1],
        dependent,
        inputs: Vec::new(),
    };
    let sensitivity = Sensitivity {
        solve,
        ginv: ata_inv,
        a,
        solutions,
        map: Some(map),
        wrench_by_differences: r < 6,
    };
    Ok((measured, sensitivity))
}

/// The Jacobian from rows (joint rates qd_i, twist t_i) at one configuration (module
/// documentation); `sigma_t` per twist component, `sigma_qd` per joint.
pub fn from_twists(rows: &Rows, sigma_qd: &[f64], sigma_t: &Vector6<f64>) -> Result<Measured, MeasureError> {
    with_inputs(rows, sigma_qd, sigma_t, |r| estimate_twists(r, sigma_qd, sigma_t))
}

/// The estimate of [`from_twists`].
fn estimate_twists(rows: &Rows, sigma_qd: &[f64], sigma_t: &Vector6<f64>) -> Estimate {
    let m = rows.len();
    let n = rows.first().map_or(0, |r| r.0.len());
    if m < n {
        return Err(MeasureError::TooFew { rows: m, need: n });
    }
    let scale: Vec<f64> = (0..n)
        .map(|k| sigma_qd.get(k).copied().filter(|s| *s > 0.0).unwrap_or(1.0))
        .collect();
    let whitened = DMatrix::from_fn(n, m, |i, c| rows[c].0[i] / scale[i]);
    let (_, sv) = leading(&whitened, n)?;
    let a = DMatrix::from_fn(m, n, |i, c| rows[i].0[c]);
    // Corrected least squares (see [`from_wrenches`]): the rates' noise out of A^T A.
    let mut gram = a.transpose() * &a;
    for k in 0..n {
        gram[(k, k)] -= m as f64 * sigma_qd.get(k).copied().unwrap_or(0.0).powi(2);
    }
    let ata_inv = gram.try_inverse().ok_or(MeasureError::Singular {
        need: n,
        singular_values: sv.clone(),
    })?;
    let solve = &ata_inv * a.transpose();
    let mut j = DMatrix::zeros(6, n);
    let mut var = DMatrix::zeros(6, n);
    let mut solutions = Vec::with_capacity(6);
    let mut ss = 0.0;
    for l in 0..6 {
        let y = DVector::from_fn(m, |i, _| rows[i].1[l]);
        let x = &solve * &y;
        let res = &y - &a * &x;
        ss += res.norm_squared();
        let s2 = sigma_t[l] * sigma_t[l]
            + (0..n)
                .map(|k| (x[k] * sigma_qd.get(k).copied().unwrap_or(0.0)).powi(2))
                .sum::<f64>();
        for k in 0..n {
            j[(l, k)] = x[k];
            var[(l, k)] = s2 * ata_inv[(k, k)];
        }
        solutions.push((x, res));
    }
    let column_covariance = (0..n)
        .map(|k| Matrix6::from_diagonal(&Vector6::from_fn(|l, _| var[(l, k)])))
        .collect();
    let measured = Measured {
        j,
        column_covariance,
        gravity: None,
        rms: (ss / (6 * m).max(1) as f64).sqrt(),
        rank: n,
        condition: sv[0] / sv[n - 1],
        dependent: None,
        inputs: Vec::new(),
    };
    let sensitivity = Sensitivity {
        solve,
        ginv: ata_inv,
        a,
        solutions,
        map: None,
        wrench_by_differences: false,
    };
    Ok((measured, sensitivity))
}

/// The joint axis in column `c` of a Jacobian at the sensor origin (module documentation),
/// in the sensor frame; `None` for a zero column.
pub fn axis_of_column(c: &Vector6<f64>, joint_type: JointType) -> Option<JointAxis> {
    let v = Vector3::new(c[0], c[1], c[2]);
    let w = Vector3::new(c[3], c[4], c[5]);
    match joint_type {
        JointType::Revolute => {
            let ww = w.norm_squared();
            (ww > 0.0).then(|| JointAxis {
                direction: w / ww.sqrt(),
                point: w.cross(&v) / ww,
                joint_type,
            })
        }
        JointType::Prismatic => v.try_normalize(0.0).map(|d| JointAxis {
            direction: d,
            point: Vector3::zeros(),
            joint_type,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    /// A random Jacobian of revolute joints at the origin: columns [w × (0 - p); w].
    fn random_jacobian(n: usize, rng: &mut ChaCha8Rng) -> DMatrix<f64> {
        let mut j = DMatrix::zeros(6, n);
        for k in 0..n {
            let w = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            )
            .normalize();
            let p = Vector3::new(
                rng.random_range(-0.5..0.5),
                rng.random_range(-0.5..0.5),
                rng.random_range(-0.5..0.5),
            );
            let v = w.cross(&(-p));
            for i in 0..3 {
                j[(i, k)] = v[i];
                j[(3 + i, k)] = w[i];
            }
        }
        j
    }

    /// The wrenches a configuration produces: ± unit torques per joint through the
    /// pseudoinverse for n <= 6 (section 2.2), ± unit wrench directions for n > 6; with
    /// gravity g added and noise.
    fn wrench_rows(j: &DMatrix<f64>, g: &DVector<f64>, noise: (f64, f64, f64), rng: &mut ChaCha8Rng) -> Vec<(DVector<f64>, Vector6<f64>)> {
        let n = j.ncols();
        let mut g01 = || -> f64 { StandardNormal.sample(&mut *rng) };
        let mut rows = Vec::new();
        let jt = j.transpose();
        let applications: Vec<Vector6<f64>> = if n <= 6 {
            let pinv = jt.clone().pseudo_inverse(1e-12).unwrap();
            (0..n)
                .flat_map(|k| {
                    let mut t = DVector::zeros(n);
                    t[k] = 20.0;
                    let w = &pinv * &t;
                    let w = Vector6::from_column_slice(w.as_slice());
                    [w, -w]
                })
                .collect()
        } else {
            (0..6)
                .flat_map(|i| {
                    let mut w = Vector6::zeros();
                    w[i] = if i < 3 { 50.0 } else { 10.0 };
                    [w, -w]
                })
                .collect()
        };
        for w in applications {
            let t = &jt * DVector::from_column_slice(w.as_slice()) + g;
            let t = t.map(|v| v + noise.0 * g01());
            let wn = Vector6::from_fn(|i, _| w[i] + if i < 3 { noise.1 } else { noise.2 } * g01());
            rows.push((t, wn));
        }
        rows
    }

    /// Noise-free data give the exact Jacobian and the exact axes, for 5, 6 and 7 joints
    /// (and, in the noise-free case, the corrected least squares is plain least squares).
    #[test]
    fn noise_free_wrenches_give_the_exact_jacobian() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for n in [5, 6, 7] {
            let j = random_jacobian(n, &mut rng);
            let g = DVector::from_fn(n, |k, _| 3.0 * k as f64 - 4.0);
            let rows = wrench_rows(&j, &g, (0.0, 0.0, 0.0), &mut rng);
            // Noise-free regressors: nothing to correct.
            let m = from_wrenches(&rows, 0.05, &Vector6::zeros()).unwrap();
            assert!((&m.j - &j).norm() < 1e-9, "{n} joints: {}", (&m.j - &j).norm());
            assert!((m.gravity.as_ref().unwrap() - &g).norm() < 1e-9);
            for k in 0..n {
                let c = Vector6::from_column_slice(j.column(k).as_slice());
                let a = axis_of_column(&Vector6::from_column_slice(m.j.column(k).as_slice()), JointType::Revolute).unwrap();
                let t = axis_of_column(&c, JointType::Revolute).unwrap();
                assert!((a.direction - t.direction).norm() < 1e-9 && (a.point - t.point).norm() < 1e-9);
            }
            if n == 7 {
                // The torques' null direction is J's: J^T annihilates nothing, but J d = 0.
                let d = m.dependent.unwrap();
                assert!((&j * &d).norm() < 1e-6, "{}", (&j * &d).norm());
            }
        }
    }

    /// The closed-form input derivatives equal central differences of the whole estimate
    /// (torques and wrenches for 6 and 7 joints, rates and twists), to 1e-6 relative (steps
    /// of 0.01 in torques and wrenches of about 1 to 50, 1e-4 in rates below 1: the
    /// differences' own error is below 1e-7).
    #[test]
    fn closed_form_input_derivatives_match_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let sw = Vector6::new(0.5, 0.5, 0.5, 0.05, 0.05, 0.05);
        let check = |rows: &Rows, estimate: &dyn Fn(&Rows) -> Estimate, h: f64, what: &str| {
            let (_, sens) = estimate(rows).unwrap();
            let n = rows[0].0.len();
            let mut compared = 0;
            for i in 0..rows.len() {
                for c in 0..n + 6 {
                    let Some(closed) = sens.derivative(i, c, n) else { continue };
                    let fd = difference(rows, i, c, h, &estimate).unwrap();
                    let scale = fd.norm().max(1e-3);
                    assert!((&closed - &fd).norm() < 1e-6 * scale, "{what} row {i} input {c}: {closed} vs {fd}");
                    compared += 1;
                }
            }
            assert_eq!(compared, rows.len() * (n + 6), "{what}: every input in closed form");
        };
        for n in [6, 7] {
            let j = random_jacobian(n, &mut rng);
            let g = DVector::from_fn(n, |k, _| k as f64 - 2.0);
            let rows = wrench_rows(&j, &g, (0.05, 0.5, 0.05), &mut rng);
            check(&rows, &|r| estimate_wrenches(r, 0.05, &sw), 1e-2, &format!("wrenches, {n} joints"));
        }
        let j = random_jacobian(6, &mut rng);
        let rows: Vec<(DVector<f64>, Vector6<f64>)> = (0..14)
            .map(|_| {
                let qd = DVector::from_fn(6, |_, _| rng.random_range(-1.0..1.0));
                let t = &j * &qd;
                (qd, Vector6::from_fn(|i, _| t[i] + 1e-3 * rng.random_range(-1.0..1.0)))
            })
            .collect();
        let sq = [1e-3; 6];
        check(&rows, &|r| estimate_twists(r, &sq, &Vector6::repeat(1e-4)), 1e-4, "twists");
        // 5 joints: the wrenches move their subspace, taken by differences.
        let j = random_jacobian(5, &mut rng);
        let rows = wrench_rows(&j, &DVector::zeros(5), (0.05, 0.5, 0.05), &mut rng);
        let (_, sens) = estimate_wrenches(&rows, 0.05, &sw).unwrap();
        assert!(sens.derivative(0, 5, 5).is_none() && sens.derivative(0, 0, 5).is_some());
    }

    /// Velocities: noise-free twists give the exact Jacobian.
    #[test]
    fn noise_free_twists_give_the_exact_jacobian() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let j = random_jacobian(6, &mut rng);
        let rows: Vec<(DVector<f64>, Vector6<f64>)> = (0..12)
            .map(|_| {
                let qd = DVector::from_fn(6, |_, _| rng.random_range(-1.0..1.0));
                let t = &j * &qd;
                (qd, Vector6::from_column_slice(t.as_slice()))
            })
            .collect();
        let m = from_twists(&rows, &[0.0; 6], &Vector6::repeat(1e-3)).unwrap();
        assert!((&m.j - &j).norm() < 1e-12);
    }

    /// Noisy wrenches (6 joints, 1 % force sensor noise): over 400 runs each element's scatter
    /// matches the reported standard error (RMS z within 0.85-1.2), and the estimate is not
    /// biased beyond the Monte Carlo error.
    #[test]
    fn reported_standard_errors_match_the_scatter() {
        for n in [6, 5] {
            scatter_matches(n);
        }
    }

    fn scatter_matches(n: usize) {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let j = random_jacobian(n, &mut rng);
        let g = DVector::from_fn(n, |k, _| k as f64);
        let (st, sf, sm) = (0.05, 0.5, 0.05);
        let runs = 400;
        let mut z = vec![Vec::new(); 6 * n];
        for _ in 0..runs {
            let mut rows = wrench_rows(&j, &g, (st, sf, sm), &mut rng);
            rows.extend(wrench_rows(&j, &g, (st, sf, sm), &mut rng));
            let m = from_wrenches(&rows, st, &Vector6::new(sf, sf, sf, sm, sm, sm)).unwrap();
            for k in 0..n {
                for i in 0..6 {
                    z[6 * k + i].push((m.j[(i, k)] - j[(i, k)]) / m.column_covariance[k][(i, i)].sqrt());
                }
            }
        }
        for (e, zs) in z.iter().enumerate() {
            let rms = (zs.iter().map(|v| v * v).sum::<f64>() / zs.len() as f64).sqrt();
            let mean = zs.iter().sum::<f64>() / zs.len() as f64;
            eprintln!("{n} joints, element {e}: z RMS {rms:.3}, mean {mean:+.3}");
            assert!(rms > 0.85 && rms < 1.2, "element {e}: z RMS {rms}");
            assert!(mean.abs() < 4.0 / (runs as f64).sqrt() + 0.05 * rms, "element {e}: bias {mean}");
        }
    }

    /// Too few rows, and wrenches that repeat each other, are refused.
    #[test]
    fn degenerate_wrench_sets_are_refused() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let j = random_jacobian(6, &mut rng);
        let g = DVector::zeros(6);
        let rows = wrench_rows(&j, &g, (0.0, 0.0, 0.0), &mut rng);
        let s = Vector6::repeat(0.1);
        assert!(matches!(
            from_wrenches(&rows[..5], 0.05, &s),
            Err(MeasureError::TooFew { rows: 5, need: 7 })
        ));
        let same: Vec<_> = (0..12).map(|i| rows[i % 2].clone()).collect();
        let e = from_wrenches(&same, 0.05, &s).unwrap_err();
        assert!(matches!(e, MeasureError::Singular { need: 6, .. }), "{e}");
        assert!(e.to_string().contains("singular"));
    }
}
