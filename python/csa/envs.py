"""gymnasium environments over the Rust tasks: ``csa/<Task>-v1`` for every registered task.

Observation modes:

- ``"state"``: a flat float32 vector; ``env.unwrapped.state_layout`` names its entries in
  order (``qpos`` 9: arm joints then fingers; ``qvel`` 7; ``tcp_pose`` 7: position, wxyz
  quaternion; ``tcp_vel`` 6: linear, angular; per object ``<name>_pose`` 7,
  ``<name>_half_size`` 3, ``<name>_touching`` 1; ``goal_pos`` 3 where the task has a goal).
- ``"state_dict"``: every field of the Rust task state as float64 arrays, exactly what a Rust
  controller sees (``csa.ScriptedSolver`` acts on it).
- ``"rgbd"``: ``agent`` (qpos, qvel), ``extra`` (tcp_pose) and ``sensor_data`` with, per sensor
  camera (``base_camera``; ``hand_camera`` on ``panda_wristcam``), ``rgb`` H×W×3 uint8,
  ``depth`` H×W×1 float32 in metres, ``segmentation`` H×W×1 int32 geom ids (−1 background),
  rendered with the deployment's observation shift applied to the frames.

Object positions are what the deployment perceives: under an observation shift, the
projected-pixel perception moves them as the ShiftSpec's pixel translation says.
"""

from __future__ import annotations

import json
import os
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from csa import _native


def _box(shape, dtype, low=-np.inf, high=np.inf):
    return spaces.Box(low=low, high=high, shape=shape, dtype=dtype)


def _shift_text(shift: Any) -> tuple[str, bool]:
    """A ShiftSpec option as (text, is_json): a dict, or a path to TOML (a bare spec or a
    protocol config with a ``[shift]`` table)."""
    if isinstance(shift, dict):
        return json.dumps(shift), True
    if isinstance(shift, (str, os.PathLike)):
        with open(shift, encoding="utf-8") as f:
            return f.read(), False
    raise _native.ConfigError(
        f"options['shift'] is a ShiftSpec dict or a TOML path, got {type(shift).__name__}"
    )


class CsaEnv(gymnasium.Env):
    """One task deployment (the source, or a shifted variant chosen at reset)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        task: str,
        control_mode: str = "pd_joint_delta_pos",
        obs_mode: str = "state",
        render_mode: str | None = None,
        robot: str | None = None,
        max_episode_steps: int | None = None,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise _native.ConfigError(
                f"no render_mode named {render_mode!r}; known: rgb_array"
            )
        self.render_mode = render_mode
        self.obs_mode = obs_mode
        self._native = _native.NativeEnv(
            task,
            control_mode=control_mode,
            obs_mode=obs_mode,
            robot=robot,
            max_episode_steps=max_episode_steps,
            render=render_mode == "rgb_array",
        )
        low, high = self._native.action_bounds()
        self.action_space = spaces.Box(
            low=np.asarray(low, dtype=np.float32),
            high=np.asarray(high, dtype=np.float32),
            dtype=np.float32,
        )
        self.state_layout = [tuple(e) for e in self._native.state_layout()]
        self.observation_space = self._observation_space()

    def _observation_space(self) -> spaces.Space:
        if self.obs_mode == "state":
            n = sum(size for _, size in self.state_layout)
            return _box((n,), np.float32)
        if self.obs_mode == "state_dict":
            template = self._native.reset(0)[0]
            return self._dict_space(template)
        cameras, size = self._native.sensor_cameras()
        ngeom = self._native.ngeom()
        sensor = {
            name: spaces.Dict(
                {
                    "rgb": _box((size, size, 3), np.uint8, 0, 255),
                    "depth": _box((size, size, 1), np.float32, 0.0, np.inf),
                    "segmentation": _box((size, size, 1), np.int32, -1, ngeom - 1),
                }
            )
            for name in cameras
        }
        return spaces.Dict(
            {
                "agent": spaces.Dict(
                    {"qpos": _box((9,), np.float32), "qvel": _box((7,), np.float32)}
                ),
                "extra": spaces.Dict({"tcp_pose": _box((7,), np.float32)}),
                "sensor_data": spaces.Dict(sensor),
            }
        )

    def _dict_space(self, template: dict) -> spaces.Dict:
        out = {}
        for key, value in template.items():
            if isinstance(value, dict):
                out[key] = self._dict_space(value)
            elif key == "elapsed_steps":
                out[key] = _box((1,), np.int64, 0, np.iinfo(np.int64).max)
            elif key == "touching":
                out[key] = _box((1,), np.float64, 0.0, 1.0)
            else:
                out[key] = _box(value.shape, np.float64)
        return spaces.Dict(out)

    @property
    def task(self) -> str:
        return self._native.task

    @property
    def control_mode(self) -> str:
        return self._native.control_mode

    @property
    def solver_budget(self) -> int:
        """The scripted solver's episode budget (ManiSkill's ``max_episode_steps`` may be shorter)."""
        return self._native.solver_budget

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is None:
            seed = int(self.np_random.integers(0, 2**31 - 1))
        options = dict(options or {})
        shift = options.pop("shift", None)
        mask = options.pop("mask", None)
        shift_seed = options.pop("shift_seed", None)
        if options:
            raise _native.ConfigError(
                f"unknown reset options {sorted(options)}; known: shift, mask, shift_seed"
            )
        text, is_json = (None, False) if shift is None else _shift_text(shift)
        if mask is not None:
            mask = [str(m) for m in mask]
        return self._native.reset(
            int(seed), shift=text, shift_is_json=is_json, shift_seed=shift_seed, mask=mask
        )

    def step(self, action):
        action = np.asarray(action)
        if action.shape != self.action_space.shape:
            raise ValueError(
                f"action for {self.control_mode} has shape {self.action_space.shape}, got {action.shape}"
            )
        return self._native.step(action.astype(np.float64, copy=False))

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return self._native.render()

    def snapshot(self) -> _native.Snapshot:
        """The deployment's exact state (simulation, commands in flight, correction state)."""
        return self._native.snapshot()

    def restore(self, snapshot: _native.Snapshot):
        """Back to ``snapshot``; returns the observation there. The same actions replay bit for bit."""
        self._native.restore(snapshot)
        return self._native.observe()

    def solver_action(self) -> np.ndarray:
        """The scripted expert's action (float64) for what the policy sees now."""
        return self._native.solver_action()

    def project(self, point) -> tuple[tuple[float, float], float]:
        """A world point's pixel (x, y) and depth in the perception camera (``base_camera``)."""
        return self._native.project([float(v) for v in point])

    def set_correction(self, correction: _native.Correction | None):
        """Deploys a CSA correction around whatever drives the environment (see ``csa.CorrectionWrapper``)."""
        self._native.set_correction(correction)


def register_envs() -> None:
    """Registers ``csa/<Task>`` with gymnasium for every task (done by ``import csa``)."""
    for task in _native.TASKS:
        env_id = f"csa/{task}"
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point="csa.envs:CsaEnv", kwargs={"task": task})
