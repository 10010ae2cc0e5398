// The `simulate_options` fuzz target's body, included by
// fuzz/fuzz_targets/simulate_options.rs and by the stable replay (tests/it/readers.rs).
//
// The input: 8 bytes of counts and flags (pose set, its count, repeats, φ levels, the
// closed form, sigma columns, the seed), 40 bytes of five f64 (the noise per axis and the
// outliers' fraction and size, arcsec), then `--truth` items, one `NAME=VALUE` a line, read
// as `dockcal simulate` reads them (arc-seconds, ppm for scale terms). A recipe that
// `SimulationSpec::validate` accepts is simulated on the paper rig when it has at most
// 600 rows, and its log must then read back through the log reader: `simulate` never
// writes a log that `calibrate` refuses.

/// The paper rig's problem, read once.
fn paper_rig() -> &'static dockcal::io::Problem {
    static P: std::sync::OnceLock<dockcal::io::Problem> = std::sync::OnceLock::new();
    P.get_or_init(|| {
        let p = dockcal::io::builtin::problem_path(std::path::Path::new("paper-rig"));
        dockcal::io::Problem::load(&p).expect("the built-in problem reads")
    })
}

/// The recipe the input gives, or `None` where a `--truth` item does not parse.
fn sim_spec(data: &[u8]) -> Option<dockcal::simulate::SimulationSpec> {
    use dockcal::model::{arcsec_to_rad, ModelKind};
    use dockcal::simulate::{PoseSet, SimulationSpec};
    let (head, rest) = data.split_first_chunk::<48>()?;
    let f = |i: usize| f64::from_le_bytes(head[8 + 8 * i..16 + 8 * i].try_into().unwrap());
    let n = fuzz_count(head[1], head[2]);
    let mut spec = SimulationSpec {
        poses: match head[0] % 3 {
            0 => PoseSet::Grid { n },
            1 => PoseSet::Random { n },
            _ => PoseSet::Groups {
                points: paper_rig().rig.groups.clone(),
            },
        },
        repeats: fuzz_count(head[3], head[4]),
        phi_levels: fuzz_count(head[5], head[6]),
        model: if head[7] & 1 == 1 {
            ModelKind::Closed
        } else {
            ModelKind::Exact
        },
        with_sigmas: head[7] & 2 == 2,
        seed: u64::from(head[7] >> 2),
        noise: [f(0), f(1), f(2)].map(arcsec_to_rad),
        outlier_fraction: f(3),
        outlier_sigma: arcsec_to_rad(f(4)),
        ..Default::default()
    };
    let mut t = spec.truth.to_arcsec();
    for item in std::str::from_utf8(rest).ok()?.lines() {
        let (name, value) = item.split_once('=')?;
        let term = name.trim().parse::<dockcal::terms::Term>().ok()?;
        let v: f64 = value.trim().parse().ok()?;
        match term.param() {
            Some(p) => t[p.index()] = v,
            None => spec.extra_terms[term.index() - 5] = term.from_unit(v),
        }
    }
    spec.truth = dockcal::RigParams::from_array(t.map(arcsec_to_rad));
    Some(spec)
}

pub fn simulate_target(data: &[u8]) {
    use dockcal::simulate::PoseSet;
    let Some(spec) = sim_spec(data) else {
        return;
    };
    if spec.validate().is_err() {
        return;
    }
    let poses = match &spec.poses {
        PoseSet::Grid { n } => n * n * spec.phi_levels,
        PoseSet::Random { n } => *n,
        PoseSet::Groups { points } => points.len(),
        PoseSet::Listed { poses } => poses.len(),
    };
    if poses * spec.repeats > 600 {
        return;
    }
    let log = dockcal::simulate::simulate(&spec, &paper_rig().rig.envelope)
        .unwrap_or_else(|e| panic!("a valid recipe failed: {e}"));
    let text = dockcal::io::log::log_text(&["# fuzz"], &log.rows);
    let opts = dockcal::io::log::LogOptions {
        skip_bad_rows: false,
        force_units: false,
        memory_limit: Some(1 << 30),
    };
    let p = std::path::Path::new("sim.csv");
    if let Err(e) = dockcal::io::log::read_log_reader(p, text.as_bytes(), opts) {
        panic!("simulate wrote a log its reader refuses: {e}");
    }
}
