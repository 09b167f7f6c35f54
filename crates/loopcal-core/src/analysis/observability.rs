//! Observability indices of a pose set: scalar measures of how well the identification
//! Jacobian excites the parameters, computed from the singular values σ_1 >= ... >= σ_n of
//! the whitened, column-scaled Jacobian (m rows, n parameters). The names follow the
//! exchange format ("Planning"); the literature (Sun and Hollerbach, "Observability index
//! selection for robot calibration", ICRA 2008) numbers the inverse condition number O2.
//!
//! | index | value | reference |
//! |---|---|---|
//! | O1 | (σ_1 σ_2 ... σ_n)^(1/n) / sqrt(m) | Borm and Menq, 1991 |
//! | O3 | σ_n, the minimum singular value (E-optimality) | Nahvi, Hollerbach and Hayward, 1994 |
//! | O4 | σ_n² / σ_1, the noise amplification index | Nahvi and Hollerbach, 1996 |
//! | O5 | σ_n / σ_1, the inverse condition number | Driels and Pathre, 1990 |
//! | D | det(J^T J)^(1/n) = (σ_1 ... σ_n)^(2/n), D-optimality | Kiefer, 1959 |
//!
//! Larger is better for every index. O1 and D rank pose sets alike (D = m O1²); with the
//! whitened Jacobian, det(J^T J)^-1 is the volume of the parameters' confidence ellipsoid.

use serde::Serialize;

/// The observability indices of one pose set (module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Indices {
    /// O1 = (σ_1 ... σ_n)^(1/n) / sqrt(m).
    pub o1: f64,
    /// O3 = σ_n.
    pub o3: f64,
    /// O4 = σ_n² / σ_1.
    pub o4: f64,
    /// O5 = σ_n / σ_1.
    pub o5: f64,
    /// D = (σ_1 ... σ_n)^(2/n).
    pub d_optimality: f64,
}

/// The indices of singular values `sv` (any order) of a Jacobian with `m` rows.
pub fn indices(sv: &[f64], m: usize) -> Indices {
    let n = sv.len();
    if n == 0 || m == 0 {
        return Indices {
            o1: 0.0,
            o3: 0.0,
            o4: 0.0,
            o5: 0.0,
            d_optimality: 0.0,
        };
    }
    let max = sv.iter().cloned().fold(0.0, f64::max);
    let min = sv.iter().cloned().fold(f64::INFINITY, f64::min).max(0.0);
    let mean_log = sv.iter().map(|s| s.max(0.0).ln()).sum::<f64>() / n as f64;
    let geo = mean_log.exp();
    let ratio = if max > 0.0 { min / max } else { 0.0 };
    Indices {
        o1: geo / (m as f64).sqrt(),
        o3: min,
        o4: min * ratio,
        o5: ratio,
        d_optimality: geo * geo,
    }
}

/// A selection criterion of `loopcal plan`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Criterion {
    /// D-optimality (the default).
    DOptimal,
    /// O1, product of the singular values.
    O1,
    /// O3, the minimum singular value.
    O3,
    /// O4, the noise amplification index.
    O4,
    /// O5, the inverse condition number.
    O5,
    /// I-optimality (an extension): the least predicted mean squared tool-point error over
    /// the workspace, tr(W C) with W the mean of J_p^T J_p over configurations within the
    /// joint limits (Atkinson and Donev, "Optimum experimental designs", 1992, ch. 10).
    Workspace,
}

impl Criterion {
    /// Every criterion, in the format's order.
    pub const ALL: [Criterion; 6] = [
        Criterion::DOptimal,
        Criterion::O1,
        Criterion::O3,
        Criterion::O4,
        Criterion::O5,
        Criterion::Workspace,
    ];
    /// Name in the exchange format.
    pub fn name(self) -> &'static str {
        match self {
            Criterion::DOptimal => "d-optimal",
            Criterion::O1 => "o1",
            Criterion::O3 => "o3",
            Criterion::O4 => "o4",
            Criterion::O5 => "o5",
            Criterion::Workspace => "workspace",
        }
    }
    /// The criterion called `name`.
    pub fn from_name(name: &str) -> Option<Criterion> {
        Criterion::ALL.into_iter().find(|c| c.name() == name)
    }
    /// Its value among the indices (the workspace criterion is not an index: its
    /// determinant surrogate, D).
    pub fn of(self, i: &Indices) -> f64 {
        match self {
            Criterion::DOptimal | Criterion::Workspace => i.d_optimality,
            Criterion::O1 => i.o1,
            Criterion::O3 => i.o3,
            Criterion::O4 => i.o4,
            Criterion::O5 => i.o5,
        }
    }
    /// Whether it ranks pose sets as the determinant does (so that the fast determinant
    /// updates select exactly by it).
    pub fn is_determinant(self) -> bool {
        matches!(self, Criterion::DOptimal | Criterion::O1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    /// A 4 x 2 Jacobian with orthogonal columns of norms 3 and 1: singular values 3 and 1.
    #[test]
    fn indices_of_a_small_jacobian_by_hand() {
        let j = DMatrix::from_row_slice(4, 2, &[1.5, 0.0, 1.5, 0.0, 1.5, 0.5, 1.5, -0.5]);
        let mut sv: Vec<f64> = j.singular_values().iter().cloned().collect();
        sv.sort_by(|a, b| b.total_cmp(a));
        assert!(
            (sv[0] - 3.0).abs() < 1e-12 && (sv[1] - 1.0_f64 / 2f64.sqrt()).abs() < 1e-12,
            "{sv:?}"
        );
        let i = indices(&sv, 4);
        let (s1, s2) = (3.0, 1.0 / 2f64.sqrt());
        assert!((i.o1 - (s1 * s2).sqrt() / 2.0).abs() < 1e-12);
        assert!((i.o3 - s2).abs() < 1e-12);
        assert!((i.o4 - s2 * s2 / s1).abs() < 1e-12);
        assert!((i.o5 - s2 / s1).abs() < 1e-12);
        // D = det(J^T J)^(1/2) = (9 * 0.5)^(1/2).
        let det: f64 = (j.transpose() * &j).determinant();
        assert!((i.d_optimality - det.sqrt()).abs() < 1e-12 && (i.d_optimality - 4.5f64.sqrt()).abs() < 1e-12);
        assert!((i.d_optimality - 4.0 * i.o1 * i.o1).abs() < 1e-12);
    }

    #[test]
    fn rank_deficient_sets_score_zero() {
        let i = indices(&[2.0, 0.0], 3);
        assert_eq!((i.o1, i.o3, i.o4, i.o5, i.d_optimality), (0.0, 0.0, 0.0, 0.0, 0.0));
        for c in Criterion::ALL {
            assert_eq!(Criterion::from_name(c.name()), Some(c));
        }
        assert_eq!(Criterion::from_name("a-optimal"), None);
    }
}
