"""CSA from Python: a protocol's fits and corrections, the correction wrapper around a
policy, and `csa.evaluate` with a Python callable as the controller."""

import subprocess

import numpy as np
import pytest

import csa

CONFIG = "configs/stack-residual.toml"


def test_evaluate_with_the_scripted_solver_reproduces_csa_run_quick_byte_for_byte(root, csa_bin, tmp_path):
    rust, python = tmp_path / "rust", tmp_path / "python"
    subprocess.run(
        [csa_bin, "run", "--config", CONFIG, "--quick", "--fresh", "--results", str(rust)],
        cwd=root,
        check=True,
        capture_output=True,
    )
    protocol = csa.load_protocol(root / CONFIG)
    solver = csa.ScriptedSolver(protocol.task, protocol.control_mode)
    summary = csa.evaluate(solver, root / CONFIG, quick=True, results=python)
    ours = python / protocol.id / "quick"
    theirs = rust / protocol.id / "quick"
    assert (ours / "summary.json").read_bytes() == (theirs / "summary.json").read_bytes()
    for name in ["config.toml", "table.md", "results.csv", "seeds/100.json", "seeds/101.json"]:
        assert (ours / name).read_bytes() == (theirs / name).read_bytes(), name
    assert summary["protocol"] == protocol.id and set(summary["arms"]) == set(protocol.arms)


def test_a_random_policy_runs_every_arm_without_error(root, tmp_path):
    rng = np.random.default_rng(0)
    calls = {"reset": 0, "act": 0}

    class Random:
        def reset(self):
            calls["reset"] += 1

        def __call__(self, state):
            calls["act"] += 1
            assert state["tcp_pos"].dtype == np.float64
            return rng.uniform(-1, 1, 7)

    summary = csa.evaluate(Random(), root / CONFIG, quick=True, seeds=1, results=tmp_path)
    protocol = csa.load_protocol(root / CONFIG)
    assert set(summary["arms"]) == set(protocol.arms)
    assert calls["reset"] > 0 and calls["act"] > calls["reset"]
    assert (tmp_path / protocol.id / "quick" / "summary.json").is_file()
    only = csa.evaluate(Random(), root / CONFIG, arms=["compose"], quick=True, seeds=1, results=tmp_path)
    assert list(only["arms"]) == ["compose"]
    # Every kind whose closed loops take another controller runs it (Kind::run_seed_by):
    # the interaction kind's own arm too.
    interaction = csa.evaluate(Random(), root / "configs/stack-actuator.toml", quick=True, seeds=1, results=tmp_path)
    assert "compose_linear" in interaction["arms"]


def test_a_policy_error_ends_evaluate_with_that_error(root, tmp_path):
    def broken(state):
        raise KeyError("the policy's own error")

    with pytest.raises(KeyError, match="the policy's own error"):
        csa.evaluate(broken, root / CONFIG, quick=True, seeds=1, results=tmp_path)
    with pytest.raises(ValueError, match="must have 7 entries"):
        csa.evaluate(lambda s: np.zeros(3), root / CONFIG, quick=True, seeds=1, results=tmp_path)
    with pytest.raises(csa.ConfigError, match="no arm named"):
        csa.evaluate(broken, root / CONFIG, arms=["composed"], quick=True, results=tmp_path)
    with pytest.raises(csa.ConfigError, match="learned policy"):
        csa.evaluate(broken, root / "configs/bc-thin.toml", quick=True, results=tmp_path)


def test_a_bad_config_names_its_problem(tmp_path):
    with pytest.raises(csa.CsaError, match="nope.toml"):
        csa.load_protocol(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("protocol = 'x'\nkind = 'residual'\ntask = 'StackCubes-v1'\n")
    with pytest.raises(ValueError):
        csa.load_protocol(bad)


def test_the_fitted_composition_corrects_the_policy_it_wraps(root):
    protocol = csa.load_protocol(root / CONFIG).quick()
    seed = protocol.seeds[0]
    fit = csa.fit(protocol, seed)
    compose = fit.correction("compose", "obs+pol+dyn")
    assert compose.has_policy and compose.has_dynamics
    shift = np.asarray(fit.true_pixel_shift)
    assert np.linalg.norm(np.asarray(compose.pixel_offset) + shift) < 0.5, (compose, shift)
    with pytest.raises(csa.ConfigError, match="csa.evaluate"):
        fit.correction("best_single", "obs+dyn")
    # The arms that probe the mix itself come as the run builds them: the oracle, fitted on
    # the mix's probes, also undoes the camera shift.
    oracle = fit.correction("oracle_mixed", "obs+dyn")
    assert oracle.has_dynamics
    assert np.linalg.norm(np.asarray(oracle.pixel_offset) + shift) < 0.5, (oracle, shift)
    fewshot = fit.correction("compose_fewshot", "obs+dyn")
    assert fewshot.has_dynamics
    options = {"shift": str(root / CONFIG), "shift_seed": seed, "mask": ["obs", "pol", "dyn"]}

    bare = csa.CsaEnv(protocol.task, control_mode=protocol.control_mode)
    wrapped = csa.CorrectionWrapper(csa.CsaEnv(protocol.task, control_mode=protocol.control_mode), compose)
    seeds = range(4)
    zero_shot = sum(solver_episode(bare, s, options) for s in seeds)
    corrected = sum(solver_episode(wrapped, s, options) for s in seeds)
    # The protocol's own record for this mix: zero shot fails, compose succeeds.
    assert corrected > zero_shot, (corrected, zero_shot)


def test_a_simulator_lead_is_stepped_as_the_rust_loop_steps_it(root):
    """push-hard's delay lead is the source simulator (`identify.simulator_lead`): the env
    steps it too, so the delay single's correction pushes the cube home where the bare
    solver does not (the protocol's calibration record: zero shot 0.00, own inverse 1.00)."""
    config = root / "configs/push-hard.toml"
    # The config's own probe settings: the quick ones fit too few probes for this single's
    # residual (seed 0: 1 of 3 episodes quick, 3 of 3 with the config's).
    protocol = csa.load_protocol(config)
    seed = protocol.seeds[0]
    single = csa.fit(protocol, seed).correction("single_dyn", "dyn")
    assert single.delay_lead == 2 and single.has_dynamics
    options = {"shift": str(config), "shift_seed": seed, "mask": ["dyn"]}

    bare = csa.CsaEnv(protocol.task, control_mode=protocol.control_mode)
    wrapped = csa.CorrectionWrapper(csa.CsaEnv(protocol.task, control_mode=protocol.control_mode), single)
    seeds = range(3)
    zero_shot = sum(solver_episode(bare, s, options) for s in seeds)
    corrected = sum(solver_episode(wrapped, s, options) for s in seeds)
    assert zero_shot == 0 and corrected == len(seeds), (zero_shot, corrected)


def solver_episode(env, seed, options):
    """One episode of the scripted solver through `env` (wrapped or bare): whether it succeeds."""
    env.reset(seed=seed, options=options)
    for _ in range(env.unwrapped.solver_budget):
        *_, info = env.step(env.unwrapped.solver_action())
        if info["success"]:
            return True
    return False
