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
    ("psi_cmd_deg", np.nan, "column psi_cmd_deg, row 2: `NaN` is not a finite number"),
    ("yaw_deg", np.inf, "column yaw_deg, row 2: `inf` is not a finite number"),
    ("roll_deg", 95.0, "column roll_deg, row 2: `95` is out of range (allowed |value| <= 90 deg)"),
    ("phi_cmd_deg", -400.0, "column phi_cmd_deg, row 2: `-400` is out of range (allowed |value| <= 360 deg)"),
    ("theta_cmd_deg", 90.0, "column theta_cmd_deg, row 2: "),
])
def test_bad_rows_name_column_and_row(sample, col, value, expected):
    ref = pd.read_csv(sample, comment="#")
    ref.loc[2, col] = value
    with pytest.raises(dockcal.InputError) as e:
        dockcal.Log.from_dataframe(ref)
    assert str(e.value).startswith(expected), str(e.value)


def _cli_message(tmp_path, df, name="bad.csv"):
    """The CLI's error on `df` written as a CSV: the text after its file, line and key."""
    path = tmp_path / name
    df.to_csv(path, index=False, float_format="%.17g")  # 95.0 written as 95, as Rust shows it
    r = run_cli("calibrate", path, "--out", tmp_path / "cal.json", check=False)
    assert r.returncode == 2, r.stderr
    line = [l for l in r.stderr.splitlines() if str(path) in l][0]
    return line.split("`: ", 1)[1]


@pytest.mark.parametrize("col,value", [
    ("roll_deg", 95.0), ("pitch_deg", -361.0), ("theta_cmd_deg", 90.0), ("psi_cmd_deg", 200.0),
])
def test_array_checks_are_the_csv_readers(tmp_path, sample, col, value):
    """The same bad value, from arrays and in a CSV given to the real CLI: one message."""
    ref = pd.read_csv(sample, comment="#")
    ref.loc[7, col] = value
    with pytest.raises(dockcal.InputError) as e:
        dockcal.Log.from_dataframe(ref)
    head, tail = str(e.value).split(": ", 1)
    assert head == f"column {col}, row 7"
    assert tail == _cli_message(tmp_path, ref)


def test_bad_sigmas_name_column_and_row(sample):
    ref = pd.read_csv(sample, comment="#").assign(
        yaw_sigma_arcsec=1.0, roll_sigma_arcsec=1.0, pitch_sigma_arcsec=1.0)
    for v in (0.0, -1.0, np.nan):
        ref.loc[4, "roll_sigma_arcsec"] = v
        with pytest.raises(dockcal.InputError, match=r"^column roll_sigma_arcsec, row 4: .* "
                           r"is not a usable standard deviation"):
            dockcal.Log.from_dataframe(ref)


def test_radian_looking_degree_columns_are_refused(tmp_path, sample):
    """A log in radians under `_deg` names: refused with the CLI's message (the CSV
    reader's check), accepted with a warning under force_units; the same rows under
    `_rad` names are fine and equal the degrees."""
    ref = pd.read_csv(sample, comment="#")
    rad = ref.copy()
    rad[COLS] = np.radians(ref[COLS])
    with pytest.raises(dockcal.InputError) as e:
        dockcal.Log.from_dataframe(rad)
    msg = str(e.value)
    assert msg.startswith("column psi_cmd_deg,theta_cmd_deg,phi_cmd_deg,yaw_deg,roll_deg,pitch_deg: "
                          "every value in the degree columns"), msg
    assert msg.split(": ", 1)[1] == _cli_message(tmp_path, rad)
    forced = dockcal.Log.from_dataframe(rad, force_units=True)
    assert len(forced) == 600 and "look like radians" in forced.warnings[0]
    named = rad.rename(columns={c: c.replace("_deg", "_rad") for c in COLS})
    np.testing.assert_allclose(dockcal.Log.from_dataframe(named).to_dataframe()[COLS].to_numpy(),
                               ref[COLS].to_numpy(), atol=1e-12)


def test_one_radian_column_among_degrees_is_refused(tmp_path, sample):
    """A mix of units (the yaw column alone in radians): the CLI's per-column check."""
    ref = pd.read_csv(sample, comment="#")
    mixed = ref.assign(yaw_deg=np.radians(ref["yaw_deg"]))
    with pytest.raises(dockcal.InputError) as e:
        dockcal.Log.from_dataframe(mixed)
    msg = str(e.value)
    assert msg.startswith("column yaw_deg: the columns yaw_deg look like radians"), msg
    assert msg.split(": ", 1)[1] == _cli_message(tmp_path, mixed)
    with pytest.raises(dockcal.InputError, match="look like radians"):
        dockcal.Log.from_arrays(*(mixed[c].to_numpy() for c in COLS))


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
