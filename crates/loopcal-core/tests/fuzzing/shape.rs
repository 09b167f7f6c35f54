//! What every error of a reader must look like: the crate's input error, naming one of the
//! files read and a line or a field, in one line of text.

use std::path::PathBuf;

use loopcal_core::Error;

/// `Ok` when `e` is an [`Error::Input`] whose location names one of `files` and a line or a
/// field, and whose message is one non-empty line that names the file.
pub fn check(e: &Error, files: &[PathBuf]) -> Result<(), String> {
    let text = e.to_string();
    let Error::Input { location, message } = e else {
        return Err(format!("not an input error: {text}"));
    };
    let Some(file) = &location.file else {
        return Err(format!("names no file: {text}"));
    };
    if !files.iter().any(|f| f == file) {
        return Err(format!("names {} rather than one of {files:?}: {text}", file.display()));
    }
    if location.line.is_none() && location.field.is_none() {
        return Err(format!("names neither a line nor a field: {text}"));
    }
    if message.trim().is_empty() || text.contains('\n') || !text.contains(&file.display().to_string()) {
        return Err(format!("not one line naming the file: {text:?}"));
    }
    Ok(())
}
