#!/usr/bin/env python3
"""Per-call timings of roboticstoolbox-python kinematics for the ESTUN ER20-1780.

Writes tools/rtb/rtb_timings.json (path overridable with argv[1]) and prints a table.
Each entry: timeit, number of calls chosen by Timer.autorange (>= 0.2 s per repeat),
5 repeats; "best_us" is the best repeat, "median_us" the median, per call.
IK entries loop over a fixed list of reachable targets (made from random q), so
their per-call time is the mean over those targets, and "success_rate" is
measured on one pass with the solution verified by fkine.
"""

import json
import os
import platform
import statistics
import sys
import time
import timeit
from importlib.metadata import version

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from rtb_reference import QLIM, make_robot  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = sys.argv[1] if len(sys.argv) > 1 else os.path.join(HERE, "rtb_timings.json")
REPEAT = 5
N_IK = 50
SEED = 20261214


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def bench(stmt, per_loop: int = 1) -> dict:
    """stmt: zero-arg callable. per_loop: calls made by one stmt() (for IK loops)."""
    t = timeit.Timer(stmt)
    number, _ = t.autorange()
    number = max(number, 1)
    # autorange stops at >= 0.2 s; use a bit more for stability
    number = max(1, int(number * 2.5))
    runs = t.repeat(repeat=REPEAT, number=number)
    per = [r / number / per_loop * 1e6 for r in runs]
    return {
        "best_us": min(per),
        "median_us": statistics.median(per),
        "calls_per_repeat": number * per_loop,
        "repeats": REPEAT,
    }


def pose_err(T, Tgoal) -> float:
    return float(np.max(np.abs(np.asarray(T) - np.asarray(Tgoal))))


def ik_success(solve, targets, fk) -> tuple:
    """Success as the solver reports it (rtb's tol is on E = 0.5 e^T e, so a
    'success' can still be ~1e-3 m off); also the worst and median pose errors."""
    ok, pos, rot = 0, [], []
    for T in targets:
        sol = solve(T)
        if sol.success:
            ok += 1
            Tq = np.asarray(fk(sol.q))
            T = np.asarray(T)
            pos.append(float(np.linalg.norm(Tq[:3, 3] - T[:3, 3])))
            rot.append(float(np.max(np.abs(Tq[:3, :3] - T[:3, :3]))))
    err = {
        "pos_err_m_median": statistics.median(pos) if pos else None,
        "pos_err_m_max": max(pos) if pos else None,
        "rot_err_max_elem": max(rot) if rot else None,
    }
    return ok / len(targets), err


def main() -> None:
    robot = make_robot()
    ets = robot.ets()
    lo = np.array([l for l, _ in QLIM])
    hi = np.array([h for _, h in QLIM])
    rng = np.random.default_rng(SEED)
    q = rng.uniform(lo, hi)
    qs = rng.uniform(lo, hi, size=(N_IK, 6))
    targets_se3 = [robot.fkine(x) for x in qs]
    targets = [T.A for T in targets_se3]
    fk = lambda x: robot.fkine(x).A  # noqa: E731

    results: dict = {}
    notes: dict = {}

    def run(name, stmt, per_loop=1, **extra):
        print(f"  timing {name} ...", flush=True)
        r = bench(stmt, per_loop)
        r.update(extra)
        results[name] = r

    run("robot.fkine(q)", lambda: robot.fkine(q))
    run("robot.jacob0(q)", lambda: robot.jacob0(q))
    run("robot.fkine(q) + robot.jacob0(q)", lambda: (robot.fkine(q), robot.jacob0(q)))
    run("robot.jacobe(q)", lambda: robot.jacobe(q))
    run("robot.manipulability(q)", lambda: robot.manipulability(q))

    # ETS fast path (C extension)
    assert np.allclose(ets.fkine(q).A, robot.fkine(q).A, atol=1e-12)
    assert np.allclose(ets.jacob0(q), robot.jacob0(q), atol=1e-12)
    run("ets.fkine(q)", lambda: ets.fkine(q))
    run("ets.jacob0(q)", lambda: ets.jacob0(q))
    run("ets.fkine(q) + ets.jacob0(q)", lambda: (ets.fkine(q), ets.jacob0(q)))

    # Numerical IK. robot.ikine_LM -> ETS.ikine_LM -> IK_LM (pure Python/NumPy);
    # ets.ik_LM -> IK_LM_c (C++). Both start from random q0 (rtb default) with
    # restarts up to slimit=100, ilimit=30, tol=1e-6.
    def loop(f):
        return lambda: [f(T) for T in targets]

    rate, err = ik_success(lambda T: robot.ikine_LM(T), targets, fk)
    run("robot.ikine_LM(T)", loop(lambda T: robot.ikine_LM(T)), per_loop=N_IK,
        success_rate=rate, **err, n_targets=N_IK, note="pure Python IK_LM class (not C++)")
    rate, err = ik_success(lambda T: robot.ikine_LM(T, q0=np.zeros(6)), targets, fk)
    run("robot.ikine_LM(T, q0=0)", loop(lambda T: robot.ikine_LM(T, q0=np.zeros(6))),
        per_loop=N_IK, success_rate=rate, **err, n_targets=N_IK)
    if hasattr(ets, "ik_LM"):
        rate, err = ik_success(lambda T: ets.ik_LM(T), targets, fk)
        run("ets.ik_LM(T)", loop(lambda T: ets.ik_LM(T)), per_loop=N_IK,
            success_rate=rate, **err, n_targets=N_IK, note="C++ IK_LM_c")
        rate, err = ik_success(lambda T: ets.ik_LM(T, q0=np.zeros(6)), targets, fk)
        run("ets.ik_LM(T, q0=0)", loop(lambda T: ets.ik_LM(T, q0=np.zeros(6))),
            per_loop=N_IK, success_rate=rate, **err, n_targets=N_IK)
    else:
        notes["ets.ik_LM"] = "not available"

    # Analytic IK
    if hasattr(robot, "ikine_a"):
        rate, err = ik_success(lambda T: robot.ikine_a(T), targets_se3, fk)
        run("robot.ikine_a(T)", loop(lambda T: robot.ikine_a(T)), per_loop=N_IK,
            success_rate=rate, **err)
    else:
        notes["robot.ikine_a"] = (
            "not available: DHRobot has no ikine_a (only hand-written model subclasses, "
            "e.g. models.DH.Puma560, define it)"
        )
    if hasattr(robot, "analytic_ik"):
        try:
            t0 = time.perf_counter()
            solver = robot.analytic_ik()
            derive_s = time.perf_counter() - t0
            notes["robot.analytic_ik()"] = (
                f"{type(solver).__name__}, symbolic derivation {derive_s:.2f} s once "
                f"(SymPy + python-flint); then per pose:"
            )
            rate, err = ik_success(lambda T: robot.ikine_analytic(T), targets, fk)
            run("robot.ikine_analytic(T)", loop(lambda T: robot.ikine_analytic(T)),
                per_loop=N_IK, success_rate=rate, **err, n_targets=N_IK,
                note="closed form, nearest to q0=0 within limits")
            nsol = [len(solver.solve(T).q) for T in targets]
            found = sum(
                any(np.allclose(np.angle(np.exp(1j * (s - x))), 0, atol=1e-6)
                    for s in solver.solve(T).q)  # equal modulo 2 pi
                for T, x in zip(targets, qs)
            )
            run("analytic_ik().solve(T) (all solutions)", loop(lambda T: solver.solve(T)),
                per_loop=N_IK, n_targets=N_IK,
                solutions_per_pose_min=min(nsol), solutions_per_pose_max=max(nsol),
                generating_q_found=f"{found}/{N_IK}")
        except Exception as e:  # noqa: BLE001
            notes["robot.analytic_ik()"] = f"failed: {type(e).__name__}: {e}"

    doc = {
        "source": {
            "roboticstoolbox-python": version("roboticstoolbox-python"),
            "spatialmath-python": version("spatialmath-python"),
            "numpy": np.__version__,
            "python": sys.version.split()[0],
            "script": "tools/rtb/rtb_timing.py",
        },
        "machine": {
            "cpu_model": cpu_model(),
            "logical_cpus": os.cpu_count(),
            "platform": platform.platform(),
        },
        "method": "timeit, per call in microseconds; best and median of 5 repeats; "
        "single-threaded Python calls",
        "results": results,
        "notes": notes,
    }
    with open(OUT, "w") as f:
        json.dump(doc, f, indent=1)
        f.write("\n")

    print(f"\nCPU: {doc['machine']['cpu_model']}  python {doc['source']['python']}  "
          f"rtb {doc['source']['roboticstoolbox-python']}  numpy {np.__version__}")
    w = max(len(k) for k in results)
    print(f"{'call':<{w}}  {'best us':>10}  {'median us':>10}  success")
    for k, r in results.items():
        sr = f"{r['success_rate'] * 100:.0f}%" if "success_rate" in r else ""
        pe = f"  max pos err {r['pos_err_m_max']:.1e} m" if r.get("pos_err_m_max") is not None else ""
        print(f"{k:<{w}}  {r['best_us']:>10.2f}  {r['median_us']:>10.2f}  {sr}{pe}")
    for k, v in notes.items():
        print(f"note: {k}: {v}")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
