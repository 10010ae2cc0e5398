//! Release-mode benchmarks of dockcal's stages: `cargo bench --bench pipeline [-- NAME]`.
//!
//! Each case prints its wall time (best and median of several runs).
//! Names: model, sweep, compensate (compensate-21 or compensate-41 for one size), dynamics, plan, calibrate-1m, calibrate-terms-1m, calibrate-huber-1m,
//! calibrate-10m (10,000,000 rows, a 750 MB log written to a temp file and removed;
//! only when named).

use dockcal::calibrate::{calibrate, CalibrationSettings, Loss};
use dockcal::io::log::{read_log_rows, write_log, LogOptions};
use dockcal::io::Problem;
use dockcal::model::{arcsec_to_rad, JointAngles, ModelKind, Param, RigParams};
use dockcal::simulate::{simulate, PoseSet, SimulationSpec};
use dockcal::terms::Term;
use std::path::Path;
mod common;

use common::time;
use std::time::Instant;

/// The process' peak resident set (kB, `VmHWM`), where Linux says.
fn peak_rss_kb() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line["VmHWM:".len()..]
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// Resets the peak resident set to the current one (Linux: `5` to `/proc/self/clear_refs`).
fn reset_peak_rss() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

fn problem() -> Problem {
    Problem::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/problems/paper-rig.toml"
    )))
    .unwrap()
}

fn bench_model() {
    let p = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
    let joints: Vec<JointAngles> = (0..100_000)
        .map(|i| JointAngles::from_deg((i % 100) as f64 * 0.1, (i / 1000) as f64 * 0.1, 1.0))
        .collect();
    for m in [ModelKind::Exact, ModelKind::Closed] {
        let d = time(&format!("model {m}: 100k attitudes"), 5, || {
            joints.iter().map(|j| m.attitude(&p, j).yaw).sum::<f64>()
        });
        println!("    {:.1} ns per attitude", d.as_secs_f64() * 1e9 / 1e5);
        let d = time(&format!("model {m}: 100k attitudes + Jacobians"), 5, || {
            joints
                .iter()
                .map(|j| m.attitude_jacobian(&p, j).1.params[(0, 0)])
                .sum::<f64>()
        });
        println!(
            "    {:.1} ns per attitude + Jacobian",
            d.as_secs_f64() * 1e9 / 1e5
        );
    }
}

fn bench_sweep() {
    let pr = problem();
    let t2 = dockcal::io::paper::read_table2(pr.table2.as_ref().unwrap()).unwrap();
    let field = dockcal::analysis::KinematicErrorField::from_table2(&t2).unwrap();
    time("errors: dense sweep 201 x 201, both models", 10, || {
        dockcal::analysis::sweep_envelope(&field, &pr.rig.envelope, 201, pr.rig.tolerance).unwrap()
    });
}

fn bench_calibrate() {
    let pr = problem();
    let dir = std::env::temp_dir().join("dockcal-bench");
    let path = dir.join("log-1m.csv");
    if !path.exists() {
        let spec = SimulationSpec {
            poses: PoseSet::Random { n: 1_000_000 },
            ..Default::default()
        };
        let log = simulate(&spec, &pr.rig.envelope).unwrap();
        write_log(
            &path,
            &["# dockcal bench: 1,000,000 random poses"],
            &log.rows,
        )
        .unwrap();
    }
    let mb = std::fs::metadata(&path).unwrap().len() as f64 / 1e6;
    println!("log: {} ({mb:.1} MB)", path.display());
    let read = time("calibrate-1m: read log (compact rows)", 5, || {
        read_log_rows(&path, LogOptions::default()).unwrap()
    });
    let log = read_log_rows(&path, LogOptions::default()).unwrap();
    let fit = time("calibrate-1m: fit + covariance", 5, || {
        calibrate(&log.rows, &CalibrationSettings::default()).unwrap()
    });
    println!(
        "    read + fit + covariance: {:.3} s",
        (read + fit).as_secs_f64()
    );
    let rep = calibrate(&log.rows, &CalibrationSettings::default()).unwrap();
    println!(
        "    {} iterations, delta1 = {:.4} +- {:.4} arcsec",
        rep.iterations,
        rep.parameters[Param::Delta1].value_arcsec,
        rep.parameters[Param::Delta1].std_arcsec.unwrap()
    );
}

/// 10,000,000 random poses: written to a temporary file (about 750 MB, removed
/// afterwards), read and fitted once, timed per stage.
fn bench_calibrate_10m() {
    let pr = problem();
    let path = std::env::temp_dir().join(format!("dockcal-bench-10m-{}.csv", std::process::id()));
    let t0 = Instant::now();
    let spec = SimulationSpec {
        poses: PoseSet::Random { n: 10_000_000 },
        ..Default::default()
    };
    let log = simulate(&spec, &pr.rig.envelope).unwrap();
    write_log(
        &path,
        &["# dockcal bench: 10,000,000 random poses"],
        &log.rows,
    )
    .unwrap();
    drop(log);
    // From here on the peak is the read's and the fit's, not the simulation's.
    reset_peak_rss();
    let mb = std::fs::metadata(&path).unwrap().len() as f64 / 1e6;
    println!(
        "log: {} ({mb:.0} MB, written in {:.1} s)",
        path.display(),
        t0.elapsed().as_secs_f64()
    );
    let t0 = Instant::now();
    let log = read_log_rows(&path, LogOptions::default());
    let read = t0.elapsed();
    std::fs::remove_file(&path).unwrap();
    let log = log.unwrap();
    let t1 = Instant::now();
    let rep = calibrate(&log.rows, &CalibrationSettings::default()).unwrap();
    let fit = t1.elapsed();
    println!(
        "calibrate-10m: peak RSS of the read and the fit {} MB (target 1000 MB)",
        peak_rss_kb().map_or("?".into(), |kb| format!("{:.0}", kb as f64 * 1024.0 / 1e6))
    );
    println!(
        "calibrate-10m: read {:.2} s + fit, covariance, outlier and lack-of-fit passes {:.2} s = {:.2} s; {} iterations, delta1 = {:.4} +- {:.4} arcsec",
        read.as_secs_f64(),
        fit.as_secs_f64(),
        (read + fit).as_secs_f64(),
        rep.iterations,
        rep.parameters[Param::Delta1].value_arcsec,
        rep.parameters[Param::Delta1].std_arcsec.unwrap()
    );
}

/// The robust fit's outlier pass on a large log with many outliers: it must be
/// linear in the rows (a lookup per residual in the outlier list took 61 s at 320k rows).
/// 1,000,000 random poses of a rig with a tilted instrument (mount_x = 20")
/// and a θ gear scale error (scale_theta = 200 ppm): the five-term fit against
/// `--terms paper,mount,target,scale` on the same rows (issue 9: under 2x),
/// each with the peak resident set it reached.
fn bench_calibrate_terms() {
    let pr = problem();
    let mut extra_terms = [0.0; 7];
    extra_terms[Term::MountX.index() - 5] = Term::MountX.from_unit(20.0);
    extra_terms[Term::ScaleTheta.index() - 5] = Term::ScaleTheta.from_unit(200.0);
    let spec = SimulationSpec {
        poses: PoseSet::Random { n: 1_000_000 },
        extra_terms,
        seed: 9,
        ..Default::default()
    };
    let log = simulate(&spec, &pr.rig.envelope).unwrap();
    let rows = dockcal::rig::LogRows::from(&log.rows[..]);
    drop(log);
    let mut best = Vec::new();
    for terms in ["paper", "paper,mount,target,scale"] {
        let s = CalibrationSettings {
            terms: terms.parse().unwrap(),
            ..Default::default()
        };
        reset_peak_rss();
        let d = time(&format!("calibrate-terms-1m: --terms {terms}"), 3, || {
            calibrate(&rows, &s).unwrap()
        });
        let rep = calibrate(&rows, &s).unwrap();
        println!(
            "    {} iterations, delta1 = {:.4} +- {:.4} arcsec, peak RSS {} MB",
            rep.iterations,
            rep.parameters[Param::Delta1].value_arcsec,
            rep.parameters[Param::Delta1].std_arcsec.unwrap(),
            peak_rss_kb().map_or("?".into(), |k| (k / 1024).to_string())
        );
        best.push(d);
    }
    println!(
        "    every term / paper's five: {:.2}x",
        best[1].as_secs_f64() / best[0].as_secs_f64()
    );
}

fn bench_calibrate_huber() {
    let pr = problem();
    let spec = SimulationSpec {
        poses: PoseSet::Random { n: 1_000_000 },
        outlier_fraction: 0.05,
        outlier_sigma: arcsec_to_rad(60.0),
        seed: 17,
        ..Default::default()
    };
    let log = simulate(&spec, &pr.rig.envelope).unwrap();
    let rows = dockcal::rig::LogRows::from(&log.rows[..]);
    let s = CalibrationSettings {
        loss: Loss::Huber,
        ..Default::default()
    };
    time(
        "calibrate-huber-1m: Huber fit, 5 % outliers of 60\"",
        3,
        || calibrate(&rows, &s).unwrap(),
    );
    let rep = calibrate(&rows, &s).unwrap();
    println!(
        "    {} iterations, {} residuals flagged, {} outlier rows simulated, delta1 = {:.4} +- {:.4} arcsec",
        rep.iterations,
        rep.outliers.len(),
        log.outlier_rows.len(),
        rep.parameters[Param::Delta1].value_arcsec,
        rep.parameters[Param::Delta1].std_arcsec.unwrap()
    );
}

fn bench_compensate(want: &dyn Fn(&str) -> bool) {
    let pr = problem();
    let rig = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
    for (spacing, key, name) in [
        (
            0.5,
            "compensate-21",
            "compensate: 21 x 21 nodes, 41 x 41 points",
        ),
        (
            0.25,
            "compensate-41",
            "compensate: 41 x 41 nodes, 81 x 81 points",
        ),
    ] {
        if !want(key) {
            continue;
        }
        let s = dockcal::compensate::CompensationSettings {
            grid_spacing_deg: spacing,
            ..Default::default()
        };
        time(name, 3, || {
            dockcal::compensate::compensate(&rig, ModelKind::Exact, &pr.rig, &s).unwrap()
        });
        let r = dockcal::compensate::compensate(&rig, ModelKind::Exact, &pr.rig, &s).unwrap();
        println!(
            "    worst {:.4}\" -> {:.6}\" (first stage {:.6}\"), mean {:.6}\"",
            r.worst_before_arcsec,
            r.worst_after_arcsec,
            r.worst_first_stage_arcsec,
            r.mean_after_arcsec
        );
        for sv in &r.solves {
            println!(
                "    {:<10} it {} {:<8} {:>3} Clarabel iterations {:>8.3} s  exact worst {:.6}\" {}",
                sv.stage.name(), sv.iteration, sv.status.name(), sv.clarabel_iterations, sv.solve_time_s, sv.exact_worst_arcsec,
                if sv.accepted { "accepted" } else { "rejected" }
            );
        }
    }
}

fn bench_dynamics() {
    let pr = problem();
    time("dynamics: the 24 groups' captures (rayon)", 5, || {
        dockcal::dynamics::run_groups(&pr.rig, &pr.capture, &|| {}).unwrap()
    });
    let r = dockcal::dynamics::run_groups(&pr.rig, &pr.capture, &|| {}).unwrap();
    let steps: usize = r.iter().map(|g| g.stats.accepted).sum();
    let events: usize = r.iter().map(|g| g.stats.events).sum();
    let complete = r.iter().filter(|g| g.diagnostics.complete()).count();
    println!("    {steps} accepted steps, {events} events over the 24 groups, {complete} complete");
}

/// `dockcal plan`'s work: 24 poses from the 0.5° candidate grid over the paper rig's joint range
/// (12,167 candidates), D and A, by the default method of this build.
fn bench_plan() {
    use dockcal::plan::{plan, Criterion, PaperTerms, PlanRequest};
    let pr = problem();
    let noise = pr
        .instrument_noise
        .unwrap()
        .map(dockcal::model::rad_to_arcsec);
    for c in [Criterion::D, Criterion::A] {
        let req = PlanRequest {
            poses: 24,
            criterion: c,
            noise_arcsec: noise,
            ..Default::default()
        };
        let mut method = None;
        time(
            &format!("plan {c}: 24 poses from 12,167 candidates"),
            5,
            || {
                let p = plan(&PaperTerms::at_zero(), &pr.rig.joint_range, &req, &pr.plan).unwrap();
                method = Some(p.relaxed.method);
                p
            },
        );
        println!("    relaxed by {}", method.unwrap());
    }
}

fn main() {
    let filter: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with('-'))
        .collect();
    let want = |n: &str| filter.is_empty() || filter.iter().any(|f| n.contains(f.as_str()));
    println!("threads: {}", rayon::current_num_threads());
    if want("model") {
        bench_model();
    }
    if want("sweep") {
        bench_sweep();
    }
    if want("compensate") || want("compensate-21") || want("compensate-41") {
        bench_compensate(&want);
    }
    if want("dynamics") {
        bench_dynamics();
    }
    if want("plan") {
        bench_plan();
    }
    if want("calibrate-1m") {
        bench_calibrate();
    }
    if want("calibrate-terms-1m") {
        bench_calibrate_terms();
    }
    if want("calibrate-huber-1m") {
        bench_calibrate_huber();
    }
    // 750 MB on disk and about 1 GB in memory: only when asked for by name.
    if filter.iter().any(|f| f.contains("calibrate-10m")) {
        bench_calibrate_10m();
    }
}
