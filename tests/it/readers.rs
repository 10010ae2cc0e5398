//! Every reader on bad input: the fuzz corpus replayed, a seeded random-mutation
//! pass over each reader, and the issue-13 parsing cases, each checked for the
//! file:line it names.

use crate::common;
use common::*;
use dockcal::calibrate::CalibrationReport;
use dockcal::io::log::{read_log_blocks, read_log_reader, LogOptions};
use dockcal::io::table::{check_against_sidecar, table_from_bytes};
use dockcal::io::{utf8_text, IoError, Problem};
use rand::{Rng, SeedableRng};
use std::path::Path;

/// The fuzz targets' bodies, so the corpus and the mutations run what the fuzzers run.
fn log_target(data: &[u8]) {
    let (block, skip, text) = match data {
        [a, b, rest @ ..] => (
            1 + (*a as usize % 64) * (1 + *b as usize % 4),
            b & 1 == 1,
            rest,
        ),
        _ => (1 << 20, false, data),
    };
    let opts = LogOptions {
        skip_bad_rows: skip,
        force_units: false,
        memory_limit: Some(1 << 30),
    };
    let small = read_log_blocks(Path::new("f.csv"), text, opts, block);
    let big = read_log_blocks(Path::new("f.csv"), text, opts, 1 << 20);
    match (&small, &big) {
        (Ok(a), Ok(b)) => assert_eq!(a.rows, b.rows),
        (Err(a), Err(b)) => assert_eq!(a.to_string(), b.to_string()),
        _ => panic!("block {block}: {} vs {}", small.is_ok(), big.is_ok()),
    }
}

fn problem_target(data: &[u8]) {
    let p = Path::new("f.toml");
    if let Ok(text) = utf8_text(p, data.to_vec()) {
        let _ = Problem::parse(p, &text);
    }
}

fn calibration_target(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data) {
        match CalibrationReport::from_json(text) {
            Ok(r) => {
                for (_, e) in r.parameters.iter() {
                    assert!(e.value_arcsec.abs() <= 3600.0);
                }
            }
            Err(e) => {
                let _ = (e.line(), e.to_string());
            }
        }
    }
}

fn table_target(data: &[u8]) {
    let cut = data.iter().position(|&b| b == 0).unwrap_or(data.len());
    let (table, side) = (&data[..cut], data.get(cut + 1..).unwrap_or(&[]));
    if let Ok(t) = table_from_bytes(Path::new("t.csv"), table)
        && let Ok(text) = std::str::from_utf8(side)
    {
        let _ = check_against_sidecar(Path::new("t.csv"), &t, Path::new("t.json"), text);
    }
}

/// The targets whose bodies live in fuzz/bodies/, shared with the fuzzers word for word.
mod shared {
    include!("../../fuzz/bodies/count.rs");
    include!("../../fuzz/bodies/plan_input.rs");
    include!("../../fuzz/bodies/simulate_options.rs");
    include!("../../fuzz/bodies/report_inputs.rs");
}

type Target = fn(&[u8]);
const TARGETS: [(&str, Target); 7] = [
    ("log_reader", log_target),
    ("problem_file", problem_target),
    ("calibration_json", calibration_target),
    ("table_sidecar", table_target),
    ("plan_input", shared::plan_target),
    ("simulate_options", shared::simulate_target),
    ("report_inputs", shared::report_target),
];

fn corpus(name: &str) -> Vec<Vec<u8>> {
    let dir = root().join("fuzz/corpus").join(name);
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .flatten()
        .map(|e| e.path())
        .collect();
    files.sort();
    // A file a running fuzzer has just removed (it reduces its corpus) is skipped.
    files.iter().filter_map(|p| std::fs::read(p).ok()).collect()
}

#[test]
fn the_fuzz_corpus_replays_without_a_panic() {
    for (name, target) in TARGETS {
        let inputs = corpus(name);
        assert!(!inputs.is_empty(), "{name}: no corpus");
        for input in &inputs {
            target(input);
        }
    }
}

/// One random edit: a flipped bit, an inserted token, a deleted or repeated span.
fn mutate(rng: &mut rand_chacha::ChaCha8Rng, v: &mut Vec<u8>) {
    const TOKENS: [&[u8]; 14] = [
        b"\"",
        b"\n",
        b"\r\n",
        b",",
        b"#",
        b"1e308",
        b"-1e-320",
        b"nan",
        b"\xff",
        b"[",
        b"]",
        b"{",
        b"}",
        b"999999999999999999999",
    ];
    let at = if v.is_empty() {
        0
    } else {
        rng.random_range(0..v.len())
    };
    match rng.random_range(0..4) {
        0 if !v.is_empty() => v[at] ^= 1 << rng.random_range(0..8),
        1 => {
            let t = TOKENS[rng.random_range(0..TOKENS.len())];
            v.splice(at..at, t.iter().copied());
        }
        2 if !v.is_empty() => {
            let end = (at + rng.random_range(1..64)).min(v.len());
            v.drain(at..end);
        }
        _ if !v.is_empty() => {
            let end = (at + rng.random_range(1..128)).min(v.len());
            let span: Vec<u8> = v[at..end].to_vec();
            v.splice(at..at, span);
        }
        _ => v.push(b'"'),
    }
}

#[test]
fn a_seeded_mutation_pass_never_panics_any_reader() {
    let seeds: [(&str, Vec<u8>); 4] = [
        ("log_reader", {
            let mut v = vec![7u8, 1];
            let t = std::fs::read(root().join("data/sample-rig-log.csv")).unwrap();
            v.extend_from_slice(&t[..t.len().min(4000)]);
            v
        }),
        (
            "problem_file",
            std::fs::read(root().join("problems/paper-rig.toml")).unwrap(),
        ),
        (
            "calibration_json",
            std::fs::read(root().join("tests/data/calibration.json")).unwrap(),
        ),
        ("table_sidecar", {
            let mut v =
                std::fs::read(root().join("tests/data/sidecar-v0/compensation.csv")).unwrap();
            v.push(0);
            v.extend(
                std::fs::read(root().join("tests/data/sidecar-v0/compensation.json")).unwrap(),
            );
            v
        }),
    ];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
    for ((name, target), (seed_name, seed)) in TARGETS.iter().zip(seeds) {
        assert_eq!(*name, seed_name);
        for _ in 0..300 {
            let mut v = seed.clone();
            for _ in 0..rng.random_range(1..6) {
                mutate(&mut rng, &mut v);
            }
            target(&v);
        }
    }
}

const HEAD: &str = "psi_cmd_deg,theta_cmd_deg,phi_cmd_deg,yaw_deg,roll_deg,pitch_deg";

fn read(text: &[u8]) -> Result<dockcal::io::log::RigLog, IoError> {
    read_log_reader(Path::new("l.csv"), text, LogOptions::default())
}

#[test]
fn a_quoted_multiline_field_across_the_1_mib_block_boundary_reads() {
    let row = "1,2,3,4,5,6,\"a\nb\"\n";
    let mut text = format!("{HEAD},note\n");
    // Enough rows that several land across each 1 MiB boundary.
    let n = (3 << 20) / row.len();
    for _ in 0..n {
        text.push_str(row);
    }
    let log = read(text.as_bytes()).unwrap();
    assert_eq!(log.rows.len(), n);
    assert!(log
        .rows
        .iter()
        .enumerate()
        .all(|(k, m)| m.line == 2 + 2 * k));
}

#[test]
fn header_faults_name_their_line() {
    // A duplicated column.
    let e = read(format!("\n\n# c\n{HEAD},yaw_deg\n1,2,3,4,5,6,7\n").as_bytes()).unwrap_err();
    assert_eq!(
        e.to_string(),
        "l.csv:4:1: column `yaw_deg` appears twice (fields 4 and 7): the header must name each column once"
    );
    // Blank lines before the header keep the line numbers.
    let e = read(format!("\n \n\n{HEAD}\n1,2,3,x,5,6\n").as_bytes()).unwrap_err();
    assert!(e.to_string().starts_with("l.csv:5: `yaw_deg`"), "{e}");
    // A non-UTF-8 byte in a field: the line, and the field's text.
    let mut t = format!("{HEAD}\n1,2,3,4").into_bytes();
    t.extend(b"\xff,5,6\n");
    let e = read(&t).unwrap_err().to_string();
    assert!(e.starts_with("l.csv:2: `yaw_deg`: `4"), "{e}");
    // A non-UTF-8 byte in a comment is a comment.
    let mut t = b"# caf\xe9\n".to_vec();
    t.extend(format!("{HEAD}\n1,2,3,4,5,6\n").as_bytes());
    assert_eq!(read(&t).unwrap().rows[0].line, 3);
}

#[test]
fn a_long_bad_field_is_echoed_at_most_80_characters() {
    // (A field past 1 MiB is a record too long: `a_record_without_an_end_...`.)
    let field = "7".repeat(500_000) + "x";
    let e = read(format!("{HEAD}\n1,2,3,{field},5,6\n").as_bytes()).unwrap_err();
    let msg = e.to_string();
    assert!(msg.len() < 200, "{} characters", msg.len());
    assert!(
        msg.contains(&format!(
            "`{}… ({} characters)`",
            "7".repeat(80),
            field.len()
        )),
        "{msg}"
    );
}

#[test]
fn a_record_without_an_end_is_refused_at_its_line() {
    let mut text = format!("{HEAD},note\n1,2,3,4,5,6,x\n1,2,3,4,5,6,\"open");
    text.push_str(&"y".repeat(3 << 20));
    let e = read(text.as_bytes()).unwrap_err().to_string();
    assert!(e.starts_with("l.csv:3:1: a record"), "{e}");
}

#[test]
fn a_log_too_large_for_the_memory_is_refused_before_the_rest_is_read() {
    let mut text = format!("{HEAD}\n");
    for _ in 0..1000 {
        text.push_str("1,2,3,4,5,6\n");
    }
    let opts = LogOptions {
        memory_limit: Some(10_000),
        ..Default::default()
    };
    let e = read_log_reader(Path::new("l.csv"), text.as_bytes(), opts).unwrap_err();
    assert!(matches!(e, IoError::TooLarge { rows: 1000, .. }), "{e}");
    assert!(
        e.to_string().contains("more than the 0 MB available"),
        "{e}"
    );
    // With room, it reads.
    let opts = LogOptions {
        memory_limit: Some(1 << 30),
        ..Default::default()
    };
    assert_eq!(
        read_log_reader(Path::new("l.csv"), text.as_bytes(), opts)
            .unwrap()
            .rows
            .len(),
        1000
    );
}

#[test]
fn problem_file_faults_name_the_key_line() {
    let text = paper_problem();
    let p = Path::new("p.toml");
    let line_of = |needle: &str| text.lines().position(|l| l.starts_with(needle)).unwrap() + 1;
    // A list of three where two are expected: refused, not truncated.
    let bad = text.replacen("psi_deg = [0.0, 10.0]", "psi_deg = [0.0, 10.0, 20.0]", 1);
    let e = Problem::parse(p, &bad).unwrap_err().to_string();
    assert_eq!(
        e,
        format!(
            "p.toml:{}:1: envelope.psi_deg = [0, 10, 20] must be an interval [lo, hi] with lo < hi, each within (-90, 90)",
            line_of("psi_deg = [0.0, 10.0]")
        )
    );
    // And in [compensation], a fixed-size list of another length.
    let bad = text.replace(
        "axis_weights = [1.0, 1.0, 1.0]",
        "axis_weights = [1.0, 1.0, 1.0, 9.0]",
    );
    let e = Problem::parse(p, &bad).unwrap_err().to_string();
    assert_eq!(
        e,
        format!(
            "p.toml:{}:16: `compensation.axis_weights`: invalid length 4, expected a list of 3 values",
            line_of("axis_weights")
        )
    );
    // Every fixed-length list of the file: refused at its key, not truncated.
    for (old, new, want) in [
        (
            "noise_arcsec = [1.0, 1.0, 1.5]",
            "noise_arcsec = [1.0, 1.0, 1.5, 2.0]",
            "1: instrument.noise_arcsec = [1, 1, 1.5, 2] must be a list of 3 values, \
             each within [1e-6, 3600] (yaw, roll, pitch in arcsec; below 1e-6 the weights \
             1/sigma^2 overflow the fit, above 1 deg no instrument calibrates arc-second errors)",
        ),
        (
            "mandrel_kg_m2 = [37.78, 3.75, 37.78]",
            "mandrel_kg_m2 = [37.78, 3.75]",
            "1: inertia.mandrel_kg_m2 = [37.78, 3.75] must be a list of 3 values, \
             each positive and finite (the mandrel's inertias A, B, C in kg m^2)",
        ),
        (
            "initial_misalignment_deg = [0.5, 0.5, 0.0]",
            "initial_misalignment_deg = [0.5, 0.5, 0.0, 0.0]",
            "28: `capture.initial_misalignment_deg`: invalid length 4, expected a list of 3 values",
        ),
    ] {
        let bad = text.replace(old, new);
        let e = Problem::parse(p, &bad).unwrap_err().to_string();
        let line = bad.lines().position(|l| l.starts_with(new)).unwrap() + 1;
        assert_eq!(e, format!("p.toml:{line}:{want}"));
    }
    // A non-UTF-8 byte in a comment: its line and column.
    let mut bytes = text.clone().into_bytes();
    let at = text.find("\n#").unwrap() + 3;
    bytes.insert(at, 0xff);
    let e = utf8_text(p, bytes).unwrap_err().to_string();
    let line = text[..at].matches('\n').count() + 1;
    assert_eq!(
        e,
        format!("p.toml:{line}:3: byte 0xFF is not UTF-8 (the file must be UTF-8 text)")
    );
}

#[test]
fn sidecar_errors_name_the_key_line() {
    let dir = root().join("tests/data/sidecar-v0");
    let table = std::fs::read(dir.join("compensation.csv")).unwrap();
    let side = std::fs::read_to_string(dir.join("compensation.json")).unwrap();
    let t = table_from_bytes(Path::new("t.csv"), &table).unwrap();
    assert!(check_against_sidecar(Path::new("t.csv"), &t, Path::new("t.json"), &side).is_ok());
    let bad = side.replace("\"offset_limit_deg\": 0.5", "\"offset_limit_deg\": 1e-9");
    let e = check_against_sidecar(Path::new("t.csv"), &t, Path::new("t.json"), &bad)
        .unwrap_err()
        .to_string();
    let line = side
        .lines()
        .position(|l| l.contains("\"offset_limit_deg\""))
        .unwrap()
        + 1;
    assert!(
        e.starts_with(&format!("t.json:{line}: `limits.offset_limit_deg`")),
        "{e}"
    );
}

/// The shipped calibration with `from` replaced by `to` once.
fn calibration_with(from: &str, to: &str) -> String {
    let text = std::fs::read_to_string(root().join("tests/data/calibration.json")).unwrap();
    assert!(text.contains(from), "{from}");
    text.replacen(from, to, 1)
}

#[test]
fn calibration_json_is_validated_naming_the_key_and_its_line() {
    let text = std::fs::read_to_string(root().join("tests/data/calibration.json")).unwrap();
    assert!(CalibrationReport::from_json(&text).is_ok());
    let line_of = |t: &str, needle: &str| t.lines().position(|l| l.contains(needle)).unwrap() + 1;
    let cases: Vec<(String, &str, String)> = vec![
        (
            calibration_with("23.28962396391036", "1e6"),
            "parameters.delta1.value_arcsec",
            "1e6 is out of range (allowed [-3600, 3600] arcsec".into(),
        ),
        (
            calibration_with("12.031549124681211", "1e300"),
            "parameters.bias_psi.value_arcsec",
            "out of range".into(),
        ),
        (
            calibration_with("1.1084931572731493", "-1.1084931572731493"),
            "parameters.delta1.std_arcsec",
            "not a standard deviation".into(),
        ),
        (
            calibration_with("\"converged\"", "\"undetermined\""),
            "status",
            "contradicts identifiability.undetermined".into(),
        ),
        (
            calibration_with("1.228757079721395", "-1.228757079721395"),
            "covariance_arcsec2[0][0]",
            "a variance is never negative".into(),
        ),
        (
            calibration_with("-0.10782005084654385", "0.5"),
            "covariance_arcsec2[1][0]",
            "but [0][1] is 0.5: the covariance must be symmetric".into(),
        ),
    ];
    for (bad, key, want) in cases {
        let e = CalibrationReport::from_json(&bad).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.starts_with(&format!("`{key}`")) && msg.contains(&want),
            "{key}: {msg}"
        );
        assert!(e.line() > 0 && e.column() > 0, "{key}: no position");
        if key.starts_with("parameters") {
            let field = key.rsplit('.').next().unwrap();
            let name = key.split('.').nth(1).unwrap();
            let l = line_of(&bad, &format!("\"{name}\""));
            let l = l + bad.lines().skip(l).position(|x| x.contains(field)).unwrap() + 1;
            assert_eq!(e.line(), l, "{key}");
        }
    }
    // A non-PSD covariance: symmetric, but correlation 0.999 pairs that contradict.
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let mut w = v.clone();
    let c = w["covariance_arcsec2"].as_array_mut().unwrap();
    for (i, j) in [(0, 4), (4, 0)] {
        c[i].as_array_mut().unwrap()[j] = serde_json::json!(5.0);
    }
    let e = CalibrationReport::from_json(&serde_json::to_string_pretty(&w).unwrap()).unwrap_err();
    assert!(e.to_string().contains("not positive semi-definite"), "{e}");
    // A wrongly shaped covariance.
    let mut w = v;
    w["covariance_arcsec2"].as_array_mut().unwrap().pop();
    let e = CalibrationReport::from_json(&serde_json::to_string_pretty(&w).unwrap()).unwrap_err();
    assert!(e.to_string().contains("4 rows, expected 5"), "{e}");
}

#[test]
fn compensate_refuses_an_invalid_calibration_with_exit_2_and_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let cal = tmp.path().join("cal.json");
    std::fs::write(&cal, calibration_with("23.28962396391036", "1e6")).unwrap();
    let out = tmp.path().join("out");
    let problem = root().join("problems/paper-rig.toml");
    let o = dockcal(
        tmp.path(),
        &[
            "compensate",
            cal.to_str().unwrap(),
            "--problem",
            problem.to_str().unwrap(),
            "--out",
            out.join("t.csv").to_str().unwrap(),
        ],
    );
    assert_fails(
        &o,
        2,
        &["cal.json:4:23:", "parameters.delta1.value_arcsec"],
        &out,
    );
}

#[cfg(unix)]
#[test]
fn check_table_reads_a_fifo_and_stdin() {
    let tmp = tempfile::tempdir().unwrap();
    let table = std::fs::read(root().join("tests/data/sidecar-v0/compensation.csv")).unwrap();
    let fifo = tmp.path().join("t.csv");
    assert!(std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    let (f2, t2) = (fifo.clone(), table.clone());
    let writer = std::thread::spawn(move || std::fs::write(&f2, t2).unwrap());
    let o = dockcal(tmp.path(), &["check-table", fifo.to_str().unwrap()]);
    writer.join().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("valid table, 3 x 3 nodes"),
        "{}",
        stdout(&o)
    );
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_dockcal"))
        .args(["check-table", "-"])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    {
        use std::io::Write;
        child.stdin.take().unwrap().write_all(&table).unwrap();
    }
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success() && stdout(&o).contains("valid table"));
}

#[test]
fn a_mix_of_radian_and_degree_columns_is_refused_naming_the_columns() {
    // The case: the measured columns in radians, the commands in degrees.
    let e = read(sample_in_units(&[3, 4, 5]).as_bytes())
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("l.csv:3: `yaw_deg,roll_deg,pitch_deg`: "),
        "{e}"
    );
    for needle in [
        "look like radians",
        "psi_cmd_deg",
        "yaw_rad, roll_rad, pitch_rad",
        "--force-units",
    ] {
        assert!(e.contains(needle), "{needle}: {e}");
    }
    // One column alone is found too, and only that one is named.
    let e = read(sample_in_units(&[4]).as_bytes())
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("l.csv:3: `roll_deg`: the columns roll_deg look"),
        "{e}"
    );
    // A command column in radians.
    let e = read(sample_in_units(&[0]).as_bytes())
        .unwrap_err()
        .to_string();
    assert!(e.contains("`psi_cmd_deg`"), "{e}");
    // The same log in one unit throughout reads (degrees as written).
    assert_eq!(
        read(sample_in_units(&[]).as_bytes()).unwrap().rows.len(),
        600
    );
    // Forced, it reads with a warning that names the columns.
    let forced = read_log_reader(
        Path::new("f.csv"),
        sample_in_units(&[3, 4, 5]).as_bytes(),
        LogOptions {
            force_units: true,
            ..LogOptions::default()
        },
    )
    .unwrap();
    assert!(
        forced.warnings[0].contains("yaw_deg, roll_deg, pitch_deg"),
        "{:?}",
        forced.warnings
    );
}

#[test]
fn a_log_whose_columns_are_named_rad_and_deg_rightly_reads_as_one() {
    // The measured columns in radians and named so: the same rows as the degree log.
    let deg = read(sample_in_units(&[]).as_bytes()).unwrap();
    let text = sample_in_units(&[3, 4, 5])
        .replace("yaw_deg,roll_deg,pitch_deg", "yaw_rad,roll_rad,pitch_rad");
    let rad = read(text.as_bytes()).unwrap();
    assert!(rad.warnings.is_empty());
    for (a, b) in deg.rows.iter().zip(&rad.rows) {
        assert!((a.att.yaw - b.att.yaw).abs() < 1e-12 && (a.att.pitch - b.att.pitch).abs() < 1e-12);
    }
}

#[test]
fn semicolon_and_upper_case_headers_get_a_hint_at_their_line_and_column() {
    let e = read(
        b"# x\npsi_cmd_deg;theta_cmd_deg;phi_cmd_deg;yaw_deg;roll_deg;pitch_deg\n1;2;3;4;5;6\n",
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.starts_with("l.csv:2:12: the header is separated by `;` (6 fields)"),
        "{e}"
    );
    assert!(e.contains("replace each `;` by `,`"), "{e}");
    let e =
        read(b"psi_cmd_deg,THETA_CMD_DEG,phi_cmd_deg,yaw_deg,roll_deg,pitch_deg\n1,2,3,4,5,6\n")
            .unwrap_err()
            .to_string();
    assert!(e.starts_with("l.csv:1:13: column `THETA_CMD_DEG`"), "{e}");
    assert!(e.contains("lower-case (`theta_cmd_deg`)"), "{e}");
    // An upper-case column the log does not need is only ignored.
    let ok = read(
        b"psi_cmd_deg,theta_cmd_deg,phi_cmd_deg,yaw_deg,roll_deg,pitch_deg,NOTE\n1,2,3,4,5,6,x\n",
    )
    .unwrap();
    assert_eq!(ok.ignored_columns, vec!["NOTE"]);
}

#[test]
fn verify_json_of_the_array_form_reads_as_the_named_one() {
    use dockcal::io::results::VerifyFile;
    // A verify.json as written now: named axes; the same with every per-axis object
    // turned back into the array of earlier versions reads to the same report.
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let o = dockcal(
        tmp.path(),
        &[
            "run",
            root().join("data/sample-rig-log.csv").to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "-q",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(out.join("verify.json")).unwrap();
    let named: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert!(
        named["model"]["after"]["worst_arcsec"]["pitch"].is_f64(),
        "{text}"
    );
    fn to_arrays(v: &mut serde_json::Value) {
        if let Some(m) = v.as_object_mut() {
            let mut keys: Vec<&str> = m.keys().map(String::as_str).collect();
            keys.sort_unstable();
            if keys == ["pitch", "roll", "yaw"] {
                *v = serde_json::Value::Array(vec![
                    m["yaw"].clone(),
                    m["roll"].clone(),
                    m["pitch"].clone(),
                ]);
                return;
            }
            m.values_mut().for_each(to_arrays);
        } else if let Some(a) = v.as_array_mut() {
            a.iter_mut().for_each(to_arrays);
        }
    }
    let mut old = named.clone();
    to_arrays(&mut old);
    let old_text = serde_json::to_string_pretty(&old).unwrap();
    assert!(
        old_text.contains("\"worst_arcsec\": [") && !old_text.contains("\"yaw\":"),
        "{old_text}"
    );
    let p = Path::new("verify.json");
    assert_eq!(
        VerifyFile::from_text(p, &old_text).unwrap(),
        VerifyFile::from_text(p, &text).unwrap()
    );
    // A named object missing an axis is refused at its line.
    let bad = text.replacen("\"pitch\"", "\"pitch_x\"", 1);
    let e = VerifyFile::from_text(p, &bad).unwrap_err().to_string();
    assert!(
        e.starts_with("verify.json:") && e.contains("pitch_x"),
        "{e}"
    );
}

/// The log reader's own hash of a log of many 1 MiB blocks (comments, CRLF and a
/// skipped line between them) is the SHA-256 of the file's bytes computed here, and
/// its rows are those of the plain reader: reading the blocks into reused memory
/// changes nothing.
#[test]
fn the_traced_reader_hashes_every_byte_and_reads_the_same_rows() {
    use dockcal::io::log::{read_log, read_log_rows, read_log_rows_traced};
    use sha2::Digest;
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("many-blocks.csv");
    let mut text = String::from(
        "# a comment\r\npsi_cmd_deg,theta_cmd_deg,phi_cmd_deg,yaw_deg,roll_deg,pitch_deg\r\n",
    );
    for i in 0..80_000u32 {
        let x = f64::from(i % 7_919) * 1e-3;
        text.push_str(&format!(
            "{x},{:.6},1.5,{x},{:.6},1.5\r\n",
            x / 2.0,
            x / 2.0
        ));
        if i % 25_000 == 24_999 {
            text.push_str("# between blocks\r\n\r\n");
        }
    }
    assert!(
        text.len() > 3 << 20,
        "{} bytes: fewer than four blocks",
        text.len()
    );
    std::fs::write(&p, &text).unwrap();
    let opts = LogOptions::default();
    let (log, input) = read_log_rows_traced(&p, opts).unwrap();
    let want: String = sha2::Sha256::digest(text.as_bytes())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    assert_eq!(input.sha256.as_deref(), Some(want.as_str()));
    assert_eq!(input.bytes, Some(text.len() as u64));
    assert_eq!(log.rows, read_log_rows(&p, opts).unwrap().rows);
    let rows = read_log(&p, opts).unwrap().rows;
    assert_eq!(rows.len(), 80_000);
    assert_eq!((rows[0].line, rows[25_000].line), (3, 25_005));
    assert_eq!(log.rows.to_vec(), rows);
}
