//! The paper's rig, its tables and the sample log, built into the library.
//!
//! So that an installed `dockcal` works in any folder, the files the
//! repository ships are compiled in: `--problem paper-rig` names the
//! built-in problem file, and the readers of this module's [`PREFIX`]ed
//! paths (`builtin:data/paper/table2.csv`, ...) read the compiled-in copy
//! instead of the file system ([`lookup`]). A problem file whose `[paper]`
//! tables are missing falls back to the built-in copies (with a note, see
//! [`crate::io::Problem::notes`]).
//!
//! ```
//! use std::path::Path;
//! let p = dockcal::io::Problem::load(Path::new("paper-rig")).unwrap();
//! assert_eq!(p.rig.groups.len(), 24);
//! assert!(dockcal::io::builtin::is_builtin(p.table2.as_deref().unwrap()));
//! ```

use std::path::{Path, PathBuf};

/// The prefix of a built-in file's path.
pub const PREFIX: &str = "builtin:";

/// The name that `--problem` takes for the built-in problem file.
pub const PAPER_RIG: &str = "paper-rig";

/// The built-in files: repository path and content.
const FILES: &[(&str, &str)] = &[
    (
        "problems/paper-rig.toml",
        include_str!("../../problems/paper-rig.toml"),
    ),
    (
        "data/paper/table1.csv",
        include_str!("../../data/paper/table1.csv"),
    ),
    (
        "data/paper/table2.csv",
        include_str!("../../data/paper/table2.csv"),
    ),
    (
        "data/paper/table3.csv",
        include_str!("../../data/paper/table3.csv"),
    ),
    (
        "data/sample-rig-log.csv",
        include_str!("../../data/sample-rig-log.csv"),
    ),
    (
        "data/sample-rig-truth.json",
        include_str!("../../data/sample-rig-truth.json"),
    ),
];

/// The path naming a built-in file (`name` as in the repository, e.g. `data/paper/table2.csv`).
///
/// ```
/// let p = dockcal::io::builtin::path("data/sample-rig-log.csv");
/// assert_eq!(p.to_str(), Some("builtin:data/sample-rig-log.csv"));
/// assert!(dockcal::io::builtin::lookup(&p).unwrap().contains("psi_cmd_deg"));
/// ```
pub fn path(name: &str) -> PathBuf {
    PathBuf::from(format!("{PREFIX}{name}"))
}

/// The path of the built-in sample log.
///
/// ```
/// assert!(dockcal::io::builtin::is_builtin(&dockcal::io::builtin::sample_log()));
/// ```
pub fn sample_log() -> PathBuf {
    path("data/sample-rig-log.csv")
}

/// Whether `p` names a built-in file (it starts with [`PREFIX`]).
///
/// ```
/// use std::path::Path;
/// assert!(dockcal::io::builtin::is_builtin(Path::new("builtin:data/paper/table2.csv")));
/// assert!(!dockcal::io::builtin::is_builtin(Path::new("data/paper/table2.csv")));
/// ```
pub fn is_builtin(p: &Path) -> bool {
    p.to_str().is_some_and(|s| s.starts_with(PREFIX))
}

/// The content of the built-in file `p` names, if it names one (`..` and `.` resolved,
/// so `builtin:problems/../data/paper/table2.csv` is Table 2).
///
/// ```
/// use std::path::Path;
/// let t = dockcal::io::builtin::lookup(Path::new("builtin:problems/../data/paper/table2.csv"));
/// assert!(t.unwrap().contains("dpsi_deg"));
/// assert!(dockcal::io::builtin::lookup(Path::new("builtin:nothing.csv")).is_none());
/// ```
pub fn lookup(p: &Path) -> Option<&'static str> {
    let rest = p.to_str()?.strip_prefix(PREFIX)?;
    let mut parts: Vec<&str> = Vec::new();
    for c in rest.split('/') {
        match c {
            "" | "." => {}
            ".." => {
                parts.pop();
            }
            c => parts.push(c),
        }
    }
    let name = parts.join("/");
    FILES.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

/// The problem file's path for `--problem`: the built-in file for [`PAPER_RIG`], else `p`.
///
/// ```
/// use std::path::Path;
/// let p = dockcal::io::builtin::problem_path(Path::new("paper-rig"));
/// assert_eq!(p.to_str(), Some("builtin:problems/paper-rig.toml"));
/// assert_eq!(dockcal::io::builtin::problem_path(Path::new("my.toml")), Path::new("my.toml"));
/// ```
pub fn problem_path(p: &Path) -> PathBuf {
    if p.as_os_str() == PAPER_RIG {
        path("problems/paper-rig.toml")
    } else {
        p.to_path_buf()
    }
}

/// The built-in copy of the paper's table `file` (`table2.csv`, `table3.csv`) that stands
/// for a missing `[paper]` path, if there is one.
pub(crate) fn paper_table(file: &str) -> Option<PathBuf> {
    let p = path(&format!("data/paper/{file}"));
    lookup(&p).map(|_| p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_built_in_file_is_the_repository_file() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        for (name, text) in FILES {
            let on_disk = std::fs::read_to_string(root.join(name)).unwrap();
            assert_eq!(&on_disk, text, "{name}");
            assert_eq!(lookup(&path(name)), Some(*text));
        }
    }
}
