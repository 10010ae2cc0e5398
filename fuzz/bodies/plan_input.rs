// The `plan_input` fuzz target's body, included by fuzz/fuzz_targets/plan_input.rs and by
// the stable replay (tests/it/readers.rs), so both run the same code.
//
// The input: 8 bytes of request (design poses, check poses and repeats, each a u16 whose
// top 16 values stand for usize::MAX - 15 ..= usize::MAX; the criterion; the term
// families), then a problem file's text (its `[rig]` joint range, `[instrument]` noise and
// `[plan]` settings). A request `plan` accepts is planned when it is cheap (at most 40
// poses and 3,000 candidates: the fuzzer's runs stay short); a larger one is only checked
// against the bounds, which must answer without allocating.

pub fn plan_target(data: &[u8]) {
    use dockcal::plan::{check_request, plan, Criterion, LibraryTerms, PlanRequest};
    use dockcal::terms::{TermFamily, TermSet};
    let Some((head, text)) = data.split_first_chunk::<8>() else {
        return;
    };
    let p = std::path::Path::new("f.toml");
    let Ok(text) = dockcal::io::utf8_text(p, text.to_vec()) else {
        return;
    };
    let Ok(problem) = dockcal::io::Problem::parse(p, &text) else {
        return;
    };
    let set = TermFamily::ALL
        .iter()
        .enumerate()
        .filter(|(i, _)| head[7] >> i & 1 == 1)
        .fold(TermSet::paper(), |s, (_, f)| s.with(*f));
    let terms = LibraryTerms::at_zero(set);
    let k = terms.terms().len();
    let noise = problem
        .instrument_noise
        .map(|n| n.map(dockcal::model::rad_to_arcsec));
    let req = PlanRequest {
        poses: fuzz_count(head[0], head[1]),
        check_poses: fuzz_count(head[2], head[3]),
        repeats: fuzz_count(head[4], head[5]),
        criterion: if head[6] & 1 == 0 {
            Criterion::D
        } else {
            Criterion::A
        },
        noise_arcsec: noise.unwrap_or([1.0; 3]),
        ..Default::default()
    };
    let range = &problem.rig.joint_range;
    let s = &problem.plan;
    if check_request(&req, k, s).is_err() {
        assert!(plan(&terms, range, &req, s).is_err());
        return;
    }
    let cheap = req.poses <= 40
        && req.check_poses <= 40
        && dockcal::plan::candidate_count(range, s.candidate_spacing_deg) <= 3000.0;
    if !cheap {
        return;
    }
    if let Ok(pl) = plan(&terms, range, &req, s) {
        let design: usize = pl.stops.iter().filter(|x| !x.check).map(|x| x.rows).sum();
        assert_eq!(design, req.poses * req.repeats);
        let inside = |x: &dockcal::plan::Stop| {
            let [a, b, c] = range.axes();
            let eps = 1e-9;
            let within = |iv: dockcal::rig::Interval, v: f64| v >= iv.lo - eps && v <= iv.hi + eps;
            within(a, x.pose.psi) && within(b, x.pose.theta) && within(c, x.pose.phi)
        };
        assert!(
            pl.stops.iter().all(inside),
            "a stop outside the joint range"
        );
        assert!(pl.rig_time_s.is_finite() && pl.rig_time_s >= 0.0);
        assert!(pl.covariance.iter().all(|x| x.is_finite()));
    }
}
