//! `dockcal run`: calibrate, compensate and verify in one go.

use crate::calibrate::{fit, write_residual_plot, FitArgs, FitContext, EXIT_UNDETERMINED};
use crate::compensate::{make_table, print_verification, write_heatmaps, SettingsArgs};
use anyhow::Result;
use dockcal::io::{write_atomic, Problem};
use dockcal::model::Axis;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// The rig log (CSV).
    #[arg(default_value = "data/sample-rig-log.csv")]
    log: PathBuf,
    /// Problem file.
    #[arg(long, default_value = "problems/paper-rig.toml")]
    problem: PathBuf,
    /// Output folder.
    #[arg(long, default_value = "out")]
    out: PathBuf,
    #[command(flatten)]
    fit: FitArgs,
    #[command(flatten)]
    comp: SettingsArgs,
}

pub fn run(a: Args) -> Result<u8> {
    let problem = Problem::load(&a.problem)?;
    println!("== calibrate {}", a.log.display());
    let ctx = FitContext {
        default_loss: dockcal::calibrate::Loss::Huber,
        instrument_noise: problem.instrument_noise,
        keep_residuals: true,
    };
    let rep = fit(&a.log, &a.fit, &ctx)?;
    if a.fit.loss.is_none() {
        println!("loss: huber, the default of `run` (robust to outliers; --loss squared for plain least squares)");
    }
    print!("{rep}");
    if !rep.is_determined() {
        eprintln!(
            "error: {}: the log cannot determine the parameters; nothing written",
            a.log.display()
        );
        return Ok(EXIT_UNDETERMINED);
    }
    let cal = a.out.join("calibration.json");
    write_atomic(&cal, rep.to_json().as_bytes())?;
    let residual_svg = a.out.join("residuals.svg");
    write_residual_plot(&rep, &residual_svg)?;
    println!("\n== compensate");
    let table = a.out.join("compensation.csv");
    let v = make_table(&cal, &rep, &problem, &a.comp, &table)?;
    println!("\n== verify");
    print_verification(&v);
    let svg = a.out.join("verify_heatmaps.svg");
    write_heatmaps(&v, &svg)?;
    println!("\nworst-case attitude error over the envelope (arcsec), before -> after:");
    for ax in Axis::ALL {
        let k = ax.index();
        println!(
            "  {:<5} {:>10.4} -> {:>10.6}",
            ax.name(),
            v.before.worst_arcsec[k],
            v.after.worst_arcsec[k]
        );
    }
    println!(
        "wrote {}, {}, {}, {}, {}",
        cal.display(),
        residual_svg.display(),
        table.display(),
        table.with_extension("json").display(),
        svg.display()
    );
    Ok(0)
}
