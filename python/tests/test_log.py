"""read_log, Log.from_arrays, Log.from_dataframe: the CLI's reader and its checks."""

import numpy as np
import pandas as pd
import pytest

import dockcal
from conftest import run_cli

COLS = ["psi_cmd_deg", "theta_cmd_deg", "phi_cmd_deg", "yaw_deg", "roll_deg", "pitch_deg"]


def test_read_log_matches_pandas_parse(sample):
    log = dockcal.read_log(sample)
    ref = pd.read_csv(sample, comment="#")
    assert len(log) == len(ref) == 600
    df = log.to_dataframe()
    assert list(df.columns) == COLS
    # The reader works in radians; degrees come back within an ulp or two of the text.
    np.testing.assert_allclose(df[COLS].to_numpy(), ref[COLS].to_numpy(), rtol=1e-15, atol=1e-13)
    # Lines count the two comment lines and the header: the first row is on line 4.
    assert df.index[0] == 4 and df.index[-1] == 603
    assert log.path == str(sample)


def test_arrays_and_dataframe_round_trip(sample):
    ref = pd.read_csv(sample, comment="#")
    a = dockcal.Log.from_arrays(*(ref[c].to_numpy() for c in COLS))
    b = dockcal.Log.from_dataframe(ref)
    assert len(a) == len(b) == 600
    da, db = a.to_dataframe(), b.to_dataframe()
    pd.testing.assert_frame_equal(da, db)
    assert da.index[0] == 1  # arrays: rows numbered from 1
    c = dockcal.Log.from_dataframe(da)
    pd.testing.assert_frame_equal(c.to_dataframe(), da)
    # The same rows as the file: the fit is the same.
    fa = dockcal.calibrate(a).estimates
    fb = dockcal.calibrate(dockcal.read_log(sample)).estimates
    assert fa == fb


def test_radian_columns_and_sigmas(sample):
    ref = pd.read_csv(sample, comment="#")
    rad = pd.DataFrame({c.replace("_deg", "_rad"): np.radians(ref[c]) for c in COLS})
    a = dockcal.Log.from_dataframe(rad).to_dataframe()
    np.testing.assert_allclose(a[COLS].to_numpy(), ref[COLS].to_numpy(), atol=1e-12)
    sig = ref.assign(yaw_sigma_arcsec=1.0, roll_sigma_arcsec=1.0, pitch_sigma_arcsec=1.5)
    s = dockcal.Log.from_dataframe(sig).to_dataframe()
    assert list(s.columns[-3:]) == ["yaw_sigma_arcsec", "roll_sigma_arcsec", "pitch_sigma_arcsec"]
    np.testing.assert_allclose(s["pitch_sigma_arcsec"], 1.5, rtol=1e-14)


def test_non_contiguous_and_integer_input_is_converted(sample):
    ref = pd.read_csv(sample, comment="#")
    m = np.ascontiguousarray(ref[COLS].to_numpy())  # C order: each column is strided
    assert not m[:, 0].flags["C_CONTIGUOUS"]
    a = dockcal.Log.from_arrays(*(m[:, k] for k in range(6)))
    assert len(a) == 600
    z = np.zeros(3, dtype=np.int64)
    assert len(dockcal.Log.from_arrays(z, z, z, z, z, z)) == 3


@pytest.mark.parametrize("col,value,expected", [
    ("psi_cmd_deg", np.nan, "psi_cmd_deg[2]: `NaN` is not finite"),
    ("roll_deg", 95.0, "roll_deg[2]: `95` is out of range (allowed |value| <= 90 deg)"),
    ("theta_cmd_deg", 90.0, "theta_cmd_deg[2]:"),
])
def test_bad_rows_name_column_and_row(sample, col, value, expected):
    ref = pd.read_csv(sample, comment="#")
    ref.loc[2, col] = value
    with pytest.raises(dockcal.InputError) as e:
        dockcal.Log.from_dataframe(ref)
    assert expected in str(e.value)


def test_bad_frames(sample):
    ref = pd.read_csv(sample, comment="#")
    with pytest.raises(dockcal.InputError, match="missing column pitch_deg"):
        dockcal.Log.from_dataframe(ref.drop(columns=["pitch_deg"]))
    with pytest.raises(dockcal.InputError, match="give all three"):
        dockcal.Log.from_dataframe(ref.assign(yaw_sigma_arcsec=1.0))
    with pytest.raises(dockcal.InputError, match="expected 600"):
        dockcal.Log.from_arrays(*(ref[c].to_numpy()[: 599 if c == "yaw_deg" else 600] for c in COLS))
    with pytest.raises(dockcal.InputError, match="no rows"):
        dockcal.Log.from_dataframe(ref.iloc[:0])
    assert issubclass(dockcal.InputError, dockcal.DockcalError)


def test_bad_file_carries_the_cli_message(tmp_path, sample):
    bad = tmp_path / "bad.csv"
    lines = sample.read_text().splitlines()
    lines[10] = lines[10].replace(",", ",x", 1)
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(dockcal.InputError) as e:
        dockcal.read_log(bad)
    msg = str(e.value)
    assert f"{bad}:11:" in msg
    r = run_cli("calibrate", bad, "--out", tmp_path / "cal.json", check=False)
    assert r.returncode == 2
    assert msg in r.stderr, (msg, r.stderr)
    with pytest.raises(dockcal.InputError, match="no/such/file.csv"):
        dockcal.read_log("no/such/file.csv")


def test_skip_bad_rows(tmp_path, sample):
    bad = tmp_path / "bad.csv"
    lines = sample.read_text().splitlines()
    lines[10] = lines[10].replace(",", ",x", 1)
    bad.write_text("\n".join(lines) + "\n")
    log = dockcal.read_log(bad, skip_bad_rows=True)
    assert len(log) == 599 and len(log.skipped) == 1 and ":11:" in log.skipped[0]
    cal = dockcal.calibrate(log)
    assert "1 bad rows were skipped" in cal.warnings
