"""A sweep of bad input over every public function: each is a Python exception (ValueError,
TypeError, OSError, IndexError), never a crash of the interpreter."""

import numpy as np
import pytest

import vservo

BAD_VECTORS = [
    np.zeros(5),
    np.zeros(7),
    np.array([np.nan, 0, 0, 0, 0, 0]),
    np.array([np.inf, 0, 0, 0, 0, 0]),
    np.zeros((2, 6)),
    np.array(["a"] * 6),
    "not an array",
    None,
    np.zeros(0),
]

BAD_POSES = [
    np.zeros((4, 4)),
    np.eye(3),
    np.full((4, 4), np.nan),
    np.eye(4) * 2,
    np.zeros((4, 4, 1)),
    "pose",
]

OK_EXCEPTIONS = (ValueError, TypeError, OSError, IndexError)


@pytest.mark.parametrize("q", BAD_VECTORS, ids=repr)
def test_robot_refuses_bad_joints(q):
    robot = vservo.Robot()
    for call in (robot.fk, robot.jacobian):
        with pytest.raises(OK_EXCEPTIONS):
            call(q)
    world = vservo.World()
    with pytest.raises(OK_EXCEPTIONS):
        world.set_joints(q)


@pytest.mark.parametrize("pose", BAD_POSES, ids=lambda p: repr(p)[:30])
def test_ik_refuses_bad_poses(pose):
    with pytest.raises(OK_EXCEPTIONS):
        vservo.Robot().ik(pose)


def test_unreachable_and_odd_options():
    robot = vservo.Robot()
    far = np.eye(4)
    far[0, 3] = 10.0
    with pytest.raises(ValueError, match="(?i)reach"):
        robot.ik(far)
    with pytest.raises(ValueError, match="frame"):
        robot.fk(np.zeros(6), frame="elbow")
    with pytest.raises(ValueError, match="expressed"):
        robot.jacobian(np.zeros(6), expressed="sideways")
    with pytest.raises(ValueError):
        vservo.Robot(d6=float("nan"))
    # a non-contiguous view is read as it is
    q = np.zeros(12)[::2]
    assert np.array_equal(robot.fk(q), robot.fk(np.zeros(6)))


def test_world_detector_and_run_refuse_bad_input():
    world = vservo.World()
    with pytest.raises(ValueError):
        world.render("top")
    with pytest.raises(ValueError):
        world.set_time(float("nan"))
    with pytest.raises(IndexError):
        world.object_pose(10_000)
    with pytest.raises(OSError):
        vservo.World("no/such/scene.toml")
    with pytest.raises(OSError):
        vservo.Detector("no/such/folder")
    with pytest.raises(ValueError):
        vservo.Detector(threshold=2.0)
    det = vservo.Detector("small-detr")
    for rgb in (
        np.zeros((10, 10), np.uint8),
        np.zeros((10, 10, 4), np.uint8),
        np.zeros((0, 10, 3), np.uint8),
        np.zeros((10, 10, 3), np.float32),
        "image",
    ):
        with pytest.raises(OK_EXCEPTIONS):
            det.detect(rgb)
    with pytest.raises(ValueError):
        vservo.run(scenario="no-such-scenario")
    with pytest.raises(ValueError):
        vservo.run(seconds=-1.0)
    with pytest.raises(ValueError):
        vservo.run(latency="soon")
    with pytest.raises(ValueError):
        vservo.run(detector="no-such-detector")
    with pytest.raises(ValueError):
        vservo.run(predictor="no-such-predictor")
    with pytest.raises(OSError):
        vservo.evaluate("small-detr", "no/such/voc")


def test_env_refuses_bad_input():
    env = vservo._vservo.ServoEnv()
    with pytest.raises(ValueError, match="reset"):
        env.step(np.zeros(6))
    env.reset(0)
    for a in BAD_VECTORS:
        with pytest.raises(OK_EXCEPTIONS):
            env.step(a)
    with pytest.raises(ValueError):
        vservo._vservo.ServoEnv(action="teleport")
    with pytest.raises(ValueError):
        vservo._vservo.ServoEnv(reward={"bonus": 1.0})
    with pytest.raises(ValueError):
        vservo._vservo.ServoEnv(reward={"error_scale_px": 0.0})
    with pytest.raises(ValueError):
        vservo._vservo.ServoEnv(start_azimuth=float("nan"))
