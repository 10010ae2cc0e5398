//! The model against the independently computed reference vectors
//! (`tests/data/attitude_vectors.csv`, a copy of `shared/reference`).

use dockcal::model::{JointAngles, ModelKind, RigParams};

const TOL_DEG: f64 = 1e-9;

#[test]
fn every_reference_row_matches_both_models() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/attitude_vectors.csv"
    );
    let mut rdr = csv::Reader::from_path(path).unwrap();
    let headers = rdr.headers().unwrap().clone();
    let col = |name: &str| headers.iter().position(|h| h == name).unwrap();
    let (ipsi, ith, iph) = (col("psi_deg"), col("theta_deg"), col("phi_deg"));
    let (id1, id2) = (col("delta1_arcsec"), col("delta2_arcsec"));
    let (ibp, ibt, ibf) = (
        col("bias_psi_deg"),
        col("bias_theta_deg"),
        col("bias_phi_deg"),
    );
    let mut n = 0;
    let mut worst = [0.0f64; 2];
    for rec in rdr.records() {
        let rec = rec.unwrap();
        let f = |i: usize| rec[i].parse::<f64>().unwrap();
        let mut p = RigParams::from_deg(0.0, 0.0, f(ibp), f(ibt), f(ibf));
        let tilt = RigParams::from_arcsec(f(id1), f(id2), 0.0, 0.0, 0.0);
        p.delta1 = tilt.delta1;
        p.delta2 = tilt.delta2;
        let j = JointAngles::from_deg(f(ipsi), f(ith), f(iph));
        for (k, (m, prefix)) in [(ModelKind::Exact, "exact"), (ModelKind::Closed, "closed")]
            .into_iter()
            .enumerate()
        {
            let got = m.attitude(&p, &j).to_deg();
            for (axis, g) in ["yaw", "roll", "pitch"].iter().zip(got) {
                let want = f(col(&format!("{prefix}_{axis}_deg")));
                let err = (g - want).abs();
                worst[k] = worst[k].max(err);
                assert!(
                    err < TOL_DEG,
                    "row {n}: {prefix} {axis} = {g}, reference {want} (diff {err:e}°)"
                );
            }
        }
        n += 1;
    }
    assert_eq!(n, 124, "the reference file holds 124 cases");
    eprintln!(
        "worst |diff|: exact {:e}°, closed {:e}°",
        worst[0], worst[1]
    );
}

/// docs/MODEL.md §4: measured against the chain with random joint angles in 0–10° and biases up to
/// ±0.05°, the closed form's largest difference is 7e-4″ for |δ| ≤ 30″, 0.08″ for |δ| ≤ 300″
/// and 11″ for |δ| ≤ 1°. Recomputed here with our own random draw.
#[test]
fn closed_form_accuracy_matches_model_md() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
    for (dmax_arcsec, lo, hi) in [(30.0, 3e-4, 1e-3), (300.0, 0.03, 0.1), (3600.0, 5.0, 15.0)] {
        let mut worst: f64 = 0.0;
        for _ in 0..20_000 {
            let mut u = |a: f64, b: f64| a + (b - a) * rng.random::<f64>();
            let j = JointAngles::from_deg(u(0.0, 10.0), u(0.0, 10.0), u(0.0, 10.0));
            let mut p =
                RigParams::from_deg(0.0, 0.0, u(-0.05, 0.05), u(-0.05, 0.05), u(-0.05, 0.05));
            let t = RigParams::from_arcsec(
                u(-dmax_arcsec, dmax_arcsec),
                u(-dmax_arcsec, dmax_arcsec),
                0.0,
                0.0,
                0.0,
            );
            (p.delta1, p.delta2) = (t.delta1, t.delta2);
            let e = ModelKind::Exact.attitude(&p, &j);
            let c = ModelKind::Closed.attitude(&p, &j);
            for d in e.minus(&c) {
                worst = worst.max(dockcal::model::rad_to_arcsec(d.abs()));
            }
        }
        eprintln!("|delta| <= {dmax_arcsec}\": closed form within {worst:.4e}\" of the chain");
        assert!(
            worst > lo && worst < hi,
            "|delta| <= {dmax_arcsec}: {worst}"
        );
    }
}
