//! Sweeps of a circle point analysis: runs of poses in which one joint moves alone
//! (exchange format "Screw-axis measurement"). With a `joint` column, consecutive rows
//! naming the same joint form its sweep; without one, a step between consecutive rows moves
//! joint j when |Δq_j| exceeds [`MOVE_MIN`] and [`DOMINANCE`] times every other joint's
//! change, and consecutive steps moving the same joint form a sweep (both end rows
//! included). The other joints of a sweep must stay at one configuration: a joint that
//! drifts by more than [`drift_limit`] is an error naming the rows.

use crate::campaign::PoseRecord;
use crate::error::{Error, Location, Result, Source};

/// Least change of the moving joint between consecutive poses of a sweep (rad or m).
pub const MOVE_MIN: f64 = 1e-6;

/// How many times the moving joint's change must exceed every other joint's.
pub const DOMINANCE: f64 = 20.0;

/// Least drift allowed of a still joint (rad or m), whatever its stated noise.
pub const DRIFT_MIN: f64 = 1e-5;

/// Chance that still readings of the stated noise are refused as drift (per joint and sweep).
pub const DRIFT_FALSE_ALARM: f64 = 1e-4;

/// The spread (max - min) that `readings` readings of one still joint of noise `sigma` may
/// show: 2 sigma sqrt(2 ln(readings / DRIFT_FALSE_ALARM)), which every reading's deviation
/// stays within with probability at least 1 - [`DRIFT_FALSE_ALARM`] (the Gaussian tail
/// bound P(|x| > z sigma) <= exp(-z^2/2), summed over the readings); at least [`DRIFT_MIN`].
pub fn drift_limit(sigma: f64, readings: usize) -> f64 {
    noise_spread(sigma, readings).max(DRIFT_MIN)
}

/// [`drift_limit`] without its floor: 2 sigma sqrt(2 ln(readings / DRIFT_FALSE_ALARM)).
pub fn noise_spread(sigma: f64, readings: usize) -> f64 {
    let z = (2.0 * (readings.max(1) as f64 / DRIFT_FALSE_ALARM).ln()).sqrt();
    2.0 * z * sigma
}

/// One configuration of the campaign: a row's joint readings and its markers' records.
#[derive(Debug, Clone)]
pub struct Row<'a> {
    /// The records of this row (one per marker).
    pub records: Vec<&'a PoseRecord>,
}

impl Row<'_> {
    /// Joint readings.
    pub fn q(&self) -> &[f64] {
        &self.records[0].q
    }
    /// File line.
    pub fn line(&self) -> usize {
        self.records[0].line()
    }
}

/// A sweep: the moving joint (0-based) and the indices of its rows.
#[derive(Debug, Clone, PartialEq)]
pub struct Sweep {
    /// The joint that moves.
    pub joint: usize,
    /// Rows (indices into the campaign's rows), in order.
    pub rows: Vec<usize>,
}

/// The campaign's rows: consecutive records of one file line (several markers) form one.
pub fn rows(poses: &[PoseRecord]) -> Vec<Row<'_>> {
    let mut out: Vec<Row> = Vec::new();
    for p in poses {
        match out.last_mut() {
            Some(r) if r.records[0].line == p.line && r.records[0].id == p.id && r.records[0].q == p.q => r.records.push(p),
            _ => out.push(Row { records: vec![p] }),
        }
    }
    out
}

/// The joint a step from `a` to `b` moves, if one joint moves alone.
fn moving_joint(a: &[f64], b: &[f64]) -> Option<usize> {
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| (y - x).abs()).collect();
    let (j, &big) = d.iter().enumerate().max_by(|x, y| x.1.total_cmp(y.1))?;
    let others = d.iter().enumerate().filter(|(k, _)| *k != j).map(|(_, v)| *v).fold(0.0, f64::max);
    (big > MOVE_MIN && big > DOMINANCE * others).then_some(j)
}

/// The sweeps of `rows` (module documentation), checked for drift of the still joints
/// (`joint_sigma` per joint).
pub fn sweeps(rows: &[Row], joint_sigma: &[f64]) -> Result<Vec<Sweep>> {
    let labelled = rows.iter().any(|r| r.records[0].joint.is_some());
    let mut out: Vec<Sweep> = Vec::new();
    if labelled {
        for (i, r) in rows.iter().enumerate() {
            let Some(j) = r.records[0].joint() else { continue };
            match out.last_mut() {
                Some(s) if s.joint == j && s.rows.last() == Some(&(i - 1)) => s.rows.push(i),
                _ => out.push(Sweep { joint: j, rows: vec![i] }),
            }
        }
    } else {
        for i in 1..rows.len() {
            let Some(j) = moving_joint(rows[i - 1].q(), rows[i].q()) else {
                continue;
            };
            match out.last_mut() {
                Some(s) if s.joint == j && s.rows.last() == Some(&(i - 1)) => s.rows.push(i),
                _ => out.push(Sweep {
                    joint: j,
                    rows: vec![i - 1, i],
                }),
            }
        }
    }
    for s in &out {
        check_drift(rows, s, joint_sigma)?;
    }
    Ok(out)
}

/// An error when a still joint of sweep `s` moved more than its drift limit.
fn check_drift(rows: &[Row], s: &Sweep, joint_sigma: &[f64]) -> Result<()> {
    let n = rows[s.rows[0]].q().len();
    for k in (0..n).filter(|&k| k != s.joint) {
        let values: Vec<f64> = s.rows.iter().map(|&i| rows[i].q()[k]).collect();
        let (lo, hi) = values
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
        let limit = drift_limit(joint_sigma.get(k).copied().unwrap_or(0.0), values.len());
        if hi - lo > limit {
            let (first, last) = (rows[s.rows[0]].line(), rows[*s.rows.last().unwrap_or(&s.rows[0])].line());
            return Err(Error::input(
                Location::of(Source::Calibration).line(first).field(format!("q{}", k + 1)),
                format!(
                    "in the sweep of joint {} (lines {first}-{last}) joint {} drifted by {:.3e} (more than {limit:.1e}): the other joints must stay still while one joint sweeps",
                    s.joint + 1,
                    k + 1,
                    hi - lo
                ),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::campaign::Reading;

    fn pose(line: usize, q: Vec<f64>, joint: Option<usize>) -> PoseRecord {
        PoseRecord {
            joint: joint.map(|j| j as u16),
            ..PoseRecord::new(line.to_string(), line as u32, q, Reading::new(vec![0.0; 3]))
        }
    }

    /// Sweeps of joints 1 and 3 (0-based 0 and 2) from a home configuration are found with and
    /// without the `joint` column; a drifting joint is named.
    #[test]
    fn sweeps_are_found_and_drift_is_refused() {
        let home = [0.1, 0.2, 0.3];
        let mut poses = Vec::new();
        for (j, steps) in [(0, 6), (2, 5)] {
            for s in 0..steps {
                let mut q = home.to_vec();
                q[j] += 0.2 * s as f64;
                poses.push(pose(poses.len() + 2, q, None));
            }
        }
        let r = rows(&poses);
        let found = sweeps(&r, &[0.0; 3]).unwrap();
        assert_eq!(found.len(), 2, "{found:?}");
        // The step back to home moves joint 1 alone too: home is on its circle.
        assert_eq!((found[0].joint, found[0].rows.clone()), (0, (0..7).collect::<Vec<_>>()));
        assert_eq!((found[1].joint, found[1].rows.clone()), (2, (6..11).collect::<Vec<_>>()));
        let labelled: Vec<PoseRecord> = poses
            .iter()
            .enumerate()
            .map(|(i, p)| PoseRecord {
                joint: Some(if i < 6 { 0 } else { 2 }),
                ..p.clone()
            })
            .collect();
        let by_label = sweeps(&rows(&labelled), &[0.0; 3]).unwrap();
        assert_eq!(by_label[0].rows, (0..6).collect::<Vec<_>>());
        assert_eq!(by_label[1], found[1]);
        // Joint 2 drifts by 1 mrad during joint 1's labelled sweep.
        let mut drifting = labelled.clone();
        drifting[3].q[1] += 1e-3;
        let e = sweeps(&rows(&drifting), &[0.0; 3]).unwrap_err().to_string();
        assert!(e.contains("joint 2 drifted") && e.contains("sweep of joint 1"), "{e}");
        // ... which a stated joint noise of 1 mrad allows.
        assert!(sweeps(&rows(&drifting), &[1e-3; 3]).is_ok());
    }

    /// Still readings of the stated noise pass: in 20,000 seeded sweeps of 25 readings the
    /// spread passes the limit at most a few times (the bound allows 2), and the limit stays
    /// near 10 sigma, well below a 1-degree deflection of a still joint at 1 mrad noise.
    #[test]
    fn drift_limit_passes_still_noise() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, StandardNormal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let (sigma, n) = (1e-3, 25);
        let limit = drift_limit(sigma, n);
        let mut alarms = 0;
        for _ in 0..20_000 {
            let v: Vec<f64> = (0..n)
                .map(|_| sigma * Distribution::<f64>::sample(&StandardNormal, &mut rng))
                .collect();
            let spread = v.iter().cloned().fold(f64::NEG_INFINITY, f64::max) - v.iter().cloned().fold(f64::INFINITY, f64::min);
            alarms += usize::from(spread > limit);
        }
        assert!(alarms <= 8, "{alarms} false alarms");
        assert!(limit > 9.0 * sigma && limit < 11.0 * sigma, "{limit}");
        assert_eq!(drift_limit(0.0, n), DRIFT_MIN);
    }
}
