//! `dockcal history`: the rig's record (list, show, compare, trend, deploy, export),
//! and the recording that `run` (by default) and `calibrate --record` do after their
//! outputs are committed.

use anyhow::{Context, Result};
use dockcal::drift::{compare, Drift};
use dockcal::io::output::OutputSet;
use dockcal::io::provenance::{RunInput, GIT_COMMIT, VERSION};
use dockcal::record::{is_server_url, redacted, Identity, Record, RecordError, Store, DB_ENV};
use std::path::{Path, PathBuf};

/// The recording options of `run` and `calibrate`.
#[derive(clap::Args, Clone, Default)]
pub struct RecordArgs {
    /// The record database: an SQLite file, or postgres://user@host/db (a dockcal built
    /// with the `postgres` feature). Default: $DOCKCAL_DB, else dockcal.db beside the outputs.
    #[arg(long, value_name = "PATH|URL")]
    pub db: Option<PathBuf>,
    /// The operator's name, for the record.
    #[arg(long)]
    pub operator: Option<String>,
    /// When the log was measured, for the record (default: the log's `# date:` line).
    #[arg(long)]
    pub measured: Option<String>,
    /// The measurement's conditions, for the record (default: the log's `# conditions:` lines).
    #[arg(long)]
    pub conditions: Option<String>,
}

impl RecordArgs {
    /// The database: `--db`, else `DOCKCAL_DB`, else `dockcal.db` in `dir`.
    pub fn db_path(&self, dir: &Path) -> PathBuf {
        self.db
            .clone()
            .or_else(|| std::env::var_os(DB_ENV).map(PathBuf::from))
            .unwrap_or_else(|| dir.join("dockcal.db"))
    }
}

/// The error of the record as the binary reports it (bad input: exit 2).
fn record_error(e: RecordError) -> anyhow::Error {
    if e.is_bad_input() {
        crate::usage(e)
    } else {
        e.into()
    }
}

/// Checks, before any work, that the database at `db` can take a record: a database
/// there must be dockcal's (a foreign or corrupt file is exit 2, untouched), and it must
/// not be one of the run's files. Nothing is created yet.
pub fn check_db(db: &Path, set: &OutputSet) -> Result<()> {
    if is_server_url(db) {
        // A server: reachable, and its database dockcal's (made or migrated now).
        Store::open(db).map_err(record_error)?;
        return Ok(());
    }
    if set.is_declared(db) {
        return Err(crate::usage(format!(
            "--db {}: the record database cannot be one of the files this command writes",
            db.display()
        )));
    }
    if std::fs::symlink_metadata(db).is_ok() {
        Store::open(db).map_err(record_error)?;
        return Ok(());
    }
    let folder = match db.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if !folder.is_dir() {
        return Err(crate::usage(format!(
            "--db {}: the folder {} does not exist; create it or give another --db",
            db.display(),
            folder.display()
        )));
    }
    Ok(())
}

/// The SHA-256 of each staged file, to be kept for those the commit writes.
pub fn staged_hashes(set: &OutputSet, paths: &[PathBuf]) -> Vec<RunInput> {
    paths
        .iter()
        .filter_map(|p| set.staged(p).map(|b| RunInput::of_bytes(p, b)))
        .collect()
}

/// What a command gives its record beyond the calibration.
pub struct Recording<'a> {
    pub kind: &'static str,
    pub run_id: String,
    pub command: String,
    pub identity: Identity,
    pub args: &'a RecordArgs,
    pub log: Option<RunInput>,
    pub problem: Option<RunInput>,
    pub log_path: &'a Path,
}

impl<'a> Recording<'a> {
    /// A step's recording from the provenance its file carries: its run id, command
    /// line, log and problem file as it recorded them.
    pub fn of_provenance(
        kind: &'static str,
        prov: Option<&dockcal::io::provenance::Provenance>,
        problem: &dockcal::io::Problem,
        args: &'a RecordArgs,
        log_path: &'a Path,
    ) -> Self {
        Recording {
            kind,
            run_id: prov.map_or(String::new(), |p| p.run_id.clone()),
            command: prov.map_or(String::new(), |p| p.command.clone()),
            identity: crate::run::identity(problem),
            args,
            log: prov.and_then(|p| p.log.clone()),
            problem: prov.and_then(|p| p.problem.clone()),
            log_path,
        }
    }
}

/// Records a committed calibration (and its table and verification) in `db`; compares
/// it with the rig's last record and says whether it drifted. `files`: the hashes of
/// the staged files, kept only for those in `written`.
pub fn record(
    db: &Path,
    r: Recording<'_>,
    rep: &dockcal::calibrate::CalibrationReport,
    verification: Option<serde_json::Value>,
    as_found: Option<serde_json::Value>,
    files: Vec<RunInput>,
    written: &[PathBuf],
) -> Result<()> {
    let (date, cond) = dockcal::record::content::log_file_notes(r.log_path);
    let mut files: Vec<RunInput> = files
        .into_iter()
        .filter(|f| written.iter().any(|w| w.display().to_string() == f.path))
        .collect();
    // A file streamed at the commit has no staged bytes: hash it as committed.
    for w in written {
        if !files.iter().any(|f| f.path == w.display().to_string()) {
            files.push(RunInput::of_file(w));
        }
    }
    let mut rec = Record {
        run_id: r.run_id,
        kind: r.kind.to_string(),
        identity: Identity {
            operator: r.args.operator.clone(),
            ..r.identity
        },
        measured: r.args.measured.clone().or(date),
        conditions: r.args.conditions.clone().or(cond),
        recorded_utc: dockcal::io::output::utc_iso(std::time::SystemTime::now()),
        command: r.command,
        dockcal_version: VERSION.to_string(),
        git_commit: GIT_COMMIT.to_string(),
        log: r.log,
        problem: r.problem,
        model: Some(rep.model.to_string()),
        loss: Some(rep.loss.to_string()),
        terms: Some(
            rep.terms
                .as_ref()
                .map_or("paper".to_string(), |t| t.families.to_string()),
        ),
        estimates: Some(dockcal::record::content::estimates_of(rep)),
        files,
        verification,
        as_found,
        drift: None,
    };
    let shown = shown(db);
    let not_recorded = || format!("the outputs are written; the record in {shown} was not");
    let mut store = Store::open(db)
        .map_err(record_error)
        .with_context(not_recorded)?;
    let prev = store
        .last_of_rig(&rec.identity.rig_id, &rec.run_id)
        .map_err(record_error)
        .with_context(not_recorded)?;
    if let Some(p) = &prev {
        drift_against(&mut rec, p);
    }
    store
        .insert(&rec)
        .map_err(record_error)
        .with_context(not_recorded)?;
    crate::outln!(
        "recorded run {} of rig {} in {shown}",
        rec.run_id,
        rec.identity.rig_id
    );
    Ok(())
}

/// The drift test of `rec` against the rig's previous record, printed and kept.
fn drift_against(rec: &mut Record, prev: &Record) {
    let (Some(a), Some(b)) = (&prev.estimates, &rec.estimates) else {
        return;
    };
    if let Some(why) = dockcal::record::same_measurement(prev, rec) {
        crate::console::note(format_args!(
            "no drift test against the rig's last record: {why}, not an independent measurement"
        ));
        return;
    }
    match compare(a, b) {
        Ok(d) => {
            crate::outln!("\n== drift against the rig's last record ({})", prev.run_id);
            crate::outln!("{}", d.words(&since(prev)));
            if d.drifted {
                crate::console::warn(format_args!(
                    "rig {}: the calibration moved beyond its uncertainty since run {} (p = {:.2e})",
                    rec.identity.rig_id, prev.run_id, d.p_value
                ));
            }
            rec.drift = serde_json::to_value(serde_json::json!({
                "against": prev.run_id,
                "test": d,
            }))
            .ok();
        }
        Err(e) => crate::console::note(format_args!(
            "no drift test against run {}: {e}",
            prev.run_id
        )),
    }
}

/// How a record is named in plain words: its measurement date, else its record date.
fn since(r: &Record) -> String {
    r.measured
        .clone()
        .unwrap_or_else(|| r.recorded_utc.chars().take(10).collect())
}

#[derive(clap::Args)]
pub struct Args {
    /// The record database (a file, or postgres://user@host/db). Default: $DOCKCAL_DB,
    /// else dockcal.db (where `dockcal run` records).
    #[arg(long, value_name = "PATH|URL", global = true)]
    db: Option<PathBuf>,
    #[command(subcommand)]
    command: HistoryCommand,
}

#[derive(clap::Subcommand)]
enum HistoryCommand {
    /// Every record, oldest first (`*` marks the table deployed now).
    List {
        /// Only this rig's.
        #[arg(long)]
        rig: Option<String>,
    },
    /// One record in full (a unique prefix of the run id is enough).
    Show { run: String },
    /// The drift test of B against A: per term the difference over its combined sigma, jointly chi-square.
    Compare { a: String, b: String },
    /// One term over a rig's records.
    Trend {
        /// The term (delta1, bias_theta, scale_psi, ...).
        #[arg(long)]
        term: String,
        /// The rig (needed when the database holds several).
        #[arg(long)]
        rig: Option<String>,
        /// Also draw it (SVG).
        #[arg(long, value_name = "FILE.svg")]
        plot: Option<PathBuf>,
    },
    /// Marks the table of RUN as the one now on the controller.
    Deploy {
        run: String,
        /// Who deployed it.
        #[arg(long)]
        operator: Option<String>,
    },
    /// Every record as CSV (one row per estimate) or JSON.
    Export {
        #[arg(long, value_enum)]
        format: ExportFormat,
        /// Only this rig's.
        #[arg(long)]
        rig: Option<String>,
        /// Write to a file instead of stdout.
        #[arg(long, short)]
        out: Option<PathBuf>,
    },
}

#[derive(clap::ValueEnum, Clone, Copy)]
enum ExportFormat {
    Csv,
    Json,
}

/// A database location as it may be shown (a URL without its password).
fn shown(db: &Path) -> String {
    redacted(&db.display().to_string())
}

/// An existing database (history never makes a file; a server's database gets the
/// schema when it has none).
fn open_existing(db: &Path) -> Result<Store> {
    dockcal::record::open_existing(db).map_err(record_error)
}

pub fn run(a: Args) -> Result<()> {
    let db =
        a.db.clone()
            .or_else(|| std::env::var_os(DB_ENV).map(PathBuf::from))
            .unwrap_or_else(|| PathBuf::from("dockcal.db"));
    match a.command {
        HistoryCommand::List { rig } => list(&open_existing(&db)?, rig.as_deref()),
        HistoryCommand::Show { run } => {
            let r = open_existing(&db)?.get(&run).map_err(record_error)?;
            crate::console::document(&r);
            show(&r);
            Ok(())
        }
        HistoryCommand::Compare { a, b } => compare_runs(&open_existing(&db)?, &a, &b),
        HistoryCommand::Trend { term, rig, plot } => trend(
            &db,
            &open_existing(&db)?,
            &term,
            rig.as_deref(),
            plot.as_deref(),
        ),
        HistoryCommand::Deploy { run, operator } => {
            let now = dockcal::io::output::utc_iso(std::time::SystemTime::now());
            let d = open_existing(&db)?
                .deploy(&run, operator.as_deref(), &now)
                .map_err(record_error)?;
            crate::console::document(&d);
            crate::outln!("run {} marked deployed at {}", d.run_id, d.deployed_utc);
            Ok(())
        }
        HistoryCommand::Export { format, rig, out } => export(
            &db,
            &open_existing(&db)?,
            format,
            rig.as_deref(),
            out.as_deref(),
        ),
    }
}

fn list(store: &Store, rig: Option<&str>) -> Result<()> {
    use std::fmt::Write;
    let rows = store.list(rig).map_err(record_error)?;
    crate::console::document(&rows);
    // One write for the whole listing (10,000 records: one line each).
    let mut text = format!(
        "  {:<26} {:<9} {:<20} {:<20} {:<12} operator\n",
        "run", "kind", "rig", "recorded_utc", "measured"
    );
    for s in &rows {
        let _ = writeln!(
            text,
            "{} {:<26} {:<9} {:<20} {:<20} {:<12} {}",
            if s.deployed { "*" } else { " " },
            s.run_id,
            s.kind,
            s.rig_id,
            s.recorded_utc,
            s.measured.as_deref().unwrap_or("-"),
            s.operator.as_deref().unwrap_or("-")
        );
    }
    let plural = if rows.len() == 1 { "" } else { "s" };
    let _ = writeln!(text, "{} record{plural}", rows.len());
    crate::out!("{text}");
    Ok(())
}

fn show(r: &Record) {
    let i = &r.identity;
    crate::outln!("run {} ({}), rig {}", r.run_id, r.kind, i.rig_id);
    let opt = |v: &Option<String>| v.clone().unwrap_or_else(|| "-".into());
    crate::outln!(
        "instrument {} serial {} certificate {}; operator {}",
        opt(&i.instrument_id),
        opt(&i.instrument_serial),
        opt(&i.instrument_certificate),
        opt(&i.operator)
    );
    crate::outln!(
        "measured {}; conditions {}; recorded {}",
        opt(&r.measured),
        opt(&r.conditions),
        r.recorded_utc
    );
    crate::outln!(
        "dockcal {} (git {}): {}",
        r.dockcal_version,
        r.git_commit,
        r.command
    );
    for (what, f) in [("log", &r.log), ("problem", &r.problem)] {
        if let Some(f) = f {
            crate::outln!(
                "{what} {} sha256 {}",
                f.path,
                f.sha256.as_deref().unwrap_or("-")
            );
        }
    }
    crate::outln!(
        "model {}, loss {}, terms {}",
        opt(&r.model),
        opt(&r.loss),
        opt(&r.terms)
    );
    if let Some(e) = &r.estimates {
        for t in &e.terms {
            let s = t.sigma.map_or("fixed".to_string(), |s| format!("± {s:.4}"));
            crate::outln!("  {:<12} {:>12.4} {s} {}", t.term, t.value, t.unit);
        }
    }
    for f in &r.files {
        crate::outln!(
            "file {} sha256 {}",
            f.path,
            f.sha256.as_deref().unwrap_or("-")
        );
    }
    if let Some(d) = r.drift.as_ref().and_then(|d| d.get("against")) {
        crate::outln!("drift tested against run {d}");
    }
}

fn compare_runs(store: &Store, a: &str, b: &str) -> Result<()> {
    let (ra, rb, d) = dockcal::record::compare_runs(store, a, b).map_err(record_error)?;
    if ra.identity.rig_id != rb.identity.rig_id {
        crate::console::warn(format_args!(
            "runs {} and {} are of different rigs ({} and {}): the test asks whether they are one rig",
            ra.run_id, rb.run_id, ra.identity.rig_id, rb.identity.rig_id
        ));
    }
    if let Some(why) = dockcal::record::same_measurement(&ra, &rb) {
        let words = format!("{why}: {}", dockcal::record::NO_DRIFT_TEST);
        crate::console::document(&serde_json::json!({
            "a": ra.run_id, "b": rb.run_id, "drift_test": null, "why": words,
        }));
        crate::outln!("{words}");
        return Ok(());
    }
    crate::console::document(&d);
    print_drift(&d, &ra, &rb);
    Ok(())
}

fn print_drift(d: &Drift, a: &Record, b: &Record) {
    crate::outln!(
        "run {} ({}) -> run {} ({})",
        a.run_id,
        since(a),
        b.run_id,
        since(b)
    );
    crate::outln!(
        "  {:<12} {:>12} {:>12} {:>12} {:>14} {:>8}",
        "term",
        "before",
        "after",
        "difference",
        "combined_sigma",
        "z"
    );
    for t in &d.terms {
        crate::outln!(
            "  {:<12} {:>12.4} {:>12.4} {:>12.4} {:>14.4} {:>8.2}  ({})",
            t.term,
            t.before,
            t.after,
            t.difference,
            t.combined_sigma,
            t.z,
            t.unit
        );
    }
    crate::outln!("{}", d.words(&since(a)));
}

fn trend(
    db: &Path,
    store: &Store,
    term: &str,
    rig: Option<&str>,
    plot: Option<&Path>,
) -> Result<()> {
    let records = store.all(rig).map_err(record_error)?;
    let mut rigs: Vec<&str> = records.iter().map(|r| r.identity.rig_id.as_str()).collect();
    rigs.sort();
    rigs.dedup();
    if rigs.len() > 1 {
        return Err(crate::usage(format!(
            "{}: records of {} rigs ({}); name one with --rig",
            shown(db),
            rigs.len(),
            rigs.join(", ")
        )));
    }
    let mut points = Vec::new();
    crate::outln!(
        "{term} over {} records of rig {}:",
        records.len(),
        rigs.first().unwrap_or(&"-")
    );
    for r in &records {
        let Some(t) = r
            .estimates
            .iter()
            .flat_map(|e| &e.terms)
            .find(|t| t.term == term)
        else {
            continue;
        };
        let s = t.sigma.map_or("fixed".into(), |s| format!("± {s:.4}"));
        crate::outln!(
            "  {:<26} {:<12} {:>12.4} {s} {}",
            r.run_id,
            since(r),
            t.value,
            t.unit
        );
        points.push((
            points.len() as f64,
            t.value,
            t.sigma.unwrap_or(0.0),
            t.unit.clone(),
        ));
    }
    if points.is_empty() {
        return Err(crate::usage(format!(
            "{}: no record holds the term `{term}`",
            shown(db)
        )));
    }
    crate::console::document(
        &serde_json::json!({"term": term, "values": points.iter().map(|p| serde_json::json!({"value": p.1, "sigma": p.2, "unit": p.3})).collect::<Vec<_>>()}),
    );
    let Some(plot) = plot else { return Ok(()) };
    let unit = points[0].3.clone();
    let line = |label: &str, k: f64| dockcal::plot::Line {
        label: label.into(),
        points: points.iter().map(|p| (p.0, p.1 + k * p.2)).collect(),
    };
    let svg = dockcal::plot::lines_svg(
        &format!("{term} over the rig's records (±2σ)"),
        "record (oldest first)",
        &[(
            format!("{term} ({unit})"),
            vec![line("estimate", 0.0), line("+2σ", 2.0), line("-2σ", -2.0)],
        )],
    )?;
    let mut set = crate::outputs(&[db], &[plot])?;
    set.stage(plot, svg.into_bytes())?;
    set.commit()?;
    crate::console::wrote(plot.display());
    crate::outln!("wrote {}", plot.display());
    Ok(())
}

fn export(
    db: &Path,
    store: &Store,
    format: ExportFormat,
    rig: Option<&str>,
    out: Option<&Path>,
) -> Result<()> {
    let records = store.all(rig).map_err(record_error)?;
    let json = dockcal::record::export::to_json(&records);
    let text = match format {
        ExportFormat::Json => serde_json::to_string_pretty(&json)?,
        ExportFormat::Csv => export_csv(db, &records),
    };
    match out {
        None => {
            crate::console::document(&json);
            crate::out!("{text}");
        }
        Some(p) => {
            let mut set = crate::outputs(&[db], &[p])?;
            set.stage(p, text.into_bytes())?;
            set.commit()?;
            crate::console::wrote(p.display());
            crate::outln!("wrote {}", p.display());
        }
    }
    Ok(())
}

/// One row per estimate (a record without estimates: one row with no term).
fn export_csv(db: &Path, records: &[Record]) -> String {
    let mut w = csv::Writer::from_writer(Vec::new());
    let _ = w.write_record([
        "run_id",
        "kind",
        "rig_id",
        "recorded_utc",
        "measured",
        "operator",
        "term",
        "value_arcsec",
        "sigma_arcsec",
        "value_ppm",
        "sigma_ppm",
    ]);
    let num = |x: Option<f64>| x.map_or(String::new(), |v| format!("{v}"));
    for r in records {
        let head = [
            r.run_id.clone(),
            r.kind.clone(),
            r.identity.rig_id.clone(),
            r.recorded_utc.clone(),
            r.measured.clone().unwrap_or_default(),
            r.identity.operator.clone().unwrap_or_default(),
        ];
        let terms = r.estimates.iter().flat_map(|e| &e.terms);
        let mut any = false;
        for t in terms {
            any = true;
            let (a, p) = if t.unit == "ppm" {
                (false, true)
            } else {
                (true, false)
            };
            let cols = [
                t.term.clone(),
                if a { num(Some(t.value)) } else { String::new() },
                if a { num(t.sigma) } else { String::new() },
                if p { num(Some(t.value)) } else { String::new() },
                if p { num(t.sigma) } else { String::new() },
            ];
            let _ = w.write_record(head.iter().chain(cols.iter()));
        }
        if !any {
            let _ = w.write_record(head.iter().chain(std::iter::repeat_n(&String::new(), 5)));
        }
    }
    let body = String::from_utf8(w.into_inner().unwrap_or_default()).unwrap_or_default();
    format!(
        "# made by: dockcal {} (git {GIT_COMMIT}), history export of {}\n{body}",
        VERSION,
        shown(db)
    )
}
