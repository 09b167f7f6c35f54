//! Repeated configurations and copied rows. Poses that repeat the joint readings of another
//! pose add no information about the geometry beyond averaging the noise; rows that are
//! exact copies of another row (joint readings and measurement alike) are not new
//! measurements at all, so their noise is not independent and the standard errors, which
//! count every row, are too small. Rows sharing an `id` are repeated samples (averaged
//! before fitting, [`crate::calibrate::samples`]) and are compared as the averaged poses.

use std::cmp::Ordering;

use rayon::slice::ParallelSliceMut;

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

/// The count of items that repeat an earlier one's key (equal under `order`), and the
/// first such (item, earlier): the repeat earliest in `items`, with the first item of its
/// key. The items' indices are sorted by key rather than hashed, so that memory is one
/// index per item whatever the key.
fn repeats(
    items: &[PoseRecord],
    order: impl Fn(&PoseRecord, &PoseRecord) -> Ordering + Sync,
) -> (usize, Option<(&PoseRecord, &PoseRecord)>) {
    let mut sorted: Vec<usize> = (0..items.len()).collect();
    // Ties in file order: each key's first item leads its run.
    sorted.par_sort_unstable_by(|&a, &b| order(&items[a], &items[b]).then(a.cmp(&b)));
    let (mut count, mut first): (usize, Option<(usize, usize)>) = (0, None);
    for run in sorted.chunk_by(|&a, &b| order(&items[a], &items[b]) == Ordering::Equal) {
        count += run.len() - 1;
        if let [earlier, repeat, ..] = *run {
            if first.is_none_or(|(r, _)| repeat < r) {
                first = Some((repeat, earlier));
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
    let (copies, first) = repeats(rows, row);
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
    let (same, first) = repeats(poses, configuration);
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
        PoseRecord {
            id: id.into(),
            line: 0,
            q: smallvec::smallvec![q, 0.5],
            reading: Reading::new(vec![x, 0.0, 0.0]),
            tool: 0,
            block: 0,
            target: None,
            joint: None,
            dirs: Default::default(),
        }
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
}
