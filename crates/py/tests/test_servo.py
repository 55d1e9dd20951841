"""vservo.Task against ViSP 3.5 (tools/visp/ibvs_4pts.cpp, the tutorial's four points):
compute_control_law on ViSP's own features at each of its 700 iterations gives ViSP's twist."""

import numpy as np
import pytest

import vservo
from conftest import ROOT

FIXTURE = ROOT / "crates" / "run" / "tests" / "fixtures" / "visp_ibvs_4pts_desired.csv"
CORNERS = np.array([[-0.1, -0.1], [0.1, -0.1], [0.1, 0.1], [-0.1, 0.1]])


def test_compute_control_law_equals_visp_at_every_iteration():
    rows = np.loadtxt(FIXTURE, delimiter=",", comments="#", skiprows=2)
    names = FIXTURE.read_text().splitlines()[1].split(",")
    col = {n: i for i, n in enumerate(names)}
    # the desired pose is 0.75 m in front of the square (cdMo of the tutorial)
    desired = np.column_stack([CORNERS / 0.75, np.full(4, 0.75)])
    task = vservo.Task(desired, interaction="desired", gain=0.5)
    assert task.dim == 8
    worst = 0.0
    for r in rows:
        xy = np.array([[r[col[f"x{i}"]], r[col[f"y{i}"]]] for i in range(4)])
        # L(s*) is what the law inverts: the current depth does not enter
        out = task.compute_control_law(np.column_stack([xy, np.ones(4)]))
        want_e = r[[col[f"e{i}"] for i in range(8)]]
        want_v = r[[col[f"v{i}"] for i in range(6)]]
        assert np.allclose(out["e"], want_e, rtol=0, atol=1e-14)
        worst = max(worst, np.abs(out["v"] - want_v).max())
    assert worst < 1e-12, worst


def test_the_task_refuses_bad_points():
    with pytest.raises(ValueError):
        vservo.Task(np.zeros((4, 2)))
    with pytest.raises(ValueError):
        vservo.Task(np.array([[0.0, 0.0, -1.0]]))
    task = vservo.Task(np.array([[0.1, 0.1, 1.0], [-0.1, 0.1, 1.0], [0.0, -0.1, 1.0]]))
    with pytest.raises(ValueError):
        task.compute_control_law(np.array([[0.1, 0.1, 1.0]]))
    with pytest.raises(ValueError):
        task.compute_control_law(np.full((3, 3), np.nan))
    with pytest.raises(ValueError):
        task.compute_control_law(np.ones((3, 3)), c_j=np.eye(5))
    with pytest.raises(ValueError):
        vservo.Task(np.ones((1, 3)), interaction="sideways")


def test_the_arm_command_moves_the_camera_as_the_law_asks():
    robot = vservo.Robot()
    q = np.array([0.0, -0.3, 0.4, 0.0, 1.0, 0.0])
    desired = np.column_stack([CORNERS / 0.75, np.full(4, 0.75)])
    current = np.column_stack([CORNERS / 0.8 + 0.02, np.full(4, 0.8)])
    task = vservo.Task(desired, interaction="desired")
    cmd = task.arm_command(robot, q, current)
    law = task.compute_control_law(current, c_j=robot.jacobian(q, frame="camera", expressed="local"))
    # far from singularities and limits every stage passes the law's joint velocities through
    assert cmd["singularity_scale"] == 1.0 and cmd["velocity_scale"] == 1.0
    assert np.allclose(cmd["q_dot"], law["v"], atol=1e-3 * np.abs(law["v"]).max())
    c_j = robot.jacobian(q, frame="camera", expressed="local")
    assert np.allclose(cmd["camera_twist"], c_j @ cmd["q_dot"], atol=1e-12)
    with pytest.raises(ValueError):
        task.arm_command(robot, np.full(6, 10.0), current)
