//! The residual file streamed from the fit's compact statistics (issue 28 item 6): the
//! same bytes as the rows `keep_residuals` holds, and a streamed output that fails
//! leaves the previous set as it was.

use dockcal::calibrate::{calibrate, CalibrationSettings, Loss};
use dockcal::io::output::OutputSet;
use dockcal::io::residuals::{residuals_csv, write_residuals_csv};
use dockcal::rig::{Interval, JointBox, LogRows};
use dockcal::simulate::{simulate, PoseSet, SimulationSpec};

fn envelope() -> JointBox {
    let iv = |a: f64, b: f64| Interval {
        lo: a.to_radians(),
        hi: b.to_radians(),
    };
    JointBox {
        psi: iv(-20.0, 20.0),
        theta: iv(-15.0, 15.0),
        phi: iv(0.0, 30.0),
    }
}

#[test]
fn the_streamed_residual_rows_are_the_kept_rows_bit_for_bit() {
    // With and without sigma columns, outliers flagged, each loss: the streamed file is
    // byte for byte the one made from `keep_residuals`' rows (an independent formation:
    // the fit's own residual rows, in the report's pass).
    for (sigmas, loss) in [
        (false, Loss::Squared),
        (true, Loss::Huber),
        (false, Loss::Cauchy),
    ] {
        let spec = SimulationSpec {
            poses: PoseSet::Random { n: 1500 },
            outlier_fraction: 0.02,
            with_sigmas: sigmas,
            seed: 28,
            ..Default::default()
        };
        let log = simulate(&spec, &envelope()).unwrap();
        let rows = LogRows::from(&log.rows[..]);
        let s = CalibrationSettings {
            loss,
            keep_residuals: true,
            keep_residual_stats: true,
            ..Default::default()
        };
        let rep = calibrate(&rows, &s).unwrap();
        let kept = rep.residual_stats.as_ref().unwrap();
        assert_eq!(kept.len(), rows.len());
        assert!(rep.residuals.iter().any(|r| r.outlier.iter().any(|o| *o)));
        let mut streamed = Vec::new();
        write_residuals_csv(&mut streamed, kept.iter(&rows)).unwrap();
        assert_eq!(
            String::from_utf8(streamed).unwrap(),
            residuals_csv(&rep.residuals),
            "sigmas {sigmas}, loss {loss}"
        );
    }
}

#[test]
fn a_streamed_output_that_fails_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.json"), dir.path().join("b.csv"));
    std::fs::write(&a, "previous a").unwrap();
    std::fs::write(&b, "previous b").unwrap();
    let mut set = OutputSet::new();
    set.stage(&a, b"new a".to_vec()).unwrap();
    set.stage_stream(
        &b,
        Box::new(|w| {
            w.write_all(b"half of b")?;
            Err(std::io::Error::other("the disk is full"))
        }),
    )
    .unwrap();
    let e = set.commit().unwrap_err();
    let why = std::error::Error::source(&e).map(|s| s.to_string());
    assert!(e.to_string().contains("b.csv: cannot write"), "{e}");
    assert_eq!(why.as_deref(), Some("the disk is full"));
    assert_eq!(std::fs::read_to_string(&a).unwrap(), "previous a");
    assert_eq!(std::fs::read_to_string(&b).unwrap(), "previous b");
    // No temporary left beside them.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
    // The same set with a writer that succeeds replaces both.
    let mut set = OutputSet::new();
    set.stage(&a, b"new a".to_vec()).unwrap();
    set.stage_stream(&b, Box::new(|w| w.write_all(b"new b")))
        .unwrap();
    set.commit().unwrap();
    assert_eq!(std::fs::read_to_string(&b).unwrap(), "new b");
}
