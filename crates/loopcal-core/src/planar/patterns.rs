//! Calibration point patterns of seed 002, sections 4.1 and 4.3.
//!
//! - Concentric circles (equation 10): x_ij = i dr cos(j dtheta), y_ij = i dr sin(j dtheta)
//!   for the circles i = 1..I with I dr <= R (the working circle's radius) and the angles
//!   j = 0..J-1 with J = 2 pi / dtheta (rounded down; dtheta must divide the turn within
//!   1e-9). The paper's R = 0.6 m, dr = 0.05 m, dtheta = 20 deg give I = 12 circles of
//!   J = 18 points: 216 targets; visited from the origin, O -> P_11 -> O -> P_12 ... (to
//!   cancel accumulated errors), 432 measured points ([`from_origin`]).
//! - Chessboard (square workspace) and equilateral-triangle lattices, clipped to the
//!   working circle.
//! - Local patterns: the discretised points of a desired trajectory (a circle).

use std::f64::consts::PI;

use crate::error::{Error, Location, Result};

fn positive(value: f64, field: &str, unit: &str) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(Error::input(
            Location::default().field(field),
            format!("{value} {unit}: must be a positive finite number"),
        ))
    }
}

/// Slack for points on the working circle.
const EDGE: f64 = 1e-9;

/// Concentric circles (equation 10) inside the working circle of `radius` (m), with
/// radius step `dr` (m) and angle step `dtheta` (rad), circle by circle, angle by angle.
pub fn concentric(radius: f64, dr: f64, dtheta: f64) -> Result<Vec<[f64; 2]>> {
    positive(radius, "radius", "m")?;
    positive(dr, "dr", "m")?;
    positive(dtheta, "dtheta", "rad")?;
    if dr > radius * (1.0 + EDGE) {
        return Err(Error::input(
            Location::default().field("dr"),
            format!("{dr} m is larger than the working radius {radius} m: no circle fits"),
        ));
    }
    if dtheta > 2.0 * PI * (1.0 + EDGE) {
        return Err(Error::input(
            Location::default().field("dtheta"),
            format!("{} deg is more than a turn", dtheta.to_degrees()),
        ));
    }
    let circles = (radius / dr * (1.0 + EDGE)).floor() as usize;
    let per = (2.0 * PI / dtheta * (1.0 + EDGE)).floor() as usize;
    let mut out = Vec::with_capacity(circles * per);
    for i in 1..=circles {
        for j in 0..per {
            let (r, a) = (i as f64 * dr, j as f64 * dtheta);
            out.push([r * a.cos(), r * a.sin()]);
        }
    }
    Ok(out)
}

/// A square grid of spacing `step` (m) centred on the origin, clipped to the working circle
/// of `radius` (the chessboard pattern of a square workspace), row by row.
pub fn chessboard(radius: f64, step: f64) -> Result<Vec<[f64; 2]>> {
    positive(radius, "radius", "m")?;
    positive(step, "step", "m")?;
    let k = (radius / step * (1.0 + EDGE)).floor() as i64;
    let mut out = Vec::new();
    for iy in -k..=k {
        for ix in -k..=k {
            let p = [ix as f64 * step, iy as f64 * step];
            if p[0].hypot(p[1]) <= radius * (1.0 + EDGE) {
                out.push(p);
            }
        }
    }
    Ok(out)
}

/// An equilateral-triangle lattice of side `step` (m) through the origin (rows step
/// sqrt(3)/2 apart, every other row shifted by step/2), clipped to the working circle of
/// `radius`, row by row.
pub fn triangle(radius: f64, step: f64) -> Result<Vec<[f64; 2]>> {
    positive(radius, "radius", "m")?;
    positive(step, "step", "m")?;
    let h = step * 3f64.sqrt() / 2.0;
    let rows = (radius / h * (1.0 + EDGE)).floor() as i64;
    let k = (radius / step * (1.0 + EDGE)).floor() as i64 + 1;
    let mut out = Vec::new();
    for iy in -rows..=rows {
        let shift = if iy.rem_euclid(2) == 1 { step / 2.0 } else { 0.0 };
        for ix in -k..=k {
            let p = [ix as f64 * step + shift, iy as f64 * h];
            if p[0].hypot(p[1]) <= radius * (1.0 + EDGE) {
                out.push(p);
            }
        }
    }
    Ok(out)
}

/// A local pattern (section 4.3): `points` points of the circle of `radius` about `centre`,
/// at angles 2 pi k / points from the +x direction, k = 0..points-1.
pub fn trajectory(centre: [f64; 2], radius: f64, points: usize) -> Result<Vec<[f64; 2]>> {
    positive(radius, "radius", "m")?;
    if !(centre[0].is_finite() && centre[1].is_finite()) {
        return Err(Error::input(Location::default().field("centre"), "the centre must be finite"));
    }
    if points == 0 {
        return Err(Error::input(Location::default().field("points"), "at least one point"));
    }
    Ok((0..points)
        .map(|k| {
            let a = 2.0 * PI * k as f64 / points as f64;
            [centre[0] + radius * a.cos(), centre[1] + radius * a.sin()]
        })
        .collect())
}

/// The calibration path of section 4.1: the origin before every target,
/// O -> P1 -> O -> P2 -> ... (twice as many points as targets).
pub fn from_origin(targets: &[[f64; 2]]) -> Vec<[f64; 2]> {
    targets.iter().flat_map(|p| [[0.0, 0.0], *p]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_papers_pattern_has_216_targets_and_432_points() {
        let p = concentric(0.6, 0.05, 20f64.to_radians()).unwrap();
        // 12 circles (0.05 .. 0.6 m) x 18 angles (0 .. 340 deg).
        assert_eq!(p.len(), 216);
        assert_eq!(from_origin(&p).len(), 432);
        let radii: Vec<f64> = p.iter().map(|q| q[0].hypot(q[1])).collect();
        assert!((radii[0] - 0.05).abs() < 1e-15 && (radii[215] - 0.6).abs() < 1e-12);
        assert!((p[17][1].atan2(p[17][0]).to_degrees() + 20.0).abs() < 1e-9, "{:?}", p[17]);
        let o = from_origin(&p);
        assert_eq!(o[0], [0.0, 0.0]);
        assert_eq!(o[431], p[215]);
    }

    #[test]
    fn grids_stay_inside_the_circle() {
        let c = chessboard(0.6, 0.1).unwrap();
        assert!(c.iter().all(|p| p[0].hypot(p[1]) <= 0.6 + 1e-12));
        // 13 x 13 grid points minus the corners beyond 0.6 m: count directly.
        let direct = (-6..=6)
            .flat_map(|i| (-6..=6).map(move |j| (i, j)))
            .filter(|(i, j)| i * i + j * j <= 36)
            .count();
        assert_eq!(c.len(), direct);
        let t = triangle(0.6, 0.1).unwrap();
        assert!(t.iter().all(|p| p[0].hypot(p[1]) <= 0.6 + 1e-12));
        // Nearest neighbours of the origin are 0.1 m away, six of them.
        let near = t.iter().filter(|p| (p[0].hypot(p[1]) - 0.1).abs() < 1e-12).count();
        assert_eq!(near, 6);
        // Lattice density 2 / (sqrt(3) step^2) times the circle's area, within the rim.
        let expected = PI * 0.36 * 2.0 / (3f64.sqrt() * 0.01);
        assert!((t.len() as f64 / expected - 1.0).abs() < 0.1, "{} vs {expected}", t.len());
    }

    #[test]
    fn trajectory_points_lie_on_the_circle() {
        let t = trajectory([0.3, 0.0], 0.2, 100).unwrap();
        assert_eq!(t.len(), 100);
        assert!(t.iter().all(|p| ((p[0] - 0.3).hypot(p[1]) - 0.2).abs() < 1e-15));
        assert_eq!(t[0], [0.5, 0.0]);
    }

    #[test]
    fn bad_steps_are_errors() {
        for (r, dr, dt, field) in [
            (0.0, 0.05, 0.3, "radius"),
            (0.6, -0.05, 0.3, "dr"),
            (0.6, 0.05, 0.0, "dtheta"),
            (0.6, 0.7, 0.3, "dr"),
            (0.6, 0.05, f64::NAN, "dtheta"),
        ] {
            let e = concentric(r, dr, dt).unwrap_err();
            assert_eq!(e.location().field.as_deref(), Some(field), "{e}");
        }
        assert!(chessboard(0.6, 0.0).is_err() && triangle(-1.0, 0.1).is_err());
        assert!(trajectory([0.0, 0.0], 0.2, 0).is_err());
    }
}
