//! `dockcal import`: other tools' measurement files converted into dockcal's logs.

use anyhow::{Context, Result};
use dockcal::chain::tpoint::TpointTerm;
use dockcal::chain::Chain;
use dockcal::io::chain::{chain_problem_text, pointing_log_text};
use dockcal::io::tpoint::{read_tpoint, PierSide};
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    format: Format,
}

#[derive(clap::Subcommand)]
enum Format {
    /// A TPOINT observation file (.dat) of a German equatorial mount: a pointing-direction
    /// log (commanded = the encoders' HA and continuous mechanical Dec; measured = the true
    /// place) and optionally the mount's problem file.
    Tpoint(TpointArgs),
}

#[derive(clap::Args)]
struct TpointArgs {
    /// The TPOINT file (`:EQUAT`; `:ALTAZ` is refused, its layout unverified).
    file: PathBuf,
    /// The pointing log to write (ha_cmd_deg,dec_cmd_deg,ha_deg,dec_deg,source_line).
    #[arg(long)]
    out: PathBuf,
    /// Also write the mount's problem file ([[rig.joints]], [rig.base], [rig.tool], terms).
    #[arg(long, value_name = "P.toml")]
    problem_out: Option<PathBuf>,
}

pub fn run(a: Args) -> Result<()> {
    match a.format {
        Format::Tpoint(t) => tpoint(t),
    }
}

fn tpoint(a: TpointArgs) -> Result<()> {
    let mut targets: Vec<&Path> = vec![&a.out];
    targets.extend(a.problem_out.as_deref());
    let mut set = crate::outputs(&[&a.file], &targets)?;
    let f = read_tpoint(&a.file).map_err(crate::usage)?;
    let rows = f.pointing_rows(&a.file).map_err(crate::usage)?;
    let chain = Chain::german_equatorial();
    let west = f
        .observations
        .iter()
        .filter(|o| o.pier_side() == Some(PierSide::West))
        .count();
    let mut command = format!(
        "import tpoint {} --out {}",
        a.file.display(),
        a.out.display()
    );
    if let Some(p) = &a.problem_out {
        command.push_str(&format!(" --problem-out {}", p.display()));
    }
    let mut comments = vec![
        format!("made by: dockcal {command}"),
        format!(
            "source: {} ({} observations, {} east / {west} through the pole; latitude {:+.6} deg; date {}-{:02}-{:02})",
            a.file.display(),
            rows.len(),
            rows.len() - west,
            f.site.latitude.to_degrees(),
            f.site.date.0,
            f.site.date.1,
            f.site.date.2
        ),
        "commanded: the encoders' joint angles (ha = sidereal time - telescope RA; dec = telescope Dec as written, beyond 90 through the pole); measured: the catalogue place (ha = sidereal time - catalogue RA, dec)".into(),
    ];
    comments.extend(f.header.iter().map(|h| format!("caption: {h}")));
    let log = pointing_log_text(&chain, &rows, &comments, true)?;
    set.stage(&a.out, log.into_bytes())?;
    if let Some(p) = &a.problem_out {
        let terms: Vec<&str> = TpointTerm::NAMES.to_vec();
        let notes = [
            "A German equatorial mount (docs/MODEL.md §13), written by:".to_string(),
            format!("  dockcal {command}"),
            format!(
                "Site latitude {:+.6} deg (from the TPOINT file).",
                f.site.latitude.to_degrees()
            ),
        ];
        let text = chain_problem_text("german-equatorial", &chain, &terms, &notes);
        set.stage(p, text.into_bytes())?;
    }
    let written = set.commit().context("writing the imported log")?;
    for w in written {
        crate::console::wrote(w.display());
        crate::outln!("wrote {}", w.display());
    }
    Ok(())
}
