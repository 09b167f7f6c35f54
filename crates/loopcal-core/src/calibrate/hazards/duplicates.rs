//! Repeated configurations and copied rows. Poses that repeat the joint readings of another
//! pose add no information about the geometry beyond averaging the noise; rows that are
//! exact copies of another row (joint readings and measurement alike) are not new
//! measurements at all, so their noise is not independent and the standard errors, which
//! count every row, are too small. Rows sharing an `id` are repeated samples (averaged
//! before fitting, [`crate::calibrate::samples`]) and are compared as the averaged poses.

use std::cmp::Ordering;
use std::hash::{DefaultHasher, Hash, Hasher};

use rayon::prelude::*;

use crate::campaign::PoseRecord;

/// Warn when the rows (or poses) outnumber the distinct ones by more than this factor:
/// then the standard errors of copied rows are understated by more than 10 %
/// (sqrt(1.21) = 1.1), and repeated configurations are more than a sixth of the poses.
pub const DUPLICATE_RATIO: f64 = 1.21;

/// Bits of a value, with -0 read as 0.
fn bits(v: f64) -> u64 {
    if v == 0.0 {
        0
    } else {
        v.to_bits()
    }
}

/// A pose's configuration as compared: block, marker, joint readings (by [`bits`]) and the
/// directions the joints last moved in (one reading approached from both sides is two
/// configurations of a joint with backlash).
fn configuration(a: &PoseRecord, b: &PoseRecord) -> Ordering {
    (a.block, a.tool)
        .cmp(&(b.block, b.tool))
        .then_with(|| a.q.iter().map(|&v| bits(v)).cmp(b.q.iter().map(|&v| bits(v))))
        .then_with(|| a.dirs.cmp(&b.dirs))
}

/// A hash of what [`configuration`] compares: equal configurations hash alike.
fn configuration_hash(p: &PoseRecord, h: &mut impl Hasher) {
    (p.block, p.tool, p.q.len()).hash(h);
    p.q.iter().for_each(|&v| bits(v).hash(h));
}

/// A whole row as compared: configuration and reading.
fn row(a: &PoseRecord, b: &PoseRecord) -> Ordering {
    configuration(a, b).then_with(|| {
        a.reading
            .values
            .iter()
            .map(|&v| bits(v))
            .cmp(b.reading.values.iter().map(|&v| bits(v)))
    })
}

/// A hash of what [`row`] compares.
fn row_hash(p: &PoseRecord, h: &mut impl Hasher) {
    configuration_hash(p, h);
    p.reading.values.len().hash(h);
    p.reading.values.iter().for_each(|&v| bits(v).hash(h));
}

/// The count of items that repeat an earlier one's key (equal under `order`), and the
/// first such (item, earlier): the repeat earliest in `items`, with the first item of its
/// key. `hash` feeds a hasher what `order` compares (equal keys hash alike). Memory is one
/// word per item: 32 bits of the key's hash above the item's index, sorted; only items
/// whose hashes collide are compared by `order` (a sort of each collision run by key, ties
/// in file order, so that each key's first item leads its run).
fn repeats(
    items: &[PoseRecord],
    hash: impl Fn(&PoseRecord, &mut DefaultHasher) + Sync,
    order: impl Fn(&PoseRecord, &PoseRecord) -> Ordering,
) -> (usize, Option<(&PoseRecord, &PoseRecord)>) {
    const LOW: u64 = u32::MAX as u64;
    // A pose record is over a hundred bytes: no memory holds 2^32 of them.
    assert!(items.len() as u64 <= LOW, "fewer than 2^32 poses");
    let mut keys: Vec<u64> = items
        .par_iter()
        .enumerate()
        .map(|(i, p)| {
            // Fixed keys: the same order, and so the same first repeat, on every run.
            let mut h = DefaultHasher::new();
            hash(p, &mut h);
            (h.finish() & !LOW) | i as u64
        })
        .collect();
    keys.par_sort_unstable();
    let (mut count, mut first): (usize, Option<(usize, usize)>) = (0, None);
    for run in keys.chunk_by(|a, b| a & !LOW == b & !LOW).filter(|r| r.len() > 1) {
        let mut run: Vec<usize> = run.iter().map(|k| (k & LOW) as usize).collect();
        run.sort_by(|&a, &b| order(&items[a], &items[b]).then(a.cmp(&b)));
        for same in run.chunk_by(|&a, &b| order(&items[a], &items[b]) == Ordering::Equal) {
            count += same.len() - 1;
            if let [earlier, repeat, ..] = *same {
                if first.is_none_or(|(r, _)| repeat < r) {
                    first = Some((repeat, earlier));
                }
            }
        }
    }
    (count, first.map(|(r, e)| (&items[r], &items[e])))
}

/// Whether `total` items with `repeated` repeats exceed [`DUPLICATE_RATIO`].
fn too_many(total: usize, repeated: usize) -> bool {
    total as f64 > DUPLICATE_RATIO * (total - repeated).max(1) as f64
}

/// "line 12 (id 7)" of a pose.
fn at(p: &PoseRecord) -> String {
    if p.line > 0 {
        format!("line {} (id {})", p.line, p.id)
    } else {
        format!("id {}", p.id)
    }
}

/// The warnings about copied rows of `rows` (as read) and repeated configurations of
/// `poses` (samples averaged).
pub fn warnings(rows: &[PoseRecord], poses: &[PoseRecord]) -> Vec<String> {
    let mut w = Vec::new();
    let (copies, first) = repeats(rows, row_hash, row);
    if let (true, Some((p, e))) = (too_many(rows.len(), copies), first) {
        w.push(format!(
            "{copies} of {} calibration rows are exact copies of another row (joint readings and measurement; first: {} repeats {}): copied rows are not new measurements, their noise is not independent, so the standard errors are understated by up to a factor {:.2}{}",
            rows.len(),
            at(p),
            at(e),
            (rows.len() as f64 / (rows.len() - copies).max(1) as f64).sqrt(),
            if rows.len() > poses.len() { " and the repeated samples' scatter (the noise estimate) is too small" } else { "" }
        ));
    }
    let (same, first) = repeats(poses, configuration_hash, configuration);
    if let (true, Some((p, e))) = (too_many(poses.len(), same), first) {
        w.push(format!(
            "{same} of {} calibration poses repeat the joint readings of another pose under another id (first: {} repeats {}), leaving {} distinct configurations: repeated configurations add no information about the geometry beyond averaging the noise (rows of one pose may share an `id` to be averaged as samples)",
            poses.len(),
            at(p),
            at(e),
            poses.len() - same
        ));
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::campaign::Reading;

    fn pose(id: &str, q: f64, x: f64) -> PoseRecord {
        PoseRecord::new(id, 0, vec![q, 0.5], Reading::new(vec![x, 0.0, 0.0]))
    }

    /// Below the ratio nothing is said; above it, copies and repeated configurations are
    /// told apart.
    #[test]
    fn copies_and_repeats_are_counted_against_the_ratio() {
        let distinct: Vec<PoseRecord> = (0..10).map(|i| pose(&i.to_string(), i as f64, i as f64)).collect();
        let mut few = distinct.clone();
        few.push(pose("x", 0.0, 0.0));
        assert!(warnings(&few, &few).is_empty(), "1 of 11 is below the ratio");
        let mut many = distinct.clone();
        for i in 0..3 {
            many.push(pose(&format!("c{i}"), i as f64, i as f64));
        }
        let w = warnings(&many, &many);
        assert_eq!(w.len(), 2, "{w:?}");
        assert!(
            w[0].contains("3 of 13 calibration rows are exact copies") && w[0].contains("1.14"),
            "{}",
            w[0]
        );
        assert!(w[1].contains("10 distinct configurations"), "{}", w[1]);
        // Re-measured configurations (other readings) are repeats, not copies.
        let mut remeasured = distinct;
        for i in 0..3 {
            remeasured.push(pose(&format!("r{i}"), i as f64, i as f64 + 1e-5));
        }
        let w = warnings(&remeasured, &remeasured);
        assert!(w.len() == 1 && w[0].contains("repeat the joint readings"), "{w:?}");
    }

    /// The hashed count and first repeat equal a direct comparison of every pair, with a
    /// real hash and with one under which every item collides (exact comparison alone).
    #[test]
    fn repeats_match_pairwise_comparison() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let items: Vec<PoseRecord> = (0..400)
            .map(|i| {
                let q = f64::from(rng.random_range(0..60u8)) * 0.1;
                let x = f64::from(rng.random_range(0..3u8));
                let mut p = pose(&i.to_string(), if q == 0.0 && rng.random_bool(0.5) { -0.0 } else { q }, x);
                p.tool = rng.random_range(0..2);
                p
            })
            .collect();
        type Order = fn(&PoseRecord, &PoseRecord) -> Ordering;
        type KeyHash = fn(&PoseRecord, &mut DefaultHasher);
        let keys: [(Order, KeyHash); 2] = [(row, row_hash), (configuration, configuration_hash)];
        for (order, hash) in keys {
            let mut count = 0;
            let mut first = None;
            for (i, p) in items.iter().enumerate() {
                if let Some(e) = items[..i].iter().position(|e| order(e, p) == Ordering::Equal) {
                    count += 1;
                    first.get_or_insert((i, e));
                }
            }
            let expected = (count, first.map(|(r, e)| (items[r].id.clone(), items[e].id.clone())));
            let ids = |(n, f): (usize, Option<(&PoseRecord, &PoseRecord)>)| (n, f.map(|(r, e)| (r.id.clone(), e.id.clone())));
            assert!(count > 50, "the draw repeats keys");
            assert_eq!(ids(repeats(&items, hash, order)), expected);
            assert_eq!(ids(repeats(&items, |_, _| {}, order)), expected, "all hashes colliding");
        }
    }
}
