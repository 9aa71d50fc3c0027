"""Data out (issue 36): `csa export` writes ManiSkill's trajectory layout, which h5py reads
with the reference file's names, dtypes and ranks, and LeRobot's, which pyarrow and pandas
read with the rows its metadata promises."""

import json
import subprocess

import h5py
import pandas as pd
import pyarrow.parquet as pq
import pytest

CONFIG = "configs/stack-residual.toml"
# (config, ManiSkill's demonstrations of its task): PegInsertionSide also writes `obs`, its
# state observation, where ManiSkill keeps each episode's sizes.
CASES = [
    ("configs/stack-residual.toml", "shared/reference/maniskill_demos/StackCube-v1/trajectory.h5"),
    ("configs/peg-joint8.toml", "shared/reference/maniskill_demos/PegInsertionSide-v1/trajectory.h5"),
]


def export(csa_bin, root, fmt, out, config=CONFIG):
    subprocess.run(
        [csa_bin, "export", "--config", config, "--format", fmt, "--seeds", "0..2", "--out", str(out)],
        cwd=root,
        check=True,
        capture_output=True,
    )


def datasets(path):
    found = {}

    def visit(name, obj):
        # visititems stops at the first visitor that returns something: return None.
        if isinstance(obj, h5py.Dataset):
            found[name] = (obj.dtype, obj.shape)

    with h5py.File(path, "r") as f:
        f.visititems(visit)
    return found


@pytest.mark.parametrize("config,reference_path", CASES)
def test_the_maniskill_export_reads_back_with_the_reference_layout(csa_bin, root, tmp_path, config, reference_path):
    reference_file = root.parent / reference_path
    if not reference_file.is_file():
        pytest.fail(f"the ManiSkill reference demonstrations are missing: {reference_file}")
    export(csa_bin, root, "maniskill-h5", tmp_path, config)
    ours = datasets(tmp_path / "trajectory.h5")
    reference = datasets(reference_file)
    episodes = sorted({name.split("/")[0] for name in ours})
    assert episodes and all(e.startswith("traj_") for e in episodes)
    # Per episode, every dataset we write is one ManiSkill writes, with its dtype and rank
    # (the action width is the control mode's: ours pd_ee_delta_pose, the reference's
    # pd_joint_delta_pos); env_states rows carry the same state widths.
    kinds = {name.split("/", 1)[1] for name in ours}
    assert {"actions", "rewards", "success", "terminated", "truncated"} <= kinds
    assert any(k.startswith("env_states/actors/") for k in kinds)
    assert any(k.startswith("env_states/articulations/") for k in kinds)
    for name, (dtype, shape) in ours.items():
        ref = "traj_0/" + name.split("/", 1)[1]
        assert ref in reference, f"{name} has no counterpart in ManiSkill's file"
        assert dtype == reference[ref][0], name
        assert len(shape) == len(reference[ref][1]), name
        if "env_states" in name or name.endswith("/obs"):
            assert shape[1:] == reference[ref][1][1:], name
    for episode in episodes:
        steps = ours[f"{episode}/actions"][1][0]
        assert ours[f"{episode}/rewards"][1] == (steps,)
        for name, (_, shape) in ours.items():
            if name.startswith(f"{episode}/env_states/") or name == f"{episode}/obs":
                assert shape[0] == steps + 1, name
    if "PegInsertionSide" in reference_path:
        assert all(f"{e}/obs" in ours for e in episodes)
    meta = json.loads((tmp_path / "trajectory.json").read_text())
    ref_meta = json.loads(reference_file.with_suffix(".json").read_text())
    assert set(meta["env_info"]) == set(ref_meta["env_info"])
    assert len(meta["episodes"]) == len(episodes)
    for e in meta["episodes"]:
        assert {"episode_id", "episode_seed", "control_mode", "elapsed_steps", "reset_kwargs"} <= set(e)
        assert e["elapsed_steps"] == ours[f"traj_{e['episode_id']}/actions"][1][0]


def test_the_lerobot_export_reads_back_with_its_metadata(csa_bin, root, tmp_path):
    export(csa_bin, root, "lerobot", tmp_path)
    info = json.loads((tmp_path / "meta" / "info.json").read_text())
    episodes = [json.loads(line) for line in (tmp_path / "meta" / "episodes.jsonl").read_text().splitlines()]
    assert info["total_episodes"] == len(episodes)
    total = 0
    for e in episodes:
        path = tmp_path / info["data_path"].format(episode_chunk=e["episode_index"] // info["chunks_size"], episode_index=e["episode_index"])
        table = pq.read_table(path)
        frame = pd.read_parquet(path)
        assert table.num_rows == len(frame) == e["length"]
        assert set(info["features"]) <= set(frame.columns)
        assert (frame["episode_index"] == e["episode_index"]).all()
        assert list(frame["frame_index"]) == list(range(e["length"]))
        state = info["features"]["observation.state"]["shape"][0]
        assert all(len(v) == state for v in frame["observation.state"])
        assert all(len(v) == info["features"]["action"]["shape"][0] for v in frame["action"])
        total += e["length"]
    assert info["total_frames"] == total
