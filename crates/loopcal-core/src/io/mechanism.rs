//! Mechanism files (`loopcal index`, exchange format "Mechanism file"): TOML read with spans
//! so that every error names the file, line and field; the checks themselves are
//! [`crate::mechanism::Mechanism::checked`].

use std::ops::Range;
use std::path::Path;

use serde::Deserialize;
use toml::{Spanned, Value};

use super::text::LineIndex;
use super::toml_errors::{located_toml_error, read_text};
use crate::error::{Error, Location, Result};
use crate::mechanism::{Joint, JointField, JointKind, JointType, Mechanism, Site, Space};

/// Reads and checks a mechanism file (format in the module docs and `exchange-format.md`).
/// Errors name the file and the line and field at fault.
pub fn load(path: &Path) -> Result<Mechanism> {
    parse(&read_text(path)?, path)
}

#[derive(Deserialize)]
struct RawFile {
    mechanism: Option<Spanned<RawMechanism>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields, expecting = "a [mechanism] table")]
struct RawMechanism {
    name: Option<Spanned<Value>>,
    space: Option<Spanned<Value>>,
    links: Option<Spanned<Value>>,
    parameters: Option<Spanned<Value>>,
    joints: Option<Spanned<Vec<Spanned<RawJoint>>>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields, expecting = "a table of a joint")]
struct RawJoint {
    name: Option<Spanned<Value>>,
    #[serde(rename = "type")]
    kind: Option<Spanned<Value>>,
    freedom: Option<Spanned<Value>>,
    between: Option<Spanned<Value>>,
    sensed: Option<Spanned<Value>>,
}

/// Lines of one joint's fields, for messages.
struct JointLines {
    kind: usize,
    between: usize,
    sensed: usize,
}

/// Parses and checks the text of a mechanism file; `path` is only used in messages.
///
/// Checks, each reported with the file, line and field: TOML syntax; a `[mechanism]` table
/// with a known `space` and a positive integer `links`; per joint exactly one of a known
/// `type` or a `freedom` in 0..=lambda, `between` two existing, different links, `sensed` a
/// non-negative integer not above the joint's freedom (seed section 3.2); no unknown keys;
/// every link reachable from link 0.
pub fn parse(text: &str, path: &Path) -> Result<Mechanism> {
    let raw: RawFile = toml::from_str(text).map_err(|e| toml_error(text, path, &e))?;
    let lines_of = LineIndex::new(text);
    let line = |span: Range<usize>| lines_of.line(span.start);
    let at = |span: Range<usize>, field: &str| Location::file(path).line(line(span)).field(field);

    let Some(mech) = raw.mechanism else {
        return Err(Error::input(
            Location::file(path).field("mechanism"),
            "no [mechanism] table: a mechanism file gives `[mechanism]` with `space` and \
             `links`, and one `[[mechanism.joints]]` table per joint",
        ));
    };
    let mech_line = line(mech.span());
    let mech = mech.into_inner();
    let missing = |field: &str, what: &str| {
        Error::input(
            Location::file(path).line(mech_line).field(field),
            format!("missing `{}` in [mechanism]: {what}", last_key(field)),
        )
    };

    let name = match mech.name {
        Some(v) => Some(string(&v, at(v.span(), "mechanism.name"))?),
        None => None,
    };
    let space_value = mech.space.ok_or_else(|| {
        missing(
            "mechanism.space",
            "give \"spatial\" (lambda = 6), \"planar\" or \"spherical\" (lambda = 3)",
        )
    })?;
    let space_loc = at(space_value.span(), "mechanism.space");
    let space_name = string(&space_value, space_loc.clone())?;
    let space = Space::from_name(&space_name).ok_or_else(|| {
        Error::input(
            space_loc,
            format!(
                "unknown space {space_name:?}: expected \"spatial\" (lambda = 6), \"planar\" or \
                 \"spherical\" (lambda = 3)"
            ),
        )
    })?;
    let links_value = mech
        .links
        .ok_or_else(|| missing("mechanism.links", "give the number of links, ground and measurement links included"))?;
    let links_line = line(links_value.span());
    let links = count(&links_value, at(links_value.span(), "mechanism.links"))?;
    let parameters = match mech.parameters {
        Some(v) => Some(count(&v, at(v.span(), "mechanism.parameters"))?),
        None => None,
    };

    let raw_joints = match mech.joints {
        Some(j) => j.into_inner(),
        None => Vec::new(),
    };
    let mut joints = Vec::with_capacity(raw_joints.len());
    let mut lines = Vec::with_capacity(raw_joints.len());
    for (k, spanned) in raw_joints.into_iter().enumerate() {
        let whole = line(spanned.span());
        let j = spanned.into_inner();
        let field = |f: &str| format!("mechanism.joints[{k}].{f}");
        let here = |v: &Spanned<Value>, f: &str| at(v.span(), &field(f));

        let name = match &j.name {
            Some(v) => Some(string(v, here(v, "name"))?),
            None => None,
        };
        let (kind, kind_line) = match (&j.kind, &j.freedom) {
            (Some(t), Some(f)) => {
                return Err(Error::input(
                    here(f, "freedom"),
                    format!(
                        "joint {k} gives both `type` (line {}) and `freedom`: give one of them",
                        line(t.span())
                    ),
                ))
            }
            (None, None) => {
                return Err(Error::input(
                    Location::file(path).line(whole).field(format!("mechanism.joints[{k}]")),
                    format!(
                        "joint {k} has neither `type` nor `freedom`: give `type` (one of {}) \
                         or `freedom = k`",
                        type_list()
                    ),
                ))
            }
            (Some(t), None) => {
                let loc = here(t, "type");
                let s = string(t, loc.clone())?;
                let jt = JointType::from_name(&s).ok_or_else(|| {
                    Error::input(
                        loc,
                        format!(
                            "unknown joint type {s:?}: expected one of {} (or `freedom = k` \
                             instead of `type`)",
                            type_list()
                        ),
                    )
                })?;
                (JointKind::Type(jt), line(t.span()))
            }
            (None, Some(f)) => (JointKind::Freedom(count(f, here(f, "freedom"))?), line(f.span())),
        };
        let (between, between_line) = match &j.between {
            Some(v) => (link_pair(v, here(v, "between"))?, line(v.span())),
            None => {
                return Err(Error::input(
                    Location::file(path).line(whole).field(field("between")),
                    format!("joint {k} has no `between`: give the two links it connects, e.g. between = [0, 1]"),
                ))
            }
        };
        let (sensed, sensed_line) = match &j.sensed {
            Some(v) => (count(v, here(v, "sensed"))?, line(v.span())),
            None => (0, whole),
        };
        joints.push(Joint {
            name,
            kind,
            between,
            sensed,
        });
        lines.push(JointLines {
            kind: kind_line,
            between: between_line,
            sensed: sensed_line,
        });
    }

    Mechanism::checked(name, space, links, joints, parameters, &|site, joints| {
        let line = match site {
            Site::Links => links_line,
            Site::Joint(k, f) => match f {
                JointField::Kind => lines[k].kind,
                JointField::Between => lines[k].between,
                JointField::Sensed => lines[k].sensed,
            },
        };
        Location::file(path).line(line).field(site.field(joints))
    })
}

fn last_key(field: &str) -> &str {
    field.rsplit('.').next().unwrap_or(field)
}

fn type_list() -> String {
    let names: Vec<&str> = JointType::ALL.iter().map(|t| t.name()).collect();
    names.join(", ")
}

fn type_name(v: &Value) -> &'static str {
    match v {
        Value::String(_) => "a string",
        Value::Integer(_) => "an integer",
        Value::Float(_) => "a float",
        Value::Boolean(_) => "a boolean",
        Value::Datetime(_) => "a date",
        Value::Array(_) => "an array",
        Value::Table(_) => "a table",
    }
}

fn string(v: &Spanned<Value>, loc: Location) -> Result<String> {
    match v.get_ref() {
        Value::String(s) => Ok(s.clone()),
        other => Err(Error::input(loc, format!("expected a string, found {}", type_name(other)))),
    }
}

fn non_negative(v: &Value, loc: Location) -> Result<usize> {
    match v {
        Value::Integer(i) if *i < 0 => Err(Error::input(loc, format!("must not be negative, found {i}"))),
        Value::Integer(i) => usize::try_from(*i).map_err(|_| Error::input(loc, format!("{i} is too large"))),
        other => Err(Error::input(
            loc,
            format!("expected a non-negative integer, found {}", type_name(other)),
        )),
    }
}

fn count(v: &Spanned<Value>, loc: Location) -> Result<usize> {
    non_negative(v.get_ref(), loc)
}

fn link_pair(v: &Spanned<Value>, loc: Location) -> Result<[usize; 2]> {
    match v.get_ref() {
        Value::Array(items) if items.len() == 2 => {
            let a = non_negative(&items[0], loc.clone()).map_err(|e| relabel(e, "the first link index"))?;
            let b = non_negative(&items[1], loc.clone()).map_err(|e| relabel(e, "the second link index"))?;
            Ok([a, b])
        }
        Value::Array(items) => Err(Error::input(
            loc,
            format!(
                "expected two link indices, e.g. [0, 1], found {} value{}",
                items.len(),
                if items.len() == 1 { "" } else { "s" }
            ),
        )),
        other => Err(Error::input(
            loc,
            format!("expected two link indices, e.g. [0, 1], found {}", type_name(other)),
        )),
    }
}

fn relabel(e: Error, what: &str) -> Error {
    match e {
        Error::Input { location, message } => Error::input(location, format!("{what} {message}")),
        other => other,
    }
}

/// A TOML or shape error of the file, with its line and, where it can be found, its field;
/// a wrong type is described by what the mechanism file expects there.
fn toml_error(text: &str, path: &Path, e: &toml::de::Error) -> Error {
    located_toml_error(text, path, e, &|field: &str| {
        if field == "mechanism" {
            Some("a [mechanism] table".to_string())
        } else if field == "mechanism.joints" {
            Some("an array of tables, one [[mechanism.joints]] per joint".to_string())
        } else if field.starts_with("mechanism.joints[") {
            Some("a table of a joint, with `type` or `freedom`, `between` and `sensed`".to_string())
        } else {
            None
        }
    })
}
