"""Snapshots replay bit for bit from Python, and a shifted deployment's observations differ
from the source's exactly as its ShiftSpec says."""

import numpy as np

import csa


def run(env, actions):
    return [env.step(a)[0].tobytes() for a in actions]


def test_a_restore_replays_bit_for_bit_with_commands_in_flight():
    for shift in [None, {"dynamics": {"delay": 2, "actuator_gain": 0.97}}]:
        env = csa.CsaEnv("StackCube-v1", control_mode="pd_ee_delta_pose")
        options = None if shift is None else {"shift": shift}
        env.reset(seed=3, options=options)
        rng = np.random.default_rng(0)
        for _ in range(8):
            env.step(rng.uniform(-1, 1, 7))
        snapshot = env.snapshot()
        actions = [rng.uniform(-1, 1, 7) for _ in range(15)]
        first = run(env, actions)
        env.step(np.ones(7))
        env.restore(snapshot)
        assert run(env, actions) == first


def test_an_observation_shift_moves_the_perceived_objects_by_its_pixels():
    shift = {"observation": {"pixel": {"dx": 6.0, "dy": -4.0}}}
    source = csa.CsaEnv("StackCube-v1", obs_mode="state_dict")
    shifted = csa.CsaEnv("StackCube-v1", obs_mode="state_dict")
    a, _ = source.reset(seed=5)
    b, info = shifted.reset(seed=5, options={"shift": shift})
    assert info["mask"] == ["obs"]
    for key in ["arm_qpos", "arm_qvel", "fingers", "tcp_pos", "tcp_quat", "tcp_vel"]:
        assert np.array_equal(a[key], b[key]), key
    for name in a["objects"]:
        (px, depth) = source.project(a["objects"][name]["pos"])
        (qx, shifted_depth) = shifted.project(b["objects"][name]["pos"])
        assert abs(qx[0] - (px[0] + 6.0)) < 1e-6 and abs(qx[1] - (px[1] - 4.0)) < 1e-6
        assert abs(shifted_depth - depth) < 1e-9


def test_the_rgbd_frames_move_by_the_same_pixels():
    shift = {"observation": {"pixel": {"dx": 3.0, "dy": 2.0}}}
    source = csa.CsaEnv("PickCube-v1", obs_mode="rgbd")
    shifted = csa.CsaEnv("PickCube-v1", obs_mode="rgbd")
    a = source.reset(seed=1)[0]["sensor_data"]["base_camera"]
    b = shifted.reset(seed=1, options={"shift": shift})[0]["sensor_data"]["base_camera"]
    for channel in ["rgb", "depth", "segmentation"]:
        assert np.array_equal(b[channel][2:, 3:], a[channel][:-2, :-3]), channel


def test_dynamics_and_policy_shifts_leave_the_first_observation_alone_and_act_later():
    source = csa.CsaEnv("PickCube-v1", control_mode="pd_ee_delta_pose")
    a, _ = source.reset(seed=2)
    action = np.array([0.5, -0.3, 0.2, 0.0, 0.0, 0.0, 1.0])
    after = source.step(action)[0]
    for shift, mask in [({"dynamics": {"actuator_gain": 0.9}}, ["dyn"]), ({"policy": {"rotation_z_deg": 30.0}}, ["pol"])]:
        env = csa.CsaEnv("PickCube-v1", control_mode="pd_ee_delta_pose")
        b, info = env.reset(seed=2, options={"shift": shift})
        assert info["mask"] == mask
        assert np.array_equal(a, b)
        assert not np.array_equal(after, env.step(action)[0])
    # The mask deploys a subset of the spec's factors.
    env = csa.CsaEnv("PickCube-v1", control_mode="pd_ee_delta_pose")
    both = {"dynamics": {"actuator_gain": 0.9}, "policy": {"rotation_z_deg": 30.0}}
    _, info = env.reset(seed=2, options={"shift": both, "mask": ["pol"]})
    assert info["mask"] == ["pol"]
