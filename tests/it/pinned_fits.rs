//! Today's answers, pinned: every case of `tests/data/pinned/cases.txt` (the
//! shipped sample under the default, Huber, `--terms auto --loss huber` and the
//! full term set; hidden-truth logs with every term, sigma columns, stated noise,
//! fixed terms and 100k-row logs that take the long-log warm start) is simulated
//! and calibrated by the real binary, and its estimates, σ, iterations and
//! termination compared with those the base commit's binary recorded
//! (`tests/data/pinned/README.md`): each estimate within 1e-9 σ, each σ within
//! 1e-9 relative.

use crate::common::{dockcal, root, stderr};
use serde_json::Value;
use std::path::Path;

/// One line of `cases.txt`: name, simulate arguments, calibrate arguments.
fn cases() -> Vec<(String, Vec<String>, Vec<String>)> {
    let text = std::fs::read_to_string(root().join("tests/data/pinned/cases.txt")).unwrap();
    let words = |s: &str| s.split_whitespace().map(String::from).collect::<Vec<_>>();
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let f: Vec<&str> = l.split('|').collect();
            assert_eq!(f.len(), 3, "{l}");
            (f[0].trim().to_string(), words(f[1]), words(f[2]))
        })
        .collect()
}

fn json(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// The fields of one pinned case's calibration that differ from the recorded
/// ones, in words (empty when they agree).
fn differences(name: &str, got: &Value, want: &Value) -> Vec<String> {
    let mut bad = Vec::new();
    for key in ["iterations", "termination"] {
        if got[key] != want[key] {
            bad.push(format!("{name}: {key} {} (pinned {})", got[key], want[key]));
        }
    }
    let (g, w) = (
        got["parameters"].as_object().unwrap(),
        want["parameters"].as_object().unwrap(),
    );
    let keys = |m: &serde_json::Map<String, Value>| m.keys().cloned().collect::<Vec<_>>();
    if keys(g) != keys(w) {
        bad.push(format!(
            "{name}: terms {:?} (pinned {:?})",
            keys(g),
            keys(w)
        ));
        return bad;
    }
    for (term, w) in w {
        let g = &g[term];
        let unit = if w.get("value_ppm").is_some() {
            "ppm"
        } else {
            "arcsec"
        };
        let f = |v: &Value, k: &str| v[format!("{k}_{unit}")].as_f64();
        if g["fixed"] != w["fixed"] {
            bad.push(format!(
                "{name}: {term} fixed {} (pinned {})",
                g["fixed"], w["fixed"]
            ));
        }
        let (gv, wv) = (f(g, "value").unwrap(), f(w, "value").unwrap());
        match (f(g, "std"), f(w, "std")) {
            (Some(gs), Some(ws)) => {
                let dz = (gv - wv).abs() / ws;
                let ds = (gs / ws - 1.0).abs();
                if !(dz <= 1e-9 && ds <= 1e-9) {
                    bad.push(format!(
                        "{name}: {term} {gv} ± {gs} (pinned {wv} ± {ws}: {dz:.1e} σ, σ {ds:.1e} relative)"
                    ));
                }
            }
            (None, None) if gv == wv => {}
            (gs, ws) => bad.push(format!(
                "{name}: {term} {gv} ± {gs:?} (pinned {wv} ± {ws:?})"
            )),
        }
    }
    bad
}

#[test]
fn every_pinned_fit_gives_the_recorded_answers() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let sample = root().join("data/sample-rig-log.csv");
    let mut bad = Vec::new();
    let all = cases();
    assert!(all.len() >= 15, "{} cases", all.len());
    for (name, sim, cal) in &all {
        let log = if sim.is_empty() {
            sample.clone()
        } else {
            let log = dir.join(format!("{name}.csv"));
            let mut args: Vec<&str> = vec!["simulate", "-q"];
            args.extend(sim.iter().map(String::as_str));
            args.extend(["--out", log.to_str().unwrap()]);
            let o = dockcal(dir, &args);
            assert!(o.status.success(), "{name}: {}", stderr(&o));
            log
        };
        let out = dir.join(format!("{name}.json"));
        let mut args: Vec<&str> = vec!["calibrate", "-q", log.to_str().unwrap()];
        args.extend(cal.iter().map(String::as_str));
        args.extend(["--out", out.to_str().unwrap()]);
        let o = dockcal(dir, &args);
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        let want = json(&root().join(format!("tests/data/pinned/{name}.json")));
        bad.extend(differences(name, &json(&out), &want));
    }
    assert!(
        bad.is_empty(),
        "fits moved from their pins:\n{}",
        bad.join("\n")
    );
}

/// The comparison catches a moved estimate, a moved σ and a changed iteration count.
#[test]
fn the_comparison_catches_a_moved_estimate_or_sigma() {
    let want = json(&root().join("tests/data/pinned/sample_terms.json"));
    assert!(differences("same", &want, &want).is_empty());
    let moved = |path: &[&str], by: f64| {
        let mut v = want.clone();
        let mut x = &mut v;
        for p in path {
            x = &mut x[*p];
        }
        *x = Value::from(x.as_f64().unwrap() * (1.0 + by));
        v
    };
    let v = moved(&["parameters", "mount_x", "value_arcsec"], 1e-6);
    assert_eq!(differences("v", &v, &want).len(), 1);
    let s = moved(&["parameters", "scale_phi", "std_ppm"], 1e-8);
    assert_eq!(differences("s", &s, &want).len(), 1);
    let mut i = want.clone();
    i["iterations"] = Value::from(want["iterations"].as_u64().unwrap() + 1);
    assert_eq!(differences("i", &i, &want).len(), 1);
}
