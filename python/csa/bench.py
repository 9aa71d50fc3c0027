"""``python -m csa.bench``: environment steps per second from Python against the same Rust
environment stepped with no Python in the loop, per task, one thread, ``pd_ee_delta_pose``,
seeded random actions (an episode restarts when it ends). ``--quick`` runs a few steps only
(it checks that every key is reported; its numbers mean nothing); ``--json`` prints one JSON
object last.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from csa import _native
from csa.envs import CsaEnv

CONTROL_MODE = "pd_ee_delta_pose"


def python_rate(task: str, actions: np.ndarray) -> float:
    env = CsaEnv(task, control_mode=CONTROL_MODE)
    env.reset(seed=0)
    episode = 0
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            episode += 1
            env.reset(seed=episode)
    return len(actions) / (time.perf_counter() - start)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m csa.bench", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="a few steps: check the keys only")
    parser.add_argument("--json", action="store_true", help="print one JSON object last")
    parser.add_argument("--steps", type=int, default=None, help="steps per measurement (default 4000)")
    args = parser.parse_args(argv)
    steps = args.steps or (20 if args.quick else 4000)
    report: dict[str, float] = {}
    for task in [t for t in _native.TASKS if t != "PegInsertionSide-v1"] + ["PegInsertionSide-v1"]:
        rng = np.random.default_rng(0)
        actions = rng.uniform(-1.0, 1.0, (steps, 7)).astype(np.float32)
        rust = _native.rust_steps_per_second(task, CONTROL_MODE, actions.astype(np.float64).tolist())
        python = python_rate(task, actions)
        report[f"{task}_python_steps_per_s"] = python
        report[f"{task}_rust_steps_per_s"] = rust
        report[f"{task}_rust_over_python"] = rust / python
        print(f"{task}: Python {python:,.0f} steps/s, Rust {rust:,.0f} steps/s, ratio {rust / python:.2f}")
    if args.json:
        print(json.dumps(report))
    return report


if __name__ == "__main__":
    main()
