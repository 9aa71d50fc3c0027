"""The gymnasium environments: gymnasium's own checker on every task, control mode and
observation mode, the observation layouts, and every bad input as its named exception."""

import threading
import time
import sys

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import csa


@pytest.mark.parametrize("obs_mode", csa.OBS_MODES)
@pytest.mark.parametrize("control_mode", csa.CONTROL_MODES)
@pytest.mark.parametrize("task", csa.TASKS)
def test_check_env_passes_on_every_task_control_mode_and_obs_mode(task, control_mode, obs_mode):
    env = gymnasium.make(
        f"csa/{task}", control_mode=control_mode, obs_mode=obs_mode, render_mode="rgb_array"
    )
    # Short episodes: the checker's few steps, then the environment's own truncation.
    check_env(env.unwrapped)
    obs, info = env.reset(seed=1)
    assert env.observation_space.contains(obs)
    assert {"success", "elapsed_steps", "mask"} <= set(info)
    frame = env.render()
    assert frame.shape == (512, 512, 3) and frame.dtype == np.uint8


def test_the_state_layout_is_documented_and_sums_to_the_observation():
    env = gymnasium.make("csa/PickCube-v1", control_mode="pd_ee_delta_pose")
    layout = env.unwrapped.state_layout
    names = [n for n, _ in layout]
    assert names[:4] == ["qpos", "qvel", "tcp_pose", "tcp_vel"]
    assert "cube_pose" in names and names[-1] == "goal_pos"
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == (sum(s for _, s in layout),)
    state = csa.CsaEnv("PickCube-v1", control_mode="pd_ee_delta_pose", obs_mode="state_dict")
    exact, _ = state.reset(seed=0)
    start = sum(s for n, s in layout[: names.index("cube_pose")])
    assert np.array_equal(obs[start : start + 3], exact["objects"]["cube"]["pos"].astype(np.float32))


def test_rgbd_gives_rgb_depth_in_metres_and_segmentation_per_sensor_camera():
    env = csa.CsaEnv("PickCube-v1", obs_mode="rgbd", robot="panda_wristcam")
    obs, _ = env.reset(seed=2)
    assert set(obs["sensor_data"]) == {"base_camera", "hand_camera"}
    base = obs["sensor_data"]["base_camera"]
    assert base["rgb"].dtype == np.uint8 and base["rgb"].shape == (128, 128, 3)
    assert base["depth"].dtype == np.float32 and base["depth"].shape == (128, 128, 1)
    assert base["segmentation"].dtype == np.int32
    # The base camera sits 0.6 m above the table, looking at it: metres, not millimetres.
    assert 0.1 < float(np.median(base["depth"])) < 2.0
    assert len(np.unique(base["segmentation"])) > 3


def test_the_action_space_is_the_controllers_bounds():
    env = csa.CsaEnv("StackCube-v1", control_mode="pd_joint_pos")
    assert env.action_space.shape == (8,)
    assert env.action_space.low[3] < -3.0 and env.action_space.high[3] < 0.0
    assert env.action_space.low[7] == -1.0 and env.action_space.high[7] == 1.0
    delta = csa.CsaEnv("StackCube-v1", control_mode="pd_ee_delta_pose")
    assert np.all(delta.action_space.low == -1.0) and np.all(delta.action_space.high == 1.0)


def test_a_bad_task_id_lists_the_valid_ones():
    with pytest.raises(csa.ConfigError) as raised:
        csa.CsaEnv("StackCubes-v1")
    for task in csa.TASKS:
        assert task in str(raised.value)
    assert isinstance(raised.value, ValueError)


def test_a_bad_control_mode_or_obs_mode_names_the_known_ones():
    with pytest.raises(csa.ConfigError, match="pd_ee_delta_pose"):
        csa.CsaEnv("PickCube-v1", control_mode="pd_ee_pose")
    with pytest.raises(csa.ConfigError, match="state_dict"):
        csa.CsaEnv("PickCube-v1", obs_mode="pointcloud")


def test_a_bad_shift_names_the_field():
    env = csa.CsaEnv("PickCube-v1")
    with pytest.raises(csa.ConfigError, match=r"dynamics\.actuator_gian"):
        env.reset(seed=0, options={"shift": {"dynamics": {"actuator_gian": 0.9}}})
    with pytest.raises(csa.ConfigError, match=r"dynamics\.object_mass"):
        env.reset(seed=0, options={"shift": {"dynamics": {"object_mass": -1.0}}})
    with pytest.raises(csa.ConfigError, match="held|mask|unknown"):
        env.reset(seed=0, options={"shift": {"dynamics": {"actuator_gain": 0.9}}, "mask": ["dynamo"]})
    with pytest.raises(csa.ConfigError, match="known: shift, mask"):
        env.reset(seed=0, options={"shfit": {}})


def test_an_action_of_the_wrong_shape_or_with_a_nan_is_a_value_error():
    env = csa.CsaEnv("PickCube-v1", control_mode="pd_ee_delta_pose")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(6))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((1, 7)))
    bad = np.zeros(7)
    bad[2] = np.nan
    with pytest.raises(ValueError, match="entry 2 is not finite"):
        env.step(bad)
    # The native layer checks too, whatever calls it.
    with pytest.raises(ValueError, match="must have 7 entries, got 5"):
        env.unwrapped._native.step(np.zeros(5))
    env.step(np.zeros(7))


def test_a_mujoco_error_is_an_exception_and_the_interpreter_goes_on():
    env = csa.CsaEnv("StackCube-v1", control_mode="pd_joint_pos")
    with pytest.raises(csa.MujocoError, match="diverged"):
        # A vanishing object mass makes the inertia matrix singular: MuJoCo's warning,
        # turned into an error by the mujoco crate.
        env.reset(seed=0, options={"shift": {"dynamics": {"object_mass": 1e-12}}})
        for _ in range(5):
            env.step(env.action_space.sample())
    assert issubclass(csa.MujocoError, csa.CsaError) and issubclass(csa.CsaError, RuntimeError)
    obs, _ = env.reset(seed=0)
    env.step(np.zeros(8, dtype=np.float32))
    assert np.all(np.isfinite(obs))


def test_the_simulation_step_runs_with_the_gil_released():
    # With a switch interval far longer than the test, a Python thread runs only when the
    # stepping thread gives up the GIL; it then counts during the steps themselves.
    env = csa.CsaEnv("StackCube-v1", control_mode="pd_ee_delta_pose")
    env.reset(seed=0)
    action = np.zeros(7)
    count = [0]
    stop = threading.Event()

    def counter():
        while not stop.is_set():
            count[0] += 1
            if count[0] % 200 == 0:
                time.sleep(0)

    old = sys.getswitchinterval()
    sys.setswitchinterval(1000.0)
    thread = threading.Thread(target=counter)
    try:
        thread.start()
        during = 0
        for _ in range(30):
            before = count[0]
            env.unwrapped._native.step(action)
            during += count[0] - before
    finally:
        stop.set()
        sys.setswitchinterval(old)
        thread.join()
    assert during > 0, "no Python ran while the simulation stepped"
