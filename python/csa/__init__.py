"""Compositional Shift Algebra from Python.

The workspace's MuJoCo 2.2.2 tasks as gymnasium environments (``gymnasium.make("csa/StackCube-v1",
control_mode=..., obs_mode=..., render_mode="rgb_array")`` once ``csa`` is imported), a shifted
variant per ``reset(options={"shift": ..., "mask": [...]})``, and CSA around your own policy:
``csa.fit`` fits one seed's single-factor operators, ``Fit.correction(arm, mix)`` gives an
arm's correction, ``csa.CorrectionWrapper`` deploys it around any policy, and ``csa.evaluate``
runs a protocol's held-out mixes with a Python callable as the controller.

Every Rust error is raised as a Python exception with the Rust message: ``ConfigError`` (a
``ValueError``) for a bad name or value, ``ValueError`` for a bad action, ``MujocoError`` (a
``CsaError``, itself a ``RuntimeError``) when MuJoCo fails.
"""

from csa._native import (
    CONTROL_MODES,
    OBS_MODES,
    TASKS,
    ConfigError,
    Correction,
    CsaError,
    Fit,
    MujocoError,
    Protocol,
    ScriptedSolver,
    Snapshot,
    fit,
    load_protocol,
)
from csa.envs import CsaEnv, register_envs
from csa.evaluate import evaluate
from csa.wrappers import CorrectionWrapper

register_envs()

__all__ = [
    "CONTROL_MODES",
    "OBS_MODES",
    "TASKS",
    "ConfigError",
    "Correction",
    "CorrectionWrapper",
    "CsaEnv",
    "CsaError",
    "Fit",
    "MujocoError",
    "Protocol",
    "ScriptedSolver",
    "Snapshot",
    "evaluate",
    "fit",
    "load_protocol",
    "register_envs",
]
