//! What an output target may be, and its temporaries: a file's identity (canonical
//! path, device and inode), the checks that a target is a plain file under folders with
//! a name the file system takes, and the `.NAME.tmpPID` temporaries a commit writes
//! beside its targets (named, recognised and, when their process is gone, removed).

use super::{OutputError, NAME_MAX};
use std::path::{Component, Path, PathBuf};

/// A file as the file system knows it: canonical path and, when it exists, device and inode.
#[derive(Debug, Clone)]
pub(super) struct FileId {
    pub(super) shown: PathBuf,
    canonical: PathBuf,
    inode: Option<(u64, u64)>,
}

impl FileId {
    /// Standard output: a canonical path no file has, so it is never an input.
    pub(super) fn stdout(shown: &Path) -> FileId {
        FileId {
            shown: shown.to_path_buf(),
            canonical: PathBuf::from("<standard output>"),
            inode: None,
        }
    }

    pub(super) fn same(&self, other: &FileId) -> bool {
        self.canonical == other.canonical
            || matches!((self.inode, other.inode), (Some(a), Some(b)) if a == b)
    }
}

#[cfg(unix)]
fn inode(m: &std::fs::Metadata) -> Option<(u64, u64)> {
    use std::os::unix::fs::MetadataExt;
    Some((m.dev(), m.ino()))
}

#[cfg(not(unix))]
fn inode(_: &std::fs::Metadata) -> Option<(u64, u64)> {
    None
}

/// The canonical form of a path that need not exist: its deepest existing
/// ancestor canonicalised, the rest appended (`.` dropped, `..` resolved).
fn canonical(path: &Path) -> PathBuf {
    let abs = if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir().unwrap_or_default().join(path)
    };
    let mut tail = Vec::new();
    let mut head = abs.as_path();
    loop {
        if let Ok(c) = head.canonicalize() {
            let mut out = c;
            for part in tail.iter().rev() {
                match part {
                    Component::ParentDir => {
                        out.pop();
                    }
                    Component::CurDir => {}
                    p => out.push(p.as_os_str()),
                }
            }
            return out;
        }
        match (head.parent(), head.components().next_back()) {
            (Some(p), Some(c)) => {
                tail.push(c);
                head = p;
            }
            _ => return abs,
        }
    }
}

pub(super) fn file_id(path: &Path) -> FileId {
    // `-` is standard input; on Linux /dev/stdin names the file behind it.
    let real = if path == Path::new("-") {
        Path::new("/dev/stdin")
    } else {
        path
    };
    FileId {
        shown: path.to_path_buf(),
        canonical: canonical(real),
        inode: std::fs::metadata(real).ok().as_ref().and_then(inode),
    }
}

/// What a non-regular file is, for messages.
fn kind(ft: std::fs::FileType) -> Option<&'static str> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if ft.is_fifo() {
            return Some("a FIFO (named pipe)");
        }
        if ft.is_char_device() {
            return Some("a character device");
        }
        if ft.is_block_device() {
            return Some("a block device");
        }
        if ft.is_socket() {
            return Some("a socket");
        }
    }
    if ft.is_symlink() {
        Some("a symbolic link")
    } else if ft.is_dir() {
        Some("a folder")
    } else if ft.is_file() {
        None
    } else {
        Some("not a regular file")
    }
}

pub(super) fn parent(path: &Path) -> PathBuf {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

pub(super) fn check_name(path: &Path) -> Result<(), OutputError> {
    let bad = |message: String| OutputError::BadName {
        path: path.to_path_buf(),
        message,
    };
    // `newdir/` or `x/.` names a folder: `file_name` would drop the slash and find one.
    let text = path.as_os_str().as_encoded_bytes();
    let folder_like = text.ends_with(b"/") || text.ends_with(b"/.") || text == b".";
    let Some(name) = path.file_name().filter(|_| !folder_like) else {
        return Err(bad("expected a file name, not a folder".into()));
    };
    let n = name.len();
    if n > NAME_MAX {
        return Err(bad(format!(
            "the file name is {n} bytes; file systems allow at most {NAME_MAX}"
        )));
    }
    Ok(())
}

/// The target as it stands: absent or a regular file, under folders.
pub(super) fn check_target(path: &Path) -> Result<(), OutputError> {
    if let Ok(m) = std::fs::symlink_metadata(path) {
        if let Some(kind) = kind(m.file_type()) {
            return Err(OutputError::NotRegular {
                path: path.to_path_buf(),
                kind,
            });
        }
        return Ok(());
    }
    let mut d = path.parent();
    while let Some(p) = d {
        if p.as_os_str().is_empty() {
            break;
        }
        if let Ok(m) = std::fs::metadata(p) {
            if !m.is_dir() {
                return Err(OutputError::ParentNotFolder {
                    path: path.to_path_buf(),
                    parent: p.to_path_buf(),
                });
            }
            break;
        }
        d = p.parent();
    }
    Ok(())
}

/// The longest prefix of `s` of at most `max` bytes, on a character boundary.
fn truncate(s: &str, max: usize) -> &str {
    let mut end = s.len().min(max);
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    &s[..end]
}

/// The temporary's name for the `k`-th file of a commit: `.NAME.tmpPID` (`.NAME.tmpPID.K`
/// for k > 0), `NAME` shortened so that it fits [`NAME_MAX`].
pub(super) fn temp_name(path: &Path, k: usize) -> String {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    let tail = if k == 0 {
        format!(".tmp{}", std::process::id())
    } else {
        format!(".tmp{}.{k}", std::process::id())
    };
    format!(".{}{tail}", truncate(&name, NAME_MAX - 1 - tail.len()))
}

/// The process id in a temporary's name made for `target_name`, if it is one.
fn temp_pid(file: &str, target_name: &str) -> Option<u32> {
    let rest = file.strip_prefix('.')?;
    let at = rest.rfind(".tmp")?;
    let (prefix, tail) = (&rest[..at], &rest[at + 4..]);
    if prefix.is_empty() || !target_name.starts_with(prefix) {
        return None;
    }
    let (pid, k) = tail.split_once('.').unwrap_or((tail, "0"));
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    if !digits(pid) || !digits(k) {
        return None;
    }
    // A prefix shorter than the name only where the name was shortened to fit.
    if prefix.len() < target_name.len() && 1 + rest.len() < NAME_MAX - 12 {
        return None;
    }
    pid.parse().ok()
}

/// Whether a process may be running (`None`: cannot tell on this system).
pub(super) fn pid_alive(pid: u32) -> Option<bool> {
    let proc = Path::new("/proc");
    proc.join("self")
        .exists()
        .then(|| pid != std::process::id() && proc.join(pid.to_string()).exists())
}

/// Removes the temporaries a killed run left for `target`; returns what it did, for the user.
pub(super) fn clean_stale(target: &Path) -> Vec<String> {
    let Some(name) = target.file_name().map(|n| n.to_string_lossy().into_owned()) else {
        return Vec::new();
    };
    let Ok(rd) = std::fs::read_dir(parent(target)) else {
        return Vec::new();
    };
    let mut notes = Vec::new();
    for e in rd.flatten() {
        let file = e.file_name().to_string_lossy().into_owned();
        let Some(pid) = temp_pid(&file, &name) else {
            continue;
        };
        let p = e.path();
        let regular = e.file_type().is_ok_and(|t| t.is_file());
        match pid_alive(pid) {
            Some(false) if regular => match std::fs::remove_file(&p) {
                Ok(()) => notes.push(format!(
                    "removed {}, a temporary left by an interrupted run (process {pid})",
                    p.display()
                )),
                Err(e) => notes.push(format!(
                    "cannot remove the stale temporary {}: {e}",
                    p.display()
                )),
            },
            _ => notes.push(format!(
                "{} looks like a temporary of another run (process {pid}); left in place",
                p.display()
            )),
        }
    }
    notes
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temporaries_fit_the_name_limit_and_are_recognised() {
        let long = format!("{}.csv", "a".repeat(246));
        assert_eq!(long.len(), 250);
        for name in ["t.csv", long.as_str(), "é".repeat(127).as_str()] {
            for k in [0, 1, 12] {
                let t = temp_name(Path::new(name), k);
                assert!(t.len() <= NAME_MAX, "{t}");
                assert_eq!(temp_pid(&t, name), Some(std::process::id()), "{t}");
                assert_eq!(temp_pid(&t, "other.csv"), None);
            }
        }
        // The old write_atomic's names, and what is not a temporary.
        assert_eq!(temp_pid(".t.csv.tmp4242", "t.csv"), Some(4242));
        for f in [
            ".t.csv.tmp",
            ".t.csv.tmpx1",
            "t.csv.tmp1",
            ".t.tmp1",
            ".t.csv.tmp1.x",
        ] {
            assert_eq!(temp_pid(f, "t.csv"), None, "{f}");
        }
    }

    #[test]
    fn canonical_resolves_missing_tails() {
        let dir = tempfile::tempdir().unwrap();
        let c = canonical(&dir.path().join("x/../y/./z.csv"));
        assert_eq!(c, dir.path().canonicalize().unwrap().join("y/z.csv"));
    }
}
