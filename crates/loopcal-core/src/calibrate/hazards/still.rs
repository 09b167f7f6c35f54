//! Joints that never move in the calibration data. A joint whose reading is the same in
//! every pose is part of a rigid body for these data: its offset cannot be told from the
//! geometry around it (the links it joins become one body), so `auto` keeps the offset and
//! the parameters coupled with it at nominal, and the calibrated model holds only near that
//! reading. The warning names the joint.

use super::Context;
use crate::campaign::PoseRecord;
use crate::estimate::sweeps::noise_spread;

/// Readings of one joint that stay within this spread (rad or m) never move whatever the
/// noise: the resolution of readings written as decimal text.
pub const STILL_FLOOR: f64 = 1e-9;

/// Largest spread (max - min) of `n` readings of a still joint with noise `sigma`: the
/// rule of circle point analysis ([`noise_spread`], 2 sigma sqrt(2 ln(n / 1e-4)): each
/// reading stays within half of it of the mean with probability at least 1 - 1e-4 over
/// all n), and at least [`STILL_FLOOR`].
pub fn still_spread(sigma: f64, n: usize) -> f64 {
    noise_spread(sigma.max(0.0), n).max(STILL_FLOOR)
}

/// A joint that does not move: its index (0-based), mean reading and spread (SI).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Still {
    /// Joint index, 0-based.
    pub joint: usize,
    /// Mean reading.
    pub value: f64,
    /// Spread (max - min) of its readings.
    pub spread: f64,
}

/// The joints of `poses` whose readings spread by at most [`still_spread`] of their noise
/// `joint_sigma` (plus 1e-12 of their magnitude, for round-off).
pub fn still_joints(poses: &[PoseRecord], joint_sigma: &[f64]) -> Vec<Still> {
    let Some(first) = poses.first() else {
        return Vec::new();
    };
    (0..first.q.len())
        .filter_map(|j| {
            let values = poses.iter().filter_map(|p| p.q.get(j).copied());
            let (lo, hi, sum) = values.fold((f64::INFINITY, f64::NEG_INFINITY, 0.0), |(lo, hi, s), q| {
                (lo.min(q), hi.max(q), s + q)
            });
            let value = sum / poses.len() as f64;
            let spread = hi - lo;
            let sigma = joint_sigma.get(j).copied().unwrap_or(0.0);
            (spread <= still_spread(sigma, poses.len()) + 1e-12 * value.abs()).then_some(Still { joint: j, value, spread })
        })
        .collect()
}

/// "only joint 6 (q6) moves", "joints q1, q2 move", "no joint moves": for messages about
/// degenerate data.
pub fn moving_text(poses: &[PoseRecord], joint_sigma: &[f64], columns: &[String]) -> String {
    let n = poses.first().map_or(0, |p| p.q.len());
    let still: Vec<usize> = still_joints(poses, joint_sigma).iter().map(|s| s.joint).collect();
    let moving: Vec<usize> = (0..n).filter(|j| !still.contains(j)).collect();
    let col = |j: usize| columns.get(j).cloned().unwrap_or_else(|| format!("q{}", j + 1));
    match moving.as_slice() {
        [] => "no joint moves".to_string(),
        [j] => format!("only joint {} ({}) moves", j + 1, col(*j)),
        m => format!("joints {} move", m.iter().map(|&j| col(j)).collect::<Vec<_>>().join(", ")),
    }
}

/// One warning per joint that never moves, naming it and what became of its offset.
pub fn warnings(c: &Context) -> Vec<String> {
    let columns = c.spec.robot.joint_columns();
    still_joints(c.poses, &c.spec.joint_sigma)
        .iter()
        .map(|s| {
            let col = columns.get(s.joint).cloned().unwrap_or_else(|| format!("q{}", s.joint + 1));
            let offset = c.spec.robot.offset_name(s.joint);
            let fate = if c.is_unidentifiable(&offset) {
                "cannot be told from the fixed geometry around it, so it is kept at nominal with the parameters coupled to it (see `unidentifiable`)"
            } else if c.free_column(&offset).is_some() {
                "is estimated only in combination with the fixed geometry around it"
            } else {
                "is fixed"
            };
            format!(
                "joint {} ({col}) never moves in the calibration data ({} poses, readings spread {:.1e} about {:.6}, SI): its offset {offset} {fate}; the calibrated model holds only near {col} = {:.6}",
                s.joint + 1,
                c.poses.len(),
                s.spread,
                s.value,
                s.value
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::campaign::Reading;

    fn pose(q: Vec<f64>) -> PoseRecord {
        PoseRecord::new("", 0, q, Reading::none())
    }

    /// A joint at one reading is still; noise within the bound is still; a real move is not.
    #[test]
    fn still_joints_follow_the_noise_bound() {
        let poses: Vec<PoseRecord> = (0..50)
            .map(|i| pose(vec![0.01 * i as f64, 0.3, 0.3 + 1e-6 * (i % 3) as f64]))
            .collect();
        let found = still_joints(&poses, &[0.0, 0.0, 0.0]);
        assert_eq!(found.iter().map(|s| s.joint).collect::<Vec<_>>(), vec![1]);
        // With 1e-6 joint noise the third joint's 2e-6 spread is noise (bound about 1.1e-5).
        let found = still_joints(&poses, &[1e-6; 3]);
        assert_eq!(found.iter().map(|s| s.joint).collect::<Vec<_>>(), vec![1, 2]);
        let cols: Vec<String> = (1..=3).map(|j| format!("q{j}")).collect();
        assert_eq!(moving_text(&poses, &[0.0; 3], &cols), "joints q1, q3 move");
        assert_eq!(moving_text(&poses, &[1e-6; 3], &cols), "only joint 1 (q1) moves");
    }
}
