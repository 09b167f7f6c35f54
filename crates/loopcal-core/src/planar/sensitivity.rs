//! Sensitivity of the end point to the six error sources (seed 002, sections 3.2-3.3).
//!
//! - Equation 5: the error each source transmits to the end point alone, e.g.
//!   dx(l1) = dl1 sin(th1 + dth1), dx(th1) = (l1 + dl1)(sin(th1 + dth1) - sin th1), and
//!   for the reflector link dx(th3) = (l3 + dl3)(sin(th3 + dth3) - sin th3).
//! - Equation 7: the local coefficient k(d, x, y) = |dx(d) / dx| against the whole error dx
//!   of equation 3 (likewise for y), at the angles the nominal inverse kinematics gives for
//!   (x, y) (elbow [`Elbow::Positive`], theta3 = 0: the paper's theta3 only orients the
//!   reflector).
//! - Equation 8: the global coefficient K(d), the mean of k over the workspace rectangle,
//!   by the midpoint rule on an n x n grid of cells (cells the arm cannot reach, or where
//!   dx is exactly 0, are left out of the mean).
//! - Equation 9: mu(x) = sum_i K(dx(th_i)) / sum_i K(dx(l_i)), likewise mu(y), over a grid
//!   of length and angle error magnitudes (every dl_i equal, every dth_i equal).
//!
//! Note on equation 7: dx vanishes along curves of the workspace, and the mean of
//! 1/|dx| over a neighbourhood of such a curve diverges (logarithmically), so K and mu
//! depend on the integration grid near those curves: the "peaks and valleys" the paper
//! sees in its Figure 8(b). They are reproduced here as defined.

use rayon::prelude::*;

use super::arm::{Arm, Elbow};

/// The workspace rectangle of equation 8 and its integration grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Workspace {
    /// x_lower, x_upper (m).
    pub x: (f64, f64),
    /// y_lower, y_upper (m).
    pub y: (f64, f64),
    /// Cells per side of the midpoint rule.
    pub cells: usize,
}

impl Workspace {
    /// The paper's workspace, -0.4..0.4 m in x and y (section 3.3), with `cells` per side.
    pub fn paper(cells: usize) -> Self {
        Workspace {
            x: (-0.4, 0.4),
            y: (-0.4, 0.4),
            cells,
        }
    }

    /// Cell centres.
    fn points(&self) -> Vec<[f64; 2]> {
        let n = self.cells.max(1);
        let (dx, dy) = ((self.x.1 - self.x.0) / n as f64, (self.y.1 - self.y.0) / n as f64);
        (0..n * n)
            .map(|k| [self.x.0 + (k % n) as f64 * dx + dx / 2.0, self.y.0 + (k / n) as f64 * dy + dy / 2.0])
            .collect()
    }
}

/// Equation 5's transmitted errors at angles with sines and cosines `sc`, for errors `e`
/// whose angle parts d have sines and versines (sin d, 1 - cos d) `sdc`: row 0 holds dx(l1), dx(l2), dx(l3),
/// dx(th1), dx(th2), dx(th3), row 1 the same for y; and equation 3's whole error (dx, dy).
fn transmitted(lengths: [f64; 3], sc: &[(f64, f64); 3], e: &[f64; 6], sdc: &[(f64, f64); 3]) -> ([[f64; 6]; 2], [f64; 2]) {
    let mut t = [[0.0; 6]; 2];
    let mut total = [0.0; 2];
    for i in 0..3 {
        let (s, c) = sc[i];
        let (sd, vd) = sdc[i];
        // sin(a + d) - sin a and cos(a + d) - cos a without cancellation (vd = 1 - cos d).
        let (ds, dc) = (c * sd - s * vd, -s * sd - c * vd);
        let (sa, ca) = (s + ds, c + dc);
        let l = lengths[i] + e[i];
        t[0][i] = e[i] * sa;
        t[1][i] = e[i] * ca;
        t[0][3 + i] = l * ds;
        t[1][3 + i] = l * dc;
        total[0] += e[i] * sa + lengths[i] * ds;
        total[1] += e[i] * ca + lengths[i] * dc;
    }
    (t, total)
}

/// (sin d, 1 - cos d) of the three angle errors d.
fn angle_terms(e: &[f64; 6]) -> [(f64, f64); 3] {
    [3, 4, 5].map(|i| (e[i].sin(), 2.0 * (e[i] / 2.0).sin().powi(2)))
}

/// Equation 5 at the commanded angles `th` for the error sources `e` (see
/// [`super::ERROR_NAMES`]): the transmitted errors (row 0: x, row 1: y) and equation 3's
/// whole error.
pub fn local_errors(lengths: [f64; 3], th: [f64; 3], e: &[f64; 6]) -> ([[f64; 6]; 2], [f64; 2]) {
    let sc = th.map(|a| a.sin_cos());
    let sdc = angle_terms(e);
    transmitted(lengths, &sc, e, &sdc)
}

/// Equation 7: the local coefficients |dx(d) / dx| (row 0) and |dy(d) / dy| (row 1) at
/// the angles `th`; non-finite where the whole error is exactly zero.
pub fn local_coefficients(lengths: [f64; 3], th: [f64; 3], e: &[f64; 6]) -> [[f64; 6]; 2] {
    let (t, total) = local_errors(lengths, th, e);
    let mut k = [[0.0; 6]; 2];
    for r in 0..2 {
        for i in 0..6 {
            k[r][i] = (t[r][i] / total[r]).abs();
        }
    }
    k
}

/// Sines and cosines of the nominal angles at each reachable cell centre.
fn reachable_angles(lengths: [f64; 3], ws: &Workspace) -> Vec<[(f64, f64); 3]> {
    let arm = Arm::nominal(lengths);
    ws.points()
        .into_iter()
        .filter_map(|p| arm.ik(p, Elbow::Positive, 0.0).ok())
        .map(|th| th.map(|a| a.sin_cos()))
        .collect()
}

/// Mean of the local coefficients over the cells (equation 8).
fn mean_coefficients(lengths: [f64; 3], cells: &[[(f64, f64); 3]], e: &[f64; 6]) -> [[f64; 6]; 2] {
    let sdc = angle_terms(e);
    let mut sum = [[0.0; 6]; 2];
    let mut count = [0usize; 2];
    for sc in cells {
        let (t, total) = transmitted(lengths, sc, e, &sdc);
        for r in 0..2 {
            if total[r] == 0.0 || !total[r].is_finite() {
                continue;
            }
            count[r] += 1;
            for i in 0..6 {
                sum[r][i] += (t[r][i] / total[r]).abs();
            }
        }
    }
    for r in 0..2 {
        for v in sum[r].iter_mut() {
            *v = if count[r] > 0 { *v / count[r] as f64 } else { f64::NAN };
        }
    }
    sum
}

/// Equation 8: the global coefficients K of the six sources (row 0 for x, row 1 for y)
/// for the error magnitudes `e` over the workspace `ws` of the nominal arm `lengths`.
pub fn global_coefficients(lengths: [f64; 3], ws: &Workspace, e: &[f64; 6]) -> [[f64; 6]; 2] {
    mean_coefficients(lengths, &reachable_angles(lengths, ws), e)
}

/// Equation 9 from the global coefficients: (mu(x), mu(y)).
pub fn mu(k: &[[f64; 6]; 2]) -> [f64; 2] {
    [0, 1].map(|r| (k[r][3] + k[r][4] + k[r][5]) / (k[r][0] + k[r][1] + k[r][2]))
}

/// The ratios mu over a grid of magnitudes: `mu_x[i * dth.len() + j]` is mu(x) for the
/// length error `dl[i]` and the angle error `dth[j]`.
#[derive(Debug, Clone, PartialEq)]
pub struct MuGrid {
    /// Length error magnitudes (m), one per row.
    pub dl: Vec<f64>,
    /// Angle error magnitudes (rad), one per column.
    pub dth: Vec<f64>,
    /// mu(x), row-major.
    pub mu_x: Vec<f64>,
    /// mu(y), row-major.
    pub mu_y: Vec<f64>,
}

/// `count` evenly spaced values from `lo` to `hi` (both included).
pub fn linspace(lo: f64, hi: f64, count: usize) -> Vec<f64> {
    match count {
        0 => Vec::new(),
        1 => vec![lo],
        _ => (0..count).map(|i| lo + (hi - lo) * i as f64 / (count - 1) as f64).collect(),
    }
}

/// Equation 9 over every (dl, dth) pair of `dl` x `dth` (the paper: 500 x 500 over
/// 0.0001-0.002 m and 0.001-0.02 rad), in parallel over the rows; `row_done` is called
/// after each row (a progress hook, from any thread).
pub fn mu_grid(lengths: [f64; 3], ws: &Workspace, dl: &[f64], dth: &[f64], row_done: &(dyn Fn() + Sync)) -> MuGrid {
    let cells = reachable_angles(lengths, ws);
    let rows: Vec<Vec<[f64; 2]>> = dl
        .par_iter()
        .map(|&l| {
            let row = dth
                .iter()
                .map(|&a| mu(&mean_coefficients(lengths, &cells, &[l, l, l, a, a, a])))
                .collect();
            row_done();
            row
        })
        .collect();
    MuGrid {
        dl: dl.to_vec(),
        dth: dth.to_vec(),
        mu_x: rows.iter().flatten().map(|m| m[0]).collect(),
        mu_y: rows.iter().flatten().map(|m| m[1]).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const L: [f64; 3] = [0.3, 0.3, 0.0];

    #[test]
    #[allow(clippy::needless_range_loop)]
    fn transmitted_errors_are_equation_5_and_first_order_jacobian() {
        let th = [0.7, -1.2, 0.4];
        let e = [1e-3, -2e-3, 5e-4, 1e-6, -2e-6, 3e-6];
        let (t, total) = local_errors(L, th, &e);
        // Length terms exactly as written.
        assert!((t[0][0] - 1e-3 * (0.7f64 + 1e-6).sin()).abs() < 1e-18);
        assert!((t[1][1] + 2e-3 * (-1.2f64 - 2e-6).cos()).abs() < 1e-18);
        // Angle terms: the Jacobian column times dth to second order.
        let arm = Arm::with_errors(L, [e[0], e[1], e[2], 0.0, 0.0, 0.0]);
        let j = arm.error_jacobian(th);
        for i in 0..3 {
            for r in 0..2 {
                assert!((t[r][3 + i] - j[r][3 + i] * e[3 + i]).abs() < 1e-11, "{r} {i}");
            }
        }
        // The whole error is equation 3.
        let full = Arm::with_errors(L, e).error(th);
        assert!((total[0] - full[0]).abs() < 1e-15 && (total[1] - full[1]).abs() < 1e-15);
    }

    #[test]
    #[allow(clippy::needless_range_loop)]
    fn a_single_source_has_global_coefficient_one() {
        let ws = Workspace::paper(40);
        let k = global_coefficients(L, &ws, &[1e-3, 0.0, 0.0, 0.0, 0.0, 0.0]);
        for r in 0..2 {
            assert!((k[r][0] - 1.0).abs() < 1e-12, "{:?}", k[r]);
            assert!(k[r][1..].iter().all(|v| *v == 0.0), "{:?}", k[r]);
        }
        let k = global_coefficients(L, &ws, &[0.0, 0.0, 0.0, 0.0, 0.01, 0.0]);
        assert!((k[0][4] - 1.0).abs() < 1e-12 && (k[1][4] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn mu_grid_matches_direct_evaluation_and_is_scale_free_at_first_order() {
        let ws = Workspace::paper(24);
        let dl = linspace(1e-4, 2e-3, 4);
        let dth = linspace(1e-3, 2e-2, 3);
        let calls = std::sync::atomic::AtomicUsize::new(0);
        let g = mu_grid(L, &ws, &dl, &dth, &|| {
            calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        });
        assert_eq!(calls.into_inner(), 4);
        assert_eq!(g.mu_x.len(), 12);
        let direct = mu(&global_coefficients(L, &ws, &[dl[2], dl[2], dl[2], dth[1], dth[1], dth[1]]));
        assert_eq!(g.mu_x[2 * 3 + 1], direct[0]);
        assert_eq!(g.mu_y[2 * 3 + 1], direct[1]);
        // To first order every transmitted error is linear in its magnitude, so mu depends
        // on dth / dl only.
        let small = mu(&global_coefficients(L, &ws, &[1e-7, 1e-7, 1e-7, 1e-6, 1e-6, 1e-6]));
        let smaller = mu(&global_coefficients(L, &ws, &[1e-9, 1e-9, 1e-9, 1e-8, 1e-8, 1e-8]));
        for r in 0..2 {
            assert!((small[r] / smaller[r] - 1.0).abs() < 1e-3, "{small:?} {smaller:?}");
        }
        // Larger angle errors weigh more (the paper's Figure 8 trend).
        assert!(g.mu_x[2] > g.mu_x[0] && g.mu_x[2] > g.mu_x[3 * 3 + 2]);
    }
}
