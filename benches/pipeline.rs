//! Release-mode benchmarks of dockcal's stages: `cargo bench --bench pipeline [-- NAME]`.
//!
//! Each case prints its wall time (best and median of several runs).
//! Names: model, sweep, calibrate-1m.

use dockcal::calibrate::{calibrate, CalibrationSettings};
use dockcal::io::log::{read_log, write_log, LogOptions};
use dockcal::io::Problem;
use dockcal::model::{JointAngles, ModelKind, RigParams};
use dockcal::simulate::{simulate, PoseSet, SimulationSpec};
use std::hint::black_box;
use std::path::Path;
use std::time::{Duration, Instant};

fn time<T>(name: &str, runs: usize, mut f: impl FnMut() -> T) -> Duration {
    let mut t: Vec<Duration> = (0..runs)
        .map(|_| {
            let t0 = Instant::now();
            black_box(f());
            t0.elapsed()
        })
        .collect();
    t.sort();
    println!(
        "{name:<48} best {:>10.3} ms   median {:>10.3} ms   ({runs} runs)",
        t[0].as_secs_f64() * 1e3,
        t[runs / 2].as_secs_f64() * 1e3
    );
    t[0]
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
        dockcal::analysis::sweep_envelope(&field, &pr.envelope, 201, pr.tolerance).unwrap()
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
        let log = simulate(&spec, &pr.envelope).unwrap();
        write_log(
            &path,
            &["# dockcal bench: 1,000,000 random poses"],
            &log.rows,
        )
        .unwrap();
    }
    let mb = std::fs::metadata(&path).unwrap().len() as f64 / 1e6;
    println!("log: {} ({mb:.1} MB)", path.display());
    let read = time("calibrate-1m: read log", 5, || {
        read_log(&path, LogOptions::default()).unwrap()
    });
    let log = read_log(&path, LogOptions::default()).unwrap();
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
        rep.parameters.delta1.value_arcsec,
        rep.parameters.delta1.std_arcsec.unwrap()
    );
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
    if want("calibrate-1m") {
        bench_calibrate();
    }
}
