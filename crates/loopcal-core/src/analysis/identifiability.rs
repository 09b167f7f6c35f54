//! Which parameters the data can separate (`parameters = "auto"`).
//!
//! The whitened identification Jacobian J (equations x candidates) is evaluated at the
//! start values over the calibration poses, and its columns are scaled to unit norm so
//! that lengths and angles compare. Candidates are taken in priority order (base, tools,
//! then joints base to tip, then non-geometric terms; within a joint a, alpha, d, theta):
//! a column is kept when the part of it orthogonal to the span of the columns kept so far
//! has relative norm above the tolerance (a sequential rank-revealing Gram–Schmidt, the
//! same decision as a QR factorisation without pivoting in that order). A dropped
//! parameter is kept at its nominal value and named, together with the combination of
//! kept parameters its column equals: "d1 = +1.000 base.z" means a change of d1 moves
//! every measurement exactly as the same change of base.z does.

use nalgebra::{DMatrix, DVector};

/// Default relative tolerance: a scaled column whose component outside the span of the
/// kept columns is below this norm (the sine of its angle to that span) is unidentifiable.
pub const DEFAULT_TOLERANCE: f64 = 1e-6;

/// Why a candidate was dropped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Why {
    /// It has no effect at all on the measurements.
    NoEffect,
    /// Its column lies in the span of the kept ones (to the tolerance).
    Dependent,
    /// It is separable, but its standard error from the stated noise would be at least
    /// this much, above its bound: it could only be estimated from noise.
    Noise(f64),
}

/// A parameter that the data cannot separate from the kept ones.
#[derive(Debug, Clone, PartialEq)]
pub struct Dropped {
    /// Index of the candidate (in the order given to [`select_with_bounds`]).
    pub candidate: usize,
    /// Relative norm of its column's part outside the kept span (0 when it has no effect).
    pub residual: f64,
    /// Why it was dropped.
    pub why: Why,
    /// Its column as a combination of kept candidates: (candidate, coefficient), in the
    /// parameters' own units, largest first.
    pub combination: Vec<(usize, f64)>,
}

/// Result of [`select`].
#[derive(Debug, Clone, PartialEq)]
pub struct Selection {
    /// Kept candidates, in the order given.
    pub kept: Vec<usize>,
    /// Dropped candidates.
    pub dropped: Vec<Dropped>,
}

/// Splits the columns of `jac` (candidates in priority order) into identifiable and
/// unidentifiable ones (module documentation), and also drops a candidate whose standard
/// error, were it added to the kept ones, would exceed `max_std[c]`: with whitened columns
/// that error is at least 1 / (|J_c| r_c), r_c the relative norm of its part outside the
/// kept span. Such a parameter could only be "estimated" from noise (pass infinite bounds
/// for the rank test alone).
pub fn select_with_bounds(jac: &DMatrix<f64>, tolerance: f64, max_std: &[f64]) -> Selection {
    let mut sel = decide_sweep(jac, tolerance, &[max_std.to_vec()]).pop().expect("one set of bounds");
    add_combinations(jac, &mut sel);
    sel
}

/// The decisions of [`select_with_bounds`], without the dropped candidates' combinations
/// (add them with [`add_combinations`]), for each of several sets of bounds. The decisions for one set of
/// bounds depend only on those before them, so each set reuses the previous set's
/// orthogonal basis up to the first candidate whose decision changes: a sweep over many
/// bounds costs little more than one where the outcomes are few.
pub fn decide_sweep(jac: &DMatrix<f64>, tolerance: f64, bounds: &[Vec<f64>]) -> Vec<Selection> {
    let n = jac.ncols();
    let norms: Vec<f64> = (0..n).map(|c| jac.column(c).norm()).collect();
    let max_norm = norms.iter().cloned().fold(0.0, f64::max);
    let no_effect = |c: usize| norms[c] <= 1e-14 * max_norm.max(f64::MIN_POSITIVE);
    // The previous run: basis, and per candidate its residual and the basis length before it.
    let mut basis: Vec<DVector<f64>> = Vec::new();
    let mut residual = vec![0.0; n];
    let mut basis_before = vec![0usize; n];
    let mut keep = vec![false; n];
    let mut done = 0usize;
    let mut out = Vec::with_capacity(bounds.len());
    for max_std in bounds {
        let decide = |c: usize, res: f64| res > tolerance && 1.0 / (norms[c] * res) <= max_std[c];
        // The first candidate of the previous run whose decision flips under these bounds.
        let same = (0..done)
            .find(|&c| !no_effect(c) && decide(c, residual[c]) != keep[c])
            .unwrap_or(done);
        basis.truncate(if same < done { basis_before[same] } else { basis.len() });
        for c in same..n {
            basis_before[c] = basis.len();
            if no_effect(c) {
                keep[c] = false;
                continue;
            }
            let mut v: DVector<f64> = jac.column(c) / norms[c];
            // Modified Gram–Schmidt, repeated once when the first pass cancelled most of the
            // column ("twice is enough", Kahan–Parlett), so that orthogonality holds to
            // rounding.
            for pass in 0..2 {
                for b in &basis {
                    let d = b.dot(&v);
                    v.axpy(-d, b, 1.0);
                }
                if pass == 0 && v.norm() > 0.5 {
                    break;
                }
            }
            let res = v.norm();
            residual[c] = res;
            keep[c] = decide(c, res);
            if keep[c] {
                basis.push(v / res);
            }
        }
        done = n;
        let mut kept = Vec::new();
        let mut dropped = Vec::new();
        for c in 0..n {
            if keep[c] {
                kept.push(c);
                continue;
            }
            let (res, why) = if no_effect(c) {
                (0.0, Why::NoEffect)
            } else if residual[c] > tolerance {
                (residual[c], Why::Noise(1.0 / (norms[c] * residual[c])))
            } else {
                (residual[c], Why::Dependent)
            };
            dropped.push(Dropped {
                candidate: c,
                residual: res,
                why,
                combination: vec![],
            });
        }
        out.push(Selection { kept, dropped });
    }
    out
}

/// The combination of kept columns each dropped (dependent or noise-bound) candidate of
/// `sel` equals: least squares of its column on the kept columns of `jac`.
pub fn add_combinations(jac: &DMatrix<f64>, sel: &mut Selection) {
    let m = jac.nrows();
    let norms: Vec<f64> = (0..jac.ncols()).map(|c| jac.column(c).norm()).collect();
    let (kept, dropped) = (&sel.kept, &mut sel.dropped);
    if !kept.is_empty() {
        let mut jk = DMatrix::zeros(m, kept.len());
        for (i, &c) in kept.iter().enumerate() {
            jk.set_column(i, &jac.column(c));
        }
        let qr = jk.qr();
        let r = qr.r();
        for d in dropped.iter_mut().filter(|d| d.why != Why::NoEffect) {
            let mut b = jac.column(d.candidate).into_owned();
            qr.q_tr_mul(&mut b);
            let mut x = b.rows(0, kept.len()).into_owned();
            if r.solve_upper_triangular_mut(&mut x) {
                let mut terms: Vec<(usize, f64)> = kept
                    .iter()
                    .zip(x.iter())
                    .filter(|(&k, &coef)| (coef * norms[k]).abs() > 1e-6 * norms[d.candidate])
                    .map(|(&k, &coef)| (k, coef))
                    .collect();
                terms.sort_by(|a, b| (b.1 * norms[b.0]).abs().total_cmp(&(a.1 * norms[a.0]).abs()));
                d.combination = terms;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dependent_columns_are_dropped_with_their_combination() {
        // Columns: a, b, 2a - b (dependent), zero, c.
        let m = DMatrix::from_row_slice(
            4,
            5,
            &[
                1.0, 0.0, 2.0, 0.0, 1.0, 0.0, 1.0, -1.0, 0.0, 2.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0,
            ],
        );
        let s = select_with_bounds(&m, DEFAULT_TOLERANCE, &[f64::INFINITY; 5]);
        assert_eq!(s.kept, vec![0, 1, 4]);
        assert_eq!(s.dropped.len(), 2);
        let d = &s.dropped[0];
        assert_eq!(d.candidate, 2);
        assert_eq!(d.combination.len(), 2);
        let coef = |k| d.combination.iter().find(|t| t.0 == k).unwrap().1;
        assert!((coef(0) - 2.0).abs() < 1e-12 && (coef(1) + 1.0).abs() < 1e-12);
        assert_eq!(s.dropped[0].why, Why::Dependent);
        assert_eq!(s.dropped[1].why, Why::NoEffect);
        // A separable column whose error bound exceeds its limit is dropped for noise.
        let s = select_with_bounds(
            &m,
            DEFAULT_TOLERANCE,
            &[f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY, 0.1],
        );
        assert!(matches!(s.dropped.last().unwrap().why, Why::Noise(b) if b > 0.1));
    }
}
