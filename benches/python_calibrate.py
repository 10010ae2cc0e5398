"""calibrate of 1,000,000 rows from NumPy arrays (the Python bindings) against the CLI and
the library's fit on the same data (issue 24: within 1.1x of the CLI's fit time).

    python benches/python_calibrate.py [LOG.csv] [--dockcal target/release/dockcal] [--runs 5]

Needs the package installed (`pip install ./python`). LOG defaults to the file `cargo bench
--bench pipeline -- calibrate-1m` writes (the temp folder's dockcal-bench/log-1m.csv,
1,000,000 random poses); it is made with `dockcal simulate` when missing. Runs are
interleaved (CLI, Python, CLI, ...) so that a busy machine slows both alike. Printed: each
run's wall time, then the medians and the ratio Python fit / CLI fit, where the CLI's fit
is its whole `dockcal calibrate -q` run less its read (the read timed by `read_log`, the
same reader).
"""

import argparse
import os
import pathlib
import statistics
import subprocess
import tempfile
import time

import numpy as np
import pandas as pd

import dockcal


def wall(f):
    t = time.perf_counter()
    r = f()
    return time.perf_counter() - t, r


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("log", nargs="?", default=os.path.join(tempfile.gettempdir(), "dockcal-bench", "log-1m.csv"))
    ap.add_argument("--dockcal", default="target/release/dockcal")
    ap.add_argument("--runs", type=int, default=5)
    a = ap.parse_args()
    log = pathlib.Path(a.log)
    if not log.exists():
        log.parent.mkdir(parents=True, exist_ok=True)
        subprocess.run([a.dockcal, "simulate", "-q", "--poses", "random", "--random-poses", "1000000",
                        "--out", str(log), "--truth-out", str(log.with_suffix(".truth.json"))],
                       check=True, stdout=subprocess.DEVNULL)
    df = pd.read_csv(log, comment="#")
    cols = [df[c].to_numpy(dtype=np.float64) for c in
            ("psi_cmd_deg", "theta_cmd_deg", "phi_cmd_deg", "yaw_deg", "roll_deg", "pitch_deg")]
    out = pathlib.Path(tempfile.mkdtemp()) / "cal.json"
    cli, read, conv, fit, fit_res = [], [], [], [], []
    for k in range(a.runs):
        t, _ = wall(lambda: subprocess.run([a.dockcal, "calibrate", "-q", str(log), "--out", str(out)],
                                          check=True, stdout=subprocess.DEVNULL))
        cli.append(t)
        t, _ = wall(lambda: dockcal.read_log(log))
        read.append(t)
        t, arr = wall(lambda: dockcal.Log.from_arrays(*cols))
        conv.append(t)
        t, cal = wall(lambda: dockcal.calibrate(arr, residuals=False))
        fit.append(t)
        t, _ = wall(lambda: dockcal.calibrate(arr))
        fit_res.append(t)
        print(f"run {k + 1}: CLI calibrate {cli[-1]:.3f} s; Python read_log {read[-1]:.3f} s, "
              f"Log.from_arrays {conv[-1]:.3f} s, calibrate {fit[-1]:.3f} s "
              f"(with residual rows {fit_res[-1]:.3f} s)")
    same = dockcal.Calibration.read(out).estimates == cal.estimates
    m = {n: statistics.median(v) for n, v in
         dict(cli=cli, read=read, conv=conv, fit=fit, fit_res=fit_res).items()}
    cli_fit = m["cli"] - m["read"]
    print(f"rows {len(arr)}; estimates identical to the CLI's calibration.json: {same}")
    print(f"medians: CLI whole {m['cli']:.3f} s, read {m['read']:.3f} s, so CLI fit ~{cli_fit:.3f} s; "
          f"Python from_arrays {m['conv']:.3f} s + calibrate {m['fit']:.3f} s "
          f"(residual rows kept: {m['fit_res']:.3f} s)")
    print(f"Python calibrate / CLI fit = {m['fit'] / cli_fit:.3f}; "
          f"(from_arrays + calibrate) / CLI whole run = {(m['conv'] + m['fit']) / m['cli']:.3f}")


if __name__ == "__main__":
    main()
