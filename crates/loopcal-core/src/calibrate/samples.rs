//! Repeated samples (exchange format "Screw-axis measurement"): rows sharing an `id` are
//! samples of one pose (seed 003 averaged 200 per pose). They are averaged before fitting
//! (joint readings and the reading, by the kind's [`crate::loops::LoopKind::average`]),
//! and their scatter about each pose's mean gives a noise estimate: pooled over the poses,
//! the per-sample standard deviation of a point coordinate,
//! s = sqrt(sum_poses sum_samples |x - x̄|² / (3 sum_poses (k - 1))), likewise for the
//! orientation (rotation vector to the mean orientation) where the kind measures one.
//! The mean of k samples then has s / sqrt(k); the stated sigma is per sample, so the
//! calibration weighs the averaged poses with sigma / sqrt(k) (k the block's mean).

use std::borrow::Cow;

use serde::Serialize;

use crate::campaign::PoseRecord;
use crate::loops::LoopKind;

/// The scatter of one pose's samples.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PoseScatter {
    /// The pose's id.
    pub id: String,
    /// Samples averaged.
    pub samples: usize,
    /// RMS distance of the samples' tool points from their mean (m).
    pub scatter: f64,
}

/// What the averaging found (module documentation).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RepeatedSamples {
    /// Rows read.
    pub rows: usize,
    /// Poses after averaging.
    pub poses: usize,
    /// Poses with more than one sample.
    pub repeated: usize,
    /// Pooled per-sample standard deviation of a tool-point coordinate (m).
    pub sigma: Option<f64>,
    /// Pooled per-sample standard deviation of an orientation angle (rad).
    pub sigma_angle: Option<f64>,
    /// Per repeated pose.
    pub per_pose: Vec<PoseScatter>,
    /// Mean samples per pose, by block: the stated sigma is per sample, so the averaged
    /// poses are weighted with sigma / sqrt(this).
    pub samples_per_pose: Vec<f64>,
}

/// Whether two records share id, marker and block (a repeated sample): hashes of the keys
/// sorted, and only on a hash match the exact comparison of [`average`].
fn has_repeats(poses: &[PoseRecord]) -> bool {
    use std::hash::BuildHasher;
    let state = std::collections::hash_map::RandomState::new();
    let mut keys: Vec<u64> = poses.iter().map(|p| state.hash_one((p.id.as_str(), p.tool, p.block))).collect();
    keys.sort_unstable();
    keys.windows(2).any(|w| w[0] == w[1])
}

/// Averages the samples of each pose (records sharing id, marker and block; in the order of
/// their first sample), `kinds` by block. `None` for the statistics when no pose has two
/// samples, and then the poses themselves, borrowed.
pub fn average<'a>(kinds: &[&'static dyn LoopKind], poses: &'a [PoseRecord]) -> (Cow<'a, [PoseRecord]>, Option<RepeatedSamples>) {
    if !has_repeats(poses) {
        return (Cow::Borrowed(poses), None);
    }
    let mut groups: Vec<Vec<&PoseRecord>> = Vec::new();
    let mut index: std::collections::HashMap<(&str, usize, usize), usize> = std::collections::HashMap::new();
    for p in poses {
        let key = (p.id.as_str(), p.tool, p.block);
        match index.get(&key) {
            Some(&g) => groups[g].push(p),
            None => {
                index.insert(key, groups.len());
                groups.push(vec![p]);
            }
        }
    }
    if groups.iter().all(|g| g.len() == 1) {
        return (Cow::Borrowed(poses), None);
    }
    let (mut point_ss, mut point_dof, mut angle_ss, mut angle_dof) = (0.0, 0usize, 0.0, 0usize);
    let mut per_pose = Vec::new();
    let mut out = Vec::with_capacity(groups.len());
    for g in &groups {
        let kind = kinds[g[0].block.min(kinds.len() - 1)];
        let k = g.len();
        let readings: Vec<&crate::campaign::Reading> = g.iter().map(|p| &p.reading).collect();
        let mean = kind.average(&readings);
        let n = g[0].q.len();
        let q: Vec<f64> = (0..n).map(|j| g.iter().map(|p| p.q[j]).sum::<f64>() / k as f64).collect();
        if k > 1 {
            if let Some(c) = kind.measured_point(&mean) {
                let ss: f64 = g
                    .iter()
                    .filter_map(|p| kind.measured_point(&p.reading))
                    .map(|x| (x - c).norm_squared())
                    .sum();
                point_ss += ss;
                point_dof += 3 * (k - 1);
                if g[0].tool == 0 {
                    per_pose.push(PoseScatter {
                        id: g[0].id.to_string(),
                        samples: k,
                        scatter: (ss / k as f64).sqrt(),
                    });
                }
            }
            if let Some(m) = kind.measured_orientation(&mean) {
                angle_ss += g
                    .iter()
                    .filter_map(|p| kind.measured_orientation(&p.reading))
                    .map(|r| (m.inverse() * r).scaled_axis().norm_squared())
                    .sum::<f64>();
                angle_dof += 3 * (k - 1);
            }
        }
        out.push(PoseRecord {
            q: q.into(),
            reading: mean,
            ..g[0].clone()
        });
    }
    let pooled = |ss: f64, dof: usize| (dof > 0).then(|| (ss / dof as f64).sqrt());
    let samples_per_pose: Vec<f64> = (0..kinds.len())
        .map(|b| {
            let sizes: Vec<usize> = groups.iter().filter(|g| g[0].block == b).map(|g| g.len()).collect();
            if sizes.is_empty() {
                1.0
            } else {
                sizes.iter().sum::<usize>() as f64 / sizes.len() as f64
            }
        })
        .collect();
    let stats = RepeatedSamples {
        rows: poses.len(),
        poses: out.len(),
        repeated: groups.iter().filter(|g| g.len() > 1).count(),
        sigma: pooled(point_ss, point_dof),
        sigma_angle: pooled(angle_ss, angle_dof),
        per_pose,
        samples_per_pose,
    };
    (Cow::Owned(out), Some(stats))
}

/// A sentence offering the samples' scatter as the noise estimate, beside the stated one.
pub fn describe(r: &RepeatedSamples, blocks: &[super::BlockSpec]) -> String {
    let stated = blocks.first().map_or(0.0, |b| b.noise.sigma);
    let mut s = format!(
        "repeated samples: {} rows averaged into {} poses ({} with several samples)",
        r.rows, r.poses, r.repeated
    );
    if let Some(sigma) = r.sigma {
        let k = r.rows as f64 / r.poses.max(1) as f64;
        s += &format!(
            "; their scatter gives a per-sample sigma of {sigma:.3e} m (about {:.3e} m for a pose's mean of {k:.0} samples) against the stated {stated:.3e} m",
            sigma / k.sqrt()
        );
    }
    s += "; the stated sigma is taken per sample, so the averaged poses are weighted with sigma / sqrt(samples)";
    if let Some(a) = r.sigma_angle {
        s += &format!(", and {a:.3e} rad per sample in orientation");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::campaign::Reading;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    /// 40 poses of 25 samples each with σ = 0.1 mm: the averages are the samples' means and
    /// the pooled estimate recovers σ to a few per cent; single samples pass unchanged.
    #[test]
    fn samples_are_averaged_and_their_scatter_estimates_sigma() {
        let kinds = [crate::loops::registry::find("position").unwrap()];
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut poses = Vec::new();
        for i in 0..40 {
            for _ in 0..25 {
                let mut g = || -> f64 { StandardNormal.sample(&mut rng) };
                let values = vec![0.1 * i as f64 + 1e-4 * g(), 0.5 + 1e-4 * g(), 1.0 + 1e-4 * g()];
                let line = (poses.len() + 2) as u32;
                poses.push(PoseRecord::new(
                    format!("p{i}"),
                    line,
                    vec![0.01 * i as f64; 6],
                    Reading::new(values),
                ));
            }
        }
        let (avg, stats) = average(&kinds, &poses);
        let stats = stats.unwrap();
        assert_eq!((avg.len(), stats.rows, stats.repeated), (40, 1000, 40));
        let sigma = stats.sigma.unwrap();
        assert!((sigma / 1e-4 - 1.0).abs() < 0.05, "{sigma}");
        let mean_x: f64 = poses[..25].iter().map(|p| p.reading.values[0]).sum::<f64>() / 25.0;
        assert!((avg[0].reading.values[0] - mean_x).abs() < 1e-15);
        assert_eq!(avg[0].line, 2);
        let (same, none) = average(&kinds, &avg);
        assert!(none.is_none() && same == avg);
    }
}
