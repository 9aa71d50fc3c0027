"""The scripted expert driven from Python succeeds on exactly the seeds `csa solve --json`
reports, at the same steps."""

import json
import subprocess

import pytest

import csa

CONTROLLERS = {
    "StackCube-v1": "pd_ee_delta_pose",
    "PickCube-v1": "pd_ee_delta_pose",
    "PushCube-v1": "pd_ee_delta_pose",
    "PegInsertionSide-v1": "pd_joint_pos",
}


@pytest.mark.parametrize("task", csa.TASKS)
def test_the_scripted_expert_from_python_succeeds_where_csa_solve_does(task, csa_bin):
    mode = CONTROLLERS[task]
    out = subprocess.run(
        [csa_bin, "solve", "--task", task, "--controller", mode, "--seeds", "0..20", "--json"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    report = json.loads(out.strip().splitlines()[-1])
    rust = [(e["seed"], e["success"], e["steps"]) for e in report["episodes"]]
    env = csa.CsaEnv(task, control_mode=mode)
    ours = []
    for seed in range(20):
        env.reset(seed=seed)
        steps, success = 0, False
        while steps < env.solver_budget:
            _, _, _, _, info = env.step(env.solver_action())
            steps += 1
            if info["success"]:
                success = True
                break
        ours.append((seed, success, steps))
    assert ours == rust
    assert any(s for _, s, _ in ours), "the expert solves some seeds"
