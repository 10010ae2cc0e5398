//! `dockcal`: the command-line face of the dockcal library.
//!
//! This binary only parses arguments, calls the library and prints.

mod calibrate;
mod compensate;
mod console;
mod dynamics;
mod errors;
mod history;
mod import;
mod plan;
mod pointing;
mod report;
mod run;
mod simulate;

use clap::{CommandFactory, Parser, Subcommand};
use dockcal::io::output::OutputSet;
use std::path::Path;
use std::process::ExitCode;

/// `--version`: the version and the git commit built from (`unknown` outside a checkout).
const VERSION: &str = concat!(
    env!("CARGO_PKG_VERSION"),
    " (git ",
    env!("DOCKCAL_GIT_COMMIT"),
    ")"
);

/// Calibrate and compensate the attitude errors of a small-satellite docking test rig.
///
/// Results go to stdout; warnings, notes, progress and errors to stderr. Exit codes:
/// 0 done, 1 a solver or system failure, 2 bad input (nothing written), 3 a log that
/// cannot determine the parameters, 4 an incomplete capture (`dynamics`).
#[derive(Parser)]
#[command(name = "dockcal", version = VERSION, about, long_about = None)]
struct Cli {
    /// No progress bars (they go to stderr, and only when it is a terminal).
    #[arg(long, short, global = true)]
    quiet: bool,
    /// Print the result as one JSON document on stdout (the subcommand's typed result)
    /// instead of text; warnings and notes stay on stderr.
    #[arg(long, global = true)]
    json: bool,
    #[command(subcommand)]
    command: Command,
}

/// Whether `--quiet` was given.
static QUIET: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// A progress bar of `n` steps on stderr: hidden with `--quiet` or when stderr is not a terminal.
pub fn progress_bar(n: u64, msg: &'static str, unit: &str) -> indicatif::ProgressBar {
    if QUIET.load(std::sync::atomic::Ordering::Relaxed) {
        return indicatif::ProgressBar::hidden();
    }
    let pb =
        indicatif::ProgressBar::with_draw_target(Some(n), indicatif::ProgressDrawTarget::stderr());
    pb.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{{msg}} [{{bar:30}}] {{pos}}/{{len}} {unit} ({{elapsed}})"
        ))
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    pb.set_message(msg);
    pb.with_finish(indicatif::ProgressFinish::AndClear)
}

/// A spinner with the elapsed time on stderr, for work of unknown length: hidden with
/// `--quiet` or when stderr is not a terminal. Finish it before printing (dropped, it clears).
pub fn spinner(msg: &'static str) -> indicatif::ProgressBar {
    if QUIET.load(std::sync::atomic::Ordering::Relaxed) {
        return indicatif::ProgressBar::hidden();
    }
    let pb =
        indicatif::ProgressBar::with_draw_target(None, indicatif::ProgressDrawTarget::stderr());
    pb.set_style(
        indicatif::ProgressStyle::with_template("{spinner} {msg} ({elapsed})")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()),
    );
    pb.set_message(msg);
    let pb = pb.with_finish(indicatif::ProgressFinish::AndClear);
    pb.enable_steady_tick(std::time::Duration::from_millis(120));
    pb
}

#[derive(Subcommand)]
enum Command {
    /// The paper's worst-case attitude error analysis (Section 4, Table 3, Fig. 7).
    Errors(errors::Args),
    /// Write a synthetic rig log of known truth, and its truth JSON.
    Simulate(simulate::Args),
    /// Fit delta1, delta2 and the joint biases to a rig log, with uncertainties.
    Calibrate(calibrate::Args),
    /// Solve for the setpoint offsets (Clarabel) and write the controller's table.
    Compensate(compensate::Args),
    /// Verify a table with the exact model (and against a measured log).
    Verify(compensate::VerifyArgs),
    /// Validate a table file (and its sidecar).
    CheckTable(compensate::CheckArgs),
    /// The main job: calibrate, compensate and verify, writing everything (and report.html) to one folder.
    Run(run::Args),
    /// The capture dynamics of the paper's Sections 2-3 for the 24 groups (the role of Table 2).
    Dynamics(dynamics::Args),
    /// Write the HTML report of an output folder (DIR/report.html).
    Report(report::Args),
    /// Plan the poses that calibrate the rig best (optimal experimental design), ordered for rig time.
    Plan(plan::Args),
    /// The rig's record: list, show, compare (the drift test), trend, deploy, export.
    History(history::Args),
    /// Convert another tool's measurements into a dockcal log (`import tpoint FILE.dat`).
    Import(import::Args),
    /// Print a shell completion script (bash, zsh, fish, elvish, powershell) on stdout.
    Completions {
        /// The shell.
        shell: clap_complete::Shell,
    },
    /// Print the man page (roff) on stdout: `dockcal man > dockcal.1`.
    Man,
}

impl Command {
    /// The subcommand's name, as typed.
    fn name(&self) -> &'static str {
        match self {
            Command::Errors(_) => "errors",
            Command::Simulate(_) => "simulate",
            Command::Calibrate(_) => "calibrate",
            Command::Compensate(_) => "compensate",
            Command::Verify(_) => "verify",
            Command::CheckTable(_) => "check-table",
            Command::Run(_) => "run",
            Command::Dynamics(_) => "dynamics",
            Command::Report(_) => "report",
            Command::Plan(_) => "plan",
            Command::History(_) => "history",
            Command::Import(_) => "import",
            Command::Completions { .. } => "completions",
            Command::Man => "man",
        }
    }
}

/// `dockcal completions SHELL`: the completion script on stdout.
fn completions(shell: clap_complete::Shell) -> anyhow::Result<u8> {
    refuse_json("completions")?;
    clap_complete::generate(
        shell,
        &mut Cli::command(),
        "dockcal",
        &mut std::io::stdout(),
    );
    Ok(0)
}

/// `dockcal man`: the man page (roff) on stdout.
fn man() -> anyhow::Result<u8> {
    refuse_json("man")?;
    let mut page = Vec::new();
    clap_mangen::Man::new(Cli::command()).render(&mut page)?;
    out!("{}", String::from_utf8_lossy(&page));
    Ok(0)
}

/// Refuses `--json` for a subcommand whose output is a script, not a result.
fn refuse_json(command: &str) -> anyhow::Result<()> {
    if console::json() {
        return Err(usage(format!(
            "--json: `{command}` prints a script, not a result; run it without --json"
        )));
    }
    Ok(())
}

/// Exit code for bad input (the file, line and key are in the message).
pub const EXIT_BAD_INPUT: u8 = 2;

/// A bad command-line value: exit code 2, like a bad file.
#[derive(Debug)]
pub struct Usage(pub String);

impl std::fmt::Display for Usage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Usage {}

/// Wraps any error as a [`Usage`] error.
pub fn usage(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow::Error::new(Usage(e.to_string()))
}

/// A run's output set: `inputs` registered, `targets` declared (refused at once
/// when one would replace an input, another target or a non-regular file),
/// and what declaring found (stale temporaries) printed.
pub fn outputs(inputs: &[&Path], targets: &[&Path]) -> anyhow::Result<OutputSet> {
    if targets.iter().any(|t| *t == Path::new("-")) {
        console::take_stdout()?;
    }
    let mut set = OutputSet::new();
    for i in inputs {
        set.input(i)?;
    }
    for t in targets {
        set.declare(t)?;
    }
    print_notes(&set);
    Ok(set)
}

/// Registers more inputs (found in a file just read) in a set.
pub fn more_inputs<'a>(
    set: &mut OutputSet,
    inputs: impl IntoIterator<Item = &'a Path>,
) -> anyhow::Result<()> {
    for i in inputs {
        set.input(i)?;
    }
    Ok(())
}

/// Prints what declaring a set's targets found.
pub fn print_notes(set: &OutputSet) {
    for n in set.notes() {
        console::note(n);
    }
}

/// The inputs a problem file names (the paper's tables; not the built-in ones), after
/// printing the notes reading it left (a missing table replaced by the built-in copy).
pub fn problem_inputs(p: &dockcal::io::Problem) -> Vec<&Path> {
    for n in &p.notes {
        console::note(n);
    }
    p.table2
        .iter()
        .chain(&p.table3)
        .map(|x| x.as_path())
        .filter(|x| !dockcal::io::builtin::is_builtin(x))
        .collect()
}

/// Refuses (exit 2) a calibration of `log` whose values its own `compensate` would
/// refuse under `reference` (the shared rule, [`dockcal::rig::check_plausible`]).
pub fn refuse_implausible(
    log: &Path,
    rep: &dockcal::calibrate::CalibrationReport,
    reference: dockcal::terms::Reference,
) -> anyhow::Result<()> {
    rep.refuse_implausible(&log.display().to_string(), reference)
        .map_err(usage)
}

/// Blocks SIGINT and SIGTERM in every thread and handles them in one: a
/// commit under way stops and removes its temporaries, then the process
/// exits with 128 + the signal. Called first, before any thread starts.
#[cfg(unix)]
fn watch_signals() {
    // SAFETY: plain libc calls on a zeroed, initialised signal set; no thread runs yet.
    let set = unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        libc::sigaddset(&mut set, libc::SIGINT);
        libc::sigaddset(&mut set, libc::SIGTERM);
        libc::pthread_sigmask(libc::SIG_BLOCK, &set, std::ptr::null_mut());
        set
    };
    std::thread::spawn(move || {
        let mut sig: libc::c_int = 0;
        // SAFETY: waits for a signal of a set this thread blocks.
        if unsafe { libc::sigwait(&set, &mut sig) } != 0 {
            return;
        }
        let removed = dockcal::io::output::abort_commits();
        let name = if sig == libc::SIGINT {
            "SIGINT"
        } else {
            "SIGTERM"
        };
        eprintln!(
            "error: interrupted ({name}); no output was written or replaced{}",
            if removed > 0 {
                ", temporaries removed"
            } else {
                ""
            }
        );
        std::process::exit(128 + sig);
    });
}

/// A capture error, directly or as the joint-error model of `simulate --dynamics`.
fn capture_error<'a>(
    cause: &'a (dyn std::error::Error + 'static),
) -> Option<&'a dockcal::dynamics::CaptureError> {
    use dockcal::simulate::SimulateError;
    cause.downcast_ref().or_else(|| match cause.downcast_ref() {
        Some(SimulateError::JointErrors(inner)) => inner.downcast_ref(),
        _ => None,
    })
}

fn exit_code(e: &anyhow::Error) -> u8 {
    for cause in e.chain() {
        if let Some(c) = cause.downcast_ref::<dockcal::calibrate::CalibrationError>() {
            return match c {
                dockcal::calibrate::CalibrationError::Solver { .. } => 1,
                dockcal::calibrate::CalibrationError::Undetermined(_) => {
                    crate::calibrate::EXIT_UNDETERMINED
                }
                _ => EXIT_BAD_INPUT,
            };
        }
        if let Some(c) = cause.downcast_ref::<dockcal::compensate::CompensateError>() {
            return match c {
                dockcal::compensate::CompensateError::Solver { .. }
                | dockcal::compensate::CompensateError::SolverSetup { .. }
                | dockcal::compensate::CompensateError::MadeWorse { .. } => 1,
                _ => EXIT_BAD_INPUT,
            };
        }
        if let Some(c) = capture_error(cause) {
            return match c {
                dockcal::dynamics::CaptureError::Integration { .. } => 1,
                dockcal::dynamics::CaptureError::Incomplete { .. } => 4,
                _ => EXIT_BAD_INPUT,
            };
        }
        if let Some(c) = cause.downcast_ref::<dockcal::simulate::SimulateError>() {
            match c {
                // The joint-error model's own error decides.
                dockcal::simulate::SimulateError::JointErrors(_) => {}
                _ => return EXIT_BAD_INPUT,
            }
        }
        if let Some(c) = cause.downcast_ref::<dockcal::plan::PlanError>() {
            use dockcal::plan::PlanError;
            return match c {
                PlanError::Solver { .. }
                | PlanError::SolverSetup(_)
                | PlanError::NotConverged { .. } => 1,
                _ => EXIT_BAD_INPUT,
            };
        }
        if let Some(o) = cause.downcast_ref::<dockcal::io::output::OutputError>() {
            return if o.is_bad_input() { EXIT_BAD_INPUT } else { 1 };
        }
        if cause.downcast_ref::<dockcal::io::IoError>().is_some()
            || cause
                .downcast_ref::<dockcal::settings::SettingError>()
                .is_some()
            || cause.downcast_ref::<Usage>().is_some()
            || matches!(
                cause.downcast_ref::<dockcal::pipeline::PipelineError>(),
                Some(dockcal::pipeline::PipelineError::TermCovariance { .. })
            )
            || cause
                .downcast_ref::<dockcal::model::DomainError>()
                .is_some()
            || cause
                .downcast_ref::<dockcal::analysis::AnalysisError>()
                .is_some()
        {
            return EXIT_BAD_INPUT;
        }
    }
    1
}

fn main() -> ExitCode {
    // Die quietly on a closed pipe (`dockcal ... | head`), as command-line tools do,
    // instead of panicking in print!.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of SIGPIPE before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    #[cfg(unix)]
    watch_signals();
    let cli = Cli::parse();
    QUIET.store(cli.quiet, std::sync::atomic::Ordering::Relaxed);
    console::init(cli.json);
    let name = cli.command.name();
    let result = match cli.command {
        Command::Errors(a) => errors::run(a).map(|()| 0),
        Command::Simulate(a) => simulate::run(a).map(|()| 0),
        Command::Calibrate(a) => calibrate::run(a),
        Command::Compensate(a) => compensate::run(a).map(|()| 0),
        Command::Verify(a) => compensate::run_verify(a).map(|()| 0),
        Command::CheckTable(a) => compensate::run_check(a).map(|()| 0),
        Command::Run(a) => run::run(a),
        Command::Dynamics(a) => dynamics::run(a),
        Command::Report(a) => report::run(a).map(|()| 0),
        Command::Plan(a) => plan::run(a),
        Command::History(a) => history::run(a).map(|()| 0),
        Command::Import(a) => import::run(a).map(|()| 0),
        Command::Completions { shell } => completions(shell),
        Command::Man => man(),
    };
    match result {
        Ok(code) => {
            console::finish(name, code);
            ExitCode::from(code)
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(exit_code(&e))
        }
    }
}
