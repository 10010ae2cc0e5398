//! `dockcal report DIR`: the HTML report of an output folder (and the one `run` writes).
//!
//! The report reads only the folder's own regular files (a symbolic link is never
//! followed: a linked figure is skipped with a note, a linked JSON refused), checks
//! every companion it shows (the table and its φ table included) and writes over no
//! file but an earlier report.

use anyhow::Result;
use dockcal::io::output::OutputSet;
use dockcal::io::provenance::RunInput;
use dockcal::io::results::{CalibrationFile, VerifyFile};
use dockcal::io::table::{check_against_sidecar, sidecar_from_text};
use dockcal::io::Problem;
use dockcal::report::{
    render, AsFound, CertificateInputs, ReportFiles, RunRecord, GENERATOR, MAX_FIGURE_BYTES,
};
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct Args {
    /// The output folder (of `dockcal run`, or of `compensate` and `verify`).
    dir: PathBuf,
    /// The report to write (default: DIR/report.html); an existing file is replaced only
    /// if it is a dockcal report.
    #[arg(long, short)]
    out: Option<PathBuf>,
    /// The table in DIR whose sidecar the report shows (its name; default compensation.csv).
    #[arg(long)]
    table: Option<String>,
    /// The record database the certificate's identities, operator and as found are read
    /// from (an older schema is migrated as any open does). Default: $DOCKCAL_DB, else dockcal.db beside DIR.
    #[arg(long, value_name = "PATH")]
    db: Option<PathBuf>,
}

/// The table a report shows by default.
const DEFAULT_TABLE: &str = "compensation.csv";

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

/// What fetching one of the report's files found.
pub enum Fetched {
    /// Its bytes.
    Bytes(Vec<u8>),
    /// It is not there.
    Absent,
    /// It is there but not read (a figure that is a symbolic link, or too large): why.
    Skipped(String),
}

/// Fetches a file of the folder from disk: a regular file only, never through a link.
fn fetch(p: &Path) -> Result<Fetched> {
    let meta = match std::fs::symlink_metadata(p) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Fetched::Absent),
        Err(e) => return Err(crate::usage(format!("{}: {e}", p.display()))),
        Ok(m) => m,
    };
    let figure = p.extension().is_some_and(|e| e == "svg");
    if meta.file_type().is_symlink() {
        if figure {
            return Ok(Fetched::Skipped(format!(
                "{} is a symbolic link: not followed, not inlined",
                p.display()
            )));
        }
        return Err(crate::usage(format!(
            "{}: a symbolic link (the report reads only the folder's own files, never through a link)",
            p.display()
        )));
    }
    if !meta.is_file() {
        return Err(crate::usage(format!(
            "{}: not a regular file (expected a file dockcal writes)",
            p.display()
        )));
    }
    if figure && meta.len() > MAX_FIGURE_BYTES as u64 {
        return Ok(Fetched::Skipped(format!(
            "{} ({:.1} MB) is too large to inline here; open it beside this report",
            p.display(),
            meta.len() as f64 / 1e6
        )));
    }
    Ok(Fetched::Bytes(dockcal::io::read_bytes(p)?))
}

/// Gathers the report's files, each from `get`, read back into its type through `io`; a
/// file that is there but does not parse is an error naming it.
fn gather(
    dir: &Path,
    table: &str,
    run: Option<&RunRecord>,
    get: impl Fn(&Path) -> Result<Fetched>,
) -> Result<ReportFiles> {
    let mut f = ReportFiles {
        folder: dir.display().to_string(),
        run: run.cloned(),
        table: dir.join(table).display().to_string(),
        ..Default::default()
    };
    for (what, name) in names(table) {
        let p = dir.join(&name);
        let bytes = match get(&p)? {
            Fetched::Bytes(b) => b,
            Fetched::Absent => continue,
            Fetched::Skipped(why) => {
                f.notes.push(why);
                continue;
            }
        };
        let text = dockcal::io::utf8_text(&p, bytes)?;
        match what {
            "run" if f.run.is_none() => f.run = Some(run_record(&p, &text)?),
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

fn run_record(p: &Path, text: &str) -> Result<RunRecord> {
    serde_json::from_str(text).map_err(|e| {
        dockcal::io::IoError::Syntax {
            path: p.to_path_buf(),
            line: e.line(),
            column: e.column(),
            message: format!("not a dockcal run record: {e}"),
        }
        .into()
    })
}

/// Stages `DIR/report.html` in a run's set, made from the files staged there (with
/// `residuals`, a lighter residual plot, in place of `residuals.svg`).
pub fn stage_report(
    set: &mut OutputSet,
    dir: &Path,
    path: &Path,
    run: &RunRecord,
    residuals: Option<String>,
    certificate: Option<CertificateInputs>,
) -> Result<()> {
    let mut f = gather(dir, DEFAULT_TABLE, Some(run), |p| {
        Ok(set
            .staged(p)
            .map_or(Fetched::Absent, |b| Fetched::Bytes(b.to_vec())))
    })?;
    if residuals.is_some() {
        f.residuals_svg = residuals;
    }
    f.certificate = certificate;
    set.stage(path, render(&f).into_bytes())?;
    Ok(())
}

/// Checks the table the report shows: when its sidecar is there, the table must be too,
/// read as a table (its φ table with it) and match the sidecar; a `--table` named
/// explicitly must be there.
fn check_table(dir: &Path, table: &str, explicit: bool) -> Result<()> {
    let path = dir.join(table);
    let side = path.with_extension("json");
    let side_there = std::fs::symlink_metadata(&side).is_ok();
    match fetch(&path)? {
        Fetched::Absent if explicit || side_there => Err(crate::usage(format!(
            "{}: no such table in {} (expected the compensation table{})",
            path.display(),
            dir.display(),
            if side_there {
                format!(" that {} describes", side.display())
            } else {
                String::new()
            }
        ))),
        Fetched::Absent | Fetched::Skipped(_) => Ok(()),
        Fetched::Bytes(_) => {
            let t = dockcal::io::table::read_csv(&path)?;
            if side_there {
                let text = dockcal::io::read_text(&side)?;
                check_against_sidecar(&path, &t, &side, &text)?;
            }
            Ok(())
        }
    }
}

/// Refuses an `--out` that would replace a file other than an earlier report: the
/// folder's inputs, the run's table, a user's file.
fn check_out(out: &Path) -> Result<()> {
    let Ok(meta) = std::fs::symlink_metadata(out) else {
        return Ok(());
    };
    let head = if meta.is_file() {
        use std::io::Read;
        let mut b = Vec::new();
        std::fs::File::open(out)
            .and_then(|f| f.take(4096).read_to_end(&mut b))
            .map_err(|e| crate::usage(format!("{}: {e}", out.display())))?;
        String::from_utf8_lossy(&b).into_owned()
    } else {
        String::new()
    };
    let ours = head.starts_with("<!DOCTYPE html>")
        && (head.contains(&format!(
            "<meta name=\"generator\" content=\"{GENERATOR}\">"
        )) || head.contains("<title>dockcal report"));
    if meta.file_type().is_symlink() || !ours {
        return Err(crate::usage(format!(
            "{}: exists and is not a dockcal report: `report` writes over no other file (not the tables, results or inputs of a run); choose another --out",
            out.display()
        )));
    }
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
    let table = a.table.clone().unwrap_or_else(|| DEFAULT_TABLE.into());
    let out = a.out.clone().unwrap_or_else(|| a.dir.join("report.html"));
    let mut inputs: Vec<PathBuf> = names(&table).iter().map(|(_, n)| a.dir.join(n)).collect();
    let table_path = a.dir.join(&table);
    inputs.extend([
        dockcal::io::table::phi_path(&table_path),
        table_path.with_extension("h"),
        table_path,
    ]);
    let refs: Vec<&Path> = inputs.iter().map(PathBuf::as_path).collect();
    check_out(&out)?;
    let mut set = crate::outputs(&refs, &[&out])?;
    let f = gather(&a.dir, &table, None, fetch)?;
    if f.calibration.is_none() && f.sidecar.is_none() && f.verify.is_none() {
        return Err(crate::usage(format!(
            "{}: holds none of calibration.json, {}, verify.json: not an output folder of dockcal",
            a.dir.display(),
            Path::new(&table).with_extension("json").display()
        )));
    }
    check_table(&a.dir, &table, a.table.is_some())?;
    let mut f = f;
    let db =
        a.db.clone()
            .or_else(|| std::env::var_os(dockcal::record::DB_ENV).map(PathBuf::from))
            .unwrap_or_else(|| beside(&a.dir).join("dockcal.db"));
    f.certificate = Some(folder_certificate(&f, &db));
    for n in &f.notes {
        eprintln!("note: {n}");
    }
    let html = render(&f);
    set.stage(&out, html.into_bytes())?;
    set.commit()?;
    crate::console::wrote(out.display());
    crate::outln!("wrote {}", out.display());
    Ok(())
}

/// The folder beside which `run --out DIR` records: DIR's parent (`.` for a bare name).
fn beside(dir: &Path) -> PathBuf {
    match dir.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// The certificate's inputs of a run: identities, tolerance and the instrument's noise
/// from the problem file, the operator and the measurement's date and conditions from
/// the command line (else the log's `# date:` and `# conditions:` lines), as found.
pub fn certificate_inputs(
    problem: &Problem,
    rec: &crate::history::RecordArgs,
    log: &Path,
    as_found: Option<AsFound>,
    source: &str,
) -> CertificateInputs {
    let (date, cond) = dockcal::record::content::log_file_notes(log);
    let i = &problem.identity;
    CertificateInputs {
        rig_id: Some(i.rig_id.clone()),
        instrument_id: i.instrument_id.clone(),
        instrument_serial: i.instrument_serial.clone(),
        instrument_certificate: i.instrument_certificate.clone(),
        operator: rec.operator.clone(),
        measured: rec.measured.clone().or(date),
        conditions: rec.conditions.clone().or(cond),
        tolerance_arcsec: Some(problem.rig.tolerance_arcsec()),
        instrument_noise_arcsec: problem
            .instrument_noise
            .map(|n| n.map(dockcal::model::rad_to_arcsec)),
        as_found,
        as_left_measured: None,
        source: source.into(),
    }
}

/// The problem file a folder's records name, read again only when its SHA-256 is still
/// the recorded one (a built-in problem always is).
fn recorded_problem(f: &ReportFiles) -> Option<(Problem, String)> {
    let from = |p: Option<&dockcal::io::provenance::Provenance>| p.and_then(|p| p.problem.clone());
    let input: RunInput = f
        .run
        .as_ref()
        .map(|r| r.problem.clone())
        .or_else(|| from(f.calibration.as_ref().and_then(|c| c.provenance.as_ref())))
        .or_else(|| from(f.verify.as_ref().and_then(|v| v.provenance.as_ref())))?;
    let path = PathBuf::from(&input.path);
    let builtin = dockcal::io::builtin::lookup(&path).is_some();
    if !builtin && RunInput::of_file(&path).sha256 != input.sha256 {
        crate::console::note(format_args!(
            "the certificate does not read the problem file {}: it is missing or no longer the one recorded (SHA-256)",
            input.path
        ));
        return None;
    }
    Problem::load(&path).ok().map(|p| (p, input.path))
}

/// The certificate's inputs of a folder (`dockcal report`): the recorded problem file,
/// the recorded log's comment lines, and the run's record in `db` when there is one
/// (a database that is not dockcal's is skipped with a note, unchanged).
fn folder_certificate(f: &ReportFiles, db: &Path) -> CertificateInputs {
    let log = f.run.as_ref().map(|r| PathBuf::from(&r.log.path));
    let mut c = match recorded_problem(f) {
        Some((p, path)) => certificate_inputs(
            &p,
            &crate::history::RecordArgs::default(),
            log.as_deref().unwrap_or(Path::new("")),
            None,
            &format!("the problem file {path}"),
        ),
        None => CertificateInputs {
            source: "no problem file could be read again: identities and tolerance not stated"
                .into(),
            ..Default::default()
        },
    };
    let Some(run_id) = f.run.as_ref().map(|r| r.run_id.clone()) else {
        return c;
    };
    if !db.is_file() {
        return c;
    }
    let rec = dockcal::record::Store::open(db).and_then(|s| s.get(&run_id));
    match rec {
        Ok(r) => {
            let i = r.identity;
            c.rig_id = Some(i.rig_id);
            c.instrument_id = i.instrument_id.or(c.instrument_id);
            c.instrument_serial = i.instrument_serial.or(c.instrument_serial);
            c.instrument_certificate = i.instrument_certificate.or(c.instrument_certificate);
            c.operator = i.operator;
            c.measured = r.measured.or(c.measured);
            c.conditions = r.conditions.or(c.conditions);
            c.as_found = r.as_found.and_then(|v| serde_json::from_value(v).ok());
            c.as_left_measured = attached_as_left(db, &c, &run_id);
            c.source = format!("{} and the record {}", c.source, db.display());
        }
        Err(e) => crate::console::note(format_args!(
            "the certificate reads no record of run {run_id}: {e}"
        )),
    }
    c
}

/// The latest `verify --log … --record` attached to `run_id` (its `as_found` column names
/// the run it verifies), as the certificate's as-left measured.
fn attached_as_left(
    db: &Path,
    c: &CertificateInputs,
    run_id: &str,
) -> Option<dockcal::report::AsLeftMeasured> {
    let store = dockcal::record::Store::open(db).ok()?;
    let all = store.all(c.rig_id.as_deref()).ok()?;
    all.into_iter()
        .rev()
        .filter(|r| r.kind == "verify")
        .find_map(|r| {
            let v = r.as_found?;
            (v.get("verifies_run")?.as_str()? == run_id).then_some(())?;
            Some(dockcal::report::AsLeftMeasured {
                verify_run: r.run_id,
                stats: serde_json::from_value(v.get("as_left_measured")?.clone()).ok()?,
                rows: v.get("measured_rows")?.as_u64()? as usize,
            })
        })
}
