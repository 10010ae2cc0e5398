"""compensate, Table, verify, simulate, plan and run against the CLI on the same inputs."""

import json

import numpy as np
import pandas as pd
import pytest

import dockcal
from conftest import before_provenance, run_cli

SPACING = 5.0  # a coarse table: the tests stay fast


@pytest.fixture(scope="module")
def cli_cal(tmp_path_factory, sample=None):
    from conftest import SAMPLE
    d = tmp_path_factory.mktemp("cli")
    run_cli("calibrate", str(SAMPLE), "--out", d / "cal.json")
    return d


@pytest.fixture(scope="module")
def table(cli_cal):
    cal = dockcal.Calibration.read(cli_cal / "cal.json")
    return dockcal.compensate(cal, grid_spacing_deg=SPACING)


def data_rows(path):
    """A table's CSV without its comment lines (which name the command and the run)."""
    return [l for l in path.read_text().splitlines() if not l.startswith("#")]


def test_table_files_are_the_clis(tmp_path, cli_cal, table):
    out = cli_cal / "cli-table.csv"
    run_cli("compensate", cli_cal / "cal.json", "--grid-spacing-deg", SPACING, "--out", out)
    mine = tmp_path / "t.csv"
    wrote = table.write(mine)
    assert sorted(p.rsplit("/", 1)[1] for p in wrote) == ["t.csv", "t.json", "t.phi.csv"]
    assert data_rows(mine) == data_rows(out)
    assert data_rows(mine.with_suffix(".phi.csv")) == data_rows(out.with_suffix(".phi.csv"))
    a, b = json.loads(mine.with_suffix(".json").read_text()), json.loads(out.with_suffix(".json").read_text())
    # What names the run or the file, and the solves' wall times, differ; all else agrees.
    for x in (a, b):
        for k in ("run_id", "table"):
            x.pop(k)
        for k in ("file", "sha256"):  # the phi table's header names the table and run
            x["phi_table"].pop(k)
        for s in x["solver"]["solves"]:
            s.pop("solve_time_s")
    assert a == b
    with pytest.raises(dockcal.InputError):  # the table may not replace its calibration
        table.write(cli_cal / "cal.json")


def test_offsets_and_vectorised_command(table):
    o = table.offsets
    xs, ys = o["psi_nodes_deg"], o["theta_nodes_deg"]
    assert len(o["dpsi_deg"]) == len(xs) * len(ys) and not table.is_3d
    df = table.offsets_df()
    # An independent bilinear interpolation of the node offsets (numpy), plus the phi table.
    grid = {k: df.pivot(index="psi_deg", columns="theta_deg", values=k).to_numpy()
            for k in ("dpsi_deg", "dtheta_deg", "dphi_deg")}
    rng = np.random.default_rng(4)
    p, t, f = rng.uniform(0, 10, 500), rng.uniform(0, 10, 500), rng.uniform(0, 10, 500)
    cp, ct, cf = table.command(p, t, f)
    i = np.clip(np.searchsorted(xs, p) - 1, 0, len(xs) - 2)
    j = np.clip(np.searchsorted(ys, t) - 1, 0, len(ys) - 2)
    u, v = (p - xs[i]) / (xs[i + 1] - xs[i]), (t - ys[j]) / (ys[j + 1] - ys[j])

    def bil(g):
        return ((1 - u) * (1 - v) * g[i, j] + u * (1 - v) * g[i + 1, j]
                + (1 - u) * v * g[i, j + 1] + u * v * g[i + 1, j + 1])
    dphi = np.interp(f, o["phi_table_phi_deg"], o["phi_table_dphi_deg"])
    np.testing.assert_allclose(cp - p, bil(grid["dpsi_deg"]), atol=1e-12)
    np.testing.assert_allclose(ct - t, bil(grid["dtheta_deg"]), atol=1e-12)
    np.testing.assert_allclose(cf - f, bil(grid["dphi_deg"]) + dphi, atol=1e-12)
    one = table.command(2.0, 3.0, 4.0)
    assert one[0].shape == (1,)
    with pytest.raises(dockcal.InputError, match="expected 500"):
        table.command(p, t[:-1], f)


def test_verification_and_verify_against_the_cli(tmp_path, cli_cal, table):
    v = table.verification
    assert all(v["confidence95_worst_arcsec"][a] < v["confidence95_before_arcsec"][a]
               for a in ("yaw", "roll", "pitch"))
    t = tmp_path / "t.csv"
    table.write(t, calibration_path=cli_cal / "cal.json")
    cal = dockcal.Calibration.read(cli_cal / "cal.json")
    mine = dockcal.verify(t, cal)
    run_cli("verify", "--table", t, "--calibration", cli_cal / "cal.json", "--out", tmp_path / "v")
    cli = json.loads((tmp_path / "v" / "verify.json").read_text())
    assert mine["model"] == cli["model"]
    assert mine["model"]["confidence95_worst_arcsec"] == v["confidence95_worst_arcsec"]
    with pytest.raises(dockcal.InputError, match="nothere.csv"):
        dockcal.verify(tmp_path / "nothere.csv", cal)


def test_compensate_refuses_bad_settings(cli_cal):
    cal = dockcal.Calibration.read(cli_cal / "cal.json")
    with pytest.raises(dockcal.InputError, match="grid_spacing_deg"):
        dockcal.compensate(cal, grid_spacing_deg=-1.0)
    with pytest.raises(dockcal.InputError, match="objective"):
        dockcal.compensate(cal, objective="worst")


def test_simulate_is_the_clis(tmp_path):
    out = tmp_path / "sim.csv"
    run_cli("simulate", "--poses", "random", "--random-poses", 40, "--repeats", 2, "--seed", 7,
            "--noise-arcsec", "1,1,1.5", "--outlier-fraction", 0.05, "--out", out)
    cli = pd.read_csv(out, comment="#")
    df = dockcal.simulate(poses="random", n=40, repeats=2, seed=7, noise_arcsec=[1, 1, 1.5],
                          outlier_fraction=0.05)
    assert len(df) == 80 and list(df.columns) == list(cli.columns)
    # The CLI's CSV prints shortest round-trip decimals of the degrees.
    np.testing.assert_allclose(df.to_numpy(), cli.to_numpy(), rtol=0, atol=1e-12)
    assert df.attrs["outlier_rows"]


def test_simulated_truth_is_recovered():
    # 1 arcsec noise over a 6 x 6 grid: each estimate within 5 sigma of its truth.
    truth = {"delta1": 20.0, "delta2": -10.0, "bias_psi": 5.0, "bias_theta": 3.0, "bias_phi": -4.0}
    df = dockcal.simulate(n=6, repeats=3, truth_arcsec=truth, seed=11)
    e = dockcal.calibrate(dockcal.Log.from_dataframe(df)).estimates
    for k, v in truth.items():
        assert abs(e[k]["value_arcsec"] - v) < 5 * e[k]["std_arcsec"], (k, e[k])
    with pytest.raises(dockcal.InputError, match="poses"):
        dockcal.simulate(poses="spiral")


def test_plan_is_the_clis(tmp_path):
    out = tmp_path / "poses.csv"
    run_cli("plan", "--poses", 12, "--terms", "paper", "--out", out)
    cli = json.loads(out.with_suffix(".json").read_text())
    p = dockcal.plan(poses=12, terms="paper")
    assert p.report == cli
    poses = pd.read_csv(out, comment="#")
    np.testing.assert_allclose(p.poses.to_numpy(), poses.to_numpy(), atol=1e-9)
    with pytest.raises(dockcal.InputError):
        dockcal.plan(criterion="z")


def test_run_is_the_pipeline(tmp_path, sample):
    r = dockcal.run(dockcal.read_log(str(sample)), grid_spacing_deg=SPACING)
    run_cli("run", str(sample), "--grid-spacing-deg", SPACING, "--out", tmp_path / "out")
    cli = (tmp_path / "out" / "calibration.json").read_text()
    assert before_provenance(r.calibration.to_json()) == before_provenance(cli)
    cli_v = json.loads((tmp_path / "out" / "compensation.json").read_text())["verified"]
    assert r.table.verification["confidence95_worst_arcsec"] == cli_v["confidence95_worst_arcsec"]
