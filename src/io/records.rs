//! The CSV text rules every table and log reader follows.
//!
//! - A UTF-8 byte-order mark at the very start of the file is skipped.
//! - Lines end at `\n`; a `\r` before it (CRLF) is accepted, as trailing
//!   whitespace of the line's last field. A lone `\r` does not end a line.
//! - A line whose first non-blank character is `#` is a comment, and a line
//!   of only blanks (spaces, tabs, `\r`) is skipped; both count as lines.
//!   A comment is never parsed for quotes.
//! - The header is the first line that is neither; the rows follow it.
//! - Fields are separated by commas. ASCII whitespace around a field is
//!   trimmed. A trailing comma makes one more (empty) field.
//! - Quotes follow RFC 4180: a field whose first character is `"` is quoted
//!   up to the next lone `"` and may hold commas, `#` and line ends; `""`
//!   inside it is one `"`. A `"` anywhere else is an ordinary character
//!   (so in `1, "2"` the second field is `"2"`, quotes included).
//! - A row's line is the line it starts on, counting every line of the
//!   file (comments, blank lines and the lines inside quoted fields).
//!
//! Text without any `"` is split by a fast comma splitter; text with one is
//! split by the csv crate after its comment and blank lines are emptied (a
//! row's line is then counted from the record's first byte: the csv crate's
//! own count skips the lines it skips). The two give the same records (a
//! property test in [`super::log`] checks it).

use super::IoError;
use std::path::Path;

/// The longest line read before and as the header (bytes).
pub(crate) const MAX_LINE_BYTES: usize = 1 << 20;

/// The UTF-8 byte-order mark.
const BOM: &[u8] = b"\xEF\xBB\xBF";

/// What a line that starts a record is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum LineKind {
    /// Only blanks.
    Blank,
    /// First non-blank character `#`.
    Comment,
    /// A header or a row.
    Data,
}

/// Classifies a line (without its `\n`).
pub(crate) fn classify(line: &[u8]) -> LineKind {
    match line.iter().find(|b| !b.is_ascii_whitespace()) {
        None => LineKind::Blank,
        Some(b'#') => LineKind::Comment,
        Some(_) => LineKind::Data,
    }
}

/// `bytes` without a leading byte-order mark.
pub(crate) fn strip_bom(bytes: &[u8]) -> &[u8] {
    bytes.strip_prefix(BOM).unwrap_or(bytes)
}

/// The index of the `\n` that ends the record starting at `start`, if the
/// text holds it: the first `\n` that is not inside a quoted field.
fn record_end(bytes: &[u8], start: usize) -> Option<usize> {
    #[derive(Clone, Copy)]
    enum S {
        FieldStart,
        Field,
        Quoted,
        QuoteInQuoted,
    }
    let mut s = S::FieldStart;
    for (i, &b) in bytes[start..].iter().enumerate() {
        s = match (s, b) {
            (S::Quoted, b'"') => S::QuoteInQuoted,
            (S::Quoted, _) => S::Quoted,
            (_, b'\n') => return Some(start + i),
            (_, b',') => S::FieldStart,
            (S::FieldStart | S::QuoteInQuoted, b'"') => S::Quoted,
            _ => S::Field,
        };
    }
    None
}

/// One line or record of text: its kind, and where it ends.
struct Span {
    kind: LineKind,
    /// Index of the terminating `\n`, or the text's length when there is none.
    end: usize,
    /// Whether the `\n` was found.
    complete: bool,
}

/// The line or record starting at `start`: a comment or blank line ends at
/// the next `\n`; a data record at the next `\n` outside quotes.
fn span_at(bytes: &[u8], start: usize) -> Span {
    let nl = bytes[start..].iter().position(|&b| b == b'\n');
    let line_end = nl.map_or(bytes.len(), |k| start + k);
    let kind = classify(&bytes[start..line_end]);
    let end = if kind == LineKind::Data && bytes[start..line_end].contains(&b'"') {
        record_end(bytes, start)
    } else {
        nl.map(|k| start + k)
    };
    Span {
        kind,
        end: end.unwrap_or(bytes.len()),
        complete: end.is_some(),
    }
}

/// The length of the longest prefix of `bytes` made of whole records (ending
/// at a `\n` outside quotes), or `None` when there is no whole record.
pub(crate) fn whole_records_len(bytes: &[u8]) -> Option<usize> {
    if !bytes.contains(&b'"') {
        return bytes.iter().rposition(|&b| b == b'\n').map(|k| k + 1);
    }
    let (mut pos, mut last) = (0, None);
    while pos < bytes.len() {
        let s = span_at(bytes, pos);
        if !s.complete {
            break;
        }
        pos = s.end + 1;
        last = Some(pos);
    }
    last
}

/// How the fields of a text are split.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Splitter {
    /// Split at each `\n` and each comma: only for text without `"`.
    Plain,
    /// The csv crate, after comment and blank lines are emptied.
    Csv,
}

impl Splitter {
    /// The fast splitter when `bytes` has no quote, else the csv crate.
    pub(crate) fn for_text(bytes: &[u8]) -> Splitter {
        if bytes.contains(&b'"') {
            Splitter::Csv
        } else {
            Splitter::Plain
        }
    }
}

/// Calls `row` with the 1-based line (within `bytes`) and the trimmed fields
/// of each record of `bytes`, skipping comments and blank lines, until `row`
/// returns false.
pub(crate) fn for_each_record(
    path: &Path,
    bytes: &[u8],
    splitter: Splitter,
    row: impl FnMut(usize, &csv::ByteRecord) -> bool,
) -> Result<(), IoError> {
    match splitter {
        Splitter::Plain => {
            for_each_plain(bytes, row);
            Ok(())
        }
        Splitter::Csv => for_each_csv(path, bytes, row),
    }
}

/// [`for_each_record`] for text without quotes: split at `\n`, then at commas.
fn for_each_plain(bytes: &[u8], mut row: impl FnMut(usize, &csv::ByteRecord) -> bool) {
    let mut rec = csv::ByteRecord::new();
    for (i, line) in bytes.split(|&b| b == b'\n').enumerate() {
        if classify(line) != LineKind::Data {
            continue;
        }
        rec.clear();
        for f in line.split(|&b| b == b',') {
            rec.push_field(f.trim_ascii());
        }
        if !row(i + 1, &rec) {
            break;
        }
    }
}

/// Calls `row` with the 1-based line (within `bytes`) and the trimmed fields
/// of each record of `bytes`, as [`for_each_record`] does, until `row` returns
/// false; with [`Splitter::Plain`] the fields are borrowed from `bytes` (split
/// at each `\n` and each comma, both found by `memchr`), else from the csv
/// crate's records.
pub(crate) fn for_each_fields(
    path: &Path,
    bytes: &[u8],
    splitter: Splitter,
    mut row: impl FnMut(usize, &[&[u8]]) -> bool,
) -> Result<(), IoError> {
    match splitter {
        Splitter::Plain => {
            for_each_plain_fields(bytes, row);
            Ok(())
        }
        Splitter::Csv => for_each_csv(path, bytes, |line, rec| {
            let fields: Vec<&[u8]> = rec.iter().collect();
            row(line, &fields)
        }),
    }
}

/// [`for_each_fields`] for text without quotes.
fn for_each_plain_fields(bytes: &[u8], mut row: impl FnMut(usize, &[&[u8]]) -> bool) {
    let mut fields: Vec<&[u8]> = Vec::with_capacity(16);
    let mut ends = memchr::memchr_iter(b'\n', bytes);
    let (mut start, mut line) = (0, 0);
    loop {
        let end = ends.next().unwrap_or(bytes.len());
        let text = &bytes[start..end];
        line += 1;
        if classify(text) == LineKind::Data {
            fields.clear();
            let mut from = 0;
            for c in memchr::memchr_iter(b',', text) {
                fields.push(text[from..c].trim_ascii());
                from = c + 1;
            }
            fields.push(text[from..].trim_ascii());
            if !row(line, &fields) {
                return;
            }
        }
        if end == bytes.len() {
            return;
        }
        start = end + 1;
    }
}

/// `bytes` with every comment and blank line emptied (its `\n` kept), so that
/// the csv crate sees only records, on their own lines.
fn without_comments(bytes: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(bytes.len());
    let mut pos = 0;
    while pos < bytes.len() {
        let s = span_at(bytes, pos);
        if s.kind == LineKind::Data {
            out.extend_from_slice(&bytes[pos..s.end]);
        }
        if s.complete {
            out.push(b'\n');
        }
        pos = s.end + 1;
    }
    out
}

/// [`for_each_record`] by the csv crate.
fn for_each_csv(
    path: &Path,
    bytes: &[u8],
    mut row: impl FnMut(usize, &csv::ByteRecord) -> bool,
) -> Result<(), IoError> {
    let text = without_comments(bytes);
    let mut rdr = csv_reader(&text[..]);
    let mut rec = csv::ByteRecord::new();
    // The line at byte `at` of `text`, counted forward from record to record.
    let (mut at, mut line) = (0, 1);
    while rdr
        .read_byte_record(&mut rec)
        .map_err(|e| csv_error(path, e))?
    {
        // A record's position is where the reader stood before it: the
        // record starts after the (emptied) lines the reader skipped.
        let before = rec.position().map_or(0, |p| p.byte() as usize);
        let start = before + text[before..].iter().take_while(|&&b| b == b'\n').count();
        line += text[at..start].iter().filter(|&&b| b == b'\n').count();
        at = start;
        if !row(line, &rec) {
            break;
        }
    }
    Ok(())
}

/// A csv crate reader for these rules (comments already removed).
fn csv_reader(bytes: &[u8]) -> csv::Reader<&[u8]> {
    csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .terminator(csv::Terminator::Any(b'\n'))
        .from_reader(bytes)
}

/// Turns a csv crate error into an [`IoError`] naming the file and line.
pub(crate) fn csv_error(path: &Path, e: csv::Error) -> IoError {
    let line = e.position().map_or(0, |p| p.line() as usize);
    match e.into_kind() {
        csv::ErrorKind::Io(source) => IoError::Read {
            path: path.to_path_buf(),
            source,
        },
        kind => IoError::Syntax {
            path: path.to_path_buf(),
            line,
            column: 1,
            message: format!("{kind:?}"),
        },
    }
}

/// A table's header row.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Header {
    /// Its 1-based line.
    pub line: usize,
    /// The column names, trimmed.
    pub names: Vec<String>,
}

/// What the search for a header found.
#[derive(Debug)]
pub(crate) enum HeaderSearch {
    /// The header.
    Found(Header),
    /// The input ended first, after this many lines.
    Missing {
        /// Lines read (comments and blank lines).
        lines: usize,
    },
}

/// The first pair of fields (0-based) with the same non-empty name.
fn duplicate(names: &[String]) -> Option<(usize, usize)> {
    let mut seen = std::collections::HashMap::new();
    for (j, n) in names.iter().enumerate() {
        if n.is_empty() {
            continue;
        }
        if let Some(&i) = seen.get(n.as_str()) {
            return Some((i, j));
        }
        seen.insert(n.as_str(), j);
    }
    None
}

/// Reads lines up to and including the header (the first line that is not a
/// comment or blank), so that `input` is left at the first row.
pub(crate) fn read_header(
    path: &Path,
    input: &mut impl std::io::BufRead,
) -> Result<HeaderSearch, IoError> {
    let mut buf = Vec::new();
    let mut line = 0;
    loop {
        buf.clear();
        let n = std::io::BufRead::read_until(
            &mut std::io::Read::take(&mut *input, MAX_LINE_BYTES as u64 + 1),
            b'\n',
            &mut buf,
        )
        .map_err(|source| IoError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        if n == 0 {
            return Ok(HeaderSearch::Missing { lines: line });
        }
        line += 1;
        if buf.len() > MAX_LINE_BYTES {
            return Err(IoError::Syntax {
                path: path.to_path_buf(),
                line,
                column: 1,
                message: format!("a line longer than {MAX_LINE_BYTES} bytes before the header: expected comments, blank lines and a header"),
            });
        }
        let text = if line == 1 { strip_bom(&buf) } else { &buf[..] };
        let text = text.strip_suffix(b"\n").unwrap_or(text);
        if classify(text) == LineKind::Data {
            let mut names = Vec::new();
            for_each_record(path, text, Splitter::for_text(text), |_, rec| {
                names = rec
                    .iter()
                    .map(|f| String::from_utf8_lossy(f).into_owned())
                    .collect();
                false
            })?;
            if let Some((i, j)) = duplicate(&names) {
                return Err(IoError::Syntax {
                    path: path.to_path_buf(),
                    line,
                    column: 1,
                    message: format!(
                        "column `{}` appears twice (fields {} and {}): the header must name each column once",
                        super::echo(&names[j]),
                        i + 1,
                        j + 1
                    ),
                });
            }
            return Ok(HeaderSearch::Found(Header { line, names }));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn records(text: &str, s: Splitter) -> Vec<(usize, Vec<String>)> {
        let mut out = Vec::new();
        for_each_record(Path::new("t.csv"), text.as_bytes(), s, |line, rec| {
            let f = rec.iter().map(|f| String::from_utf8_lossy(f).into_owned());
            out.push((line, f.collect()));
            true
        })
        .unwrap();
        out
    }

    fn row(line: usize, f: &[&str]) -> (usize, Vec<String>) {
        (line, f.iter().map(|s| s.to_string()).collect())
    }

    #[test]
    fn quoted_fields_hold_commas_quotes_comments_and_line_ends() {
        let t = "a,\"b,\"\"c\"\"\n# not a comment\",d\n  # a comment, \"open\n\r\n e , f ,\n";
        let want = vec![
            row(1, &["a", "b,\"c\"\n# not a comment", "d"]),
            row(5, &["e", "f", ""]),
        ];
        assert_eq!(records(t, Splitter::Csv), want);
        // The record ends only at the line end outside the quotes.
        assert_eq!(whole_records_len(&t.as_bytes()[..20]), None);
        assert_eq!(whole_records_len(&t.as_bytes()[..40]), Some(30));
    }

    #[test]
    fn a_quote_inside_a_field_is_an_ordinary_character() {
        let t = "1, \"2\",x\"y\n";
        assert_eq!(
            records(t, Splitter::Csv),
            vec![row(1, &["1", "\"2\"", "x\"y"])]
        );
    }

    #[test]
    fn both_splitters_agree_without_quotes() {
        let t = "\n  # c\r\n1 ,\t2\r\n\r\n#x,y\n3,4,\n5";
        let want = vec![row(3, &["1", "2"]), row(6, &["3", "4", ""]), row(7, &["5"])];
        assert_eq!(records(t, Splitter::Plain), want);
        assert_eq!(records(t, Splitter::Csv), want);
    }

    #[test]
    fn the_header_is_the_first_data_line_after_a_bom() {
        let t = "\u{feff}\n# c\n \"a\" , b\r\n1,2\n";
        let mut input = t.as_bytes();
        let HeaderSearch::Found(h) = read_header(Path::new("t"), &mut input).unwrap() else {
            panic!("no header");
        };
        // A space before the quote makes it an ordinary character.
        assert_eq!(
            h,
            Header {
                line: 3,
                names: vec!["\"a\"".into(), "b".into()]
            }
        );
        assert_eq!(input, b"1,2\n");
        let mut input = "\u{feff}\"a\",b\n".as_bytes();
        let HeaderSearch::Found(h) = read_header(Path::new("t"), &mut input).unwrap() else {
            panic!("no header");
        };
        assert_eq!(h.names, vec!["a", "b"]);
        let mut input = "# c\n\n".as_bytes();
        assert!(matches!(
            read_header(Path::new("t"), &mut input).unwrap(),
            HeaderSearch::Missing { lines: 2 }
        ));
    }
}
