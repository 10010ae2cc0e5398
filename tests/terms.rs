//! The term library in the fit: `--terms auto` finds the families a rig has,
//! the estimates are honest (within 3.5σ; Monte Carlo against the Cramér–Rao
//! bound), the score test warns of a family a paper-terms fit left out, and
//! the aliased terms (tilts of the θ and φ axes) are combinations of these.

use dockcal::calibrate::{calibrate, CalibrationReport, CalibrationSettings};
use dockcal::model::{arcsec_to_rad, rot_axis, rot_x, rot_y, rot_z, JointAngles, Param, RigParams};
use dockcal::rig::Measurement;
use dockcal::terms::{
    measured_attitude, measured_attitude_jacobian, Term, TermChoice, TermFamily, TermSet,
    TermValues,
};
use nalgebra::{DMatrix, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// The truth: δ₁ = 24, δ₂ = −17.5, Δψ = 22, Δθ = −15, Δφ = 12″.
fn paper_truth() -> TermValues {
    TermValues::from_rig(&RigParams::from_arcsec(24.0, -17.5, 22.0, -15.0, 12.0))
}

/// The 11 × 11 × 3-φ grid over the paper's 0–10° envelope.
fn grid() -> Vec<JointAngles> {
    let mut out = Vec::new();
    for k in 0..3 {
        for i in 0..11 {
            for j in 0..11 {
                out.push(JointAngles::from_deg(i as f64, j as f64, 5.0 * k as f64));
            }
        }
    }
    out
}

/// A log of the measured chain at `truth`, with `noise` arcsec of Gaussian noise.
fn log(truth: &TermValues, noise: f64, seed: u64) -> Vec<Measurement> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = Normal::new(0.0, arcsec_to_rad(noise)).unwrap();
    grid()
        .into_iter()
        .enumerate()
        .map(|(i, cmd)| {
            let mut att = measured_attitude(truth, &cmd);
            att.yaw += n.sample(&mut rng);
            att.roll += n.sample(&mut rng);
            att.pitch += n.sample(&mut rng);
            Measurement {
                line: i + 2,
                cmd,
                att,
                sigma: None,
            }
        })
        .collect()
}

fn with(mut v: TermValues, terms: &[(Term, f64)]) -> TermValues {
    for (t, x) in terms {
        v.set(*t, t.from_unit(*x));
    }
    v
}

/// The cases: instrument tilt Rx(20″)·Ry(−15″), target Ry(20″)·Rz(−15″),
/// θ scale 200 ppm, and all three at once.
fn cases() -> Vec<(&'static str, TermValues, TermSet)> {
    use Term::*;
    let p = TermSet::paper();
    vec![
        ("instrument tilt", with(paper_truth(), &[(MountX, 20.0), (MountY, -15.0)]), p.with(TermFamily::Mount)),
        ("target turn", with(paper_truth(), &[(TargetY, 20.0), (TargetZ, -15.0)]), p.with(TermFamily::Target)),
        ("theta scale", with(paper_truth(), &[(ScaleTheta, 200.0)]), p.with(TermFamily::Scale)),
        (
            "all three",
            with(paper_truth(), &[(MountX, 20.0), (MountY, -15.0), (TargetY, 20.0), (TargetZ, -15.0), (ScaleTheta, 200.0)]),
            TermSet::all(),
        ),
    ]
}

fn settings(terms: TermChoice) -> CalibrationSettings {
    CalibrationSettings {
        terms,
        ..Default::default()
    }
}

/// (value, σ) of every term of the report, in the terms' units.
fn estimate(rep: &CalibrationReport, t: Term) -> (f64, Option<f64>) {
    match t.param() {
        Some(p) => (rep.parameters[p].value_arcsec, rep.parameters[p].std_arcsec),
        None => rep.parameters.extra(t).map_or((0.0, None), |e| (e.value, e.std)),
    }
}

#[test]
fn auto_selects_the_true_families_and_every_term_is_within_3_5_sigma() {
    for (name, truth, want) in cases() {
        let rows = log(&truth, 1.0, 7);
        let rep = calibrate(&rows, &settings(TermChoice::Auto)).unwrap();
        let tr = rep.terms.as_ref().unwrap();
        println!("{name}:\n{rep}");
        assert_eq!(tr.families, want, "{name}: {tr:?}");
        assert!(rep.is_determined(), "{name}");
        for t in want.terms() {
            let (v, sd) = estimate(&rep, t);
            let sd = sd.unwrap_or_else(|| panic!("{name}: {t} has no sigma"));
            let z = (v - t.to_unit(truth.get(t))) / sd;
            assert!(z.abs() < 3.5, "{name}: {t} = {v} ± {sd}, truth {}", t.to_unit(truth.get(t)));
        }
    }
}
