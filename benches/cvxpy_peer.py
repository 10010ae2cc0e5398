#!/usr/bin/env python3
"""The compensation's programs through cvxpy + Clarabel: the side-by-side peer of
`cargo bench --bench pipeline compensate`.

Run from the repository root (makes its own venv under benches/.venv on first use):

    python3 benches/cvxpy_peer.py            # 41 x 41 nodes, 81 x 81 points
    python3 benches/cvxpy_peer.py 0.5        # 21 x 21 nodes, 41 x 41 points

It builds the same model (the exact chain of docs/MODEL.md §1 with the bench's rig,
delta1 = 25, delta2 = -18, bias 12, -9, 6 arcsec), linearises the errors once at zero
offsets (the bench re-linearises; the peer gets the easier job), and solves the
same three lexicographic stages of the axis objective (weighted worst case; each
axis's worst case holding it; the mean holding both) within the joint range
[-0.5, 10.5] deg, the offset limit 0.5 deg and the smoothness limit 0.05 deg, in
arc-seconds. It prints the wall time of building and solving all three stages.
No-axis-worse rows are left out (with the shipped joint range they never bind and
dockcal does not add them either). The peer solves all three stages; dockcal skips a
later stage whose goal is already within the tolerance (1e-3") of its lower bound 0,
which with the shipped range is every later stage, and adds the smoothness rows only
where a solution breaks them (never here): the same optimum within the tolerance.
For the ratio, run both back to back (one side-by-side run):

    python3 benches/cvxpy_peer.py && cargo bench --bench pipeline -- compensate-41
"""
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
VENV = os.path.join(HERE, ".venv")
if sys.prefix != VENV:
    py = os.path.join(VENV, "bin", "python")
    if not os.path.exists(py):
        subprocess.check_call([sys.executable, "-m", "venv", VENV])
    # The venv is shared with scipy_peer.py: install what this script needs if missing.
    if subprocess.call([py, "-c", "import cvxpy, clarabel, numpy, scipy"], stderr=subprocess.DEVNULL) != 0:
        subprocess.check_call([py, "-m", "pip", "install", "-q", "cvxpy", "clarabel", "numpy", "scipy"])
    os.execv(py, [py] + sys.argv)

import cvxpy as cp  # noqa: E402
import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402

AS = 180 / np.pi * 3600  # arcsec per rad


def rz(a):
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def rx(a):
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def rot(n, a):
    k = np.array([[0, -n[2], n[1]], [n[2], 0, -n[0]], [-n[1], n[0], 0]])
    s, c = np.sin(a)[..., None, None], np.cos(a)[..., None, None]
    return np.eye(3) + s * k + (1 - c) * (k @ k)


def attitude(p, psi, theta, phi):
    d1, d2, bp, bt, bf = p
    n = np.array([-np.sin(d2), np.sqrt(1 - np.sin(d1) ** 2 - np.sin(d2) ** 2), -np.sin(d1)])
    e = rz(phi + bf) @ rot(n, psi + bp) @ rx(theta + bt)
    return np.stack([np.arctan2(-e[..., 2, 0], e[..., 2, 2]), np.arcsin(e[..., 2, 1]),
                     np.arctan2(-e[..., 0, 1], e[..., 1, 1])], -1)


def main():
    spacing = float(sys.argv[1]) if len(sys.argv) > 1 else 0.25
    t0 = time.perf_counter()
    p = np.array([25.0, -18.0, 12.0, -9.0, 6.0]) / AS
    nn = int(np.ceil(10 / spacing)) + 1
    nodes = np.radians(np.linspace(0, 10, nn))
    pts = np.radians(np.linspace(0, 10, 2 * (nn - 1) + 1))
    P, T = np.meshgrid(pts, pts, indexing="ij")
    P, T = P.ravel(), T.ravel()
    F = np.zeros_like(P)
    ideal = attitude(np.zeros(5), P, T, F)
    e0 = (attitude(p, P, T, F) - ideal) * AS
    h = 1e-7
    J = np.stack([(attitude(p, P + h * (c == 0), T + h * (c == 1), F + h * (c == 2)) -
                   attitude(p, P - h * (c == 0), T - h * (c == 1), F - h * (c == 2))) / (2 * h)
                  for c in range(3)], -1)  # m x axis x joint
    # Bilinear weights of each point over the nodes.
    i = np.clip(np.searchsorted(nodes, P, side="right") - 1, 0, nn - 2)
    j = np.clip(np.searchsorted(nodes, T, side="right") - 1, 0, nn - 2)
    tx = (P - nodes[i]) / (nodes[i + 1] - nodes[i])
    ty = (T - nodes[j]) / (nodes[j + 1] - nodes[j])
    m, n = len(P), nn * nn
    A = []
    for a in range(3):
        rows, cols, vals = [], [], []
        for (di, dj, w) in [(0, 0, (1 - tx) * (1 - ty)), (1, 0, tx * (1 - ty)), (0, 1, (1 - tx) * ty), (1, 1, tx * ty)]:
            k = (i + di) * nn + (j + dj)
            for c in range(3):
                rows.append(np.arange(m))
                cols.append(3 * k + c)
                vals.append(w * J[:, a, c])
        A.append(sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(m, 3 * n)))
    node_p = np.repeat(nodes, nn)
    node_t = np.tile(nodes, nn)
    lim = 0.5 * 3600
    lo = np.stack([np.maximum(np.degrees(np.radians(-0.5) - node_p) * 3600, -lim),
                   np.maximum(np.degrees(np.radians(-0.5) - node_t) * 3600, -lim),
                   np.full(n, -lim)], -1).ravel()
    hi = np.stack([np.minimum(np.degrees(np.radians(10.5) - node_p) * 3600, lim),
                   np.minimum(np.degrees(np.radians(10.5) - node_t) * 3600, lim),
                   np.full(n, lim)], -1).ravel()
    # Neighbour differences, per joint.
    e_rows = []
    for a in range(nn):
        for b in range(nn):
            for (a2, b2) in [(a + 1, b), (a, b + 1)]:
                if a2 < nn and b2 < nn:
                    e_rows.append((a * nn + b, a2 * nn + b2))
    r, c, v = [], [], []
    for q, (k1, k2) in enumerate(e_rows):
        for jn in range(3):
            r += [3 * q + jn, 3 * q + jn]
            c += [3 * k1 + jn, 3 * k2 + jn]
            v += [1.0, -1.0]
    D = sp.csr_matrix((v, (r, c)), shape=(3 * len(e_rows), 3 * n))
    smooth = 0.05 * 3600
    u = cp.Variable(3 * n)
    base = [u >= lo, u <= hi, cp.abs(D @ u) <= smooth]
    errs = [e0[:, a] + A[a] @ u for a in range(3)]
    tol = 1e-3
    t = cp.Variable()
    s1 = cp.Problem(cp.Minimize(t), base + [cp.abs(e) <= t for e in errs])
    s1.solve(solver=cp.CLARABEL)
    hold = s1.value + 0.1 * tol
    ta = cp.Variable(3)
    s2 = cp.Problem(cp.Minimize(cp.sum(ta)), base + [cp.abs(errs[a]) <= ta[a] for a in range(3)] + [ta <= hold])
    s2.solve(solver=cp.CLARABEL)
    axis_hold = ta.value + 0.1 * tol
    vv = cp.Variable((m, 3))
    s3 = cp.Problem(cp.Minimize(cp.sum(vv) / (3 * m)),
                    base + [cp.abs(errs[a]) <= vv[:, a] for a in range(3)] + [vv <= np.minimum(hold, axis_hold)[None, :]])
    s3.solve(solver=cp.CLARABEL)
    wall = time.perf_counter() - t0
    print(f"cvxpy + Clarabel peer: {nn} x {nn} nodes, {int(np.sqrt(m))} x {int(np.sqrt(m))} points: "
          f"{wall:.2f} s wall for the three stages (statuses {s1.status}, {s2.status}, {s3.status}); "
          f"worst {s1.value:.6f}\", axis worsts {np.round(ta.value, 6).tolist()}\", mean {s3.value:.6f}\"")


if __name__ == "__main__":
    main()
