//! `dockcal run`: calibrate, compensate and verify in one go.

use crate::calibrate::{fit, FitArgs, EXIT_UNDETERMINED};
use crate::compensate::{headline, make_table, print_verification, write_heatmaps, SettingsArgs};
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
    let rep = fit(&a.log, &a.fit)?;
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
    println!("\n== compensate");
    let table = a.out.join("compensation.csv");
    let v = make_table(&cal, &rep, &problem, &a.comp, &table)?;
    println!("\n== verify");
    print_verification(&v, false);
    let svg = a.out.join("verify_heatmaps.svg");
    write_heatmaps(&v, &svg)?;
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
        "wrote {}, {}, {}, {}",
        cal.display(),
        table.display(),
        table.with_extension("json").display(),
        svg.display()
    );
    Ok(0)
}
