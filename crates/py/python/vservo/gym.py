"""The servo task as a Gymnasium environment: ``gymnasium.make("vservo/Servo-v0")`` after
``import vservo.gym``, or ``gymnasium.make("vservo.gym:vservo/Servo-v0")`` (Gymnasium 1 imports the
module named before the colon; it has no plugin entry points any more).

The closed loop's world, arm, detector and desired view (``vservo_run::env`` in Rust): an episode
starts with the hand camera on the target from a seeded pose ``approach_distance`` away and
ends on convergence (the box within ``phases.converged_px`` of the desired box for
``converged_frames`` frames: reward +10), on losing the target (-10), on a joint limit (-10), or
after ``scenario.seconds`` (truncated). Each step costs ``-error_px / 100``.

Observation (a ``Dict``): ``box`` (x0, y0, x1, y1 px of the detected box), ``error`` (the four
corners' s - s*, px), ``depth`` (m), ``detected`` (0/1), ``q`` (rad), ``q_dot`` (rad/s) and,
with ``image=True``, ``image`` (the hand camera, uint8 H x W x 3). Action: joint velocities
(rad/s) within the arm's limits, or with ``action="twist"`` a camera twist (m/s, rad/s); with
``normalize=True`` the action space is [-1, 1]^6 instead (as learning libraries prefer), each
component scaled by its bound before the step.

``env.unwrapped.law_action()`` is the IBVS law's action: the classical policy to imitate or
to beat.
"""

from __future__ import annotations

from typing import Any, Dict, Optional, Tuple

import gymnasium
import numpy as np
from gymnasium import spaces

from . import _vservo

ENV_ID = "vservo/Servo-v0"

__all__ = ["ServoEnv", "ENV_ID", "register"]


class ServoEnv(gymnasium.Env):
    """The eye-in-hand servo task (module doc)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        scenario: str = "static",
        detector: str = "oracle",
        action: str = "joints",
        image: bool = False,
        seconds: Optional[float] = None,
        models: Optional[str] = None,
        reward: Optional[Dict[str, float]] = None,
        start_azimuth: float = 0.35,
        normalize: bool = False,
        render_mode: Optional[str] = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r} is not None or 'rgb_array'")
        self.render_mode = render_mode
        self._env = _vservo.ServoEnv(
            scenario, detector, action, seconds, models, reward, start_azimuth
        )
        self._image = bool(image)
        bound = np.asarray(self._env.action_bounds, dtype=np.float64)
        self._scale = bound if normalize else None
        if normalize:
            self.action_space = spaces.Box(-1.0, 1.0, (6,), dtype=np.float64)
        else:
            self.action_space = spaces.Box(-bound, bound, dtype=np.float64)
        lo, hi = self._env.joint_limits
        vmax = np.asarray(self._env.max_joint_velocity) * 1.0001
        h, w = self._env.image_shape
        inf = np.inf
        obs = {
            "box": spaces.Box(-inf, inf, (4,), np.float64),
            "error": spaces.Box(-inf, inf, (8,), np.float64),
            "depth": spaces.Box(0.0, inf, (1,), np.float64),
            "detected": spaces.Discrete(2),
            "q": spaces.Box(np.asarray(lo), np.asarray(hi), dtype=np.float64),
            "q_dot": spaces.Box(-vmax, vmax, dtype=np.float64),
        }
        if self._image:
            obs["image"] = spaces.Box(0, 255, (h, w, 3), np.uint8)
        self.observation_space = spaces.Dict(obs)
        self.dt = self._env.dt

    def _obs(self, o: Dict[str, Any]) -> Dict[str, Any]:
        if self._image:
            o["image"] = self._env.image()
        return o

    def reset(
        self, *, seed: Optional[int] = None, options: Optional[Dict[str, Any]] = None
    ) -> Tuple[Dict[str, Any], Dict[str, Any]]:
        super().reset(seed=seed)
        # the episode's own seed comes from the environment's generator, so that
        # reset(seed=s) followed by plain resets is one reproducible sequence
        episode = int(self.np_random.integers(0, 2**63 - 1))
        o = self._env.reset(episode)
        return self._obs(o), {"seed": episode, "desired_box": self._env.desired_box()}

    def step(self, action):
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (6,):
            raise ValueError(f"action: expected 6 numbers, got shape {np.shape(action)}")
        if self._scale is not None:
            a = a * self._scale
        o, reward, terminated, truncated, info = self._env.step(a)
        return self._obs(o), float(reward), bool(terminated), bool(truncated), info

    def law_action(self) -> np.ndarray:
        """The IBVS law's action on the current observation (zeros while it holds), in the
        action space's units (divided by the bounds with ``normalize=True``)."""
        a = self._env.law_action()
        if self._scale is not None:
            a = np.clip(a / self._scale, -1.0, 1.0)
        return a

    def render(self):
        if self.render_mode == "rgb_array":
            return self._env.image()
        return None


def register() -> None:
    """Registers ``vservo/Servo-v0`` with Gymnasium (once; done on import)."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="vservo.gym:ServoEnv")


register()
