"""Independent numpy reference of vservo-plan's 3-5-3 core, for parity tests.

Unlike the Rust crate (closed form), the coefficients here come from the general 14 x 14
linear system (numpy.linalg.solve), and the peaks from numpy.roots of the derivative
polynomials (companion-matrix eigenvalues) instead of bracketed Newton. The exact ratio search
is the same deterministic algorithm as crates/plan/src/ratio.rs (coarse grid N = 48, 4 starts,
9 x 9 zooming lattice down to 1e-10).

Usage: plan353.py --fixture PATH | --timing
"""

import argparse
import json
import math
import time

import numpy as np

DEG = math.pi / 180.0
# ER20-1780 limits (crates/robot/src/chain.rs), rad, rad/s, rad/s^2.
QMIN = np.array([-180, -160, -80, -180, -140, -360]) * DEG
QMAX = np.array([180, 95, 170, 180, 140, 360]) * DEG
VMAX = np.array([185, 185, 210, 480, 410, 705]) * DEG
AMAX = np.array([1000, 900, 1350, 3000, 2100, 4600]) * DEG


def coefficients(p, t):
    """14 coefficients [a0..a3, b0..b5, c0..c3] from the general 14 x 14 system."""
    m = np.zeros((14, 14))
    rhs = np.zeros(14)
    offs, orders = [0, 4, 10], [3, 5, 3]

    def basis(order, d, s):
        out = np.zeros(order + 1)
        for k in range(d, order + 1):
            out[k] = math.prod(range(k - d + 1, k + 1)) * s ** (k - d)
        return out

    row = 0

    def put(seg, d, s, sign):
        m[row, offs[seg]:offs[seg] + orders[seg] + 1] += sign * basis(orders[seg], d, s)

    for seg, s, val in [(0, 0, p[0]), (0, t[0], p[1]), (1, 0, p[1]), (1, t[1], p[2]),
                        (2, 0, p[2]), (2, t[2], p[3])]:
        put(seg, 0, s, 1.0)
        rhs[row] = val
        row += 1
    for seg, s in [(0, 0.0), (2, t[2])]:
        for d in (1, 2):
            put(seg, d, s, 1.0)
            row += 1
    for a, sa, b in [(0, t[0], 1), (1, t[1], 2)]:
        for d in (1, 2):
            put(a, d, sa, 1.0)
            put(b, d, 0.0, -1.0)
            row += 1
    return np.linalg.solve(m, rhs)


def _real_roots_in(c, lo, hi):
    """Real roots of sum c_k s^k strictly inside (lo, hi)."""
    c = np.trim_zeros(np.asarray(c, dtype=float), "b")
    if len(c) < 2:
        return []
    r = np.roots(c[::-1])
    r = r[np.abs(r.imag) <= 1e-9 * (1 + np.abs(r.real))].real
    return [x for x in r if lo < x < hi]


def segment_peaks(c, t):
    c = np.asarray(c, dtype=float)
    v = np.polynomial.polynomial.polyder(c)
    a = np.polynomial.polynomial.polyder(v)
    j = np.polynomial.polynomial.polyder(a)
    ev = np.polynomial.polynomial.polyval
    vel = max(abs(ev(s, v)) for s in [0.0, t] + _real_roots_in(a, 0, t))
    acc = max(abs(ev(s, a)) for s in [0.0, t] + _real_roots_in(j, 0, t))
    qs = [ev(s, c) for s in [0.0, t] + _real_roots_in(v, 0, t)]
    return vel, acc, min(qs), max(qs)


def joint_peaks(coef, t):
    segs = [(coef[:4], t[0]), (coef[4:10], t[1]), (coef[10:], t[2])]
    ps = [segment_peaks(c, tt) for c, tt in segs]
    return (max(p[0] for p in ps), max(p[1] for p in ps),
            min(p[2] for p in ps), max(p[3] for p in ps))


def evaluate(w, t):
    """Per-joint peaks for durations t; w is 4 x 6 waypoints."""
    return [joint_peaks(coefficients(w[:, j], t), t) for j in range(6)]


def min_total(w, r1, r2):
    r3 = 1.0 - r1 - r2
    if not (r1 > 0 and r2 > 0 and r3 > 0):
        return math.inf
    pk = evaluate(w, [r1, r2, r3])
    for j, (_, _, lo, hi) in enumerate(pk):
        if lo < QMIN[j] - 1e-9 or hi > QMAX[j] + 1e-9:
            return math.inf
    k = max(max(pk[j][0] / VMAX[j], math.sqrt(pk[j][1] / AMAX[j])) for j in range(6))
    return k


def ratio_search(w, grid=48, starts=4, tol=1e-10):
    coarse = []
    for i in range(1, grid):
        for jj in range(1, grid - i):
            r1, r2 = i / grid, jj / grid
            c = min_total(w, r1, r2)
            if math.isfinite(c):
                coarse.append((c, r1, r2))
    coarse.sort(key=lambda x: x[0])
    best = coarse[0]
    for c, x, y in coarse[:starts]:
        h = 1.0 / grid
        guard = 0
        while h >= tol and guard < 400:
            guard += 1
            bc, bx, by = c, x, y
            for a in range(-4, 5):
                for b in range(-4, 5):
                    if a == 0 and b == 0:
                        continue
                    px, py = x + h * a / 4.0, y + h * b / 4.0
                    pc = min_total(w, px, py)
                    if pc < bc:
                        bc, bx, by = pc, px, py
            if bx == x and by == y:
                h *= 0.5
            c, x, y = bc, bx, by
        if c < best[0]:
            best = (c, x, y)
    c, r1, r2 = best
    return [c * r1, c * r2, c * (1 - r1 - r2)], c


def cases():
    rng = np.random.default_rng(2024)
    out = [np.array([[0.0, 0, 0, 0, 0, 0], [0.6, -0.3, 0.4, 1.0, -0.5, 0.8],
                     [1.2, 0.2, 0.1, -0.4, 0.6, 2.0], [0.9, 0.5, -0.2, 0.3, 1.0, 1.0]])]
    while len(out) < 4:
        mid = (QMIN + QMAX) / 2
        half = (QMAX - QMIN) / 2
        w = mid + 0.5 * half * rng.uniform(-1, 1, size=(4, 6))
        if math.isfinite(min_total(w, 1 / 3, 1 / 3)):
            out.append(w)
    return out


def fixture(path):
    rng = np.random.default_rng(7)
    items = []
    for w in cases():
        t = list(rng.uniform(0.3, 2.0, size=3))
        coefs = [coefficients(w[:, j], t).tolist() for j in range(6)]
        peaks = [list(p) for p in evaluate(w, t)]
        opt, total = ratio_search(w)
        items.append({"waypoints": w.tolist(), "durations": t, "coefficients": coefs,
                      "peaks": peaks, "optimum_durations": opt, "optimum_total": total})
    doc = {"source": "tools/plan/plan353.py (numpy " + np.__version__ + ")",
           "limits": {"qmin": QMIN.tolist(), "qmax": QMAX.tolist(),
                      "vmax": VMAX.tolist(), "amax": AMAX.tolist()},
           "cases": items}
    with open(path, "w") as f:
        json.dump(doc, f, indent=1)
        f.write("\n")
    print(f"wrote {path} ({len(items)} cases)")


def timing():
    w = cases()[0]
    t = [0.9, 1.3, 0.7]
    n = 300
    t0 = time.perf_counter()
    for _ in range(n):
        evaluate(w, t)
    dt = (time.perf_counter() - t0) / n
    print(f"numpy candidate evaluation (6 joints, exact peaks): {dt * 1e6:.1f} us")


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--fixture")
    ap.add_argument("--timing", action="store_true")
    a = ap.parse_args()
    if a.fixture:
        fixture(a.fixture)
    if a.timing:
        timing()
