#!/usr/bin/env python3
"""The scipy peer of `dockcal calibrate`: the same exact chain (docs/MODEL.md §2–§3),
vectorised in numpy, fitted by scipy.optimize.least_squares(method="lm") to the same
log, timed beside `dockcal calibrate` on the same file.

    python3 benches/scipy_peer.py [LOG.csv] [--dockcal target/release/dockcal]

The first run makes a venv under benches/.venv and installs numpy and scipy from PyPI
into it; nothing outside benches/ is touched, and neither the tool nor its tests use
Python. The default log is the one `cargo bench --bench pipeline calibrate-1m` writes
(1,000,000 random poses, $TMPDIR/dockcal-bench/log-1m.csv).
"""
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
VENV = os.path.join(HERE, ".venv")


def ensure_venv():
    py = os.path.join(VENV, "bin", "python")
    if sys.executable != py:
        if not os.path.exists(py):
            subprocess.check_call([sys.executable, "-m", "venv", VENV])
        # The venv is shared with cvxpy_peer.py: install what this script needs if missing.
        if subprocess.call([py, "-c", "import numpy, scipy"], stderr=subprocess.DEVNULL) != 0:
            subprocess.check_call([py, "-m", "pip", "install", "-q", "numpy", "scipy"])
        os.execv(py, [py] + sys.argv)


def main():
    ensure_venv()
    import numpy as np
    from scipy.optimize import least_squares

    args = sys.argv[1:]
    exe = os.path.join(HERE, "..", "target", "release", "dockcal")
    if "--dockcal" in args:
        i = args.index("--dockcal")
        exe = args[i + 1]
        del args[i : i + 2]
    log = args[0] if args else os.path.join(tempfile.gettempdir(), "dockcal-bench", "log-1m.csv")
    arcsec = np.pi / 180 / 3600

    t0 = time.perf_counter()
    with open(log) as f:
        header = None
        for line in f:
            if line.strip() and not line.lstrip().startswith("#"):
                header = [h.strip() for h in line.split(",")]
                break
        data = np.loadtxt(f, delimiter=",", comments="#")
    col = {h: i for i, h in enumerate(header)}
    deg = np.pi / 180
    psi, theta, phi = (data[:, col[c]] * deg for c in ("psi_cmd_deg", "theta_cmd_deg", "phi_cmd_deg"))
    meas = np.stack([data[:, col[c]] * deg for c in ("yaw_deg", "roll_deg", "pitch_deg")])
    t_read = time.perf_counter() - t0

    def attitude(p):
        d1, d2, bpsi, btheta, bphi = p
        n = np.array([-np.sin(d2), np.sqrt(1 - np.sin(d1) ** 2 - np.sin(d2) ** 2), -np.sin(d1)])
        P, T, F = psi + bpsi, theta + btheta, phi + bphi
        c, s = np.cos(P), np.sin(P)
        k = np.array([[0, -n[2], n[1]], [n[2], 0, -n[0]], [-n[1], n[0], 0]])
        nn = np.outer(n, n)
        # Rot(n, P) per row: I cos P + sin P [n]x + (1 - cos P) n n^T; then M = Rot · Rx(T).
        R = (np.eye(3)[None] * c[:, None, None] + k[None] * s[:, None, None]
             + nn[None] * (1 - c)[:, None, None])
        ct, st = np.cos(T), np.sin(T)
        # Columns of M: R[:, :, 0], R[:, :, 1] cos T + R[:, :, 2] sin T, -R[:, :, 1] sin T + R[:, :, 2] cos T
        m1 = R[:, :, 0]
        m2 = R[:, :, 1] * ct[:, None] + R[:, :, 2] * st[:, None]
        m3 = -R[:, :, 1] * st[:, None] + R[:, :, 2] * ct[:, None]
        yaw = np.arctan2(-m1[:, 2], m3[:, 2])
        roll = np.arcsin(np.clip(m2[:, 2], -1, 1))
        pitch = F + np.arctan2(-m2[:, 0], m2[:, 1])
        return np.stack([yaw, roll, pitch])

    def residuals(p):
        r = meas - attitude(p)
        r[2] = (r[2] + np.pi) % (2 * np.pi) - np.pi
        return r.ravel()

    t0 = time.perf_counter()
    sol = least_squares(residuals, np.zeros(5), method="lm", x_scale=arcsec)
    t_fit = time.perf_counter() - t0
    # Covariance as dockcal's squared loss without sigmas: (JᵀJ)⁻¹ · residual variance.
    J = sol.jac
    dof = J.shape[0] - 5
    cov = np.linalg.inv(J.T @ J) * (sol.fun @ sol.fun) / dof
    est = sol.x / arcsec
    std = np.sqrt(np.diag(cov)) / arcsec
    print(f"log: {log} ({data.shape[0]} rows)")
    print(f"scipy least_squares(method='lm'): read {t_read:.2f} s, fit + covariance {t_fit:.2f} s, "
          f"{sol.nfev} evaluations")
    for name, v, s in zip(["delta1", "delta2", "bias_psi", "bias_theta", "bias_phi"], est, std):
        print(f"  {name:<11} {v:12.4f} ± {s:.4f} arcsec")
    if os.path.exists(exe):
        out = os.path.join(tempfile.mkdtemp(), "cal.json")
        t0 = time.perf_counter()
        subprocess.run([exe, "calibrate", log, "--out", out], check=True, stdout=subprocess.DEVNULL)
        t_dc = time.perf_counter() - t0
        print(f"dockcal calibrate (read + fit + covariance + outliers, wall): {t_dc:.2f} s")
        print(f"scipy fit alone / dockcal whole run: {t_fit / t_dc:.1f}x; "
              f"scipy read + fit / dockcal: {(t_read + t_fit) / t_dc:.1f}x")


if __name__ == "__main__":
    main()
