#!/usr/bin/env python3
"""Coverage Monte Carlo of the verification's 95 % bound through the real binary
(README "What the bound is"; docs/MODEL.md §8.2).

    python3 benches/bound_coverage.py run LOSS POSES FIRST N OUT.jsonl [--dockcal BIN]
    python3 benches/bound_coverage.py table OUT.jsonl [OUT2.jsonl ...]

`run`: for seeds FIRST .. FIRST+N-1, a rig with the paper's five terms drawn uniformly in
±30″ (random.Random(seed)), a log of POSES (`groups`: the paper's 24; `grid`: 11 x 11) with
1″ noise on every axis (`simulate --seed`), `calibrate --terms paper` with LOSS (`huber`:
`run`'s default loss, stated 1″ noise; `sq`: squared, stated 1″ noise, a known covariance;
`squ`: squared, no noise stated, the residual variance), `compensate` (GRID=D in the
environment: `--grid-spacing-deg D`), and `verify` of that table against a calibration
holding the true values without uncertainty: its model-only worst |error| per axis, before
and after, over the same verification points the bound is taken on, is the true rig's.
One JSON line per rig is appended to OUT (the bound, the truth's worst, the estimates and
their σ). Python's standard library only.

`table`: per file, the bound's coverage per axis, before and after, with Wilson's 95 %
binomial interval, and per term the coverage of ±1.96σ and the RMS of (estimate −
truth)/σ (1 when the σ are right).

The machine is shared: run with `RAYON_NUM_THREADS=1 nice -n 10`.
"""
import json
import math
import os
import random
import subprocess
import sys
import tempfile

TERMS = ["delta1", "delta2", "bias_psi", "bias_theta", "bias_phi"]
AXES = ["yaw", "roll", "pitch"]
HERE = os.path.dirname(os.path.abspath(__file__))


def problem_without_noise(d):
    """The paper rig's problem file without its [instrument] section (noise not stated)."""
    text = open(os.path.join(HERE, "..", "problems", "paper-rig.toml")).read()
    i, j = text.index("# The attitude instrument"), text.index("# The planner")
    path = os.path.join(d, "nonoise.toml")
    open(path, "w").write(text[:i] + text[j:])
    return path


def one_rig(sh, d, loss, poses, seed):
    rnd = random.Random(seed)
    truth = {p: rnd.uniform(-30, 30) for p in TERMS}
    log, cal, tab = f"{d}/log.csv", f"{d}/cal.json", f"{d}/t.csv"
    sh("simulate", "-q", "--poses", poses, "--seed", str(seed), "--noise-arcsec", "1",
       "--truth", ",".join(f"{k}={v}" for k, v in truth.items()), "--out", log)
    args = ["calibrate", "-q", log, "--terms", "paper", "--out", cal]
    args += {"huber": ["--loss", "huber", "--noise-arcsec", "1"],
             "sq": ["--loss", "squared", "--noise-arcsec", "1"],
             "squ": ["--loss", "squared", "--problem", problem_without_noise(d)]}[loss]
    sh(*args)
    c = json.load(open(cal))
    grid = os.environ.get("GRID")
    sh("compensate", "-q", cal, "--out", tab, *(["--grid-spacing-deg", grid] if grid else []))
    side = json.load(open(f"{d}/t.json"))["verified"]
    tc = dict(c)
    tc["parameters"] = {p: {"value_arcsec": truth[p], "std_arcsec": 0.0, "fixed": False}
                        for p in TERMS}
    tc["covariance_arcsec2"] = [[0.0] * 5 for _ in TERMS]
    tc.pop("terms", None)
    json.dump(tc, open(f"{d}/truth.json", "w"))
    v = json.loads(sh("verify", "-q", "--json", "--table", tab, "--calibration",
                      f"{d}/truth.json", "--out", f"{d}/v"))["model"]
    return dict(seed=seed, loss=loss, poses=poses, grid=grid, truth=truth,
                est={p: c["parameters"][p]["value_arcsec"] for p in TERMS},
                std={p: c["parameters"][p]["std_arcsec"] for p in TERMS},
                std_dof=c["std_dof"],
                bound_before=[side["confidence95_before_arcsec"][a] for a in AXES],
                bound_after=[side["confidence95_worst_arcsec"][a] for a in AXES],
                true_before=[v["before"]["worst_arcsec"][a] for a in AXES],
                true_after=[v["after"]["worst_arcsec"][a] for a in AXES])


def run(argv):
    loss, poses, first, n, out = argv[0], argv[1], int(argv[2]), int(argv[3]), argv[4]
    exe = argv[argv.index("--dockcal") + 1] if "--dockcal" in argv else \
        os.path.join(HERE, "..", "target", "release", "dockcal")

    def sh(*a):
        r = subprocess.run([exe, *a], capture_output=True, text=True)
        if r.returncode != 0:
            raise RuntimeError(" ".join(a) + "\n" + r.stderr)
        return r.stdout

    with tempfile.TemporaryDirectory(prefix="dockcal-bound-") as d, open(out, "a") as f:
        for seed in range(first, first + n):
            f.write(json.dumps(one_rig(sh, d, loss, poses, seed)) + "\n")
            f.flush()


def wilson(k, n):
    z = 1.96
    p, den = k / n, 1 + z * z / n
    c = (p + z * z / (2 * n)) / den
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return 100 * (c - h), 100 * (c + h)


def table(files):
    for path in files:
        rs = [json.loads(line) for line in open(path)]
        n = len(rs)
        if n == 0:
            continue
        r0 = rs[0]
        print(f"{path}: {n} rigs, loss {r0['loss']}, poses {r0['poses']}, "
              f"grid spacing {r0.get('grid') or 'default'}")
        for when in ["before", "after"]:
            cells = []
            for i, a in enumerate(AXES):
                k = sum(r[f"true_{when}"][i] <= r[f"bound_{when}"][i] for r in rs)
                lo, hi = wilson(k, n)
                cells.append(f"{a} {100 * k / n:.1f} % [{lo:.1f}, {hi:.1f}]")
            print(f"  bound {when:6}: " + "; ".join(cells))
        for p in TERMS:
            z = [(r["est"][p] - r["truth"][p]) / r["std"][p] for r in rs]
            cov = sum(abs(x) <= 1.96 for x in z) / n * 100
            rms = math.sqrt(sum(x * x for x in z) / n)
            print(f"  {p:10}: |z| <= 1.96 {cov:5.1f} %, RMS z {rms:.3f}")


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "run":
        run(sys.argv[2:])
    elif len(sys.argv) > 1 and sys.argv[1] == "table":
        table(sys.argv[2:])
    else:
        sys.exit(__doc__)
