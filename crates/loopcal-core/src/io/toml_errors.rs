//! Errors of TOML files that name the file, the line and, where it can be found, the
//! field; and the line of a key.

use std::ops::Range;
use std::path::Path;

use toml::Spanned;

use super::text::{column_of, line_of};
use crate::error::{Error, Location, Result};

/// The checks [`read_text`] makes before reading: a regular file within the size loopcal
/// reads.
pub(crate) fn check_readable(path: &Path) -> Result<()> {
    let fail = |why: String| Error::input(Location::file(path), why);
    let meta = std::fs::metadata(path).map_err(|e| fail(format!("cannot read file: {e}")))?;
    if !meta.is_file() {
        return Err(fail("not a regular file (a folder, a device or a pipe): give a text file".into()));
    }
    if meta.len() > MAX_FILE_BYTES {
        return Err(fail(format!(
            "{} bytes: larger than the {} GiB loopcal reads",
            meta.len(),
            MAX_FILE_BYTES >> 30
        )));
    }
    Ok(())
}

/// The error of a byte that is not UTF-8 after `newlines` line ends, at byte `column` of
/// its line, as [`read_text`] words it.
pub(crate) fn not_utf8(path: &Path, newlines: usize, column: usize) -> Error {
    Error::input(
        Location::file(path).line(newlines + 1),
        format!("not UTF-8 text: an invalid byte at column {column} (save the file as UTF-8)"),
    )
}

/// Checks, reading `path` in pieces (memory independent of its size), what [`read_text`]
/// checks, with the same errors; returns whether the text is empty or blank.
pub fn check_text(path: &Path) -> Result<bool> {
    use std::io::Read;
    let fail = |why: String| Error::input(Location::file(path), why);
    check_readable(path)?;
    let mut file = std::fs::File::open(path).map_err(|e| fail(format!("cannot read file: {e}")))?;
    let mut buf = vec![0u8; 1 << 20];
    // Bytes of an incomplete character carried to the next piece.
    let mut carry = 0;
    let (mut offset, mut newlines, mut line_start, mut blank) = (0usize, 0usize, 0usize, true);
    loop {
        let got = file.read(&mut buf[carry..]).map_err(|e| fail(format!("cannot read file: {e}")))?;
        let len = carry + got;
        let (valid, rest) = match std::str::from_utf8(&buf[..len]) {
            Ok(t) => (t, 0),
            Err(e) if e.error_len().is_none() && got > 0 => {
                let at = e.valid_up_to();
                (std::str::from_utf8(&buf[..at]).expect("valid prefix"), len - at)
            }
            Err(e) => {
                let at = e.valid_up_to();
                let piece = &buf[..at];
                let nl = piece.iter().filter(|&&b| b == b'\n').count();
                let start = piece.iter().rposition(|&b| b == b'\n').map_or(line_start, |i| offset + i + 1);
                return Err(not_utf8(path, newlines + nl, offset + at - start + 1));
            }
        };
        blank &= valid.trim().is_empty();
        let bytes = valid.as_bytes();
        newlines += bytes.iter().filter(|&&b| b == b'\n').count();
        if let Some(i) = bytes.iter().rposition(|&b| b == b'\n') {
            line_start = offset + i + 1;
        }
        let used = bytes.len();
        offset += used;
        if got == 0 {
            return Ok(blank);
        }
        buf.copy_within(used..len, 0);
        carry = rest;
    }
}

/// Reads a file, naming it when it cannot be read.
pub fn read_text(path: &Path) -> Result<String> {
    let fail = |why: String| Error::input(Location::file(path), why);
    check_readable(path)?;
    let bytes = std::fs::read(path).map_err(|e| fail(format!("cannot read file: {e}")))?;
    String::from_utf8(bytes).map_err(|e| {
        let at = e.utf8_error().valid_up_to();
        let bytes = e.as_bytes();
        let newlines = bytes[..at].iter().filter(|&&b| b == b'\n').count();
        let column = at - bytes[..at].iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1) + 1;
        not_utf8(path, newlines, column)
    })
}

/// Largest file read (bytes): far beyond any campaign (10^7 poses of CSV), small enough
/// that a wrong path (a disk image, `/dev/zero` behind a link) fails at once.
pub const MAX_FILE_BYTES: u64 = 8 << 30;

/// 1-based line of the first line of `text` that assigns `key` (`key = ...`).
pub fn key_line(text: &str, key: &str) -> Option<usize> {
    text.lines()
        .position(|l| {
            let t = l.trim_start();
            t.strip_prefix(key).is_some_and(|rest| rest.trim_start().starts_with('='))
        })
        .map(|i| i + 1)
}

/// A TOML or shape error of a file, with its line and, where it can be found, its field.
/// `expected` describes what a field should hold, for "invalid type" errors (`None`: the
/// parser's own words).
pub fn located_toml_error(text: &str, path: &Path, e: &toml::de::Error, expected: &dyn Fn(&str) -> Option<String>) -> Error {
    let mut loc = Location::file(path);
    let Some(span) = e.span() else {
        return Error::input(loc, format!("invalid TOML: {}", e.message()));
    };
    loc = loc.line(line_of(text, span.start));
    // A syntax error leaves no document to locate fields in.
    let Some(field) = field_at(text, span.start) else {
        return Error::input(
            loc,
            format!("invalid TOML (column {}): {}", column_of(text, span.start), e.message()),
        );
    };
    let message = e.message();
    let message = if message.starts_with("invalid type") {
        let found = message
            .split(',')
            .next()
            .and_then(|s| s.strip_prefix("invalid type: "))
            .unwrap_or("another type");
        match expected(&field) {
            Some(what) => format!("expected {what}, found {found}"),
            None => message.trim().replace('\n', " "),
        }
    } else {
        message.trim().replace('\n', " ")
    };
    Error::input(loc.field(field), message)
}

/// The dotted key path (`mechanism.joints[2].sensd`) of the key or value at byte `offset`,
/// if the text is valid TOML and something is there.
fn field_at(text: &str, offset: usize) -> Option<String> {
    let doc = toml::de::DeTable::parse(text).ok()?;
    find_in_table(doc.get_ref(), "", offset)
}

fn contains(span: &Range<usize>, offset: usize) -> bool {
    span.start <= offset && (offset < span.end || (span.is_empty() && offset == span.start))
}

fn find_in_table(table: &toml::de::DeTable<'_>, path: &str, offset: usize) -> Option<String> {
    for (key, value) in table.iter() {
        let p = if path.is_empty() {
            key.get_ref().to_string()
        } else {
            format!("{path}.{}", key.get_ref())
        };
        if contains(&key.span(), offset) {
            return Some(p);
        }
        if let Some(found) = find_in_value(value, &p, offset) {
            return Some(found);
        }
    }
    None
}

fn find_in_value(value: &Spanned<toml::de::DeValue<'_>>, path: &str, offset: usize) -> Option<String> {
    use toml::de::DeValue;
    let inner = match value.get_ref() {
        DeValue::Table(t) => find_in_table(t, path, offset),
        DeValue::Array(items) => items
            .iter()
            .enumerate()
            .find_map(|(i, item)| find_in_value(item, &format!("{path}[{i}]"), offset)),
        _ => None,
    };
    inner.or_else(|| contains(&value.span(), offset).then(|| path.to_string()))
}
