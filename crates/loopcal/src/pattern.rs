//! `loopcal pattern`: calibration point patterns of the heavy-load planar arm (seed 002,
//! sections 4.1 and 4.3) written as a CSV of targets `x, y` (m) and, with `--setup`, the
//! joint angles `q1, q2, q3` (rad) that reach them by the nominal inverse kinematics (the
//! elbow given by `--elbow`, theta3 = 0).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Args, Subcommand};
use loopcal_core::io::output::write_file;
use loopcal_core::io::setup;
use loopcal_core::io::text::shortest;
use loopcal_core::model::planar3::{Elbow, Planar3Arm};
use loopcal_core::planar::patterns;
use loopcal_core::{Error, Location};

/// The patterns.
#[derive(Subcommand)]
pub enum Pattern {
    /// Concentric circles i dr (i = 1.., i dr <= R) with points every dtheta (equation 10);
    /// the paper's 0.6 m, 0.05 m, 20 deg give 216 targets.
    #[command(after_help = "Example:\n  loopcal pattern concentric --radius 0.6 --dr 0.05 --dtheta 20 --out targets.csv")]
    Concentric {
        /// Radius of the working circle (m).
        #[arg(long, allow_hyphen_values = true)]
        radius: f64,
        /// Radius step (m).
        #[arg(long, allow_hyphen_values = true)]
        dr: f64,
        /// Angle step (degrees).
        #[arg(long, allow_hyphen_values = true)]
        dtheta: f64,
        #[command(flatten)]
        common: Common,
    },
    /// A square grid of spacing --step clipped to the working circle (a square workspace).
    #[command(after_help = "Example:\n  loopcal pattern chessboard --radius 0.6 --step 0.1 --out targets.csv")]
    Chessboard {
        /// Radius of the working circle (m).
        #[arg(long, allow_hyphen_values = true)]
        radius: f64,
        /// Grid spacing (m).
        #[arg(long, allow_hyphen_values = true)]
        step: f64,
        #[command(flatten)]
        common: Common,
    },
    /// An equilateral-triangle lattice of side --step clipped to the working circle.
    #[command(after_help = "Example:\n  loopcal pattern triangle --radius 0.6 --step 0.1 --out targets.csv")]
    Triangle {
        /// Radius of the working circle (m).
        #[arg(long, allow_hyphen_values = true)]
        radius: f64,
        /// Triangle side (m).
        #[arg(long, allow_hyphen_values = true)]
        step: f64,
        #[command(flatten)]
        common: Common,
    },
    /// The discretised points of a circular trajectory (a local pattern, section 4.3).
    #[command(
        after_help = "Example:\n  loopcal pattern trajectory --centre 0,0.3 --radius 0.3 --points 100 --setup setup.toml --out local.csv"
    )]
    Trajectory {
        /// Centre X,Y of the circle (m).
        #[arg(long, allow_hyphen_values = true)]
        centre: String,
        /// Radius of the circle (m).
        #[arg(long, allow_hyphen_values = true)]
        radius: f64,
        /// Number of points.
        #[arg(long)]
        points: usize,
        #[command(flatten)]
        common: Common,
    },
}

/// Options of every pattern.
#[derive(Args)]
pub struct Common {
    /// Output CSV.
    #[arg(long)]
    out: PathBuf,
    /// A planar3 setup: adds the joint angles q1..q3 of the nominal inverse kinematics.
    #[arg(long)]
    setup: Option<PathBuf>,
    /// Elbow of the inverse kinematics: "positive" (theta2 - theta1 in [0, pi]) or
    /// "negative".
    #[arg(long, default_value = "positive")]
    elbow: String,
    /// Visit every target from the origin (O -> P1 -> O -> P2 ...), the calibration path of
    /// section 4.1: twice as many rows.
    #[arg(long)]
    from_origin: bool,
}

/// The core's field names as the command's options.
fn as_option(e: Error) -> Error {
    match e {
        Error::Input { location, message } => {
            let field = location.field.map(|f| format!("--{f}"));
            Error::input(Location { field, ..location }, message)
        }
        other => other,
    }
}

fn centre(text: &str) -> Result<[f64; 2], Error> {
    let v: Vec<Option<f64>> = text
        .split(',')
        .map(|s| s.trim().parse::<f64>().ok().filter(|x| x.is_finite()))
        .collect();
    match v.as_slice() {
        [Some(x), Some(y)] => Ok([*x, *y]),
        _ => Err(Error::input(
            Location::default().field("--centre"),
            format!("\"{text}\": give the centre as X,Y in m (two finite numbers)"),
        )),
    }
}

/// Runs `loopcal pattern`.
pub fn run(p: &Pattern, quiet: bool) -> Result<ExitCode, Error> {
    let (points, common) = match p {
        Pattern::Concentric {
            radius,
            dr,
            dtheta,
            common,
        } => {
            let pts = if dtheta.is_finite() && *dtheta > 0.0 {
                patterns::concentric(*radius, *dr, dtheta.to_radians())
            } else {
                Err(Error::input(
                    Location::default().field("dtheta"),
                    format!("{dtheta} deg: must be a positive finite number"),
                ))
            };
            (pts, common)
        }
        Pattern::Chessboard { radius, step, common } => (patterns::chessboard(*radius, *step), common),
        Pattern::Triangle { radius, step, common } => (patterns::triangle(*radius, *step), common),
        Pattern::Trajectory {
            centre: c,
            radius,
            points,
            common,
        } => (
            centre(c).and_then(|c| patterns::trajectory(c, *radius, *points).map_err(as_option)),
            common,
        ),
    };
    let points = points.map_err(as_option)?;
    let elbow = match common.elbow.as_str() {
        "positive" => Elbow::Up,
        "negative" => Elbow::Down,
        other => {
            return Err(Error::input(
                Location::default().field("--elbow"),
                format!("\"{other}\": give \"positive\" or \"negative\""),
            ))
        }
    };
    crate::commands::writable_file(&common.out)?;
    let rows = if common.from_origin {
        patterns::from_origin(&points)
    } else {
        points
    };
    let text = csv(&rows, common.setup.as_deref(), elbow, &common.out)?;
    write_file(&common.out, &text)?;
    if !quiet {
        eprintln!("wrote {} points to {}", rows.len(), common.out.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// The CSV: `x, y` and, with a setup, `q1, q2, q3`.
fn csv(rows: &[[f64; 2]], setup: Option<&Path>, elbow: Elbow, out: &Path) -> Result<String, Error> {
    let mut s = String::new();
    let Some(setup) = setup else {
        s.push_str("x,y\n");
        for p in rows {
            let _ = writeln!(s, "{},{}", shortest(p[0]), shortest(p[1]));
        }
        return Ok(s);
    };
    // The setup's own arm (lengths, offsets, base) at its nominal values.
    let s_up = setup::load(setup)?;
    let arm = s_up.spec.robot.as_any().downcast_ref::<Planar3Arm>().ok_or_else(|| {
        Error::input(
            Location::file(setup).field("robot.model"),
            "`loopcal pattern --setup` needs a planar arm (`model = \"planar3\"`)",
        )
    })?;
    let (_, layout) = s_up.spec.robot.build();
    let phi = layout.nominal();
    let limits = &s_up.spec.limits;
    s.push_str("x,y,q1,q2,q3\n");
    for (k, p) in rows.iter().enumerate() {
        let row = k + 1;
        let q = arm.model.inverse(&phi, *p, 0.0, elbow).map_err(|e| {
            Error::input(
                Location::file(setup).field("robot.lengths"),
                format!("pattern row {row} (line {} of {}): {e}", row + 1, out.display()),
            )
        })?;
        if let Some(j) = (0..3).find(|&j| limits.get(j).is_some_and(|l| q[j] < l.0 || q[j] > l.1)) {
            let lim = limits[j];
            return Err(Error::input(
                Location::file(setup).field("robot.limits"),
                format!(
                    "pattern row {row} (line {} of {}), target ({}, {}): q{} = {} rad is outside the limits [{}, {}]",
                    row + 1,
                    out.display(),
                    p[0],
                    p[1],
                    j + 1,
                    q[j],
                    lim.0,
                    lim.1
                ),
            ));
        }
        let _ = writeln!(
            s,
            "{},{},{},{},{}",
            shortest(p[0]),
            shortest(p[1]),
            shortest(q[0]),
            shortest(q[1]),
            shortest(q[2])
        );
    }
    Ok(s)
}
