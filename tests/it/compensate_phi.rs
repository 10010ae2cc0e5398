//! The φ table: offsets that follow φ where the joint range binds. Checked with an
//! evaluator written here: the rig's chain Rz(φ + Δφ)·Rot(n, ψ + Δψ)·Rx(θ + Δθ) built
//! from elementary rotations (docs/MODEL.md §2), the read-off of §3, and the table's
//! command rule (bilinear in (ψ, θ), linear in φ) from the tables' raw arrays.

use dockcal::compensate::{compensate, CompensationSettings, CompensationTable, PhiTable};
use dockcal::io::Problem;
use dockcal::model::{ModelKind, RigParams};
use nalgebra::{Matrix3, Vector3};

const AS: f64 = 180.0 / std::f64::consts::PI * 3600.0;

fn problem() -> Problem {
    Problem::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("problems/paper-rig.toml"))
        .unwrap()
}

/// Rotation about the unit axis `n` (Rodrigues).
fn rot(n: Vector3<f64>, a: f64) -> Matrix3<f64> {
    let k = Matrix3::new(0.0, -n.z, n.y, n.z, 0.0, -n.x, -n.y, n.x, 0.0);
    Matrix3::identity() + a.sin() * k + (1.0 - a.cos()) * k * k
}

/// [yaw, roll, pitch] (rad) of the rig with parameters (δ₁, δ₂, Δψ, Δθ, Δφ) (rad) at joints (ψ, θ, φ).
fn attitude(p: [f64; 5], j: [f64; 3]) -> [f64; 3] {
    let n = Vector3::new(
        -p[1].sin(),
        (1.0 - p[0].sin().powi(2) - p[1].sin().powi(2)).sqrt(),
        -p[0].sin(),
    );
    let e = rot(Vector3::z(), j[2] + p[4]) * rot(n, j[0] + p[2]) * rot(Vector3::x(), j[1] + p[3]);
    [
        (-e[(2, 0)]).atan2(e[(2, 2)]),
        e[(2, 1)].asin(),
        (-e[(0, 1)]).atan2(e[(1, 1)]),
    ]
}

/// The command (ψ, θ, φ) for a desired pose, from the table's arrays: bilinear in (ψ, θ),
/// plus the φ table linear in φ (end values beyond its nodes).
fn command(t: &CompensationTable, d: [f64; 3]) -> [f64; 3] {
    let (xs, ys) = (t.grid().xs(), t.grid().ys());
    let cell = |a: &[f64], x: f64| {
        let i = (0..a.len() - 1).rev().find(|&i| x >= a[i]).unwrap_or(0);
        (i, ((x - a[i]) / (a[i + 1] - a[i])).clamp(0.0, 1.0))
    };
    let ((i, tx), (j, ty)) = (cell(xs, d[0]), cell(ys, d[1]));
    let u = t.offsets();
    let at = |i: usize, j: usize, c: usize| u[i * ys.len() + j][c];
    let o: [f64; 3] = std::array::from_fn(|c| {
        (1.0 - tx) * (1.0 - ty) * at(i, j, c)
            + tx * (1.0 - ty) * at(i + 1, j, c)
            + (1.0 - tx) * ty * at(i, j + 1, c)
            + tx * ty * at(i + 1, j + 1, c)
    });
    let b = t.phi_table().map_or(0.0, |p: &PhiTable| {
        let (f, v) = (p.nodes(), p.values());
        if d[2] <= f[0] {
            return v[0];
        }
        if d[2] >= f[f.len() - 1] {
            return v[v.len() - 1];
        }
        let (k, w) = cell(f, d[2]);
        v[k] + w * (v[k + 1] - v[k])
    });
    [d[0] + o[0], d[1] + o[1], d[2] + o[2] + b]
}

/// The error [yaw, roll, pitch] (arcsec) of the rig commanded through the table.
fn error(t: &CompensationTable, p: [f64; 5], d: [f64; 3]) -> [f64; 3] {
    let (a, i) = (attitude(p, command(t, d)), attitude([0.0; 5], d));
    std::array::from_fn(|k| (a[k] - i[k]) * AS)
}

fn poses(n: usize) -> Vec<[f64; 3]> {
    // A fixed quasi-random sequence over the 0–10° envelope, plus φ near the low end.
    let g = [0.754_877_666, 0.569_840_291, 0.438_095_772];
    (0..n)
        .map(|k| {
            let mut x: [f64; 3] = std::array::from_fn(|c| ((k as f64 + 0.5) * g[c]).fract());
            if k % 3 == 0 {
                x[2] *= 0.002; // φ in 0–72″
            }
            x.map(|v| (10.0 * v).to_radians())
        })
        .collect()
}

/// With no margin and a pure 12″ Δφ, the exact correction (command φ − 12″) is reachable
/// for every desired φ ≥ 12″: the table gives it there, and commands the range's edge below.
#[test]
fn no_margin_corrects_the_phi_bias_wherever_it_is_reachable() {
    let mut pr = problem();
    pr.rig.joint_range = pr.rig.envelope;
    let p = RigParams::from_arcsec(0.0, 0.0, 0.0, 0.0, 12.0);
    let s = CompensationSettings {
        grid_spacing_deg: 2.0,
        ..Default::default()
    };
    let c = compensate(&p, ModelKind::Exact, &pr.rig, &s).unwrap();
    let t = &c.table;
    assert!(t.phi_table().is_some());
    let pa = p.to_array();
    let bias = 12.0 / AS;
    for d in poses(3000) {
        let e = error(t, pa, d);
        let cmd = command(t, d);
        for k in 0..3 {
            assert!(
                cmd[k] >= -1e-12 && cmd[k] <= 10f64.to_radians() + 1e-12,
                "{d:?}: command {cmd:?} leaves the range"
            );
        }
        assert!(e[0].abs() < 1e-6 && e[1].abs() < 1e-6, "{d:?}: {e:?}");
        if d[2] >= bias {
            assert!(e[2].abs() < 1e-6, "φ = {}″: pitch {}″", d[2] * AS, e[2]);
        } else {
            // Below 12″ the best reachable is the range's edge: φ commanded at 0.
            assert!(cmd[2].abs() < 1e-12, "{d:?}: {cmd:?}");
            assert!((e[2] - (12.0 - d[2] * AS)).abs() < 1e-6, "{d:?}: {e:?}");
        }
    }
}

/// With the sample rig, the table (with its φ table) never leaves the joint range, keeps
/// every axis no worse (within the promise), and the library's figures match this
/// evaluator's at every φ, both with the shipped range and with no margin.
#[test]
fn phi_table_figures_agree_with_an_independent_evaluator() {
    let p = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
    for no_margin in [false, true] {
        let mut pr = problem();
        if no_margin {
            pr.rig.joint_range = pr.rig.envelope;
        }
        let s = CompensationSettings {
            grid_spacing_deg: 2.0,
            // The figures at the evaluation points alone: no points added between them.
            repair_rounds: 0,
            ..Default::default()
        };
        let c = compensate(&p, ModelKind::Exact, &pr.rig, &s).unwrap();
        let t = &c.table;
        let pa = p.to_array();
        let r = pr.rig.joint_range;
        let mut worst = [0.0f64; 3];
        for d in poses(2000) {
            let cmd = command(t, d);
            assert!(r.psi.contains(cmd[0]) || (cmd[0] - r.psi.lo).abs() < 1e-12);
            assert!(r.theta.contains(cmd[1]) || (cmd[1] - r.theta.lo).abs() < 1e-12);
            assert!(
                cmd[2] >= r.phi.lo - 1e-12 && cmd[2] <= r.phi.hi + 1e-12,
                "{d:?}: {cmd:?}"
            );
            let lib = t.command(&dockcal::JointAngles::new(d[0], d[1], d[2]));
            assert!((lib.phi - cmd[2]).abs() < 1e-15 && (lib.psi - cmd[0]).abs() < 1e-15);
            let (e, b) = (
                error(t, pa, d),
                error(&CompensationTable::zero(t.grid().clone()), pa, d),
            );
            for k in 0..3 {
                worst[k] = worst[k].max(e[k].abs());
                // Between the evaluation points the promise is not imposed: allow 0.02″.
                assert!(
                    e[k].abs() <= b[k].abs() + 0.02,
                    "no margin {no_margin}, {d:?}: {e:?} vs {b:?}"
                );
            }
        }
        // The library's worst cases (over its evaluation points and φ slices) bound what
        // this evaluator finds at random poses, up to the interpolation between points.
        for (k, (w, lib)) in worst.iter().zip(c.axis_worst_after_arcsec).enumerate() {
            assert!(
                *w <= lib + 0.05,
                "no margin {no_margin}, axis {k}: {w} vs {lib}"
            );
        }
    }
}
