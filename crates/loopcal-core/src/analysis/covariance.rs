//! Covariance of the estimate and observability figures at the solution.
//!
//! With the whitened Jacobian J of the free parameters at the solution, column-scaled as
//! J_s = J D^-1 (D = column norms) and factored J_s = Q R, the covariance of the
//! estimate is C = s^2 D^-1 (R^T R)^-1 D^-1 = s^2 D^-1 R^-1 R^-T D^-1, where the a
//! posteriori variance factor s^2 = |r|^2 / (m - n) (or 1 when the stated noise is
//! trusted, the a-priori covariance). The singular values of J_s are those of R; the
//! condition number is their ratio, and the observability index O1 of Borm & Menq is
//! (sigma_1 ... sigma_n)^(1/n) / sqrt(m).

use nalgebra::DMatrix;

use super::observability::{self, Indices};

/// Covariance and observability of a solution.
#[derive(Debug, Clone)]
pub struct Covariance {
    /// Covariance of the free parameters (scaled by `variance_factor` if asked).
    pub covariance: DMatrix<f64>,
    /// Standard errors (square roots of the diagonal).
    pub std: Vec<f64>,
    /// A posteriori variance factor |r|^2 / (m - n).
    pub variance_factor: f64,
    /// Degrees of freedom m - n.
    pub dof: usize,
    /// Singular values of the column-scaled Jacobian, largest first.
    pub singular_values: Vec<f64>,
    /// Numerical rank of the scaled Jacobian (singular values above 1e-10 of the largest).
    pub rank: usize,
    /// Ratio of the largest to the smallest singular value.
    pub condition_number: f64,
    /// Observability index O1 (Borm & Menq).
    pub o1: f64,
    /// Every observability index of the scaled Jacobian (O1, O3, O4, O5, D-optimality).
    pub indices: Indices,
}

/// The covariance from a compact form of the whitened Jacobian: `jac` holds, above its
/// last `prior_rows` rows (the priors), any rows with the same Gram matrix as the data
/// rows (the data rows themselves, or their n x n triangular factor R); `m_data` and
/// `data_cost` are the number of data residuals and their sum of squares.
pub fn covariance_parts(jac: &DMatrix<f64>, m_data: usize, data_cost: f64, prior_rows: usize, scale: bool) -> Covariance {
    let (rows, n) = jac.shape();
    let m = m_data + prior_rows;
    let md = m_data;
    let dof = m.saturating_sub(n);
    let d: Vec<f64> = (0..n).map(|c| jac.column(c).norm().max(f64::MIN_POSITIVE)).collect();
    let mut js = jac.clone();
    for (c, dc) in d.iter().enumerate() {
        js.column_mut(c).scale_mut(1.0 / dc);
    }
    let rfac = js.qr().r();
    let svd = rfac.clone().svd(false, false);
    let mut sv: Vec<f64> = svd.singular_values.iter().cloned().collect();
    sv.sort_by(|a, b| b.total_cmp(a));
    let smax = sv.first().cloned().unwrap_or(0.0);
    let rank = sv.iter().filter(|&&s| s > 1e-10 * smax).count();
    let smin = sv.last().cloned().unwrap_or(0.0);
    let condition_number = if smin > 0.0 { smax / smin } else { f64::INFINITY };
    let o1 = if n > 0 && m > 0 {
        (sv.iter().map(|s| s.ln()).sum::<f64>() / n as f64).exp() / (m as f64).sqrt()
    } else {
        0.0
    };
    let indices = observability::indices(&sv, m);
    // R^-1 by back substitution on the identity; C_s = R^-1 R^-T.
    let mut rinv = DMatrix::<f64>::identity(n, n);
    let ok = rfac.solve_upper_triangular_mut(&mut rinv);
    let mut cov = if ok {
        &rinv * rinv.transpose()
    } else {
        DMatrix::from_element(n, n, f64::INFINITY)
    };
    for i in 0..n {
        for j in 0..n {
            cov[(i, j)] /= d[i] * d[j];
        }
    }
    let prior_share: f64 = (rows - prior_rows.min(rows)..rows)
        .map(|row| {
            let g = jac.row(row).transpose();
            (g.transpose() * &cov * &g)[0]
        })
        .sum();
    let dof_eff = md as f64 - (n as f64 - prior_share);
    let variance_factor = if dof_eff > 0.0 { data_cost / dof_eff } else { f64::NAN };
    let factor = if scale && variance_factor.is_finite() {
        variance_factor
    } else {
        1.0
    };
    cov *= factor;
    let std = (0..n).map(|i| cov[(i, i)].max(0.0).sqrt()).collect();
    Covariance {
        covariance: cov,
        std,
        variance_factor,
        dof,
        singular_values: sv,
        rank,
        condition_number,
        o1,
        indices,
    }
}

/// Correlation matrix of a covariance.
pub fn correlation(cov: &DMatrix<f64>) -> DMatrix<f64> {
    let n = cov.nrows();
    DMatrix::from_fn(n, n, |i, j| cov[(i, j)] / (cov[(i, i)] * cov[(j, j)]).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DVector;

    #[test]
    fn straight_line_covariance_matches_closed_form() {
        // y = b0 + b1 t, unit weights: Var(b1) = s^2 / Sxx, Var(b0) = s^2 (1/n + tbar^2/Sxx).
        let t = [0.0, 1.0, 2.0, 3.0, 4.0];
        let jac = DMatrix::from_fn(5, 2, |i, j| if j == 0 { 1.0 } else { t[i] });
        let r = DVector::from_vec(vec![0.1, -0.2, 0.15, 0.05, -0.1]);
        let c = covariance_parts(&jac, 5, r.norm_squared(), 0, true);
        let s2 = r.norm_squared() / 3.0;
        let sxx = 10.0;
        assert!((c.std[1] - (s2 / sxx).sqrt()).abs() < 1e-14);
        assert!((c.std[0] - (s2 * (0.2 + 4.0 / sxx)).sqrt()).abs() < 1e-14);
        assert!((c.variance_factor - s2).abs() < 1e-15);
        assert_eq!(c.rank, 2);
    }
}
