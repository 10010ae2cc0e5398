//! `dockcal`: the command-line face of the dockcal library.
//!
//! This binary only parses arguments, calls the library and prints.

mod errors;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// Calibrate and compensate the attitude errors of a small-satellite docking test rig.
#[derive(Parser)]
#[command(name = "dockcal", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The paper's worst-case attitude error analysis (Section 4, Table 3, Fig. 7).
    Errors(errors::Args),
}

/// Exit code for bad input (the file, line and key are in the message).
pub const EXIT_BAD_INPUT: u8 = 2;

fn exit_code(e: &anyhow::Error) -> u8 {
    for cause in e.chain() {
        if cause.downcast_ref::<dockcal::io::IoError>().is_some()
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
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Errors(a) => errors::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(exit_code(&e))
        }
    }
}
