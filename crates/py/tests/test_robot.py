"""vservo.Robot against the CLI (same library calls: the same bits) and against itself."""

import numpy as np
import pytest

import vservo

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
