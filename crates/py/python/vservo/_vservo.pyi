"""Type stubs of vservo's native module (the Rust crates through PyO3)."""

from os import PathLike
from typing import Any, Callable, Dict, List, Optional, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

F64 = npt.NDArray[np.float64]
ArrayLike = npt.ArrayLike

class Robot:
    """A six-revolute-joint arm: a preset (``"er20-1780"``, flange offset ``d6`` m) or a URDF."""

    def __init__(self, name: str = "er20-1780", d6: float = 0.104) -> None: ...
    @staticmethod
    def from_urdf(path: Union[str, PathLike], tip: Optional[str] = None) -> "Robot": ...
    @property
    def name(self) -> str: ...
    def limits(self) -> Dict[str, F64]: ...
    def fk(self, q: ArrayLike, frame: str = "flange") -> F64:
        """4x4 pose of ``frame`` ("flange", "tool", "camera") in the base frame at joints q (rad)."""
    def jacobian(self, q: ArrayLike, frame: str = "flange", expressed: str = "base") -> F64:
        """6x6 Jacobian, rows (v, w), expressed in the base frame or in ``frame`` ("local")."""
    def ik(
        self,
        pose: ArrayLike,
        seed: Optional[ArrayLike] = None,
        all: bool = True,
        numeric: bool = False,
    ) -> List[Dict[str, Any]]:
        """Every IK branch of the flange pose (or the one nearest ``seed``): q, branch, within_limits."""

class World:
    """The simulated cell: the built-in scene or a scene TOML."""

    def __init__(self, scene: Optional[Union[str, PathLike]] = None) -> None: ...
    @property
    def joints(self) -> F64: ...
    def set_joints(self, q: ArrayLike) -> None: ...
    @property
    def time(self) -> float: ...
    def set_time(self, t: float) -> None: ...
    @property
    def object_count(self) -> int: ...
    def object_pose(self, i: int) -> F64: ...
    def camera_pose(self, camera: str) -> F64: ...
    def intrinsics(self, camera: str) -> Dict[str, float]: ...
    def render(
        self, camera: str = "hand"
    ) -> Tuple[npt.NDArray[np.uint8], npt.NDArray[np.float32], List[Dict[str, Any]]]:
        """(rgb H x W x 3 uint8, depth H x W float32 m, true boxes of the visible objects)."""

class Detector:
    """A DETR folder or a committed model's name (``"small-detr"``)."""

    def __init__(
        self,
        weights: str = "small-detr",
        threshold: float = 0.5,
        models: Optional[Union[str, PathLike]] = None,
    ) -> None: ...
    @property
    def classes(self) -> List[str]: ...
    @property
    def folder(self) -> str: ...
    def detect(self, rgb: npt.NDArray[np.uint8], threshold: Optional[float] = None) -> Dict[str, Any]:
        """{"boxes": N x 4 px, "scores": N, "labels": N, "classes": N names}, best first."""

class Task:
    """An IBVS task on N points: desired N x 3 (x, y, Z), interaction "desired" | "current" | "mean"."""

    def __init__(self, desired: ArrayLike, interaction: str = "desired", gain: float = 0.5) -> None: ...
    @property
    def dim(self) -> int: ...
    def compute_control_law(self, current: ArrayLike, c_j: Optional[ArrayLike] = None) -> Dict[str, Any]:
        """{"v": twist (or joint velocities with c_j), "e", "norm_e", "rank", "singular_values", "lambda"}."""
    def arm_command(self, robot: Robot, q: ArrayLike, current: ArrayLike, dt: float = 0.04) -> Dict[str, Any]:
        """The arm's command (the law in joint space with its safety stages): q_dot, camera_twist, scales."""

class Predictor:
    """A motion predictor: a committed model, a model folder or a baseline."""

    def __init__(self, name: str = "bilstm-kan", models: Optional[Union[str, PathLike]] = None) -> None: ...
    @property
    def window(self) -> int: ...
    @property
    def horizon(self) -> int: ...
    @property
    def period(self) -> float: ...
    @property
    def name(self) -> str: ...
    def predict(self, history: ArrayLike) -> F64:
        """The horizon x 3 next positions (m) after window x 3 past ones (oldest first)."""

def plan_trajectory(
    seed: int = 0,
    speed_scale: float = 1.0,
    solver: str = "pso",
    table7_as_printed: bool = False,
    d6: float = 0.104,
) -> Dict[str, Any]: ...
def plan_dataset(
    trajectories: int = 1000,
    seed: int = 0,
    speed_scale: Optional[float] = None,
    joints: bool = False,
    solver: str = "pso",
) -> Tuple[Dict[str, npt.NDArray[Any]], Dict[str, Any]]: ...

class ServoEnv:
    """The servo task one step at a time (the core of ``vservo.gym.ServoEnv``)."""

    def __init__(
        self,
        scenario: str = "static",
        detector: str = "oracle",
        action: str = "joints",
        seconds: Optional[float] = None,
        models: Optional[Union[str, PathLike]] = None,
        reward: Optional[Dict[str, float]] = None,
        start_azimuth: float = 0.35,
    ) -> None: ...
    @property
    def action_bounds(self) -> F64: ...
    @property
    def joint_limits(self) -> Tuple[F64, F64]: ...
    @property
    def max_joint_velocity(self) -> F64: ...
    @property
    def image_shape(self) -> Tuple[int, int]: ...
    @property
    def dt(self) -> float: ...
    @property
    def seconds(self) -> float: ...
    def desired_box(self) -> F64: ...
    def reset(self, seed: int) -> Dict[str, Any]: ...
    def step(self, action: ArrayLike) -> Tuple[Dict[str, Any], float, bool, bool, Dict[str, Any]]: ...
    def law_action(self) -> F64: ...
    def image(self) -> npt.NDArray[np.uint8]: ...

def voc_dataset(
    out: Union[str, PathLike],
    images: int = 500,
    seed: int = 0,
    close_views: float = 0.0,
    png: bool = False,
    randomize: bool = False,
) -> Dict[str, Any]: ...
def evaluate(
    weights: str, data: Union[str, PathLike], split: str = "test", models: Optional[str] = None
) -> Dict[str, Any]: ...
def run(
    scenario: str = "static",
    detector: str = "oracle",
    predictor: str = "none",
    seed: int = 0,
    seconds: Optional[float] = None,
    latency: Union[int, str, None] = None,
    models: Optional[Union[str, PathLike]] = None,
    progress: Optional[Callable[[float, float], None]] = None,
) -> Tuple[Dict[str, Any], Dict[str, List[Dict[str, Any]]]]: ...
def scenario_toml(name_or_path: str) -> str: ...
def suite_config(models: Optional[Union[str, PathLike]] = None) -> Dict[str, Any]: ...
def suite_shard(config: Dict[str, Any], k: int = 1, n: int = 1) -> Dict[str, Any]: ...
def suite_merge(parts: List[Dict[str, Any]]) -> Dict[str, Any]: ...
def suite_write(result: Dict[str, Any], dir: Union[str, PathLike]) -> str: ...
