//! A text file read once, in blocks of whole lines, each checked to be UTF-8 with the errors
//! [`super::toml_errors::read_text`] gives (file, line, byte column), so that a large file
//! is parsed block by block (memory: one block, not the file) without a separate pass to
//! check it.

use std::io::Read;
use std::path::{Path, PathBuf};

use super::toml_errors::{check_readable, not_utf8};
use crate::error::{Error, Location, Result};

/// Bytes read at a time; a block is these and the rest of the last line.
pub const BLOCK_BYTES: usize = 4 << 20;

/// Blocks of whole lines of one file.
pub struct LineBlocks {
    path: PathBuf,
    file: std::fs::File,
    /// Bytes read and not yet handed out (the start of an unfinished line).
    pending: Vec<u8>,
    /// Line ends (`\n`) handed out so far.
    newlines: usize,
    /// A block's buffer handed back ([`LineBlocks::recycle`]), to read the next into.
    spare: Vec<u8>,
    eof: bool,
}

/// One block: whole lines, ending where a record ends ([`record_end_after`]; the last may
/// lack its line end at the end of the file).
pub struct Block {
    /// The text.
    pub text: String,
    /// 1-based line of its first byte.
    pub first_line: usize,
}

/// What [`LineBlocks::next_block`] found.
pub enum Next {
    /// A block of whole lines.
    Lines(Block),
    /// The end of the file.
    End,
    /// [`BLOCK_BYTES`] and more without the end of a line that is not empty (a file with
    /// `\r` line ends, or none): not read in blocks.
    NoLineEnds,
}

impl LineBlocks {
    /// Opens `path` after the checks `read_text` makes (a regular file of a size loopcal
    /// reads).
    pub fn open(path: &Path) -> Result<LineBlocks> {
        check_readable(path)?;
        let file = std::fs::File::open(path).map_err(|e| Error::input(Location::file(path), format!("cannot read file: {e}")))?;
        Ok(LineBlocks {
            path: path.to_path_buf(),
            file,
            pending: Vec::new(),
            newlines: 0,
            spare: Vec::new(),
            eof: false,
        })
    }

    /// The next block of whole lines, checked to be UTF-8.
    pub fn next_block(&mut self) -> Result<Next> {
        let cut = loop {
            if self.eof {
                if self.pending.is_empty() {
                    return Ok(Next::End);
                }
                break self.pending.len();
            }
            let searched = self.pending.len();
            let got = (&mut self.file)
                .take(BLOCK_BYTES as u64)
                .read_to_end(&mut self.pending)
                .map_err(|e| Error::input(Location::file(&self.path), format!("cannot read file: {e}")))?;
            self.eof = got == 0;
            // A block ends where a record does (not after an empty line).
            if let Some(end) = last_record_end(&self.pending, searched) {
                break end;
            }
            if self.pending.len() >= BLOCK_BYTES && !self.eof {
                return Ok(Next::NoLineEnds);
            }
        };
        let mut rest = std::mem::take(&mut self.spare);
        rest.clear();
        rest.extend_from_slice(&self.pending[cut..]);
        let mut bytes = std::mem::replace(&mut self.pending, rest);
        bytes.truncate(cut);
        let first_line = self.newlines + 1;
        let text = String::from_utf8(bytes).map_err(|e| {
            let at = e.utf8_error().valid_up_to();
            let bytes = e.as_bytes();
            let newlines = memchr::memchr_iter(b'\n', &bytes[..at]).count();
            let column = at - memchr::memrchr(b'\n', &bytes[..at]).map_or(0, |i| i + 1) + 1;
            not_utf8(&self.path, self.newlines + newlines, column)
        })?;
        self.newlines += memchr::memchr_iter(b'\n', text.as_bytes()).count();
        Ok(Next::Lines(Block { text, first_line }))
    }

    /// Hands back a block read, whose memory then holds the next (no new pages per block).
    pub fn recycle(&mut self, block: Block) {
        self.spare = block.text.into_bytes();
    }

    /// The error of the first byte that is not UTF-8 (or cannot be read) in the rest of the
    /// file, if any: such an error is told before any other of the file's, as when the
    /// whole file is checked before it is parsed.
    pub fn error_in_rest(&mut self) -> Option<Error> {
        loop {
            match self.next_block() {
                Ok(Next::Lines(_)) => {}
                Ok(Next::End) => return None,
                Ok(Next::NoLineEnds) => return super::toml_errors::check_text(&self.path).err(),
                Err(e) => return Some(e),
            }
        }
    }
}

/// Splits whole lines `text` into pieces of about `size` bytes, each ending at a record
/// end ([`record_end_after`]).
pub fn pieces(text: &str, size: usize) -> Vec<&str> {
    let mut out = Vec::with_capacity(text.len() / size.max(1) + 1);
    let mut start = 0;
    while start < text.len() {
        let end = record_end_after(text.as_bytes(), start + size.max(1)).unwrap_or(text.len());
        out.push(&text[start..end]);
        start = end;
    }
    out
}

/// The first offset at or after `from` (and after byte 0) that follows the `\n` of a line
/// that is not empty. A CSV reader numbers a record by the line after the previous record
/// (the empty lines it skips are not counted), so that a reader started there numbers the
/// following records as one over the whole text does.
pub fn record_end_after(bytes: &[u8], from: usize) -> Option<usize> {
    let mut at = from.max(1);
    while at < bytes.len() {
        let nl = at + memchr::memchr(b'\n', &bytes[at..])?;
        if bytes[nl - 1] != b'\n' {
            return Some(nl + 1);
        }
        at = nl + 1;
    }
    None
}

/// The last offset past `from` that [`record_end_after`] could give.
fn last_record_end(bytes: &[u8], from: usize) -> Option<usize> {
    let (start, mut end) = (from.max(1), bytes.len());
    while start < end {
        let nl = start + memchr::memrchr(b'\n', &bytes[start..end])?;
        if bytes[nl - 1] != b'\n' {
            return Some(nl + 1);
        }
        end = nl;
    }
    None
}
