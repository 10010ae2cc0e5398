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
