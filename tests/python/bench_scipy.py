"""Benchmark: the 1000-pose PUMA 560 campaign (laser tracker of unknown pose, position data)
calibrated from Python by `loopcal.calibrate_arrays`, beside a vectorised scipy script of
the same model and parameter set, in one process.

    python tests/python/bench_scipy.py          # after `pip install .` (and scipy)

The scipy script is what a user would write: DH forward kinematics vectorised over poses in
numpy, the base registered by Kabsch from the nominal predictions, then
`scipy.optimize.least_squares` (trust-region reflective, finite-difference Jacobian) over
the parameters loopcal identifies. Both start from the nominal table; the script checks that
they agree.
"""

import csv
import pathlib
import statistics
import sys
import tempfile
import time
import tomllib

import numpy as np
from scipy.optimize import least_squares

import loopcal

ROOT = pathlib.Path(__file__).resolve().parents[2]
NOMINAL = ROOT / "examples" / "puma560" / "nominal.toml"


def rot(axis, angle):
    """Rotation matrices about x (0), y (1) or z (2) by each angle (..., 3, 3)."""
    c, s = np.cos(angle), np.sin(angle)
    one, zero = np.ones_like(angle), np.zeros_like(angle)
    if axis == 0:
        m = [[one, zero, zero], [zero, c, -s], [zero, s, c]]
    elif axis == 1:
        m = [[c, zero, s], [zero, one, zero], [-s, zero, c]]
    else:
        m = [[c, -s, zero], [s, c, zero], [zero, zero, one]]
    return np.moveaxis(np.array(m), (0, 1), (-2, -1))


def tool_points(p, names, q):
    """Tool points (poses x 3) of the DH arm with parameter values `p` (by `names`)."""
    v = dict(zip(names, p))
    n = len(q)
    R = np.broadcast_to(rot(2, np.array(v["base.yaw"])) @ rot(1, np.array(v["base.pitch"])) @ rot(0, np.array(v["base.roll"])), (n, 3, 3))
    t = np.broadcast_to(np.array([v["base.x"], v["base.y"], v["base.z"]]), (n, 3))
    for j in range(q.shape[1]):
        k = j + 1
        Rz = rot(2, q[:, j] + v[f"theta{k}"])
        # A = Rz(theta + q) Tz(d) Tx(a) Rx(alpha)
        t = t + np.einsum("nij,j->ni", R, np.array([0.0, 0.0, v[f"d{k}"]]))
        R = R @ Rz
        t = t + np.einsum("nij,j->ni", R, np.array([v[f"a{k}"], 0.0, 0.0]))
        R = R @ rot(0, np.array(v[f"alpha{k}"]))
    return t + np.einsum("nij,j->ni", R, np.array([v["tool.x"], v["tool.y"], v["tool.z"]]))


def kabsch(a, b):
    """Rotation and translation with b ~ R a + t."""
    ca, cb = a.mean(0), b.mean(0)
    u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return r, cb - r @ ca


def scipy_calibration(nominal, names, free, q, xyz):
    """The scipy script: Kabsch base from the nominal predictions, then least squares."""
    p0 = np.array([nominal[n] for n in names])
    r, t = kabsch(tool_points(p0, names, q), xyz)
    # The base becomes R_reg * base(nominal): with a nominal identity base, R_reg itself.
    yaw, pitch, roll = np.arctan2(r[1, 0], r[0, 0]), -np.arcsin(r[2, 0]), np.arctan2(r[2, 1], r[2, 2])
    for n, val in zip(["base.x", "base.y", "base.z", "base.roll", "base.pitch", "base.yaw"], [*t, roll, pitch, yaw]):
        p0[names.index(n)] = val
    idx = [names.index(n) for n in free]

    def residuals(x):
        p = p0.copy()
        p[idx] = x
        return (tool_points(p, names, q) - xyz).ravel()

    sol = least_squares(residuals, p0[idx], method="trf", x_scale="jac")
    return dict(zip(free, sol.x))


def main():
    text = tomllib.loads(NOMINAL.read_text())
    nominal = {"base.x": 0.0, "base.y": 0.0, "base.z": 0.0, "base.roll": 0.0, "base.pitch": 0.0, "base.yaw": 0.0}
    for k, j in enumerate(text["robot"]["joints"], 1):
        for c in ("a", "alpha", "d", "theta"):
            nominal[f"{c}{k}"] = j[c]
    nominal.update({f"tool.{c}": v for c, v in zip("xyz", text["robot"]["tool"]["xyz"])})
    names = list(nominal)
    with tempfile.TemporaryDirectory() as tmp:
        sim = loopcal.simulate(NOMINAL, 1000, 7, tmp)
        rows = list(csv.DictReader(open(pathlib.Path(tmp) / "calibration.csv")))
        q = np.array([[float(r[f"q{i}"]) for i in range(1, 7)] for r in rows])
        xyz = np.array([[float(r[c]) for c in "xyz"] for r in rows])
        setup = sim["setup"]
        times = {"loopcal.calibrate_arrays": [], "scipy least_squares": []}
        for _ in range(5):
            t0 = time.perf_counter()
            r = loopcal.calibrate_arrays(setup, q, xyz)
            times["loopcal.calibrate_arrays"].append(time.perf_counter() - t0)
            free = list(r["arrays"]["names"])
            t0 = time.perf_counter()
            s = scipy_calibration(nominal, names, free, q, xyz)
            times["scipy least_squares"].append(time.perf_counter() - t0)
    ours = dict(zip(free, r["arrays"]["estimate"]))
    worst = max(abs(s[n] - ours[n]) / max(r["arrays"]["std"][i], 1e-12) for i, n in enumerate(free))
    print(f"1000 poses, {len(free)} parameters; median of 5 runs in one process:")
    for k, v in times.items():
        print(f"  {k:26s} {statistics.median(v) * 1e3:8.1f} ms")
    ratio = statistics.median(times["scipy least_squares"]) / statistics.median(times["loopcal.calibrate_arrays"])
    print(f"  scipy / loopcal: {ratio:.1f}; largest estimate difference {worst:.2e} standard errors")
    return 0 if worst < 1e-3 else 1


if __name__ == "__main__":
    sys.exit(main())
