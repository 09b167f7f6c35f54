//! Gauge normalisation after the fit: a plane's normal n enters its loop only as
//! n / |n| (its length is a gauge that `auto` fixes by holding one component), so the
//! estimate is reported as the unit normal n^ = n / |n|, with the covariance carried by
//! the derivative of the normalisation, d n^ / d n = (I - n^ n^T) / |n|; and (n, offset)
//! and (-n, -offset) are the same plane, reported with offset >= 0.

use nalgebra::{DMatrix, Matrix3, Vector3};

use crate::loops::Loops;
use crate::params::Layout;

/// Normalises every unit-vector triple of the blocks' own parameters
/// ([`crate::loops::LoopKind::unit_vectors`]) in `estimate`, and carries the covariance
/// `cov` of the free parameters `free` (and their `std`, indexed like `estimate`).
pub fn normalise_unit_vectors(
    loops: &Loops,
    layout: &Layout,
    free: &[usize],
    estimate: &mut [f64],
    std: &mut [f64],
    cov: &mut DMatrix<f64>,
) {
    for block in &loops.blocks {
        for unit in block.kind.unit_vectors() {
            // The instances of this block: own parameters named `prefix.<first>` and siblings.
            for &k0 in &block.own {
                let Some(prefix) = layout.params[k0].name.strip_suffix(&format!(".{}", unit.components[0])) else {
                    continue;
                };
                let find = |short: &str| {
                    block
                        .own
                        .iter()
                        .copied()
                        .find(|&k| layout.params[k].name == format!("{prefix}.{short}"))
                };
                let found: Option<Vec<usize>> = unit.components.iter().map(|short| find(short)).collect();
                if let Some(idx) = found {
                    normalise(&idx, free, estimate, std, cov);
                    if let Some(partner) = unit.sign_from.and_then(find) {
                        if estimate[partner] < 0.0 {
                            let mut flipped = idx.clone();
                            flipped.push(partner);
                            flip(&flipped, free, estimate, cov);
                        }
                    }
                }
            }
        }
    }
}

/// Negates the parameters `idx` (a sign gauge) and their rows and columns of `cov`.
fn flip(idx: &[usize], free: &[usize], estimate: &mut [f64], cov: &mut DMatrix<f64>) {
    for &k in idx {
        estimate[k] = -estimate[k];
        if let Some(c) = free.iter().position(|&f| f == k) {
            cov.row_mut(c).neg_mut();
            cov.column_mut(c).neg_mut();
        }
    }
}

fn normalise(idx: &[usize], free: &[usize], estimate: &mut [f64], std: &mut [f64], cov: &mut DMatrix<f64>) {
    let n = Vector3::new(estimate[idx[0]], estimate[idx[1]], estimate[idx[2]]);
    let len = n.norm();
    if !(len.is_finite() && len > 0.0) || (len - 1.0).abs() < 1e-15 {
        return;
    }
    let u = n / len;
    let t = (Matrix3::identity() - u * u.transpose()) / len;
    for (c, &k) in idx.iter().enumerate() {
        estimate[k] = u[c];
    }
    // Columns of the free covariance that hold the triple's components (None: fixed).
    let cols: Vec<Option<usize>> = idx.iter().map(|k| free.iter().position(|f| f == k)).collect();
    let m = cov.nrows();
    // Rows of the linear map x -> x' on the free parameters: identity but for the triple.
    let mut a = DMatrix::<f64>::identity(m, m);
    for (r, cr) in cols.iter().enumerate() {
        let Some(cr) = *cr else { continue };
        for (c, cc) in cols.iter().enumerate() {
            if let Some(cc) = cc {
                a[(cr, *cc)] = t[(r, c)];
            }
        }
    }
    *cov = &a * &*cov * a.transpose();
    for (c, k) in idx.iter().enumerate() {
        if let Some(col) = cols[c] {
            std[*k] = cov[(col, col)].max(0.0).sqrt();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The normalisation and its covariance against a Monte Carlo of the normalised
    /// vector (the linearisation holds for small scatter).
    #[test]
    fn unit_normal_covariance_matches_sampling() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, StandardNormal};
        let n0 = [0.3, -0.4, 1.1];
        // nz fixed (the gauge), nx, ny free with std 1e-3 and a correlation.
        let free = vec![0, 1];
        let c = DMatrix::from_row_slice(2, 2, &[1e-6, 3e-7, 3e-7, 2e-6]);
        let mut est = n0.to_vec();
        let mut std = vec![0.0; 3];
        let mut cov = c.clone();
        normalise(&[0, 1, 2], &free, &mut est, &mut std, &mut cov);
        let len = n0[0] * n0[0] + n0[1] * n0[1] + n0[2] * n0[2];
        assert!((est[0] - n0[0] / len.sqrt()).abs() < 1e-15);
        assert!(((est[0].powi(2) + est[1].powi(2) + est[2].powi(2)) - 1.0).abs() < 1e-15);
        let l = c.clone().cholesky().unwrap().l();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let (mut s0, mut s1) = (0.0, 0.0);
        let runs = 20000;
        for _ in 0..runs {
            let z = nalgebra::Vector2::new(StandardNormal.sample(&mut rng), StandardNormal.sample(&mut rng));
            let d = &l * z;
            let v = Vector3::new(n0[0] + d[0], n0[1] + d[1], n0[2]);
            let u = v.normalize();
            s0 += (u[0] - est[0]).powi(2);
            s1 += (u[1] - est[1]).powi(2);
        }
        let (m0, m1) = ((s0 / runs as f64).sqrt(), (s1 / runs as f64).sqrt());
        assert!((m0 / std[0] - 1.0).abs() < 0.03, "{m0} vs {}", std[0]);
        assert!((m1 / std[1] - 1.0).abs() < 0.03, "{m1} vs {}", std[1]);
    }
}
