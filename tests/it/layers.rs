//! The library's layers run one way (README, "Layout"): the rig at the bottom,
//! the stages above it, `io` and `plot` above those, then `pipeline` (the
//! stages in sequence, over `io`'s types) and `report` (which renders what `io`
//! reads back and what the pipeline made), the binary on top. This
//! test reads every source file's `crate::` paths (outside doc comments and
//! `#[cfg(test)]` modules) and fails on any that points up or sideways.

use std::collections::BTreeMap;
use std::path::Path;

/// The layer of each top-level module: a module may use modules of a lower layer only
/// (and itself).
fn layer(module: &str) -> Option<u8> {
    Some(match module {
        "names" | "settings" | "text" | "named_enum" | "__named_enum_clap" | "__clap" => 0,
        "model" | "grid" => 1,
        "terms" | "chain" => 2,
        "rig" => 3,
        "analysis" | "calibrate" | "compensate" | "dynamics" | "simulate" | "plan" | "drift"
        | "certificate" => 4,
        "io" | "plot" => 5,
        "pipeline" | "record" => 6,
        "report" => 7,
        _ => return None,
    })
}

/// The top-level module a source file belongs to (`src/compensate/lp.rs` → `compensate`).
fn module_of(rel: &Path) -> String {
    let first = rel
        .components()
        .next()
        .unwrap()
        .as_os_str()
        .to_string_lossy()
        .to_string();
    first.trim_end_matches(".rs").to_string()
}

/// Each `crate::NAME` used in the code (not in comments, not in test modules) with its line.
fn crate_uses(text: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        // A test module starts at an unindented `#[cfg(test)]`; an indented one marks a
        // single item (a test-only field or function), after which the code goes on.
        if line.starts_with("#[cfg(test)]") {
            break;
        }
        let t = line.trim_start();
        if t.starts_with("//") {
            continue;
        }
        let code = t.split("//").next().unwrap_or("");
        let mut rest = code;
        while let Some(k) = rest.find("crate::") {
            let after = &rest[k + "crate::".len()..];
            let name: String = after
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            // `$crate::` in macros names the crate root itself.
            if !rest[..k].ends_with('$') && !name.is_empty() {
                out.push((i + 1, name));
            }
            rest = after;
        }
    }
    out
}

fn rust_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

#[test]
fn imports_point_down_the_layers() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let mut bad = Vec::new();
    let mut seen: BTreeMap<String, usize> = BTreeMap::new();
    for f in &files {
        let rel = f.strip_prefix(&src).unwrap();
        if rel.starts_with("bin") || rel == Path::new("lib.rs") {
            continue;
        }
        let me = module_of(rel);
        let my_layer =
            layer(&me).unwrap_or_else(|| panic!("{}: module `{me}` has no layer", rel.display()));
        let text = std::fs::read_to_string(f).unwrap();
        for (line, used) in crate_uses(&text) {
            *seen.entry(format!("{me} -> {used}")).or_default() += 1;
            if used == me {
                continue;
            }
            match layer(&used) {
                Some(l) if l < my_layer => {}
                _ => bad.push(format!(
                    "{}:{line}: `{me}` uses `crate::{used}`",
                    rel.display()
                )),
            }
        }
    }
    assert!(
        bad.is_empty(),
        "imports against the layers:\n{}",
        bad.join("\n")
    );
    // The check saw the edges it is meant to police (a parser that finds nothing passes vacuously).
    assert!(
        seen.contains_key("compensate -> model") && seen.contains_key("io -> rig"),
        "{seen:?}"
    );
}

#[test]
fn the_checker_catches_an_upward_import() {
    let uses = crate_uses("use crate::io::Problem;\n// crate::plot in a comment\nfn f() { crate::model::rot_x(1.0); }\n#[cfg(test)]\nmod tests { use crate::io; }\n");
    assert_eq!(uses, vec![(1, "io".to_string()), (3, "model".to_string())]);
    assert!(layer("io").unwrap() > layer("compensate").unwrap());
}
