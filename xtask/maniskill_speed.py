"""ManiSkill's half of the side-by-side speed comparison (`cargo xtask bench`, when
CSA_MANISKILL_PYTHON names a Python with mani_skill 3.0.1 and sapien 3.0.3): the loop of
`tasks/examples/random_steps.rs`, on ManiSkill's CPU PhysX. `episodes` episodes from
`env.reset(seed=i)`, seeds 0, 1, ..., of `steps` control steps each, every action drawn
uniformly from [-1, 1] per entry, after one untimed episode; one process, one thread,
resets timed too.

Machines of this kind have no Vulkan device, which SAPIEN needs for any visual shape,
even with `render_backend="none"`; visual shapes are dropped before anything is built
(the physics, the controllers and the state observations are untouched).

    python xtask/maniskill_speed.py [task] [controller] [episodes] [steps]

Prints one JSON object as the last line: {"task", "controller", "steps", "seconds",
"steps_per_s"}.
"""

import json
import sys
import time

import sapien
import sapien.render
from sapien.wrapper import actor_builder, urdf_loader


class _NoMaterial:
    def __init__(self, *args, **kwargs):
        pass

    def __setattr__(self, name, value):
        pass


sapien.render.RenderMaterial = _NoMaterial
urdf_loader.RenderMaterial = _NoMaterial
for _name in dir(actor_builder.ActorBuilder):
    if _name.startswith("add_") and "visual" in _name:
        setattr(actor_builder.ActorBuilder, _name, lambda self, *a, **k: self)

import gymnasium as gym  # noqa: E402
import mani_skill.envs  # noqa: E402,F401  (registers the tasks)
import numpy as np  # noqa: E402
import torch  # noqa: E402


def main():
    task = sys.argv[1] if len(sys.argv) > 1 else "StackCube-v1"
    controller = sys.argv[2] if len(sys.argv) > 2 else "pd_ee_delta_pose"
    episodes = int(sys.argv[3]) if len(sys.argv) > 3 else 5
    steps = int(sys.argv[4]) if len(sys.argv) > 4 else 100
    torch.set_num_threads(1)
    env = gym.make(
        task,
        obs_mode="state",
        control_mode=controller,
        render_mode=None,
        sim_backend="physx_cpu",
        render_backend="none",
    )
    rng = np.random.default_rng(0)
    shape = env.action_space.shape
    # One untimed episode first: torch's and PhysX's first calls set things up.
    env.reset(seed=episodes)
    for _ in range(steps):
        env.step(rng.uniform(-1.0, 1.0, size=shape).astype(np.float32))
    start = time.perf_counter()
    for seed in range(episodes):
        env.reset(seed=seed)
        for _ in range(steps):
            env.step(rng.uniform(-1.0, 1.0, size=shape).astype(np.float32))
    seconds = time.perf_counter() - start
    n = episodes * steps
    print(json.dumps({"task": task, "controller": controller, "steps": n,
                      "seconds": seconds, "steps_per_s": n / seconds}))


if __name__ == "__main__":
    main()
