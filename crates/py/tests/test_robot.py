"""vservo.Robot against the CLI (same library calls: the same bits) and against itself."""

import subprocess

import numpy as np
import pytest

import vservo
from conftest import cli_path

Q = [0.3, -0.5, 0.4, 0.2, -0.7, 1.1]


def test_fk_and_jacobian_equal_the_cli_to_the_last_bit(cli):
    robot = vservo.Robot()
    q = ",".join(repr(x) for x in Q)
    for frame in ("flange", "tool", "camera"):
        want = np.array(cli("robot", "fk", "--q", q, "--frame", frame, "--json")["pose"]["matrix"])
        got = robot.fk(np.array(Q), frame=frame)
        assert got.dtype == np.float64 and got.shape == (4, 4)
        assert np.array_equal(got, want), (frame, got - want)
    for expressed in ("base", "local"):
        out = cli("robot", "jacobian", "--q", q, "--expressed", expressed, "--json")
        want = np.array(out["jacobian"])
        got = robot.jacobian(np.array(Q), expressed=expressed)
        assert np.array_equal(got, want), (expressed, got - want)


def test_every_ik_branch_reaches_the_pose():
    robot = vservo.Robot()
    target = robot.fk(np.array(Q))
    sols = robot.ik(target)
    assert len(sols) >= 2
    branches = {tuple(sorted(s["branch"].items())) for s in sols}
    assert len(branches) == len(sols)
    for s in sols:
        assert np.allclose(robot.fk(s["q"]), target, atol=1e-9)
        assert s["position_residual"] < 1e-9
    # the one nearest a seed is the original configuration
    near = robot.ik(target, seed=np.array(Q), all=False)
    assert len(near) == 1 and np.allclose(near[0]["q"], Q, atol=1e-9)


def test_limits_and_urdf():
    robot = vservo.Robot()
    lim = robot.limits()
    assert set(lim) == {"min", "max", "max_velocity", "max_acceleration"}
    assert np.all(lim["min"] < lim["max"]) and lim["max"].shape == (6,)
    with pytest.raises(FileNotFoundError):
        vservo.Robot.from_urdf("no/such/arm.urdf")
    with pytest.raises(ValueError):
        vservo.Robot("no-such-arm")


# A UR5-like arm (not the ER20): six revolute joints with rpy origins and a camera link.
UR5_LIKE = """<?xml version="1.0"?>
<robot name="ur5_like">
  <link name="base_link"/> <link name="l1"/> <link name="l2"/> <link name="l3"/>
  <link name="l4"/> <link name="l5"/> <link name="flange"/> <link name="camera_link"/>
  {joints}
  <joint name="cam" type="fixed"><parent link="flange"/><child link="camera_link"/>
    <origin xyz="0 0.05 0.03" rpy="0 0 1.5708"/></joint>
</robot>"""

# (parent, child, xyz, rpy, axis, lower, upper, velocity)
UR5_JOINTS = [
    ("base_link", "l1", (0, 0, 0.089159), (0, 0, 0), (0, 0, 1), -3.1, 3.1, 3.15),
    ("l1", "l2", (0, 0.13585, 0), (0, 1.570796, 0), (0, 1, 0), -3.1, 3.1, 3.15),
    ("l2", "l3", (0, -0.1197, 0.425), (0, 0, 0), (0, 1, 0), -3.1, 3.1, 3.15),
    ("l3", "l4", (0, 0, 0.39225), (0, 1.570796, 0), (0, 1, 0), -3.1, 3.1, 3.2),
    ("l4", "l5", (0, 0.093, 0), (0, 0, 0), (0, 0, 1), -3.1, 3.1, 3.2),
    ("l5", "flange", (0, 0, 0.09465), (0.3, -0.2, 0.1), (0, 1, 0), -3.1, 3.1, 3.2),
]


def _ur5_urdf(path):
    joints = "\n".join(
        f'<joint name="j{i + 1}" type="revolute"><parent link="{p}"/><child link="{c}"/>'
        f'<origin xyz="{" ".join(map(str, xyz))}" rpy="{" ".join(map(str, rpy))}"/>'
        f'<axis xyz="{" ".join(map(str, ax))}"/>'
        f'<limit lower="{lo}" upper="{hi}" velocity="{v}" effort="100"/></joint>'
        for i, (p, c, xyz, rpy, ax, lo, hi, v) in enumerate(UR5_JOINTS)
    )
    path.write_text(UR5_LIKE.format(joints=joints))
    return path


def _rot(axis, angle):
    """Rodrigues' rotation matrix."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx


def _origin(xyz, rpy):
    """URDF's origin: translation, then fixed-axis roll-pitch-yaw, R = Rz(y) Ry(p) Rx(r)."""
    t = np.eye(4)
    r, p, y = rpy
    t[:3, :3] = _rot((0, 0, 1), y) @ _rot((0, 1, 0), p) @ _rot((1, 0, 0), r)
    t[:3, 3] = xyz
    return t


def _urdf_fk(q):
    """The URDF product formula, written out in numpy: prod_k O_k Rot(axis_k, q_k)."""
    t = np.eye(4)
    for qk, (_, _, xyz, rpy, ax, *_rest) in zip(q, UR5_JOINTS):
        rot = np.eye(4)
        rot[:3, :3] = _rot(ax, qk)
        t = t @ _origin(xyz, rpy) @ rot
    return t


def test_a_urdf_arm_from_python(cli, tmp_path):
    f = _ur5_urdf(tmp_path / "ur5_like.urdf")
    arm = vservo.Robot.from_urdf(f)
    rng = np.random.default_rng(4)
    for _ in range(20):
        q = rng.uniform(-3.0, 3.0, 6)
        # against the URDF's own formula, in numpy
        assert np.allclose(arm.fk(q), _urdf_fk(q), atol=1e-12), q
        # the camera is the fixed child of the flange
        cam = _urdf_fk(q) @ _origin((0, 0.05, 0.03), (0, 0, 1.5708))
        assert np.allclose(arm.fk(q, frame="camera"), cam, atol=1e-12)
        # the Jacobian against central differences of the position and of the rotation
        jac, h = arm.jacobian(q), 1e-6
        for k in range(6):
            dq = np.zeros(6)
            dq[k] = h
            a, b = arm.fk(q + dq), arm.fk(q - dq)
            assert np.allclose(jac[:3, k], (a[:3, 3] - b[:3, 3]) / (2 * h), atol=1e-7)
            w = (a[:3, :3] - b[:3, :3]) / (2 * h) @ arm.fk(q)[:3, :3].T
            assert np.allclose(jac[3:, k], [w[2, 1], w[0, 2], w[1, 0]], atol=1e-7)
    # the same bits as the CLI reading the same file
    q = [0.3, -0.5, 0.4, 0.2, -0.7, 1.1]
    want = cli("robot", "fk", "--robot", str(f), "--q", ",".join(map(repr, q)), "--json")
    assert np.array_equal(arm.fk(np.array(q)), np.array(want["pose"]["matrix"]))
    lim = arm.limits()
    assert np.allclose(lim["min"], -3.1) and np.allclose(lim["max"], 3.1)
    assert np.allclose(lim["max_velocity"], [v for *_, v in UR5_JOINTS])
    assert np.all(np.isinf(lim["max_acceleration"]))  # URDF 1.0 has no acceleration limit
    # numeric IK on an arm with no closed form reaches the pose
    target = arm.fk(np.array(q))
    sols = arm.ik(target, seed=np.array(q) + 0.1, all=False, numeric=True)
    assert sols and np.allclose(arm.fk(sols[0]["q"]), target, atol=1e-8)


def test_the_exported_er20_urdf_loads_back_as_the_er20(cli, tmp_path):
    f = tmp_path / "er20.urdf"
    subprocess.run([str(cli_path()), "robot", "urdf", "--out", str(f)], check=True, capture_output=True)
    er20, back = vservo.Robot(), vservo.Robot.from_urdf(f)
    for q in np.random.default_rng(1).uniform(-2.0, 2.0, (20, 6)):
        for frame in ("flange", "tool", "camera"):
            assert np.allclose(back.fk(q, frame=frame), er20.fk(q, frame=frame), atol=1e-12)
    with pytest.raises(ValueError):
        vservo.Robot.from_urdf(f, tip="no_such_link")
