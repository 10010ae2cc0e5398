"""calibrate and Calibration: the CLI's fit and its calibration.json, byte for byte."""

import json
import pathlib

import numpy as np
import pandas as pd
import pytest

import dockcal
from conftest import before_provenance, run_cli


def cli_calibration(tmp_path, sample, *args):
    out, res = tmp_path / "cal.json", tmp_path / "res.csv"
    run_cli("calibrate", sample, "--out", out, "--residuals", res, *args)
    return out.read_text(), pd.read_csv(res)


@pytest.mark.parametrize("cli_args,kwargs", [
    ([], {}),
    (["--problem", "paper-rig", "--loss", "huber", "--terms", "auto"],
     {"problem": "paper-rig", "loss": "huber", "terms": "auto"}),
    (["--terms", "paper,scale", "--fix", "delta1=25", "--fix", "scale_phi=100"],
     {"terms": ["paper", "scale"], "fix": {"delta1": 25.0, "scale_phi": 100.0}}),
])
def test_json_is_the_clis_byte_for_byte(tmp_path, sample, cli_args, kwargs):
    cli_text, _ = cli_calibration(tmp_path, sample, *cli_args)
    cal = dockcal.calibrate(dockcal.read_log(str(sample)), **kwargs)
    # `str(sample)` is the path the CLI was given: source_log and provenance.log agree.
    mine = cal.to_json()
    assert before_provenance(mine) == before_provenance(cli_text)
    prov, cli_prov = json.loads(mine)["provenance"], json.loads(cli_text)["provenance"]
    assert prov["log"] == cli_prov["log"]  # path, sha256 and bytes of the same file
    assert prov.get("problem") == cli_prov.get("problem")
    # The CLI's file reads back and writes out unchanged.
    assert dockcal.Calibration.from_json(cli_text).to_json() == cli_text


def test_estimates_covariance_and_residuals(tmp_path, sample):
    cli_text, cli_res = cli_calibration(tmp_path, sample)
    j = json.loads(cli_text)
    cal = dockcal.calibrate(dockcal.read_log(str(sample)))
    assert cal.estimates == j["parameters"]
    df = cal.estimates_df
    assert df.loc["delta1", "value"] == j["parameters"]["delta1"]["value_arcsec"]
    assert list(df["unit"]) == ["arcsec"] * 5
    # The covariance (from the terms' correlations and sigmas) against the file's
    # covariance_arcsec2 (the fit's own matrix): two formulations of one thing.
    assert cal.term_order == j["parameter_order"] and cal.covariance_units == ["arcsec"] * 5
    np.testing.assert_allclose(cal.covariance, np.array(j["covariance_arcsec2"]), rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(np.sqrt(np.diag(cal.covariance)),
                               [j["parameters"][t]["std_arcsec"] for t in cal.term_order], rtol=1e-12)
    assert np.all(np.linalg.eigvalsh(cal.covariance) > 0)
    r = cal.residuals
    assert list(r.columns) == list(cli_res.columns)
    pose = ["psi_cmd_deg", "theta_cmd_deg", "phi_cmd_deg"]
    np.testing.assert_allclose(r[pose], cli_res[pose], atol=1e-10)  # the CSV rounds poses to 1e-10
    rest = [c for c in r.columns if c not in pose]
    pd.testing.assert_frame_equal(r[rest].astype(float), cli_res[rest].astype(float))
    assert r["yaw_outlier"].dtype == bool and r["yaw_outlier"].sum() == 4
    assert cal.warnings == j["warnings"]


def test_covariance_of_extra_terms_in_their_units(sample):
    cal = dockcal.calibrate(dockcal.read_log(sample), terms="paper,scale")
    assert cal.term_order[-3:] == ["scale_psi", "scale_theta", "scale_phi"]
    assert cal.covariance_units[-3:] == ["ppm"] * 3
    sd = np.sqrt(np.diag(cal.covariance))
    e = cal.estimates
    np.testing.assert_allclose(sd[-1], e["scale_phi"]["std_ppm"], rtol=1e-12)
    np.testing.assert_allclose(sd[0], e["delta1"]["std_arcsec"], rtol=1e-12)


def test_write_and_read(tmp_path, sample):
    cal = dockcal.calibrate(dockcal.read_log(sample))
    p = tmp_path / "c.json"
    w = cal.write(p)
    assert w.path == str(p) and p.read_text() == cal.to_json()
    back = dockcal.Calibration.read(p)
    assert back.to_json() == cal.to_json() and back.estimates == cal.estimates
    with pytest.raises(dockcal.InputError):
        cal.write(tmp_path)  # a folder


def test_unidentifiable_carries_the_report_message(tmp_path, sample):
    ref = pd.read_csv(sample, comment="#")
    one = pd.concat([ref.iloc[[0]]] * 50, ignore_index=True)
    p = tmp_path / "one.csv"
    one.to_csv(p, index=False)
    with pytest.raises(dockcal.Unidentifiable) as e:
        dockcal.calibrate(dockcal.read_log(p))
    assert "the log cannot determine the parameters" in str(e.value)
    r = run_cli("calibrate", p, "--out", tmp_path / "c.json", check=False)
    assert r.returncode == 3 and "the log cannot determine the parameters" in r.stderr
    assert not (tmp_path / "c.json").exists()


@pytest.mark.parametrize("kwargs,cli,expected", [
    ({"terms": "paper,bogus"}, ["--terms", "paper,bogus"], "bogus"),
    ({"loss": "l3"}, ["--loss", "l3"], "l3"),
    ({"fix": {"delta9": 1.0}}, ["--fix", "delta9=1"], "delta9"),
    ({"fix": {"delta1": 1e5}}, ["--fix", "delta1=1e5"], "out of range"),
    ({"model": "closed", "terms": "auto"}, ["--model", "closed", "--terms", "auto"], "five terms only"),
    ({"noise_arcsec": [1.0, 2.0]}, ["--noise-arcsec", "1,2"], "one value or three"),
])
def test_bad_settings_are_input_errors_like_the_cli(tmp_path, sample, kwargs, cli, expected):
    with pytest.raises(dockcal.InputError, match=expected):
        dockcal.calibrate(dockcal.read_log(sample), **kwargs)
    r = run_cli("calibrate", sample, "--out", tmp_path / "c.json", *cli, check=False)
    assert r.returncode == 2 and expected in r.stderr, r.stderr


def test_bad_json_names_line_and_column():
    with pytest.raises(dockcal.InputError, match=r"c\.json:2:"):
        dockcal.Calibration.from_json('{\n  "parameters": 3\n}', path="c.json")


def test_write_never_replaces_the_log_or_problem_it_was_made_from(tmp_path, sample):
    import hashlib
    import shutil
    log = tmp_path / "log.csv"
    shutil.copy(sample, log)
    problem = tmp_path / "p.toml"
    shutil.copy(pathlib.Path(__file__).resolve().parents[2] / "problems" / "paper-rig.toml", problem)
    before = {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in (log, problem)}
    cal = dockcal.calibrate(dockcal.read_log(str(log)), problem=str(problem))
    for target in (log, problem):
        with pytest.raises(dockcal.InputError):
            cal.write(str(target))
    assert {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in (log, problem)} == before
    cal.write(str(tmp_path / "cal.json"))  # another path is written
    assert (tmp_path / "cal.json").read_text() == cal.to_json()
