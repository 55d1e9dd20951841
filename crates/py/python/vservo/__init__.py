"""vservo: image-based visual servoing of a 6-DOF arm, from Python.

The Rust crates of vservo (https://example.invalid/vservo) behind a small Python API; nothing
is implemented twice. Units are SI and radians; poses are 4x4 float64 arrays (``a_m_b``: frame
``b`` in frame ``a``), images uint8 H x W x 3 (RGB), depth float32 H x W (m).

>>> import vservo
>>> robot = vservo.Robot()                       # the ESTUN ER20-1780 of the paper
>>> robot.fk([0, 0, 0, 0, 0, 0])[:3, 3]          # flange position (m)
array([1.084, 0.   , 1.43 ])
>>> report, trace = vservo.run(scenario="static", seconds=10)
>>> report["converged"]
True

Parts:
    Robot      forward and inverse kinematics, Jacobians (``vservo robot``)
    World      the embedded simulator: joints, motion clock, renders (``vservo sim``)
    trajectory one 3-5-3 trajectory timed by PSO: waypoints, times, samples (``vservo plan trajectory``)
    dataset    the paper's 3-5-3 trajectory dataset as columns (``vservo plan dataset``)
    Predictor  a motion predictor (bilstm-kan, a model folder, a baseline) on a history
    Task       the IBVS task on points: compute_control_law, as ViSP's vpServo
    Detector   a DETR folder or committed model on RGB images (``vservo detect infer``)
    voc_dataset  a PASCAL VOC data set of random scenes (``vservo sim dataset``)
    evaluate   VOC07 evaluation of a DETR (``vservo detect eval``)
    run        one closed-loop run: report and trace arrays (``vservo run``)
    vservo.gym     the servo task as a Gymnasium environment (``vservo/Servo-v0``)
    vservo.suite   the benchmark suite, in-process or on Ray (``vservo run --suite``)

Bad input raises ValueError (or TypeError for a wrong dtype), a missing file OSError; nothing a
caller passes crashes the interpreter.
"""

from __future__ import annotations

from typing import Any, Callable, Dict, Optional, Tuple, Union

import numpy as np

from . import _vservo
from ._vservo import (
    Detector,
    Predictor,
    Robot,
    Task,
    World,
    __version__,
    evaluate,
    scenario_toml,
    voc_dataset,
)
from ._vservo import plan_trajectory as trajectory

__all__ = [
    "Robot",
    "World",
    "Detector",
    "Predictor",
    "Task",
    "evaluate",
    "voc_dataset",
    "dataset",
    "trajectory",
    "run",
    "scenario_toml",
    "columns",
    "__version__",
]


def _flatten(rec: Dict[str, Any], prefix: str = "") -> Dict[str, Any]:
    out: Dict[str, Any] = {}
    for k, v in rec.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _column(values: list) -> Any:
    """float64 for numbers (None -> nan), a 2-D float64 array for equal-length number lists,
    else a list."""
    present = [v for v in values if v is not None]
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return np.array([np.nan if v is None else v for v in values], dtype=np.float64)
    if all(isinstance(v, bool) for v in present):
        return np.array([bool(v) for v in values])
    if present and all(isinstance(v, list) for v in present):
        shapes = {np.shape(v) for v in present}
        if len(shapes) == 1:
            shape = shapes.pop()
            try:
                filler = np.full(shape, np.nan)
                return np.array(
                    [filler if v is None else np.asarray(v, dtype=np.float64) for v in values]
                )
            except (TypeError, ValueError):
                pass
    return values


def columns(records: list) -> Dict[str, Any]:
    """Records (a list of dicts, as in trace.json) as columns: nested keys joined with ".",
    numbers as float64 arrays (None -> nan), fixed-size number lists as 2-D arrays."""
    flat = [_flatten(r) for r in records]
    keys: Dict[str, None] = {}
    for r in flat:
        for k in r:
            keys.setdefault(k, None)
    return {k: _column([r.get(k) for r in flat]) for k in keys}


def run(
    scenario: str = "static",
    detector: str = "oracle",
    predictor: str = "none",
    seed: int = 0,
    seconds: Optional[float] = None,
    latency: Union[int, str, None] = None,
    models: Optional[str] = None,
    progress: Optional[Callable[[float, float], None]] = None,
) -> Tuple[Dict[str, Any], Dict[str, Dict[str, Any]]]:
    """One closed-loop run, as ``vservo run --no-animation``.

    Returns ``(report, trace)``: the report as the dict of the CLI's report.json, and the trace
    as ``{"frames": columns, "control": columns}`` (see :func:`columns`), one row per camera
    frame and per control step. ``latency`` is frames or ``"auto"`` (the detector's time);
    ``progress(t, seconds)`` is called after every frame. Releases the GIL while it runs.
    """
    report, trace = _vservo.run(
        scenario,
        detector,
        predictor,
        seed,
        seconds,
        latency,
        models,
        progress,
    )
    return report, {name: columns(recs) for name, recs in trace.items()}


def dataset(
    trajectories: int = 1000,
    seed: int = 0,
    speed_scale: Optional[float] = None,
    joints: bool = False,
    solver: str = "pso",
    arrow: bool = False,
):
    """The paper's dataset, as ``vservo plan dataset`` writes it: random 3-5-3 trajectories
    timed by PSO, sampled every 0.05 s. Returns ``(columns, meta)``: a dict of numpy arrays
    (traj_id, step, t, x, y, z; with ``joints`` also q1..q6, qd1..qd6, qdd1..qdd6) and the
    metadata; with ``arrow=True`` the columns as a ``pyarrow.Table`` (needs pyarrow)."""
    cols, meta = _vservo.plan_dataset(trajectories, seed, speed_scale, joints, solver)
    if arrow:
        import pyarrow as pa

        return pa.table(cols), meta
    return cols, meta
