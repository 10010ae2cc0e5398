//! Writing a run's files: all of them or none, never over an input.
//!
//! An [`OutputSet`] is what one run writes. The binary declares every target
//! before it computes anything ([`OutputSet::declare`]), so a target that
//! would replace an input, another output of the same run, a folder, a FIFO,
//! a device node or a symbolic link is refused at once. The content is then
//! staged in memory ([`OutputSet::stage`]) and [`OutputSet::commit`] writes
//! every file to a temporary beside its target and renames them in the order
//! staged. A failure before the renames removes every temporary and leaves
//! the targets untouched. Each set carries one run id
//! ([`OutputSet::run_id`]) that multi-file outputs (a table, its sidecar and
//! C header) record, so a set mixed by a kill between two renames is told
//! apart from a whole one.
//!
//! A temporary is named `.NAME.tmpPID` (`NAME` shortened so that the name
//! fits the file system's 255 bytes). Temporaries left by a killed run are
//! removed when a later run declares the same target, or reported when the
//! process that made them may still be running. [`abort_commits`] lets a
//! signal handler stop a commit and remove its temporaries.

mod targets;

use std::io::Write;
use std::path::{Component, Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Mutex, MutexGuard};
#[cfg(test)]
use targets::pid_alive;
use targets::{check_name, check_target, clean_stale, file_id, parent, temp_name, FileId};

/// The longest file name (bytes) the file systems dockcal writes to allow.
pub const NAME_MAX: usize = 255;

/// Bytes written between two checks for an abort.
const CHUNK: usize = 1 << 20;

/// What went wrong declaring or writing an output.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// The target is one of the run's inputs (same path or same file).
    #[error("{output}: refusing to write over the input {input}")]
    ClobbersInput {
        /// The output.
        output: PathBuf,
        /// The input it would replace.
        input: PathBuf,
    },
    /// Two outputs of one run are the same file.
    #[error("{output}: refusing to write it twice in one run (also the target of {other})")]
    Duplicate {
        /// The output.
        output: PathBuf,
        /// The other output with the same target.
        other: PathBuf,
    },
    /// The target exists and is not a regular file.
    #[error(
        "{path}: is {kind}; dockcal only writes regular files and never replaces anything else"
    )]
    NotRegular {
        /// The target.
        path: PathBuf,
        /// What it is (a folder, a FIFO, ...).
        kind: &'static str,
    },
    /// The target's name is unusable (empty, `..`, or too long).
    #[error("{path}: {message}")]
    BadName {
        /// The target.
        path: PathBuf,
        /// What was expected.
        message: String,
    },
    /// A folder on the target's path is a file.
    #[error("{path}: cannot be written: {parent} is not a folder")]
    ParentNotFolder {
        /// The target.
        path: PathBuf,
        /// The ancestor that is not a folder.
        parent: PathBuf,
    },
    /// Writing or renaming failed (the set's targets are untouched unless `renamed` > 0).
    #[error("{path}: cannot write ({renamed} of the run's files already in place)")]
    Write {
        /// The file.
        path: PathBuf,
        /// How many targets had been renamed into place.
        renamed: usize,
        /// The cause.
        source: std::io::Error,
    },
    /// The run was interrupted (SIGINT/SIGTERM) before its files were renamed into place.
    #[error("interrupted: no file written")]
    Interrupted,
}

impl OutputError {
    /// Whether the error is the user's (a refused target: exit code 2), not the system's.
    ///
    /// ```
    /// let e = dockcal::io::output::OutputError::Interrupted;
    /// assert!(!e.is_bad_input());
    /// ```
    pub fn is_bad_input(&self) -> bool {
        !matches!(self, Self::Write { .. } | Self::Interrupted)
    }
}

impl From<OutputError> for super::IoError {
    fn from(e: OutputError) -> Self {
        let path = match &e {
            OutputError::ClobbersInput { output: p, .. }
            | OutputError::Duplicate { output: p, .. }
            | OutputError::NotRegular { path: p, .. }
            | OutputError::BadName { path: p, .. }
            | OutputError::ParentNotFolder { path: p, .. }
            | OutputError::Write { path: p, .. } => p.clone(),
            OutputError::Interrupted => PathBuf::new(),
        };
        let message = e.to_string();
        let message = message
            .strip_prefix(&format!("{}: ", path.display()))
            .unwrap_or(&message)
            .to_string();
        super::IoError::Write {
            path,
            source: std::io::Error::other(message),
        }
    }
}

/// What writes a streamed target's content ([`OutputSet::stage_stream`]).
pub type StreamWriter = Box<dyn FnOnce(&mut dyn Write) -> std::io::Result<()> + Send>;

/// A streamed target's writer (boxed: it owns what it writes).
struct Stream(StreamWriter);

impl std::fmt::Debug for Stream {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Stream")
    }
}

/// One output of a set.
#[derive(Debug)]
struct Target {
    id: FileId,
    bytes: Option<Vec<u8>>,
    /// Or a writer that makes the content at the commit, into the temporary.
    stream: Option<Stream>,
}

impl Target {
    fn is_staged(&self) -> bool {
        self.bytes.is_some() || self.stream.is_some()
    }
}

/// A staged target's content, as the commit writes it.
enum Content<'a> {
    Bytes(&'a [u8]),
    Stream(StreamWriter),
}

/// A writer that stops at an abort ([`abort_commits`]) between its writes.
struct Checked<W: Write>(W);

impl<W: Write> Write for Checked<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if ABORT.load(Ordering::SeqCst) {
            return Err(std::io::Error::other("interrupted"));
        }
        self.0.write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.0.flush()
    }
}

/// The files one run writes, all or none. See the [module](self) documentation.
///
/// ```
/// use dockcal::io::output::OutputSet;
/// let dir = tempfile::tempdir().unwrap();
/// let input = dir.path().join("log.csv");
/// std::fs::write(&input, "a\n1\n").unwrap();
/// let mut set = OutputSet::new();
/// set.input(&input).unwrap();
/// assert!(set.declare(&input).is_err()); // never over an input
/// let out = dir.path().join("out/cal.json");
/// set.declare(&out).unwrap();
/// set.stage(&out, format!("{{\"run_id\": \"{}\"}}", set.run_id()).into_bytes()).unwrap();
/// assert!(!out.exists()); // nothing until the commit
/// set.commit().unwrap();
/// assert!(std::fs::read_to_string(&out).unwrap().contains("run_id"));
/// ```
#[derive(Debug)]
pub struct OutputSet {
    run_id: String,
    inputs: Vec<FileId>,
    targets: Vec<Target>,
    notes: Vec<String>,
    /// Whether the commit removes the declared targets not staged.
    replace: bool,
}

impl Default for OutputSet {
    fn default() -> Self {
        Self::new()
    }
}

/// ISO 8601 UTC to the second, `2026-12-13T20:31:28Z`.
const ISO_UTC: &[time::format_description::BorrowedFormatItem<'_>] =
    time::macros::format_description!("[year]-[month]-[day]T[hour]:[minute]:[second]Z");

/// A time as ISO 8601 UTC, `2026-12-13T20:31:28Z` (by the `time` crate).
///
/// ```
/// use std::time::{Duration, UNIX_EPOCH};
/// let t = UNIX_EPOCH + Duration::from_secs(1_796_500_288);
/// assert_eq!(dockcal::io::output::utc_iso(t), "2026-12-05T19:51:28Z");
/// ```
pub fn utc_iso(t: std::time::SystemTime) -> String {
    // Whole seconds, UTC; a time before 1970 (a clock set wrong) reads as 1970.
    let secs = t
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let at = time::OffsetDateTime::UNIX_EPOCH + time::Duration::seconds(secs as i64);
    at.format(ISO_UTC)
        .unwrap_or_else(|_| "1970-01-01T00:00:00Z".to_string())
}

/// A fresh run id: the UTC time to the second and a short hash (8 hex digits) of the
/// time in nanoseconds, the process id and a counter, `20261213T203128Z-1a2b3c4d`.
fn new_run_id() -> String {
    static COUNT: AtomicU64 = AtomicU64::new(0);
    let now = std::time::SystemTime::now();
    let ns = now
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let k = COUNT.fetch_add(1, Ordering::Relaxed);
    // FNV-1a over the three numbers.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let bytes = ns
        .to_le_bytes()
        .into_iter()
        .chain(std::process::id().to_le_bytes())
        .chain(k.to_le_bytes());
    for b in bytes {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    let stamp: String = utc_iso(now)
        .chars()
        .filter(|c| *c != '-' && *c != ':')
        .collect();
    format!("{stamp}-{:08x}", (h ^ (h >> 32)) as u32)
}

impl OutputSet {
    /// An empty set with a fresh run id.
    ///
    /// ```
    /// let (a, b) = (dockcal::io::output::OutputSet::new(), dockcal::io::output::OutputSet::new());
    /// assert_ne!(a.run_id(), b.run_id());
    /// ```
    pub fn new() -> Self {
        Self {
            run_id: new_run_id(),
            inputs: Vec::new(),
            targets: Vec::new(),
            notes: Vec::new(),
            replace: false,
        }
    }

    /// The run id every file of the set may record.
    ///
    /// ```
    /// assert!(!dockcal::io::output::OutputSet::new().run_id().is_empty());
    /// ```
    pub fn run_id(&self) -> &str {
        &self.run_id
    }

    /// Registers an input of the run: no output may be the same file (same
    /// canonical path, or same device and inode, as a hard link is). An input
    /// that does not exist is still compared by path. `-` is standard input.
    /// An input that is an output already declared is refused.
    ///
    /// ```
    /// let mut set = dockcal::io::output::OutputSet::new();
    /// set.input(std::path::Path::new("no/such/file.csv")).unwrap();
    /// assert!(set.declare(std::path::Path::new("no/such/../such/file.csv")).is_err());
    /// set.declare(std::path::Path::new("no/such/out.csv")).unwrap();
    /// assert!(set.input(std::path::Path::new("no/such/out.csv")).is_err());
    /// ```
    pub fn input(&mut self, path: &Path) -> Result<(), OutputError> {
        let id = file_id(path);
        if let Some(t) = self.targets.iter().find(|t| t.id.same(&id)) {
            return Err(OutputError::ClobbersInput {
                output: t.id.shown.clone(),
                input: path.to_path_buf(),
            });
        }
        self.inputs.push(id);
        Ok(())
    }

    /// Declares a target and checks it now, before any work: a usable name
    /// that fits [`NAME_MAX`], not an input, not another output of the set,
    /// not an existing folder, FIFO, device node, socket or symbolic link,
    /// no file where a folder of its path should be. Temporaries a killed
    /// run left beside it are removed (or reported, see [`OutputSet::notes`]).
    /// Declaring a target twice is an error.
    ///
    /// ```
    /// let mut set = dockcal::io::output::OutputSet::new();
    /// let e = set.declare(std::path::Path::new("/dev/null")).unwrap_err();
    /// assert!(e.to_string().contains("character device"), "{e}");
    /// ```
    pub fn declare(&mut self, path: &Path) -> Result<(), OutputError> {
        if let Some(stdout) = self.stdout_target(path)? {
            self.targets.push(stdout);
            return Ok(());
        }
        check_name(path)?;
        let id = file_id(path);
        if let Some(i) = self.inputs.iter().find(|i| i.same(&id)) {
            return Err(OutputError::ClobbersInput {
                output: path.to_path_buf(),
                input: i.shown.clone(),
            });
        }
        if let Some(t) = self.targets.iter().find(|t| t.id.same(&id)) {
            return Err(OutputError::Duplicate {
                output: path.to_path_buf(),
                other: t.id.shown.clone(),
            });
        }
        check_target(path)?;
        self.notes.extend(clean_stale(path));
        self.targets.push(Target {
            id,
            bytes: None,
            stream: None,
        });
        Ok(())
    }

    /// `-` as a target: standard output, when it is the set's only target (`None`
    /// for any other path). Refused when the set has other targets, and `-` as a
    /// folder (`-/NAME`): a command that writes several files cannot write them there.
    fn stdout_target(&self, path: &Path) -> Result<Option<Target>, OutputError> {
        let stdout = Path::new("-");
        let refuse = |message: &str| {
            Err(OutputError::BadName {
                path: path.to_path_buf(),
                message: format!(
                    "{message}; `-` (standard output) is for a command that writes one file"
                ),
            })
        };
        let first_is_dash = path.components().next() == Some(Component::Normal("-".as_ref()));
        if path != stdout {
            if first_is_dash {
                return refuse("`-` is a folder here (this command writes several files)");
            }
            if self.targets.iter().any(|t| t.id.shown == stdout) {
                return refuse("this run writes more than one file, one of them to `-`");
            }
            return Ok(None);
        }
        if let Some(t) = self.targets.first() {
            return refuse(&format!(
                "this run writes more than one file (also {})",
                t.id.shown.display()
            ));
        }
        Ok(Some(Target {
            id: FileId::stdout(stdout),
            bytes: None,
            stream: None,
        }))
    }

    /// Stages a target's content (declaring it first if it was not). Nothing is
    /// written until [`OutputSet::commit`]. Staging a target again replaces its content.
    ///
    /// ```
    /// let mut set = dockcal::io::output::OutputSet::new();
    /// let dir = tempfile::tempdir().unwrap();
    /// set.stage(&dir.path().join("a.txt"), b"1".to_vec()).unwrap();
    /// assert!(set.stage(&dir.path().join("./a.txt"), b"2".to_vec()).is_ok());
    /// ```
    pub fn stage(&mut self, path: &Path, bytes: Vec<u8>) -> Result<(), OutputError> {
        let t = self.target_mut(path)?;
        (t.bytes, t.stream) = (Some(bytes), None);
        Ok(())
    }

    /// Stages a target whose content `write` makes at the commit, straight into the
    /// temporary (a content too large to hold: a 10-million-row residual file). As
    /// [`OutputSet::stage`] otherwise; an error of `write` fails the commit, which then
    /// leaves every target as it was.
    ///
    /// ```
    /// let dir = tempfile::tempdir().unwrap();
    /// let p = dir.path().join("big.csv");
    /// let mut set = dockcal::io::output::OutputSet::new();
    /// set.stage_stream(&p, Box::new(|w| (0..3).try_for_each(|i| writeln!(w, "{i}")))).unwrap();
    /// assert!(!p.exists());
    /// set.commit().unwrap();
    /// assert_eq!(std::fs::read_to_string(&p).unwrap(), "0\n1\n2\n");
    /// ```
    pub fn stage_stream(&mut self, path: &Path, write: StreamWriter) -> Result<(), OutputError> {
        let t = self.target_mut(path)?;
        (t.bytes, t.stream) = (None, Some(Stream(write)));
        Ok(())
    }

    /// The target `path` names, declared first if it was not.
    fn target_mut(&mut self, path: &Path) -> Result<&mut Target, OutputError> {
        let id = file_id(path);
        let stdout = path == Path::new("-");
        let k = match self
            .targets
            .iter()
            .position(|t| t.id.same(&id) || (stdout && t.id.shown == path))
        {
            Some(k) => k,
            None => {
                self.declare(path)?;
                self.targets.len() - 1
            }
        };
        Ok(&mut self.targets[k])
    }

    /// Makes the commit replace the whole previous set: every declared target
    /// that is not staged (a previous run's file this run does not write) is
    /// removed inside [`OutputSet::commit`], after every temporary is written
    /// and every target checked again, just before the renames. A failure
    /// before that leaves every previous file as it was. Only regular files
    /// are declared, never an input, so nothing else is touched.
    ///
    /// ```
    /// let dir = tempfile::tempdir().unwrap();
    /// let (old, new) = (dir.path().join("old.csv"), dir.path().join("new.csv"));
    /// std::fs::write(&old, "previous run").unwrap();
    /// let mut set = dockcal::io::output::OutputSet::new();
    /// set.declare(&old).unwrap();
    /// set.stage(&new, b"this run".to_vec()).unwrap();
    /// set.replace_unstaged();
    /// assert_eq!(set.unstaged_existing(), vec![old.clone()]);
    /// assert!(old.exists()); // nothing changes before the commit
    /// set.commit().unwrap();
    /// assert!(!old.exists() && new.exists());
    /// ```
    pub fn replace_unstaged(&mut self) {
        self.replace = true;
    }

    /// The declared targets that exist now and are not staged: those a commit
    /// after [`OutputSet::replace_unstaged`] removes.
    ///
    /// ```
    /// assert!(dockcal::io::output::OutputSet::new().unstaged_existing().is_empty());
    /// ```
    pub fn unstaged_existing(&self) -> Vec<PathBuf> {
        self.targets
            .iter()
            .filter(|t| !t.is_staged() && std::fs::symlink_metadata(&t.id.shown).is_ok())
            .map(|t| t.id.shown.clone())
            .collect()
    }

    /// The content staged for `path`, if any (so that one output can be made from others
    /// of the same set before they are written).
    ///
    /// ```
    /// let mut set = dockcal::io::output::OutputSet::new();
    /// let p = std::path::Path::new("x/a.txt");
    /// set.stage(p, b"1".to_vec()).unwrap();
    /// assert_eq!(set.staged(p), Some(&b"1"[..]));
    /// assert_eq!(set.staged(std::path::Path::new("x/b.txt")), None);
    /// ```
    pub fn staged(&self, path: &Path) -> Option<&[u8]> {
        let id = file_id(path);
        self.targets
            .iter()
            .find(|t| t.id.same(&id))
            .and_then(|t| t.bytes.as_deref())
    }

    /// Whether `path` is a target already declared.
    ///
    /// ```
    /// let mut set = dockcal::io::output::OutputSet::new();
    /// set.declare(std::path::Path::new("x/a.csv")).unwrap();
    /// assert!(set.is_declared(std::path::Path::new("x/./a.csv")));
    /// ```
    pub fn is_declared(&self, path: &Path) -> bool {
        let id = file_id(path);
        self.targets.iter().any(|t| t.id.same(&id))
    }

    /// What declaring found worth telling (stale temporaries removed or left).
    ///
    /// ```
    /// assert!(dockcal::io::output::OutputSet::new().notes().is_empty());
    /// ```
    pub fn notes(&self) -> &[String] {
        &self.notes
    }

    /// Writes every staged target: each to a temporary beside it (creating
    /// folders as needed), then renames them in the order staged, so stage
    /// the file that names the set (a table, whose sidecar goes first) last.
    /// Declared targets never staged are not written. On an error or an
    /// abort before the renames, the temporaries and the folders made are
    /// removed and no target changes. Returns the paths written.
    ///
    /// ```
    /// let dir = tempfile::tempdir().unwrap();
    /// let mut set = dockcal::io::output::OutputSet::new();
    /// set.stage(&dir.path().join("x/a.txt"), b"a".to_vec()).unwrap();
    /// set.declare(&dir.path().join("x/b.txt")).unwrap();
    /// assert_eq!(set.commit().unwrap().len(), 1);
    /// assert_eq!(std::fs::read_dir(dir.path().join("x")).unwrap().count(), 1);
    /// ```
    pub fn commit(mut self) -> Result<Vec<PathBuf>, OutputError> {
        if let [t] = &mut self.targets[..]
            && t.id.shown == Path::new("-")
        {
            return write_stdout(t.bytes.as_deref(), t.stream.take());
        }
        let mut live = live();
        let streams: Vec<Option<Stream>> =
            self.targets.iter_mut().map(|t| t.stream.take()).collect();
        let unstaged: Vec<bool> = (self.targets.iter().zip(&streams))
            .map(|(t, w)| t.bytes.is_none() && w.is_none())
            .collect();
        let mut staged: Vec<(&Path, Option<Content>)> = (self.targets.iter().zip(streams))
            .filter_map(|(t, w)| {
                let content = match (&t.bytes, w) {
                    (Some(b), _) => Content::Bytes(b),
                    (None, Some(Stream(w))) => Content::Stream(w),
                    (None, None) => return None,
                };
                Some((t.id.shown.as_path(), Some(content)))
            })
            .collect();
        let mut made_dirs = Vec::new();
        let mut temps = Vec::new();
        let old: Vec<&Path> = match self.replace {
            true => self
                .targets
                .iter()
                .zip(&unstaged)
                .filter(|(_, u)| **u)
                .map(|(t, _)| t.id.shown.as_path())
                .collect(),
            false => Vec::new(),
        };
        let written = write_temps(&mut staged, &mut live, &mut made_dirs, &mut temps);
        let paths: Vec<&Path> = staged.iter().map(|s| s.0).collect();
        let result = written.and_then(|()| rename_all(&paths, &temps, &old));
        if result.is_err() {
            for t in &temps {
                let _ = std::fs::remove_file(t);
            }
            for d in made_dirs.iter().rev() {
                let _ = std::fs::remove_dir(d);
            }
        }
        live.clear();
        result.map(|()| paths.iter().map(|p| p.to_path_buf()).collect())
    }
}

/// Writes the content of the target `-` to standard output (nothing if it was not staged).
fn write_stdout(bytes: Option<&[u8]>, stream: Option<Stream>) -> Result<Vec<PathBuf>, OutputError> {
    let mut out = std::io::stdout().lock();
    let written = match (bytes, stream) {
        (Some(b), _) => out.write_all(b),
        (None, Some(Stream(w))) => w(&mut out),
        (None, None) => return Ok(Vec::new()),
    };
    written
        .and_then(|()| out.flush())
        .map_err(|source| OutputError::Write {
            path: PathBuf::from("-"),
            renamed: 0,
            source,
        })?;
    Ok(vec![PathBuf::from("-")])
}

/// The temporaries of the commit under way (the lock is held for the whole commit).
fn live() -> MutexGuard<'static, Vec<PathBuf>> {
    LIVE.lock().unwrap_or_else(|e| e.into_inner())
}

static LIVE: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());
static ABORT: AtomicBool = AtomicBool::new(false);

/// Stops any commit under way and every later one, and removes the
/// temporaries of one in flight; for a SIGINT/SIGTERM handler, which then
/// exits. A commit that had begun renaming finishes (its set is whole);
/// otherwise no target changes. Returns how many temporaries were removed.
///
/// ```
/// // (Calling it would stop every later commit of the process.)
/// let _: fn() -> usize = dockcal::io::output::abort_commits;
/// ```
pub fn abort_commits() -> usize {
    ABORT.store(true, Ordering::SeqCst);
    let mut live = live();
    let n = live
        .iter()
        .filter(|t| std::fs::remove_file(t).is_ok())
        .count();
    live.clear();
    // Hold the lock until the process exits, so that no commit starts.
    std::mem::forget(live);
    n
}

fn interrupted() -> Result<(), OutputError> {
    if ABORT.load(Ordering::SeqCst) {
        Err(OutputError::Interrupted)
    } else {
        Ok(())
    }
}

fn werr(path: &Path, renamed: usize) -> impl FnOnce(std::io::Error) -> OutputError + '_ {
    move |source| OutputError::Write {
        path: path.to_path_buf(),
        renamed,
        source,
    }
}

/// Writes each staged file to its temporary (registered in `live` before it is created).
fn write_temps(
    staged: &mut [(&Path, Option<Content>)],
    live: &mut Vec<PathBuf>,
    made_dirs: &mut Vec<PathBuf>,
    temps: &mut Vec<PathBuf>,
) -> Result<(), OutputError> {
    for (k, (path, content)) in staged.iter_mut().enumerate() {
        interrupted()?;
        let dir = parent(path);
        make_dirs(&dir, made_dirs).map_err(werr(path, 0))?;
        let tmp = dir.join(temp_name(path, k));
        live.push(tmp.clone());
        temps.push(tmp.clone());
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)
            .map_err(werr(path, 0))?;
        match content.take() {
            Some(Content::Bytes(bytes)) => {
                for chunk in bytes.chunks(CHUNK) {
                    interrupted()?;
                    f.write_all(chunk).map_err(werr(path, 0))?;
                }
            }
            Some(Content::Stream(w)) => {
                let mut b = Checked(std::io::BufWriter::with_capacity(CHUNK, &mut f));
                let done = w(&mut b).and_then(|()| b.flush());
                drop(b);
                interrupted()?;
                done.map_err(werr(path, 0))?;
            }
            None => {}
        }
        f.sync_all().map_err(werr(path, 0))?;
    }
    interrupted()
}

/// Renames the temporaries into place, after rechecking every target (a
/// folder or FIFO may have taken a target's place since it was declared)
/// and removing the previous set's files this set does not write (`old`).
fn rename_all(staged: &[&Path], temps: &[PathBuf], old: &[&Path]) -> Result<(), OutputError> {
    for path in staged.iter().copied().chain(old.iter().copied()) {
        check_target(path)?;
    }
    // Replacing a previous set: its last file (the record naming the set) goes first,
    // so that a kill between the renames leaves no record of files already gone.
    let seal = match (old.is_empty(), staged.last()) {
        (false, Some(&last)) if staged.len() > 1 => Some(last),
        _ => None,
    };
    for path in seal.into_iter().chain(old.iter().copied()) {
        match std::fs::remove_file(path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(werr(path, 0)(e));
            }
            _ => {}
        }
    }
    for (k, (path, tmp)) in staged.iter().zip(temps).enumerate() {
        std::fs::rename(tmp, path).map_err(werr(path, k))?;
    }
    Ok(())
}

/// Creates `dir` and its missing ancestors, recording each one made.
fn make_dirs(dir: &Path, made: &mut Vec<PathBuf>) -> std::io::Result<()> {
    let mut missing = Vec::new();
    let mut d = dir;
    while !d.as_os_str().is_empty() && std::fs::symlink_metadata(d).is_err() {
        missing.push(d.to_path_buf());
        match d.parent() {
            Some(p) => d = p,
            None => break,
        }
    }
    for m in missing.into_iter().rev() {
        std::fs::create_dir(&m)?;
        made.push(m);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn utc_iso_agrees_with_gnu_date_at_leap_days_and_ends_of_centuries() {
        // Values from `date -u -d @SECS +%FT%TZ` (GNU coreutils), not from this code.
        use std::time::{Duration, UNIX_EPOCH};
        for (secs, want) in [
            (0, "1970-01-01T00:00:00Z"),
            (951_782_400, "2000-02-29T00:00:00Z"),
            (1_709_164_800, "2024-02-29T00:00:00Z"),
            (4_102_444_799, "2099-12-31T23:59:59Z"),
        ] {
            assert_eq!(utc_iso(UNIX_EPOCH + Duration::from_secs(secs)), want);
        }
        // Before 1970 (a clock set wrong): the epoch, not a panic.
        assert_eq!(
            utc_iso(UNIX_EPOCH - Duration::from_secs(5)),
            "1970-01-01T00:00:00Z"
        );
    }

    #[test]
    fn a_250_character_name_is_written() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join(format!("{}.csv", "b".repeat(246)));
        let mut set = OutputSet::new();
        set.stage(&p, b"x".to_vec()).unwrap();
        set.stage(&p.with_extension("json"), b"y".to_vec()).unwrap();
        set.commit().unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"x");
        assert_eq!(names(dir.path()).len(), 2);
        let e = OutputSet::new()
            .declare(&dir.path().join("c".repeat(256)))
            .unwrap_err();
        assert!(e.to_string().contains("256 bytes"), "{e}");
    }

    #[test]
    fn inputs_and_each_other_are_refused_by_path_and_inode() {
        let dir = tempfile::tempdir().unwrap();
        let input = dir.path().join("in.csv");
        std::fs::write(&input, "1").unwrap();
        let link = dir.path().join("hard.csv");
        std::fs::hard_link(&input, &link).unwrap();
        let mut set = OutputSet::new();
        set.input(&input).unwrap();
        let sub = dir.path().join("sub");
        std::fs::create_dir(&sub).unwrap();
        for p in [input.clone(), link.clone(), sub.join("../in.csv")] {
            let e = set.declare(&p).unwrap_err();
            assert!(matches!(e, OutputError::ClobbersInput { .. }), "{p:?}: {e}");
            assert!(e.to_string().contains("in.csv") && e.is_bad_input());
        }
        set.declare(&dir.path().join("o.csv")).unwrap();
        let e = set.declare(&sub.join("../o.csv")).unwrap_err();
        assert!(matches!(e, OutputError::Duplicate { .. }), "{e}");
        assert_eq!(std::fs::read_to_string(&input).unwrap(), "1");
    }

    #[cfg(unix)]
    #[test]
    fn non_regular_targets_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let real = dir.path().join("real.txt");
        std::fs::write(&real, "keep").unwrap();
        let link = dir.path().join("link.txt");
        std::os::unix::fs::symlink(&real, &link).unwrap();
        let fifo = dir.path().join("fifo");
        let status = std::process::Command::new("mkfifo").arg(&fifo).status();
        let mut set = OutputSet::new();
        for (p, kind) in [
            (link.as_path(), "symbolic link"),
            (dir.path(), "folder"),
            (Path::new("/dev/null"), "character device"),
        ] {
            let e = set.declare(p).unwrap_err();
            assert!(e.to_string().contains(kind), "{p:?}: {e}");
        }
        if status.is_ok_and(|s| s.success()) {
            assert!(set.declare(&fifo).unwrap_err().to_string().contains("FIFO"));
        }
        let under_file = real.join("x.csv");
        let e = set.declare(&under_file).unwrap_err();
        assert!(matches!(e, OutputError::ParentNotFolder { .. }), "{e}");
        assert_eq!(std::fs::read_to_string(&real).unwrap(), "keep");
    }

    #[test]
    fn a_failed_commit_changes_nothing_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("new/a.txt");
        let b = dir.path().join("b.txt");
        std::fs::write(&b, "old").unwrap();
        let mut set = OutputSet::new();
        set.stage(&a, b"new a".to_vec()).unwrap();
        set.stage(&b, b"new b".to_vec()).unwrap();
        // After the checks, something takes the second target's place.
        std::fs::remove_file(&b).unwrap();
        std::fs::create_dir(&b).unwrap();
        let e = set.commit().unwrap_err();
        assert!(e.to_string().contains("folder"), "{e}");
        assert_eq!(names(dir.path()), vec!["b.txt"]);
        assert!(!dir.path().join("new").exists());
    }

    #[test]
    fn stale_temporaries_of_dead_processes_are_removed() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("t.csv");
        // A finished child's id stands for a killed run's.
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let dead = child.id();
        child.wait().unwrap();
        let stale = dir.path().join(format!(".t.csv.tmp{dead}"));
        std::fs::write(&stale, "half").unwrap();
        let other = dir.path().join(".u.csv.tmp1");
        std::fs::write(&other, "not ours").unwrap();
        let mut set = OutputSet::new();
        set.declare(&target).unwrap();
        if pid_alive(dead) == Some(false) {
            assert!(!stale.exists());
            assert!(
                set.notes()[0].contains("interrupted run"),
                "{:?}",
                set.notes()
            );
        } else {
            assert!(!set.notes().is_empty());
        }
        assert!(other.exists());
    }
}
