"""Every argument of every public function and method, one at a time, replaced by each of a list
of wrong values (wrong type, NaN, infinities, negative, huge, empty, wrong shape): the call
either returns or raises a Python exception; it never crashes the interpreter and never hangs
on an infinite or huge count (each call here is bounded by the valid arguments around it).

A crash would end the pytest process (pytest's faulthandler prints where); the test's own
assertion names the call when the exception is of a kind a caller could not expect."""

import math

import numpy as np
import pytest

import vservo
from vservo import _vservo

# OverflowError: a negative or too-large Python int into an unsigned or sized Rust integer
# (PyO3's conversion); it is a clear Python exception, as the others are.
OK = (ValueError, TypeError, OSError, IndexError, OverflowError, KeyError)

WRONG = [
    None,
    math.nan,
    math.inf,
    -math.inf,
    -1,
    10**30,
    0,
    "",
    "nonsense",
    [],
    {},
    object(),
    np.zeros(0),
    np.full(6, np.nan),
    np.zeros((3, 3, 3), np.uint8),
    np.array(["a", "b"]),
]


def robot():
    return vservo.Robot()


def world():
    return vservo.World()


def detector():
    return vservo.Detector("small-detr")


def task():
    return vservo.Task(np.array([[-0.1, -0.1, 1.0], [0.1, -0.1, 1.0], [0.1, 0.1, 1.0], [-0.1, 0.1, 1.0]]))


def env():
    e = _vservo.ServoEnv(seconds=0.2)
    e.reset(0)
    return e


POSE = vservo.Robot().fk(np.zeros(6))
POINTS = np.array([[-0.09, -0.1, 1.0], [0.1, -0.1, 1.0], [0.1, 0.1, 1.0], [-0.1, 0.1, 1.0]])
RGB = np.zeros((60, 80, 3), np.uint8)
WINDOW = vservo.Predictor("bilstm-kan").window


def cases(tmp):
    """(name, function, valid keyword arguments): each call with these returns quickly."""
    return [
        ("Robot", vservo.Robot, dict(name="er20-1780", d6=0.104)),
        ("Robot.from_urdf", vservo.Robot.from_urdf, dict(path=str(tmp / "arm.urdf"), tip=None)),
        ("Robot.fk", lambda **k: robot().fk(**k), dict(q=np.zeros(6), frame="camera")),
        (
            "Robot.jacobian",
            lambda **k: robot().jacobian(**k),
            dict(q=np.zeros(6), frame="tool", expressed="local"),
        ),
        ("Robot.ik", lambda **k: robot().ik(**k), dict(pose=POSE, seed=np.zeros(6), all=True, numeric=False)),
        ("World", vservo.World, dict(scene=None)),
        ("World.set_joints", lambda **k: world().set_joints(**k), dict(q=np.zeros(6))),
        ("World.set_time", lambda **k: world().set_time(**k), dict(t=1.0)),
        ("World.object_pose", lambda **k: world().object_pose(**k), dict(i=0)),
        ("World.camera_pose", lambda **k: world().camera_pose(**k), dict(camera="side")),
        ("World.intrinsics", lambda **k: world().intrinsics(**k), dict(camera="hand")),
        ("World.render", lambda **k: world().render(**k), dict(camera="hand")),
        ("Detector", vservo.Detector, dict(weights="small-detr", threshold=0.5, models=None)),
        ("Detector.detect", lambda **k: detector().detect(**k), dict(rgb=RGB, threshold=0.5)),
        ("Task", vservo.Task, dict(desired=POINTS, interaction="mean", gain=0.5)),
        (
            "Task.compute_control_law",
            lambda **k: task().compute_control_law(**k),
            dict(current=POINTS, c_j=None),
        ),
        (
            "Task.arm_command",
            lambda **k: task().arm_command(**k),
            dict(robot=vservo.Robot(), q=np.array([0, -0.3, 0.3, 0, 0.5, 0.0]), current=POINTS, dt=0.04),
        ),
        ("Predictor", vservo.Predictor, dict(name="const-vel", models=None)),
        (
            "Predictor.predict",
            lambda **k: vservo.Predictor("bilstm-kan").predict(**k),
            dict(history=np.linspace(0, 1, 3 * WINDOW).reshape(WINDOW, 3)),
        ),
        (
            "trajectory",
            vservo.trajectory,
            dict(seed=0, speed_scale=1.0, solver="pso", table7_as_printed=False, d6=0.104),
        ),
        (
            "dataset",
            vservo.dataset,
            dict(trajectories=2, seed=0, speed_scale=None, joints=True, solver="pso"),
        ),
        (
            "ServoEnv",
            _vservo.ServoEnv,
            dict(
                scenario="static",
                detector="oracle",
                action="twist",
                seconds=0.2,
                models=None,
                reward=None,
                start_azimuth=0.35,
            ),
        ),
        ("ServoEnv.reset", lambda **k: _vservo.ServoEnv(seconds=0.2).reset(**k), dict(seed=1)),
        ("ServoEnv.step", lambda **k: env().step(**k), dict(action=np.zeros(6))),
        (
            "voc_dataset",
            vservo.voc_dataset,
            dict(out=str(tmp / "voc"), images=2, seed=0, close_views=0.5, png=False, randomize=True),
        ),
        (
            "evaluate",
            vservo.evaluate,
            dict(weights="small-detr", data=str(tmp / "eval"), split="train", models=None),
        ),
        (
            "run",
            vservo.run,
            dict(
                scenario="static",
                detector="oracle",
                predictor="none",
                seed=0,
                seconds=0.2,
                latency=1,
                models=None,
                progress=None,
            ),
        ),
        ("scenario_toml", vservo.scenario_toml, dict(name_or_path="moving")),
    ]


@pytest.fixture(scope="module")
def tmp(tmp_path_factory, cli):
    d = tmp_path_factory.mktemp("sweep")
    cli_urdf = d / "arm.urdf"
    import subprocess

    from conftest import cli_path

    subprocess.run([str(cli_path()), "robot", "urdf", "--out", str(cli_urdf)], check=True, capture_output=True)
    vservo.voc_dataset(d / "eval", images=2, seed=1)
    return d


def ids():
    import pathlib

    return [c[0] for c in cases(pathlib.Path("."))]


@pytest.mark.parametrize("index", range(len(ids())), ids=ids())
def test_each_argument_of_each_function_refuses_wrong_values_cleanly(tmp, index, monkeypatch):
    monkeypatch.chdir(tmp)  # a wrong value taken as a relative path writes in here
    name, fn, valid = cases(tmp)[index]
    fn(**valid)  # the valid call works, so each failure below is the wrong value's
    for arg in valid:
        for bad in WRONG:
            kwargs = dict(valid, **{arg: bad})
            try:
                fn(**kwargs)
            except OK:
                continue
            except Exception as e:  # pragma: no cover - the assertion's message is the point
                pytest.fail(f"{name}({arg}={bad!r}) raised {type(e).__name__}: {e}")
            # a number that is not finite is never a valid value of any argument
            assert not _not_finite(bad), f"{name}({arg}={bad!r}) was accepted"


def _not_finite(v):
    if isinstance(v, float):
        return not math.isfinite(v)
    return isinstance(v, np.ndarray) and v.dtype.kind == "f" and v.size > 0 and not np.isfinite(v).all()
