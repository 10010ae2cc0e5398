//! The term library through the real binary: `simulate --truth` with every
//! term, `calibrate --terms`, the default fit's warning, `--fix` in ppm, the
//! closed form's refusal, `[rig] reference`, and `compensate` taking the joints'
//! scale errors and, under `reference = "instrument"`, the instrument's mounting
//! (with a 3-D table: tests/it/compensate_3d.rs).

use crate::common;
use common::{assert_fails, dockcal, stderr, walk, write_problem};
use serde_json::Value;
use std::path::Path;

const TRUTH: &str = "delta1=24,delta2=-17.5,bias_psi=22,bias_theta=-15,bias_phi=12";

/// An 11 × 11 × 3-φ log with 1″ noise of the truth plus `extra`; returns its path.
fn simulate(dir: &Path, name: &str, extra: &str) -> String {
    let out = dir.join(format!("{name}.csv"));
    let truth = format!("{TRUTH},{extra}");
    let o = dockcal(
        dir,
        &[
            "simulate",
            "--problem",
            common::root()
                .join("problems/paper-rig.toml")
                .to_str()
                .unwrap(),
            "--phi-levels",
            "3",
            "--truth",
            &truth,
            "--seed",
            "3",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    out.display().to_string()
}

fn json(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn calibrate(dir: &Path, log: &str, out: &str, more: &[&str]) -> std::process::Output {
    let mut args = vec!["calibrate", log, "--out", out];
    args.extend_from_slice(more);
    dockcal(dir, &args)
}

#[test]
fn simulate_takes_every_term_and_the_truth_json_lists_them() {
    let tmp = tempfile::tempdir().unwrap();
    let log = simulate(tmp.path(), "s", "mount_x=20,scale_theta=200");
    let t = json(&tmp.path().join("s.truth.json"));
    assert_eq!(t["n_rows"], 363);
    assert_eq!(t["parameters"]["delta1"]["value_arcsec"], 24.0);
    assert_eq!(t["extra_parameters"]["mount_x"]["value_arcsec"], 20.0);
    assert!(
        (t["extra_parameters"]["scale_theta"]["value_ppm"]
            .as_f64()
            .unwrap()
            - 200.0)
            .abs()
            < 1e-9
    );
    assert_eq!(t["extra_parameters"]["target_y"]["value_arcsec"], 0.0);
    let text = std::fs::read_to_string(&log).unwrap();
    let header = text.lines().nth(1).unwrap();
    assert!(
        header.contains("mount_x=20")
            && header.contains("scale_theta=200")
            && header.contains("scale terms ppm"),
        "{header}"
    );
    let paper = common::root().join("problems/paper-rig.toml");
    let o = dockcal(
        tmp.path(),
        &[
            "simulate",
            "--problem",
            paper.to_str().unwrap(),
            "--truth",
            "mount_z=1",
            "--out",
            "x.csv",
        ],
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("unknown parameter `mount_z`"),
        "{}",
        stderr(&o)
    );
    let o = dockcal(
        tmp.path(),
        &[
            "simulate",
            "--problem",
            common::root()
                .join("problems/paper-rig.toml")
                .to_str()
                .unwrap(),
            "--model",
            "closed",
            "--truth",
            "scale_psi=5",
            "--out",
            "x.csv",
        ],
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--model exact"), "{}", stderr(&o));
}

#[test]
fn the_default_fit_warns_and_auto_finds_the_mount() {
    let tmp = tempfile::tempdir().unwrap();
    let log = simulate(tmp.path(), "m", "mount_x=20,mount_y=-15");
    let cal = tmp.path().join("c.json");
    let o = calibrate(tmp.path(), &log, cal.to_str().unwrap(), &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stderr(&o);
    assert!(
        out.contains("warning: ") && out.contains("rerun with --terms paper,mount"),
        "{out}"
    );
    let j = json(&cal);
    assert!(j["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .any(|w| w.as_str().unwrap().contains("--terms paper,mount")));
    assert!(
        j["parameters"].get("mount_x").is_none(),
        "{}",
        j["parameters"]
    );

    let auto = tmp.path().join("a.json");
    let o = calibrate(
        tmp.path(),
        &log,
        auto.to_str().unwrap(),
        &["--terms", "auto"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let j = json(&auto);
    assert_eq!(
        j["terms"]["families"],
        serde_json::json!(["paper", "mount"])
    );
    assert_eq!(j["terms"]["selection"], "bic");
    let cands = j["terms"]["candidates"].as_array().unwrap();
    assert_eq!(cands.len(), 3);
    for c in cands {
        assert!(
            c["delta_bic"].is_number() && c["lr_statistic"].is_number(),
            "{c}"
        );
    }
    for (name, truth) in [
        ("mount_x", 20.0),
        ("mount_y", -15.0),
        ("delta1", 24.0),
        ("bias_theta", -15.0),
    ] {
        let p = &j["parameters"][name];
        let (v, s) = (
            p["value_arcsec"].as_f64().unwrap(),
            p["std_arcsec"].as_f64().unwrap(),
        );
        assert!(((v - truth) / s).abs() < 3.5, "{name}: {v} ± {s}");
    }
    // The JSON reads back, to the same JSON.
    let text = std::fs::read_to_string(&auto).unwrap();
    let file = dockcal::io::results::CalibrationFile::from_text(&auto, &text).unwrap();
    assert_eq!(file.to_json(), text);
    assert!(
        file.provenance.is_some(),
        "calibration.json carries its provenance"
    );
    let back = file.report;
    assert!(back
        .parameters
        .extra(dockcal::terms::Term::MountX)
        .is_some());
}

#[test]
fn fix_takes_ppm_for_scale_terms_and_bad_terms_are_usage_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let log = simulate(tmp.path(), "k", "scale_theta=200");
    let cal = tmp.path().join("c.json");
    let o = calibrate(
        tmp.path(),
        &log,
        cal.to_str().unwrap(),
        &[
            "--terms",
            "scale",
            "--fix",
            "scale_theta=200ppm",
            "--fix",
            "scale_psi=0",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let j = json(&cal);
    assert_eq!(j["parameters"]["scale_theta"]["fixed"], true);
    assert!(
        (j["parameters"]["scale_theta"]["value_ppm"]
            .as_f64()
            .unwrap()
            - 200.0)
            .abs()
            < 1e-9
    );
    assert!(j["parameters"]["scale_phi"]["std_ppm"].is_number());
    assert!(j["parameters"]["scale_theta"]["std_ppm"].is_null());
    let bad = tmp.path().join("bad");
    std::fs::create_dir(&bad).unwrap();
    let b = bad.join("c.json");
    for (args, needle) in [
        (&["--terms", "paper,tilt"][..], "--terms `paper,tilt`: unknown term family `tilt` (expected paper, mount, target, scale)"),
        (&["--terms", "scale", "--model", "closed"][..], "--model closed fits the paper's five terms only"),
        (&["--fix", "scale_phi=abc"][..], "--fix scale_phi: `abc` is not a number (ppm)"),
        (&["--fix", "mount_q=1"][..], "unknown parameter `mount_q`"),
    ] {
        let o = calibrate(tmp.path(), &log, b.to_str().unwrap(), args);
        assert_fails(&o, 2, &[needle], &bad);
    }
}

#[test]
fn compensate_takes_the_rig_error_terms_of_either_reference() {
    let tmp = tempfile::tempdir().unwrap();
    // A 2.5° grid (5 × 5 nodes, × 3 φ nodes for the 3-D table): what is checked here is
    // which terms each reference compensates and the table's form, not its resolution.
    let coarse = |t: String| {
        let edited = t.replace("grid_spacing_deg = 0.5 ", "grid_spacing_deg = 2.5 ");
        assert_ne!(edited, t, "the paper-rig problem sets grid_spacing_deg");
        edited
    };
    let rig = write_problem(tmp.path(), "rig.toml", coarse);
    let inst = write_problem(tmp.path(), "inst.toml", |t| {
        coarse(t).replace(
            "name = \"paper-rig\"\n",
            "name = \"paper-rig\"\nreference = \"instrument\"\n",
        )
    });
    let compensate = |cal: &Path, problem: &Path, out: &Path| {
        dockcal(
            tmp.path(),
            &[
                "compensate",
                cal.to_str().unwrap(),
                "--problem",
                problem.to_str().unwrap(),
                "--out",
                out.join("t.csv").to_str().unwrap(),
            ],
        )
    };
    // A scale error: a rig error under either reference, and the table compensates it
    // (tests/it/compensate_terms.rs checks the cut on the true rig).
    let log = simulate(tmp.path(), "k", "scale_theta=200");
    let cal = tmp.path().join("k.json");
    let o = calibrate(
        tmp.path(),
        &log,
        cal.to_str().unwrap(),
        &["--terms", "auto", "--problem", rig.to_str().unwrap()],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(json(&cal)["terms"]["reference"], "rig");
    let out = tmp.path().join("k-out");
    let o = compensate(&cal, &rig, &out);
    assert!(o.status.success(), "{}", stderr(&o));

    // The instrument's mounting: removed under reference = "rig", a rig error under "instrument".
    let log = simulate(tmp.path(), "m", "mount_x=20,mount_y=-15");
    let cal = tmp.path().join("m.json");
    let o = calibrate(
        tmp.path(),
        &log,
        cal.to_str().unwrap(),
        &[
            "--terms",
            "paper,mount",
            "--problem",
            inst.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(json(&cal)["terms"]["reference"], "instrument");
    let out = tmp.path().join("m-inst");
    let o = compensate(&cal, &inst, &out);
    assert!(o.status.success(), "{}", stderr(&o));
    let head = std::fs::read_to_string(out.join("t.csv")).unwrap();
    assert!(
        head.contains("\npsi_deg,theta_deg,phi_deg,dpsi_deg,dtheta_deg,dphi_deg,"),
        "a 3-D table"
    );
    assert!(!out.join("t.phi.csv").exists());
    let out = tmp.path().join("m-rig");
    let o = compensate(&cal, &rig, &out);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!walk(&out).is_empty());
}
