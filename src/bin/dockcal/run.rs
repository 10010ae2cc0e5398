//! `dockcal run`: calibrate, compensate and verify in one go.

use crate::calibrate::{fit, residual_plot, FitArgs, FitContext, EXIT_UNDETERMINED};
use crate::compensate::{
    command_line, headline, make_table, print_verification, settings, table_files, write_heatmaps,
    SettingsArgs,
};
use anyhow::Result;
use dockcal::io::Problem;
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
    let cal = a.out.join("calibration.json");
    let table = a.out.join("compensation.csv");
    let svg = a.out.join("verify_heatmaps.svg");
    let residual_svg = a.out.join("residuals.svg");
    let command = command_line();
    let files = table_files(&table, &cal, &command, &a.comp);
    let mut set = crate::outputs(&[&a.log, &a.problem], &[&cal])?;
    files.declare(&mut set)?;
    set.declare(&svg)?;
    set.declare(&residual_svg)?;
    crate::print_notes(&set);
    let problem = Problem::load(&a.problem)?;
    crate::more_inputs(&mut set, crate::problem_inputs(&problem))?;
    // Every setting is checked before the fit, so that bad input fails at once.
    settings(&problem, &a.comp)?;
    let ctx = FitContext {
        default_loss: dockcal::calibrate::Loss::Huber,
        instrument_noise: problem.instrument_noise,
        keep_residuals: true,
        default_terms: dockcal::terms::TermChoice::Auto,
    };
    a.fit
        .settings(&ctx)
        .map_err(|e| crate::usage(format!("{e:#}")))?;
    println!("== calibrate {}", a.log.display());
    let mut rep = fit(&a.log, &a.fit, &ctx)?;
    if let Some(t) = rep.terms.as_mut() {
        t.reference = Some(problem.reference);
    }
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
    set.stage(&cal, rep.to_json().into_bytes())?;
    set.stage(&residual_svg, residual_plot(&rep)?.into_bytes())?;
    println!("\n== compensate");
    let v = make_table(&cal, &rep, &problem, &a.comp, &table, &mut set)?;
    println!("\n== verify");
    print_verification(&v, false);
    write_heatmaps(&mut set, &v, &svg)?;
    set.commit()?;
    println!();
    for l in headline(&v) {
        println!("{l}");
    }
    println!("model-only worst-case attitude error over the envelope (how well the table matches the fitted model; arcsec), before -> after:");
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
