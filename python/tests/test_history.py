"""dockcal.History: the rig's record, against `dockcal --json history ...` on the same
database (made by the real CLI's `calibrate --record` and `run`)."""

import json

import numpy as np
import pytest

import dockcal
from conftest import run_cli


def cli_json(db, *args):
    return json.loads(run_cli("--json", "history", "--db", db, *args).stdout)


@pytest.fixture(scope="module")
def db(tmp_path_factory):
    """Two calibrations of one rig from independent logs (bias_psi moved 2 arcsec
    between them) and one `run` (with a table); returns (db, {name: run_id})."""
    d = tmp_path_factory.mktemp("history")
    db = d / "rec.db"
    ids = {}
    for name, seed, bias in (("l1", 1, 12.0), ("l2", 2, 14.0)):
        df = dockcal.simulate(n=9, seed=seed, truth_arcsec={"bias_psi": bias})
        df.to_csv(d / f"{name}.csv", index=False)
        run_cli("calibrate", d / f"{name}.csv", "--problem", "paper-rig", "--out",
                d / f"{name}.json", "--record", "--db", db, "-q")
        ids[name] = json.loads((d / f"{name}.json").read_text())["provenance"]["run_id"]
    run_cli("run", d / "l1.csv", "--out", d / "out", "--db", db, "--grid-spacing-deg", 5, "-q")
    ids["run"] = json.loads((d / "out" / "calibration.json").read_text())["provenance"]["run_id"]
    return db, ids


def test_list_is_the_clis(db):
    path, ids = db
    h = dockcal.open_history(path)
    df = h.list()
    cli = cli_json(path, "list")
    assert df.to_dict("records") == cli
    assert sorted(df["run_id"]) == sorted(ids.values())
    rig = df["rig_id"].iloc[0]
    assert len(h.list(rig=rig)) == 3 and len(h.list(rig="no-such-rig")) == 0


def test_show_is_the_clis_with_numpy_covariance(db):
    path, ids = db
    r = dockcal.History(path).show(ids["l1"][:20])  # a unique prefix is enough
    cli = cli_json(path, "show", ids["l1"])
    e = cli.pop("estimates")
    got_est = r.pop("estimates")
    r.pop("term_order"), r.pop("covariance")
    assert r == cli
    assert list(got_est) == [t["term"] for t in e["terms"]]
    assert got_est["bias_psi"]["value"] == e["terms"][2]["value"]
    full = dockcal.History(path).show(ids["l1"])
    assert full["term_order"] == [t["term"] for t in e["terms"]]
    np.testing.assert_array_equal(full["covariance"], np.array(e["covariance"]))
    # The covariance's diagonal is the estimates' sigma squared.
    sig = np.array([t["sigma"] or 0.0 for t in e["terms"]])
    np.testing.assert_allclose(np.sqrt(np.diag(full["covariance"])), sig, rtol=1e-9)


def test_compare_is_the_clis_and_the_formula(db):
    path, ids = db
    h = dockcal.History(path)
    d = h.compare(ids["l1"], ids["l2"])
    cli = cli_json(path, "compare", ids["l1"], ids["l2"])
    assert [t["z"] for t in cli["terms"]] == list(d.terms["z"])
    assert (d.chi2, d.dof, d.p_value, d.drifted) == (cli["chi2"], cli["dof"], cli["p_value"],
                                                      cli["drifted"])
    # Independently: z per term from the two records' estimates, chi2 by a pseudo-inverse.
    a, b = h.show(ids["l1"]), h.show(ids["l2"])
    terms = list(d.terms.index)
    ia = [a["term_order"].index(t) for t in terms]
    ib = [b["term_order"].index(t) for t in terms]
    diff = np.array([b["estimates"][t]["value"] - a["estimates"][t]["value"] for t in terms])
    c = a["covariance"][np.ix_(ia, ia)] + b["covariance"][np.ix_(ib, ib)]
    np.testing.assert_allclose(d.terms["z"], diff / np.sqrt(np.diag(c)), rtol=1e-9)
    np.testing.assert_allclose(d.chi2, diff @ np.linalg.pinv(c) @ diff, rtol=1e-6)
    # bias_psi moved 2 arcsec (many sigmas on these logs): the rig drifted.
    assert d.drifted and abs(d.terms.loc["bias_psi", "z"]) > 3


def test_unknown_run_raises_the_clis_message(db):
    path, _ = db
    with pytest.raises(dockcal.InputError) as e:
        dockcal.History(path).show("nosuchrun")
    msg = str(e.value)
    assert msg == f"{path}: no record of run `nosuchrun`"
    r = run_cli("history", "--db", path, "show", "nosuchrun", check=False)
    assert r.returncode == 2 and msg in r.stderr, r.stderr
    with pytest.raises(dockcal.InputError, match="no record of run `x`"):
        dockcal.History(path).compare("x", "y")


def test_a_run_against_itself_is_no_drift_test_as_in_the_cli(db):
    path, ids = db
    with pytest.raises(dockcal.InputError, match="no drift test possible"):
        dockcal.History(path).compare(ids["l1"], ids["l1"])
    r = run_cli("history", "--db", path, "compare", ids["l1"], ids["l1"])
    assert "no drift test possible" in r.stdout, r.stdout


def test_missing_or_foreign_database(tmp_path):
    with pytest.raises(dockcal.InputError) as e:
        dockcal.History(tmp_path / "none.db")
    r = run_cli("history", "--db", tmp_path / "none.db", "list", check=False)
    assert r.returncode == 2 and str(e.value) in r.stderr
    assert not (tmp_path / "none.db").exists()
    foreign = tmp_path / "f.db"
    foreign.write_text("not a database")
    with pytest.raises(dockcal.InputError, match="not a dockcal record database|cannot be read"):
        dockcal.History(foreign)
    assert foreign.read_text() == "not a database"


def test_deploy_and_deployed(db):
    path, ids = db
    h = dockcal.History(path)
    rig = h.list()["rig_id"].iloc[0]
    with pytest.raises(dockcal.InputError, match="recorded no table"):
        h.deploy(ids["l1"])
    dep = h.deploy(ids["run"], operator="ana")
    assert dep["run_id"] == ids["run"] and dep["operator"] == "ana"
    assert h.deployed(rig) == dep
    assert h.deployed("no-such-rig") is None
    cli = {r["run_id"]: r["deployed"] for r in cli_json(path, "list")}
    assert cli == {ids["l1"]: False, ids["l2"]: False, ids["run"]: True}
    assert dict(zip(h.list()["run_id"], h.list()["deployed"])) == cli
