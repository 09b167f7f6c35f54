//! Text helpers shared by every file writer.

/// Escapes the five markup characters for HTML and XML content and attribute values
/// (`'` as `&#39;`, which both read).
pub fn escape_markup(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            c => o.push(c),
        }
    }
    o
}

/// A number in the shortest form that parses back to the same `f64` (`0` for ±0).
pub fn shortest(x: f64) -> String {
    if x == 0.0 {
        "0".to_string()
    } else {
        format!("{x}")
    }
}

/// 1-based line of byte offset `offset` in `text`.
pub fn line_of(text: &str, offset: usize) -> usize {
    let end = offset.min(text.len());
    text.as_bytes()[..end].iter().filter(|&&b| b == b'\n').count() + 1
}

/// Line numbers of byte offsets in one text, each in O(log lines) after one pass over the
/// text ([`line_of`] counts from the start at every call: quadratic over a long file).
#[derive(Debug)]
pub struct LineIndex {
    /// Byte offset of every newline.
    newlines: Vec<usize>,
}

impl LineIndex {
    /// The index of `text`.
    pub fn new(text: &str) -> Self {
        LineIndex {
            newlines: text.bytes().enumerate().filter(|&(_, b)| b == b'\n').map(|(i, _)| i).collect(),
        }
    }

    /// 1-based line of byte offset `offset` (as [`line_of`]).
    pub fn line(&self, offset: usize) -> usize {
        self.newlines.partition_point(|&n| n < offset) + 1
    }
}

/// 1-based column (in characters) of byte offset `offset` in `text`.
pub fn column_of(text: &str, offset: usize) -> usize {
    let mut end = offset.min(text.len());
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    let start = text[..end].rfind('\n').map_or(0, |i| i + 1);
    text[start..end].chars().count() + 1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_and_positions() {
        assert_eq!(escape_markup("a<b>&'\""), "a&lt;b&gt;&amp;&#39;&quot;");
        assert_eq!(shortest(-0.0), "0");
        assert_eq!(shortest(0.1), "0.1");
        assert_eq!(line_of("a\nb\nc", 2), 2);
        assert_eq!(column_of("ab\ncd", 4), 2);
        assert_eq!(column_of("é", 1), 1);
    }

    #[test]
    fn line_index_agrees_with_line_of() {
        let text = "a\nbc\n\nd\r\ne\n";
        let index = LineIndex::new(text);
        for offset in 0..=text.len() + 2 {
            assert_eq!(index.line(offset), line_of(text, offset), "offset {offset}");
        }
    }
}
