//! The reader's tests: the fast parser against std, and generated logs read whole
//! and in blocks of every size.

use super::columns::*;
use super::number::*;
use super::row::*;
use super::*;
use crate::io::records::Splitter;
use crate::io::CsvPos;
use crate::model::{Attitude, JointAngles};
use proptest::prelude::*;

fn pos() -> CsvPos<'static> {
    CsvPos {
        path: Path::new("log.csv"),
        line: 2,
        column: "yaw_deg",
    }
}

proptest! {
    /// The fast byte parser reads every number exactly as the standard library does.
    #[test]
    fn fast_parse_agrees_with_std(x in -1e6f64..1e6, digits in 0usize..17) {
        for text in [format!("{x:.digits$}"), format!("{x:e}"), format!("{x}")] {
            let want: f64 = text.parse().unwrap();
            prop_assert_eq!(parse_field(text.as_bytes(), &pos()).unwrap().to_bits(), want.to_bits());
        }
    }
}

/// One numeric field of a generated row.
#[derive(Debug, Clone)]
struct Num {
    x: f64,
    fmt: u8,
    quoted: bool,
    pre: &'static str,
    post: &'static str,
}

/// One generated line (a row may span lines inside its quoted note).
#[derive(Debug, Clone)]
enum Line {
    Blank(&'static str),
    Comment(&'static str, String),
    /// The six angles (in the header's order), the note, and what is wrong (0: nothing,
    /// 1: the last field is missing, 2: the first is not a number).
    Row(Vec<Num>, String, u8),
}

/// A generated log.
#[derive(Debug, Clone)]
struct Gen {
    bom: bool,
    before: Vec<Line>,
    quote_header: bool,
    note_at: usize,
    body: Vec<(Line, bool)>,
    last_terminated: bool,
}

/// The text of a generated log, its header line, its good rows and its bad rows' lines.
struct Rendered {
    text: String,
    header_line: usize,
    header_end: usize,
    rows: Vec<Measurement>,
    bad: Vec<usize>,
}

fn number(n: &Num) -> String {
    let x = n.x;
    let s = match n.fmt % 6 {
        0 => format!("{x}"),
        1 => format!("{x:e}"),
        2 => format!("{x:.3}"),
        3 => format!("{x:+.2}"),
        4 => format!("{x:E}"),
        _ => {
            let s = format!("{x:.4}");
            if let Some(r) = s.strip_prefix("-0.") {
                format!("-.{r}")
            } else if let Some(r) = s.strip_prefix("0.") {
                format!(".{r}")
            } else {
                s
            }
        }
    };
    if n.quoted {
        format!("\"{}{s}{}\"{}", n.pre, n.post, n.post)
    } else {
        format!("{}{s}{}", n.pre, n.post)
    }
}

/// A note: quoted (with `""` for `"`) unless it is letters only.
fn note(t: &str) -> String {
    if t.chars().all(|c| c.is_ascii_lowercase()) {
        t.to_string()
    } else {
        format!("\"{}\"", t.replace('"', "\"\""))
    }
}

const NAMES: [&str; 6] = [
    "yaw_deg",
    "psi_cmd_deg",
    "roll_deg",
    "theta_cmd_deg",
    "pitch_deg",
    "phi_cmd_deg",
];

fn render_line(line: &Line, note_at: usize) -> String {
    match line {
        Line::Blank(ws) => ws.to_string(),
        Line::Comment(indent, t) => format!("{indent}#{t}"),
        Line::Row(nums, t, bad) => {
            let mut f: Vec<String> = nums.iter().map(number).collect();
            if *bad == 2 {
                f[0] = format!("x{}", f[0]);
            }
            f.insert(note_at, note(t));
            if *bad == 1 {
                f.pop();
            }
            f.join(",")
        }
    }
}

/// The measurement a good row stands for, by the standard library's parser.
fn expected_row(nums: &[Num], line: usize) -> Measurement {
    let v: Vec<f64> = nums
        .iter()
        .map(|n| {
            number(n)
                .trim()
                .trim_matches('"')
                .trim()
                .parse::<f64>()
                .unwrap()
                .to_radians()
        })
        .collect();
    Measurement {
        line,
        cmd: JointAngles::new(v[1], v[3], v[5]),
        att: Attitude::new(v[0], v[2], v[4]),
        sigma: None,
    }
}

fn render(g: &Gen) -> Rendered {
    let mut text = String::from(if g.bom { "\u{feff}" } else { "" });
    for l in &g.before {
        text += &render_line(l, g.note_at);
        text += "\n";
    }
    let header_line = g.before.len() + 1;
    let mut names: Vec<String> = NAMES.iter().map(|n| n.to_string()).collect();
    names.insert(g.note_at, "note".into());
    if g.quote_header {
        names = names.iter().map(|n| format!("\"{n}\"")).collect();
    }
    text += &names.join(",");
    text += "\r\n";
    let header_end = text.len();
    let (mut line, mut rows, mut bad) = (header_line + 1, Vec::new(), Vec::new());
    for (k, (l, crlf)) in g.body.iter().enumerate() {
        let r = render_line(l, g.note_at);
        match l {
            Line::Row(nums, _, 0) => rows.push(expected_row(nums, line)),
            Line::Row(..) => bad.push(line),
            _ => {}
        }
        line += 1 + r.matches('\n').count();
        text += &r;
        if k + 1 < g.body.len() || g.last_terminated {
            text += if *crlf { "\r\n" } else { "\n" };
        }
    }
    Rendered {
        text,
        header_line,
        header_end,
        rows,
        bad,
    }
}

fn blank() -> impl Strategy<Value = &'static str> {
    prop::sample::select(vec!["", " ", "\t", "  \t "])
}

fn comment() -> impl Strategy<Value = Line> {
    prop_oneof![
        blank().prop_map(Line::Blank),
        (blank(), "[a-z ,#\"]{0,12}").prop_map(|(i, t)| Line::Comment(i, t)),
    ]
}

fn num() -> impl Strategy<Value = Num> {
    let pad = || prop::sample::select(vec!["", " ", "\t"]);
    (
        -80.0f64..80.0,
        0u8..6,
        prop::bool::weighted(0.2),
        pad(),
        pad(),
    )
        .prop_map(|(x, fmt, quoted, pre, post)| Num {
            x,
            fmt,
            quoted,
            // A blank before a quote would make it an ordinary character.
            pre: if quoted { "" } else { pre },
            post,
        })
}

fn line() -> impl Strategy<Value = Line> {
    let row = (
        prop::collection::vec(num(), 6),
        prop_oneof!["[a-z]{0,4}", "[a-z ,#\"\n]{0,10}", "[a-z]{0,3}\r\n# x"],
        prop::sample::select(vec![0u8, 0, 0, 0, 0, 0, 0, 0, 1, 2]),
    )
        .prop_map(|(n, t, b)| Line::Row(n, t, b));
    prop_oneof![1 => comment(), 3 => row]
}

fn log() -> impl Strategy<Value = Gen> {
    (
        any::<bool>(),
        prop::collection::vec(comment(), 0..4),
        any::<bool>(),
        0usize..7,
        prop::collection::vec((line(), any::<bool>()), 0..24),
        any::<bool>(),
    )
        .prop_map(
            |(bom, before, quote_header, note_at, body, last_terminated)| Gen {
                bom,
                before,
                quote_header,
                note_at,
                body,
                last_terminated,
            },
        )
}

fn layout_of(r: &Rendered) -> Layout {
    let mut input = r.text.as_bytes();
    let HeaderSearch::Found(h) = records::read_header(Path::new("g.csv"), &mut input).unwrap()
    else {
        panic!("no header");
    };
    assert_eq!(h.line, r.header_line);
    locate(Path::new("g.csv"), &h).unwrap()
}

fn lines_of(errs: &[IoError]) -> Vec<usize> {
    errs.iter()
        .map(|e| match e {
            IoError::Syntax { line, .. } | IoError::Value { line, .. } => *line,
            _ => 0,
        })
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    /// The fast splitter (when there is no quote) and the csv crate give the rows
    /// and errors the generator wrote, at their lines; so does the whole reader,
    /// whatever its block size.
    #[test]
    fn both_paths_read_what_was_written(g in log(), block in 1usize..96) {
        let r = render(&g);
        let layout = layout_of(&r);
        let body = &r.text.as_bytes()[r.header_end..];
        let shift = |v: &[usize]| v.iter().map(|l| l - r.header_line).collect::<Vec<_>>();
        let want_rows: Vec<Measurement> = r.rows.iter()
            .map(|m| Measurement { line: m.line - r.header_line, ..*m })
            .collect();
        let csv = parse_block(Path::new("g.csv"), body, 0, &layout, true, Splitter::Csv, Default::default());
        prop_assert_eq!(&csv.rows.to_vec(), &want_rows);
        prop_assert_eq!(lines_of(&csv.errs), shift(&r.bad));
        if !body.contains(&b'"') {
            let plain = parse_block(Path::new("g.csv"), body, 0, &layout, true, Splitter::Plain, Default::default());
            prop_assert_eq!(&plain.rows, &csv.rows);
            let msgs = |e: &[IoError]| e.iter().map(|e| e.to_string()).collect::<Vec<_>>();
            prop_assert_eq!(msgs(&plain.errs), msgs(&csv.errs));
        }
        let opts = LogOptions { skip_bad_rows: true, ..Default::default() };
        for b in [block, BLOCK] {
            let got = read_log_from(Path::new("g.csv"), r.text.as_bytes(), 0, opts, b);
            match got {
                Ok(log) => {
                    prop_assert_eq!(&log.rows, &r.rows);
                    prop_assert_eq!(lines_of(&log.skipped), r.bad.clone());
                }
                Err(e) => {
                    prop_assert!(r.rows.is_empty(), "{}", e);
                    prop_assert_eq!(lines_of(&[e]), vec![r.header_line]);
                }
            }
        }
    }
}

#[test]
fn a_quoted_line_end_across_a_block_boundary_is_not_a_ragged_row() {
    let head = "psi_cmd_deg,theta_cmd_deg,phi_cmd_deg,yaw_deg,roll_deg,pitch_deg,note\n";
    let row = "1,2,3,4,5,6,\"a\nb\"\n";
    let text = format!("{head}{}", row.repeat(50));
    for block in [1, 7, 14, 15, 16, 17, 100] {
        let log = read_log_from(
            Path::new("q.csv"),
            text.as_bytes(),
            0,
            LogOptions::default(),
            block,
        )
        .unwrap();
        let lines: Vec<usize> = log.rows.iter().map(|m| m.line).collect();
        assert_eq!(
            lines,
            (0..50).map(|k| 2 + 2 * k).collect::<Vec<_>>(),
            "block {block}"
        );
    }
}

#[test]
fn indented_comments_and_blank_lines_before_the_header_keep_line_numbers() {
    let text = "\n   # indented\r\n\npsi_cmd_deg,theta_cmd_deg,phi_cmd_deg,yaw_deg,roll_deg,pitch_deg\r\n  # c\r\n1,2,3,4,5,6\r\n1,2,3\n";
    for block in [3, BLOCK] {
        let e = read_log_from(
            Path::new("l.csv"),
            text.as_bytes(),
            0,
            LogOptions::default(),
            block,
        )
        .unwrap_err()
        .to_string();
        assert_eq!(e, "l.csv:7:1: ragged row: 3 fields where the header has 6");
        let log = read_log_from(
            Path::new("l.csv"),
            text.as_bytes(),
            0,
            LogOptions {
                skip_bad_rows: true,
                ..Default::default()
            },
            block,
        )
        .unwrap();
        assert_eq!(log.rows[0].line, 6);
    }
}

proptest! {
    /// Plain decimals (the quick path) read as the standard library reads them.
    #[test]
    fn plain_decimals_agree_with_std(w in 0u64..(1 << 53), frac in 0usize..23, neg: bool, point: bool) {
        let s = w.to_string();
        let s = if frac == 0 {
            if point { format!("{s}.") } else { s }
        } else {
            let s = format!("{s:0>width$}", width = frac + 1);
            format!("{}.{}", &s[..s.len() - frac], &s[s.len() - frac..])
        };
        let text = if neg { format!("-{s}") } else { s };
        let want: f64 = text.parse().unwrap();
        prop_assert_eq!(parse_field(text.as_bytes(), &pos()).unwrap().to_bits(), want.to_bits());
    }
}

#[test]
fn plain_parse_defers_what_it_cannot_read_exactly() {
    for text in [
        "",
        "-",
        "+",
        ".",
        "-.",
        "1.2.3",
        "1e3",
        "1 ",
        " 1",
        "9007199254740993",
        "0.12345678901234567890",
        "12345678901234567890",
        "1,5",
        "1234567:",
        "12345678.1234567/",
        "1.2345678-",
        "-+1",
        "1/345678.0",
    ] {
        assert_eq!(parse_plain(text.as_bytes()), None, "{text}");
    }
    assert_eq!(
        parse_plain(b"-0.0").map(f64::to_bits),
        Some((-0.0f64).to_bits())
    );
    assert_eq!(parse_plain(b"4.024857"), Some(4.024857));
    assert_eq!(parse_plain(b".5"), Some(0.5));
    assert_eq!(parse_plain(b"5."), Some(5.0));
}

#[test]
fn fast_parse_rejects_what_std_rejects() {
    for bad in ["", "abc", "1.2.3", "nan", "inf", "-inf", "1e999", "0x10"] {
        assert!(parse_field(bad.as_bytes(), &pos()).is_err(), "{bad}");
    }
}
