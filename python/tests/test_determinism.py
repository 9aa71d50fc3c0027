"""Same seed and actions, same bits: in two separate processes, and equal to a plain Rust
`tasks::Env` episode with no Python in the loop."""

import hashlib
import subprocess
import sys

import numpy as np

import csa
from csa import _native

ROLLOUT = """
import hashlib, sys
import numpy as np
import csa
env = csa.CsaEnv(sys.argv[1], control_mode=sys.argv[2])
rng = np.random.default_rng(5)
digest = hashlib.sha256()
obs, _ = env.reset(seed=11)
digest.update(obs.tobytes())
for _ in range(40):
    obs, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
    digest.update(obs.tobytes())
print(digest.hexdigest())
"""


def test_the_same_seed_and_actions_give_the_same_bits_in_two_processes():
    for task, mode in [("StackCube-v1", "pd_ee_delta_pose"), ("PegInsertionSide-v1", "pd_joint_pos")]:
        runs = [
            subprocess.run(
                [sys.executable, "-c", ROLLOUT, task, mode], check=True, capture_output=True, text=True
            ).stdout.strip()
            for _ in range(2)
        ]
        assert len(runs[0]) == 64 and runs[0] == runs[1], (task, runs)


def flat_f64(state: dict) -> np.ndarray:
    """The `state` layout's entries in float64, from a `state_dict` observation."""
    parts = [state["arm_qpos"], state["fingers"], state["arm_qvel"], state["tcp_pos"], state["tcp_quat"], state["tcp_vel"]]
    for o in state["objects"].values():
        parts += [o["pos"], o["quat"], o["half_size"], o["touching"]]
    if "goal" in state:
        parts.append(state["goal"])
    return np.concatenate(parts)


def test_the_python_env_equals_the_rust_env_bit_for_bit():
    for task in csa.TASKS:
        env = csa.CsaEnv(task, control_mode="pd_joint_delta_pos", obs_mode="state_dict")
        flat = csa.CsaEnv(task, control_mode="pd_joint_delta_pos")
        rng = np.random.default_rng(3)
        actions = [rng.uniform(-1, 1, 8) for _ in range(25)]
        reference = np.asarray(_native.rust_rollout(task, "pd_joint_delta_pos", 4, [list(a) for a in actions]))
        obs, _ = env.reset(seed=4)
        flat_obs, _ = flat.reset(seed=4)
        ours, ours32 = [flat_f64(obs)], [flat_obs]
        for a in actions:
            ours.append(flat_f64(env.step(a)[0]))
            ours32.append(flat.step(a)[0])
        ours = np.asarray(ours)
        assert ours.shape == reference.shape
        assert hashlib.sha256(ours.tobytes()).digest() == hashlib.sha256(reference.tobytes()).digest(), task
        assert np.array_equal(np.asarray(ours32), reference.astype(np.float32)), task
