//! `loopcal convert`: a DH/MDH setup to URDF, or a URDF chain to a DH/MDH table.

use std::fmt::Write;
use std::path::Path;
use std::process::ExitCode;

use loopcal_core::io::output::write_file;
use loopcal_core::io::setup;
use loopcal_core::io::urdf::{load_chain, serial_to_urdf_with_limits};
use loopcal_core::model::convert::urdf_to_serial_at;
use loopcal_core::model::serial::{Convention, SerialArm};
use loopcal_core::model::JointType;
use loopcal_core::{Error, Location};

/// A value as written: round-off below 1e-9 (an angle of 9.9e-40 from the line geometry)
/// written as 0.
fn clean(v: f64) -> f64 {
    if v.abs() < 1e-9 {
        0.0
    } else {
        v
    }
}

/// A DH/MDH table as the setup file's `[robot]` section (SI units), with the joints'
/// `limits` where they are known (URDF limits, in readings).
fn robot_toml(arm: &SerialArm, name: &str, limits: &[Option<(f64, f64)>]) -> String {
    let mut t = String::new();
    let conv = match arm.convention {
        Convention::Dh => "dh",
        Convention::Mdh => "mdh",
    };
    let _ = writeln!(t, "[robot]\nname = \"{name}\"\nconvention = \"{conv}\"\n");
    for (k, j) in arm.joints.iter().enumerate() {
        let kind = match j.joint_type {
            JointType::Revolute => "revolute",
            JointType::Prismatic => "prismatic",
        };
        let _ = write!(
            t,
            "[[robot.joints]]\ntype = \"{kind}\"\na = {:?}\nalpha = {:?}\nd = {:?}\ntheta = {:?}\n",
            clean(j.a),
            clean(j.alpha),
            clean(j.d),
            clean(j.theta)
        );
        if let Some(Some((lo, hi))) = limits.get(k) {
            let _ = writeln!(t, "limits = [{lo:?}, {hi:?}]");
        }
        t.push('\n');
    }
    let f = |x: [f64; 3]| format!("[{:?}, {:?}, {:?}]", clean(x[0]), clean(x[1]), clean(x[2]));
    let _ = writeln!(t, "[robot.base]\nxyz = {}\nrpy = {}\n", f(arm.base.xyz), f(arm.base.rpy));
    let _ = writeln!(t, "[robot.tool]\nxyz = {}\nrpy = {}", f(arm.tools[0].xyz), f(arm.tools[0].rpy));
    t
}

/// Converts `input`: a setup TOML with a DH/MDH robot becomes a URDF file at `out`; a URDF
/// file (with `base_link` and `tip_link`) becomes a `[robot]` table in `convention`,
/// printed or written to `out`.
pub fn run(
    input: &Path,
    out: Option<&Path>,
    (base_link, tip_link, flange_link): (Option<&str>, Option<&str>, Option<&str>),
    convention: &str,
) -> Result<ExitCode, Error> {
    if let Some(p) = out {
        crate::commands::writable_file(p)?;
    }
    let is_urdf = input.extension().is_some_and(|e| e == "urdf" || e == "xml");
    let conv = match convention {
        "dh" => Convention::Dh,
        "mdh" => Convention::Mdh,
        other => {
            return Err(Error::input(
                Location::default().field("--convention"),
                format!("`{other}` is not dh or mdh"),
            ))
        }
    };
    let text = if is_urdf {
        let (Some(b), Some(t)) = (base_link, tip_link) else {
            return Err(Error::input(
                Location::default().field("--base-link"),
                "a URDF input needs --base-link and --tip-link",
            ));
        };
        let chain = load_chain(input, b, t)?;
        let arm = urdf_to_serial_at(&chain, conv, flange_link)?;
        let limits: Vec<Option<(f64, f64)>> = chain.movable().map(|j| j.limits).collect();
        robot_toml(&arm, &chain.robot_name, &limits)
    } else {
        let s = setup::load(input)?;
        let Some(arm) = s.spec.robot.as_any().downcast_ref::<SerialArm>() else {
            return Err(Error::input(
                Location::file(input).field("robot.urdf"),
                "the setup's robot is already a URDF",
            ));
        };
        serial_to_urdf_with_limits(arm, &s.name, &s.spec.limits)
    };
    match out {
        Some(p) => write_file(p, &text)?,
        None => print!("{text}"),
    }
    Ok(ExitCode::SUCCESS)
}
