//! Pose data given as marker points on a calibration frame (seed 003's six IREDs): each
//! row's measured markers registered rigidly (Kabsch, [`crate::geometry::register`]) onto
//! the frame's marker coordinates give the frame's pose in the measurement frame; the
//! registration residuals are reported ([`MarkerFit`]).

use std::path::Path;

use nalgebra::{Point3, Vector3};

use crate::campaign::{Campaign, MarkerFit, PoseRecord};
use crate::error::{Error, Location, Result};
use crate::geometry::register::register;
use crate::loops::LoopKind;

/// The pose campaign of marker records `points` (one record per marker per row, markers in
/// `frame` order), read from `path`.
pub fn poses_of(points: Campaign, frame: &[Vector3<f64>], pose: &'static dyn LoopKind, path: &Path) -> Result<Campaign> {
    let k = frame.len();
    let mut poses = Vec::with_capacity(points.poses.len() / k.max(1));
    let (mut ss, mut count, mut worst) = (0.0, 0usize, (0.0, 0usize));
    for row in points.poses.chunks(k) {
        let first = &row[0];
        if row.len() != k || row.iter().any(|r| r.line != first.line) {
            return Err(Error::input(
                Location::file(path).line(first.line()),
                format!("expected the {k} markers of the calibration frame on every row"),
            ));
        }
        let measured: Vec<Vector3<f64>> = row
            .iter()
            .map(|r| Vector3::new(r.reading.values[0], r.reading.values[1], r.reading.values[2]))
            .collect();
        let t = register(frame, &measured).map_err(|e| {
            Error::input(
                Location::file(path).line(first.line()),
                format!("the markers of this row do not fix the frame's pose ({e:?})"),
            )
        })?;
        let row_ss: f64 = frame
            .iter()
            .zip(&measured)
            .map(|(a, b)| ((t * Point3::from(*a)).coords - b).norm_squared())
            .sum();
        ss += row_ss;
        count += k;
        let row_rms = (row_ss / k as f64).sqrt();
        if row_rms > worst.0 {
            worst = (row_rms, first.line());
        }
        let q = t.rotation.quaternion();
        let values = vec![t.translation.x, t.translation.y, t.translation.z, q.w, q.i, q.j, q.k];
        let reading = pose
            .reading(values)
            .map_err(|e| Error::input(Location::file(path).line(first.line()).field(e.column), e.message))?;
        poses.push(PoseRecord {
            reading,
            tool: 0,
            ..first.clone()
        });
    }
    Ok(Campaign {
        marker_fit: Some(MarkerFit {
            rows: poses.len(),
            markers: k,
            rms: (ss / count.max(1) as f64).sqrt(),
            max: worst.0,
            max_line: worst.1,
        }),
        poses,
        warnings: points.warnings,
    })
}
