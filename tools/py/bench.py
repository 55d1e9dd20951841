#!/usr/bin/env python3
"""Speed of vservo from Python: the cost of one `Robot.fk` call (to set beside the Rust
criterion figure of `cargo bench -p vservo-robot --bench kinematics`, the overhead being the
difference), and the Gymnasium environment's steps per second without and with images.

    python3 tools/py/bench.py [--json]

Run with the package installed (pip install ./crates/py, or the wheel .ci/run packs); say
which build it was (a maturin release build, or the test build's dev profile, whose
workspace crates are at opt-level 1).
"""

import argparse
import json
import timeit

import numpy as np

import vservo
import vservo.gym


def per_call(stmt, number, repeat=7):
    """Best of `repeat` means over `number` calls (s per call)."""
    return min(timeit.repeat(stmt, number=number, repeat=repeat)) / number


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    robot = vservo.Robot()
    q = np.array([0.3, -0.5, 0.4, 0.2, -0.7, 1.1])
    noop = per_call(lambda: None, 200_000)
    fk = per_call(lambda: robot.fk(q), 100_000)
    out = {
        "python_noop_call_ns": noop * 1e9,
        "fk_call_ns": fk * 1e9,
        "jacobian_call_ns": per_call(lambda: robot.jacobian(q), 100_000) * 1e9,
    }
    for image in (False, True):
        env = vservo.gym.ServoEnv(seconds=3600, image=image)
        env.reset(seed=0)
        zero = np.zeros(6)
        env.step(zero)
        n = 300
        t = timeit.timeit(lambda: env.step(zero), number=n)
        out[f"env_steps_per_s_{'image' if image else 'no_image'}"] = n / t
    if a.json:
        print(json.dumps(out, indent=2))
    else:
        for k, v in out.items():
            print(f"{k:32} {v:12.1f}")


if __name__ == "__main__":
    main()
