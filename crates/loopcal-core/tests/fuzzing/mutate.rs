//! Mutations of a valid file's bytes, drawn by proptest: byte flips, deletions, duplicated
//! or dropped lines, truncation (mid-row, mid-token), hostile numbers in place of a token
//! (1e308, -1e15, NaN, inf, huge integers, empty), non-UTF-8 bytes, a byte-order mark and
//! CRLF line endings.

use proptest::prelude::*;
use proptest::sample::Index;

/// Replacements of one token: numbers beyond any robot, non-numbers, empty cells, other
/// TOML types.
pub const HOSTILE: &[&str] = &[
    "1e308",
    "-1e308",
    "-1e15",
    "1e9",
    "1.0000001e9",
    "NaN",
    "nan",
    "inf",
    "-inf",
    "",
    "0",
    "-0",
    "1e-320",
    "99999999999999999999",
    "9223372036854775807",
    "-9223372036854775808",
    "1000000000",
    "-1",
    "0x1F",
    "1_0",
    "\"\"",
    "[]",
    "[1e308, 0, 0]",
    "true",
    "{}",
    "1979-05-27",
    "é",
    "\"",
    ",",
];

/// Byte sequences that are not UTF-8 (a lone continuation byte, a cut multi-byte
/// sequence, an overlong encoding, a surrogate).
pub const NOT_UTF8: &[&[u8]] = &[&[0xff], &[0x80], &[0xc3], &[0xe2, 0x82], &[0xc0, 0xaf], &[0xed, 0xa0, 0x80]];

/// One edit of a file.
#[derive(Debug, Clone)]
pub enum Mutation {
    /// XOR one byte with a non-zero mask.
    Flip(Index, u8),
    /// Delete up to `n` bytes.
    Delete(Index, usize),
    /// Cut the file at a byte.
    Truncate(Index),
    /// Cut the file inside its last line (the final newline and some of the row gone).
    TruncateLastLine(Index),
    /// Duplicate a line.
    DuplicateLine(Index),
    /// Delete a line.
    DeleteLine(Index),
    /// Swap two lines.
    SwapLines(Index, Index),
    /// Replace a token (a run between separators) by a hostile value.
    Token(Index, usize),
    /// Insert bytes that are not UTF-8.
    NotUtf8(Index, usize),
    /// Insert printable text.
    Insert(Index, String),
    /// Prepend a UTF-8 byte-order mark.
    Bom,
    /// CRLF line endings.
    Crlf,
}

/// Any one mutation.
pub fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        1 => (any::<Index>(), 1u8..=255).prop_map(|(i, m)| Mutation::Flip(i, m)),
        1 => (any::<Index>(), 1usize..40).prop_map(|(i, n)| Mutation::Delete(i, n)),
        1 => any::<Index>().prop_map(Mutation::Truncate),
        1 => any::<Index>().prop_map(Mutation::TruncateLastLine),
        1 => any::<Index>().prop_map(Mutation::DuplicateLine),
        1 => any::<Index>().prop_map(Mutation::DeleteLine),
        1 => (any::<Index>(), any::<Index>()).prop_map(|(a, b)| Mutation::SwapLines(a, b)),
        4 => (any::<Index>(), 0..HOSTILE.len()).prop_map(|(i, k)| Mutation::Token(i, k)),
        1 => (any::<Index>(), 0..NOT_UTF8.len()).prop_map(|(i, k)| Mutation::NotUtf8(i, k)),
        1 => (any::<Index>(), "[ -~]{0,12}").prop_map(|(i, s)| Mutation::Insert(i, s)),
        1 => Just(Mutation::Bom),
        1 => Just(Mutation::Crlf),
    ]
}

/// One to `most` mutations.
pub fn mutations(most: usize) -> impl Strategy<Value = Vec<Mutation>> {
    prop::collection::vec(mutation(), 1..=most)
}

/// Line spans (start, end including the newline) of `b`.
fn lines(b: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut start = 0;
    for (i, &c) in b.iter().enumerate() {
        if c == b'\n' {
            out.push((start, i + 1));
            start = i + 1;
        }
    }
    if start < b.len() {
        out.push((start, b.len()));
    }
    out
}

/// Token spans of `b`: runs of bytes between separators of CSV, TOML and XML.
fn tokens(b: &[u8]) -> Vec<(usize, usize)> {
    let sep = |c: u8| c.is_ascii_whitespace() || b",=[]{}\"'<>".contains(&c);
    let mut out = Vec::new();
    let mut start = None;
    for (i, &c) in b.iter().enumerate() {
        match (sep(c), start) {
            (false, None) => start = Some(i),
            (true, Some(s)) => {
                out.push((s, i));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        out.push((s, b.len()));
    }
    out
}

/// `b` with `m` applied.
pub fn apply(mut b: Vec<u8>, m: &Mutation) -> Vec<u8> {
    let at = |i: &Index, len: usize| if len == 0 { 0 } else { i.index(len) };
    match m {
        Mutation::Flip(i, mask) if !b.is_empty() => {
            let k = at(i, b.len());
            b[k] ^= mask;
        }
        Mutation::Delete(i, n) if !b.is_empty() => {
            let k = at(i, b.len());
            let end = (k + n).min(b.len());
            b.drain(k..end);
        }
        Mutation::Truncate(i) => b.truncate(at(i, b.len() + 1)),
        Mutation::TruncateLastLine(i) => {
            while b.last() == Some(&b'\n') || b.last() == Some(&b'\r') {
                b.pop();
            }
            if let Some(&(s, e)) = lines(&b).last() {
                b.truncate(s + at(i, e - s).max(1));
            }
        }
        Mutation::DuplicateLine(i) => {
            let ls = lines(&b);
            if !ls.is_empty() {
                let (s, e) = ls[at(i, ls.len())];
                let mut line = b[s..e].to_vec();
                if line.last() != Some(&b'\n') {
                    line.insert(0, b'\n');
                }
                b.splice(e..e, line);
            }
        }
        Mutation::DeleteLine(i) => {
            let ls = lines(&b);
            if !ls.is_empty() {
                let (s, e) = ls[at(i, ls.len())];
                b.drain(s..e);
            }
        }
        Mutation::SwapLines(x, y) => {
            let ls = lines(&b);
            if ls.len() > 1 {
                let (p, q) = (at(x, ls.len()), at(y, ls.len()));
                let (p, q) = (p.min(q), p.max(q));
                if p != q {
                    let line = |k: usize| {
                        let (s, e) = ls[k];
                        let mut l = b[s..e].to_vec();
                        if l.last() != Some(&b'\n') {
                            l.push(b'\n');
                        }
                        l
                    };
                    let mut out = b[..ls[p].0].to_vec();
                    out.extend(line(q));
                    out.extend_from_slice(&b[ls[p].1..ls[q].0]);
                    out.extend(line(p));
                    b = out;
                }
            }
        }
        Mutation::Token(i, k) => {
            let ts = tokens(&b);
            if !ts.is_empty() {
                let (s, e) = ts[at(i, ts.len())];
                b.splice(s..e, HOSTILE[*k].bytes());
            }
        }
        Mutation::NotUtf8(i, k) => {
            let p = at(i, b.len() + 1);
            b.splice(p..p, NOT_UTF8[*k].iter().copied());
        }
        Mutation::Insert(i, s) => {
            let p = at(i, b.len() + 1);
            b.splice(p..p, s.bytes());
        }
        Mutation::Bom => b.splice(0..0, [0xef, 0xbb, 0xbf]).for_each(drop),
        Mutation::Crlf => {
            let mut out = Vec::with_capacity(b.len() * 2);
            for c in b {
                if c == b'\n' {
                    out.push(b'\r');
                }
                out.push(c);
            }
            b = out;
        }
        _ => {}
    }
    b
}

/// `b` with every mutation of `ms` applied in order.
pub fn apply_all(b: &[u8], ms: &[Mutation]) -> Vec<u8> {
    ms.iter().fold(b.to_vec(), apply)
}
