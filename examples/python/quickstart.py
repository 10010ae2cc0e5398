"""dockcal from Python: calibrate the sample log, make the table, command with it.

    pip install ./python && python examples/python/quickstart.py [LOG.csv] [OUT_DIR]

Every step is the library's, as the CLI runs it (`dockcal calibrate`, `dockcal compensate`).
"""

import sys
import tempfile

import numpy as np

import dockcal

log_path = sys.argv[1] if len(sys.argv) > 1 else "data/sample-rig-log.csv"
out = sys.argv[2] if len(sys.argv) > 2 else tempfile.mkdtemp()

log = dockcal.read_log(log_path)                       # or Log.from_dataframe(df)
cal = dockcal.calibrate(log, loss="huber")             # as `dockcal calibrate --loss huber`
print(cal.estimates_df)                                # value and 1-sigma, arcsec
cal = cal.write(f"{out}/calibration.json")             # the CLI's calibration.json
table = dockcal.compensate(cal, grid_spacing_deg=1.0)  # as `dockcal compensate`
print("95 % bound after the table (arcsec):", table.verification["confidence95_worst_arcsec"])
psi, theta, phi = np.array([2.0, 5.0]), np.array([3.0, 7.5]), np.array([0.0, 4.0])
print("commands (deg):", table.command(psi, theta, phi))
print("wrote", ", ".join(table.write(f"{out}/compensation.csv")))
