//! TPOINT import and the real-data check (`tests/data/tpoint/`): `dockcal import tpoint`
//! end to end (the log and problem file read back; malformed files refused with their
//! line, nothing written), and a fit of IH, ID, CH, NP, MA, ME through the exact chain
//! on both real files beside celestial-pointing's own fit (`peer-fit.json`).
//!
//! The fit here is a plain Gauss–Newton loop written in this test over
//! `chain::PointingRows` (the row model a fit engine takes), not a second fit engine
//! in the library.

use crate::common::{assert_fails, dockcal, root, stderr};
use dockcal::chain::tpoint::TpointTerm;
use dockcal::chain::{Chain, ChainValues, PointingRows};
use dockcal::io::chain::{read_pointing_log, ChainProblem, PointingRow};
use dockcal::io::pointing::PointingCalibrationFile;
use dockcal::model::{rad_to_arcsec, wrap_pi};
use nalgebra::{DMatrix, DVector};

const FILES: [&str; 2] = ["cgx-l-data.dat", "gem-28.dat"];

fn data(file: &str) -> std::path::PathBuf {
    root().join("tests/data/tpoint").join(file)
}

/// Imports `file` into a scratch folder and reads the log back.
fn imported(file: &str) -> (tempfile::TempDir, Vec<PointingRow>) {
    let dir = tempfile::tempdir().unwrap();
    let src = data(file);
    let o = dockcal(
        dir.path(),
        &[
            "import",
            "tpoint",
            src.to_str().unwrap(),
            "--out",
            "log.csv",
            "--problem-out",
            "mount.toml",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let p = ChainProblem::load(&dir.path().join("mount.toml")).unwrap();
    assert_eq!(p.chain, Chain::german_equatorial());
    let names: Vec<&str> = p.terms.iter().map(|t| t.name.as_str()).collect();
    assert_eq!(names, TpointTerm::NAMES);
    let rows = read_pointing_log(&dir.path().join("log.csv"), &p.chain).unwrap();
    (dir, rows)
}

fn peer() -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(data("peer-fit.json")).unwrap()).unwrap()
}

fn peer_file<'a>(p: &'a serde_json::Value, file: &str) -> &'a serde_json::Value {
    p["files"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["file"] == file)
        .unwrap()
}

/// A fit: the six TPOINT coefficients and their σ (arcsec), and the sky RMS (arcsec).
#[derive(Debug)]
struct Fit {
    coef: [f64; 6],
    sigma: [f64; 6],
    rms: f64,
}

/// Least squares of `rows` (residual, Jacobian row) pairs: the step, σ and the RMS
/// (√(Σ r²/N), N observations = rows / 2, as the peer's sky RMS).
fn solve(rows: &[(f64, Vec<f64>)], m: usize) -> (DVector<f64>, Vec<f64>, f64) {
    let a = DMatrix::from_fn(rows.len(), m, |r, k| rows[r].1[k]);
    let b = DVector::from_iterator(rows.len(), rows.iter().map(|r| r.0));
    let ata = a.transpose() * &a;
    let step = ata.clone().cholesky().unwrap().solve(&(a.transpose() * &b));
    let res = &b - &a * &step;
    let s2 = res.norm_squared() / (rows.len() - m) as f64;
    let inv = ata.try_inverse().unwrap();
    let sigma = (0..m).map(|k| (s2 * inv[(k, k)]).sqrt()).collect();
    (
        step,
        sigma,
        (res.norm_squared() / (rows.len() / 2) as f64).sqrt(),
    )
}

/// Gauss–Newton through the exact chain, from zero, on the sky residuals, each
/// component weighted by `w`; also the residual sums of squares per component.
fn exact_fit(log: &[PointingRow], w: [f64; 2]) -> (Fit, ChainValues, [f64; 2]) {
    let c = Chain::german_equatorial();
    let (idx, sign): (Vec<usize>, Vec<f64>) = TpointTerm::ALL
        .iter()
        .map(|t| (c.index_of(t.chain_term().0).unwrap(), t.chain_term().1))
        .unzip();
    let model = PointingRows::new(c.clone(), idx, ChainValues::zero(&c)).unwrap();
    let mut x = DVector::zeros(6);
    let mut last = (Vec::new(), 0.0, [0.0; 2]);
    for iteration in 0.. {
        assert!(iteration < 50, "Gauss–Newton did not converge");
        let p = model.prepare(x.as_slice()).unwrap();
        let (mut rows, mut rss) = (Vec::new(), [0.0; 2]);
        for r in log {
            let (res, jac) = model
                .sky_residual_jacobian(&p, &r.commanded, r.measured)
                .unwrap();
            for (k, res) in res.into_iter().enumerate() {
                rss[k] += res * res;
                let sw = w[k].sqrt();
                rows.push((res * sw, jac.row(k).iter().map(|x| x * sw).collect()));
            }
        }
        let (step, sigma, _) = solve(&rows, 6);
        // The RMS at the current point (before the step).
        let rms = ((rss[0] + rss[1]) / log.len() as f64).sqrt();
        last = (sigma, rms, rss);
        x += &step;
        if step.amax() < 1e-13 {
            break;
        }
    }
    let coef = std::array::from_fn(|k| rad_to_arcsec(x[k] * sign[k]));
    let sigma = std::array::from_fn(|k| rad_to_arcsec(last.0[k]));
    (
        Fit {
            coef,
            sigma,
            rms: rad_to_arcsec(last.1),
        },
        model.values(x.as_slice()),
        last.2,
    )
}

/// The engine's schedule written out with [`exact_fit`]: equal weights, then each
/// component weighted by 1/its residual variance RSS/(n − k/2), fitted again.
fn two_stage_fit(log: &[PointingRow]) -> (Fit, [f64; 2]) {
    let (_, _, rss) = exact_fit(log, [1.0, 1.0]);
    let dof = log.len() as f64 - 6.0 / 2.0;
    let w = rss.map(|r| dof / r);
    (exact_fit(log, w).0, w)
}

/// celestial-pointing's linear fit, written here: encoder − true ≈ Σ c·column at the
/// catalogue place, weights cos²δ on the HA rows. `offsets[i]` = (Δh, Δδ) of row i.
fn linear_fit(log: &[PointingRow], offsets: &[[f64; 2]]) -> Fit {
    linear_fit_at(log, offsets, |r| r.measured)
}

/// [`linear_fit`] with the columns and weights evaluated at the place `at` gives.
fn linear_fit_at(
    log: &[PointingRow],
    offsets: &[[f64; 2]],
    at: impl Fn(&PointingRow) -> [f64; 2],
) -> Fit {
    let mut rows = Vec::new();
    for (r, d) in log.iter().zip(offsets) {
        let [h, dec] = at(r);
        let p = if r.commanded[1].abs() > std::f64::consts::FRAC_PI_2 {
            -1.0
        } else {
            1.0
        };
        let cols: Vec<[f64; 2]> = TpointTerm::ALL
            .iter()
            .map(|t| t.column(h, dec, p))
            .collect();
        rows.push((
            d[0] * dec.cos(),
            cols.iter().map(|c| c[0] * dec.cos()).collect(),
        ));
        rows.push((d[1], cols.iter().map(|c| c[1]).collect()));
    }
    let (c, sigma, rms) = solve(&rows, 6);
    Fit {
        coef: std::array::from_fn(|k| rad_to_arcsec(c[k])),
        sigma: std::array::from_fn(|k| rad_to_arcsec(sigma[k])),
        rms: rad_to_arcsec(rms),
    }
}

/// encoder − true of each row, the "true" place given by `truth` (the catalogue, or a model's).
fn offsets(log: &[PointingRow], truth: impl Fn(&PointingRow) -> [f64; 2]) -> Vec<[f64; 2]> {
    let c = Chain::german_equatorial();
    let ideal = c.prepare(&ChainValues::zero(&c)).unwrap();
    log.iter()
        .map(|r| {
            let enc = ideal.pointing(&r.commanded).unwrap();
            let t = truth(r);
            [wrap_pi(enc[0] - t[0]), enc[1] - t[1]]
        })
        .collect()
}

#[test]
fn import_writes_a_log_and_problem_that_read_back() {
    for (file, n) in FILES.iter().zip([148, 454]) {
        let (_dir, rows) = imported(file);
        assert_eq!(rows.len(), n);
        let through_pole = rows
            .iter()
            .filter(|r| r.commanded[1].abs() > std::f64::consts::FRAC_PI_2)
            .count();
        let peer = peer();
        assert_eq!(
            through_pole as u64,
            peer_file(&peer, file)["pier_side"]["west"]
                .as_u64()
                .unwrap()
        );
    }
}

#[test]
fn the_shipped_example_is_a_fresh_import() {
    let (_dir, fresh) = imported("cgx-l-data.dat");
    let dir = root().join("data/mount");
    let p = ChainProblem::load(&dir.join("cgx-l.toml")).unwrap();
    assert_eq!(p.chain, Chain::german_equatorial());
    assert_eq!(
        read_pointing_log(&dir.join("cgx-l-log.csv"), &p.chain).unwrap(),
        fresh
    );
}

#[test]
fn the_linear_fit_here_reproduces_the_peers_own_figures() {
    // The harness itself: celestial-pointing's model written in this test, on the imported
    // log, gives the peer's coefficients, σ and RMS.
    let peer = peer();
    for file in FILES {
        let (_dir, log) = imported(file);
        let fit = linear_fit(&log, &offsets(&log, |r| r.measured));
        let pf = peer_file(&peer, file);
        for (k, t) in TpointTerm::ALL.iter().enumerate() {
            let (c, s) = (
                pf["coefficients_arcsec"][t.name()].as_f64().unwrap(),
                pf["sigma_arcsec"][t.name()].as_f64().unwrap(),
            );
            assert!(
                (fit.coef[k] - c).abs() < 1e-3,
                "{file} {t}: {} vs peer {c}",
                fit.coef[k]
            );
            assert!(
                (fit.sigma[k] - s).abs() < 1e-3 * s,
                "{file} {t}: σ {} vs peer {s}",
                fit.sigma[k]
            );
        }
        let rms = pf["sky_rms_arcsec"].as_f64().unwrap();
        assert!(
            (fit.rms - rms).abs() < 1e-6 * rms,
            "{file}: rms {} vs {rms}",
            fit.rms
        );
    }
}

#[test]
fn exact_chain_fit_of_the_real_files_beside_the_peer() {
    let peer = peer();
    for file in FILES {
        let (_dir, log) = imported(file);
        let (dock, values, _) = exact_fit(&log, [1.0, 1.0]);
        let pf = peer_file(&peer, file);
        let peer_rms = pf["sky_rms_arcsec"].as_f64().unwrap();
        // The peer's procedure applied to the exact chain's own predictions: what a mount that
        // is exactly dockcal's fit would make the first-order model report.
        let c = Chain::german_equatorial();
        let fitted = c.prepare(&values).unwrap();
        let echo = linear_fit(
            &log,
            &offsets(&log, |r| fitted.pointing(&r.commanded).unwrap()),
        );
        eprintln!(
            "{file}: term  dockcal ± σ  |  peer ± σ  |  peer's model on dockcal's chain (arcsec)"
        );
        for (k, t) in TpointTerm::ALL.iter().enumerate() {
            let (pc, ps) = (
                pf["coefficients_arcsec"][t.name()].as_f64().unwrap(),
                pf["sigma_arcsec"][t.name()].as_f64().unwrap(),
            );
            eprintln!(
                "  {t}: {:>10.1} ± {:>5.1} | {pc:>10.1} ± {ps:>5.1} | {:>10.1}",
                dock.coef[k], dock.sigma[k], echo.coef[k]
            );
            // Every coefficient within the larger σ of the two; and the peer's own procedure
            // applied to a mount that is exactly dockcal's fit reports the peer's figures
            // (within a quarter of its σ): the differences are the first-order model's.
            let bound = ps.max(dock.sigma[k]);
            assert!(
                (dock.coef[k] - pc).abs() <= bound,
                "{file} {t}: dockcal {} peer {pc}",
                dock.coef[k]
            );
            assert!(
                (echo.coef[k] - pc).abs() <= 0.25 * ps,
                "{file} {t}: echo {} peer {pc}",
                echo.coef[k]
            );
        }
        let ideal = c.prepare(&ChainValues::zero(&c)).unwrap();
        let at_encoder = linear_fit_at(&log, &offsets(&log, |r| r.measured), |r| {
            ideal.pointing(&r.commanded).unwrap()
        });
        eprintln!("  sky RMS: dockcal {:.1}″, peer {peer_rms:.1}″, peer's model at the encoder place {:.1}″", dock.rms, at_encoder.rms);
        // Measured, not the "no worse": the exact chain's RMS is 0.9 % (cgx-l) and
        // 0.3 % (gem-28) above the first-order model's; both leave 250-560″ unmodelled, and
        // the first-order model itself moves by 12 % on cgx-l when its columns are taken at
        // the encoder place instead of the true place (README, "Other rigs").
        assert!(
            dock.rms <= 1.01 * peer_rms,
            "{file}: exact chain RMS {} vs peer {peer_rms}",
            dock.rms
        );
    }
}

/// The text with field `field` of line `line` (0-based) replaced.
fn with_field(lines: &[&str], line: usize, field: usize, value: &str) -> String {
    let mut out: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
    let mut f: Vec<&str> = lines[line].split_whitespace().collect();
    f[field] = value;
    out[line] = f.join(" ");
    out.join("\n")
}

#[test]
fn malformed_tpoint_files_are_refused_with_their_line_and_nothing_written() {
    let text = std::fs::read_to_string(data("gem-28.dat")).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let dir = tempfile::tempdir().unwrap();
    let cases: Vec<(String, String, Vec<&str>)> = vec![
        // A truncated observation (its last field cut).
        (
            "truncated.dat".into(),
            lines[..12]
                .iter()
                .chain(&[lines[12].trim_end().rsplit_once(' ').unwrap().0])
                .copied()
                .collect::<Vec<_>>()
                .join("\n"),
            vec!["truncated.dat:13:", "truncated"],
        ),
        (
            "unknown.dat".into(),
            text.replacen(":EQUAT", ":FORK", 1),
            vec!["unknown.dat:", "unknown option or mount type `:FORK`"],
        ),
        (
            "altaz.dat".into(),
            lines[..10].join("\n").replacen(":EQUAT", ":ALTAZ", 1),
            vec!["altaz.dat:6:", ":ALTAZ files are not imported"],
        ),
        (
            "range.dat".into(),
            with_field(&lines, 10, 3, "+95"),
            vec!["range.dat:11:", "out of range"],
        ),
    ];
    for (name, body, needles) in cases {
        let input = dir.path().join(&name);
        std::fs::write(&input, body).unwrap();
        let out = tempfile::tempdir().unwrap();
        let o = dockcal(
            out.path(),
            &[
                "import",
                "tpoint",
                input.to_str().unwrap(),
                "--out",
                "log.csv",
                "--problem-out",
                "m.toml",
            ],
        );
        assert_fails(&o, 2, &needles, out.path());
    }
    // The log may not replace its input.
    let input = dir.path().join("in.dat");
    std::fs::write(&input, &text).unwrap();
    let o = dockcal(
        dir.path(),
        &["import", "tpoint", "in.dat", "--out", "in.dat"],
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert_eq!(std::fs::read_to_string(&input).unwrap(), text);
}

/// `dockcal calibrate` of an imported log with the problem file the import wrote: the
/// calibration file read back.
fn engine_fit(dir: &std::path::Path, extra: &[&str]) -> PointingCalibrationFile {
    let mut args = vec![
        "calibrate",
        "log.csv",
        "--problem",
        "mount.toml",
        "-o",
        "cal.json",
    ];
    args.extend(extra);
    let o = dockcal(dir, &args);
    assert!(o.status.success(), "{}", stderr(&o));
    let path = dir.join("cal.json");
    PointingCalibrationFile::parse(&path, &std::fs::read_to_string(&path).unwrap()).unwrap()
}

#[test]
fn the_engine_fits_the_real_files_as_the_gauss_newton_written_here() {
    // The one engine (LM, plain stage then the components re-weighted by their residual
    // variances) against the same estimator written in this test as plain Gauss–Newton.
    for file in FILES {
        let (dir, log) = imported(file);
        let cal = engine_fit(dir.path(), &["--residuals", "res.csv"]);
        let (gn, w) = two_stage_fit(&log);
        assert_eq!(cal.rows, log.len());
        for (k, t) in TpointTerm::ALL.iter().enumerate() {
            let e = cal
                .estimates
                .iter()
                .find(|e| e.tpoint.as_deref() == Some(t.name()))
                .unwrap();
            let coef = e.value * e.tpoint_sign.unwrap();
            // Within 1e-6 σ: the engine's LM stops at its step tolerance.
            assert!(
                (coef - gn.coef[k]).abs() < 1e-6 * gn.sigma[k],
                "{file} {t}: engine {coef} vs Gauss–Newton {}",
                gn.coef[k]
            );
            assert!(
                (e.sigma - gn.sigma[k]).abs() < 1e-6 * gn.sigma[k],
                "{file} {t}: σ {} vs {}",
                e.sigma,
                gn.sigma[k]
            );
        }
        let noise = [cal.noise_sky_longitude_arcsec, cal.noise_latitude_arcsec];
        for c in 0..2 {
            let expect = rad_to_arcsec(1.0 / w[c].sqrt());
            assert!(
                (noise[c] - expect).abs() < 1e-6 * expect,
                "{file}: noise {noise:?}"
            );
        }
        assert!((cal.sky_rms_arcsec - gn.rms).abs() < 1e-6 * gn.rms);
        let res = std::fs::read_to_string(dir.path().join("res.csv")).unwrap();
        assert_eq!(res.lines().count(), log.len() + 1);
    }
}

#[test]
fn terms_auto_on_a_real_file_keeps_the_chains_aliases_apart() {
    let (dir, _log) = imported("cgx-l-data.dat");
    let cal = engine_fit(dir.path(), &["--terms", "auto"]);
    let names: Vec<&str> = cal.estimates.iter().map(|e| e.name.as_str()).collect();
    // The HA zero and the base's turn about the pole are one term of the chain: never both.
    assert!(
        names.contains(&"ha_bias") && !names.contains(&"base_z"),
        "{names:?}"
    );
    assert_eq!(cal.terms_chosen, "auto");
    // Every chosen term beyond the biases was significant; every one left out is tested.
    assert!(names.len() >= 2 && cal.score_tests.len() + names.len() <= 14);
}

#[test]
fn a_pointing_calibration_refuses_bad_chains_logs_and_options_with_nothing_written() {
    let problem = std::fs::read_to_string(root().join("problems/german-equatorial.toml")).unwrap();
    let log_path = root().join("data/mount/cgx-l-log.csv");
    let log = std::fs::read_to_string(&log_path).unwrap();
    let line_of = |text: &str, needle: &str| text[..text.find(needle).unwrap()].lines().count() + 1;
    let parallel = problem
        .replace("axis = [0, -1, 0]", "axis = [0, 0, -1]")
        .replace("[[0, 0, 1], [1, 0, 0]]", "[[1, 0, 0], [0, 1, 0]]");
    let first_row = log.lines().position(|l| l.starts_with("103.53")).unwrap();
    let out_of_range = log.replacen("103.5326970833,109.33", "103.5326970833,189.33", 1);
    // (what, problem text, log text, what stderr names, extra arguments)
    type Case<'a> = (&'a str, String, String, Vec<String>, Vec<&'a str>);
    let cases: Vec<Case> = vec![
        (
            "parallel axes",
            parallel.clone(),
            log.clone(),
            vec![
                format!(
                    "p.toml:{}:",
                    parallel[..parallel.rfind("axis = [0, 0, -1]").unwrap()]
                        .lines()
                        .count()
                        + 1
                ),
                "parallel axes".into(),
            ],
            vec![],
        ),
        (
            "non-unit axis",
            problem.replace("axis = [0, -1, 0]", "axis = [0, -1, 1]"),
            log.clone(),
            vec![
                format!("p.toml:{}:", line_of(&problem, "axis = [0, -1, 0]")),
                "not a unit vector".into(),
            ],
            vec![],
        ),
        (
            "a term the chain cannot express",
            problem.replace("\"NP\", \"MA\"", "\"NP\", \"TF\""),
            log.clone(),
            vec!["rig.terms".into(), "cannot be expressed".into()],
            vec![],
        ),
        (
            "a position out of range",
            problem.clone(),
            out_of_range,
            vec![format!("log.csv:{}:", first_row + 1), "dec_cmd_deg".into()],
            vec![],
        ),
        (
            "an option the pointing fit does not take",
            problem.clone(),
            log.clone(),
            vec!["--loss (robust) is not supported for a pointing log".into()],
            vec!["--loss", "huber"],
        ),
        (
            "a term named twice on the command line",
            problem.clone(),
            log.clone(),
            vec!["--terms `IH`: named twice".into()],
            vec!["--terms", "ha_bias,IH"],
        ),
    ];
    for (what, p, l, needles, extra) in cases {
        let input = tempfile::tempdir().unwrap();
        std::fs::write(input.path().join("p.toml"), p).unwrap();
        std::fs::write(input.path().join("log.csv"), l).unwrap();
        let out = tempfile::tempdir().unwrap();
        let (pp, lp) = (input.path().join("p.toml"), input.path().join("log.csv"));
        let mut args = vec![
            "calibrate",
            lp.to_str().unwrap(),
            "--problem",
            pp.to_str().unwrap(),
        ];
        args.extend(["-o", "cal.json", "--residuals", "res.csv"]);
        args.extend(extra);
        let o = dockcal(out.path(), &args);
        let needles: Vec<&str> = needles.iter().map(String::as_str).collect();
        eprintln!("{what}: {}", stderr(&o).trim());
        assert_fails(&o, 2, &needles, out.path());
    }
}

#[test]
fn run_and_plan_refuse_a_mounts_problem_file_by_name_with_nothing_written() {
    let problem = root().join("problems/german-equatorial.toml");
    let log = root().join("data/mount/cgx-l-log.csv");
    let (p, l) = (problem.to_str().unwrap(), log.to_str().unwrap());
    for (args, command) in [
        (vec!["run", l, "--problem", p, "-o", "out"], "dockcal run"),
        (vec!["plan", "--problem", p], "dockcal plan"),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let o = dockcal(dir.path(), &args);
        let needle = format!("`{command}` does not take one yet");
        assert_fails(&o, 2, &["german-equatorial.toml", &needle], dir.path());
    }
}

/// A pointing log that cannot determine its terms (two poses repeated: 4 numbers for
/// six terms; one declination only) is refused with exit 3 naming the terms, nothing
/// written, never a fit with σ = 0; `--record` of a pointing log is refused, not ignored.
#[test]
fn an_undetermined_pointing_log_is_refused_not_given_zero_sigmas() {
    let (tmp, _) = imported("cgx-l-data.dat");
    let dir = tmp.path();
    let text = std::fs::read_to_string(dir.join("log.csv")).unwrap();
    let mut lines = text.lines().filter(|l| !l.starts_with('#'));
    let header = lines.next().unwrap();
    let poses: Vec<&str> = lines.take(2).collect();
    let repeated: String = std::iter::once(header)
        .chain((0..10).flat_map(|_| poses.iter().copied()))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(dir.join("two.csv"), repeated).unwrap();
    let args = [
        "calibrate",
        "two.csv",
        "--problem",
        "mount.toml",
        "-o",
        "two.json",
    ];
    let o = dockcal(dir, &args);
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    assert!(stderr(&o).contains("cannot determine"), "{}", stderr(&o));
    assert!(!dir.join("two.json").exists());
    let o = dockcal(
        dir,
        &[
            "calibrate",
            "log.csv",
            "--problem",
            "mount.toml",
            "-o",
            "r.json",
            "--record",
        ],
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--record"), "{}", stderr(&o));
    assert!(!dir.join("r.json").exists() && !dir.join("dockcal.db").exists());
}
