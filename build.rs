//! Records the git commit dockcal is built from (`DOCKCAL_GIT_COMMIT`), for the
//! provenance of the files it writes: `git rev-parse HEAD` in a git checkout,
//! `unknown` otherwise (a crate tarball, `cargo install`, no git on the path).

use std::process::Command;

fn main() {
    // Only this crate's own checkout counts: a tarball unpacked inside some other
    // repository is not that repository's commit.
    let here = std::env::var("CARGO_MANIFEST_DIR").ok().map(canonical);
    let own = git(&["rev-parse", "--show-toplevel"]).map(canonical) == here && here.is_some();
    let commit = git(&["rev-parse", "HEAD"])
        .filter(|_| own)
        .filter(|s| s.len() == 40 && s.bytes().all(|b| b.is_ascii_hexdigit()))
        .unwrap_or_else(|| "unknown".to_string());
    println!("cargo:rustc-env=DOCKCAL_GIT_COMMIT={commit}");
    // Rebuild when HEAD moves: HEAD itself, and the branch it names (in a
    // worktree both live outside the source folder).
    // Only files that exist: a missing one would rerun this script on every build.
    let mut watch = vec!["HEAD".to_string(), "packed-refs".to_string()];
    watch.extend(git(&["symbolic-ref", "-q", "HEAD"]));
    for name in watch.iter().filter(|_| own) {
        if let Some(p) = git(&["rev-parse", "--git-path", name])
            && std::path::Path::new(&p).exists()
        {
            println!("cargo:rerun-if-changed={p}");
        }
    }
    println!("cargo:rerun-if-changed=build.rs");
}

/// The trimmed output of `git ARGS`, if git ran and succeeded.
fn git(args: &[&str]) -> Option<String> {
    Command::new("git")
        .args(args)
        .output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map(|s| s.trim().to_string())
}

fn canonical(p: String) -> std::path::PathBuf {
    std::fs::canonicalize(&p).unwrap_or_else(|_| p.into())
}
