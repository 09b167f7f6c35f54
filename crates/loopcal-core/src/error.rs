//! One error type for the whole numerical core.
//!
//! Every error that reaches a user names where it comes from: the file, and the line or the
//! field at fault. The numerical layers never see file paths: they name the input at fault
//! by its role ([`Source`]: the setup, the calibration data, the validation data) and `io`
//! replaces the role by the file ([`Error::resolve`]). The command maps every variant to
//! exit status 2 (bad input, or a problem that cannot be solved); nothing read from a user
//! file may panic.

use std::fmt;
use std::path::{Path, PathBuf};

/// The role of an input, for errors raised where the file is not known.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// The setup (options, robot, measurement description).
    Setup,
    /// The calibration data.
    Calibration,
    /// The validation data.
    Validation,
}

impl Source {
    fn describe(self) -> &'static str {
        match self {
            Source::Setup => "setup",
            Source::Calibration => "calibration data",
            Source::Validation => "validation data",
        }
    }
}

/// Where in a user's input an error was found.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Location {
    /// The file at fault, if the error comes from a file.
    pub file: Option<PathBuf>,
    /// The role of the input at fault, when the file is not (yet) known.
    pub source: Option<Source>,
    /// 1-based line number in that file.
    pub line: Option<usize>,
    /// The field (TOML key path or CSV column) at fault.
    pub field: Option<String>,
}

impl Location {
    /// A location naming only a file.
    pub fn file(path: impl AsRef<Path>) -> Self {
        Location {
            file: Some(path.as_ref().to_path_buf()),
            ..Default::default()
        }
    }
    /// A location naming an input by its role.
    pub fn of(source: Source) -> Self {
        Location {
            source: Some(source),
            ..Default::default()
        }
    }
    /// Adds a line number.
    pub fn line(mut self, line: usize) -> Self {
        self.line = Some(line);
        self
    }
    /// Adds a field name.
    pub fn field(mut self, field: impl Into<String>) -> Self {
        self.field = Some(field.into());
        self
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut wrote = false;
        if let Some(p) = &self.file {
            write!(f, "{}", p.display())?;
            wrote = true;
        } else if let Some(s) = self.source {
            write!(f, "{}", s.describe())?;
            wrote = true;
        }
        if let Some(l) = self.line {
            write!(f, "{}line {l}", if wrote { ", " } else { "" })?;
            wrote = true;
        }
        if let Some(k) = &self.field {
            write!(f, "{}field `{k}`", if wrote { ", " } else { "" })?;
        }
        Ok(())
    }
}

/// Errors of the numerical core.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The input is malformed or inconsistent.
    #[error("{location}: {message}")]
    Input { location: Location, message: String },
    /// The input is well formed but the problem it states cannot be solved
    /// (too few equations, nothing identifiable, degenerate data).
    #[error("{location}: {message}")]
    Unsolvable { location: Location, message: String },
}

impl Error {
    /// Bad input at `location`.
    pub fn input(location: Location, message: impl Into<String>) -> Self {
        Error::Input {
            location,
            message: message.into(),
        }
    }
    /// An unsolvable problem stated by the input at `location`.
    pub fn unsolvable(location: Location, message: impl Into<String>) -> Self {
        Error::Unsolvable {
            location,
            message: message.into(),
        }
    }
    /// Where the error was found.
    pub fn location(&self) -> &Location {
        match self {
            Error::Input { location, .. } | Error::Unsolvable { location, .. } => location,
        }
    }
    /// The same error with the input role replaced by its file, where `file` knows it.
    pub fn resolve(mut self, file: impl Fn(Source) -> Option<PathBuf>) -> Self {
        let location = match &mut self {
            Error::Input { location, .. } | Error::Unsolvable { location, .. } => location,
        };
        if location.file.is_none() {
            if let Some(p) = location.source.and_then(&file) {
                location.file = Some(p);
            }
        }
        self
    }
}

/// Result alias of the core.
pub type Result<T> = std::result::Result<T, Error>;
