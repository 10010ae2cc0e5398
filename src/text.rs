//! Positions in text: line and column of a byte offset, and the offset of a value in
//! JSON text by its path, so that every reader's errors can name `file:line:col`.
//! Bottom layer: it depends on nothing else in the crate.

/// A path to a JSON value: object keys and array indices.
#[derive(Debug, Clone, PartialEq)]
pub enum Seg {
    /// An object key.
    Key(String),
    /// An array index.
    Index(usize),
}

/// The path written as `a.b[2][3]`.
///
/// ```
/// use dockcal::text::{path_name, Seg};
/// assert_eq!(path_name(&[Seg::Key("a".into()), Seg::Index(2)]), "a[2]");
/// ```
pub fn path_name(path: &[Seg]) -> String {
    let mut s = String::new();
    for seg in path {
        match seg {
            Seg::Key(k) if s.is_empty() => s.push_str(k),
            Seg::Key(k) => {
                s.push('.');
                s.push_str(k);
            }
            Seg::Index(i) => s.push_str(&format!("[{i}]")),
        }
    }
    s
}

/// An object-key segment.
pub fn key(k: &str) -> Seg {
    Seg::Key(k.to_string())
}

/// JSON's brackets, by name.
const OBJ: u8 = 0x7B;
const OBJ_END: u8 = 0x7D;
const ARR: u8 = 0x5B;
const ARR_END: u8 = 0x5D;

/// Skips JSON whitespace from `i`.
fn ws(b: &[u8], mut i: usize) -> usize {
    while i < b.len() && b[i].is_ascii_whitespace() {
        i += 1;
    }
    i
}

/// The end of the string starting at the `"` at `i`.
fn string_end(b: &[u8], mut i: usize) -> usize {
    i += 1;
    while i < b.len() {
        match b[i] {
            b'\\' => i += 2,
            b'"' => return i + 1,
            _ => i += 1,
        }
    }
    b.len()
}

/// The end of the JSON value starting at `i` (the text is valid JSON: serde read it).
fn value_end(b: &[u8], i: usize) -> usize {
    let i = ws(b, i);
    match b.get(i).copied() {
        Some(b'"') => string_end(b, i),
        Some(OBJ) | Some(ARR) => {
            let mut depth = 0usize;
            let mut j = i;
            while j < b.len() {
                match b[j] {
                    b'"' => {
                        j = string_end(b, j);
                        continue;
                    }
                    OBJ | ARR => depth += 1,
                    OBJ_END | ARR_END => {
                        depth -= 1;
                        if depth == 0 {
                            return j + 1;
                        }
                    }
                    _ => {}
                }
                j += 1;
            }
            b.len()
        }
        _ => {
            let mut j = i;
            while j < b.len()
                && !matches!(b[j], b',' | OBJ_END | ARR_END)
                && !b[j].is_ascii_whitespace()
            {
                j += 1;
            }
            j
        }
    }
}

/// The byte offset of the value at `path` below the value at `i`, or of the
/// deepest value on the way that exists. The text is valid JSON.
///
/// ```
/// use dockcal::text::{key, line_col, locate, Seg};
/// let t = "{\n  \"a\": {\n    \"b\": [1, 22]\n  }\n}";
/// let off = locate(t.as_bytes(), 0, &[key("a"), key("b"), Seg::Index(1)]);
/// assert_eq!(line_col(t, off), (3, 14));
/// ```
pub fn locate(b: &[u8], i: usize, path: &[Seg]) -> usize {
    let i = ws(b, i);
    let Some(seg) = path.first() else {
        return i;
    };
    match (b.get(i).copied(), seg) {
        (Some(OBJ), Seg::Key(want)) => {
            let mut j = ws(b, i + 1);
            while b.get(j) == Some(&b'"') {
                let kend = string_end(b, j);
                let name = String::from_utf8_lossy(&b[j + 1..kend - 1]);
                let v = ws(b, ws(b, kend) + 1);
                if name == *want {
                    return locate(b, v, &path[1..]);
                }
                j = ws(b, value_end(b, v));
                if b.get(j) == Some(&b',') {
                    j = ws(b, j + 1);
                }
            }
            i
        }
        (Some(ARR), Seg::Index(want)) => {
            let mut j = ws(b, i + 1);
            let mut k = 0;
            while j < b.len() && b[j] != ARR_END {
                if k == *want {
                    return locate(b, j, &path[1..]);
                }
                j = ws(b, value_end(b, j));
                if b.get(j) == Some(&b',') {
                    j = ws(b, j + 1);
                }
                k += 1;
            }
            i
        }
        _ => i,
    }
}

/// 1-based line and column (characters) of byte `off` of `text` (an offset inside
/// a character counts as that character).
///
/// ```
/// assert_eq!(dockcal::text::line_col("ab\ncd\nef", 4), (2, 2));
/// ```
pub fn line_col(text: &str, off: usize) -> (usize, usize) {
    let mut off = off.min(text.len());
    while !text.is_char_boundary(off) {
        off -= 1;
    }
    let before = &text[..off];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

/// The path of a dotted key with indices (`limits.offset_limit_deg`, `a.b[2][3]`).
///
/// ```
/// use dockcal::text::{key, parse_path, Seg};
/// assert_eq!(parse_path("a.b[2]"), vec![key("a"), key("b"), Seg::Index(2)]);
/// ```
pub fn parse_path(dotted: &str) -> Vec<Seg> {
    let mut out = Vec::new();
    for part in dotted.split('.') {
        let mut rest = part;
        if let Some(k) = rest.find('[') {
            if k > 0 {
                out.push(key(&rest[..k]));
            }
            rest = &rest[k..];
            while let Some(r) = rest.strip_prefix('[') {
                let Some(end) = r.find(']') else { break };
                match r[..end].parse() {
                    Ok(i) => out.push(Seg::Index(i)),
                    Err(_) => out.push(key(&r[..end])),
                }
                rest = &r[end + 1..];
            }
        } else if !rest.is_empty() {
            out.push(key(rest));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_col_counts_from_one() {
        let t = "ab\ncd\nef";
        assert_eq!(line_col(t, 0), (1, 1));
        assert_eq!(line_col(t, 4), (2, 2));
        assert_eq!(line_col(t, 6), (3, 1));
    }

    #[test]
    fn a_missing_key_points_at_the_deepest_value_that_exists() {
        let t = "{\n  \"limits\": {\n    \"x\": 1\n  }\n}";
        let off = locate(t.as_bytes(), 0, &parse_path("limits.offset_limit_deg"));
        assert_eq!(line_col(t, off).0, 2);
        assert_eq!(
            line_col(t, locate(t.as_bytes(), 0, &parse_path("nope"))).0,
            1
        );
    }
}
