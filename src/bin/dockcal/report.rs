//! `dockcal report DIR`: the HTML report of an output folder (and the one `run` writes).

use anyhow::Result;
use dockcal::io::output::OutputSet;
use dockcal::io::results::{CalibrationFile, VerifyFile};
use dockcal::io::table::sidecar_from_text;
use dockcal::report::{render, ReportFiles, RunRecord};
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct Args {
    /// The output folder (of `dockcal run`, or of `compensate` and `verify`).
    dir: PathBuf,
    /// The report to write (default: DIR/report.html).
    #[arg(long, short)]
    out: Option<PathBuf>,
    /// The table in DIR whose sidecar the report shows (its name).
    #[arg(long, default_value = "compensation.csv")]
    table: String,
}

/// The files of `dir` a report reads: `(name, file)`.
fn names(table: &str) -> [(&'static str, String); 6] {
    [
        ("run", "run.json".into()),
        ("calibration", "calibration.json".into()),
        (
            "sidecar",
            Path::new(table)
                .with_extension("json")
                .display()
                .to_string(),
        ),
        ("verify", "verify.json".into()),
        ("residuals", "residuals.svg".into()),
        ("heatmaps", "verify_heatmaps.svg".into()),
    ]
}

/// Gathers the report's files, each from `get` (`None`: absent), read back into its
/// type through `io`; a file that is there but does not parse is an error naming it.
fn gather(
    dir: &Path,
    table: &str,
    run: Option<&RunRecord>,
    get: impl Fn(&Path) -> Option<Vec<u8>>,
) -> Result<ReportFiles> {
    let mut f = ReportFiles {
        folder: dir.display().to_string(),
        run: run.cloned(),
        table: dir.join(table).display().to_string(),
        ..Default::default()
    };
    for (what, name) in names(table) {
        let p = dir.join(&name);
        let Some(bytes) = get(&p) else { continue };
        let text = dockcal::io::utf8_text(&p, bytes)?;
        match what {
            "run" if f.run.is_none() => {
                f.run =
                    Some(
                        serde_json::from_str(&text).map_err(|e| dockcal::io::IoError::Syntax {
                            path: p.clone(),
                            line: e.line(),
                            column: e.column(),
                            message: format!("not a dockcal run record: {e}"),
                        })?,
                    )
            }
            "calibration" => f.calibration = Some(CalibrationFile::from_text(&p, &text)?),
            "sidecar" => f.sidecar = Some(sidecar_from_text(&p, &text)?),
            "verify" => f.verify = Some(VerifyFile::from_text(&p, &text)?),
            "residuals" => f.residuals_svg = Some(text),
            "heatmaps" => f.heatmaps_svg = Some(text),
            _ => {}
        }
    }
    Ok(f)
}

/// Stages `DIR/report.html` in a run's set, made from the files staged there (with
/// `residuals`, a lighter residual plot, in place of `residuals.svg`).
pub fn stage_report(
    set: &mut OutputSet,
    dir: &Path,
    path: &Path,
    run: &RunRecord,
    residuals: Option<String>,
) -> Result<()> {
    let mut f = gather(dir, "compensation.csv", Some(run), |p| {
        set.staged(p).map(<[u8]>::to_vec)
    })?;
    if residuals.is_some() {
        f.residuals_svg = residuals;
    }
    set.stage(path, render(&f).into_bytes())?;
    Ok(())
}

pub fn run(a: Args) -> Result<()> {
    anyhow::ensure!(
        a.dir.is_dir(),
        crate::Usage(format!(
            "{}: not a folder (expected an output folder of dockcal)",
            a.dir.display()
        ))
    );
    let out = a.out.clone().unwrap_or_else(|| a.dir.join("report.html"));
    let inputs: Vec<PathBuf> = names(&a.table).iter().map(|(_, n)| a.dir.join(n)).collect();
    let refs: Vec<&Path> = inputs.iter().map(PathBuf::as_path).collect();
    let mut set = crate::outputs(&refs, &[&out])?;
    let f = gather(&a.dir, &a.table, None, |p| std::fs::read(p).ok())?;
    if f.calibration.is_none() && f.sidecar.is_none() && f.verify.is_none() {
        return Err(crate::usage(format!(
            "{}: holds none of calibration.json, {}, verify.json: not an output folder of dockcal",
            a.dir.display(),
            Path::new(&a.table).with_extension("json").display()
        )));
    }
    let html = render(&f);
    set.stage(&out, html.into_bytes())?;
    set.commit()?;
    crate::console::wrote(out.display());
    crate::outln!("wrote {}", out.display());
    Ok(())
}
