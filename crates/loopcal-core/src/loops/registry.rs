//! The loop kinds known by name: the built-in ones, in the order the exchange format lists
//! them, and any registered at run time (a new kind is one file and one line below, or one
//! call to [`register`] from outside the library).

use std::sync::{LazyLock, RwLock};

use super::LoopKind;

/// The built-in kinds (one registration line each).
fn builtin() -> Vec<&'static dyn LoopKind> {
    vec![
        &super::position::Position,
        &super::pose::Pose,
        &super::pose5::Pose5,
        &super::distance::Distance,
        &super::ballbar::Ballbar,
        &super::plane::Plane,
        &super::line::Line,
        &super::point::Point,
        &super::line_orientation::LINE_ORIENTATION,
        &super::hinge::HINGE,
        &super::rigid::Rigid,
        &super::theodolite::Theodolite,
        &super::statics::Wrench,
        &super::statics::Twist,
    ]
}

static KINDS: LazyLock<RwLock<Vec<&'static dyn LoopKind>>> = LazyLock::new(|| RwLock::new(builtin()));

/// Every known kind, built-in ones first.
pub fn all() -> Vec<&'static dyn LoopKind> {
    KINDS.read().unwrap_or_else(|e| e.into_inner()).clone()
}

/// The kind called `name`.
pub fn find(name: &str) -> Option<&'static dyn LoopKind> {
    all().into_iter().find(|k| k.name() == name)
}

/// Names of every known kind, in order.
pub fn names() -> Vec<&'static str> {
    all().iter().map(|k| k.name()).collect()
}

/// Makes `kind` known by its name; refused when the name is taken.
pub fn register(kind: &'static dyn LoopKind) -> Result<(), String> {
    let mut kinds = KINDS.write().unwrap_or_else(|e| e.into_inner());
    if kinds.iter().any(|k| k.name() == kind.name()) {
        return Err(format!("a loop kind named `{}` is already registered", kind.name()));
    }
    kinds.push(kind);
    Ok(())
}
