//! The robot of a `planar3` setup (the heavy-load planar arm of seed 002), read for
//! `loopcal pattern --setup`: `[robot] model = "planar3"`, `lengths` (nominal l1, l2, l3 in
//! m) and the optional `limits` (per angle, rad). Only these keys are read; the rest of
//! the setup (measurement, method) is left to the setup parser. A stand-in until the
//! setup parser reads `planar3` itself.

use std::path::Path;

use serde::Deserialize;

use super::toml_errors::{key_line, located_toml_error, read_text};
use super::MAX_MAGNITUDE;
use crate::error::{Error, Location, Result};

/// The planar arm of a setup.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanarRobot {
    /// Nominal l1, l2, l3 (m).
    pub lengths: [f64; 3],
    /// Per angle (lower, upper) (rad), when the setup gives them.
    pub limits: Option<[[f64; 2]; 3]>,
}

#[derive(Deserialize)]
struct File {
    robot: Option<Robot>,
}

#[derive(Deserialize)]
struct Robot {
    model: Option<String>,
    lengths: Option<Vec<f64>>,
    limits: Option<Vec<Vec<f64>>>,
}

/// Reads the `[robot]` table of the planar setup at `path`.
pub fn load_robot(path: &Path) -> Result<PlanarRobot> {
    let text = read_text(path)?;
    parse_robot(&text, path)
}

/// [`load_robot`] on the setup's text (errors name `path`).
pub fn parse_robot(text: &str, path: &Path) -> Result<PlanarRobot> {
    let file: File = toml::from_str(text).map_err(|e| {
        located_toml_error(text, path, &e, &|field: &str| match field {
            "robot.model" => Some("a string".into()),
            "robot.lengths" => Some("an array of three numbers (m)".into()),
            "robot.limits" => Some("an array of three [lower, upper] pairs (rad)".into()),
            _ => None,
        })
    })?;
    let at = |key: &str| {
        let loc = Location::file(path).field(format!("robot.{key}"));
        match key_line(text, key) {
            Some(l) => loc.line(l),
            None => loc,
        }
    };
    let Some(robot) = file.robot else {
        return Err(Error::input(
            Location::file(path).field("robot"),
            "missing table [robot] (model = \"planar3\", lengths)",
        ));
    };
    match robot.model.as_deref() {
        Some("planar3") => {}
        Some(other) => {
            return Err(Error::input(
                at("model"),
                format!("model \"{other}\": patterns with joint angles need the planar arm, model = \"planar3\""),
            ))
        }
        None => {
            return Err(Error::input(
                Location::file(path).field("robot.model"),
                "missing `model` (\"planar3\")",
            ))
        }
    }
    let Some(lengths) = robot.lengths else {
        return Err(Error::input(
            Location::file(path).field("robot.lengths"),
            "missing `lengths` (nominal l1, l2, l3 in m)",
        ));
    };
    if lengths.len() != 3 {
        return Err(Error::input(
            at("lengths"),
            format!(
                "{} lengths: the planar arm has three (l1, l2, l3 in m; l3 = 0 for the reflector)",
                lengths.len()
            ),
        ));
    }
    for (i, &l) in lengths.iter().enumerate() {
        let ok = l.is_finite() && l.abs() <= MAX_MAGNITUDE && if i < 2 { l > 0.0 } else { l >= 0.0 };
        if !ok {
            return Err(Error::input(
                at("lengths"),
                format!("l{} = {l}: l1 and l2 must be positive, l3 zero or positive (m)", i + 1),
            ));
        }
    }
    let limits = match robot.limits {
        None => None,
        Some(v) => {
            if v.len() != 3 {
                return Err(Error::input(
                    at("limits"),
                    format!("{} pairs: give one [lower, upper] per angle (three)", v.len()),
                ));
            }
            let mut out = [[0.0; 2]; 3];
            for (i, pair) in v.iter().enumerate() {
                let ok = pair.len() == 2 && pair.iter().all(|x| x.is_finite()) && pair[0] < pair[1];
                if !ok {
                    return Err(Error::input(
                        at("limits"),
                        format!(
                            "limits of theta{}: {pair:?} is not a [lower, upper] pair with lower < upper (rad)",
                            i + 1
                        ),
                    ));
                }
                out[i] = [pair[0], pair[1]];
            }
            Some(out)
        }
    };
    Ok(PlanarRobot {
        lengths: [lengths[0], lengths[1], lengths[2]],
        limits,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<PlanarRobot> {
        parse_robot(text, Path::new("s.toml"))
    }

    #[test]
    fn reads_the_spec_example() {
        let r = parse(
            "[robot]\nmodel = \"planar3\"\nlengths = [0.35, 0.35, 0.0]\nlimits = [[-3.0, 3.0], [-3.0, 3.0], [-2.5, 2.5]]\n\n[measurement]\nkind = \"position\"\nsigma = 2.0e-5\n",
        )
        .unwrap();
        assert_eq!(r.lengths, [0.35, 0.35, 0.0]);
        assert_eq!(r.limits.unwrap()[2], [-2.5, 2.5]);
    }

    #[test]
    fn bad_robots_name_the_field_and_line() {
        for (text, field, line, words) in [
            (
                "[robot]\nmodel = \"planar3\"\nlengths = [0.3, 0.3]\n",
                "robot.lengths",
                Some(3),
                "2 lengths",
            ),
            (
                "[robot]\nmodel = \"dh\"\nlengths = [0.3, 0.3, 0.0]\n",
                "robot.model",
                Some(2),
                "planar3",
            ),
            (
                "[robot]\nmodel = \"planar3\"\nlengths = [0.3, -0.3, 0.0]\n",
                "robot.lengths",
                Some(3),
                "l2 = -0.3",
            ),
            ("[robot]\nmodel = \"planar3\"\n", "robot.lengths", None, "missing"),
            (
                "[robot]\nmodel = \"planar3\"\nlengths = [0.3, 0.3, 0.0]\nlimits = [[1, 0], [0, 1], [0, 1]]\n",
                "robot.limits",
                Some(4),
                "theta1",
            ),
            ("[measurement]\nkind = \"position\"\n", "robot", None, "[robot]"),
        ] {
            let e = parse(text).unwrap_err();
            assert_eq!(e.location().field.as_deref(), Some(field), "{e}");
            assert_eq!(e.location().line, line, "{e}");
            assert!(e.to_string().contains(words) && e.to_string().contains("s.toml"), "{e}");
        }
        let e = parse("[robot]\nmodel = \"planar3\"\nlengths = \"long\"\n").unwrap_err();
        assert_eq!(e.location().line, Some(3), "{e}");
    }
}
