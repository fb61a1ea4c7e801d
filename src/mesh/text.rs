//! Byte-level helpers for the text formats (OBJ, ASCII PLY, ASCII STL). They work on bytes, not
//! `str`, so that comments and names in any encoding do not stop a read; only the tokens that
//! are parsed as numbers must be ASCII.

/// The lines of `bytes` with their 1-based numbers; a trailing `\r` is removed.
pub(super) fn lines(bytes: &[u8]) -> impl Iterator<Item = (usize, &[u8])> {
    bytes.split(|&b| b == b'\n').enumerate().map(|(i, line)| {
        let line = line.strip_suffix(b"\r").unwrap_or(line);
        (i + 1, line)
    })
}

/// The whitespace-separated tokens of a line.
pub(super) fn tokens(line: &[u8]) -> impl Iterator<Item = &[u8]> {
    line.split(|b| b.is_ascii_whitespace())
        .filter(|t| !t.is_empty())
}

/// Parse a token as `T` (`f32`, `f64`, `i64`, …); `None` if it is not one.
pub(super) fn parse<T: std::str::FromStr>(tok: &[u8]) -> Option<T> {
    std::str::from_utf8(tok).ok()?.parse().ok()
}

/// A token for an error message: lossy UTF-8, at most 40 characters.
pub(super) fn show(tok: &[u8]) -> String {
    let s = String::from_utf8_lossy(tok);
    if s.chars().count() > 40 {
        format!("{}…", s.chars().take(40).collect::<String>())
    } else {
        s.into_owned()
    }
}

/// A stream of whitespace-separated tokens over many lines, each with its 1-based line number.
pub(super) struct Tokens<'a> {
    bytes: &'a [u8],
    pos: usize,
    line: usize,
}

impl<'a> Tokens<'a> {
    /// Tokens of `bytes`, whose first line is line `first_line` of the file.
    pub(super) fn new(bytes: &'a [u8], first_line: usize) -> Self {
        Tokens {
            bytes,
            pos: 0,
            line: first_line,
        }
    }

    /// The line the stream has reached (of the last token returned, or the end).
    pub(super) fn line(&self) -> usize {
        self.line
    }
}

impl<'a> Iterator for Tokens<'a> {
    type Item = &'a [u8];

    fn next(&mut self) -> Option<&'a [u8]> {
        while let Some(&b) = self.bytes.get(self.pos) {
            if !b.is_ascii_whitespace() {
                break;
            }
            if b == b'\n' {
                self.line += 1;
            }
            self.pos += 1;
        }
        let start = self.pos;
        while self
            .bytes
            .get(self.pos)
            .is_some_and(|b| !b.is_ascii_whitespace())
        {
            self.pos += 1;
        }
        (self.pos > start).then(|| &self.bytes[start..self.pos])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_track_line_numbers() {
        let mut t = Tokens::new(b"a b\r\n\n  c\td \n", 3);
        assert_eq!(t.next(), Some(&b"a"[..]));
        assert_eq!(t.line(), 3);
        assert_eq!(t.next(), Some(&b"b"[..]));
        assert_eq!(t.next(), Some(&b"c"[..]));
        assert_eq!(t.line(), 5);
        assert_eq!(t.next(), Some(&b"d"[..]));
        assert_eq!(t.next(), None);
        let l: Vec<_> = lines(b"x\r\ny").collect();
        assert_eq!(l, vec![(1, &b"x"[..]), (2, &b"y"[..])]);
        assert_eq!(parse::<i64>(b"-12"), Some(-12));
        assert_eq!(parse::<f32>(b"\xff"), None);
        assert_eq!(show(&[b'a'; 50]).chars().count(), 41);
    }
}
