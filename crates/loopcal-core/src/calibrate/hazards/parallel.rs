//! Nearly parallel consecutive joint axes in a DH or MDH table: the classic singularity of
//! the Denavit–Hartenberg parameters. The common normal of two axes at angle α lies where
//! they are closest; as α → 0 that place is ill-defined, a small tilt of one axis slides
//! it far along both, and the two offsets d along the axes (DH: d_i and d_{i+1} for the
//! twist alpha_i; MDH: d_{i-1} and d_i for alpha_{i-1}) move together, nearly
//! inseparable. Exactly parallel axes are the rank test's case (`auto` names
//! "d3 = 1.0000 d2"); this check is for axes within [`NEAR_PARALLEL`] of parallel but not
//! exactly so, and warns when the statistics show the ill-conditioning: the two offsets'
//! correlation is at least [`CORRELATION`] in magnitude, or `auto` fixed one of them (its
//! standard error from the noise would exceed its bound). The remedy is Hayati's modified
//! parameterisation (a rotation about the common normal's perpendicular instead of the
//! offset) for that pair, which a URDF chain's joint-origin corrections provide.

use super::Context;
use crate::model::serial::{Convention, SerialArm};
use crate::model::JointType;

/// Axes closer than this to parallel (rad, 10 degrees; or to anti-parallel) are examined:
/// beyond it the feet of the common normal move by less than 1 / sin(10°) = 5.8 times a
/// tilt of one axis times the distance along it, and the offsets are well conditioned.
pub const NEAR_PARALLEL: f64 = 0.17453292519943295;

/// Axes below this angle from parallel (rad) count as exactly parallel (the rank test's
/// case): the round-off of angles written in decimal text.
pub const EXACTLY_PARALLEL: f64 = 1e-9;

/// Offsets of nearly parallel axes with a correlation at least this large in magnitude are
/// ill-conditioned: their variance inflation factor 1 / (1 - ρ²) is above 50, each
/// standard error seven times what it would be if the other were known.
pub const CORRELATION: f64 = 0.99;

/// The angle (rad) between a twist's axes and parallel or anti-parallel.
fn from_parallel(alpha: f64) -> f64 {
    let a = alpha.rem_euclid(std::f64::consts::PI);
    a.min(std::f64::consts::PI - a)
}

/// One warning per pair of nearly parallel consecutive axes with ill-conditioned offsets.
pub fn warnings(c: &Context) -> Vec<String> {
    let Some(arm) = c.spec.robot.as_any().downcast_ref::<SerialArm>() else {
        return Vec::new();
    };
    let n = arm.joints.len();
    let convention = match arm.convention {
        Convention::Dh => "DH",
        Convention::Mdh => "MDH",
    };
    let mut w = Vec::new();
    for (row, r) in arm.joints.iter().enumerate() {
        // The joints (0-based) whose axes the row's twist relates.
        let (j, k) = match arm.convention {
            Convention::Dh if row + 1 < n => (row, row + 1),
            Convention::Mdh if row >= 1 => (row - 1, row),
            _ => continue,
        };
        if arm.joints[j].joint_type != JointType::Revolute || arm.joints[k].joint_type != JointType::Revolute {
            continue;
        }
        let angle = from_parallel(r.alpha);
        if !(EXACTLY_PARALLEL..NEAR_PARALLEL).contains(&angle) {
            continue;
        }
        let (dj, dk) = (format!("d{}", j + 1), format!("d{}", k + 1));
        let alpha = format!("alpha{}", row + 1);
        let evidence = match (c.free_column(&dj), c.free_column(&dk)) {
            (Some(a), Some(b)) => {
                let cov = &c.covariance.covariance;
                let rho = cov[(a, b)] / (cov[(a, a)] * cov[(b, b)]).sqrt();
                if rho.is_nan() || rho.abs() < CORRELATION {
                    continue;
                }
                format!(
                    "{dj} and {dk} are ill-conditioned (correlation {rho:.5}, standard errors {:.2e} m and {:.2e} m)",
                    c.covariance.std[a], c.covariance.std[b]
                )
            }
            (Some(_), None) | (None, Some(_)) => {
                let fixed = if c.free_column(&dj).is_some() { &dk } else { &dj };
                if !c.is_unidentifiable(fixed) {
                    continue;
                }
                format!("`auto` kept {fixed} at nominal because the data cannot determine it")
            }
            (None, None) => continue,
        };
        w.push(format!(
            "joints {} and {} have nearly parallel axes ({:.3} degrees from parallel in the nominal {convention} table, {alpha}): the common normal is ill-defined there and {evidence}; use the modified (Hayati) parameterisation for this pair, e.g. calibrate the arm as a URDF chain (`loopcal convert SETUP.toml --out ROBOT.urdf`), whose joint-origin corrections have no such singularity",
            j + 1,
            k + 1,
            angle.to_degrees()
        ));
    }
    w
}

#[cfg(test)]
mod tests {
    use super::from_parallel;

    #[test]
    fn angles_from_parallel_fold_anti_parallel_axes() {
        assert!((from_parallel(0.001) - 0.001).abs() < 1e-15);
        assert!((from_parallel(std::f64::consts::PI - 0.002) - 0.002).abs() < 1e-12);
        assert!((from_parallel(-0.003) - 0.003).abs() < 1e-12);
        assert!((from_parallel(std::f64::consts::FRAC_PI_2) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }
}
