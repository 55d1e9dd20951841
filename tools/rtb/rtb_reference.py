#!/usr/bin/env python3
"""Reference kinematics fixture for the ESTUN ER20-1780 from Peter Corke's
roboticstoolbox-python (rtb).

Writes crates/robot/tests/fixtures/rtb_er20.json (path overridable with argv[1]).

Standard DH table = paper's Table 4 with alpha4 corrected to -pi/2.
Conventions of the fixture (all rtb's own):
  * q is the joint coordinate vector handed to rtb; rtb adds `offset` itself
    (theta_i = q_i + offset_i).
  * T = robot.fkine(q).A: flange pose (frame 6) in the base, no base/tool transform.
  * J0 = robot.jacob0(q), Je = robot.jacobe(q): geometric Jacobians, rows
    (vx, vy, vz, wx, wy, wz), i.e. [v; w]; J0 in base frame, Je in frame 6.
  * manipulability = robot.manipulability(q) (Yoshikawa, all 6 axes).
  * frames[i-1] = pose of DH frame i in the base, i = 1..6 (base excluded),
    accumulated from link.A(q_i) and cross-checked against fkine_all.
"""

import json
import math
import os
import sys
from importlib.metadata import version

import numpy as np
import roboticstoolbox as rtb
from roboticstoolbox import DHRobot, RevoluteDH

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.abspath(os.path.join(HERE, "..", ".."))
OUT = (
    sys.argv[1]
    if len(sys.argv) > 1
    else os.path.join(REPO, "crates", "robot", "tests", "fixtures", "rtb_er20.json")
)

PI = math.pi
# d (m), a (m), alpha (rad), offset (rad)
DH = [
    (0.5, 0.2, PI / 2, 0.0),
    (0.0, 0.79, 0.0, PI / 2),
    (0.0, 0.14, PI / 2, 0.0),
    (0.78, 0.0, -PI / 2, 0.0),
    (0.0, 0.0, PI / 2, 0.0),
    (0.104, 0.0, 0.0, 0.0),
]
QLIM_DEG = [(-180, 180), (-160, 95), (-80, 170), (-180, 180), (-140, 140), (-360, 360)]
QLIM = [(math.radians(lo), math.radians(hi)) for lo, hi in QLIM_DEG]
SEED = 20261213
N_RANDOM = 32


def make_robot() -> DHRobot:
    return DHRobot(
        [
            RevoluteDH(d=d, a=a, alpha=alpha, offset=off, qlim=list(ql))
            for (d, a, alpha, off), ql in zip(DH, QLIM)
        ],
        name="ESTUN ER20-1780",
        manufacturer="ESTUN",
    )


def mat(M) -> list:
    return [[float(x) for x in row] for row in np.asarray(M)]


def configurations() -> list:
    lo = np.array([l for l, _ in QLIM])
    hi = np.array([h for _, h in QLIM])
    special = [
        ("zeros", np.zeros(6)),
        ("q5_0.3", np.array([0, 0, 0, 0, 0.3, 0.0])),
        ("wrist_singular", np.array([0.4, -0.3, 0.5, 0.7, 0.0, -0.2])),
        ("pm1_clipped", np.clip(np.array([1.0, -1, 1, -1, 1, -1]), lo, hi)),
    ]
    rng = np.random.default_rng(SEED)
    rand = rng.uniform(lo, hi, size=(N_RANDOM, 6))
    return special + [(f"random_{k:02d}", q) for k, q in enumerate(rand)]


def main() -> None:
    robot = make_robot()
    print(robot)

    T0 = robot.fkine(np.zeros(6)).A
    t0 = T0[:3, 3]
    print("fkine(zeros) translation:", t0.tolist())
    if not np.allclose(t0, [1.084, 0.0, 1.430], atol=1e-12):
        sys.exit(f"sanity check failed: fkine(zeros) translation {t0} != (1.084, 0, 1.430)")
    print("sanity check OK: (1.084, 0, 1.430)")

    samples = []
    for name, q in configurations():
        q = np.asarray(q, dtype=float)
        T = robot.fkine(q).A
        J0 = robot.jacob0(q)
        Je = robot.jacobe(q)
        m = float(robot.manipulability(q))

        frames = []
        A = np.eye(4)
        for link, qi in zip(robot.links, q):
            A = A @ link.A(qi).A
            frames.append(A.copy())
        # cross-checks
        fa = robot.fkine_all(q)
        fa = [x.A for x in fa]
        if len(fa) == 7:  # includes the base frame
            fa = fa[1:]
        assert len(fa) == 6
        for Fa, Fb in zip(fa, frames):
            assert np.allclose(Fa, Fb, atol=1e-12)
        assert np.allclose(frames[-1], T, atol=1e-12)
        # [v; w] ordering: top rows are d(p)/dq, bottom rows are the joint axes z_{i-1}
        z_prev = [np.array([0, 0, 1.0])] + [F[:3, 2] for F in frames[:-1]]
        assert np.allclose(J0[3:, :], np.array(z_prev).T, atol=1e-12)

        samples.append(
            {
                "name": name,
                "q": [float(x) for x in q],
                "T": mat(T),
                "J0": mat(J0),
                "Je": mat(Je),
                "manipulability": m,
                "frames": [mat(F) for F in frames],
            }
        )

    doc = {
        "source": {
            "tool": "roboticstoolbox-python (Peter Corke)",
            "roboticstoolbox-python": version("roboticstoolbox-python"),
            "spatialmath-python": version("spatialmath-python"),
            "numpy": np.__version__,
            "python": sys.version.split()[0],
            "script": "tools/rtb/rtb_reference.py",
            "generator": "tools/rtb/make_fixture.sh",
        },
        "robot": "ESTUN ER20-1780",
        "convention": "standard DH, theta_i = q_i + offset_i; T = fkine(q).A (flange in base, "
        "no base/tool); J0/Je = jacob0/jacobe, rows [vx vy vz wx wy wz]; "
        "manipulability = Yoshikawa sqrt(det(J0 J0^T)); frames[i-1] = frame i in base, i=1..6",
        "dh": [
            {"joint": j + 1, "d": d, "a": a, "alpha": al, "offset": off,
             "qlim_deg": list(QLIM_DEG[j]), "qlim": list(QLIM[j])}
            for j, (d, a, al, off) in enumerate(DH)
        ],
        "rng": {"numpy_default_rng_seed": SEED, "n_random": N_RANDOM,
                "draw": "rng.uniform(lo, hi, size=(32, 6)) after 4 special configurations"},
        "fkine_zeros_translation": [float(x) for x in t0],
        "samples": samples,
    }

    # one DH row / sample per line: compact but diffable; floats are Python repr
    # (shortest round-trip, so exact)
    parts = []
    for k, v in doc.items():
        if isinstance(v, list) and v and isinstance(v[0], dict):
            body = ",\n".join("  " + json.dumps(x, separators=(",", ":")) for x in v)
            parts.append(f" {json.dumps(k)}: [\n{body}\n ]")
        else:
            parts.append(f" {json.dumps(k)}: {json.dumps(v)}")
    text = "{\n" + ",\n".join(parts) + "\n}\n"
    assert json.loads(text) == doc
    os.makedirs(os.path.dirname(OUT), exist_ok=True)
    with open(OUT, "w") as f:
        f.write(text)
    print(f"wrote {OUT}: {len(samples)} samples, {len(text)} bytes")


if __name__ == "__main__":
    main()
