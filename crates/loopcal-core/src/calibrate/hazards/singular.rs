//! Poses at or near kinematic singularities. At a singular configuration (a PUMA's wrist
//! at q5 = 0, an arm fully stretched) some joint motion moves neither the tool point nor
//! the tool's orientation, so some parameter combinations (the offsets of the joints in
//! that motion) act alike on the measurement. A handful of such poses costs nothing; a
//! campaign made mostly of them leaves those combinations to the few regular poses. The
//! check compares, per free parameter, the standard error of the campaign with the one as
//! many regular poses would give (the regular poses' information scaled to the whole
//! campaign's count): the singular poses hurt identifiability when the ratio exceeds
//! [`INFORMATION_LOSS`] for some parameter. With N poses of which N_r are regular the
//! ratio is at most sqrt(N / N_r), so the check only runs (and only warns) when at least
//! half of the poses are singular.

use nalgebra::{DMatrix, DVector, SymmetricEigen};

use super::Context;
use crate::campaign::PoseRecord;
use crate::model::{FrameDerivatives, Kinematics};
use crate::problem::CalibrationProblem;

/// A pose is near-singular when the smallest singular value of its joint Jacobian
/// [dp/dq; L dω/dq] (L the RMS distance of the campaign's tool points from their centroid,
/// at least 5 cm) is below this share of its largest (the 1 % of `plan`'s candidate
/// screening).
pub const SINGULAR_RATIO: f64 = 1e-2;

/// The singular poses hurt identifiability when some parameter's standard error is more
/// than this factor above the one as many regular poses would give: the campaign would
/// need at least twice its poses for that parameter.
pub const INFORMATION_LOSS: f64 = std::f64::consts::SQRT_2;

/// Poses screened (evenly spaced) before the whole campaign is.
const SAMPLE: usize = 200;

/// Share of singular poses in the screened sample below which the campaign is taken to have
/// fewer than half: with 200 poses a true half or more shows below 40 % with probability
/// about 0.2 % (2.8 binomial standard errors).
const SCREEN_SHARE: f64 = 0.4;

/// Per pose of `poses` at values `phi`: `Some(joints)` when near-singular, with the joints
/// (0-based) that take part in the motion that moves nothing (components of the smallest
/// right singular vector at least half the largest).
pub fn singular_poses(model: &dyn Kinematics, phi: &[f64], poses: &[PoseRecord]) -> Vec<Option<Vec<usize>>> {
    let ws = model.workspace(phi);
    let points: Vec<_> = poses
        .iter()
        .map(|p| ws.frame_dirs(&p.q, p.dirs, p.tool).translation.vector)
        .collect();
    let n = points.len().max(1) as f64;
    let centre = points.iter().sum::<nalgebra::Vector3<f64>>() / n;
    let lever = (points.iter().map(|p| (p - centre).norm_squared()).sum::<f64>() / n)
        .sqrt()
        .max(0.05);
    let mut d = FrameDerivatives::for_model(model);
    poses
        .iter()
        .map(|p| {
            ws.derivatives_dirs(&p.q, p.dirs, p.tool, &mut d);
            let nj = p.q.len();
            if nj == 0 {
                return None;
            }
            let j = DMatrix::from_fn(6, nj, |r, c| if r < 3 { d.dp_dq[c][r] } else { lever * d.dw_dq[c][r - 3] });
            let jtj = j.transpose() * &j;
            if nj <= 6 && clearly_regular(&jtj) {
                return None;
            }
            // Singular values and right singular vectors from J^T J: its min(6, n) largest
            // eigenvalues are their squares (a redundant arm's null motions are the rest),
            // and the ratio tested, 1e-2, is far above what squaring loses.
            let eig = SymmetricEigen::new(jtj);
            let ev = &eig.eigenvalues;
            let mut order: Vec<usize> = (0..nj).collect();
            order.sort_by(|&a, &b| ev[b].total_cmp(&ev[a]));
            let imin = order[nj.min(6) - 1];
            let (emin, emax) = (ev[imin], ev[order[0]]);
            if emax <= 0.0 || emin.max(0.0).sqrt() >= SINGULAR_RATIO * emax.sqrt() {
                return None;
            }
            let v = eig.eigenvectors.column(imin).into_owned();
            let vmax = v.amax();
            Some((0..nj).filter(|&k| v[k].abs() >= 0.5 * vmax).collect())
        })
        .collect()
}

/// Whether the symmetric J^T J (at most 6 x 6) certainly has its smallest eigenvalue above
/// `SINGULAR_RATIO^2` times its largest: J^T J - SINGULAR_RATIO^2 tr(J^T J) I is positive
/// definite (a Cholesky factor exists), and tr(J^T J) is at least the largest eigenvalue.
/// A cheap test that passes most poses; the others are decided by the eigenvalues.
fn clearly_regular(jtj: &DMatrix<f64>) -> bool {
    let shift = SINGULAR_RATIO * SINGULAR_RATIO * jtj.trace();
    let shifted = jtj - DMatrix::identity(jtj.nrows(), jtj.ncols()) * shift;
    shift > 0.0 && shifted.cholesky().is_some()
}

/// Per free parameter, the diagonal of the inverse information of `poses` (None when the
/// poses do not determine every free parameter), column-scaled by `scale`.
fn variances(c: &Context, poses: &[PoseRecord], scale: &DVector<f64>) -> Option<DVector<f64>> {
    let problem = CalibrationProblem::new(c.model, c.loops, poses, c.estimate.to_vec(), c.free.to_vec());
    // Only R is used: no residuals needed for Q^T r.
    let (rf, _) = problem.data_factor_at(c.estimate, &DVector::zeros(problem.pose_rows()));
    let n = c.free.len();
    let mut info = rf.transpose() * &rf;
    for i in 0..n {
        for k in 0..n {
            info[(i, k)] /= scale[i] * scale[k];
        }
    }
    let eig = SymmetricEigen::new(info.clone());
    let (lo, hi) = eig
        .eigenvalues
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(lo, hi), &e| (lo.min(e), hi.max(e)));
    if lo.is_nan() || lo <= 1e-12 * hi {
        return None;
    }
    let inv = info.cholesky()?.inverse();
    Some(inv.diagonal())
}

/// The warning when most poses are near-singular and that costs the identification
/// (module documentation).
pub fn warning(c: &Context) -> Option<String> {
    let n = c.poses.len();
    if n == 0 || c.free.is_empty() {
        return None;
    }
    // A sample of at most SAMPLE poses first: most campaigns stop here, cheaply.
    let stride = n.div_ceil(SAMPLE);
    let sample: Vec<PoseRecord> = c.poses.iter().step_by(stride).cloned().collect();
    if stride > 1 && (singular_poses(c.model, c.estimate, &sample).iter().flatten().count() as f64) < SCREEN_SHARE * sample.len() as f64 {
        return None;
    }
    let flags = singular_poses(c.model, c.estimate, c.poses);
    let singular: Vec<&Vec<usize>> = flags.iter().flatten().collect();
    if 2 * singular.len() < n {
        return None;
    }
    // The most common motion that moves nothing.
    let mut patterns: Vec<(&Vec<usize>, usize)> = Vec::new();
    for s in &singular {
        match patterns.iter_mut().find(|p| p.0 == *s) {
            Some(p) => p.1 += 1,
            None => patterns.push((s, 1)),
        }
    }
    patterns.sort_by_key(|p| std::cmp::Reverse(p.1));
    let columns = c.spec.robot.joint_columns();
    let motion = patterns.first().map_or(String::new(), |(js, _)| {
        js.iter()
            .map(|&j| columns.get(j).cloned().unwrap_or_else(|| format!("q{}", j + 1)))
            .collect::<Vec<_>>()
            .join(", ")
    });
    let head = format!(
        "{} of {n} calibration poses ({:.0} %) are at or near a kinematic singularity (smallest singular value of the joint Jacobian below {:.0} % of its largest; most often {motion} move without moving the tool)",
        singular.len(),
        100.0 * singular.len() as f64 / n as f64,
        100.0 * SINGULAR_RATIO
    );
    let regular: Vec<PoseRecord> = c
        .poses
        .iter()
        .zip(&flags)
        .filter(|(_, f)| f.is_none())
        .map(|(p, _)| p.clone())
        .collect();
    let cond = c.covariance.condition_number;
    let fixed = if c.unidentifiable.is_empty() {
        ""
    } else {
        " (some of the parameters in `unidentifiable` may be fixed for this reason)"
    };
    // Column scale of the whole campaign's information, for a well-conditioned comparison.
    let all_problem = CalibrationProblem::new(c.model, c.loops, c.poses, c.estimate.to_vec(), c.free.to_vec());
    let (rf, _) = all_problem.data_factor_at(c.estimate, &DVector::zeros(all_problem.pose_rows()));
    let scale = DVector::from_iterator(c.free.len(), (0..c.free.len()).map(|k| rf.column(k).norm().max(f64::MIN_POSITIVE)));
    let all = variances(c, c.poses, &scale)?;
    let Some(reg) = (!regular.is_empty()).then(|| variances(c, &regular, &scale)).flatten() else {
        return Some(format!(
            "{head}: the regular poses alone cannot determine every parameter, so the singular poses set the identifiability (condition number {cond:.3e}){fixed}; add poses away from the singularity"
        ));
    };
    let share = regular.len() as f64 / n as f64;
    let mut loss: Vec<(usize, f64)> = (0..c.free.len()).map(|k| (k, (all[k] / (reg[k] * share)).sqrt())).collect();
    loss.sort_by(|a, b| b.1.total_cmp(&a.1));
    let worse: Vec<&(usize, f64)> = loss.iter().filter(|l| l.1 > INFORMATION_LOSS).collect();
    let (k, factor) = **worse.first()?;
    let name = &c.layout.params[c.free[k]].name;
    let others = if worse.len() > 1 {
        format!(
            " (and of {} more parameters more than {INFORMATION_LOSS:.2} times)",
            worse.len() - 1
        )
    } else {
        String::new()
    };
    Some(format!(
        "{head}: they hurt identifiability, the standard error of {name} is {factor:.2} times what as many regular poses would give{others} (condition number {cond:.3e}); add poses away from the singularity"
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The cheap test never passes a matrix the eigenvalues call near-singular, and passes
    /// well-conditioned ones: random 6 x n Jacobians, some with a column nearly a
    /// combination of the others (seeded).
    #[test]
    fn clearly_regular_passes_only_what_the_eigenvalues_pass() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (mut passed, mut singular) = (0, 0);
        for trial in 0..4000 {
            let nj = 1 + trial % 6;
            let mut j = DMatrix::from_fn(6, nj, |_, _| rng.random_range(-1.0..1.0));
            if nj > 1 && trial % 2 == 0 {
                // The last column nearly the first: a ratio around SINGULAR_RATIO.
                let eps = 10f64.powf(rng.random_range(-4.0..0.0));
                let c0 = j.column(0).into_owned();
                let noise = DMatrix::from_fn(6, 1, |_, _| rng.random_range(-1.0..1.0));
                j.set_column(nj - 1, &(c0 + noise.column(0) * eps));
            }
            let jtj = j.transpose() * &j;
            let ev = SymmetricEigen::new(jtj.clone()).eigenvalues;
            let (lo, hi) = (ev.min(), ev.max());
            let regular = lo.max(0.0).sqrt() >= SINGULAR_RATIO * hi.sqrt();
            if clearly_regular(&jtj) {
                assert!(regular, "trial {trial}: passed a near-singular matrix ({lo:e} vs {hi:e})");
                passed += 1;
            }
            singular += usize::from(!regular);
        }
        assert!(singular > 200, "the trials include near-singular matrices ({singular})");
        assert!(passed > 2000, "most regular matrices pass the cheap test ({passed})");
    }
}
