"""dockcal in Python: the library's fit, planner and compensation, as the CLI runs them.

Every function calls the Rust library (``dockcal._native``, PyO3) that the ``dockcal``
binary calls; nothing shells out. Angles are in degrees at this edge, the rig's errors in
arc-seconds (ppm for the joints' scale terms), and every column or key says which.
The work runs with the GIL released.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import pandas as pd

from . import _native
from ._native import CompensationError, DockcalError, InputError, Unidentifiable

__version__ = _native.__version__
__all__ = [
    "Log", "Calibration", "Table", "Plan", "Run", "History", "Drift",
    "read_log", "calibrate", "compensate", "verify", "plan", "simulate", "run", "open_history",
    "DockcalError", "InputError", "Unidentifiable", "CompensationError",
]

PathLike = Union[str, "os.PathLike[str]"]
ANGLE_COLUMNS = ("psi_cmd", "theta_cmd", "phi_cmd", "yaw", "roll", "pitch")
SIGMA_COLUMNS = ("yaw_sigma_arcsec", "roll_sigma_arcsec", "pitch_sigma_arcsec")


def _f64(x: Any) -> np.ndarray:
    """A contiguous float64 array: `x` itself when it is one (no copy), else converted."""
    return np.ascontiguousarray(x, dtype=np.float64)


def _path(p: Optional[PathLike]) -> Optional[str]:
    return None if p is None else os.fspath(p)


def _terms(terms: Union[None, str, Sequence[str]]) -> Optional[str]:
    if terms is None or isinstance(terms, str):
        return terms
    return ",".join(terms)


def _fit_options(terms, loss, fix, model, noise_arcsec, outlier_threshold, max_iterations,
                 residuals) -> Dict[str, Any]:
    """The fit's options as the native module takes them (one dict for calibrate and run)."""
    if isinstance(noise_arcsec, (int, float)):
        noise_arcsec = [float(noise_arcsec)]
    return {
        "terms": _terms(terms), "loss": loss, "model": model,
        "fix": {} if fix is None else {k: float(v) for k, v in fix.items()},
        "noise_arcsec": None if noise_arcsec is None else [float(x) for x in noise_arcsec],
        "outlier_threshold": outlier_threshold, "max_iterations": int(max_iterations),
        "residuals": bool(residuals),
    }


class Log:
    """A rig log: commanded joints and measured attitudes (deg), optional sigmas (arcsec)."""

    def __init__(self, native: "_native.Log"):
        self._native = native

    @staticmethod
    def from_arrays(psi_deg, theta_deg, phi_deg, yaw_deg, roll_deg, pitch_deg,
                    yaw_sigma_arcsec=None, roll_sigma_arcsec=None, pitch_sigma_arcsec=None,
                    force_units: bool = False) -> "Log":
        """A log from arrays (deg; sigmas arcsec, all three or none), checked as the CSV
        reader checks a file: finite values, ranges, the model's domain, and degree
        columns that look like radians (refused unless ``force_units``, then a warning).
        A bad value raises InputError naming its column and row (from 0). Contiguous
        float64 arrays are read without a copy."""
        return Log._columns([psi_deg, theta_deg, phi_deg, yaw_deg, roll_deg, pitch_deg],
                            [False] * 6, [yaw_sigma_arcsec, roll_sigma_arcsec, pitch_sigma_arcsec],
                            force_units)

    @staticmethod
    def _columns(angles, radians, sigmas, force_units) -> "Log":
        sig = [None if x is None else _f64(x) for x in sigmas]
        return Log(_native.Log.from_arrays(*[_f64(a) for a in angles], *sig,
                                           radians=list(radians), force_units=force_units))

    @staticmethod
    def from_dataframe(df: pd.DataFrame, force_units: bool = False) -> "Log":
        """A log from a DataFrame with the CSV's columns: ``psi_cmd_deg, theta_cmd_deg,
        phi_cmd_deg, yaw_deg, roll_deg, pitch_deg`` (each may end in ``_rad`` instead) and
        optionally ``yaw_sigma_arcsec, roll_sigma_arcsec, pitch_sigma_arcsec``. Other
        columns are ignored. Checked as ``from_arrays`` (and the CSV reader) check; a
        bad value's row is its position (from 0), not the DataFrame's index."""
        cols, radians = [], []
        for q in ANGLE_COLUMNS:
            if f"{q}_deg" in df.columns and f"{q}_rad" in df.columns:
                raise InputError(f"columns {q}_deg and {q}_rad: give the quantity once")
            if f"{q}_deg" in df.columns or f"{q}_rad" in df.columns:
                rad = f"{q}_rad" in df.columns
                cols.append(df[f"{q}_rad" if rad else f"{q}_deg"].to_numpy(dtype=np.float64))
                radians.append(rad)
            else:
                raise InputError(f"missing column {q}_deg (or {q}_rad); the DataFrame has "
                                 f"{', '.join(map(str, df.columns))}")
        present = [c for c in SIGMA_COLUMNS if c in df.columns]
        if present and len(present) != 3:
            raise InputError(f"sigma columns {', '.join(present)}: give all three "
                             f"({', '.join(SIGMA_COLUMNS)}) or none")
        sig = [df[c].to_numpy(dtype=np.float64) for c in present] if present else [None] * 3
        return Log._columns(cols, radians, sig, force_units)

    def to_dataframe(self) -> pd.DataFrame:
        """The rows with the CSV's columns (deg; sigmas arcsec), indexed by ``line``
        (the row's line in the file; its number from 1 for arrays)."""
        return pd.DataFrame(self._native.to_arrays()).set_index("line")

    def to_arrays(self) -> Dict[str, np.ndarray]:
        """The columns as NumPy arrays (``line`` and the CSV's column names)."""
        return dict(self._native.to_arrays())

    @property
    def path(self) -> Optional[str]:
        """The file read (None for arrays)."""
        return self._native.path

    @property
    def warnings(self) -> List[str]:
        return list(self._native.warnings)

    @property
    def skipped(self) -> List[str]:
        """Rows skipped under ``skip_bad_rows``, with the reader's message."""
        return list(self._native.skipped)

    @property
    def ignored_columns(self) -> List[str]:
        return list(self._native.ignored_columns)

    def __len__(self) -> int:
        return len(self._native)

    def __repr__(self) -> str:
        return repr(self._native)


def read_log(path: PathLike, skip_bad_rows: bool = False, force_units: bool = False) -> Log:
    """Reads a rig log (CSV) with the CLI's reader; a bad file raises InputError naming
    the file, line and column."""
    return Log(_native.read_log(os.fspath(path), skip_bad_rows, force_units))


class Calibration:
    """A calibration: what ``dockcal calibrate`` writes to ``calibration.json``."""

    def __init__(self, native: "_native.Calibration"):
        self._native = native

    @staticmethod
    def from_json(text: str, path: Optional[PathLike] = None) -> "Calibration":
        """From the text of ``calibration.json`` (checked as the CLI reads it)."""
        return Calibration(_native.Calibration.from_json(text, _path(path)))

    @staticmethod
    def read(path: PathLike) -> "Calibration":
        """Reads ``calibration.json``."""
        return Calibration(_native.Calibration.read(os.fspath(path)))

    def to_json(self) -> str:
        """The text of ``calibration.json``, as the CLI writes it."""
        return self._native.to_json()

    def to_dict(self) -> Dict[str, Any]:
        return json.loads(self.to_json())

    def write(self, path: PathLike) -> "Calibration":
        """Writes ``calibration.json`` (atomically); returns the calibration with its path."""
        return Calibration(self._native.write(os.fspath(path)))

    @property
    def estimates(self) -> Dict[str, Dict[str, Any]]:
        """Each term's estimate as in the JSON's ``parameters``: ``value_arcsec`` and
        ``std_arcsec`` (1 sigma; ``value_ppm``/``std_ppm`` for scale terms), ``fixed``."""
        return json.loads(self._native.parameters_json())

    @property
    def estimates_df(self) -> pd.DataFrame:
        """The estimates as a DataFrame indexed by term: value, std (1 sigma), unit, fixed."""
        rows = []
        for name, e in self.estimates.items():
            unit = "ppm" if "value_ppm" in e else "arcsec"
            rows.append({"term": name, "value": e.get(f"value_{unit}"),
                         "std": e.get(f"std_{unit}"), "unit": unit, "fixed": e.get("fixed")})
        return pd.DataFrame(rows).set_index("term")

    @property
    def covariance(self) -> np.ndarray:
        """The covariance of every fitted term in ``term_order`` (units ``covariance_units``:
        arcsec for angles, ppm for scales; zero rows/columns for fixed terms). It is the
        fit's linearised covariance, scaled as the report's ``weighting`` says."""
        return self._native.covariance()[2]

    @property
    def term_order(self) -> List[str]:
        return list(self._native.covariance()[0])

    @property
    def covariance_units(self) -> List[str]:
        return list(self._native.covariance()[1])

    @property
    def residuals(self) -> pd.DataFrame:
        """One row per log row, the columns of ``dockcal calibrate --residuals``
        (arcsec residuals, studentized residuals, robust weights, outlier flags)."""
        return pd.DataFrame(self._native.residual_columns())

    @property
    def warnings(self) -> List[str]:
        return list(self._native.warnings)

    @property
    def path(self) -> Optional[str]:
        return self._native.path

    def __repr__(self) -> str:
        return repr(self._native)


def calibrate(log: Log, problem: Optional[PathLike] = None,
              terms: Union[None, str, Sequence[str]] = None, loss: Optional[str] = None,
              fix: Optional[Mapping[str, float]] = None, model: str = "exact",
              noise_arcsec: Union[None, float, Sequence[float]] = None,
              outlier_threshold: Optional[float] = None, max_iterations: int = 100,
              residuals: bool = True) -> Calibration:
    """Fits the log as ``dockcal calibrate`` does, with its defaults: terms "paper" (with
    score tests of the others; "auto" or a list such as ["paper", "mount"]), loss
    "squared" ("huber", "cauchy"), model "exact". ``fix`` holds terms at values in their
    unit (arcsec; ppm for scale terms). ``problem`` (a file or "paper-rig") gives the
    instrument noise as ``--problem`` does; ``noise_arcsec`` overrides it.
    Raises Unidentifiable when the log cannot determine the parameters."""
    fit = _fit_options(terms, loss, fix, model, noise_arcsec, outlier_threshold,
                       max_iterations, residuals)
    return Calibration(_native.calibrate(log._native, _path(problem), fit))


class Table:
    """A compensation table, its Newton baseline and its verification."""

    def __init__(self, native: "_native.Table"):
        self._native = native

    @property
    def offsets(self) -> Dict[str, np.ndarray]:
        """Node vectors (``psi_nodes_deg``, ``theta_nodes_deg``, a 3-D table's
        ``phi_nodes_deg``) and per-node arrays in the CSV's order: ``psi_deg``,
        ``theta_deg``, ``dpsi_deg``, ``dtheta_deg``, ``dphi_deg`` (and the phi table's)."""
        return dict(self._native.offsets())

    def offsets_df(self) -> pd.DataFrame:
        """The per-node offsets (deg) as a DataFrame."""
        o = self.offsets
        keys = [k for k in ("psi_deg", "theta_deg", "phi_deg", "dpsi_deg", "dtheta_deg", "dphi_deg") if k in o]
        return pd.DataFrame({k: o[k] for k in keys})

    def command(self, psi_deg, theta_deg, phi_deg) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The commands (deg) for desired setpoints (deg, arrays or scalars): desired +
        the table's interpolated offset, as the controller computes it."""
        a = [np.atleast_1d(_f64(x)) for x in (psi_deg, theta_deg, phi_deg)]
        return self._native.command(*a)

    @property
    def verification(self) -> Dict[str, Any]:
        """The verification as in the sidecar: model-only ``before``/``after`` worst and
        RMS per axis (arcsec) and ``confidence95_worst_arcsec``, the 95 % bound over the
        calibration's uncertainty (Monte Carlo over its covariance)."""
        return json.loads(self._native.verification_json())

    @property
    def is_3d(self) -> bool:
        return self._native.is_3d

    @property
    def calibration(self) -> Calibration:
        return Calibration(self._native.calibration)

    def write(self, path: PathLike, calibration_path: Optional[PathLike] = None,
              c_header: bool = False) -> List[str]:
        """Writes the CLI's file set (table CSV, sidecar .json, phi table, C header if
        asked), all or none; returns the paths written."""
        return list(self._native.write(os.fspath(path), _path(calibration_path), c_header))

    def __repr__(self) -> str:
        return repr(self._native)


def compensate(cal: Calibration, problem: PathLike = "paper-rig", objective: Optional[str] = None,
               grid_spacing_deg: Optional[float] = None, allow_worse: bool = False) -> Table:
    """Makes the table as ``dockcal compensate`` does (the problem's ``[compensation]``,
    overridden by the arguments)."""
    return Table(_native.compensate(cal._native, os.fspath(problem), objective,
                                    grid_spacing_deg, allow_worse))


def verify(table: PathLike, cal: Calibration, problem: PathLike = "paper-rig",
           log: Optional[PathLike] = None) -> Dict[str, Any]:
    """``dockcal verify``: the table file verified against the calibration (and a log
    measured with it, when given); returns the content of ``verify.json``."""
    return json.loads(_native.verify(os.fspath(table), cal._native, os.fspath(problem), _path(log)))


def simulate(problem: PathLike = "paper-rig", poses: str = "grid", n: Optional[int] = None, repeats: int = 1,
             noise_arcsec: Union[float, Sequence[float]] = 1.0, outlier_fraction: float = 0.0,
             outlier_arcsec: float = 60.0, truth_arcsec: Optional[Mapping[str, float]] = None,
             seed: int = 1, with_sigmas: bool = False, model: str = "exact",
             phi_levels: int = 1) -> pd.DataFrame:
    """A synthetic log as ``dockcal simulate`` makes it, as a DataFrame with the CSV's
    columns (``attrs["outlier_rows"]``: the rows, from 1, given outliers). ``n``: grid
    points per axis (default 11) or random poses (default 200), as ``--grid-points`` and
    ``--random-poses``. ``truth_arcsec``
    overrides terms of the default rig (delta1=25, delta2=-18, bias_psi=12,
    bias_theta=-9, bias_phi=6 arcsec; scale terms in ppm)."""
    if n is None:
        n = 200 if poses == "random" else 11
    noise = [float(noise_arcsec)] if isinstance(noise_arcsec, (int, float)) else [float(x) for x in noise_arcsec]
    native, outliers = _native.simulate(
        os.fspath(problem), poses, n, repeats, noise, outlier_fraction, outlier_arcsec,
        None if truth_arcsec is None else {k: float(v) for k, v in truth_arcsec.items()},
        seed, with_sigmas, model, phi_levels)
    df = Log(native).to_dataframe()
    df.attrs["outlier_rows"] = list(outliers)
    return df


@dataclass
class Plan:
    """``dockcal plan``'s result: the poses (deg, in tour order) and its JSON report."""

    poses: pd.DataFrame
    report: Dict[str, Any]


def plan(problem: PathLike = "paper-rig", poses: int = 24,
         terms: Union[str, Sequence[str]] = "auto", criterion: str = "d", check_poses: int = 0,
         repeats: int = 1, prior: Optional[Calibration] = None) -> Plan:
    """The poses that calibrate the rig best (``dockcal plan``): D, A (or E with the
    ``sdp`` build) optimal, with predicted 1-sigma per term in the report."""
    (psi, theta, phi), text = _native.plan(os.fspath(problem), poses, _terms(terms), criterion,
                                           check_poses, repeats, None if prior is None else prior._native)
    df = pd.DataFrame({"psi_cmd_deg": psi, "theta_cmd_deg": theta, "phi_cmd_deg": phi})
    return Plan(poses=df, report=json.loads(text))


@dataclass
class Run:
    """``dockcal run``'s artefacts: the calibration and the table (with its verification)."""

    calibration: Calibration
    table: Table


def run(log: Log, problem: PathLike = "paper-rig", terms: Union[None, str, Sequence[str]] = None,
        loss: Optional[str] = None, fix: Optional[Mapping[str, float]] = None, model: str = "exact",
        noise_arcsec: Union[None, float, Sequence[float]] = None,
        grid_spacing_deg: Optional[float] = None, objective: Optional[str] = None) -> Run:
    """``dockcal run``'s pipeline: calibrate (its defaults: loss "huber", terms "auto"),
    make the table and verify it."""
    fit = _fit_options("auto" if terms is None else terms, "huber" if loss is None else loss,
                       fix, model, noise_arcsec, None, 100, True)
    cal, table = _native.run(log._native, os.fspath(problem), fit, grid_spacing_deg, objective)
    return Run(calibration=Calibration(cal), table=Table(table))


@dataclass
class Drift:
    """``dockcal history compare``'s drift test of a later calibration against an
    earlier one. ``terms``: per term both fitted freely (index ``term``): ``unit``,
    ``before``, ``after``, ``difference``, ``combined_sigma`` (sqrt of the two variances)
    and ``z`` = difference / combined_sigma. Jointly ``chi2`` = d' (C_a + C_b)^+ d with
    ``dof`` = rank, ``p_value`` = P(chi2_dof >= chi2), ``drifted`` = p < 0.01. The test
    assumes the two logs are independent measurements and the covariances are right."""

    terms: pd.DataFrame
    not_compared: List[str]
    chi2: float
    dof: int
    p_value: float
    drifted: bool


class History:
    """A rig's record database (SQLite; ``dockcal run`` records into it): the
    ``dockcal history`` commands. ``db`` must exist; a file that is not a dockcal
    record raises InputError (and is left untouched)."""

    def __init__(self, db: PathLike):
        self._native = _native.History(os.fspath(db))

    @property
    def path(self) -> str:
        return self._native.path

    def list(self, rig: Optional[str] = None) -> pd.DataFrame:
        """``history list``: one row per record, oldest first (columns ``run_id, kind,
        rig_id, recorded_utc, measured, operator, deployed``)."""
        rows = json.loads(self._native.list_json(rig))
        cols = ["run_id", "kind", "rig_id", "recorded_utc", "measured", "operator", "deployed"]
        return pd.DataFrame(rows, columns=cols)

    def show(self, run_id: str) -> Dict[str, Any]:
        """``history show``: the record as ``dockcal --json history show`` gives it, with
        ``estimates`` made a dict term -> {value, sigma, unit} (sigma: 1 sigma, None
        when fixed), ``term_order`` and ``covariance`` (NumPy, in the product of the
        terms' units: arcsec^2, ppm^2, arcsec*ppm) beside it. A unique prefix of the run
        id is enough; an unknown one raises InputError."""
        r = json.loads(self._native.show_json(run_id))
        e = r.get("estimates")
        if e is not None:
            r["term_order"] = [t["term"] for t in e["terms"]]
            r["covariance"] = np.array(e["covariance"], dtype=np.float64).reshape(
                len(e["terms"]), len(e["terms"]))
            r["estimates"] = {t["term"]: {"value": t["value"], "sigma": t["sigma"],
                                          "unit": t["unit"]} for t in e["terms"]}
        return r

    def compare(self, a: str, b: str) -> Drift:
        """``history compare A B``: the drift test of run B against run A."""
        d = json.loads(self._native.compare_json(a, b))
        cols = ["term", "unit", "before", "after", "difference", "combined_sigma", "z"]
        terms = pd.DataFrame(d["terms"], columns=cols).set_index("term")
        return Drift(terms=terms, not_compared=list(d["not_compared"]), chi2=d["chi2"],
                     dof=d["dof"], p_value=d["p_value"], drifted=d["drifted"])

    def deploy(self, run_id: str, operator: Optional[str] = None) -> Dict[str, Any]:
        """``history deploy``: marks the table of ``run_id`` as the one now on the
        controller (only a record with a table); returns the deployment."""
        return json.loads(self._native.deploy_json(run_id, operator))

    def deployed(self, rig: str) -> Optional[Dict[str, Any]]:
        """The rig's deployment now (``run_id``, ``deployed_utc``, ``operator``), or None."""
        return json.loads(self._native.deployed_json(rig))

    def __repr__(self) -> str:
        return repr(self._native)


def open_history(db: PathLike) -> History:
    """The record database ``db`` (see History)."""
    return History(db)
