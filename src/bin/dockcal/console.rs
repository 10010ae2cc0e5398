//! Where the binary's output goes, in one place: results on stdout; warnings, notes,
//! progress and errors on stderr. Under `--json` the results are one JSON document on
//! stdout (the subcommand's typed result) and the text results are not printed; when a
//! file is written to stdout (`--out -`), the text results go to stderr instead.

use serde::Serialize;
use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

/// `--json` was given.
static JSON: AtomicBool = AtomicBool::new(false);
/// A file is written to stdout (`--out -`): nothing else may go there.
static STDOUT_TAKEN: AtomicBool = AtomicBool::new(false);
/// The JSON document of the run (under `--json`), printed when the run succeeds.
static DOCUMENT: Mutex<Option<String>> = Mutex::new(None);
/// The files the run wrote, for the document of a subcommand without a typed result.
static WROTE: Mutex<Vec<String>> = Mutex::new(Vec::new());

/// Sets the mode from the command line (called once, first).
pub fn init(json: bool) {
    JSON.store(json, Ordering::Relaxed);
}

/// Whether `--json` was given.
pub fn json() -> bool {
    JSON.load(Ordering::Relaxed)
}

/// Claims stdout for a file (`--out -`); refused under `--json` (one document there).
pub fn take_stdout() -> Result<(), crate::Usage> {
    if json() {
        return Err(crate::Usage(
            "--out - (`-`: standard output) and --json both write to stdout; give one (or --out FILE)".into(),
        ));
    }
    STDOUT_TAKEN.store(true, Ordering::Relaxed);
    Ok(())
}

/// Prints result text (`out!`/`outln!`): stdout, or stderr when a file goes to stdout,
/// or nowhere under `--json`.
pub fn text(args: std::fmt::Arguments<'_>) {
    if json() {
        return;
    }
    if STDOUT_TAKEN.load(Ordering::Relaxed) {
        let _ = std::io::stderr().lock().write_fmt(args);
    } else {
        // A closed pipe ends the process quietly (SIGPIPE is restored in `main`).
        let _ = std::io::stdout().lock().write_fmt(args);
    }
}

/// A warning, on stderr.
pub fn warn(message: impl std::fmt::Display) {
    eprintln!("warning: {message}");
}

/// A note, on stderr.
pub fn note(message: impl std::fmt::Display) {
    eprintln!("note: {message}");
}

/// Records that the run wrote `path`, for the document of a subcommand without a typed result.
pub fn wrote(path: impl std::fmt::Display) {
    let p = path.to_string();
    if let Ok(mut w) = WROTE.lock() {
        w.push(p);
    }
}

/// Sets the run's JSON document: `value`, the subcommand's typed result.
pub fn document(value: &impl Serialize) {
    if !json() {
        return;
    }
    match serde_json::to_string_pretty(value) {
        Ok(text) => document_text(text),
        Err(e) => warn(format_args!("the JSON result could not be made: {e}")),
    }
}

/// Sets the run's JSON document from its text (a result file's own JSON).
pub fn document_text(text: String) {
    if let Ok(mut d) = DOCUMENT.lock() {
        *d = Some(text);
    }
}

/// The document of a run without a typed result: the subcommand and the files written.
#[derive(Serialize)]
struct Wrote<'a> {
    command: &'a str,
    wrote: Vec<String>,
}

/// Under `--json`, prints the run's one document on stdout after a run that ended with
/// `code` 0 (the typed result, or the files written); nothing after a failure (the
/// error is on stderr, the exit code says which).
pub fn finish(command: &str, code: u8) {
    if !json() || code != 0 {
        return;
    }
    let doc = DOCUMENT.lock().ok().and_then(|mut d| d.take());
    let doc = doc.unwrap_or_else(|| {
        let wrote = WROTE.lock().map(|w| w.clone()).unwrap_or_default();
        serde_json::to_string_pretty(&Wrote { command, wrote }).unwrap_or_default()
    });
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{doc}");
    let _ = out.flush();
}

/// Result text, as `print!` (see [`text`]).
#[macro_export]
macro_rules! out {
    ($($t:tt)*) => { $crate::console::text(format_args!($($t)*)) };
}

/// Result text with a line end, as `println!` (see [`text`]).
#[macro_export]
macro_rules! outln {
    () => { $crate::console::text(format_args!("\n")) };
    ($($t:tt)*) => { $crate::console::text(format_args!("{}\n", format_args!($($t)*))) };
}

/// A calibration report as text: the report on stdout ([`text`]), its warnings on stderr.
pub fn calibration(rep: &dockcal::calibrate::CalibrationReport) {
    let shown = rep.to_string();
    for line in shown.split_inclusive('\n') {
        match line.strip_prefix("warning: ") {
            Some(w) => warn(w.trim_end()),
            None => text(format_args!("{line}")),
        }
    }
}
