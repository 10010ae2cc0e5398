"""The GIL is released while the library works: another Python thread runs meanwhile."""

import threading
import time

import dockcal


def test_calibrate_releases_the_gil():
    log = dockcal.Log.from_dataframe(dockcal.simulate(poses="random", n=300_000, seed=5))
    span = {}

    def work():
        t0 = time.perf_counter()
        dockcal.calibrate(log, residuals=False)
        span["t"] = (t0, time.perf_counter())

    ticks = []
    th = threading.Thread(target=work)
    th.start()
    while th.is_alive():
        ticks.append(time.perf_counter())
    th.join()
    t0, t1 = span["t"]
    # Ticks of this thread strictly inside the call (20 ms margins for the switch interval):
    # with the GIL held through the fit there would be none.
    inside = [t for t in ticks if t0 + 0.02 < t < t1 - 0.02]
    assert t1 - t0 > 0.05, "the fit was too quick to tell"
    assert len(inside) > 100, (len(inside), t1 - t0)
